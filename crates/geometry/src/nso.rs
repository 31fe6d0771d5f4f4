//! Normalized surface overlap (Rau et al. 2020, Sec. 3): the share of x's surface points
//! that have a point of y's surface within a radius, optionally weighted by how well their
//! normals agree.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::cloud::SurfaceCloud;
use crate::error::{GeometryError, Result};
use crate::neighbours::{squared_distance, NeighbourIndex};
use crate::radius::Radius;
use crate::Point3;

/// Weight of an overlapping point i whose nearest neighbour in the other cloud is j.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum NormalWeighting {
    /// Every overlapping point counts 1.
    None,
    /// 0.5·(cos(n_i, n_j) + 1), in [0, 1]: what the authors' released data used.
    #[default]
    Cos01,
    /// max(0, cos(n_i, n_j)): the paper's text.
    Cos,
}

impl bounds::Choice for NormalWeighting {
    const WHAT: &'static str = "normal weighting";
    const CHOICES: &'static [(&'static str, &'static str, Self)] = &[
        ("none", "every overlapping point counts 1", Self::None),
        ("cos01", "0.5·(cos(n_i, n_j) + 1), in [0, 1]: what the authors' released data used", Self::Cos01),
        ("cos", "max(0, cos(n_i, n_j)): the paper's text", Self::Cos),
    ];
}

bounds::choice_text!(NormalWeighting);

impl NormalWeighting {
    pub fn needs_normals(self) -> bool {
        self != Self::None
    }

    /// NaN normals (undefined planes) weigh 0 under both cosine weightings.
    #[inline]
    fn weight(self, a: &crate::Point3, b: &crate::Point3) -> f64 {
        let cos = || (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]) as f64;
        match self {
            Self::None => 1.0,
            Self::Cos01 => {
                let c = cos();
                if c.is_finite() {
                    0.5 * (c.clamp(-1.0, 1.0) + 1.0)
                } else {
                    0.0
                }
            }
            Self::Cos => {
                let c = cos();
                if c.is_finite() {
                    c.clamp(0.0, 1.0)
                } else {
                    0.0
                }
            }
        }
    }
}

/// What NSO needs of a radius beyond the vocabulary type ([`crate::radius`]).
impl Radius {
    /// The largest radius over `cloud`'s points (0 for an empty cloud).
    pub fn max_over(self, cloud: &SurfaceCloud) -> f32 {
        match self {
            Self::Metric(r) if !cloud.is_empty() => r,
            Self::Metric(_) => 0.0,
            Self::Relative(share) => share * cloud.depths.iter().copied().fold(0.0, f32::max),
        }
    }
}

/// The NSO parameters, recorded with every output.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NsoParams {
    pub radius: Radius,
    pub weighting: NormalWeighting,
}

impl Default for NsoParams {
    fn default() -> Self {
        Self { radius: Radius::Metric(Radius::METRIC_DEFAULT), weighting: NormalWeighting::Cos01 }
    }
}

impl NsoParams {
    pub fn validate(&self) -> Result<()> {
        self.radius.validate()
    }
}

/// Each point's squared search radius: one for all, or its share of the point's depth.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Radii<'a> {
    Constant(f32),
    Relative { share: f32, depths: &'a [f32] },
}

impl<'a> Radii<'a> {
    pub(crate) fn of(radius: Radius, cloud: &'a SurfaceCloud) -> Result<Self> {
        match radius {
            Radius::Metric(r) => Ok(Self::Constant(r)),
            Radius::Relative(share) if cloud.depths.len() == cloud.len() => {
                Ok(Self::Relative { share, depths: &cloud.depths })
            }
            Radius::Relative(_) => Err(GeometryError::InvalidParameter(
                "a relative NSO radius needs clouds built from depth maps (each point's depth)".into(),
            )),
        }
    }

    #[inline]
    fn at(&self, i: usize) -> f32 {
        match self {
            Self::Constant(r) => *r,
            Self::Relative { share, depths } => share * depths[i],
        }
    }
}

/// Overlap of x onto y.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct DirectedOverlap {
    /// Σ weights of x's points that have a neighbour in y.
    pub weighted: f64,
    /// How many of x's points have a neighbour in y (unweighted).
    pub hits: u32,
    /// How many points x has.
    pub points: u32,
}

impl DirectedOverlap {
    /// NSO(x→y) in [0, 1]; 0 for an empty cloud.
    pub fn nso(&self) -> f64 {
        if self.points == 0 {
            0.0
        } else {
            self.weighted / self.points as f64
        }
    }
}

/// Both directions of one pair.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PairOverlap {
    /// x → y
    pub forward: DirectedOverlap,
    /// y → x
    pub backward: DirectedOverlap,
}

impl PairOverlap {
    /// NSO_sym = ½ (NSO(x→y) + NSO(y→x)).
    pub fn symmetric(&self) -> f64 {
        0.5 * (self.forward.nso() + self.backward.nso())
    }
}

/// Folds `visit(acc, i, j)` over every point `i` of `points` whose nearest neighbour
/// within the radius is point `j` of the indexed cloud; points without one are skipped.
/// Parallel over fixed chunks of consecutive points, each searched with the previous
/// answer as its hint; returns one accumulator per chunk, in order, so that combining them
/// in order does not depend on how rayon splits the work.
///
/// Points without a neighbour come in runs (a wall the other camera does not see), and
/// proving a miss is a search's most expensive case. So a miss also measures its clearance
/// D, the distance to the nearest indexed point (up to three radii): a later point closer
/// than D − r to this one has no indexed point within r, and its miss needs no search. Only
/// where consecutive points lie within a radius of each other (full-resolution clouds, not
/// sparse samples) can that pay for the second search, so only there is it made.
pub(crate) fn fold_neighbours<A: Send>(
    points: &[Point3],
    index: &impl NeighbourIndex,
    radii: Radii<'_>,
    init: impl Fn() -> A + Sync,
    visit: impl Fn(A, usize, u32) -> A + Sync,
) -> Vec<A> {
    points
        .par_chunks(CHUNK)
        .enumerate()
        .map(|(c, chunk)| {
            let mut run = SearchRun::new();
            chunk.iter().enumerate().fold(init(), |acc, (k, p)| {
                let i = c * CHUNK + k;
                match run.nearest(index, p, radii.at(i)) {
                    Some(j) => visit(acc, i, j),
                    None => acc,
                }
            })
        })
        .collect()
}

/// Points per chunk of [`fold_neighbours`]: each chunk is searched (and summed) on its own.
const CHUNK: usize = 2048;

/// The state of one thread's sequence of searches: the index's hint, and the clearance of
/// the last dense miss (see [`fold_neighbours`]).
struct SearchRun {
    hint: u32,
    /// A point and its clearance D (no indexed point is closer): a later point q with
    /// |q − p| + r_q < D has no indexed point within its radius r_q.
    clear: (Point3, f32),
    previous: Point3,
}

impl SearchRun {
    const CLEARANCE: f32 = 3.0;

    fn new() -> Self {
        Self { hint: u32::MAX, clear: ([f32::NAN; 3], 0.0), previous: [f32::NAN; 3] }
    }

    /// The nearest indexed point within `radius` of `p`, if any.
    #[inline]
    fn nearest(&mut self, index: &impl NeighbourIndex, p: &Point3, radius: f32) -> Option<u32> {
        let radius_sq = radius * radius;
        let dense = squared_distance(p, &self.previous) < radius_sq;
        self.previous = *p;
        // Covers the single-precision rounding of the distances (~1e-7 relative) with room.
        let margin = 1e-4 * radius;
        let reach = self.clear.1 - radius - margin;
        if reach > 0.0 && squared_distance(p, &self.clear.0) < reach * reach {
            return None;
        }
        match index.nearest_within_hinted(p, radius_sq, &mut self.hint) {
            Some(found) => Some(found.index),
            None if !dense => None,
            None => {
                let far_sq = Self::CLEARANCE * Self::CLEARANCE * radius_sq;
                let clearance = index
                    .nearest_within_hinted(p, far_sq, &mut self.hint)
                    .map_or(Self::CLEARANCE * radius, |far| far.squared_distance.sqrt());
                self.clear = (*p, clearance);
                None
            }
        }
    }
}

/// Queries searched together per batch of [`overlaps_onto_many`] (at least one cloud).
pub const BATCH_QUERIES: usize = 1 << 20;
/// What a batch's buffers take per query at most (the buckets, then the ordered queries,
/// their results and weights).
pub const QUERY_BYTES: u64 = 44;

/// A query of [`overlaps_onto_many`], copied out of its cloud into search order so the
/// search reads memory in sequence.
#[derive(Debug, Clone, Copy)]
struct OrderedQuery {
    point: Point3,
    radius: f32,
    /// Its place among the batch's points (clouds one after another).
    flat: u32,
}

/// The batch's points in the index's preferred order: counted into their locality
/// buckets and copied there (a counting sort), in their own order within a bucket.
fn ordered_queries(
    batch: &[&SurfaceCloud],
    radii: &[Radii<'_>],
    index: &impl NeighbourIndex,
) -> Vec<OrderedQuery> {
    let buckets: Vec<Vec<u32>> =
        batch.par_iter().map(|x| x.points.par_iter().map(|p| index.locality(p)).collect()).collect();
    let mut next = vec![0usize; index.locality_buckets() as usize + 1];
    for &b in buckets.iter().flatten() {
        next[b as usize + 1] += 1;
    }
    for b in 1..next.len() {
        next[b] += next[b - 1];
    }
    let mut ordered = vec![OrderedQuery { point: [0.0; 3], radius: 0.0, flat: 0 }; next[next.len() - 1]];
    let mut flat = 0u32;
    for ((x, r), bs) in batch.iter().zip(radii).zip(&buckets) {
        for (i, (p, &b)) in x.points.iter().zip(bs).enumerate() {
            let slot = &mut next[b as usize];
            ordered[*slot] = OrderedQuery { point: *p, radius: r.at(i), flat };
            *slot += 1;
            flat += 1;
        }
    }
    ordered
}

/// NSO of every cloud of `xs` onto one indexed cloud, bit for bit what [`directed_overlap`]
/// gives for each, found faster: the points of many clouds are searched together in the
/// order the index prefers ([`NeighbourIndex::locality`]: for the pixel index, where
/// they land in its image, then by depth), so that consecutive searches start next to each
/// other's answers and runs of misses are proven together. Each point's weight is then summed
/// per cloud in [`fold_neighbours`]' order, so the sums do not depend on the search order.
pub(crate) fn overlaps_onto_many(
    xs: &[&SurfaceCloud],
    y_normals: &[Point3],
    y_len: usize,
    y_index: &impl NeighbourIndex,
    params: &NsoParams,
) -> Result<Vec<DirectedOverlap>> {
    let mut out = Vec::with_capacity(xs.len());
    search_onto_many(xs, y_normals, y_len, y_index, params, false, |x, weights, _| {
        out.push(summed(weights, x.len()));
    })?;
    Ok(out)
}

/// A cloud's overlap from its points' weights (NaN: no neighbour), summed per
/// [`fold_neighbours`] chunk and then over chunks, as [`overlap_onto`] sums them.
pub(crate) fn summed(weights: &[f64], points: usize) -> DirectedOverlap {
    let (weighted, hits) = weights
        .chunks(CHUNK)
        .map(|c| c.iter().filter(|w| !w.is_nan()).fold((0.0f64, 0u32), |(s, h), &w| (s + w, h + 1)))
        .fold((0.0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
    DirectedOverlap { weighted, hits, points: points as u32 }
}

/// Searches the points of every cloud of `xs` in the indexed cloud (see
/// [`overlaps_onto_many`]) and hands each cloud, in order, to `per_cloud` with its points'
/// weights (NaN: no neighbour within the radius) and, when `neighbours`, the index of each
/// point's nearest neighbour (undefined where the weight is NaN; empty otherwise).
#[allow(clippy::too_many_arguments, reason = "the searched cloud's parts, and what to report")]
pub(crate) fn search_onto_many(
    xs: &[&SurfaceCloud],
    y_normals: &[Point3],
    y_len: usize,
    y_index: &impl NeighbourIndex,
    params: &NsoParams,
    neighbours: bool,
    mut per_cloud: impl FnMut(&SurfaceCloud, &[f64], &[u32]),
) -> Result<()> {
    params.validate()?;
    let weighting = params.weighting;
    if weighting.needs_normals()
        && (y_normals.len() != y_len || xs.iter().any(|x| x.normals.len() != x.len()))
    {
        return Err(GeometryError::InvalidParameter(format!(
            "{weighting:?} weighting needs clouds built with normals"
        )));
    }
    let radii: Vec<Radii<'_>> = xs.iter().map(|x| Radii::of(params.radius, x)).collect::<Result<_>>()?;
    let mut first = 0;
    while first < xs.len() {
        // A batch of whole clouds of at most BATCH_QUERIES points (at least one cloud).
        let mut last = first + 1;
        let mut size = xs[first].len();
        while last < xs.len() && size + xs[last].len() <= BATCH_QUERIES {
            size += xs[last].len();
            last += 1;
        }
        let (batch, batch_radii) = (&xs[first..last], &radii[first..last]);
        let offsets: Vec<usize> = batch
            .iter()
            .scan(0, |o, x| {
                let start = *o;
                *o += x.len();
                Some(start)
            })
            .collect();
        let ordered = ordered_queries(batch, batch_radii, y_index);
        // Each query's neighbour and weight, found in locality order.
        let found: Vec<Vec<(u32, u32, f64)>> = ordered
            .par_chunks(CHUNK)
            .map(|chunk| {
                let mut run = SearchRun::new();
                chunk
                    .iter()
                    .filter_map(|q| {
                        let j = run.nearest(y_index, &q.point, q.radius)?;
                        let w = match weighting {
                            NormalWeighting::None => 1.0,
                            kind => {
                                let k = offsets.partition_point(|&o| o <= q.flat as usize) - 1;
                                let i = q.flat as usize - offsets[k];
                                kind.weight(&batch[k].normals[i], &y_normals[j as usize])
                            }
                        };
                        Some((q.flat, j, w))
                    })
                    .collect()
            })
            .collect();
        drop(ordered);
        let mut weights = vec![f64::NAN; size];
        let mut nearest = if neighbours { vec![u32::MAX; size] } else { Vec::new() };
        for (flat, j, w) in found.into_iter().flatten() {
            weights[flat as usize] = w;
            if neighbours {
                nearest[flat as usize] = j;
            }
        }
        for (x, &o) in batch.iter().zip(&offsets) {
            let mine = if neighbours { &nearest[o..o + x.len()] } else { &[][..] };
            per_cloud(x, &weights[o..o + x.len()], mine);
        }
        first = last;
    }
    Ok(())
}

/// Overlap of `x` onto `y`, where `y_index` indexes `y.points`. Parallel over x's points.
/// With a normal weighting both clouds must carry normals.
pub fn directed_overlap(
    x: &SurfaceCloud,
    y: &SurfaceCloud,
    y_index: &impl NeighbourIndex,
    params: &NsoParams,
) -> Result<DirectedOverlap> {
    overlap_onto(x, &y.normals, y.len(), y_index, params)
}

/// [`directed_overlap`] onto an indexed cloud of `y_len` points given by its normals alone
/// (empty without normals).
pub(crate) fn overlap_onto(
    x: &SurfaceCloud,
    y_normals: &[Point3],
    y_len: usize,
    y_index: &impl NeighbourIndex,
    params: &NsoParams,
) -> Result<DirectedOverlap> {
    params.validate()?;
    if params.weighting.needs_normals() && (x.normals.len() != x.len() || y_normals.len() != y_len) {
        return Err(GeometryError::InvalidParameter(format!(
            "{:?} weighting needs clouds built with normals",
            params.weighting
        )));
    }
    let partial = fold_neighbours(
        &x.points,
        y_index,
        Radii::of(params.radius, x)?,
        || (0.0f64, 0u32),
        |(w, h), i, j| {
            let weight = match params.weighting {
                NormalWeighting::None => 1.0,
                kind => kind.weight(&x.normals[i], &y_normals[j as usize]),
            };
            (w + weight, h + 1)
        },
    );
    let (weighted, hits) = partial.iter().fold((0.0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
    Ok(DirectedOverlap { weighted, hits, points: x.points.len() as u32 })
}

/// Both directions of (x, y), each cloud with its own index.
pub fn pair_overlap(
    x: &SurfaceCloud,
    x_index: &impl NeighbourIndex,
    y: &SurfaceCloud,
    y_index: &impl NeighbourIndex,
    params: &NsoParams,
) -> Result<PairOverlap> {
    Ok(PairOverlap {
        forward: directed_overlap(x, y, y_index, params)?,
        backward: directed_overlap(y, x, x_index, params)?,
    })
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};

    use super::*;
    use crate::neighbours::{BruteForce, KdTree, VoxelGrid};

    /// The paper's definition computed the way the released generator did: a full distance
    /// matrix, nearest neighbour per row, weights from the normals.
    fn distance_matrix_nso(x: &SurfaceCloud, y: &SurfaceCloud, params: &NsoParams) -> f64 {
        let r = params.radius.as_metric().unwrap();
        let r2 = r * r;
        let mut sum = 0.0;
        for (i, p) in x.points.iter().enumerate() {
            let dists: Vec<f32> = y
                .points
                .iter()
                .map(|q| {
                    (p[0] - q[0]) * (p[0] - q[0])
                        + (p[1] - q[1]) * (p[1] - q[1])
                        + (p[2] - q[2]) * (p[2] - q[2])
                })
                .collect();
            let (j, d) = dists.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1)).unwrap();
            if *d <= r2 {
                let (a, b) = (x.normals[i], y.normals[j]);
                let cos = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]) as f64;
                sum += match params.weighting {
                    NormalWeighting::None => 1.0,
                    NormalWeighting::Cos01 if cos.is_nan() => 0.0,
                    NormalWeighting::Cos01 => (cos + 1.0) / 2.0,
                    NormalWeighting::Cos if cos.is_nan() => 0.0,
                    NormalWeighting::Cos => cos.max(0.0),
                };
            }
        }
        sum / x.points.len() as f64
    }

    fn random_cloud(rng: &mut impl Rng, n: usize, offset: f32) -> SurfaceCloud {
        let points: Vec<Point3> = (0..n)
            .map(|_| {
                [rng.random_range(0.0..1.0) + offset, rng.random_range(0.0..1.0), rng.random_range(0.0..0.1)]
            })
            .collect();
        let normals = (0..n)
            .map(|i| {
                if i % 17 == 0 {
                    return [f32::NAN; 3];
                }
                let v: [f32; 3] =
                    [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
                let norm = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
                [v[0] / norm, v[1] / norm, v[2] / norm]
            })
            .collect();
        SurfaceCloud { points, normals, valid_pixels: n, pixels: Vec::new(), depths: Vec::new() }
    }

    #[test]
    fn indexes_give_exactly_the_brute_force_overlap() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let x = random_cloud(&mut rng, 1500, 0.0);
        let y = random_cloud(&mut rng, 1200, 0.4);
        for weighting in [NormalWeighting::None, NormalWeighting::Cos01, NormalWeighting::Cos] {
            let params = NsoParams { radius: Radius::Metric(0.04), weighting };
            let want = distance_matrix_nso(&x, &y, &params);
            let brute = directed_overlap(&x, &y, &BruteForce { points: &y.points }, &params).unwrap();
            let tree = directed_overlap(&x, &y, &KdTree::build(&y.points), &params).unwrap();
            let grid = directed_overlap(&x, &y, &VoxelGrid::build(&y.points, 0.04), &params).unwrap();
            assert_eq!(tree, brute, "{weighting:?}");
            assert_eq!(grid.hits, brute.hits);
            assert!((grid.weighted - brute.weighted).abs() < 1e-9);
            assert!((brute.nso() - want).abs() < 1e-12, "{weighting:?}: {} vs {want}", brute.nso());
            assert!(want > 0.05 && want < 0.6, "overlap should be partial: {want}");
        }
    }

    /// Counts the searches an index answers.
    struct Counting<'a> {
        inner: BruteForce<'a>,
        searches: std::sync::atomic::AtomicUsize,
    }

    impl NeighbourIndex for Counting<'_> {
        fn nearest_within(&self, query: &Point3, radius_sq: f32) -> Option<crate::Neighbour> {
            self.searches.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            self.inner.nearest_within(query, radius_sq)
        }
    }

    #[test]
    fn runs_of_misses_are_proven_without_searching_and_stay_exact() {
        // x: a 1 cm grid on a 1.5 m × 0.6 m wall, in image order. y: its left sixth, strips
        // 4.5 and 5.5 cm in front of it (just inside and just outside the radius), and one
        // 3 cm in front after a long gap.
        let grid = |u0: usize, u1: usize, z: f32| -> Vec<Point3> {
            (0..60).flat_map(|v| (u0..u1).map(move |u| [u as f32 * 0.01, v as f32 * 0.01, z])).collect()
        };
        let mut y_points = grid(0, 27, 0.0);
        y_points.extend(grid(40, 46, 0.045));
        y_points.extend(grid(60, 66, 0.055));
        // An island after a long gap: a miss's clearance must see it coming.
        y_points.extend(grid(100, 104, 0.03));
        let cloud = |points: Vec<Point3>| {
            let normals = vec![[0.0, 0.0, 1.0]; points.len()];
            SurfaceCloud {
                valid_pixels: points.len(),
                points,
                normals,
                pixels: Vec::new(),
                depths: Vec::new(),
            }
        };
        let (x, y) = (cloud(grid(0, 150, 0.0)), cloud(y_points));
        let params = NsoParams { radius: Radius::Metric(0.05), weighting: NormalWeighting::Cos01 };
        let index = Counting { inner: BruteForce { points: &y.points }, searches: Default::default() };
        let got = directed_overlap(&x, &y, &index, &params).unwrap();
        // Every point on its own, without the fold: the reference.
        let want_hits = x.points.iter().filter(|p| index.inner.nearest_within(p, 0.0025).is_some()).count();
        assert_eq!(got.hits as usize, want_hits);
        assert!((got.nso() - distance_matrix_nso(&x, &y, &params)).abs() < 1e-12);
        assert!(want_hits > 1000 && want_hits < 4000, "{want_hits}");
        for other in [
            directed_overlap(&x, &y, &KdTree::build(&y.points), &params).unwrap(),
            directed_overlap(&x, &y, &VoxelGrid::build(&y.points, 0.05), &params).unwrap(),
        ] {
            assert_eq!(other.hits, got.hits);
            assert!((other.weighted - got.weighted).abs() < 1e-9);
        }
        let searches = index.searches.load(std::sync::atomic::Ordering::Relaxed);
        // Without the proofs every point would take a search and every miss a second one.
        assert!(
            searches < x.len() * 4 / 5,
            "misses should mostly be proven: {searches} searches for {} points",
            x.len()
        );
    }

    /// An 80×60 camera at (x, 0, 0) looking along +z.
    fn camera(x: f64) -> crate::Camera {
        crate::Camera {
            intrinsics: crate::Intrinsics::new(60.0, 60.0, 40.0, 30.0).unwrap(),
            width: 80,
            height: 60,
            world_from_camera: crate::Pose::new(
                nalgebra::Matrix3::identity(),
                nalgebra::Vector3::new(x, 0.0, 0.0),
            )
            .unwrap(),
        }
    }

    /// Every valid pixel of `depth` seen by `camera`, with 3×3 normals.
    fn every_pixel(depth: &crate::DepthMap, camera: &crate::Camera) -> SurfaceCloud {
        let options = crate::CloudOptions {
            sampling: crate::PointSampling::All,
            normals: Some(crate::NormalSupport::Pixels3x3),
        };
        SurfaceCloud::from_depth(depth, camera, &options).unwrap()
    }

    #[test]
    fn many_clouds_searched_together_give_each_cloud_its_own_overlap_bit_for_bit() {
        // Two depth maps of a tilted wall seen by cameras a little apart: the second one
        // indexed by pixels, the first and some random clouds searched in it together.
        use crate::{Camera, DepthMap, PixelIndex};
        let wall = |cam: &Camera| {
            let values = (0..60)
                .flat_map(|v| (0..80).map(move |u| (u, v)))
                .map(|(u, v)| {
                    1.0 + 0.004 * u as f32 + 0.002 * v as f32 + if (u * v) % 7 == 0 { 0.01 } else { 0.0 }
                })
                .collect();
            every_pixel(&DepthMap::new(80, 60, values).unwrap(), cam)
        };
        let (a, b) = (wall(&camera(0.0)), wall(&camera(0.15)));
        let index = PixelIndex::build(&b, &camera(0.15)).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let mut clouds = vec![a];
        for k in 0..5 {
            let mut c = random_cloud(&mut rng, 700 + 300 * k, -0.5);
            c.points.iter_mut().for_each(|p| p[2] += 1.0);
            clouds.push(c);
        }
        let refs: Vec<&SurfaceCloud> = clouds.iter().collect();
        for weighting in [NormalWeighting::None, NormalWeighting::Cos01, NormalWeighting::Cos] {
            let params = NsoParams { radius: Radius::Metric(0.05), weighting };
            let together = overlaps_onto_many(&refs, &b.normals, b.len(), &index, &params).unwrap();
            for (x, got) in clouds.iter().zip(&together) {
                let alone = directed_overlap(x, &b, &index, &params).unwrap();
                assert_eq!(*got, alone, "{weighting:?}");
                let brute = directed_overlap(x, &b, &BruteForce { points: &b.points }, &params).unwrap();
                assert_eq!(got.hits, brute.hits);
            }
            assert!(together[0].nso() > 0.3 && together[0].nso() < 0.99, "{}", together[0].nso());
        }
    }

    #[test]
    fn per_cell_overlaps_bin_each_points_brute_force_neighbour_and_keep_the_overlaps() {
        // A wall tilted about the x axis, seen by two cameras 0.2 apart along x, on a grid
        // whose cells do not divide the 80×60 image evenly.
        use crate::{CellGrid, DepthMap, IndexedSurface};
        let wall = |cam: &crate::Camera, sampling| {
            let values: Vec<f32> = (0..60)
                .flat_map(|v| (0..80).map(move |u| (u, v)))
                .map(|(_, v)| 1.0 + 0.004 * v as f32)
                .collect();
            let depth = DepthMap::new(80, 60, values).unwrap();
            let options = crate::CloudOptions { sampling, normals: Some(crate::NormalSupport::Pixels3x3) };
            SurfaceCloud::from_depth(&depth, cam, &options).unwrap()
        };
        let grid = CellGrid::new(7, 9).unwrap();
        let x = wall(&camera(0.0), crate::PointSampling::Random { count: 1500, seed: 3 });
        let y_cloud = wall(&camera(0.2), crate::PointSampling::All);
        let y = IndexedSurface::new(y_cloud.clone(), &camera(0.2));
        for weighting in [NormalWeighting::None, NormalWeighting::Cos01] {
            let params = NsoParams { radius: Radius::Metric(0.03), weighting };
            let cells = y.cell_overlaps_of(&[(&x, (80, 60)), (&y_cloud, (80, 60))], &params, grid).unwrap();
            let plain = y.overlaps_of(&[&x, &y_cloud], &params).unwrap();
            for (c, p) in cells.iter().zip(&plain) {
                assert_eq!(c.overlap, *p, "the overlaps are unchanged");
            }
            let mut source = vec![0.0f64; grid.cells()];
            let mut target = vec![0.0f64; grid.cells()];
            let brute = BruteForce { points: &y_cloud.points };
            for (i, p) in x.points.iter().enumerate() {
                if let Some(n) = brute.nearest_within(p, 0.03 * 0.03) {
                    let w = match weighting {
                        NormalWeighting::None => 1.0,
                        kind => kind.weight(&x.normals[i], &y_cloud.normals[n.index as usize]),
                    };
                    source[grid.cell_of(x.pixels[i], 80, 60)] += w;
                    target[grid.cell_of(y_cloud.pixels[n.index as usize], 80, 60)] += w;
                }
            }
            for (got, want) in [(&cells[0].source, &source), (&cells[0].target, &target)] {
                for (g, w) in got.iter().zip(want) {
                    assert!((g - w).abs() < 1e-9, "{weighting:?}: {g} vs {w}");
                }
            }
            assert!(source.iter().filter(|&&v| v > 0.0).count() > 20, "the wall spans many cells");
            assert!(cells[0].overlap.nso() > 0.2 && cells[0].overlap.nso() < 0.95);
            // Each point of y finds itself: its cells hold its own points, unweighted.
            if weighting == NormalWeighting::None {
                let own = grid.counts(&y_cloud, 80, 60).unwrap();
                for (k, &n) in own.iter().enumerate() {
                    assert_eq!((cells[1].source[k], cells[1].target[k]), (n as f64, n as f64), "cell {k}");
                }
            }
        }
        let sparse = SurfaceCloud { pixels: Vec::new(), ..x.clone() };
        let params = NsoParams::default();
        assert!(y.cell_overlaps_of(&[(&sparse, (80, 60))], &params, grid).is_err(), "pixels are required");
    }

    #[test]
    fn a_relative_radius_scales_with_each_points_depth_as_brute_force_says() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
        let mut x = random_cloud(&mut rng, 1500, 0.0);
        let y = random_cloud(&mut rng, 1200, 0.4);
        x.depths = (0..x.len()).map(|_| rng.random_range(0.5..4.0f32)).collect();
        for weighting in [NormalWeighting::None, NormalWeighting::Cos01] {
            let params = NsoParams { radius: Radius::Relative(0.015), weighting };
            let brute = BruteForce { points: &y.points };
            let (mut hits, mut weighted) = (0u32, 0.0f64);
            for (i, p) in x.points.iter().enumerate() {
                let r = 0.015 * x.depths[i];
                if let Some(n) = brute.nearest_within(p, r * r) {
                    hits += 1;
                    weighted += match weighting {
                        NormalWeighting::None => 1.0,
                        kind => kind.weight(&x.normals[i], &y.normals[n.index as usize]),
                    };
                }
            }
            let tree = directed_overlap(&x, &y, &KdTree::build(&y.points), &params).unwrap();
            assert_eq!(tree.hits, hits, "{weighting:?}");
            assert!((tree.weighted - weighted).abs() < 1e-9);
            let many = overlaps_onto_many(&[&x, &x], &y.normals, y.len(), &KdTree::build(&y.points), &params)
                .unwrap();
            assert_eq!(many, vec![tree, tree]);
            let metric = directed_overlap(
                &x,
                &y,
                &KdTree::build(&y.points),
                &NsoParams { radius: Radius::Metric(0.015), weighting },
            )
            .unwrap();
            assert!(
                tree.hits > metric.hits + 50,
                "deeper points reach farther: {} vs {}",
                tree.hits,
                metric.hits
            );
        }
        // Without depths a relative radius is refused.
        let bare = SurfaceCloud { depths: Vec::new(), ..x };
        let params = NsoParams { radius: Radius::Relative(0.015), weighting: NormalWeighting::None };
        assert!(directed_overlap(&bare, &y, &KdTree::build(&y.points), &params).is_err());
    }

    #[test]
    fn a_relative_radius_equals_the_metric_one_on_a_wall_at_the_reference_depth() {
        use crate::{Camera, DepthMap, PixelIndex};
        let wall = |cam: &Camera, dz: f32| {
            every_pixel(&DepthMap::new(80, 60, vec![Radius::REFERENCE_DEPTH + dz; 80 * 60]).unwrap(), cam)
        };
        // The second wall 4 cm behind: within 5 cm, so hits depend on the radius near 5 cm.
        let (a, b) = (wall(&camera(0.0), 0.0), wall(&camera(0.7), 0.04));
        let index = PixelIndex::build(&b, &camera(0.7)).unwrap();
        let at = |radius| {
            directed_overlap(&a, &b, &index, &NsoParams { radius, weighting: NormalWeighting::Cos01 })
                .unwrap()
        };
        let relative = at(Radius::Relative(Radius::RELATIVE_DEFAULT));
        assert_eq!(relative, at(Radius::Metric(Radius::METRIC_DEFAULT)));
        assert!(relative.nso() > 0.2 && relative.nso() < 0.9, "{}", relative.nso());
        assert_eq!(at(Radius::Relative(0.015)).hits, 0, "3 cm at 2 m does not reach a wall 4 cm behind");
    }

    #[test]
    fn radii_parse_print_and_record_both_forms() {
        assert_eq!("0.05".parse::<Radius>().unwrap(), Radius::Metric(0.05));
        assert_eq!("2.5%".parse::<Radius>().unwrap(), Radius::Relative(0.025));
        assert_eq!(Radius::Relative(0.025).to_string(), "2.5%");
        assert!("-1".parse::<Radius>().unwrap_err().contains("(0, 1e6]"));
        assert!("150%"
            .parse::<Radius>()
            .unwrap_err()
            .contains("150% is not a share of the depth in (0, 100)%"));
        // Beyond f32 (once reported as "got inf") and beyond what the footprints can grid.
        for huge in ["1e38", "1e308", "NaN", "inf"] {
            assert!(huge.parse::<Radius>().unwrap_err().starts_with(huge), "{huge}");
            assert!(Radius::Metric(huge.parse().unwrap()).validate().is_err(), "{huge}");
        }
        assert!("five".parse::<Radius>().is_err());
        for r in [Radius::Metric(0.05), Radius::Relative(0.025)] {
            let json = serde_json::to_string(&r).unwrap();
            assert_eq!(serde_json::from_str::<Radius>(&json).unwrap(), r, "{json}");
        }
        assert_eq!(serde_json::to_string(&Radius::Relative(0.025)).unwrap(), r#"{"relative":0.025}"#);
        assert_eq!(
            serde_json::from_str::<Radius>("0.1").unwrap(),
            Radius::Metric(0.1),
            "bare numbers are metric"
        );
    }

    #[test]
    fn self_overlap_is_one_and_disjoint_is_zero() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut x = random_cloud(&mut rng, 500, 0.0);
        x.normals.iter_mut().for_each(|n| *n = [0.0, 0.0, 1.0]);
        let params = NsoParams::default();
        let tree = KdTree::build(&x.points);
        assert_eq!(directed_overlap(&x, &x, &tree, &params).unwrap().nso(), 1.0);
        let far = random_cloud(&mut rng, 500, 5.0);
        let pair = pair_overlap(&x, &tree, &far, &KdTree::build(&far.points), &params).unwrap();
        assert_eq!(pair.symmetric(), 0.0);
        let no_normals = SurfaceCloud { normals: Vec::new(), ..x.clone() };
        assert!(directed_overlap(&no_normals, &x, &tree, &params).is_err());
    }
}
