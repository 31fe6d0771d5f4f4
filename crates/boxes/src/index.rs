//! The gallery index: exact top-k retrieval of gallery boxes for a query box.
//!
//! # Scores
//! Queries use **hard** boxes: enclosure NBO(q→r) = ∏_d min(1, inter_d / len_q_d) and
//! concentration NBO(r→q) = ∏_d min(1, inter_d / len_r_d), with inter_d = max(0, min(M_q, M_r)
//! − max(m_q, m_r)). Hard boxes are what the paper reads at test time, their values are
//! interpretable (a share of volume, exactly 0 for disjoint boxes), and they allow the exact
//! bounds below. The smoothed boxes of training differ little for trained boxes (the
//! `bench` module measures it), but give every disjoint pair a small positive value.
//!
//! Writing NBO as a product of per-dimension ratios in [0, 1] (instead of a ratio of two
//! volumes; NBO(x→x) is then exactly 1) never underflows before the NBO itself is below
//! f32's range, needs no logs, and makes every partial product an upper bound of the full
//! one. The index computes all
//! scores in f32 with one fixed order of operations, so all strategies return bit-identical
//! scores and the same ranking (score descending, gallery index ascending for ties).
//!
//! # Layout
//! Boxes are stored in blocks of [`LANES`] boxes; inside a block, dimension d holds the 16
//! lower corners, then the 16 upper corners, so the inner loop runs over lanes and
//! vectorises. The dimensions are reordered once (most discriminative first: largest spread
//! of centres relative to the mean side) so that early partial products prune most.
//!
//! # Strategies
//! - [`Strategy::Flat`]: every score, in parallel over contiguous ranges of blocks.
//! - [`Strategy::Filtered`]: the same scan over 8-bit corner codes (a quarter of the
//!   memory), rounded outwards, in groups of 8 dimensions; a block is computed exactly only
//!   while some box's bound can still enter the top-k.
//! - [`Strategy::Tree`]: an R-tree-like hierarchy of bounding boxes (bulk-loaded by median
//!   splits of the centres), searched best-first with node bounds.
//! - [`Strategy::Adaptive`]: the tree, handing over to the filtered scan when it prunes badly.
//! - [`Strategy::Auto`]: see [`GalleryIndex::resolve`].

use std::cmp::{Ordering, Reverse};
use std::collections::BinaryHeap;
use std::sync::atomic::{AtomicU32, Ordering as AtomicOrdering};
use std::sync::OnceLock;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::algebra::BoxEmbedding;
use crate::error::{BoxesError, Result};

/// Boxes per block: two AVX2 registers or one AVX-512 register of f32.
pub const LANES: usize = 16;

/// Dimensions per group of the filtered scan: a bound is checked after each group.
const GROUP: usize = 8;

/// Blocks below which a scan runs on one thread (rayon's start-up would dominate).
const SERIAL_BLOCKS: usize = 64;

/// `Auto` scans flat up to this many blocks (2¹⁸ boxes): the flat scan meets the query
/// targets on every box distribution there (1.1 ms at 10⁵ boxes), while pruning only wins
/// on galleries of several places and loses up to 4× on one place.
const AUTO_FLAT_BLOCKS: usize = 1 << 14;

/// `Adaptive` gives up on the tree after opening this share (1/x) of the leaves.
const AUTO_TREE_SHARE: usize = 8;

/// `Adaptive` always allows the tree at least this many leaves (small galleries).
const AUTO_TREE_MIN_LEAVES: usize = 128;

/// Leaves of the tree the filtered scan evaluates first to seed its threshold.
const SEED_LEAVES: usize = 8;

/// Relative margin on the concentration bound of the filtered scan (see `conc_bound`).
const CONC_MARGIN: f32 = 1e-3;

/// The rankings a user names (`--by`, `--rank`, Python's `by=`); [`Ranking::Window`] takes
/// ranges and is asked for by its own option.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RankBy {
    Enclosure,
    Concentration,
    Symmetric,
}

impl bounds::Choice for RankBy {
    const WHAT: &'static str = "ranking";
    const CHOICES: &'static [(&'static str, &'static str, Self)] = &[
        ("enclosure", "NBO(q→r): how much of the query each result shows", Self::Enclosure),
        ("concentration", "NBO(r→q): how much of each result lies inside the query", Self::Concentration),
        ("symmetric", "½(enclosure + concentration), the localization score", Self::Symmetric),
    ];
}

bounds::choice_text!(RankBy);

impl From<RankBy> for Ranking {
    fn from(by: RankBy) -> Self {
        match by {
            RankBy::Enclosure => Self::Enclosure,
            RankBy::Concentration => Self::Concentration,
            RankBy::Symmetric => Self::Symmetric,
        }
    }
}

/// What to rank gallery boxes by.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Ranking {
    /// Enclosure NBO(q→r): how much of the query the gallery image shows.
    Enclosure,
    /// Concentration NBO(r→q): how much of the gallery image lies inside the query.
    Concentration,
    /// ½(enclosure + concentration), the score the paper uses for localization.
    Symmetric,
    /// Only boxes with enclosure in `enclosure` and concentration in `concentration`
    /// (inclusive ranges), ranked by the symmetric score.
    Window {
        /// Inclusive range of enclosure.
        enclosure: (f32, f32),
        /// Inclusive range of concentration.
        concentration: (f32, f32),
    },
}

impl Ranking {
    fn needs_concentration(&self) -> bool {
        !matches!(self, Ranking::Enclosure)
    }

    /// The ranking score, or `None` outside a window.
    fn score(&self, enc: f32, conc: f32) -> Option<f32> {
        match *self {
            Ranking::Enclosure => Some(enc),
            Ranking::Concentration => Some(conc),
            Ranking::Symmetric => Some(0.5 * (enc + conc)),
            Ranking::Window { enclosure: (a, b), concentration: (c, d) } => {
                (enc >= a && enc <= b && conc >= c && conc <= d).then_some(0.5 * (enc + conc))
            }
        }
    }

    /// An upper bound of the score from upper bounds of enclosure and concentration, or
    /// `None` when no box with these bounds can be inside the window. Monotone in both.
    fn bound(&self, enc_ub: f32, conc_ub: f32) -> Option<f32> {
        match *self {
            Ranking::Enclosure => Some(enc_ub),
            Ranking::Concentration => Some(conc_ub),
            Ranking::Symmetric => Some(0.5 * (enc_ub + conc_ub)),
            Ranking::Window { enclosure: (a, _), concentration: (c, _) } => {
                (enc_ub >= a && conc_ub >= c).then_some(0.5 * (enc_ub + conc_ub))
            }
        }
    }

    fn validate(&self) -> Result<()> {
        if let Ranking::Window { enclosure: (a, b), concentration: (c, d) } = *self {
            if a.is_nan() || b.is_nan() || c.is_nan() || d.is_nan() || a > b || c > d {
                return Err(BoxesError::InvalidParameter(format!(
                    "window ranges must be ordered, got enclosure [{a}, {b}], concentration [{c}, {d}]"
                )));
            }
        }
        Ok(())
    }
}

/// How to search the index.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum Strategy {
    /// Let the index choose ([`GalleryIndex::resolve`]).
    #[default]
    Auto,
    /// Exact scores of every box.
    Flat,
    /// 8-bit bounds in groups of dimensions, exact scores only where a bound passes.
    Filtered,
    /// R-tree-like hierarchy of bounding boxes, best-first.
    Tree,
    /// The tree, handing over to the filtered scan when it has opened 1/8 of the leaves.
    Adaptive,
}

/// One retrieved gallery box.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Hit {
    /// Position of the box in the gallery.
    pub index: usize,
    /// NBO(q→r).
    pub enclosure: f32,
    /// NBO(r→q).
    pub concentration: f32,
    /// The ranking score.
    pub score: f32,
}

#[inline(always)]
fn fmin(a: f32, b: f32) -> f32 {
    // Plain compare-select (inputs are never NaN) so the loop compiles to vector min/max.
    if a < b {
        a
    } else {
        b
    }
}

#[inline(always)]
fn fmax(a: f32, b: f32) -> f32 {
    if a > b {
        a
    } else {
        b
    }
}

/// Boxes in blocks of LANES: value (block, dim d, lane l) at `(block * dim + d) * LANES + l`.
#[derive(Debug)]
struct Blocks {
    dim: usize,
    n_blocks: usize,
    lower: Vec<f32>,
    upper: Vec<f32>,
}

impl Blocks {
    /// `boxes[i]` gives box i's permuted (lower, upper) corners.
    fn new(dim: usize, n: usize, corner: impl Fn(usize, usize) -> (f32, f32)) -> Self {
        let n_blocks = n.div_ceil(LANES);
        // Padding lanes are far outside any query: they score 0 and are never reported.
        let mut lower = vec![1e30f32; n_blocks * dim * LANES];
        let mut upper = vec![2e30f32; n_blocks * dim * LANES];
        for i in 0..n {
            let (b, l) = (i / LANES, i % LANES);
            for d in 0..dim {
                let (m, mx) = corner(i, d);
                lower[(b * dim + d) * LANES + l] = m;
                upper[(b * dim + d) * LANES + l] = mx;
            }
        }
        Blocks { dim, n_blocks, lower, upper }
    }

    fn corner(&self, slot: usize, d: usize) -> (f32, f32) {
        let at = ((slot / LANES) * self.dim + d) * LANES + slot % LANES;
        (self.lower[at], self.upper[at])
    }

    /// Exact enclosure (and, with `CONC`, concentration) of the 16 boxes of block `b`.
    #[inline(always)]
    fn exact<const CONC: bool>(&self, q: &PreparedQuery, b: usize) -> ([f32; LANES], [f32; LANES]) {
        let mut enc = [1f32; LANES];
        let mut conc = [1f32; LANES];
        let base = b * self.dim * LANES;
        for d in 0..self.dim {
            #[allow(clippy::expect_used, reason = "a slice of LANES values is an array of LANES")]
            let lo: &[f32; LANES] = self.lower[base + d * LANES..][..LANES].try_into().expect("lanes");
            #[allow(clippy::expect_used, reason = "a slice of LANES values is an array of LANES")]
            let hi: &[f32; LANES] = self.upper[base + d * LANES..][..LANES].try_into().expect("lanes");
            let (qm, qx, ql) = (q.lower[d], q.upper[d], q.len[d]);
            for l in 0..LANES {
                let inter = fmax(fmin(hi[l], qx) - fmax(lo[l], qm), 0.0);
                enc[l] *= fmin(inter / ql, 1.0);
                if CONC {
                    conc[l] *= fmin(inter / (hi[l] - lo[l]), 1.0);
                }
            }
        }
        (enc, conc)
    }

    /// The same arithmetic as [`Blocks::exact`] for one box, so results are bit-identical.
    fn exact_one(&self, q: &PreparedQuery, slot: usize) -> (f32, f32) {
        let (mut enc, mut conc) = (1f32, 1f32);
        for d in 0..self.dim {
            let (lo, hi) = self.corner(slot, d);
            let inter = fmax(fmin(hi, q.upper[d]) - fmax(lo, q.lower[d]), 0.0);
            enc *= fmin(inter / q.len[d], 1.0);
            conc *= fmin(inter / (hi - lo), 1.0);
        }
        (enc, conc)
    }
}

/// A query box with permuted dimensions and precomputed reciprocal sides.
#[derive(Debug)]
struct PreparedQuery {
    lower: Vec<f32>,
    upper: Vec<f32>,
    /// Sides M − m.
    len: Vec<f32>,
    /// 1/len rounded up, so that x·inv_len ≥ x/len after rounding (used by the filter).
    inv_len: Vec<f32>,
    log_volume: f64,
    /// Σ ln len_q over the dimensions from group k on, for k in 0..groups.
    log_rest: Vec<f64>,
}

/// Candidate in a top-k heap; `Ord` says "better": higher score, then lower index.
#[derive(Debug, Clone, Copy)]
struct Cand {
    score: f32,
    index: u32,
    slot: u32,
    enc: f32,
    conc: f32,
}

impl PartialEq for Cand {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}
impl Eq for Cand {}
impl PartialOrd for Cand {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Cand {
    fn cmp(&self, other: &Self) -> Ordering {
        rank((self.score, self.index), (other.score, other.index))
    }
}

/// "Better" for (score, index) pairs: higher score, then lower index. The one order of both
/// the top-k heap and the tree's best-first queue.
#[inline]
fn rank(a: (f32, u32), b: (f32, u32)) -> Ordering {
    a.0.total_cmp(&b.0).then_with(|| b.1.cmp(&a.1))
}

/// The k best candidates seen so far (worst on top of a min-heap).
#[derive(Debug)]
struct TopK {
    k: usize,
    heap: BinaryHeap<Reverse<Cand>>,
}

impl TopK {
    fn new(k: usize) -> Self {
        TopK { k, heap: BinaryHeap::with_capacity(k.min(1 << 16) + 1) }
    }

    /// The score a candidate must beat, or −∞ while fewer than k are held.
    fn threshold(&self) -> f32 {
        if self.heap.len() < self.k {
            f32::NEG_INFINITY
        } else {
            self.heap.peek().map_or(f32::NEG_INFINITY, |w| w.0.score)
        }
    }

    fn offer(&mut self, c: Cand) {
        if self.heap.len() < self.k {
            self.heap.push(Reverse(c));
        } else if let Some(mut worst) = self.heap.peek_mut() {
            if c > worst.0 {
                *worst = Reverse(c);
            }
        }
    }

    fn merge(mut self, other: TopK) -> TopK {
        for c in other.heap {
            self.offer(c.0);
        }
        self
    }
}

/// (1 + margin)·exp(−log_volume) as f32 rounded up; +∞ on overflow (the bound then says
/// nothing, which is safe).
fn inv_volume_up(log_volume: f64) -> f32 {
    let v = (-log_volume).exp() * (1.0 + f64::from(CONC_MARGIN));
    let f = v as f32;
    if f64::from(f) < v {
        f.next_up()
    } else {
        f
    }
}

/// Per-dimension 8-bit codes of all corners, rounded outwards, in groups of GROUP dims.
#[derive(Debug)]
struct Quantized {
    /// Dequantised value of code c in dimension d: `base[d] + step[d] * c`.
    base: Vec<f32>,
    step: Vec<f32>,
    /// Per group: (first dim, dims in group, lower codes, upper codes), codes at
    /// `(block * size + j) * LANES + lane`.
    groups: Vec<QuantGroup>,
    /// Per block, stage k in 0..groups.len() and lane: the volume of the box's dimensions
    /// from group k on (`∏ len_d`, f32 rounded up and clamped to [MIN_POSITIVE, MAX]), at
    /// `(block * groups + k) * LANES + lane`.
    rest_volume: Vec<f32>,
}

#[derive(Debug)]
struct QuantGroup {
    start: usize,
    size: usize,
    lower: Vec<u8>,
    upper: Vec<u8>,
}

#[inline(always)]
fn dequant(base: f32, step: f32, code: u8) -> f32 {
    base + step * f32::from(code)
}

impl Quantized {
    fn build(blocks: &Blocks, n: usize) -> Self {
        let dim = blocks.dim;
        let mut base = vec![0f32; dim];
        let mut step = vec![0f32; dim];
        for d in 0..dim {
            let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
            for i in 0..n {
                let (m, mx) = blocks.corner(i, d);
                lo = lo.min(m);
                hi = hi.max(mx);
            }
            let mut s = ((hi - lo) / 255.0).max(f32::MIN_POSITIVE);
            // Make sure code 255 reaches the largest upper corner in this arithmetic.
            while dequant(lo, s, 255) < hi {
                s = s * (1.0 + 1e-6) + f32::MIN_POSITIVE;
            }
            base[d] = lo;
            step[d] = s;
        }
        let groups = (0..dim.div_ceil(GROUP))
            .map(|g| {
                let start = g * GROUP;
                let size = GROUP.min(dim - start);
                let mut lower = vec![255u8; blocks.n_blocks * size * LANES];
                let mut upper = vec![0u8; blocks.n_blocks * size * LANES];
                for i in 0..n {
                    let (b, l) = (i / LANES, i % LANES);
                    for j in 0..size {
                        let d = start + j;
                        let (m, mx) = blocks.corner(i, d);
                        let at = (b * size + j) * LANES + l;
                        lower[at] = code_below(base[d], step[d], m);
                        upper[at] = code_above(base[d], step[d], mx);
                    }
                }
                QuantGroup { start, size, lower, upper }
            })
            .collect::<Vec<QuantGroup>>();
        let n_groups = groups.len();
        let mut rest_volume = vec![f32::MIN_POSITIVE; blocks.n_blocks * n_groups * LANES];
        for i in 0..n {
            let (b, l) = (i / LANES, i % LANES);
            let mut log_rest = 0f64;
            for k in (0..n_groups).rev() {
                for d in groups[k].start..groups[k].start + groups[k].size {
                    let (m, mx) = blocks.corner(i, d);
                    log_rest += (f64::from(mx) - f64::from(m)).ln();
                }
                rest_volume[(b * n_groups + k) * LANES + l] = round_up_f32(log_rest.exp());
            }
        }
        Quantized { base, step, groups, rest_volume }
    }
}

/// `v` as an f32 no smaller than it, kept finite and positive (an underflow becomes the
/// smallest normal, an overflow +∞), so products with it stay upper bounds.
fn round_up_f32(v: f64) -> f32 {
    let f = v as f32;
    let f = if f64::from(f) < v { f.next_up() } else { f };
    if f < f32::MIN_POSITIVE {
        f32::MIN_POSITIVE
    } else {
        f
    }
}

/// The largest code whose dequantised value is ≤ v (v ≥ base).
fn code_below(base: f32, step: f32, v: f32) -> u8 {
    let mut c = ((v - base) / step).floor().clamp(0.0, 255.0) as u8;
    while c > 0 && dequant(base, step, c) > v {
        c -= 1;
    }
    c
}

/// The smallest code whose dequantised value is ≥ v (v ≤ base + 255·step).
fn code_above(base: f32, step: f32, v: f32) -> u8 {
    let mut c = ((v - base) / step).ceil().clamp(0.0, 255.0) as u8;
    while c < 255 && dequant(base, step, c) < v {
        c += 1;
    }
    c
}

/// A storage order that puts similar boxes into the same block (so block bounds are tight):
/// recursive median splits of the centres on the dimension of largest spread (estimated from
/// up to 128 evenly spaced members), with the left part rounded up to whole blocks so every
/// block but the last is full. [`Tree`] mirrors exactly these splits.
fn locality_order(dim: usize, n: usize, centres: &[f32]) -> Vec<u32> {
    let mut order: Vec<u32> = (0..n as u32).collect();
    let mut keys: Vec<(f32, u32)> = Vec::new();
    let mut stack = vec![(0usize, n)];
    while let Some((start, end)) = stack.pop() {
        let count = end - start;
        if count <= LANES {
            continue;
        }
        let slice = &mut order[start..end];
        let stride = count.div_ceil(128);
        let mut best = (0usize, f32::NEG_INFINITY);
        for d in 0..dim {
            let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
            for &i in slice.iter().step_by(stride) {
                let c = centres[i as usize * dim + d];
                lo = lo.min(c);
                hi = hi.max(c);
            }
            if hi - lo > best.1 {
                best = (d, hi - lo);
            }
        }
        let d = best.0;
        keys.clear();
        keys.extend(slice.iter().map(|&i| (centres[i as usize * dim + d], i)));
        let left = (count / 2).div_ceil(LANES) * LANES;
        keys.select_nth_unstable_by(left, |a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        for (o, k) in slice.iter_mut().zip(&keys) {
            *o = k.1;
        }
        stack.push((start, start + left));
        stack.push((start + left, end));
    }
    order
}

/// The R-tree-like hierarchy: a binary tree of bounding boxes over the index's blocks.
#[derive(Debug)]
struct Tree {
    dim: usize,
    nodes: Vec<TreeNode>,
    /// Per node and dimension: min lower corner, max upper corner, min side.
    node_lower: Vec<f32>,
    node_upper: Vec<f32>,
    node_min_side: Vec<f32>,
}

#[derive(Debug, Clone, Copy)]
struct TreeNode {
    first_block: u32,
    /// Child node ids; `u32::MAX` for a leaf (a single block).
    children: [u32; 2],
}

impl Tree {
    /// The hierarchy over the index's blocks, which are already in [`locality_order`].
    fn build(blocks: &Blocks, n: usize) -> Self {
        let mut tree = Tree {
            dim: blocks.dim,
            nodes: Vec::new(),
            node_lower: Vec::new(),
            node_upper: Vec::new(),
            node_min_side: Vec::new(),
        };
        tree.add_node(blocks, 0, blocks.n_blocks, n);
        tree
    }

    /// Adds the node over blocks [first, end) and its subtree, splitting as the build did
    /// (left half rounded up to whole blocks); returns its id. Bounds are computed bottom-up
    /// (a leaf from its boxes, a parent from its children), so the build is O(N·D).
    fn add_node(&mut self, blocks: &Blocks, first: usize, end: usize, n: usize) -> u32 {
        let id = self.nodes.len();
        let dim = self.dim;
        self.nodes.push(TreeNode { first_block: first as u32, children: [u32::MAX; 2] });
        self.node_lower.extend(std::iter::repeat_n(f32::INFINITY, dim));
        self.node_upper.extend(std::iter::repeat_n(f32::NEG_INFINITY, dim));
        self.node_min_side.extend(std::iter::repeat_n(f32::INFINITY, dim));
        if end - first > 1 {
            let count = (end * LANES).min(n) - first * LANES;
            let mid = first + (count / 2).div_ceil(LANES);
            let left = self.add_node(blocks, first, mid, n);
            let right = self.add_node(blocks, mid, end, n);
            self.nodes[id].children = [left, right];
            for child in [left as usize, right as usize] {
                for d in 0..dim {
                    self.node_lower[id * dim + d] =
                        self.node_lower[id * dim + d].min(self.node_lower[child * dim + d]);
                    self.node_upper[id * dim + d] =
                        self.node_upper[id * dim + d].max(self.node_upper[child * dim + d]);
                    self.node_min_side[id * dim + d] =
                        self.node_min_side[id * dim + d].min(self.node_min_side[child * dim + d]);
                }
            }
        } else {
            for slot in first * LANES..(end * LANES).min(n) {
                for d in 0..dim {
                    let (m, mx) = blocks.corner(slot, d);
                    self.node_lower[id * dim + d] = self.node_lower[id * dim + d].min(m);
                    self.node_upper[id * dim + d] = self.node_upper[id * dim + d].max(mx);
                    self.node_min_side[id * dim + d] = self.node_min_side[id * dim + d].min(mx - m);
                }
            }
        }
        id as u32
    }

    /// Upper bounds of enclosure and concentration of every box under `node`.
    ///
    /// Proof: every box r under the node has m_r ≥ node_lower and M_r ≤ node_upper in each
    /// dimension, and M_r − m_r ≥ node_min_side. inter_d = max(0, min(M_r, M_q) − max(m_r,
    /// m_q)) is non-decreasing in M_r and non-increasing in m_r, and IEEE rounding of −, ×, ÷
    /// is monotone, so the node's factor min(1, inter_d/len_q) is ≥ the box's, and
    /// min(1, inter_d/node_min_side) ≥ min(1, inter_r/len_r). Products of non-negative
    /// factors, taken in the same order, keep ≥. So the bounds hold exactly in f32.
    fn node_bounds(&self, q: &PreparedQuery, node: usize) -> (f32, f32) {
        let dim = self.dim;
        let (lo, hi, side) = (
            &self.node_lower[node * dim..][..dim],
            &self.node_upper[node * dim..][..dim],
            &self.node_min_side[node * dim..][..dim],
        );
        let (mut enc, mut conc) = (1f32, 1f32);
        for d in 0..dim {
            let inter = fmax(fmin(hi[d], q.upper[d]) - fmax(lo[d], q.lower[d]), 0.0);
            enc *= fmin(inter / q.len[d], 1.0);
            conc *= fmin(inter / side[d], 1.0);
        }
        (enc, conc)
    }
}

/// Best-first queue entry of the tree search (max-heap on the bound).
#[derive(Debug, Clone, Copy, PartialEq)]
struct NodeEntry(f32, u32);
impl Eq for NodeEntry {}
impl PartialOrd for NodeEntry {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for NodeEntry {
    fn cmp(&self, other: &Self) -> Ordering {
        rank((self.0, self.1), (other.0, other.1))
    }
}

/// An index over N gallery boxes of dimension D for exact top-k queries.
#[derive(Debug)]
pub struct GalleryIndex {
    dim: usize,
    len: usize,
    /// `perm[j]` = original dimension stored at position j.
    perm: Vec<usize>,
    /// Boxes in [`locality_order`]; slot s holds gallery box `ids[s]` (u32::MAX: padding).
    blocks: Blocks,
    ids: Vec<u32>,
    /// Slot of each gallery box.
    slot_of: Vec<u32>,
    /// Σ ln(M − m) per box (f64: it feeds the concentration bound).
    log_volume: Vec<f64>,
    quantized: OnceLock<Quantized>,
    tree: OnceLock<Tree>,
}

impl GalleryIndex {
    /// Builds an index over `boxes` (all of one dimension, every side strictly positive).
    pub fn new(boxes: &[BoxEmbedding]) -> Result<Self> {
        let first = boxes.first().ok_or(BoxesError::EmptyGallery)?;
        let dim = first.dim();
        let mut lower = Vec::with_capacity(boxes.len() * dim);
        let mut upper = Vec::with_capacity(boxes.len() * dim);
        for b in boxes {
            if b.dim() != dim {
                return Err(BoxesError::DimensionMismatch { expected: dim, got: b.dim() });
            }
            lower.extend_from_slice(b.lower());
            upper.extend_from_slice(b.upper());
        }
        Self::from_corners(dim, &lower, &upper)
    }

    /// Builds an index from row-major N×D corner arrays.
    pub fn from_corners(dim: usize, lower: &[f32], upper: &[f32]) -> Result<Self> {
        if dim == 0 {
            return Err(BoxesError::InvalidBox("a box needs at least one dimension".into()));
        }
        if lower.len() != upper.len() || !lower.len().is_multiple_of(dim) {
            return Err(BoxesError::InvalidParameter(format!(
                "corner arrays of {} and {} values do not hold N boxes of dimension {dim}",
                lower.len(),
                upper.len()
            )));
        }
        let n = lower.len() / dim;
        if n == 0 {
            return Err(BoxesError::EmptyGallery);
        }
        if n > u32::MAX as usize - LANES {
            return Err(BoxesError::InvalidParameter(format!("{n} boxes is more than the index holds")));
        }
        for (i, (m, mx)) in lower.iter().zip(upper).enumerate() {
            // Strictly positive sides: concentration divides by them.
            if !m.is_finite() || !mx.is_finite() || mx <= m {
                return Err(BoxesError::InvalidBox(format!(
                    "gallery box {} has side [{m}, {mx}] in dimension {}; sides must be finite and positive",
                    i / dim,
                    i % dim
                )));
            }
        }
        // Most discriminative dimensions first: spread of centres relative to mean side.
        let mut spread: Vec<(usize, f64)> = (0..dim)
            .map(|d| {
                let (mut s, mut s2, mut side) = (0f64, 0f64, 0f64);
                for i in 0..n {
                    let (m, mx) = (f64::from(lower[i * dim + d]), f64::from(upper[i * dim + d]));
                    let c = 0.5 * (m + mx);
                    s += c;
                    s2 += c * c;
                    side += mx - m;
                }
                let nf = n as f64;
                let var = (s2 / nf - (s / nf).powi(2)).max(0.0);
                (d, var.sqrt() / (side / nf))
            })
            .collect();
        spread.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        let perm: Vec<usize> = spread.into_iter().map(|(d, _)| d).collect();
        let centres: Vec<f32> = (0..n * dim)
            .map(|x| {
                let (i, j) = (x / dim, perm[x % dim]);
                0.5 * (lower[i * dim + j] + upper[i * dim + j])
            })
            .collect();
        let order = locality_order(dim, n, &centres);
        drop(centres);
        let blocks = Blocks::new(dim, n, |s, j| {
            let i = order[s] as usize;
            (lower[i * dim + perm[j]], upper[i * dim + perm[j]])
        });
        let mut ids = vec![u32::MAX; blocks.n_blocks * LANES];
        ids[..n].copy_from_slice(&order);
        let mut slot_of = vec![0u32; n];
        for (s, &i) in order.iter().enumerate() {
            slot_of[i as usize] = s as u32;
        }
        let log_volume = (0..n)
            .map(|i| {
                (0..dim)
                    .map(|j| (f64::from(blocks.corner(i, j).1) - f64::from(blocks.corner(i, j).0)).ln())
                    .sum()
            })
            .collect();
        Ok(GalleryIndex {
            dim,
            len: n,
            perm,
            blocks,
            ids,
            slot_of,
            log_volume,
            quantized: OnceLock::new(),
            tree: OnceLock::new(),
        })
    }

    /// Number of boxes.
    #[must_use]
    pub fn len(&self) -> usize {
        self.len
    }

    /// Always false: an index is never empty.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Dimension D of the boxes.
    #[must_use]
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The strategy `Auto` stands for at this gallery size: `Flat` up to 2¹⁸ boxes, then
    /// `Adaptive`: a best-first tree search that hands over to the filtered scan when it has
    /// opened 1/8 of the leaves (at least 128).
    ///
    /// Measured with `boxoverlap bench query` (D = 32, top-10 by enclosure, 2 cores): on
    /// galleries of several places the tree wins at every size (3–5× the flat scan); on a
    /// gallery of one place (every box near every query) its node bounds are loose — each
    /// leaf is split in only ~log₂(N/16) of 32 dimensions — and it loses to the flat scan up
    /// to 10⁵ boxes (0.75 vs 0.16 ms at 10⁴, 4.3 vs 1.1 ms at 10⁵). The flat scan meets the
    /// targets (0.2 ms at 10⁴, 2 ms at 10⁵) for both, so `Auto` keeps it there; at 10⁶ it
    /// reads 256 MB per query and the adaptive search wins (3.0 vs 14 ms, 16.5 vs 15.4 worst).
    pub fn resolve(&self, strategy: Strategy) -> Strategy {
        match strategy {
            Strategy::Auto if self.blocks.n_blocks <= AUTO_FLAT_BLOCKS => Strategy::Flat,
            Strategy::Auto => Strategy::Adaptive,
            s => s,
        }
    }

    /// Builds what `strategy` needs now (otherwise it is built on first use).
    pub fn prepare(&self, strategy: Strategy) {
        match self.resolve(strategy) {
            Strategy::Filtered | Strategy::Adaptive | Strategy::Auto => {
                self.quantized();
                self.tree();
            }
            Strategy::Tree => {
                self.tree();
            }
            Strategy::Flat => {}
        }
    }

    fn quantized(&self) -> &Quantized {
        self.quantized.get_or_init(|| Quantized::build(&self.blocks, self.len))
    }

    fn tree(&self) -> &Tree {
        self.tree.get_or_init(|| Tree::build(&self.blocks, self.len))
    }

    fn prepare_query(&self, query: &BoxEmbedding) -> Result<PreparedQuery> {
        if query.dim() != self.dim {
            return Err(BoxesError::DimensionMismatch { expected: self.dim, got: query.dim() });
        }
        let lower: Vec<f32> = self.perm.iter().map(|&d| query.lower()[d]).collect();
        let upper: Vec<f32> = self.perm.iter().map(|&d| query.upper()[d]).collect();
        let mut len = Vec::with_capacity(self.dim);
        let mut inv_len = Vec::with_capacity(self.dim);
        let mut log_volume = 0f64;
        for (m, mx) in lower.iter().zip(&upper) {
            let side = mx - m;
            if side.is_nan() || side <= 0.0 {
                return Err(BoxesError::InvalidBox(
                    "the query box has a zero side: its NBO is undefined".into(),
                ));
            }
            len.push(side);
            let inv = 1.0 / side;
            inv_len.push(if f64::from(inv) * f64::from(side) < 1.0 { inv.next_up() } else { inv });
            log_volume += f64::from(side).ln();
        }
        let n_groups = self.dim.div_ceil(GROUP);
        let log_rest = (0..n_groups)
            .map(|k| (k * GROUP..self.dim).map(|d| f64::from(upper[d] - lower[d]).ln()).sum())
            .collect();
        Ok(PreparedQuery { lower, upper, len, inv_len, log_volume, log_rest })
    }

    /// The exact (enclosure, concentration) of gallery box `i` for `query`, with the same
    /// arithmetic as every search.
    pub fn scores(&self, query: &BoxEmbedding, i: usize) -> Result<(f32, f32)> {
        if i >= self.len {
            return Err(BoxesError::InvalidParameter(format!("box {i} of a gallery of {}", self.len)));
        }
        Ok(self.blocks.exact_one(&self.prepare_query(query)?, self.slot_of[i] as usize))
    }

    /// The top `k` gallery boxes for `query` by `ranking`, best first (score descending,
    /// index ascending for ties). Fewer than k come back when the gallery (or the window)
    /// holds fewer. Errors on k = 0, a query of another dimension or with a zero side.
    pub fn top_k(
        &self,
        query: &BoxEmbedding,
        k: usize,
        ranking: Ranking,
        strategy: Strategy,
    ) -> Result<Vec<Hit>> {
        if k == 0 {
            return Err(BoxesError::ZeroK);
        }
        ranking.validate()?;
        let q = self.prepare_query(query)?;
        let k = k.min(self.len);
        let top = match self.resolve(strategy) {
            Strategy::Flat => self.scan(&q, k, ranking, false),
            Strategy::Filtered => self.scan(&q, k, ranking, true),
            Strategy::Tree => self.tree_search(self.tree(), &q, k, ranking, usize::MAX).0,
            Strategy::Adaptive | Strategy::Auto => {
                // The tree, unless it has to open more than 1/AUTO_TREE_SHARE of
                // the leaves (boxes all alike near the query), then the filtered scan.
                let budget = (self.blocks.n_blocks / AUTO_TREE_SHARE).max(AUTO_TREE_MIN_LEAVES);
                match self.tree_search(self.tree(), &q, k, ranking, budget) {
                    (top, true) => top,
                    (_, false) => self.scan(&q, k, ranking, true),
                }
            }
        };
        let mut hits: Vec<Cand> = top.heap.into_iter().map(|c| c.0).collect();
        hits.sort_by(|a, b| b.cmp(a));
        Ok(hits
            .into_iter()
            .map(|c| {
                // Enclosure-only scans skip the divisions of concentration; fill it in here
                // with the same arithmetic.
                let (enc, conc) = if ranking.needs_concentration() {
                    (c.enc, c.conc)
                } else {
                    self.blocks.exact_one(&q, c.slot as usize)
                };
                Hit { index: c.index as usize, enclosure: enc, concentration: conc, score: c.score }
            })
            .collect())
    }

    /// [`GalleryIndex::top_k`] of every query, in parallel. With `exclude_same` query i is
    /// gallery box i (the gallery against itself, as SfM pair selection asks) and is left
    /// out of its own results.
    pub fn top_k_each(
        &self,
        queries: &[BoxEmbedding],
        k: usize,
        ranking: Ranking,
        exclude_same: bool,
    ) -> Result<Vec<Vec<Hit>>> {
        queries
            .par_iter()
            .enumerate()
            .map(|(i, q)| {
                let extra = usize::from(exclude_same);
                let mut hits = self.top_k(q, k + extra, ranking, Strategy::Auto)?;
                if exclude_same {
                    match hits.iter().position(|h| h.index == i) {
                        Some(at) => {
                            hits.remove(at);
                        }
                        None => hits.truncate(k),
                    }
                }
                Ok(hits)
            })
            .collect()
    }

    /// Flat or filtered scan over contiguous ranges of blocks, each with its own top-k.
    fn scan(&self, q: &PreparedQuery, k: usize, ranking: Ranking, filtered: bool) -> TopK {
        let quant = filtered.then(|| self.quantized());
        let n_blocks = self.blocks.n_blocks;
        // The best k-th score any task holds, shared: every task's k-th score is a lower bound
        // of the final k-th score, so a box whose bound is below it cannot enter. Scores are
        // ≥ 0, and non-negative f32 order like their bits.
        // Seeded from a few leaves of the tree, found best-first, so that tasks whose ranges
        // hold no good box prune from their first block on.
        let seed = match quant {
            Some(_) => self.tree_search(self.tree(), q, k, ranking, SEED_LEAVES).0.threshold().max(0.0),
            None => 0.0,
        };
        let shared = AtomicU32::new(seed.to_bits());
        let run = |range: std::ops::Range<usize>| {
            let mut top = TopK::new(k);
            let shared = &shared;
            match (quant, ranking.needs_concentration()) {
                (None, false) => self.scan_range::<false>(q, ranking, range, None, &mut top, shared),
                (None, true) => self.scan_range::<true>(q, ranking, range, None, &mut top, shared),
                (Some(qz), false) => self.scan_range::<false>(q, ranking, range, Some(qz), &mut top, shared),
                (Some(qz), true) => self.scan_range::<true>(q, ranking, range, Some(qz), &mut top, shared),
            }
            top
        };
        if n_blocks <= SERIAL_BLOCKS {
            return run(0..n_blocks);
        }
        let tasks = (rayon::current_num_threads() * 4).min(n_blocks / SERIAL_BLOCKS).max(1);
        let per = n_blocks.div_ceil(tasks);
        (0..tasks)
            .into_par_iter()
            .map(|t| run(t * per..((t + 1) * per).min(n_blocks)))
            .reduce(|| TopK::new(k), TopK::merge)
    }

    /// Scans blocks of `range` into `top`. A block is skipped only when every box's bound is
    /// strictly below the current k-th score: slots are not in gallery order, so a box that
    /// ties the k-th score may still win on its lower index and must be scored.
    fn scan_range<const CONC: bool>(
        &self,
        q: &PreparedQuery,
        ranking: Ranking,
        range: std::ops::Range<usize>,
        quant: Option<&Quantized>,
        top: &mut TopK,
        shared: &AtomicU32,
    ) {
        for b in range {
            if let Some(qz) = quant {
                let local = top.threshold();
                let global =
                    f32::from_bits(shared.fetch_max(local.max(0.0).to_bits(), AtomicOrdering::Relaxed));
                let thr = global.max(local);
                if !self.block_may_enter(q, ranking, qz, b, thr) {
                    continue;
                }
            }
            let (enc, conc) = self.blocks.exact::<CONC>(q, b);
            let thr = top.threshold();
            for l in 0..LANES {
                let slot = b * LANES + l;
                let id = self.ids[slot];
                if id == u32::MAX {
                    break;
                }
                if let Some(score) = ranking.score(enc[l], conc[l]) {
                    if score >= thr {
                        top.offer(Cand { score, index: id, slot: slot as u32, enc: enc[l], conc: conc[l] });
                    }
                }
            }
        }
    }

    /// Whether any box of block `b` may still score at or above `thr`, from the 8-bit codes.
    ///
    /// Proof of the enclosure bound: codes are rounded outwards (dequantised lower ≤ m,
    /// upper ≥ M, checked in the same f32 expression used here), the factor min(1,
    /// max(0, min(M, M_q) − max(m, m_q))/len_q) is monotone in both corners under IEEE
    /// rounding, and the filter's x·inv_len with inv_len ≥ 1/len (rounded up) rounds to no
    /// less than x/len, so each bound factor is ≥ the exact one; all factors are ≤ 1, so the
    /// product over the first g groups (a prefix of the exact product's order) is ≥ the full
    /// exact product. Before group k the bound is tightened by the dimensions not yet read:
    /// there each exact factor is min(1, inter_d/len_q_d) ≤ len_r_d/len_q_d, so the product
    /// over them is ≤ vol_rest(r)/vol_rest(q), stored per box rounded up and taken with a
    /// relative margin of `CONC_MARGIN` against the f32 rounding of the exact product (≤ D
    /// ulps, i.e. ~2·10⁻⁶ at D = 32). The concentration bound uses
    /// NBO(r→q) = NBO(q→r)·vol(q)/vol(r) (exact in reals, both from the same f32 sides) with
    /// a relative margin of `CONC_MARGIN`, which is 100× the rounding of the f32 products and
    /// the f64 log volumes.
    fn block_may_enter(
        &self,
        q: &PreparedQuery,
        ranking: Ranking,
        qz: &Quantized,
        b: usize,
        thr: f32,
    ) -> bool {
        if thr == f32::NEG_INFINITY {
            return true;
        }
        let n_groups = qz.groups.len();
        let mut enc = [1f32; LANES];
        let mut ratio: Option<[f32; LANES]> = None;
        for (k, g) in qz.groups.iter().enumerate() {
            // Stage k: the exact-bound product of groups < k times the volume ratio of the
            // rest (see the proof above); checked before reading group k's codes.
            let inv_q = inv_volume_up(q.log_rest[k]);
            #[allow(clippy::expect_used, reason = "a slice of LANES values is an array of LANES")]
            let rest: &[f32; LANES] =
                qz.rest_volume[(b * n_groups + k) * LANES..][..LANES].try_into().expect("lanes");
            let mut bound = [0f32; LANES];
            for l in 0..LANES {
                bound[l] = enc[l] * fmin(rest[l] * inv_q, 1.0);
            }
            if !self.lanes_may_enter(q, ranking, &bound, &mut ratio, b, thr) {
                return false;
            }
            let lo_codes: &[u8] = &g.lower[b * g.size * LANES..][..g.size * LANES];
            let hi_codes: &[u8] = &g.upper[b * g.size * LANES..][..g.size * LANES];
            for j in 0..g.size {
                let d = g.start + j;
                let (base, step) = (qz.base[d], qz.step[d]);
                let (qm, qx, qi) = (q.lower[d], q.upper[d], q.inv_len[d]);
                #[allow(clippy::expect_used, reason = "a slice of LANES values is an array of LANES")]
                let lo: &[u8; LANES] = lo_codes[j * LANES..][..LANES].try_into().expect("lanes");
                #[allow(clippy::expect_used, reason = "a slice of LANES values is an array of LANES")]
                let hi: &[u8; LANES] = hi_codes[j * LANES..][..LANES].try_into().expect("lanes");
                for l in 0..LANES {
                    let m = dequant(base, step, lo[l]);
                    let mx = dequant(base, step, hi[l]);
                    let inter = fmax(fmin(mx, qx) - fmax(m, qm), 0.0);
                    enc[l] *= fmin(inter * qi, 1.0);
                }
            }
        }
        self.lanes_may_enter(q, ranking, &enc, &mut ratio, b, thr)
    }

    /// Whether some lane's score bound, from enclosure bounds `enc`, is above `thr`.
    fn lanes_may_enter(
        &self,
        q: &PreparedQuery,
        ranking: Ranking,
        enc: &[f32; LANES],
        ratio: &mut Option<[f32; LANES]>,
        b: usize,
        thr: f32,
    ) -> bool {
        match ranking {
            Ranking::Enclosure => enc.iter().any(|&e| e >= thr),
            _ => {
                let r = ratio.get_or_insert_with(|| self.volume_ratios(q, b));
                (0..LANES).any(|l| {
                    let conc = fmin(enc[l] * r[l], 1.0);
                    ranking.bound(enc[l], conc).is_some_and(|s| s >= thr)
                })
            }
        }
    }

    /// (1 + margin)·vol(q)/vol(r) for the 16 boxes of block `b`.
    fn volume_ratios(&self, q: &PreparedQuery, b: usize) -> [f32; LANES] {
        let mut r = [0f32; LANES];
        for (l, r) in r.iter_mut().enumerate() {
            if let Some(lv) = self.log_volume.get(b * LANES + l) {
                *r = ((q.log_volume - lv).exp() as f32) * (1.0 + CONC_MARGIN);
            }
        }
        r
    }

    /// Best-first search of the tree: nodes in order of their score bound; stops when the
    /// best remaining bound is below the k-th score. Ties are kept exact by pruning only on
    /// a strictly lower bound (slots are not in index order here).
    ///
    /// Returns the top-k found and whether the search finished (false: it stopped at
    /// `max_leaves` leaves, and the top-k is only a lower bound of the true one).
    fn tree_search(
        &self,
        tree: &Tree,
        q: &PreparedQuery,
        k: usize,
        ranking: Ranking,
        max_leaves: usize,
    ) -> (TopK, bool) {
        let mut leaves = 0usize;
        let mut top = TopK::new(k);
        let mut queue = BinaryHeap::new();
        let bound = |node: usize| {
            let (e, c) = tree.node_bounds(q, node);
            ranking.bound(e, c)
        };
        if let Some(s) = bound(0) {
            queue.push(NodeEntry(s, 0));
        }
        while let Some(NodeEntry(ub, node)) = queue.pop() {
            if ub < top.threshold() {
                break;
            }
            let nd = tree.nodes[node as usize];
            if nd.children[0] == u32::MAX {
                if leaves == max_leaves {
                    return (top, false);
                }
                leaves += 1;
                let b = nd.first_block as usize;
                let (enc, conc) = if ranking.needs_concentration() {
                    self.blocks.exact::<true>(q, b)
                } else {
                    self.blocks.exact::<false>(q, b)
                };
                for l in 0..LANES {
                    let slot = b * LANES + l;
                    let id = self.ids[slot];
                    if id == u32::MAX {
                        break;
                    }
                    if let Some(score) = ranking.score(enc[l], conc[l]) {
                        top.offer(Cand { score, index: id, slot: slot as u32, enc: enc[l], conc: conc[l] });
                    }
                }
            } else {
                for child in nd.children {
                    if let Some(s) = bound(child as usize) {
                        if s >= top.threshold() {
                            queue.push(NodeEntry(s, child));
                        }
                    }
                }
            }
        }
        (top, true)
    }
}
