//! Fixed-radius nearest-neighbour search over a point cloud: a k-d tree, a hashed voxel
//! grid, and a brute-force scan that serves as the reference in tests.
//!
//! `boxoverlap bench overlap` measures them against each other; the k-d tree wins at both
//! 5,000 sampled points and full resolution, so the overlap job uses it.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

use crate::camera::Camera;
use crate::pose::Pose;
use crate::Point3;

/// The nearest point of a cloud within a radius.
pub trait NeighbourIndex: Sync {
    /// Index of the nearest point whose squared distance to `query` is ≤ `radius_sq`.
    fn nearest_within(&self, query: &Point3, radius_sq: f32) -> Option<u32>;

    /// The same answer, for a query that is usually close to the previous one: `hint` is
    /// per-caller state (start with `u32::MAX`) that an index may use to bound its search.
    fn nearest_within_hinted(&self, query: &Point3, radius_sq: f32, hint: &mut u32) -> Option<u32> {
        let _ = hint;
        self.nearest_within(query, radius_sq)
    }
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
    fn empty() -> Self {
        Self { min: [f32::INFINITY; 3], max: [f32::NEG_INFINITY; 3] }
    }

    #[inline]
    fn including(self, p: &Point3) -> Self {
        Self {
            min: std::array::from_fn(|k| self.min[k].min(p[k])),
            max: std::array::from_fn(|k| self.max[k].max(p[k])),
        }
    }

    /// Whether the ball of squared radius `r2` around `q` lies inside the box.
    #[inline]
    fn holds_ball(&self, q: &Point3, r2: f32) -> bool {
        (0..3).all(|k| {
            let (a, b) = (q[k] - self.min[k], self.max[k] - q[k]);
            a >= 0.0 && b >= 0.0 && a * a >= r2 && b * b >= r2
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
/// Points are stored reordered so every subtree is a contiguous slice; node `k` (heap
/// order, children `2k+1`, `2k+2`) covers `points[lo..hi]`; subtrees of at most [`LEAF`]
/// points are leaves.
#[derive(Debug, Clone)]
pub struct KdTree {
    points: Vec<Point3>,
    original: Vec<u32>,
    nodes: Vec<Node>,
    /// The leaf holding each (reordered) point, where a hinted search starts.
    leaf_of: Vec<u32>,
}

#[derive(Debug, Clone, Copy)]
struct Node {
    /// The box around the node's points.
    bounds: Bounds,
    /// The region of space the node's split planes assign to it (unbounded at the root):
    /// no point outside the node lies inside it.
    cell: Bounds,
    lo: u32,
    hi: u32,
    axis: u8,
}

/// Subtrees of at most this many points are scanned linearly.
const LEAF: usize = 12;

impl KdTree {
    pub fn build(points: &[Point3]) -> Self {
        // Partition (point, index) pairs in place: contiguous, so each level streams memory.
        let mut items: Vec<(Point3, u32)> = points.iter().enumerate().map(|(i, p)| (*p, i as u32)).collect();
        let mut built = Vec::new();
        let everywhere = Bounds { min: [f32::NEG_INFINITY; 3], max: [f32::INFINITY; 3] };
        partition(&mut items, 0, 0, everywhere, &mut built);
        let empty = Node { bounds: Bounds::empty(), cell: Bounds::empty(), lo: 0, hi: 0, axis: 0 };
        let mut nodes = vec![empty; built.iter().map(|(k, _)| k + 1).max().unwrap_or(0)];
        let mut leaf_of = vec![0u32; points.len()];
        for (k, node) in built {
            if (node.hi - node.lo) as usize <= LEAF {
                leaf_of[node.lo as usize..node.hi as usize].fill(k as u32);
            }
            nodes[k] = node;
        }
        let (points, original) = items.into_iter().unzip();
        Self { points, original, nodes, leaf_of }
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Top-down search of the subtree at `node`.
    fn search(&self, node: usize, q: &Point3, best: &mut (f32, u32)) {
        let n = &self.nodes[node];
        if n.bounds.squared_distance(q) > best.0 {
            return;
        }
        let (lo, hi) = (n.lo as usize, n.hi as usize);
        if hi - lo <= LEAF {
            self.scan(lo, hi, q, best);
            return;
        }
        // The near child first, so the far one is usually pruned by its box.
        let split = self.points[(lo + hi) / 2][n.axis as usize];
        let (near, far) = if q[n.axis as usize] < split {
            (2 * node + 1, 2 * node + 2)
        } else {
            (2 * node + 2, 2 * node + 1)
        };
        self.search(near, q, best);
        self.search(far, q, best);
    }

    #[inline]
    fn scan(&self, lo: usize, hi: usize, q: &Point3, best: &mut (f32, u32)) {
        for j in lo..hi {
            let d = squared_distance(q, &self.points[j]);
            if d <= best.0 {
                *best = (d, j as u32);
            }
        }
    }

    /// Bottom-up search from the leaf of `best.1`: scan it, then the siblings of its
    /// ancestors, until the ball of radius √best around `q` lies inside the current node's
    /// cell — nothing outside it can then be closer.
    fn search_from(&self, q: &Point3, best: &mut (f32, u32)) {
        let mut node = self.leaf_of[best.1 as usize] as usize;
        let n = &self.nodes[node];
        self.scan(n.lo as usize, n.hi as usize, q, best);
        while node != 0 {
            if self.nodes[node].cell.holds_ball(q, best.0) {
                return;
            }
            let sibling = if node % 2 == 1 { node + 1 } else { node - 1 };
            self.search(sibling, q, best);
            node = (node - 1) / 2;
        }
    }
}

/// Records the node covering `items` (at offset `lo` of the whole array, inside `cell`) and
/// splits it at its median along the axis of largest spread, recursively; large halves are
/// built in parallel.
fn partition(
    items: &mut [(Point3, u32)],
    node: usize,
    lo: usize,
    cell: Bounds,
    built: &mut Vec<(usize, Node)>,
) {
    let bounds = items.iter().fold(Bounds::empty(), |b, (p, _)| b.including(p));
    let spread = |a: usize| bounds.max[a] - bounds.min[a];
    let axis = (0..3).max_by(|&a, &c| spread(a).total_cmp(&spread(c))).unwrap_or(0);
    let hi = lo + items.len();
    built.push((node, Node { bounds, cell, lo: lo as u32, hi: hi as u32, axis: axis as u8 }));
    if items.len() <= LEAF {
        return;
    }
    let mid = items.len() / 2;
    items.select_nth_unstable_by(mid, |a, b| a.0[axis].total_cmp(&b.0[axis]));
    let split = items[mid].0[axis];
    let (mut left_cell, mut right_cell) = (cell, cell);
    left_cell.max[axis] = split;
    right_cell.min[axis] = split;
    let (left, right) = items.split_at_mut(mid);
    if left.len() > 50_000 {
        let mut right_built = Vec::new();
        rayon::join(
            || partition(left, 2 * node + 1, lo, left_cell, built),
            || partition(right, 2 * node + 2, lo + mid, right_cell, &mut right_built),
        );
        built.extend(right_built);
    } else {
        partition(left, 2 * node + 1, lo, left_cell, built);
        partition(right, 2 * node + 2, lo + mid, right_cell, built);
    }
}

impl NeighbourIndex for KdTree {
    fn nearest_within(&self, query: &Point3, radius_sq: f32) -> Option<u32> {
        let mut hint = u32::MAX;
        self.nearest_within_hinted(query, radius_sq, &mut hint)
    }

    /// Queries in image order land next to each other's nearest neighbours: when the
    /// previous answer is within the radius, the search starts from its leaf and climbs
    /// only as far as needed. Still exact: every other point lies in a subtree that is
    /// searched or provably farther than a point already found.
    fn nearest_within_hinted(&self, query: &Point3, radius_sq: f32, hint: &mut u32) -> Option<u32> {
        if self.points.is_empty() {
            return None;
        }
        let mut best = (radius_sq, u32::MAX);
        match self.points.get(*hint as usize).map(|p| squared_distance(query, p)) {
            Some(d) if d <= radius_sq => {
                best = (d, *hint);
                self.search_from(query, &mut best);
            }
            _ => self.search(0, query, &mut best),
        }
        if best.1 == u32::MAX {
            return None;
        }
        *hint = best.1;
        Some(self.original[best.1 as usize])
    }
}

/// Nearest neighbours among the back-projected pixels of one depth image, searched in the
/// image: a point within distance d of a query projects into a small window around the
/// query's projection, so after a first candidate from the 3×3 pixels under the query, a
/// window sized from that candidate's distance holds every closer point. Exact; queries
/// behind or too close to the camera, or with no candidate under them, go to a k-d tree.
///
/// Bound: for p = q + δ with |δ| ≤ d and q at camera depth z > d, the image offset is
/// |f·(p.x/p.z − q.x/q.z)| = f·|δx·z − q.x·δz| / (p.z·z) ≤ f·d·(1 + |q.x|/z) / (z − d),
/// and likewise in y.
#[derive(Debug)]
pub struct DepthImageIndex {
    camera: Camera,
    camera_from_world: Pose,
    /// Per pixel, the index of its point in the cloud, or `u32::MAX`.
    grid: Vec<u32>,
    points: Vec<Point3>,
    tree: KdTree,
}

impl DepthImageIndex {
    /// Indexes `cloud`, which must have been built from a depth map seen by `camera`
    /// ([`crate::SurfaceCloud::from_depth`] records each point's pixel).
    pub fn build(cloud: &crate::SurfaceCloud, camera: &Camera) -> Option<Self> {
        if cloud.pixels.len() != cloud.points.len() {
            return None;
        }
        let mut grid = vec![u32::MAX; camera.width as usize * camera.height as usize];
        for (i, &px) in cloud.pixels.iter().enumerate() {
            *grid.get_mut(px as usize)? = i as u32;
        }
        Some(Self {
            camera: *camera,
            camera_from_world: camera.world_from_camera.inverse(),
            grid,
            points: cloud.points.clone(),
            tree: KdTree::build(&cloud.points),
        })
    }

    /// Scans pixels [u0, u1] × [v0, v1] (clipped) for the nearest point within `best`.
    #[inline]
    fn scan(&self, q: &Point3, u: (i64, i64), v: (i64, i64), best: &mut (f32, u32)) {
        let (w, h) = (self.camera.width as i64, self.camera.height as i64);
        for row in v.0.max(0)..=v.1.min(h - 1) {
            let (first, last) = (u.0.max(0), u.1.min(w - 1));
            if first > last {
                return;
            }
            let line = &self.grid[(row * w) as usize..((row + 1) * w) as usize];
            for &i in &line[first as usize..=last as usize] {
                if i != u32::MAX {
                    let d = squared_distance(q, &self.points[i as usize]);
                    if d <= best.0 {
                        *best = (d, i);
                    }
                }
            }
        }
    }
}

impl NeighbourIndex for DepthImageIndex {
    fn nearest_within(&self, query: &Point3, radius_sq: f32) -> Option<u32> {
        let q = nalgebra::Vector3::new(query[0] as f64, query[1] as f64, query[2] as f64);
        let c = self.camera_from_world.transform(&q);
        let k = &self.camera.intrinsics;
        let radius = (radius_sq as f64).sqrt();
        if c.z <= 2.0 * radius {
            return self.tree.nearest_within(query, radius_sq);
        }
        let (x, y) = (k.fx * c.x / c.z + k.cx, k.fy * c.y / c.z + k.cy);
        // Pixel (u, v) has its centre at (u + 0.5, v + 0.5).
        let (pu, pv) = ((x - 0.5).round() as i64, (y - 0.5).round() as i64);
        let mut best = (radius_sq, u32::MAX);
        self.scan(query, (pu - 1, pu + 1), (pv - 1, pv + 1), &mut best);
        if best.1 == u32::MAX {
            return self.tree.nearest_within(query, radius_sq);
        }
        let d = (best.0 as f64).sqrt();
        // A twentieth of a pixel covers the f32 rounding of the points (~1e-4 px at 2 m).
        let wu = k.fx * d * (1.0 + (c.x / c.z).abs()) / (c.z - d) + 0.05;
        let wv = k.fy * d * (1.0 + (c.y / c.z).abs()) / (c.z - d) + 0.05;
        let span =
            |centre: f64, w: f64| ((centre - 0.5 - w).floor() as i64, (centre - 0.5 + w).ceil() as i64);
        self.scan(query, span(x, wu), span(y, wv), &mut best);
        Some(best.1)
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
            (0..n)
                .map(|_| {
                    [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(0.0..0.5)]
                })
                .collect()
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
    fn depth_image_index_agrees_with_brute_force() {
        use crate::{CloudOptions, DepthMap, Intrinsics, PointSampling, SurfaceCloud};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
        let (w, h) = (96u32, 72u32);
        let pose = Pose::new(
            nalgebra::Rotation3::from_euler_angles(0.2, -0.3, 0.1).into_inner(),
            nalgebra::Vector3::new(0.3, -0.2, 0.5),
        )
        .unwrap();
        let camera = Camera {
            intrinsics: Intrinsics::new(80.0, 80.0, 48.0, 36.0).unwrap(),
            width: w,
            height: h,
            world_from_camera: pose,
        };
        // A bumpy slanted surface with holes and a depth step, 1–3 m away.
        let depth: Vec<f32> = (0..w * h)
            .map(|i| {
                let (u, v) = ((i % w) as f32, (i / w) as f32);
                if rng.random::<f32>() < 0.1 {
                    return 0.0;
                }
                let step = if u > 60.0 { 0.8 } else { 0.0 };
                1.0 + 0.02 * u + 0.01 * v + step + 0.01 * rng.random::<f32>()
            })
            .collect();
        let depth = DepthMap::new(w, h, depth).unwrap();
        let cloud = SurfaceCloud::from_depth(
            &depth,
            &camera,
            &CloudOptions { sampling: PointSampling::All, normals: false },
        )
        .unwrap();
        let index = DepthImageIndex::build(&cloud, &camera).unwrap();
        let brute = BruteForce { points: &cloud.points };
        let mut hits = 0;
        for k in 0..4000 {
            let base = cloud.points[rng.random_range(0..cloud.len())];
            let spread = if k % 4 == 0 { 0.3 } else { 0.03 };
            let q = [
                base[0] + rng.random_range(-spread..spread),
                base[1] + rng.random_range(-spread..spread),
                base[2] + rng.random_range(-spread..spread),
            ];
            for r2 in [0.0025f32, 0.0001] {
                let want = brute.nearest_within(&q, r2);
                assert_eq!(index.nearest_within(&q, r2), want, "query {q:?}");
                hits += want.is_some() as usize;
            }
        }
        assert!(hits > 2000, "{hits}");
        // Queries behind the camera or outside its view fall back to the tree.
        let behind = pose.transform(&nalgebra::Vector3::new(0.0, 0.0, -1.0));
        let q = [behind.x as f32, behind.y as f32, behind.z as f32];
        assert_eq!(index.nearest_within(&q, 4.0), brute.nearest_within(&q, 4.0));
    }

    #[test]
    fn large_trees_built_in_parallel_agree_with_brute_force() {
        // Above 100,000 points the halves are partitioned on separate threads.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let points: Vec<Point3> = (0..150_000)
            .map(|_| [rng.random_range(0.0..4.0), rng.random_range(0.0..3.0), rng.random::<f32>() * 0.2])
            .collect();
        let tree = KdTree::build(&points);
        let brute = BruteForce { points: &points };
        for _ in 0..300 {
            let q = [rng.random_range(-0.1..4.1), rng.random_range(-0.1..3.1), rng.random_range(-0.1..0.3)];
            assert_eq!(tree.nearest_within(&q, 0.0004), brute.nearest_within(&q, 0.0004));
        }
        // A walk of nearby queries, each hinted by the previous answer (the bottom-up path).
        let (mut hint, mut q, mut hits) = (u32::MAX, [2.0f32, 1.5, 0.1], 0);
        for _ in 0..3000 {
            q = [
                q[0] + rng.random_range(-0.01..0.01),
                q[1] + rng.random_range(-0.01..0.01),
                rng.random::<f32>() * 0.2,
            ];
            let got = tree.nearest_within_hinted(&q, 0.0004, &mut hint);
            assert_eq!(got, brute.nearest_within(&q, 0.0004));
            hits += got.is_some() as usize;
        }
        assert!(hits > 2000, "the walk should mostly find neighbours: {hits}");
        // Duplicated coordinates (a flat wall) must not break the median split.
        let wall: Vec<Point3> =
            (0..5000).map(|i| [(i % 100) as f32 * 0.01, 0.0, (i / 100) as f32 * 0.01]).collect();
        let tree = KdTree::build(&wall);
        for (i, p) in wall.iter().enumerate().step_by(37) {
            assert_eq!(tree.nearest_within(p, 1e-8), Some(i as u32));
        }
    }
}
