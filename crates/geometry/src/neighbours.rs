//! Fixed-radius nearest-neighbour search over a point cloud: a k-d tree, an index over a
//! depth map's pixels, a hashed voxel grid, and a brute-force scan that serves as the
//! reference in tests.
//!
//! `boxoverlap bench overlap` measures them against each other: the k-d tree wins at 5,000
//! sampled points, the pixel index over full-resolution clouds; [`CloudIndex`] picks so.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

use crate::camera::Camera;
use crate::Point3;

/// A point of an indexed cloud that a search found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neighbour {
    /// Its index in the cloud.
    pub index: u32,
    /// Its squared distance to the query.
    pub squared_distance: f32,
}

/// The nearest point of a cloud within a radius.
pub trait NeighbourIndex: Sync {
    /// The nearest point whose squared distance to `query` is ≤ `radius_sq`.
    fn nearest_within(&self, query: &Point3, radius_sq: f32) -> Option<Neighbour>;

    /// The same answer, for a query that is usually close to the previous one: `hint` is
    /// per-caller state (start with `u32::MAX`) that an index may use to bound its search.
    fn nearest_within_hinted(&self, query: &Point3, radius_sq: f32, hint: &mut u32) -> Option<Neighbour> {
        let _ = hint;
        self.nearest_within(query, radius_sq)
    }

    /// The bucket of the order the index prefers that `query` falls in: queries in one
    /// bucket are close in the index, so that searching many queries bucket by bucket lets
    /// each start from the last one's answer. Any order gives the same answers; the default
    /// (one bucket) keeps the queries' own order.
    fn locality(&self, query: &Point3) -> u32 {
        let _ = query;
        0
    }

    /// How many buckets [`NeighbourIndex::locality`] uses (every bucket is below this).
    fn locality_buckets(&self) -> u32 {
        1
    }
}

#[inline]
pub(crate) fn squared_distance(a: &Point3, b: &Point3) -> f32 {
    let (dx, dy, dz) = (a[0] - b[0], a[1] - b[1], a[2] - b[2]);
    dx * dx + dy * dy + dz * dz
}

/// O(N) scan per query; the independent reference for the indexes below.
#[derive(Debug, Clone, Copy)]
pub struct BruteForce<'a> {
    pub points: &'a [Point3],
}

impl NeighbourIndex for BruteForce<'_> {
    fn nearest_within(&self, query: &Point3, radius_sq: f32) -> Option<Neighbour> {
        let mut best = None;
        for (i, p) in self.points.iter().enumerate() {
            let d = squared_distance(query, p);
            if d <= radius_sq && best.is_none_or(|b: Neighbour| d < b.squared_distance) {
                best = Some(Neighbour { index: i as u32, squared_distance: d });
            }
        }
        best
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

    fn union(&self, other: &Self) -> Self {
        Self {
            min: std::array::from_fn(|k| self.min[k].min(other.min[k])),
            max: std::array::from_fn(|k| self.max[k].max(other.max[k])),
        }
    }

    #[inline]
    fn squared_distance(&self, q: &Point3) -> f32 {
        // Branch-free selects rather than `f32::max`, whose NaN rules block vectorising.
        let gap = |k: usize| {
            let below = self.min[k] - q[k];
            let above = q[k] - self.max[k];
            let g = if below > above { below } else { above };
            if g > 0.0 {
                g
            } else {
                0.0
            }
        };
        let (a, b, c) = (gap(0), gap(1), gap(2));
        a * a + b * b + c * c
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

    /// Bytes the tree holds on the heap.
    pub fn heap_bytes(&self) -> usize {
        self.points.capacity() * std::mem::size_of::<Point3>()
            + (self.original.capacity() + self.leaf_of.capacity()) * 4
            + self.nodes.capacity() * std::mem::size_of::<Node>()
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
    fn nearest_within(&self, query: &Point3, radius_sq: f32) -> Option<Neighbour> {
        let mut hint = u32::MAX;
        self.nearest_within_hinted(query, radius_sq, &mut hint)
    }

    /// Queries in image order land next to each other's nearest neighbours: when the
    /// previous answer is within the radius, the search starts from its leaf and climbs
    /// only as far as needed. Still exact: every other point lies in a subtree that is
    /// searched or provably farther than a point already found.
    fn nearest_within_hinted(&self, query: &Point3, radius_sq: f32, hint: &mut u32) -> Option<Neighbour> {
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
        Some(Neighbour { index: self.original[best.1 as usize], squared_distance: best.0 })
    }
}

/// Nearest neighbours among the back-projected pixels of one depth image, found through
/// the image. The pixels are cut into 4×4 tiles, each stored as 16 coordinate lanes
/// (scanned in one vectorised pass) with its 3D box; inner nodes cover 2×2 squares of the
/// level below, so the hierarchy is built in one linear pass over the image instead of by
/// 3D median splits.
///
/// A point within distance d of a query projects into a small window around the query's
/// projection (the bound is derived at `PixelIndex::window`). A search takes a first candidate
/// (the previous answer, or the point under the query's projection), and then visits only
/// the squares that meet the window its distance leaves and whose boxes are close enough.
/// Exact; queries behind or too close to the camera are searched by the boxes alone.
#[derive(Debug, Clone)]
pub struct PixelIndex {
    camera: Camera,
    /// `camera_from_world` in single precision (the window's margin covers the rounding).
    rotation: [[f32; 3]; 3],
    translation: [f32; 3],
    /// Per tile, x, y and z of its 16 pixels in row-major order; NaN where there is no
    /// point (a NaN distance never wins a comparison).
    tiles: Vec<[[f32; TILE_PIXELS]; 3]>,
    /// Per tile lane (`tile · 16 + lane`), the index of its point in the cloud.
    original: Vec<u32>,
    /// Inner nodes' children are contiguous; the root is last.
    nodes: Vec<SquareNode>,
    /// Per level (tiles first), the node of each square of that level's side, or
    /// `u32::MAX` where the square holds no point.
    levels: Vec<Level>,
}

#[derive(Debug, Clone, Copy)]
struct SquareNode {
    bounds: Bounds,
    /// The image square `[u0, v0, u1, v1)`, in pixels, clipped to the image.
    square: [u16; 4],
    /// Inner nodes: children `first..last` in `nodes`; tiles: `first` is the tile and
    /// `last == u32::MAX`.
    first: u32,
    last: u32,
}

#[derive(Debug, Clone)]
struct Level {
    side: u32,
    columns: u32,
    rows: u32,
    nodes: Vec<u32>,
}

/// Windows up to this many pixels wide are searched tile by tile from their centre
/// ([`PixelIndex::search_tiles_outward`]), wider ones down the hierarchy.
const OUTWARD_SPAN: u32 = 8 * TILE_SIDE;

/// Side of a tile, in pixels.
const TILE_SIDE: u32 = 4;
const TILE_PIXELS: usize = (TILE_SIDE * TILE_SIDE) as usize;

/// Pixels `[u0, u1] × [v0, v1]`, inclusive.
type Window = [i32; 4];

/// A camera-space point's image position, depth and |x/z|, |y/z|.
#[derive(Debug, Clone, Copy)]
struct Projected {
    x: f32,
    y: f32,
    z: f32,
    slope: [f32; 2],
}

/// ⌊t⌋ without a libm call (SSE2 has no rounding instruction), saturating far outside
/// any image.
#[inline]
fn floor(t: f32) -> i32 {
    let t = if t > 1e6 {
        1e6
    } else if t > -1e6 {
        t
    } else {
        -1e6
    };
    let i = t as i32;
    i - (t < i as f32) as i32
}

impl PixelIndex {
    /// Indexes `cloud`, which must have been built from a depth map seen by `camera`
    /// ([`crate::SurfaceCloud::from_depth`] records each point's pixel); `None` otherwise.
    pub fn build(cloud: &crate::SurfaceCloud, camera: &Camera) -> Option<Self> {
        let (w, h) = (camera.width, camera.height);
        if cloud.pixels.len() != cloud.points.len() || w == 0 || h == 0 || w.max(h) > 1 << 15 {
            return None;
        }
        let mut by_pixel = vec![u32::MAX; w as usize * h as usize];
        for (i, &px) in cloud.pixels.iter().enumerate() {
            *by_pixel.get_mut(px as usize)? = i as u32;
        }
        let inverse = camera.world_from_camera.inverse();
        let (r, t) = (inverse.rotation, inverse.translation);
        let top = w.max(h).next_power_of_two().max(TILE_SIDE);
        let mut levels = Vec::new();
        let mut side = TILE_SIDE;
        while side <= top {
            let (columns, rows) = (w.div_ceil(side), h.div_ceil(side));
            levels.push(Level { side, columns, rows, nodes: vec![u32::MAX; (columns * rows) as usize] });
            side *= 2;
        }
        let mut index = Self {
            camera: *camera,
            rotation: std::array::from_fn(|i| std::array::from_fn(|j| r[(i, j)] as f32)),
            translation: std::array::from_fn(|i| t[i] as f32),
            tiles: Vec::with_capacity(cloud.len() / 8),
            original: Vec::with_capacity(cloud.len() * 2),
            nodes: Vec::new(),
            levels,
        };
        if let Some(root) = index.build_node(&cloud.points, &by_pixel, (0, 0), top) {
            index.push(root, top);
        }
        // The capacities were generous guesses; a job holds many indexes at once.
        index.tiles.shrink_to_fit();
        index.original.shrink_to_fit();
        index.nodes.shrink_to_fit();
        Some(index)
    }

    /// The node of the `side`-pixel square at `corner`, after pushing its descendants;
    /// `None` when the square holds no point.
    fn build_node(
        &mut self,
        points: &[Point3],
        by_pixel: &[u32],
        corner: (u32, u32),
        side: u32,
    ) -> Option<SquareNode> {
        let (w, h) = (self.camera.width, self.camera.height);
        if corner.0 >= w || corner.1 >= h {
            return None;
        }
        let square = [corner.0, corner.1, (corner.0 + side).min(w), (corner.1 + side).min(h)];
        let mut bounds = Bounds::empty();
        let (first, last) = if side <= TILE_SIDE {
            let mut tile = [[f32::NAN; TILE_PIXELS]; 3];
            let mut original = [u32::MAX; TILE_PIXELS];
            for v in square[1]..square[3] {
                for u in square[0]..square[2] {
                    let i = by_pixel[(v * w + u) as usize];
                    if i != u32::MAX {
                        let (p, lane) =
                            (points[i as usize], ((v - corner.1) * TILE_SIDE + u - corner.0) as usize);
                        bounds = bounds.including(&p);
                        (0..3).for_each(|k| tile[k][lane] = p[k]);
                        original[lane] = i;
                    }
                }
            }
            if bounds.min[0] > bounds.max[0] {
                return None;
            }
            self.tiles.push(tile);
            self.original.extend(original);
            (self.tiles.len() as u32 - 1, u32::MAX)
        } else {
            let half = side / 2;
            let children: [_; 4] = std::array::from_fn(|k| {
                let (du, dv) = ((k as u32 % 2) * half, (k as u32 / 2) * half);
                self.build_node(points, by_pixel, (corner.0 + du, corner.1 + dv), half)
            });
            let first = self.nodes.len() as u32;
            for child in children.into_iter().flatten() {
                bounds = bounds.union(&child.bounds);
                self.push(child, half);
            }
            if self.nodes.len() as u32 == first {
                return None;
            }
            (first, self.nodes.len() as u32)
        };
        Some(SquareNode { bounds, square: square.map(|x| x as u16), first, last })
    }

    /// Bytes the index holds on the heap.
    pub fn heap_bytes(&self) -> usize {
        self.tiles.capacity() * std::mem::size_of::<[[f32; TILE_PIXELS]; 3]>()
            + self.original.capacity() * 4
            + self.nodes.capacity() * std::mem::size_of::<SquareNode>()
            + self.levels.iter().map(|l| l.nodes.capacity() * 4).sum::<usize>()
    }

    /// Appends `node`, a square of `side` pixels, and enters it in its level's grid.
    fn push(&mut self, node: SquareNode, side: u32) {
        let level = &mut self.levels[(side / TILE_SIDE).trailing_zeros() as usize];
        let (column, row) = (node.square[0] as u32 / side, node.square[1] as u32 / side);
        level.nodes[(row * level.columns + column) as usize] = self.nodes.len() as u32;
        self.nodes.push(node);
    }

    #[inline]
    fn point(&self, lane: u32) -> Point3 {
        let tile = &self.tiles[lane as usize / TILE_PIXELS];
        let k = lane as usize % TILE_PIXELS;
        [tile[0][k], tile[1][k], tile[2][k]]
    }

    #[inline]
    fn to_camera(&self, q: &Point3) -> Point3 {
        let (r, t) = (&self.rotation, &self.translation);
        std::array::from_fn(|i| r[i][0] * q[0] + r[i][1] * q[1] + r[i][2] * q[2] + t[i])
    }

    /// Where camera-space point `c` lands in the image; `None` behind or at the camera.
    #[inline]
    fn project(&self, c: &Point3) -> Option<Projected> {
        if c[2] <= 1e-3 {
            return None;
        }
        let k = &self.camera.intrinsics;
        let (tx, ty) = (c[0] / c[2], c[1] / c[2]);
        Some(Projected {
            x: k.fx as f32 * tx + k.cx as f32,
            y: k.fy as f32 * ty + k.cy as f32,
            z: c[2],
            slope: [tx.abs(), ty.abs()],
        })
    }

    /// The pixels that every point within distance `d` of the projected point projects
    /// to, or `None` when it is too close to the camera for the bound. For p = c + δ,
    /// |δ| ≤ d, c.z > d: |f·(p.x/p.z − c.x/c.z)| = f·|δx·c.z − c.x·δz| / (p.z·c.z)
    /// ≤ f·d·(1 + |c.x|/c.z) / (c.z − d), and likewise in y.
    #[inline]
    fn window(&self, p: &Projected, d: f32) -> Option<Window> {
        if p.z <= 2.0 * d {
            return None;
        }
        let k = &self.camera.intrinsics;
        // A tenth of a pixel covers the single-precision rounding (~1e-3 px).
        let wu = k.fx as f32 * d * (1.0 + p.slope[0]) / (p.z - d) + 0.1;
        let wv = k.fy as f32 * d * (1.0 + p.slope[1]) / (p.z - d) + 0.1;
        // Pixel u has its centre at u + 0.5.
        Some([
            floor(p.x - 0.5 - wu),
            floor(p.y - 0.5 - wv),
            floor(p.x - 0.5 + wu) + 1,
            floor(p.y - 0.5 + wv) + 1,
        ])
    }

    /// The (column, row) of the tile under the projected point, or of the nearest one when it
    /// lands outside the image.
    #[inline]
    fn tile_of(&self, p: &Projected) -> [u32; 2] {
        let (w, h) = (self.camera.width as i32, self.camera.height as i32);
        [floor(p.x).clamp(0, w - 1) as u32 / TILE_SIDE, floor(p.y).clamp(0, h - 1) as u32 / TILE_SIDE]
    }

    /// The tile under the projected point, if it holds points.
    #[inline]
    fn under(&self, p: &Projected) -> Option<u32> {
        let (u, v) = (floor(p.x), floor(p.y));
        if u < 0 || v < 0 || u >= self.camera.width as i32 || v >= self.camera.height as i32 {
            return None;
        }
        let (u, v) = (u as u32, v as u32);
        let tiles = &self.levels[0];
        let node = tiles.nodes[((v / TILE_SIDE) * tiles.columns + u / TILE_SIDE) as usize];
        self.nodes.get(node as usize).map(|tile| tile.first)
    }

    /// All 16 lanes of a tile at once: the nearest one if it beats `best`.
    #[inline]
    fn scan(&self, tile: u32, q: &Point3, best: &mut (f32, u32)) {
        let lanes = &self.tiles[tile as usize];
        let mut d = [0f32; TILE_PIXELS];
        for (k, d) in d.iter_mut().enumerate() {
            let (dx, dy, dz) = (lanes[0][k] - q[0], lanes[1][k] - q[1], lanes[2][k] - q[2]);
            *d = dx * dx + dy * dy + dz * dz;
        }
        // NaN lanes never pass `<`. Four running minima, so the reduction vectorises.
        let mut m = [f32::INFINITY; 4];
        for quarter in d.chunks_exact(4) {
            for (m, &x) in m.iter_mut().zip(quarter) {
                if x < *m {
                    *m = x;
                }
            }
        }
        let lower = |a: f32, b: f32| if a < b { a } else { b };
        let nearest = lower(lower(m[0], m[1]), lower(m[2], m[3]));
        // Ties go to the lowest point index (a tile's lanes are in index order), as in
        // `BruteForce`, so the answer does not depend on the order tiles are visited in.
        if nearest <= best.0 {
            #[allow(clippy::expect_used, reason = "the minimum of the lanes is one of them")]
            let k = d.iter().position(|&x| x == nearest).expect("the minimum is one of the lanes");
            let lane = tile * TILE_PIXELS as u32 + k as u32;
            if nearest < best.0
                || best.1 == u32::MAX
                || self.original[lane as usize] < self.original[best.1 as usize]
            {
                *best = (nearest, lane);
            }
        }
    }

    /// Searches `window` from the nodes of the lowest level whose squares are at least as
    /// wide as it (at most 2×2 of them cover it), or from the tiles themselves when it is
    /// at most two tiles wide; tile `scanned` is skipped.
    fn search_window(
        &self,
        q: &Point3,
        projected: &Projected,
        window: &Window,
        scanned: Option<u32>,
        best: &mut (f32, u32),
    ) {
        let (w, h) = (self.camera.width as i32, self.camera.height as i32);
        let window = [window[0].max(0), window[1].max(0), window[2].min(w - 1), window[3].min(h - 1)];
        if window[0] > window[2] || window[1] > window[3] {
            return;
        }
        let span = (window[2] - window[0]).max(window[3] - window[1]) as u32 + 1;
        if span <= OUTWARD_SPAN {
            return self.search_tiles_outward(q, projected, scanned, best);
        }
        let level =
            self.levels.iter().find(|l| l.side >= span).unwrap_or(&self.levels[self.levels.len() - 1]);
        let side = level.side as i32;
        for row in window[1] / side..=(window[3] / side).min(level.rows as i32 - 1) {
            for column in window[0] / side..=(window[2] / side).min(level.columns as i32 - 1) {
                let node = level.nodes[(row as u32 * level.columns + column as u32) as usize];
                let Some(node) = self.nodes.get(node as usize) else { continue };
                // The tile under the projection was scanned already.
                if node.last == u32::MAX && Some(node.first) == scanned {
                    continue;
                }
                self.search(node, q, &window, best);
            }
        }
    }

    /// Searches the tiles that meet the window of the distance found so far, ring by ring
    /// outward from the tile under the projection, shrinking the window whenever a closer
    /// point turns up: most queries have a neighbour a few pixels away, and found first it
    /// rules out the rest of the window. Tile `scanned` is skipped.
    fn search_tiles_outward(&self, q: &Point3, p: &Projected, scanned: Option<u32>, best: &mut (f32, u32)) {
        let tiles = &self.levels[0];
        let (w, h) = (self.camera.width as i32, self.camera.height as i32);
        let side = TILE_SIDE as i32;
        // The window's tiles, clipped to the image (lo > hi: none).
        let tile_window = |d2: f32| {
            self.window(p, d2.sqrt()).map_or([0, 0, -1, -1], |win| {
                [
                    win[0].max(0).div_euclid(side),
                    win[1].max(0).div_euclid(side),
                    win[2].min(w - 1).div_euclid(side),
                    win[3].min(h - 1).div_euclid(side),
                ]
            })
        };
        let mut t = tile_window(best.0);
        let centre = self.tile_of(p).map(|c| c as i32);
        let mut visit = |column: i32, row: i32, t: &mut [i32; 4]| {
            let node = tiles.nodes[(row as u32 * tiles.columns + column as u32) as usize];
            let Some(node) = self.nodes.get(node as usize) else { return };
            if Some(node.first) == scanned || node.bounds.squared_distance(q) > best.0 {
                return;
            }
            let before = best.0;
            self.scan(node.first, q, best);
            if best.0 < before {
                *t = tile_window(best.0);
            }
        };
        for ring in 0.. {
            let (c0, c1, r0, r1) = (centre[0] - ring, centre[0] + ring, centre[1] - ring, centre[1] + ring);
            // The window only shrinks and the rings only grow: once inside, done.
            if t[0] > t[2] || t[1] > t[3] || (c0 < t[0] && t[2] < c1 && r0 < t[1] && t[3] < r1) {
                return;
            }
            for row in r0.max(t[1])..=r1.min(t[3]) {
                if row == r0 || row == r1 {
                    for column in c0.max(t[0])..=c1.min(t[2]) {
                        visit(column, row, &mut t);
                    }
                } else {
                    if c0 >= t[0] {
                        visit(c0, row, &mut t);
                    }
                    if c1 <= t[2] {
                        visit(c1, row, &mut t);
                    }
                }
            }
        }
    }

    fn search(&self, node: &SquareNode, q: &Point3, window: &Window, best: &mut (f32, u32)) {
        let s = node.square.map(i32::from);
        if s[0] > window[2] || s[2] <= window[0] || s[1] > window[3] || s[3] <= window[1] {
            return;
        }
        if node.bounds.squared_distance(q) > best.0 {
            return;
        }
        if node.last == u32::MAX {
            self.scan(node.first, q, best);
            return;
        }
        for child in &self.nodes[node.first as usize..node.last as usize] {
            self.search(child, q, window, best);
        }
    }
}

impl NeighbourIndex for PixelIndex {
    fn nearest_within(&self, query: &Point3, radius_sq: f32) -> Option<Neighbour> {
        let mut hint = u32::MAX;
        self.nearest_within_hinted(query, radius_sq, &mut hint)
    }

    /// The tile the query projects to (row-major; one bucket past the tiles for queries
    /// behind the camera). Within a tile, the queries' own order (a cloud's points in its
    /// image order) measured faster than sorting them by depth.
    fn locality(&self, query: &Point3) -> u32 {
        let tiles = &self.levels[0];
        let Some(p) = self.project(&self.to_camera(query)) else {
            return tiles.columns * tiles.rows;
        };
        let [column, row] = self.tile_of(&p);
        row * tiles.columns + column
    }

    fn locality_buckets(&self) -> u32 {
        let tiles = &self.levels[0];
        tiles.columns * tiles.rows + 1
    }

    /// `hint` is the tile lane of the previous answer.
    fn nearest_within_hinted(&self, query: &Point3, radius_sq: f32, hint: &mut u32) -> Option<Neighbour> {
        let root = self.nodes.last()?;
        let projected = self.project(&self.to_camera(query));
        let mut best = (radius_sq, u32::MAX);
        let previous = (*hint as usize) < self.original.len();
        if previous {
            let d = squared_distance(query, &self.point(*hint));
            if d <= best.0 {
                best = (d, *hint);
            }
        }
        let under = projected.as_ref().and_then(|p| self.under(p));
        if let Some(tile) = under {
            self.scan(tile, query, &mut best);
        }
        match projected.and_then(|p| self.window(&p, best.0.sqrt()).map(|window| (p, window))) {
            Some((p, window)) => self.search_window(query, &p, &window, under, &mut best),
            None => self.search(root, query, &[i32::MIN, i32::MIN, i32::MAX, i32::MAX], &mut best),
        }
        if best.1 == u32::MAX {
            return None;
        }
        *hint = best.1;
        Some(Neighbour { index: self.original[best.1 as usize], squared_distance: best.0 })
    }
}

/// The faster index for a cloud, as `boxoverlap bench overlap` measures them: the
/// [`PixelIndex`] for a full-resolution depth-map cloud (its build is 5× and its search
/// about 1.3–2× faster there), the [`KdTree`] for a sampled one.
#[derive(Debug, Clone)]
pub enum CloudIndex {
    KdTree(KdTree),
    Pixels(PixelIndex),
}

impl CloudIndex {
    /// Indexes `cloud`, seen by `camera` when it came from a depth map.
    pub fn build(cloud: &crate::SurfaceCloud, camera: &Camera) -> Self {
        let every_pixel = cloud.len() == cloud.valid_pixels && !cloud.is_empty();
        match every_pixel.then(|| PixelIndex::build(cloud, camera)).flatten() {
            Some(pixels) => Self::Pixels(pixels),
            None => Self::KdTree(KdTree::build(&cloud.points)),
        }
    }
}

impl CloudIndex {
    /// Bytes the index holds on the heap.
    pub fn heap_bytes(&self) -> usize {
        match self {
            Self::KdTree(tree) => tree.heap_bytes(),
            Self::Pixels(pixels) => pixels.heap_bytes(),
        }
    }
}

impl NeighbourIndex for CloudIndex {
    fn nearest_within(&self, query: &Point3, radius_sq: f32) -> Option<Neighbour> {
        match self {
            Self::KdTree(tree) => tree.nearest_within(query, radius_sq),
            Self::Pixels(pixels) => pixels.nearest_within(query, radius_sq),
        }
    }

    fn nearest_within_hinted(&self, query: &Point3, radius_sq: f32, hint: &mut u32) -> Option<Neighbour> {
        match self {
            Self::KdTree(tree) => tree.nearest_within_hinted(query, radius_sq, hint),
            Self::Pixels(pixels) => pixels.nearest_within_hinted(query, radius_sq, hint),
        }
    }

    fn locality(&self, query: &Point3) -> u32 {
        match self {
            Self::KdTree(tree) => tree.locality(query),
            Self::Pixels(pixels) => pixels.locality(query),
        }
    }

    fn locality_buckets(&self) -> u32 {
        match self {
            Self::KdTree(tree) => tree.locality_buckets(),
            Self::Pixels(pixels) => pixels.locality_buckets(),
        }
    }
}

/// Points bucketed into cubic cells of side `cell` (best: the query radius), so a query
/// visits the 27 cells around it (more for a larger radius). Points are stored sorted by
/// cell, each cell a slice.
#[derive(Debug)]
pub struct VoxelGrid {
    cell: f32,
    points: Vec<Point3>,
    original: Vec<u32>,
    cells: HashMap<u64, (u32, u32), BuildHasherDefault<CellHasher>>,
}

impl VoxelGrid {
    /// Builds a grid whose cells are `cell` wide.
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
    fn nearest_within(&self, query: &Point3, radius_sq: f32) -> Option<Neighbour> {
        let c = cell_of(query, self.cell);
        let reach =
            if radius_sq <= self.cell * self.cell { 1 } else { (radius_sq.sqrt() / self.cell).ceil() as i32 };
        let mut best = (f32::INFINITY, None);
        for dz in -reach..=reach {
            for dy in -reach..=reach {
                for dx in -reach..=reach {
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
        best.1.map(|j| Neighbour { index: self.original[j as usize], squared_distance: best.0 })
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
    use crate::Pose;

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
            // Radii beyond the voxel size (an NSO miss measures its clearance so).
            let far = 9.0 * radius * radius;
            assert_eq!(grid.nearest_within(q, far), brute.nearest_within(q, far));
            assert_eq!(tree.nearest_within(q, far), brute.nearest_within(q, far));
        }
        assert!(hits > 200 && hits < 1900, "test cloud should have both hits and misses: {hits}");
        assert_eq!(KdTree::build(&[]).nearest_within(&[0.0; 3], 1.0), None);
    }

    /// A bumpy slanted surface 1–3 m away with holes and a depth step, seen by a camera
    /// whose image size is not a multiple of the tile side.
    fn depth_surface(
        rng: &mut impl Rng,
        w: u32,
        h: u32,
        sampling: crate::PointSampling,
    ) -> (crate::SurfaceCloud, Camera) {
        use crate::{CloudOptions, DepthMap, Intrinsics, SurfaceCloud};
        let pose = Pose::new(
            nalgebra::Rotation3::from_euler_angles(0.2, -0.3, 0.1).into_inner(),
            nalgebra::Vector3::new(0.3, -0.2, 0.5),
        )
        .unwrap();
        let camera = Camera {
            intrinsics: Intrinsics::new(80.0, 80.0, w as f64 / 2.0, h as f64 / 2.0).unwrap(),
            width: w,
            height: h,
            world_from_camera: pose,
        };
        let depth: Vec<f32> = (0..w * h)
            .map(|i| {
                let (u, v) = ((i % w) as f32, (i / w) as f32);
                if rng.random::<f32>() < 0.1 || (u > 20.0 && u < 30.0 && v > 10.0 && v < 25.0) {
                    return 0.0;
                }
                let step = if u > 60.0 { 0.8 } else { 0.0 };
                1.0 + 0.02 * u + 0.01 * v + step + 0.01 * rng.random::<f32>()
            })
            .collect();
        let depth = DepthMap::new(w, h, depth).unwrap();
        let options = CloudOptions { sampling, normals: None };
        (SurfaceCloud::from_depth(&depth, &camera, &options).unwrap(), camera)
    }

    #[test]
    fn pixel_index_agrees_with_brute_force() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
        for (w, h) in [(97u32, 70u32), (64, 64), (5, 131)] {
            let (cloud, camera) = depth_surface(&mut rng, w, h, crate::PointSampling::All);
            let index = PixelIndex::build(&cloud, &camera).unwrap();
            let brute = BruteForce { points: &cloud.points };
            let (mut hits, mut hint) = (0, u32::MAX);
            for k in 0..3000 {
                let base = cloud.points[rng.random_range(0..cloud.len())];
                // Mostly near the surface (with the previous answer as a hint), some far off.
                let spread = if k % 4 == 0 { 0.5 } else { 0.03 };
                let q: Point3 = std::array::from_fn(|a| base[a] + rng.random_range(-spread..spread));
                for r2 in [0.0025f32, 0.0001, 0.09] {
                    let want = brute.nearest_within(&q, r2);
                    assert_eq!(index.nearest_within(&q, r2), want, "{w}×{h}, query {q:?}, r² {r2}");
                    assert_eq!(index.nearest_within_hinted(&q, r2, &mut hint), want, "{w}×{h}, hinted {q:?}");
                    hits += want.is_some() as usize;
                }
            }
            assert!(hits > 3000 && hits < 8500, "{w}×{h}: both hits and misses expected, got {hits}");
            // Behind, beside and right in front of the camera: searched by the boxes alone.
            for c in [[0.0, 0.0, -1.0], [5.0, 0.0, 0.5], [0.0, 0.1, 0.02], [0.0, 0.0, 0.0]] {
                let p = camera.world_from_camera.transform(&nalgebra::Vector3::new(c[0], c[1], c[2]));
                let q = [p.x as f32, p.y as f32, p.z as f32];
                for r2 in [0.01f32, 1.0, 25.0] {
                    assert_eq!(index.nearest_within(&q, r2), brute.nearest_within(&q, r2), "{c:?}");
                }
            }
        }
        // Midpoints of neighbouring points: where both are equally near, the lower index
        // wins whatever order the tiles are visited in, as in the brute force.
        let (cloud, camera) = depth_surface(&mut rng, 97, 70, crate::PointSampling::All);
        let index = PixelIndex::build(&cloud, &camera).unwrap();
        let brute = BruteForce { points: &cloud.points };
        let by_pixel: HashMap<u32, usize> = cloud.pixels.iter().enumerate().map(|(i, &px)| (px, i)).collect();
        let mut ties = 0;
        // Vertical neighbours across a tile row's edge: in different tiles.
        for (i, &px) in
            cloud.pixels.iter().enumerate().filter(|(_, &px)| (px / 97) % TILE_SIDE == TILE_SIDE - 1)
        {
            let Some(&j) = by_pixel.get(&(px + 97)) else { continue };
            let (a, b) = (cloud.points[i], cloud.points[j]);
            let q: Point3 = std::array::from_fn(|k| 0.5 * (a[k] + b[k]));
            ties += (squared_distance(&q, &a) == squared_distance(&q, &b)) as usize;
            let want = brute.nearest_within(&q, 0.01);
            assert_eq!(index.nearest_within(&q, 0.01), want, "midpoint {q:?}");
            // Also when the search starts from either point (the hint of a previous answer).
            for start in [a, b] {
                let mut hint = u32::MAX;
                index.nearest_within_hinted(&start, 1e-12, &mut hint);
                assert_eq!(index.nearest_within_hinted(&q, 0.01, &mut hint), want, "midpoint {q:?}, hinted");
            }
        }
        assert!(ties > 10, "the midpoints should hold exact ties: {ties}");
        // A sampled cloud is indexed too (sparse tiles); clouds without pixels are refused.
        let (sparse, camera) =
            depth_surface(&mut rng, 97, 70, crate::PointSampling::Random { count: 500, seed: 1 });
        let index = PixelIndex::build(&sparse, &camera).unwrap();
        let brute = BruteForce { points: &sparse.points };
        for p in sparse.points.iter().step_by(7) {
            let q = [p[0] + 0.01, p[1] - 0.02, p[2]];
            assert_eq!(index.nearest_within(&q, 0.01), brute.nearest_within(&q, 0.01));
        }
        let bare = crate::SurfaceCloud { pixels: Vec::new(), ..sparse };
        assert!(PixelIndex::build(&bare, &camera).is_none());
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
            assert_eq!(tree.nearest_within(p, 1e-8).map(|n| n.index), Some(i as u32));
        }
    }
}
