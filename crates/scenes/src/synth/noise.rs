//! Depth noise of real sensors, for synthetic frames that test what real data does to normals
//! and overlaps. Deterministic per seed and frame.
//!
//! - `kinect` (Kinect v1 / structured light): axial noise σ(z) = 1.2 mm + 1.9 mm·(z − 0.4 m)²
//!   (Nguyen, Izadi, Lovell, "Modeling Kinect sensor noise for improved 3D reconstruction and
//!   tracking", 3DIMPVT 2012), depth quantised to the 1/8-pixel disparity steps of a 7.5 cm
//!   baseline at 580 px (step z²/348 m), and half the pixels within 2 px of a depth
//!   discontinuity dropped (the projector's shadow).
//! - `realsense` (active stereo), fitted to the real frames of `realsense-tabletop` (0.25–1.1 m;
//!   `tests/normals.rs` compares the statistics): σ(z) = 0.75 mm·z + 0.45 mm·z² (z in metres; the
//!   z² term is the stereo law, the linear one what the frames show at short range), 1 mm depth
//!   units, 70% of the pixels within 3 px of a discontinuity dropped, and holes inside surfaces:
//!   a mesh of one-pixel-wide vertical and horizontal invalid lines 1–3 pixels apart, broken
//!   into segments, so that a surface keeps about half its pixels in islands of a few and most
//!   holes along a row are one pixel wide, as on the real sensor; 0.5% isolated dropouts and
//!   0.1% outliers (5–30% off) elsewhere.

use geometry::{DepthMap, DEPTH_JUMP};
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

/// Which sensor's noise the rendered depth gets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DepthNoise {
    /// Exact depth.
    #[default]
    None,
    Kinect,
    Realsense,
}

impl bounds::Choice for DepthNoise {
    const WHAT: &'static str = "depth noise";
    const CHOICES: &'static [(&'static str, &'static str, Self)] = &[
        ("none", "Exact depth", Self::None),
        (
            "kinect",
            "Kinect v1: axial noise growing with depth², disparity quantisation, dropouts at edges",
            Self::Kinect,
        ),
        (
            "realsense",
            "Active stereo (a RealSense-type sensor): 1 mm steps, one-pixel holes all over its surfaces, outliers",
            Self::Realsense,
        ),
    ];
}

bounds::choice_text!(DepthNoise);

impl DepthNoise {
    /// `(σ(z), quantisation step(z), edge band in pixels, edge dropout share, speckle share)`.
    fn model(self, z: f32) -> (f32, f32, usize, f64, f64) {
        match self {
            Self::None => (0.0, 0.0, 0, 0.0, 0.0),
            Self::Kinect => (0.0012 + 0.0019 * (z - 0.4) * (z - 0.4), z * z / 348.0, 2, 0.5, 0.0),
            Self::Realsense => (0.00075 * z + 0.00045 * z * z, 0.001, 3, 0.7, 0.005),
        }
    }

    /// The noisy version of an exact depth map (0 = invalid stays invalid), drawn from `seed`.
    pub fn apply(self, exact: &DepthMap, seed: u64) -> DepthMap {
        if self == Self::None {
            return exact.clone();
        }
        let (w, h) = (exact.width() as usize, exact.height() as usize);
        let z = |u: usize, v: usize| exact.get(u as u32, v as u32);
        // Pixels on either side of a depth jump, then the band around them.
        let (_, _, band, _, _) = self.model(1.0);
        let mut near_edge = vec![false; w * h];
        for v in 0..h {
            for u in 0..w {
                let Some(here) = z(u, v) else { continue };
                let jump = [(u + 1, v), (u, v + 1)].iter().any(|&(x, y)| {
                    x < w && y < h && z(x, y).is_some_and(|t| (t - here).abs() > DEPTH_JUMP * t.min(here))
                });
                if jump {
                    for y in v.saturating_sub(band)..(v + band + 2).min(h) {
                        for x in u.saturating_sub(band)..(u + band + 2).min(w) {
                            near_edge[y * w + x] = true;
                        }
                    }
                }
            }
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        // Only stereo leaves holes inside surfaces.
        let mesh = (self == Self::Realsense).then(|| stereo_holes(w, h, &mut rng));
        let mut gaussian = move || {
            // Box–Muller: a standard normal from two uniforms, and the second uniform.
            let (a, b): (f64, f64) = (rng.random::<f64>().max(1e-300), rng.random());
            ((-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos(), b)
        };
        let values = (0..w * h)
            .map(|i| {
                let Some(true_z) = z(i % w, i / w) else { return 0.0 };
                let (sigma, step, _, edge_drop, speckle) = self.model(true_z);
                let (n, u) = gaussian();
                let dropped = if near_edge[i] { u < edge_drop } else { u < speckle };
                if dropped || mesh.as_ref().is_some_and(|m| m[i]) {
                    return 0.0;
                }
                // An outlier: a wrong match, 5–30% nearer or farther (u is uniform in
                // [speckle, 1) here, so this takes 0.1% of the pixels).
                let outlier = self == Self::Realsense && u > 1.0 - OUTLIERS;
                let noisy = if outlier {
                    // (1 − u) / OUTLIERS is uniform in (0, 1]: its halves pick the side.
                    let t = 2.0 * (1.0 - u) / OUTLIERS;
                    let (side, t) = if t <= 1.0 { (-1.0, t) } else { (1.0, t - 1.0) };
                    true_z * (1.0 + side * (0.05 + 0.25 * t)) as f32
                } else {
                    true_z + sigma * n as f32
                };
                let quantised = if step > 0.0 { (noisy / step).round() * step } else { noisy };
                quantised.max(0.0)
            })
            .collect();
        #[allow(clippy::expect_used, reason = "one value per pixel of the exact map")]
        let noisy = DepthMap::new(w as u32, h as u32, values).expect("the same size as the exact map");
        noisy
    }
}

/// Share of a RealSense frame's pixels that are outliers (wrong matches).
const OUTLIERS: f64 = 0.001;

/// The invalid pixels that active stereo leaves inside surfaces: a mesh of one-pixel-wide
/// lines, vertical and horizontal, 1–3 valid pixels apart (never two side by side), each
/// broken into segments of 4–16 pixels with gaps of 1–4.
fn stereo_holes(w: usize, h: usize, rng: &mut impl Rng) -> Vec<bool> {
    let mut holes = vec![false; w * h];
    let mut lines =
        |across: usize, along: usize, at: &dyn Fn(usize, usize) -> usize, rng: &mut dyn rand::RngCore| {
            let mut line = rng.random_range(0..3usize);
            while line < across {
                let mut k = 0;
                let mut on = rng.random_bool(0.8);
                while k < along {
                    let length =
                        if on { rng.random_range(4..=16usize) } else { rng.random_range(1..=4usize) };
                    if on {
                        (k..(k + length).min(along)).for_each(|k| holes[at(line, k)] = true);
                    }
                    k += length;
                    on = !on;
                }
                line += 1 + rng.random_range(1..=3usize);
            }
        };
    lines(w, h, &|u, v| v * w + u, rng);
    lines(h, w, &|v, u| v * w + u, rng);
    holes
}
