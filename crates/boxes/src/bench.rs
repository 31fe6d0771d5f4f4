//! The query benchmark (`boxoverlap bench query`): random galleries, every strategy timed
//! in the same run on the same queries, reported as ms per query and ratios to the flat
//! scan. Benchmarks are not tests: nothing here asserts a time.

use std::fmt;
use std::time::Instant;

use serde::Serialize;

use crate::algebra::{hard_nbo, smooth_nbo, BoxEmbedding, DEFAULT_RHO};
use crate::error::{BoxesError, Result};
use crate::index::{GalleryIndex, Hit, Ranking, Strategy};

/// A small deterministic generator (SplitMix64), so benchmarks and tests need no RNG crate.
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// A generator from a seed.
    #[must_use]
    pub fn new(seed: u64) -> Self {
        SplitMix64(seed)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        let u = 1.0 - self.uniform();
        let v = self.uniform();
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

/// How random benchmark boxes are drawn.
///
/// Trained boxes are not independent per dimension: an image that sees much of a scene has
/// a large box in every dimension. So each box gets one global log-size g ~ N(0, σ_g) and
/// per-dimension jitter; sides = exp(g + σ_d·ε) · `side`. A gallery covers several places
/// (`places`): each box belongs to a random place whose centre is N(0, 1)·`place_scale`
/// per dimension, and its own centre is the place's plus N(0, 1)·`centre_scale`. At D = 32
/// independent offsets must be small for NBOs not to vanish: with the defaults, pairs of one
/// place have enclosures spread over [0, 1] (median ≈ 0.15), pairs of different places have
/// NBO ≈ 0 (see [`NboSummary`]). `places = 1` is the worst case for pruning: every box is
/// near every query.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BoxDistribution {
    /// Scale of the centres' normal distribution.
    pub centre_scale: f64,
    /// Median side length.
    pub side: f64,
    /// Standard deviation of a box's global log side.
    pub global_log_sd: f64,
    /// Standard deviation of the per-dimension log side jitter.
    pub dim_log_sd: f64,
    /// Number of places the gallery covers.
    pub places: u64,
    /// Scale of the places' centres.
    pub place_scale: f64,
}

impl Default for BoxDistribution {
    fn default() -> Self {
        BoxDistribution {
            centre_scale: 0.05,
            side: 1.0,
            global_log_sd: 0.04,
            dim_log_sd: 0.01,
            places: 16,
            place_scale: 0.25,
        }
    }
}

impl BoxDistribution {
    /// One random box of dimension `dim`.
    pub fn sample(&self, dim: usize, rng: &mut SplitMix64) -> BoxEmbedding {
        let g = self.global_log_sd * rng.normal();
        let place = rng.next_u64() % self.places.max(1);
        let mut place_rng = SplitMix64::new(place.wrapping_mul(0x2545_f491_4f6c_dd1d) ^ 0x9e37);
        let place_scale = if self.places > 1 { self.place_scale } else { 0.0 };
        let centre: Vec<f32> = (0..dim)
            .map(|_| (place_scale * place_rng.normal() + self.centre_scale * rng.normal()) as f32)
            .collect();
        let size: Vec<f32> = (0..dim)
            .map(|_| (self.side * (g + self.dim_log_sd * rng.normal()).exp()).max(1e-3) as f32)
            .collect();
        #[allow(clippy::expect_used, reason = "generated sides are positive")]
        BoxEmbedding::from_center_size(&centre, &size).expect("positive sides")
    }

    /// Row-major N×D lower and upper corners of `n` random boxes.
    pub fn sample_corners(&self, n: usize, dim: usize, seed: u64) -> (Vec<f32>, Vec<f32>) {
        let mut rng = SplitMix64::new(seed);
        let (mut lower, mut upper) = (Vec::with_capacity(n * dim), Vec::with_capacity(n * dim));
        for _ in 0..n {
            let b = self.sample(dim, &mut rng);
            lower.extend_from_slice(b.lower());
            upper.extend_from_slice(b.upper());
        }
        (lower, upper)
    }
}

/// Quantiles of the enclosure of random pairs, and the hard–smoothed difference.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NboSummary {
    /// Pairs sampled.
    pub pairs: usize,
    /// Share of pairs with NBO exactly 0.
    pub zero: f64,
    /// Share with NBO ≥ 0.1.
    pub above_0_1: f64,
    /// Share with NBO ≥ 0.5.
    pub above_0_5: f64,
    /// 10th, 50th, 90th, 99th percentile.
    pub quantiles: [f64; 4],
    /// Median, 99th percentile and maximum of |smoothed (ρ = 5) − hard| NBO.
    pub smooth_diff: [f64; 3],
}

fn quantile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

/// Summarises hard NBO(x→y) over `pairs` random pairs from `dist`.
pub fn nbo_summary(dist: &BoxDistribution, dim: usize, pairs: usize, seed: u64) -> Result<NboSummary> {
    if pairs == 0 {
        return Err(BoxesError::InvalidParameter("need at least one pair".into()));
    }
    let mut rng = SplitMix64::new(seed);
    let mut hard = Vec::with_capacity(pairs);
    let mut diff = Vec::with_capacity(pairs);
    for _ in 0..pairs {
        let (x, y) = (dist.sample(dim, &mut rng), dist.sample(dim, &mut rng));
        let h = hard_nbo(&x, &y)?;
        diff.push((f64::from(smooth_nbo(&x, &y, DEFAULT_RHO)?) - h).abs());
        hard.push(h);
    }
    hard.sort_by(f64::total_cmp);
    diff.sort_by(f64::total_cmp);
    let share = |f: &dyn Fn(f64) -> bool| hard.iter().filter(|&&v| f(v)).count() as f64 / pairs as f64;
    Ok(NboSummary {
        pairs,
        zero: share(&|v| v == 0.0),
        above_0_1: share(&|v| v >= 0.1),
        above_0_5: share(&|v| v >= 0.5),
        quantiles: [0.1, 0.5, 0.9, 0.99].map(|p| quantile(&hard, p)),
        smooth_diff: [quantile(&diff, 0.5), quantile(&diff, 0.99), diff[pairs - 1]],
    })
}

/// What to benchmark.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct QueryBenchConfig {
    /// Box dimension D.
    pub dim: usize,
    /// Results per query.
    pub k: usize,
    /// Gallery sizes.
    pub sizes: Vec<usize>,
    /// Distinct queries timed per strategy (the time is their mean).
    pub queries: usize,
    /// What to rank by.
    pub ranking: Ranking,
    /// Random boxes.
    pub distribution: BoxDistribution,
    /// Seed of galleries and queries.
    pub seed: u64,
}

impl Default for QueryBenchConfig {
    fn default() -> Self {
        QueryBenchConfig {
            dim: 32,
            k: 10,
            sizes: vec![10_000, 100_000, 1_000_000],
            queries: 20,
            ranking: Ranking::Enclosure,
            distribution: BoxDistribution::default(),
            seed: 7,
        }
    }
}

/// Timings of one gallery size.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct QueryBenchRow {
    /// Gallery size N.
    pub size: usize,
    /// ms per query of the flat scan (the baseline).
    pub flat_ms: f64,
    /// ms per query of the filtered scan.
    pub filtered_ms: f64,
    /// ms per query of the tree.
    pub tree_ms: f64,
    /// What `Auto` resolves to at this size (`Auto` itself: the adaptive tree/filtered).
    pub auto: Strategy,
    /// ms per query of `Auto`.
    pub auto_ms: f64,
    /// Seconds to build the index, the tree and the 8-bit codes.
    pub build_s: [f64; 3],
    /// Mean k-th score of the queries (how selective the top-k is).
    pub kth_score: f64,
    /// Whether all strategies returned identical hits for every query.
    pub agree: bool,
}

/// The benchmark's result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct QueryBenchReport {
    /// What was run.
    pub config: QueryBenchConfig,
    /// Rayon threads used.
    pub threads: usize,
    /// Distribution of the random boxes' NBOs.
    pub nbo: NboSummary,
    /// One row per gallery size.
    pub rows: Vec<QueryBenchRow>,
}

fn time_queries(
    index: &GalleryIndex,
    queries: &[BoxEmbedding],
    k: usize,
    ranking: Ranking,
    strategy: Strategy,
) -> Result<(f64, Vec<Vec<Hit>>)> {
    // One untimed query warms caches and lazy structures.
    index.top_k(&queries[0], k, ranking, strategy)?;
    let start = Instant::now();
    let hits = queries.iter().map(|q| index.top_k(q, k, ranking, strategy)).collect::<Result<Vec<_>>>()?;
    Ok((start.elapsed().as_secs_f64() * 1e3 / queries.len() as f64, hits))
}

/// Runs the query benchmark.
pub fn run_query_bench(config: &QueryBenchConfig) -> Result<QueryBenchReport> {
    if config.queries == 0 || config.sizes.is_empty() {
        return Err(BoxesError::InvalidParameter("need at least one query and one gallery size".into()));
    }
    let nbo = nbo_summary(&config.distribution, config.dim, 10_000, config.seed ^ 0x5eed)?;
    let mut rng = SplitMix64::new(config.seed ^ 0xdead_beef);
    let queries: Vec<BoxEmbedding> =
        (0..config.queries).map(|_| config.distribution.sample(config.dim, &mut rng)).collect();
    let mut rows = Vec::new();
    for (i, &size) in config.sizes.iter().enumerate() {
        let (lower, upper) = config.distribution.sample_corners(size, config.dim, config.seed + i as u64);
        let t = Instant::now();
        let index = GalleryIndex::from_corners(config.dim, &lower, &upper)?;
        let build_index = t.elapsed().as_secs_f64();
        drop((lower, upper));
        let t = Instant::now();
        index.prepare(Strategy::Tree);
        let build_tree = t.elapsed().as_secs_f64();
        let t = Instant::now();
        index.prepare(Strategy::Filtered);
        let build_codes = t.elapsed().as_secs_f64();
        let (k, r) = (config.k, config.ranking);
        let (flat_ms, flat) = time_queries(&index, &queries, k, r, Strategy::Flat)?;
        let (filtered_ms, filtered) = time_queries(&index, &queries, k, r, Strategy::Filtered)?;
        let (tree_ms, tree) = time_queries(&index, &queries, k, r, Strategy::Tree)?;
        let (auto_ms, auto_hits) = time_queries(&index, &queries, k, r, Strategy::Auto)?;
        let kth_score = flat.iter().map(|h| h.last().map_or(0.0, |h| f64::from(h.score))).sum::<f64>()
            / flat.len() as f64;
        rows.push(QueryBenchRow {
            size,
            flat_ms,
            filtered_ms,
            tree_ms,
            auto: index.resolve(Strategy::Auto),
            auto_ms,
            build_s: [build_index, build_tree, build_codes],
            kth_score,
            agree: flat == filtered && flat == tree && flat == auto_hits,
        });
    }
    Ok(QueryBenchReport { config: config.clone(), threads: rayon::current_num_threads(), nbo, rows })
}

impl fmt::Display for QueryBenchReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let c = &self.config;
        writeln!(
            f,
            "query benchmark: D = {}, top-{} by {:?}, {} queries per strategy, {} threads",
            c.dim, c.k, c.ranking, c.queries, self.threads
        )?;
        let n = &self.nbo;
        writeln!(
            f,
            "random pairs' hard NBO ({} pairs): zero {:.1}%, ≥0.1 {:.1}%, ≥0.5 {:.1}%; \
             p10 {:.4} p50 {:.4} p90 {:.4} p99 {:.4}",
            n.pairs,
            100.0 * n.zero,
            100.0 * n.above_0_1,
            100.0 * n.above_0_5,
            n.quantiles[0],
            n.quantiles[1],
            n.quantiles[2],
            n.quantiles[3]
        )?;
        writeln!(
            f,
            "|smoothed (ρ = 5) − hard| NBO: median {:.4}, p99 {:.4}, max {:.4}",
            n.smooth_diff[0], n.smooth_diff[1], n.smooth_diff[2]
        )?;
        writeln!(
            f,
            "{:>9} | {:>9} | {:>11} | {:>9} | {:>9} | {:>9} | {:>9} | {:>9} | {:>7} | {:>5} | \
             build s (index/tree/codes)",
            "N",
            "flat ms",
            "filtered ms",
            "tree ms",
            "auto ms",
            "flat/filt",
            "flat/tree",
            "flat/auto",
            "k-th",
            "agree"
        )?;
        for r in &self.rows {
            writeln!(
                f,
                "{:>9} | {:>9.3} | {:>11.3} | {:>9.3} | {:>9.3} | {:>8.1}x | {:>8.1}x | {:>8.1}x | \
                 {:>7.4} | {:>5} | {:.2}/{:.2}/{:.2}",
                r.size,
                r.flat_ms,
                r.filtered_ms,
                r.tree_ms,
                r.auto_ms,
                r.flat_ms / r.filtered_ms,
                r.flat_ms / r.tree_ms,
                r.flat_ms / r.auto_ms,
                r.kth_score,
                if r.agree { "yes" } else { "NO" },
                r.build_s[0],
                r.build_s[1],
                r.build_s[2]
            )?;
        }
        Ok(())
    }
}
