//! The paper's Table-1 metrics over pairs counted once, both directions.
use serde::{Deserialize, Serialize};

/// One unordered pair with its true and predicted overlaps in both directions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairPrediction {
    /// NSO(a→b), NSO(b→a).
    pub truth: [f32; 2],
    /// Predicted (a→b), (b→a).
    pub predicted: [f32; 2],
}

/// L1, RMSE and Acc<0.1 as defined in the paper (PAPER.md, "Results"):
/// L1 = mean over pairs of |e(a→b)| + |e(b→a)|; RMSE = sqrt(mean over pairs of
/// e(a→b)² + e(b→a)²); Acc<0.1 = share of the 2·pairs directed errors below 0.1.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    pub pairs: usize,
    pub l1: f64,
    pub rmse: f64,
    pub acc_01: f64,
}

impl Metrics {
    /// The metrics of `pairs`; `None` when there are none.
    #[must_use]
    pub fn of(pairs: &[PairPrediction]) -> Option<Metrics> {
        if pairs.is_empty() {
            return None;
        }
        let (mut l1, mut sq, mut hits) = (0.0f64, 0.0f64, 0usize);
        for p in pairs {
            for d in 0..2 {
                let e = f64::from(p.predicted[d]) - f64::from(p.truth[d]);
                l1 += e.abs();
                sq += e * e;
                hits += usize::from(e.abs() < 0.1);
            }
        }
        let n = pairs.len() as f64;
        Some(Metrics {
            pairs: pairs.len(),
            l1: l1 / n,
            rmse: (sq / n).sqrt(),
            acc_01: hits as f64 / (2.0 * n),
        })
    }
}

/// Top-1 retrieval quality: how close ranking by a predicted overlap comes to retrieving,
/// for each frame, the frame it overlaps most — what retrieval for localization needs and
/// L1 / RMSE / Acc<0.1 over random pairs do not measure (a model can predict most pairs
/// well and still rank the few high ones badly).
///
/// `truth` and `predicted` are row-major `n × n` directed matrices (NaN where unknown). Both
/// are ranked by their symmetric value ½(o(i→j) + o(j→i)), as retrieval ranks (box:
/// ½(enclosure + concentration)). For every query frame i (of `queries`) with a known
/// partner of positive overlap, the score is NSO_sym(i, j*) / max_j NSO_sym(i, j), where j*
/// maximises the prediction; the result is the mean over those frames (1 for a perfect
/// ranking; [`Top1::mean`] is `None` when there are none).
#[must_use]
pub fn top1_retrieval(
    n: usize,
    truth: &[f32],
    predicted: &[f32],
    queries: impl IntoIterator<Item = usize>,
) -> Top1 {
    assert_eq!(truth.len(), n * n, "truth is not n × n");
    assert_eq!(predicted.len(), n * n, "predictions are not n × n");
    let symmetric = |m: &[f32], i: usize, j: usize| 0.5 * (m[i * n + j] + m[j * n + i]);
    let (mut sum, mut scored) = (0.0f64, 0usize);
    for i in queries {
        let known = (0..n).filter(|&j| j != i && symmetric(truth, i, j).is_finite());
        let (mut best, mut pick) = (0.0f32, None::<(f32, f32)>);
        for j in known {
            let (t, p) = (symmetric(truth, i, j), symmetric(predicted, i, j));
            best = best.max(t);
            if p.is_finite() && pick.is_none_or(|(q, _)| p > q) {
                pick = Some((p, t));
            }
        }
        if let (Some((_, t)), true) = (pick, best > 0.0) {
            sum += f64::from(t / best);
            scored += 1;
        }
    }
    Top1 { sum, scored }
}

/// Top-1 retrieval quality kept as a sum over the query frames that have a score, so that
/// the queries of several sets (one validation split per scene) pool into one mean.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Top1 {
    pub sum: f64,
    /// Query frames with a known partner of positive overlap.
    pub scored: usize,
}

impl Top1 {
    /// The mean over the scored frames; `None` when there are none.
    #[must_use]
    pub fn mean(self) -> Option<f64> {
        (self.scored > 0).then(|| self.sum / self.scored as f64)
    }
}

impl std::iter::Sum for Top1 {
    fn sum<I: Iterator<Item = Top1>>(iter: I) -> Top1 {
        iter.fold(Top1::default(), |a, b| Top1 { sum: a.sum + b.sum, scored: a.scored + b.scored })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn top1_retrieval_hand_worked() {
        let nan = f32::NAN;
        // Frame 0's partners: 1 (sym 0.8) and 2 (sym 0.4); frame 3 knows only 0 (sym 0.5).
        #[rustfmt::skip]
        let truth = [
            1.0, 0.9, 0.5, 0.5,
            0.7, 1.0, nan, nan,
            0.3, nan, 1.0, nan,
            0.5, nan, nan, 1.0,
        ];
        // The prediction prefers 2 for frame 0 (0.45 > 0.3): frame 0 scores 0.4 / 0.8.
        // Frame 1 and 2 know only frame 0 and get it: 1. Frame 3's pick is 0: 1.
        #[rustfmt::skip]
        let predicted = [
            1.0, 0.2, 0.5, 0.1,
            0.4, 1.0, 0.9, 0.9,
            0.4, 0.9, 1.0, 0.9,
            0.1, 0.9, 0.9, 1.0,
        ];
        let all = top1_retrieval(4, &truth, &predicted, 0..4);
        let q = all.mean().unwrap();
        assert!((q - (0.5 + 1.0 + 1.0 + 1.0) / 4.0).abs() < 1e-6, "{q}");
        // Only some frames as queries.
        let q = top1_retrieval(4, &truth, &predicted, [0, 3]).mean().unwrap();
        assert!((q - (0.5 + 1.0) / 2.0).abs() < 1e-6, "{q}");
        // Two sets pool into the mean over all their scored queries, not the mean of means.
        let pooled: Top1 =
            [top1_retrieval(4, &truth, &predicted, [0]), top1_retrieval(4, &truth, &predicted, [1, 2, 3])]
                .into_iter()
                .sum();
        assert_eq!(pooled.scored, 4);
        assert!((pooled.mean().unwrap() - all.mean().unwrap()).abs() < 1e-12);
        // Ranking by the truth itself is perfect.
        assert!((top1_retrieval(4, &truth, &truth, 0..4).mean().unwrap() - 1.0).abs() < 1e-12);
        // No known pair, or no query: nothing to measure.
        let unknown = [1.0, nan, nan, 1.0];
        assert!(top1_retrieval(2, &unknown, &unknown, 0..2).mean().is_none());
        assert_eq!(top1_retrieval(4, &truth, &truth, []), Top1::default());
    }

    #[test]
    fn hand_worked_pairs() {
        // Errors: pair 1 (+0.05, −0.2), pair 2 (0, +0.3).
        let pairs = [
            PairPrediction { truth: [0.5, 0.4], predicted: [0.55, 0.2] },
            PairPrediction { truth: [0.1, 0.0], predicted: [0.1, 0.3] },
        ];
        let m = Metrics::of(&pairs).unwrap();
        assert!((m.l1 - (0.25 + 0.3) / 2.0).abs() < 1e-6);
        assert!((m.rmse - ((0.0025 + 0.04 + 0.09) / 2.0f64).sqrt()).abs() < 1e-6);
        assert!((m.acc_01 - 0.5).abs() < 1e-12);
        assert!(Metrics::of(&[]).is_none());
    }
}
