//! Reading the relation between a query and a retrieved image from the two NBOs, and their
//! relative scale.

use serde::{Deserialize, Serialize};

use crate::error::{BoxesError, Result};

/// What a retrieved image r is to a query q, from enclosure = NBO(q→r) (how much of q r
/// shows) and concentration = NBO(r→q) (how much of r lies inside q).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Relation {
    /// r is a zoom-in on q: r shows little of q but lies (mostly) inside it.
    ZoomIn,
    /// r is a zoom-out of q: r shows (most of) q and much else.
    ZoomOut,
    /// Both directions high: nearly the same view.
    CloneLike,
    /// Both below `high` but not both below `floor`: a crop-out or an oblique view.
    CropOut,
    /// Both directions below `floor`: no usable overlap.
    Unrelated,
}

impl Relation {
    /// All relations, in the order used by tables and confusion matrices.
    pub const ALL: [Relation; 5] =
        [Relation::ZoomIn, Relation::ZoomOut, Relation::CloneLike, Relation::CropOut, Relation::Unrelated];

    /// A short lower-case name (`zoom-in`, `zoom-out`, `clone-like`, `crop-out`, `unrelated`).
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Relation::ZoomIn => "zoom-in",
            Relation::ZoomOut => "zoom-out",
            Relation::CloneLike => "clone-like",
            Relation::CropOut => "crop-out",
            Relation::Unrelated => "unrelated",
        }
    }
}

impl std::fmt::Display for Relation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Thresholds that split the (enclosure, concentration) square into relations.
///
/// Defaults: `high = 0.5`, `floor = 0.05`.
/// - `high = 0.5`: for two images of equal pixel count where one is a centred zoom of the
///   other by a linear factor s, the zoomed-out direction sees 1/s² of the other, so 0.5 is
///   the point s = √2: pairs closer in scale than √2 (and well aligned) are clone-like,
///   pairs further apart are zooms. It is also the middle of the unit square, i.e. the
///   quadrants the paper reads its enclosure–concentration plot by (Fig. 4).
/// - `floor = 0.05`: below 5 % of either image's surface shared, local-feature matching
///   rarely succeeds, and it is about the per-direction error of the paper's box models
///   (L1 over both directions 0.06–0.13), so smaller values are indistinguishable from 0.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RelationThresholds {
    /// A direction at or above this is "high".
    pub high: f32,
    /// Both directions below this: unrelated.
    pub floor: f32,
}

impl Default for RelationThresholds {
    fn default() -> Self {
        RelationThresholds { high: 0.5, floor: 0.05 }
    }
}

impl RelationThresholds {
    /// Checks 0 ≤ floor ≤ high ≤ 1.
    pub fn validate(&self) -> Result<()> {
        if !(0.0..=1.0).contains(&self.high) || !(0.0..=1.0).contains(&self.floor) || self.floor > self.high {
            return Err(BoxesError::InvalidParameter(format!(
                "relation thresholds need 0 ≤ floor ≤ high ≤ 1, got floor {} high {}",
                self.floor, self.high
            )));
        }
        Ok(())
    }

    /// The relation of retrieved r to query q from enclosure NBO(q→r) and concentration
    /// NBO(r→q).
    #[must_use]
    pub fn classify(&self, enclosure: f32, concentration: f32) -> Relation {
        let enc_high = enclosure >= self.high;
        let conc_high = concentration >= self.high;
        match (enc_high, conc_high) {
            (true, true) => Relation::CloneLike,
            (false, true) => Relation::ZoomIn,
            (true, false) => Relation::ZoomOut,
            (false, false) if enclosure < self.floor && concentration < self.floor => Relation::Unrelated,
            (false, false) => Relation::CropOut,
        }
    }

    /// How far the point (enclosure, concentration) lies inside its relation's region: the
    /// relation stays the same while each direction moves by less than this (the L∞
    /// distance to the nearest boundary). A recall over pairs near a boundary measures
    /// errors smaller than the margin, not whether zooms are seen.
    #[must_use]
    pub fn margin(&self, enclosure: f32, concentration: f32) -> f32 {
        let (e, c, h, f) = (enclosure, concentration, self.high, self.floor);
        match self.classify(e, c) {
            Relation::CloneLike => (e - h).min(c - h),
            Relation::ZoomIn => (h - e).min(c - h),
            Relation::ZoomOut => (e - h).min(h - c),
            // The unrelated square [0, floor)² is the third boundary.
            Relation::CropOut => (h - e).min(h - c).min((e - f).max(c - f)),
            Relation::Unrelated => (f - e).min(f - c),
        }
    }
}

/// Pairs whose true relation has at least this [`RelationThresholds::margin`] are "clear":
/// 0.05 is about the per-direction L1 of the trained box models on redkitchen (0.046–0.06),
/// so a nearer pair flips with an ordinary error.
pub const CLEAR_MARGIN: f32 = 0.05;

/// Which image a scale correction may enlarge.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum ScalePolicy {
    /// As the released code: never upsample; when x would need a factor above 1, y is
    /// downscaled by its inverse instead.
    #[default]
    DownsampleOnly,
    /// Apply the raw factor s to x and leave y alone (may upsample x).
    ScaleFirst,
}

/// The relative scale of two images and the factors to resize each by.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RelativeScale {
    /// s = sqrt((N_y/N_x) · NBO(y→x)/NBO(x→y)): the factor that makes x's view of the shared
    /// surface as large (in pixels) as y's.
    pub raw: f64,
    /// Factor to resize image x by.
    pub factor_x: f64,
    /// Factor to resize image y by.
    pub factor_y: f64,
}

/// Relative scale from the two NBOs (or NSOs) and the two pixel counts.
///
/// With A_x, A_y the pixels the shared surface covers in x and y, NBO(x→y) ≈ A_x/N_x and
/// NBO(y→x) ≈ A_y/N_y, so (N_y/N_x)·NBO(y→x)/NBO(x→y) = A_y/A_x = s² (the paper's
/// "Relative scale"). Errors when an NBO is not positive (the pair shares nothing, so no
/// scale is defined) or a pixel count is zero.
pub fn relative_scale(
    nbo_xy: f64,
    nbo_yx: f64,
    pixels_x: u64,
    pixels_y: u64,
    policy: ScalePolicy,
) -> Result<RelativeScale> {
    if !nbo_xy.is_finite() || !nbo_yx.is_finite() || nbo_xy <= 0.0 || nbo_yx <= 0.0 {
        return Err(BoxesError::ScaleUndefined(format!(
            "both overlaps must be positive, got NBO(x→y) = {nbo_xy}, NBO(y→x) = {nbo_yx}"
        )));
    }
    if pixels_x == 0 || pixels_y == 0 {
        return Err(BoxesError::ScaleUndefined(format!("pixel counts {pixels_x} and {pixels_y}")));
    }
    let raw = ((pixels_y as f64 / pixels_x as f64) * nbo_yx / nbo_xy).sqrt();
    let (factor_x, factor_y) = match policy {
        ScalePolicy::ScaleFirst => (raw, 1.0),
        ScalePolicy::DownsampleOnly if raw <= 1.0 => (raw, 1.0),
        ScalePolicy::DownsampleOnly => (1.0, 1.0 / raw),
    };
    Ok(RelativeScale { raw, factor_x, factor_y })
}

/// Counts of (true relation, predicted relation), rows and columns in [`Relation::ALL`]
/// order: how well relations read from predicted overlaps match those of the true ones.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RelationConfusion {
    /// `counts[truth][predicted]`.
    pub counts: [[usize; 5]; 5],
    /// The same for the pairs whose true relation is clear (margin ≥ [`CLEAR_MARGIN`]);
    /// counted by [`RelationConfusion::add_overlaps`] only.
    #[serde(default)]
    pub clear: [[usize; 5]; 5],
    /// `errors[truth]`: the sums of predicted − true enclosure and concentration over the
    /// pairs truly `truth`, counted by [`RelationConfusion::add_overlaps`] only. Their means
    /// ([`RelationConfusion::mean_error`]) say which way a relation's pairs are pulled.
    #[serde(default)]
    pub errors: [[f64; 2]; 5],
}

impl Relation {
    /// Position in [`Relation::ALL`].
    #[must_use]
    pub fn index(self) -> usize {
        Relation::ALL.iter().position(|&r| r == self).unwrap_or(0)
    }
}

impl RelationConfusion {
    pub fn add(&mut self, truth: Relation, predicted: Relation) {
        self.counts[truth.index()][predicted.index()] += 1;
    }

    /// Adds a pair from its true and predicted (enclosure, concentration), also to
    /// [`RelationConfusion::clear`] when the true relation's margin is at least
    /// [`CLEAR_MARGIN`].
    pub fn add_overlaps(&mut self, thresholds: &RelationThresholds, truth: [f32; 2], predicted: [f32; 2]) {
        let (t, p) =
            (thresholds.classify(truth[0], truth[1]), thresholds.classify(predicted[0], predicted[1]));
        self.add(t, p);
        if thresholds.margin(truth[0], truth[1]) >= CLEAR_MARGIN {
            self.clear[t.index()][p.index()] += 1;
        }
        for (sum, (p, t)) in self.errors[t.index()].iter_mut().zip(predicted.iter().zip(truth)) {
            *sum += f64::from(*p) - f64::from(t);
        }
    }

    /// Of the pairs truly `r` added by [`RelationConfusion::add_overlaps`], the mean
    /// predicted − true (enclosure, concentration) (None when there are none).
    #[must_use]
    pub fn mean_error(&self, r: Relation) -> Option<[f64; 2]> {
        let n = self.counts[r.index()].iter().sum::<usize>();
        let [e, c] = self.errors[r.index()];
        (n > 0).then(|| [e / n as f64, c / n as f64])
    }

    /// Of the pairs truly `r`, the share that are clear (None when there are none).
    #[must_use]
    pub fn clear_share(&self, r: Relation) -> Option<f64> {
        let (all, clear) =
            (self.counts[r.index()].iter().sum::<usize>(), self.clear[r.index()].iter().sum::<usize>());
        (all > 0).then(|| clear as f64 / all as f64)
    }

    /// Of the clear pairs truly `r`, the share predicted `r` (None when there are none).
    #[must_use]
    pub fn clear_recall(&self, r: Relation) -> Option<f64> {
        row_recall(&self.clear, r)
    }

    #[must_use]
    pub fn total(&self) -> usize {
        self.counts.iter().flatten().sum()
    }

    /// Share of pairs whose predicted relation is the true one.
    #[must_use]
    pub fn agreement(&self) -> f64 {
        let diagonal: usize = (0..5).map(|i| self.counts[i][i]).sum();
        diagonal as f64 / self.total().max(1) as f64
    }

    /// Of the pairs truly `r`, the share predicted `r` (None when there are none).
    #[must_use]
    pub fn recall(&self, r: Relation) -> Option<f64> {
        row_recall(&self.counts, r)
    }

    /// Of the pairs predicted `r`, the share truly `r` (None when there are none).
    #[must_use]
    pub fn precision(&self, r: Relation) -> Option<f64> {
        let n: usize = self.counts.iter().map(|row| row[r.index()]).sum();
        (n > 0).then(|| self.counts[r.index()][r.index()] as f64 / n as f64)
    }
}

/// Of the pairs in `counts[truth][predicted]` truly `r`, the share predicted `r`.
fn row_recall(counts: &[[usize; 5]; 5], r: Relation) -> Option<f64> {
    let row = &counts[r.index()];
    let n: usize = row.iter().sum();
    (n > 0).then(|| row[r.index()] as f64 / n as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_margin_is_the_largest_move_of_both_directions_that_keeps_the_relation() {
        let t = RelationThresholds::default();
        // Hand-worked: (enclosure, concentration) → margin.
        for ((e, c), want) in [
            ((0.9, 0.7), 0.2),    // clone-like, nearest boundary concentration = 0.5
            ((0.2, 0.62), 0.12),  // zoom-in
            ((0.58, 0.44), 0.06), // zoom-out
            ((0.3, 0.45), 0.05),  // crop-out, high is 0.05 away
            ((0.07, 0.06), 0.02), // crop-out, the unrelated square is 0.02 away
            ((0.01, 0.03), 0.02), // unrelated
        ] {
            assert!((t.margin(e, c) - want).abs() < 1e-6, "({e}, {c}): {} ≠ {want}", t.margin(e, c));
        }
        // Against brute force: no move of both directions by less than the margin changes
        // the relation, and some move by a little more does.
        let steps = 40;
        for i in 0..=100 {
            for j in 0..=100 {
                let (e, c) = (i as f32 / 100.0, j as f32 / 100.0);
                let (m, r) = (t.margin(e, c), t.classify(e, c));
                assert!(m >= 0.0);
                let moves = |scale: f32| {
                    (0..=steps).flat_map(move |a| {
                        (0..=steps).map(move |b| {
                            let d = |k: i32| scale * (2.0 * k as f32 / steps as f32 - 1.0);
                            (e + d(a), c + d(b))
                        })
                    })
                };
                assert!(moves(m * 0.999).all(|(x, y)| t.classify(x, y) == r), "({e}, {c}) margin {m}");
                assert!(
                    moves(m + 0.011).any(|(x, y)| t.classify(x, y) != r),
                    "({e}, {c}): the relation survives more than its margin {m}"
                );
            }
        }
    }

    #[test]
    fn confusion_counts_agreement_recall_and_precision() {
        let t = RelationThresholds::default();
        let mut c = RelationConfusion::default();
        // (truth enc, conc), (predicted enc, conc)
        for (truth, pred) in [
            ((0.2, 0.9), (0.3, 0.8)),  // zoom-in, right
            ((0.2, 0.9), (0.6, 0.7)),  // zoom-in read as clone-like
            ((0.9, 0.8), (0.7, 0.9)),  // clone-like, right
            ((0.0, 0.01), (0.1, 0.2)), // unrelated read as crop-out
        ] {
            c.add(t.classify(truth.0, truth.1), t.classify(pred.0, pred.1));
        }
        assert_eq!(c.total(), 4);
        assert!((c.agreement() - 0.5).abs() < 1e-12);
        assert_eq!(c.recall(Relation::ZoomIn), Some(0.5));
        assert_eq!(c.precision(Relation::CloneLike), Some(0.5));
        assert_eq!(c.recall(Relation::ZoomOut), None);
        assert_eq!(c.counts[Relation::Unrelated.index()][Relation::CropOut.index()], 1);
        for (i, r) in Relation::ALL.iter().enumerate() {
            assert_eq!(r.index(), i);
        }
        assert_eq!(c.clear, [[0; 5]; 5], "`add` knows no margins");
    }

    #[test]
    fn clear_pairs_are_counted_apart() {
        let t = RelationThresholds::default();
        let mut c = RelationConfusion::default();
        for (truth, pred) in [
            ([0.58, 0.46], [0.52, 0.51]), // zoom-out 0.04 from a boundary, read as clone-like
            ([0.7, 0.3], [0.6, 0.4]),     // clear zoom-out, right
            ([0.7, 0.3], [0.45, 0.4]),    // clear zoom-out, read as crop-out
            ([0.2, 0.9], [0.3, 0.8]),     // clear zoom-in, right
        ] {
            c.add_overlaps(&t, truth, pred);
        }
        assert_eq!(c.total(), 4);
        assert_eq!(c.recall(Relation::ZoomOut), Some(1.0 / 3.0));
        assert_eq!(c.clear_share(Relation::ZoomOut), Some(2.0 / 3.0));
        assert_eq!(c.clear_recall(Relation::ZoomOut), Some(0.5));
        assert_eq!(c.clear[Relation::ZoomOut.index()][Relation::CropOut.index()], 1);
        assert_eq!(c.clear_recall(Relation::ZoomIn), Some(1.0));
        assert_eq!(c.clear_share(Relation::CloneLike), None);
        // Mean predicted − true per true relation, worked by hand from the four pairs.
        let close = |got: Option<[f64; 2]>, want: [f64; 2]| {
            let got = got.expect("pairs of this relation");
            assert!((got[0] - want[0]).abs() < 1e-6 && (got[1] - want[1]).abs() < 1e-6, "{got:?} ≠ {want:?}");
        };
        close(c.mean_error(Relation::ZoomOut), [(-0.06 - 0.1 - 0.25) / 3.0, (0.05 + 0.1 + 0.1) / 3.0]);
        close(c.mean_error(Relation::ZoomIn), [0.1, -0.1]);
        assert_eq!(c.mean_error(Relation::CloneLike), None);
    }
}
