//! Procedural surface textures. A texture is a pure function of surface coordinates in
//! metres, so a surface point has the same colour from every view (the texture is fixed to
//! the surface, not to the image), and it is made of features that local-feature detectors
//! like: rectangles, triangles, discs, rings and checker patches of random colours at three
//! scales, under value noise.

use std::f64::consts::TAU;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A colour, RGB in [0, 1].
pub type Rgb = [f32; 3];

/// The smallest checker square, in metres: smaller ones alias at 640×480 beyond a few
/// metres, and SIFT would not find them anyway.
const MIN_CHECKER_M: f64 = 0.04;
/// Seeds the noise lattices apart from the feature layers' (which use `seed ^ level`).
const NOISE: u64 = 0x5eed_0000;

/// One scale of features: a grid of cells (rotated and shifted so the scales' grids do not
/// line up), each holding at most one shape that stays inside its cell, so evaluating a
/// point needs only its own cell.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Layer {
    cell: f64,
    density: f64,
    cos: f64,
    sin: f64,
    offset: [f64; 2],
}

/// A deterministic procedural texture over surface coordinates (u, v) in metres.
#[derive(Debug, Clone, PartialEq)]
pub struct Texture {
    seed: u64,
    base: Rgb,
    layers: Vec<Layer>,
    noise_cell: f64,
    noise_amplitude: f64,
}

impl Texture {
    /// A rich random texture; the same seed always gives the same texture.
    pub fn random(seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let scale = rng.random_range(0.75..1.35);
        // Cells from ~1 m (large blobs and corners seen from across the room) down to ~9 cm
        // (detail for close views); the smallest shapes stay above ~3 cm.
        let layers = [(0.9, 0.85), (0.32, 0.7), (0.12, 0.55)]
            .map(|(cell, density)| {
                let angle = rng.random_range(0.0..TAU);
                Layer {
                    cell: cell * scale,
                    density,
                    cos: angle.cos(),
                    sin: angle.sin(),
                    offset: [rng.random(), rng.random()],
                }
            })
            .to_vec();
        let base = hsv(rng.random(), rng.random_range(0.1..0.6), rng.random_range(0.35..0.85));
        Self {
            seed: rng.random(),
            base,
            layers,
            noise_cell: rng.random_range(0.25..0.6),
            noise_amplitude: 0.25,
        }
    }

    /// A single colour everywhere (for tests and plain surfaces).
    pub fn flat(colour: Rgb) -> Self {
        Self { seed: 0, base: colour, layers: Vec::new(), noise_cell: 1.0, noise_amplitude: 0.0 }
    }

    /// The colour at surface coordinates (u, v), in metres.
    pub fn colour(&self, u: f64, v: f64) -> Rgb {
        let mut colour = self.base;
        for (level, layer) in self.layers.iter().enumerate() {
            let x = (layer.cos * u - layer.sin * v) / layer.cell + layer.offset[0];
            let y = (layer.sin * u + layer.cos * v) / layer.cell + layer.offset[1];
            let (ix, iy) = (floor(x), floor(y));
            let mut cell = HashRng::new(lattice_hash(self.seed ^ level as u64, ix, iy));
            if cell.unit() < layer.density {
                if let Some(paint) = cell_shape(&mut cell, x - ix as f64, y - iy as f64, layer.cell) {
                    colour = paint;
                }
            }
        }
        if self.noise_amplitude == 0.0 {
            return colour;
        }
        let (x, y) = (u / self.noise_cell, v / self.noise_cell);
        let noise = (2.0 * value_noise(self.seed ^ NOISE, x, y)
            + value_noise(self.seed ^ NOISE ^ 1, 3.7 * x, 3.7 * y))
            / 3.0;
        let gain = 1.0 + self.noise_amplitude * (2.0 * noise - 1.0);
        colour.map(|c| (c as f64 * gain).clamp(0.0, 1.0) as f32)
    }
}

/// The shape of one cell at cell-relative coordinates (x, y) ∈ [0, 1)², if it covers them.
fn cell_shape(r: &mut HashRng, x: f64, y: f64, cell: f64) -> Option<Rgb> {
    // Every shape lies in a sub-rectangle covering 35–95 % of the cell along each axis;
    // points outside it are rejected before drawing anything else (most of the cost).
    let (w, h) = (0.35 + 0.6 * r.unit(), 0.35 + 0.6 * r.unit());
    let (sx, sy) = ((x - r.unit() * (1.0 - w)) / w, (y - r.unit() * (1.0 - h)) / h);
    if !((0.0..1.0).contains(&sx) && (0.0..1.0).contains(&sy)) {
        return None;
    }
    let colour = random_colour(r);
    // Discs and rings are round in metres: their radius is half the shorter side.
    let radius = 0.5 * w.min(h);
    let dist = (((sx - 0.5) * w).powi(2) + ((sy - 0.5) * h).powi(2)).sqrt();
    match (r.unit() * 5.0) as u32 {
        0 => Some(colour),
        1 => (dist < radius).then_some(colour),
        2 => {
            let squares = ((w.min(h) * cell / MIN_CHECKER_M) as i64).clamp(1, 6) as f64;
            let other = random_colour(r);
            let parity = ((sx * squares) as i64 + (sy * squares) as i64) % 2;
            Some(if parity == 0 { colour } else { other })
        }
        3 => {
            // A right triangle in one of four orientations: corners of every angle.
            let (a, b) = match (r.unit() * 4.0) as u32 {
                0 => (sx, sy),
                1 => (1.0 - sx, sy),
                2 => (sx, 1.0 - sy),
                _ => (1.0 - sx, 1.0 - sy),
            };
            (a + b < 1.0).then_some(colour)
        }
        _ => (dist < radius && dist > 0.55 * radius).then_some(colour),
    }
}

fn random_colour(r: &mut HashRng) -> Rgb {
    // Value spans dark to bright so shapes differ in grey level too (SIFT sees grey).
    hsv(r.unit(), 0.15 + 0.8 * r.unit(), 0.1 + 0.85 * r.unit())
}

/// HSV (each in [0, 1]) to RGB.
fn hsv(h: f64, s: f64, v: f64) -> Rgb {
    let h6 = (h.fract() * 6.0).min(5.999_999);
    let sector = h6.floor();
    let f = h6 - sector;
    let (p, q, t) = (v * (1.0 - s), v * (1.0 - s * f), v * (1.0 - s * (1.0 - f)));
    let rgb = match sector as u32 {
        0 => [v, t, p],
        1 => [q, v, p],
        2 => [p, v, t],
        3 => [p, q, v],
        4 => [t, p, v],
        _ => [v, p, q],
    };
    rgb.map(|c| c as f32)
}

/// Smooth value noise in [0, 1] on a unit lattice.
fn value_noise(seed: u64, x: f64, y: f64) -> f64 {
    let (ix, iy) = (floor(x), floor(y));
    let smooth = |t: f64| t * t * (3.0 - 2.0 * t);
    let (sx, sy) = (smooth(x - ix as f64), smooth(y - iy as f64));
    let at = |dx: i64, dy: i64| HashRng::new(lattice_hash(seed, ix + dx, iy + dy)).unit();
    let top = at(0, 0) + sx * (at(1, 0) - at(0, 0));
    let bottom = at(0, 1) + sx * (at(1, 1) - at(0, 1));
    top + sy * (bottom - top)
}

/// `x.floor()` as an integer, inlined (the libm call is a visible cost here).
#[inline]
fn floor(x: f64) -> i64 {
    let i = x as i64;
    i - i64::from((i as f64) > x)
}

/// SplitMix64's finaliser: a cheap, well-mixed 64-bit hash.
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

fn lattice_hash(seed: u64, ix: i64, iy: i64) -> u64 {
    mix(seed
        ^ (ix as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15)
        ^ (iy as u64).wrapping_mul(0xc2b2_ae3d_27d4_eb4f))
}

/// A counter-based generator seeded by a cell's hash: the same cell always draws the same
/// numbers. Each 64-bit hash gives four 16-bit numbers (plenty of resolution within a cell),
/// which keeps texture evaluation cheap.
struct HashRng {
    state: u64,
    bits: u64,
    left: u32,
}

impl HashRng {
    fn new(hash: u64) -> Self {
        Self { state: hash, bits: hash, left: 4 }
    }

    fn unit(&mut self) -> f64 {
        if self.left == 0 {
            self.state = self.state.wrapping_add(0x9e37_79b9_7f4a_7c15);
            self.bits = mix(self.state);
            self.left = 4;
        }
        let value = (self.bits & 0xffff) as f64 / 65536.0;
        self.bits >>= 16;
        self.left -= 1;
        value
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn texture_is_a_function_of_surface_coordinates() {
        let t = Texture::random(7);
        assert_eq!(t.colour(1.234, -0.5), t.colour(1.234, -0.5));
        assert_eq!(Texture::random(7), t);
        // Rich: many different colours along a 2 m line.
        let mut seen: Vec<[u8; 3]> =
            (0..400).map(|i| t.colour(i as f64 * 0.005, 0.3).map(|c| (c * 255.0) as u8)).collect();
        seen.sort();
        seen.dedup();
        assert!(seen.len() > 100, "{} colours", seen.len());
        assert_eq!(Texture::flat([0.5; 3]).colour(3.0, 4.0), [0.5; 3]);
    }
}
