//! Fixed-radius nearest-neighbour search over a point cloud: a k-d tree, a hashed voxel
//! grid, and a brute-force scan that serves as the reference in tests.
//!
//! `boxoverlap bench overlap` measures them against each other; the k-d tree wins at both
//! 5,000 sampled points and full resolution, so the overlap job uses it.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

use crate::Point3;

/// The nearest point of a cloud within a radius.
pub trait NeighbourIndex: Sync {
    /// Index of the nearest point whose squared distance to `query` is ≤ `radius_sq`.
    fn nearest_within(&self, query: &Point3, radius_sq: f32) -> Option<u32>;
}

#[inline]
fn squared_distance(a: &Point3, b: &Point3) -> f32 {
    let (dx, dy, dz) = (a[0] - b[0], a[1] - b[1], a[2] - b[2]);
    dx * dx + dy * dy + dz * dz
}

/// O(N) scan per query; the independent reference for the indexes below.
#[derive(Debug, Clone, Copy)]
pub struct BruteForce<'a> {
    pub points: &'a [Point3],
}

impl NeighbourIndex for BruteForce<'_> {
    fn nearest_within(&self, query: &Point3, radius_sq: f32) -> Option<u32> {
        let mut best = (f32::INFINITY, None);
        for (i, p) in self.points.iter().enumerate() {
            let d = squared_distance(query, p);
            if d <= radius_sq && d < best.0 {
                best = (d, Some(i as u32));
            }
        }
        best.1
    }
}

/// The axis-aligned bounding box of a cloud; queries farther than the radius from it are
/// answered without touching the index (most points of a low-overlap pair).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Bounds {
    min: Point3,
    max: Point3,
}

impl Bounds {
    fn of(points: &[Point3]) -> Self {
        points.iter().fold(Self { min: [f32::INFINITY; 3], max: [f32::NEG_INFINITY; 3] }, |b, p| Self {
            min: std::array::from_fn(|k| b.min[k].min(p[k])),
            max: std::array::from_fn(|k| b.max[k].max(p[k])),
        })
    }

    fn of_indexed(points: &[Point3], order: &[u32]) -> Self {
        order.iter().fold(Self { min: [f32::INFINITY; 3], max: [f32::NEG_INFINITY; 3] }, |b, &i| {
            let p = &points[i as usize];
            Self { min: std::array::from_fn(|k| b.min[k].min(p[k])), max: std::array::from_fn(|k| b.max[k].max(p[k])) }
        })
    }

    #[inline]
    fn squared_distance(&self, q: &Point3) -> f32 {
        (0..3).map(|k| (self.min[k] - q[k]).max(q[k] - self.max[k]).max(0.0).powi(2)).sum()
    }
}

/// A static, balanced k-d tree searched only within the radius: a subtree whose bounding
/// box is farther than the best distance so far (initially the radius) is never visited.
/// Boxes, not split planes, bound the search because surface points fill thin slabs: a box
/// rules out whole subtrees that a split plane would not.
///
/// Points are stored reordered so every subtree is a contiguous slice: node `k` (heap
/// order, children `2k+1`, `2k+2`) covers `points[lo..hi]`, split at `mid = (lo + hi) / 2`
/// on `nodes[k].axis`; subtrees of at most [`LEAF`] points are leaves.
#[derive(Debug, Clone)]
pub struct KdTree {
    points: Vec<Point3>,
    original: Vec<u32>,
    nodes: Vec<Node>,
}

#[derive(Debug, Clone, Copy)]
struct Node {
    bounds: Bounds,
    axis: u8,
}

/// Subtrees of at most this many points are scanned linearly.
const LEAF: usize = 12;

impl KdTree {
    pub fn build(points: &[Point3]) -> Self {
        let mut order: Vec<u32> = (0..points.len() as u32).collect();
        let mut built = Vec::new();
        partition(points, &mut order, 0, &mut built);
        let empty = Node { bounds: Bounds::of(&[]), axis: 0 };
        let mut nodes = vec![empty; built.iter().map(|(k, _)| k + 1).max().unwrap_or(0)];
        for (k, node) in built {
            nodes[k] = node;
        }
        Self { points: order.iter().map(|&i| points[i as usize]).collect(), original: order, nodes }
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    fn search(&self, node: usize, lo: usize, hi: usize, q: &Point3, best: &mut (f32, u32)) {
        let Node { bounds, axis } = &self.nodes[node];
        if bounds.squared_distance(q) > best.0 {
            return;
        }
        if hi - lo <= LEAF {
            for j in lo..hi {
                let d = squared_distance(q, &self.points[j]);
                if d <= best.0 {
                    *best = (d, j as u32);
                }
            }
            return;
        }
        let mid = (lo + hi) / 2;
        // The near child first, so the far one is usually pruned by its box.
        let split = self.points[mid][*axis as usize];
        if q[*axis as usize] < split {
            self.search(2 * node + 1, lo, mid, q, best);
            self.search(2 * node + 2, mid, hi, q, best);
        } else {
            self.search(2 * node + 2, mid, hi, q, best);
            self.search(2 * node + 1, lo, mid, q, best);
        }
    }
}

/// Records the node covering `order` and splits it at its median along the axis of largest
/// spread, recursively; large halves are built in parallel.
fn partition(points: &[Point3], order: &mut [u32], node: usize, built: &mut Vec<(usize, Node)>) {
    let bounds = Bounds::of_indexed(points, order);
    let spread = |a: usize| bounds.max[a] - bounds.min[a];
    let axis = (0..3).max_by(|&a, &c| spread(a).total_cmp(&spread(c))).unwrap_or(0);
    built.push((node, Node { bounds, axis: axis as u8 }));
    if order.len() <= LEAF {
        return;
    }
    let mid = order.len() / 2;
    order.select_nth_unstable_by(mid, |&i, &j| points[i as usize][axis].total_cmp(&points[j as usize][axis]));
    let (left, right) = order.split_at_mut(mid);
    if left.len() > 50_000 {
        let mut right_built = Vec::new();
        rayon::join(
            || partition(points, left, 2 * node + 1, built),
            || partition(points, right, 2 * node + 2, &mut right_built),
        );
        built.extend(right_built);
    } else {
        partition(points, left, 2 * node + 1, built);
        partition(points, right, 2 * node + 2, built);
    }
}

impl NeighbourIndex for KdTree {
    fn nearest_within(&self, query: &Point3, radius_sq: f32) -> Option<u32> {
        if self.points.is_empty() {
            return None;
        }
        let mut best = (radius_sq, u32::MAX);
        self.search(0, 0, self.points.len(), query, &mut best);
        (best.1 != u32::MAX).then(|| self.original[best.1 as usize])
    }
}

/// Points bucketed into cubic cells of side `cell` (≥ the query radius), so a query visits
/// at most the 27 cells around it. Points are stored sorted by cell, each cell a slice.
#[derive(Debug)]
pub struct VoxelGrid {
    cell: f32,
    points: Vec<Point3>,
    original: Vec<u32>,
    cells: HashMap<u64, (u32, u32), BuildHasherDefault<CellHasher>>,
}

impl VoxelGrid {
    /// Builds a grid whose cells are `cell` wide; queries must use radius ≤ `cell`.
    pub fn build(points: &[Point3], cell: f32) -> Self {
        assert!(cell > 0.0 && cell.is_finite(), "voxel size must be positive");
        let mut keyed: Vec<(u64, u32)> =
            points.iter().enumerate().map(|(i, p)| (cell_key(cell_of(p, cell)), i as u32)).collect();
        keyed.sort_unstable();
        let mut cells = HashMap::with_capacity_and_hasher(keyed.len() / 8, Default::default());
        let mut start = 0;
        while start < keyed.len() {
            let key = keyed[start].0;
            let end = start + keyed[start..].iter().take_while(|(k, _)| *k == key).count();
            cells.insert(key, (start as u32, end as u32));
            start = end;
        }
        let original: Vec<u32> = keyed.iter().map(|(_, i)| *i).collect();
        let points = original.iter().map(|&i| points[i as usize]).collect();
        Self { cell, points, original, cells }
    }
}

impl NeighbourIndex for VoxelGrid {
    fn nearest_within(&self, query: &Point3, radius_sq: f32) -> Option<u32> {
        debug_assert!(radius_sq <= self.cell * self.cell * 1.0001, "radius larger than the voxel size");
        let c = cell_of(query, self.cell);
        let mut best = (f32::INFINITY, None);
        for dz in -1..=1 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let Some(&(s, e)) = self.cells.get(&cell_key([c[0] + dx, c[1] + dy, c[2] + dz])) else {
                        continue;
                    };
                    for j in s..e {
                        let d = squared_distance(query, &self.points[j as usize]);
                        if d <= radius_sq && d < best.0 {
                            best = (d, Some(j));
                        }
                    }
                }
            }
        }
        best.1.map(|j| self.original[j as usize])
    }
}

#[inline]
fn cell_of(p: &Point3, cell: f32) -> [i32; 3] {
    [(p[0] / cell).floor() as i32, (p[1] / cell).floor() as i32, (p[2] / cell).floor() as i32]
}

/// Packs three 21-bit cell coordinates (±10⁶ cells) into one key.
#[inline]
fn cell_key(c: [i32; 3]) -> u64 {
    const MASK: u64 = (1 << 21) - 1;
    ((c[0] as u64 & MASK) << 42) | ((c[1] as u64 & MASK) << 21) | (c[2] as u64 & MASK)
}

/// A multiplicative hash for already well-mixed integer keys (SipHash is 5× slower here).
#[derive(Debug, Default, Clone, Copy)]
pub struct CellHasher(u64);

impl Hasher for CellHasher {
    fn finish(&self) -> u64 {
        self.0
    }

    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0 ^ b as u64).wrapping_mul(0x100_0000_01b3);
        }
    }

    fn write_u64(&mut self, key: u64) {
        self.0 = (key ^ (key >> 29)).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    }
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};

    use super::*;

    #[test]
    fn kd_tree_and_voxel_grid_agree_with_brute_force() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut cloud = |n: usize| -> Vec<Point3> {
            (0..n).map(|_| [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(0.0..0.5)]).collect()
        };
        let points = cloud(3000);
        let queries = cloud(2000);
        let radius = 0.05f32;
        let brute = BruteForce { points: &points };
        let tree = KdTree::build(&points);
        let grid = VoxelGrid::build(&points, radius);
        let mut hits = 0;
        for q in &queries {
            let want = brute.nearest_within(q, radius * radius);
            assert_eq!(tree.nearest_within(q, radius * radius), want);
            assert_eq!(grid.nearest_within(q, radius * radius), want);
            hits += want.is_some() as usize;
        }
        assert!(hits > 200 && hits < 1900, "test cloud should have both hits and misses: {hits}");
        assert_eq!(KdTree::build(&[]).nearest_within(&[0.0; 3], 1.0), None);
    }

    #[test]
    fn large_trees_built_in_parallel_agree_with_brute_force() {
        // Above 100,000 points the halves are partitioned on separate threads.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let points: Vec<Point3> =
            (0..150_000).map(|_| [rng.random_range(0.0..4.0), rng.random_range(0.0..3.0), rng.random::<f32>() * 0.2]).collect();
        let tree = KdTree::build(&points);
        let brute = BruteForce { points: &points };
        for _ in 0..300 {
            let q = [rng.random_range(-0.1..4.1), rng.random_range(-0.1..3.1), rng.random_range(-0.1..0.3)];
            assert_eq!(tree.nearest_within(&q, 0.0004), brute.nearest_within(&q, 0.0004));
        }
        // Duplicated coordinates (a flat wall) must not break the median split.
        let wall: Vec<Point3> = (0..5000).map(|i| [(i % 100) as f32 * 0.01, 0.0, (i / 100) as f32 * 0.01]).collect();
        let tree = KdTree::build(&wall);
        for (i, p) in wall.iter().enumerate().step_by(37) {
            assert_eq!(tree.nearest_within(p, 1e-8), Some(i as u32));
        }
    }
}
