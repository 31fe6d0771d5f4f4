//! Exact pruning of pairs that cannot overlap: where a cloud lies, coarsely, as its
//! bounding box and the cells of a grid that its points occupy.
//!
//! A point p and a point q within distance r ≤ c of each other lie in grid cells (of side c)
//! that differ by at most one along every axis. So when no cell of x's points is a cell of
//! y's points or one of their 26 neighbours, no point of x has a point of y within r, and
//! NSO(x→y) is exactly 0 without a search.

use crate::Point3;

/// The grid cells (and bounding box) of a cloud's points.
#[derive(Debug, Clone, PartialEq)]
pub struct Footprint {
    cell: f32,
    /// Bounding box of the points themselves (never dilated); `min > max` when empty.
    min: Point3,
    max: Point3,
    /// Sorted, distinct cell keys ([`cell_key`]).
    cells: Vec<u64>,
    /// Whether `cells` also holds every neighbour of an occupied cell.
    dilated: bool,
}

/// Cell coordinates are clamped to 21 bits each (±2²⁰ cells). Clamping is monotone and moves
/// neighbouring coordinates at most as far apart as they were, so it can only merge cells,
/// never separate neighbours: pruning stays exact for any coordinates.
const CELL_RANGE: i64 = 1 << 20;

#[inline]
fn cell_coordinates(p: &Point3, cell: f32) -> [i64; 3] {
    std::array::from_fn(|k| ((p[k] / cell).floor() as i64).clamp(-CELL_RANGE, CELL_RANGE - 1))
}

#[inline]
fn cell_key(c: [i64; 3]) -> u64 {
    let bits = |x: i64| (x + CELL_RANGE) as u64 & 0x1f_ffff;
    bits(c[0]) << 42 | bits(c[1]) << 21 | bits(c[2])
}

impl Footprint {
    /// The footprint of `points` on a grid of side `cell`.
    ///
    /// # Panics
    /// If `cell` is not positive and finite.
    pub fn of<'a>(points: impl IntoIterator<Item = &'a Point3>, cell: f32) -> Self {
        assert!(cell.is_finite() && cell > 0.0, "footprint cell must be positive, got {cell}");
        let (mut min, mut max) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
        let mut cells: Vec<u64> = points
            .into_iter()
            .map(|p| {
                for k in 0..3 {
                    min[k] = min[k].min(p[k]);
                    max[k] = max[k].max(p[k]);
                }
                cell_key(cell_coordinates(p, cell))
            })
            .collect();
        cells.sort_unstable();
        cells.dedup();
        cells.shrink_to_fit();
        Self { cell, min, max, cells, dilated: false }
    }

    /// The same footprint with every neighbour of an occupied cell added: what a *searched*
    /// cloud keeps, so that [`Footprint::may_reach`] needs one lookup per cell of the other.
    #[must_use]
    pub fn dilated(&self) -> Self {
        if self.dilated {
            return self.clone();
        }
        let bits = |key: u64, shift: u32| ((key >> shift) & 0x1f_ffff) as i64 - CELL_RANGE;
        let mut cells = Vec::with_capacity(self.cells.len() * 9);
        for &key in &self.cells {
            let c = [bits(key, 42), bits(key, 21), bits(key, 0)];
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        let n =
                            [c[0] + dx, c[1] + dy, c[2] + dz].map(|x| x.clamp(-CELL_RANGE, CELL_RANGE - 1));
                        cells.push(cell_key(n));
                    }
                }
            }
        }
        cells.sort_unstable();
        cells.dedup();
        cells.shrink_to_fit();
        Self { cell: self.cell, min: self.min, max: self.max, cells, dilated: true }
    }

    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    /// Side of the grid's cells.
    pub fn cell(&self) -> f32 {
        self.cell
    }

    /// Bytes held on the heap.
    pub fn heap_bytes(&self) -> usize {
        self.cells.capacity() * 8
    }

    /// Whether some point of this footprint's cloud may have a point of `target`'s cloud
    /// within `radius`. `false` is a proof that none has: the bounding boxes grown by the
    /// radius are disjoint, or no occupied cell of this cloud is (next to) one of `target`'s.
    ///
    /// `radius` is the largest search radius of this cloud's points. The cell test needs
    /// r ≤ cell; above it only the bounding boxes can prove a pair apart.
    ///
    /// # Panics
    /// If `target` is not [`dilated`](Footprint::dilated) or the grids differ.
    pub fn may_reach(&self, target: &Footprint, radius: f32) -> bool {
        assert!(target.dilated, "the searched footprint must be dilated");
        assert!(self.cell == target.cell, "footprints on different grids");
        if self.is_empty() || target.is_empty() {
            return false;
        }
        // Grown by twice the radius: far more than the single-precision rounding of a distance.
        let reach = 2.0 * radius;
        if (0..3).any(|k| self.min[k] - reach > target.max[k] || target.min[k] - reach > self.max[k]) {
            return false;
        }
        radius > self.cell || self.cells.iter().any(|c| target.cells.binary_search(c).is_ok())
    }
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};

    use super::*;
    use crate::neighbours::{squared_distance, BruteForce, NeighbourIndex};

    #[test]
    fn a_pruned_pair_never_has_a_neighbour_within_the_radius() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let (mut pruned, mut kept) = (0, 0);
        for trial in 0..400 {
            let radius = rng.random_range(0.01..0.2f32);
            let cell = radius * rng.random_range(1.0..5.0f32);
            let cloud = |rng: &mut rand_chacha::ChaCha8Rng, centre: [f32; 3]| -> Vec<Point3> {
                (0..rng.random_range(1..60))
                    .map(|_| std::array::from_fn(|k| centre[k] + rng.random_range(-0.3..0.3f32)))
                    .collect()
            };
            let gap = rng.random_range(0.0..1.2f32);
            let x = cloud(&mut rng, [0.0, 0.0, 0.0]);
            let y = cloud(&mut rng, [gap, 0.3 * gap, -(trial as f32 % 3.0) * 0.1]);
            let truth =
                x.iter().any(|p| BruteForce { points: &y }.nearest_within(p, radius * radius).is_some());
            let may = Footprint::of(&x, cell).may_reach(&Footprint::of(&y, cell).dilated(), radius);
            assert!(may || !truth, "trial {trial}: pruned a pair with a neighbour");
            if may {
                kept += 1;
            } else {
                pruned += 1;
            }
            // The closest pair of points decides; cells may keep a pair that is slightly apart.
            let closest = x
                .iter()
                .flat_map(|p| y.iter().map(move |q| squared_distance(p, q).sqrt()))
                .fold(f32::INFINITY, f32::min);
            if closest > 2.0 * cell * 3f32.sqrt() {
                assert!(!may, "trial {trial}: clouds {closest} apart were not pruned (cell {cell})");
            }
        }
        assert!(pruned > 50 && kept > 50, "pruned {pruned}, kept {kept}");
    }

    #[test]
    fn empty_and_far_clouds_are_pruned_and_clamped_coordinates_stay_exact() {
        let cell = 0.2;
        let here = Footprint::of(&[[0.0, 0.0, 0.0]], cell);
        assert!(!here.may_reach(&Footprint::of(&[], cell).dilated(), 0.05));
        assert!(!Footprint::of(&[], cell).may_reach(&here.dilated(), 0.05));
        assert!(!here.may_reach(&Footprint::of(&[[5.0, 0.0, 0.0]], cell).dilated(), 0.05));
        assert!(here.may_reach(&Footprint::of(&[[0.04, 0.0, 0.0]], cell).dilated(), 0.05));
        // Beyond ±2²⁰ cells the grid saturates: neighbours out there are still found.
        let far = [1e7f32, -1e7, 3.0];
        let near_far = [1e7f32 + 0.01, -1e7, 3.0];
        assert!(Footprint::of(&[far], cell).may_reach(&Footprint::of(&[near_far], cell).dilated(), 0.05));
    }
}
