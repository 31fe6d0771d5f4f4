//! Zoom and crop augmentation with exact ground truth: some images of a batch are replaced
//! by crops of whole cells of their frame (resized to the input: a true zoom-in of the
//! parent), whose overlaps with the batch's other frames come from the ground truth's crop
//! grids ([`scenes::ground_truth::CropGrids`]) instead of being guessed.
//!
//! A crop x_W against a full frame y: NSO(x_W→y) exact, NSO(y→x_W) the grids' estimate with
//! the crop's halo; against its own parent: NSO(x_W→x) = 1 and NSO(x→x_W) the share of x's
//! points inside W, with the halo; two crops in one batch are not supervised against each
//! other.
use rand::Rng;
use scenes::ground_truth::{CropGrids, CropWindow};
use serde::{Deserialize, Serialize};
use tch::{Kind, Tensor};

use crate::data::ImageSet;
use crate::error::{ModelError, Result};

/// How often and how far to crop (part of the training config).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CropAugment {
    /// Probability that an image of a batch is replaced by a crop of its frame.
    pub share: f64,
    /// The smallest crop, in grid rows (its columns keep the frame's aspect ratio); crops
    /// span `min_rows` to all rows but one.
    pub min_rows: u16,
}

/// The crop grids of the training frames, and the frames at twice the input size to crop
/// from.
#[derive(Debug)]
pub struct CropSet {
    /// `(first frame, grids)`: the grids of frames `first..first + grids.names.len()` of the
    /// training set, one entry per ground truth that has them.
    pub parts: Vec<(usize, CropGrids)>,
    /// Every training frame at twice the input size, `[N, 3, 2H, 2W]` `u8`.
    pub images: ImageSet,
}

/// A batch image replaced by a crop: its part, its frame within that part, and the window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Crop {
    part: usize,
    local: u32,
    window: CropWindow,
}

impl CropSet {
    /// The fewest grid rows of any part: the largest crop height every part can give, which
    /// bounds [`CropAugment::min_rows`].
    #[must_use]
    pub fn grid_rows(&self) -> u16 {
        self.parts.iter().map(|(_, g)| g.grid.rows).min().unwrap_or(2)
    }

    /// Checks the grids against the training targets (`names` and the dense NSO matrix
    /// `full`, row-major): every stored pair's full-window overlap must be the target.
    pub fn check(&self, names: &[String], full: &[f32]) -> Result<()> {
        let n = names.len();
        if self.images.len() != n {
            return Err(ModelError::Data(format!(
                "{} crop images for {n} training frames",
                self.images.len()
            )));
        }
        for (first, grids) in &self.parts {
            // Frames of later sets are named `<set>:<frame>` in the training set.
            let own = names.get(*first..*first + grids.names.len()).unwrap_or_default();
            let same = |(a, b): (&String, &String)| a == b || a.split_once(':').is_some_and(|(_, r)| r == b);
            if own.len() != grids.names.len() || !own.iter().zip(&grids.names).all(same) {
                return Err(ModelError::Data(
                    "the crop grids name other frames than their ground truth (recompute them with \
                     `overlap --crop-grid`)"
                        .into(),
                ));
            }
            let whole = CropWindow::full(grids.grid);
            for &(x, y) in &grids.pairs {
                let (gx, gy) = (*first + x as usize, *first + y as usize);
                let (from_grid, target) = (grids.crop_onto(x, &whole, y), f64::from(full[gx * n + gy]));
                // The stored sums are quantized to 1/scale point per cell.
                let tolerance = 1e-4
                    + grids.grid.cells() as f64
                        / (2.0 * f64::from(grids.scale))
                        / f64::from(grids.frame_points(x).max(1));
                let off = (from_grid - target).abs();
                if off.is_nan() || off > tolerance {
                    return Err(ModelError::Data(format!(
                        "the crop grids give NSO({} → {}) = {from_grid:.4} where the ground truth has \
                         {target:.4}: they belong to another computation (recompute them with `overlap \
                         --crop-grid`)",
                        names[gx], names[gy]
                    )));
                }
            }
        }
        Ok(())
    }

    fn part_of(&self, frame: usize) -> Option<(usize, u32)> {
        self.parts.iter().enumerate().find_map(|(p, (first, g))| {
            (frame >= *first && frame < first + g.names.len()).then(|| (p, (frame - first) as u32))
        })
    }

    /// Which images of the batch `frames` become crops, drawn from `rng`.
    pub fn plan(&self, frames: &[i64], augment: &CropAugment, rng: &mut impl Rng) -> Vec<Option<Crop>> {
        frames
            .iter()
            .map(|&f| {
                let (part, local) = self.part_of(f as usize)?;
                if !rng.random_bool(augment.share.clamp(0.0, 1.0)) {
                    return None;
                }
                let grid = self.parts[part].1.grid;
                let top = grid.rows.saturating_sub(1).max(1);
                let rows = rng.random_range(augment.min_rows.clamp(1, top)..=top);
                let cols = ((f64::from(rows) * f64::from(grid.cols) / f64::from(grid.rows)).round() as u16)
                    .clamp(1, grid.cols);
                let row = rng.random_range(0..=grid.rows - rows);
                let col = rng.random_range(0..=grid.cols - cols);
                Some(Crop { part, local, window: CropWindow { row, col, rows, cols } })
            })
            .collect()
    }

    /// `pixels` (`[B, 3, H, W]` floats in [0, 1]) with the planned images replaced by their
    /// crops, cut from the double-size frames and resized to H × W (antialiased bilinear).
    pub fn apply(&self, pixels: &Tensor, frames: &[i64], plan: &[Option<Crop>]) -> Tensor {
        let [_, _, h, w] = pixels.size()[..] else { return pixels.shallow_clone() };
        let (big_h, big_w) = (self.images.pixels.size()[2], self.images.pixels.size()[3]);
        let mut rows: Vec<Tensor> = Vec::with_capacity(frames.len());
        for (b, (&f, crop)) in frames.iter().zip(plan).enumerate() {
            let row = match crop {
                None => pixels.get(b as i64),
                Some(c) => {
                    let grid = self.parts[c.part].1.grid;
                    let (u0, v0, u1, v1) = c.window.pixels(grid, big_w as u32, big_h as u32);
                    let cut = self
                        .images
                        .pixels
                        .get(f)
                        .narrow(1, i64::from(v0), i64::from(v1 - v0))
                        .narrow(2, i64::from(u0), i64::from(u1 - u0))
                        .to_kind(Kind::Float)
                        .unsqueeze(0)
                        / 255.0;
                    cut.internal_upsample_bilinear2d_aa([h, w], false, None, None)
                        .squeeze_dim(0)
                        .clamp(0.0, 1.0)
                        .to_device(pixels.device())
                }
            };
            rows.push(row);
        }
        Tensor::stack(&rows, 0)
    }

    /// The `[B, B]` targets of the batch (row-major, NaN = unsupervised): `full` is the
    /// dense NSO matrix of the `n` training frames.
    pub fn truth(&self, frames: &[i64], plan: &[Option<Crop>], full: &[f32], n: usize) -> Vec<f32> {
        let b = frames.len();
        let mut out = vec![f32::NAN; b * b];
        for a in 0..b {
            for c in 0..b {
                let (x, y) = (frames[a] as usize, frames[c] as usize);
                let known = full[x * n + y];
                out[a * b + c] = match (plan[a], plan[c]) {
                    (None, None) => known,
                    (Some(_), Some(_)) => f32::NAN,
                    _ if x == y => match (plan[a], plan[c]) {
                        // x_W → x, and x → x_W.
                        (Some(_), None) => 1.0,
                        (None, Some(w)) => self.parts[w.part].1.parent_onto_crop(w.local, &w.window) as f32,
                        _ => f32::NAN,
                    },
                    // A pair the ground truth does not know stays unknown; a zero stays zero.
                    _ if !known.is_finite() => f32::NAN,
                    _ if known == 0.0 => 0.0,
                    (Some(w), None) => match self.part_of(y) {
                        Some((p, ly)) if p == w.part => {
                            self.parts[p].1.crop_onto(w.local, &w.window, ly) as f32
                        }
                        _ => f32::NAN,
                    },
                    (None, Some(w)) => match self.part_of(x) {
                        Some((p, lx)) if p == w.part => {
                            self.parts[p].1.onto_crop(lx, w.local, &w.window) as f32
                        }
                        _ => f32::NAN,
                    },
                };
            }
        }
        out
    }
}

impl CropSet {
    /// How much larger the crop shows its frame's surface than the full frame does, both at
    /// the input size: the geometric mean of the vertical and horizontal zooms (as the focal
    /// length √(fx·fy) of `geometry::surface_scale`), from the window's pixels in the
    /// double-size frames that [`CropSet::apply`] cuts.
    fn zoom(&self, crop: &Crop) -> f64 {
        let (big_h, big_w) = (self.images.pixels.size()[2], self.images.pixels.size()[3]);
        let (u0, v0, u1, v1) = crop.window.pixels(self.parts[crop.part].1.grid, big_w as u32, big_h as u32);
        (big_h as f64 / f64::from(v1 - v0) * big_w as f64 / f64::from(u1 - u0)).sqrt()
    }

    /// The `[B, B]` log geometric scales ln s(a→b) of the batch (row-major, NaN = unknown):
    /// `full` is the dense `[n × n]` matrix of the training frames. A crop with zoom z shows
    /// everything z times larger than its parent, so s(x_W→y) = s(x→y)/z, s(y→x_W) =
    /// z·s(y→x), and against its parent s(x_W→x) = 1/z exactly. The first two take the
    /// parent's median magnification for the crop's, whose shared points are a subset of the
    /// parent's. Two crops are not supervised against each other, as in [`CropSet::truth`].
    pub fn log_scales(&self, frames: &[i64], plan: &[Option<Crop>], full: &[f32], n: usize) -> Vec<f32> {
        let b = frames.len();
        let log_zoom: Vec<f32> = plan.iter().map(|c| c.map_or(0.0, |c| self.zoom(&c).ln() as f32)).collect();
        let mut out = vec![f32::NAN; b * b];
        for a in 0..b {
            for c in 0..b {
                let (x, y) = (frames[a] as usize, frames[c] as usize);
                out[a * b + c] = match (plan[a], plan[c]) {
                    (Some(_), Some(_)) => f32::NAN,
                    _ if x == y => log_zoom[c] - log_zoom[a],
                    _ => full[x * n + y] + log_zoom[c] - log_zoom[a],
                };
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use geometry::{CellGrid, CellOverlap, DirectedOverlap};
    use rand::SeedableRng;

    use super::*;

    /// Two frames on a 2×2 grid: b sees a's left half (a→b from a's left cells, found in
    /// b's right cells), and the images at twice an input of 2×2: pixel value = 10·row + col.
    fn set() -> CropSet {
        let grid = CellGrid::new(2, 2).unwrap();
        let overlap = |source: Vec<f64>, target: Vec<f64>| CellOverlap {
            overlap: DirectedOverlap { weighted: source.iter().sum(), hits: 1, points: 8 },
            source,
            target,
        };
        let grids = CropGrids::new(
            grid,
            vec!["a".into(), "b".into()],
            vec![(vec![2; 4], vec![0.0; 16]), (vec![2; 4], vec![0.0; 16])],
            vec![
                ((0, 1), overlap(vec![2.0, 0.0, 1.0, 0.0], vec![0.0, 2.0, 0.0, 1.0])),
                ((1, 0), overlap(vec![0.0, 1.0, 0.0, 2.0], vec![1.0, 0.0, 2.0, 0.0])),
            ],
        )
        .unwrap();
        let pixels: Vec<u8> =
            (0..2).flat_map(|_| (0..3).flat_map(|_| (0..16).map(|i| (10 * (i / 4) + i % 4) as u8))).collect();
        let images = ImageSet {
            names: vec!["a".into(), "b".into()],
            pixels: Tensor::from_slice(&pixels).view([2, 3, 4, 4]),
        };
        CropSet { parts: vec![(0, grids)], images }
    }

    #[test]
    fn batch_targets_of_crops_follow_the_grids_worked_by_hand() {
        let set = set();
        // NSO(a→b) = 3/8, NSO(b→a) = 3/8 in the dense matrix.
        let full = [1.0, 0.375, 0.375, 1.0];
        set.check(&["a".into(), "b".into()], &full).unwrap();
        assert!(
            set.check(&["a".into(), "b".into()], &[1.0, 0.5, 0.375, 1.0]).is_err(),
            "another ground truth"
        );
        let left = CropWindow { row: 0, col: 0, rows: 2, cols: 1 };
        let plan = [Some(Crop { part: 0, local: 0, window: left }), None, None];
        let truth = set.truth(&[0, 1, 0], &plan, &full, 2);
        let at = |i: usize, j: usize| truth[i * 3 + j];
        // a_left → b: (2 + 1) / 4 points; b → a_left: target(b→a) over a's left cells / 8.
        assert_eq!((at(0, 1), at(1, 0)), (0.75, 3.0 / 8.0));
        // a_left against its parent a: 1, and a → a_left = 4 of a's 8 points.
        assert_eq!((at(0, 2), at(2, 0)), (1.0, 0.5));
        assert_eq!((at(1, 2), at(2, 1)), (0.375, 0.375), "full frames keep their targets");
        let two = set.truth(
            &[0, 1],
            &[Some(Crop { part: 0, local: 0, window: left }), Some(Crop { part: 0, local: 1, window: left })],
            &full,
            2,
        );
        assert!(two[1].is_nan() && two[2].is_nan(), "two crops are not supervised against each other");
    }

    #[test]
    fn batch_log_scales_of_crops_shift_by_their_zoom() {
        let set = set();
        let nan = f32::NAN;
        // ln s(a→b) = 0.2, ln s(b→a) = −0.1.
        let full = [0.0, 0.2, -0.1, 0.0];
        // The left column of a 2×2 grid: 2 of 4 columns, all rows of the 4×4 frames, so the
        // zoom is √(1 · 2).
        let left = CropWindow { row: 0, col: 0, rows: 2, cols: 1 };
        let cell = CropWindow { row: 1, col: 1, rows: 1, cols: 1 };
        let plan = [
            Some(Crop { part: 0, local: 0, window: left }),
            None,
            None,
            Some(Crop { part: 0, local: 1, window: cell }),
        ];
        let got = set.log_scales(&[0, 1, 0, 1], &plan, &full, 2);
        // Two crops, and a crop with itself, are unsupervised.
        let ln_zoom = 2f32.sqrt().ln();
        let expected = [
            [nan, 0.2 - ln_zoom, -ln_zoom, nan],
            [-0.1 + ln_zoom, 0.0, -0.1, 2f32.ln()],
            [ln_zoom, 0.2, 0.0, 0.2 + 2f32.ln()],
            [nan, -2f32.ln(), -0.1 - 2f32.ln(), nan],
        ];
        for (g, e) in got.iter().zip(expected.as_flattened()) {
            assert!((g.is_nan() && e.is_nan()) || (g - e).abs() < 1e-6, "{got:?}");
        }
    }

    #[test]
    fn crops_are_cut_from_the_double_size_frames_and_plans_repeat_from_the_seed() {
        let set = set();
        let pixels = Tensor::zeros([2, 3, 2, 2], (Kind::Float, tch::Device::Cpu));
        let window = CropWindow { row: 1, col: 0, rows: 1, cols: 1 };
        let out = set.apply(&pixels, &[1, 0], &[Some(Crop { part: 0, local: 1, window }), None]);
        // Cell (1, 0) of a 4×4 image is rows 2–3, columns 0–1: exactly the input's 2×2.
        let got: Vec<f32> = Vec::try_from(out.get(0).get(0).flatten(0, -1) * 255.0).unwrap();
        assert_eq!(got.iter().map(|v| v.round() as u8).collect::<Vec<_>>(), vec![20, 21, 30, 31]);
        assert_eq!(f64::try_from(out.get(1).abs().sum(Kind::Float)).unwrap(), 0.0, "other images untouched");
        let augment = CropAugment { share: 0.5, min_rows: 1 };
        let draw =
            |seed| set.plan(&[0, 1, 0, 1, 0, 1], &augment, &mut rand_chacha::ChaCha8Rng::seed_from_u64(seed));
        assert_eq!(draw(3), draw(3));
        let many: Vec<Option<Crop>> = (0..50).flat_map(draw).collect();
        assert!(many
            .iter()
            .flatten()
            .all(|c| c.window.fits(CellGrid::new(2, 2).unwrap()) && c.window.rows == 1));
        let share = many.iter().filter(|c| c.is_some()).count() as f64 / many.len() as f64;
        assert!((0.35..0.65).contains(&share), "{share}");
    }
}
