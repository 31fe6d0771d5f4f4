//! NSO accounted per cell of a coarse image grid, so that the overlap of any grid-aligned
//! crop of a frame follows from sums over its cells (zoom and crop augmentation with exact
//! ground truth).
//!
//! For a directed pair x→y, [`CellOverlap::source`] holds, per cell c of x, the summed
//! weights of x's points in c that have a neighbour in y; [`CellOverlap::target`] holds, per
//! cell d of y, the summed weights of x's points whose nearest neighbour in y lies in d.
//! For a window W of x (a set of cells) and a window V of y:
//! - NSO(x_W→y) = Σ_{c∈W} source[c] / Σ_{c∈W} points_x[c]: exact, since x_W's points are x's
//!   points in W and each keeps its nearest neighbour in y;
//! - NSO(x→y_V) ≥ Σ_{d∈V} target[d] / points_x, a lower bound: a point whose nearest
//!   neighbour in y lies outside V may still have another one within the radius inside V.
//!   The gap is confined to points within a radius of V's border.
use serde::{Deserialize, Serialize};

use crate::camera::Camera;
use crate::cloud::SurfaceCloud;
use crate::depth::DepthMap;
use crate::error::{GeometryError, Result};
use crate::nso::DirectedOverlap;
use crate::radius::Radius;

/// A grid of `rows` × `cols` cells over an image of any size: pixel (u, v) of a W × H image
/// lies in cell (⌊v·rows/H⌋, ⌊u·cols/W⌋), numbered row-major.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct CellGrid {
    pub rows: u16,
    pub cols: u16,
}

impl CellGrid {
    /// The grid of a 16 × 20 layout: 30 × 32-pixel cells on a 640 × 480 frame, where
    /// windows of h × round(1.25·h) cells keep the frame's aspect ratio within 4%.
    pub const DEFAULT: CellGrid = CellGrid { rows: 16, cols: 20 };

    pub fn new(rows: u16, cols: u16) -> Result<Self> {
        if rows == 0 || cols == 0 {
            return Err(GeometryError::InvalidParameter(format!(
                "a cell grid needs at least one row and column, got {rows}×{cols}"
            )));
        }
        Ok(Self { rows, cols })
    }

    /// The fewest pixels a cell may have a side ([`CellGrid::fits`]): below it a cell holds a
    /// handful of pixels, and the grids' size (rows × cols squared per pair) explodes for nothing.
    pub const MIN_CELL_PIXELS: u32 = 4;

    /// Whether the grid's cells are at least [`CellGrid::MIN_CELL_PIXELS`] a side on a
    /// `width` × `height` image; the sentence that says why not, and the finest grid that fits.
    pub fn fits(&self, width: u32, height: u32) -> std::result::Result<(), String> {
        let min = Self::MIN_CELL_PIXELS;
        if u32::from(self.rows) * min > height || u32::from(self.cols) * min > width {
            return Err(format!(
                "--crop-grid {}x{} is too fine for {width}×{height} frames: cells must be at least \
                 {min} pixels a side (at most {}x{} here)",
                self.rows,
                self.cols,
                height / min,
                width / min
            ));
        }
        Ok(())
    }

    /// How many cells the grid has.
    pub fn cells(&self) -> usize {
        self.rows as usize * self.cols as usize
    }

    /// The cell of row-major pixel `pixel` of a `width` × `height` image.
    #[inline]
    pub fn cell_of(&self, pixel: u32, width: u32, height: u32) -> usize {
        let (u, v) = ((pixel % width) as u64, (pixel / width) as u64);
        let row = (v * self.rows as u64 / height as u64) as usize;
        let col = (u * self.cols as u64 / width as u64) as usize;
        row * self.cols as usize + col
    }

    /// The pixel rows (or columns, with `cols` and the width) `[start, end)` that cells
    /// `first..first + count` of `cells` cover on an image side of `length` pixels: the
    /// pixels whose cell index falls in the range.
    pub fn pixel_span(cells: u16, first: u16, count: u16, length: u32) -> (u32, u32) {
        // Pixel p is in cell ⌊p·cells/length⌋, so cell k starts at ⌈k·length/cells⌉.
        let start = |k: u16| (k as u64 * length as u64).div_ceil(cells as u64) as u32;
        (start(first), start(first + count))
    }

    /// How many of `cloud`'s points lie in each cell (the cloud came from a `width` ×
    /// `height` depth map).
    pub fn counts(&self, cloud: &SurfaceCloud, width: u32, height: u32) -> Result<Vec<u32>> {
        check_pixels(cloud, width, height)?;
        let mut counts = vec![0u32; self.cells()];
        for &p in &cloud.pixels {
            counts[self.cell_of(p, width, height)] += 1;
        }
        Ok(counts)
    }
}

impl CellGrid {
    /// Per side (in this order: up, down, left, right) and cell, the share of `cloud`'s points in
    /// the cell whose neighbourhood of `radius` reaches across that side onto the surface of
    /// the next cell: the pixel straight across the side, within the point's radius in pixels
    /// (f·r/z) of it, holds a point within the radius in 3D. `[4 × cells]`, side-major.
    ///
    /// This is the halo of a crop: a window's NSO from the other side counts the points
    /// whose nearest neighbour lies inside it, and the shares estimate how many more have
    /// another neighbour across the window's border (see [`crate::cells`]).
    pub fn halo_shares(
        &self,
        depth: &DepthMap,
        camera: &Camera,
        cloud: &SurfaceCloud,
        radius: Radius,
    ) -> Result<Vec<f32>> {
        let (w, h) = (camera.width, camera.height);
        depth.check_size(w, h)?;
        check_pixels(cloud, w, h)?;
        let k = camera.intrinsics;
        let point = |u: u32, v: u32| depth.get(u, v).map(|z| camera.back_project_pixel(u, v, z as f64));
        let cells = self.cells();
        let mut reach = vec![0u32; 4 * cells];
        let mut counts = vec![0u32; cells];
        for &p in &cloud.pixels {
            let (u, v) = (p % w, p / w);
            let cell = self.cell_of(p, w, h);
            counts[cell] += 1;
            let Some(here) = point(u, v) else { continue };
            let r = radius.at_depth(here.z as f32) as f64;
            let (row, col) = ((cell / self.cols as usize) as u16, (cell % self.cols as usize) as u16);
            let (top, bottom) = CellGrid::pixel_span(self.rows, row, 1, h);
            let (left, right) = CellGrid::pixel_span(self.cols, col, 1, w);
            // The pixel across each side, and the pixel distance from this point's centre to it.
            let across = [
                (row > 0).then(|| (u, top.wrapping_sub(1), (v - top) as f64 + 0.5, k.fy)),
                (row + 1 < self.rows).then(|| (u, bottom, (bottom - v) as f64 - 0.5, k.fy)),
                (col > 0).then(|| (left.wrapping_sub(1), v, (u - left) as f64 + 0.5, k.fx)),
                (col + 1 < self.cols).then(|| (right, v, (right - u) as f64 - 0.5, k.fx)),
            ];
            for (side, a) in across.iter().enumerate() {
                let Some((au, av, gap, focal)) = *a else { continue };
                if gap > focal * r / here.z || au >= w || av >= h {
                    continue;
                }
                if point(au, av).is_some_and(|q| (q - here).norm() <= r) {
                    reach[side * cells + cell] += 1;
                }
            }
        }
        Ok(reach
            .iter()
            .enumerate()
            .map(|(i, &n)| match counts[i % cells] {
                0 => 0.0,
                c => n as f32 / c as f32,
            })
            .collect())
    }
}

/// A cloud's pixels must name pixels of its image.
pub(crate) fn check_pixels(cloud: &SurfaceCloud, width: u32, height: u32) -> Result<()> {
    check_pixel_list(&cloud.pixels, cloud.len(), width, height)
}

/// `pixels` must be one per point of a cloud of `points` points, each inside the `width` ×
/// `height` image.
pub(crate) fn check_pixel_list(pixels: &[u32], points: usize, width: u32, height: u32) -> Result<()> {
    let size = width as u64 * height as u64;
    if pixels.len() != points || pixels.iter().any(|&p| p as u64 >= size) || size == 0 {
        return Err(GeometryError::InvalidParameter(format!(
            "per-cell overlaps need a cloud built from a {width}×{height} depth map (each point's pixel)"
        )));
    }
    Ok(())
}

/// NSO(x→y) with its per-cell accounting (see the module documentation).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct CellOverlap {
    pub overlap: DirectedOverlap,
    /// Per cell of x: Σ weights of its points with a neighbour in y.
    pub source: Vec<f64>,
    /// Per cell of y: Σ weights of x's points whose nearest neighbour in y lies there.
    pub target: Vec<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_grid_fits_where_its_cells_are_four_pixels_a_side() {
        assert!(CellGrid::DEFAULT.fits(80, 64).is_ok());
        let err = CellGrid::DEFAULT.fits(79, 64).unwrap_err();
        assert!(err.contains("16x20 is too fine for 79×64") && err.contains("at most 16x19 here"), "{err}");
        assert!(CellGrid::DEFAULT.fits(640, 63).is_err());
    }

    #[test]
    fn cells_partition_the_image_and_spans_match_cell_of() {
        let grid = CellGrid::DEFAULT;
        for (w, h) in [(640u32, 480u32), (641, 479), (20, 16), (37, 23)] {
            let mut seen = vec![0usize; grid.cells()];
            for p in 0..w * h {
                let cell = grid.cell_of(p, w, h);
                seen[cell] += 1;
                let (row, col) = (cell / grid.cols as usize, cell % grid.cols as usize);
                let (r0, r1) = CellGrid::pixel_span(grid.rows, row as u16, 1, h);
                let (c0, c1) = CellGrid::pixel_span(grid.cols, col as u16, 1, w);
                let (u, v) = (p % w, p / w);
                assert!((r0..r1).contains(&v) && (c0..c1).contains(&u), "{w}×{h} pixel ({u}, {v})");
            }
            assert!(seen.iter().all(|&n| n > 0), "{w}×{h}: every cell holds pixels");
            assert_eq!(seen.iter().sum::<usize>(), (w * h) as usize);
        }
        assert_eq!(CellGrid::pixel_span(16, 0, 16, 480), (0, 480));
        assert_eq!(CellGrid::pixel_span(20, 5, 10, 640), (160, 480));
        assert!(CellGrid::new(0, 3).is_err());
    }
}
