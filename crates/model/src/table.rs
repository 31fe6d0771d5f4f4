//! The paper's Table 1 and what this project adds to it, as data: a row per trained model
//! (L1, RMSE, Acc<0.1, top-1 retrieval, the relation confusion of box models, the per-pair
//! predictions) and the floors every number should beat (the training mean, NSO_sym), and the
//! relative-scale rows against a truth. Front ends print or serialize them.

use std::path::{Path, PathBuf};

use boxes::{RelationConfusion, RelationThresholds};
use serde::{Deserialize, Serialize};

use crate::data::ImageSet;
use crate::error::ModelError;
use crate::metrics::{top1_retrieval, Metrics, PairPrediction};
use crate::{infer, OverlapNet, OverlapTargets, Target};

fn no_pairs<E: From<ModelError>>() -> E {
    ModelError::Data("no pairs".into()).into()
}

/// One line of the table.
#[derive(Debug, Serialize)]
pub struct Row {
    pub name: String,
    pub kind: String,
    #[serde(flatten)]
    pub metrics: Metrics,
    /// Top-1 retrieval quality over all frames of the ground truth
    /// ([`model::metrics::top1_retrieval`]); none for the constant floor, which cannot rank.
    pub top1: Option<f64>,
    /// True relations (rows) against those read from the predictions (columns), for
    /// predictors that give both directions.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub relations: Option<RelationConfusion>,
    /// The per-pair predictions of a trained model (in the order of the evaluated pairs);
    /// none for the floors.
    #[serde(skip)]
    pub predictions: Option<Vec<PairPrediction>>,
}

/// One line of the relative-scale table.
#[derive(Debug, Serialize)]
pub struct ScaleRow {
    pub name: String,
    /// Pairs whose true scale is defined.
    pub pairs: usize,
    /// Median |log2(predicted / true scale)|: 1 is a factor of 2 off.
    pub median_abs_log2: f64,
    /// Share of pairs within a quarter octave (a factor of 2^0.25 ≈ 1.19).
    pub within_quarter_octave: f64,
}

/// Rows for `nets` on `pairs` of `targets` (indices into its frames, which `images` decodes
/// at a given input size), then the constant `mean.0` floor (described by `mean.1`) and
/// NSO_sym; top-1 retrieval is measured for the frames `queries` of `targets`.
pub fn table_rows<E: From<ModelError>>(
    nets: &[(String, OverlapNet)],
    targets: &OverlapTargets,
    queries: &[usize],
    pairs: &[(usize, usize, [f32; 2])],
    mean: (f32, &str),
    images: impl Fn([i64; 2]) -> std::result::Result<ImageSet, E>,
) -> std::result::Result<Vec<Row>, E> {
    let nso = targets.matrix(Target::Nso);
    let mut rows = Vec::new();
    for (name, net) in nets {
        let embedding = infer::embed_images(net, &images(net.config.input)?, 32);
        let predictions = infer::pair_predictions(&embedding, &net.config.head, pairs);
        let directional = matches!(net.config.head, crate::HeadKind::Box { .. });
        rows.push(Row {
            name: name.clone(),
            kind: format!("{} {} D={}", net.config.backbone, net.config.head.name(), net.config.dim),
            metrics: Metrics::of(&predictions).ok_or_else(no_pairs)?,
            top1: infer::retrieval_quality(&embedding, &net.config.head, targets, queries).mean(),
            relations: directional.then(|| relation_confusion(&predictions)),
            predictions: Some(predictions),
        });
    }
    let predict = |f: &dyn Fn([f32; 2]) -> [f32; 2]| -> Vec<PairPrediction> {
        pairs.iter().map(|p| PairPrediction { truth: p.2, predicted: f(p.2) }).collect()
    };
    rows.push(Row {
        name: format!("constant {:.3}", mean.0),
        kind: format!("floor ({})", mean.1),
        metrics: Metrics::of(&predict(&|_| [mean.0, mean.0])).ok_or_else(no_pairs)?,
        top1: None,
        relations: None,
        predictions: None,
    });
    rows.push(Row {
        name: match targets.truth() {
            Target::Nso => "NSO_sym".into(),
            other => format!("{other}_sym"),
        },
        kind: "best symmetric predictor".into(),
        metrics: Metrics::of(&predict(&|t| [0.5 * (t[0] + t[1]); 2])).ok_or_else(no_pairs)?,
        // Ranking by the truth: the ceiling of the column.
        top1: top1_retrieval(targets.len(), nso, nso, queries.iter().copied()).mean(),
        relations: None,
        predictions: None,
    });
    Ok(rows)
}

/// The scale s = sqrt(O(b→a) / O(a→b)) that makes the shared surface as large in a as in b
/// (frames of equal size; [`boxes::relative_scale`]); None when a direction is not positive.
pub fn scale_of(overlaps: [f32; 2]) -> Option<f64> {
    boxes::relative_scale(
        f64::from(overlaps[0]),
        f64::from(overlaps[1]),
        1,
        1,
        boxes::ScalePolicy::ScaleFirst,
    )
    .ok()
    .map(|s| s.raw)
}

/// Relative-scale accuracy against `truth` (per evaluated pair; None where undefined) for
/// each named box model's predictions, then two references: the formula fed the true NSO
/// (the best the boxes can do) and no rescaling at all (s = 1).
pub fn scale_rows(
    models: &[(&str, &[PairPrediction])],
    pairs: &[(usize, usize, [f32; 2])],
    truth: &[Option<f64>],
) -> Vec<ScaleRow> {
    let row = |name: &str, predicted: &dyn Fn(usize) -> Option<f64>| {
        let mut errors: Vec<f64> = truth
            .iter()
            .enumerate()
            .filter_map(|(i, t)| Some((predicted(i)? / (*t)?).log2().abs()))
            .collect();
        errors.sort_by(f64::total_cmp);
        ScaleRow {
            name: name.to_owned(),
            pairs: errors.len(),
            median_abs_log2: errors.get(errors.len() / 2).copied().unwrap_or(f64::NAN),
            within_quarter_octave: errors.iter().filter(|e| **e < 0.25).count() as f64
                / errors.len().max(1) as f64,
        }
    };
    let mut out: Vec<ScaleRow> =
        models.iter().map(|(name, p)| row(name, &|i| scale_of(p[i].predicted))).collect();
    out.push(row("true NSO in the formula", &|i| scale_of(pairs[i].2)));
    out.push(row("no rescaling (s = 1)", &|_| Some(1.0)));
    out
}

/// The box models of `rows` (those with relations) with their predictions, for [`scale_rows`].
pub fn box_predictions(rows: &[Row]) -> Vec<(&str, &[PairPrediction])> {
    rows.iter()
        .filter(|r| r.relations.is_some())
        .filter_map(|r| Some((r.name.as_str(), r.predictions.as_deref()?)))
        .collect()
}

/// Relations of b to a (enclosure = O(a→b), concentration = O(b→a)) with the default
/// thresholds, true from NSO against read from the predictions; each pair counted once.
pub fn relation_confusion(predictions: &[PairPrediction]) -> RelationConfusion {
    let thresholds = RelationThresholds::default();
    let mut confusion = RelationConfusion::default();
    for p in predictions {
        confusion.add_overlaps(&thresholds, p.truth, p.predicted);
    }
    confusion
}

/// Mean directed NSO over the known off-diagonal pairs.
pub fn mean_overlap(t: &OverlapTargets) -> f32 {
    let n = t.len();
    let (mut sum, mut count) = (0.0f64, 0usize);
    for i in 0..n {
        for j in 0..n {
            let v = t.value(Target::Nso, i, j);
            if i != j && v.is_finite() {
                sum += f64::from(v);
                count += 1;
            }
        }
    }
    (sum / count.max(1) as f64) as f32
}

/// The mean and the sample standard deviation of one number over runs (seeds).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Spread {
    pub mean: f64,
    /// With n − 1 in the denominator; 0 for a single run.
    pub sd: f64,
    pub runs: usize,
}

impl Spread {
    /// Over the values that are defined; none when no run defines it.
    pub fn of(values: impl IntoIterator<Item = Option<f64>>) -> Option<Spread> {
        let values: Vec<f64> = values.into_iter().flatten().collect();
        let runs = values.len();
        if runs == 0 {
            return None;
        }
        let mean = values.iter().sum::<f64>() / runs as f64;
        let sd = if runs < 2 {
            0.0
        } else {
            (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (runs - 1) as f64).sqrt()
        };
        Some(Spread { mean, sd, runs })
    }
}

/// One learned row of Table 1 over several runs of the same recipe (seeds): each number's
/// mean ± standard deviation, with every run's step count.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SeedRow {
    pub name: String,
    /// The checkpoints, in the order given.
    pub models: Vec<String>,
    /// The training step each checkpoint was written at, where it records one.
    pub steps: Vec<Option<u64>>,
    pub l1: Option<Spread>,
    pub rmse: Option<Spread>,
    pub acc_01: Option<Spread>,
    pub top1: Option<Spread>,
    /// Share of the pairs whose relation agrees with the truth (box models).
    pub relations: Option<Spread>,
    pub zoom_in_recall: Option<Spread>,
    pub zoom_out_recall: Option<Spread>,
    pub zoom_in_precision: Option<Spread>,
    pub zoom_out_precision: Option<Spread>,
    /// The recall over the true zooms with a clear margin ([`boxes::CLEAR_MARGIN`]).
    pub clear_zoom_in_recall: Option<Spread>,
    pub clear_zoom_out_recall: Option<Spread>,
    /// Median |log2 error| of the relative scale, where it was measured.
    pub scale: Option<Spread>,
}

/// The [`SeedRow`] named `name` of `runs`: each run's Table-1 row, its scale row if measured,
/// and the step its checkpoint was written at.
#[must_use]
pub fn seed_row(name: &str, runs: &[(&Row, Option<&ScaleRow>, Option<u64>)]) -> SeedRow {
    use boxes::Relation::{ZoomIn, ZoomOut};
    let over =
        |f: &dyn Fn(&Row, Option<&ScaleRow>) -> Option<f64>| Spread::of(runs.iter().map(|r| f(r.0, r.1)));
    let confusion =
        |f: &dyn Fn(&RelationConfusion) -> Option<f64>| over(&|r, _| r.relations.as_ref().and_then(f));
    SeedRow {
        name: name.to_owned(),
        models: runs.iter().map(|r| r.0.name.clone()).collect(),
        steps: runs.iter().map(|r| r.2).collect(),
        l1: over(&|r, _| Some(r.metrics.l1)),
        rmse: over(&|r, _| Some(r.metrics.rmse)),
        acc_01: over(&|r, _| Some(r.metrics.acc_01)),
        top1: over(&|r, _| r.top1),
        relations: confusion(&|c| Some(c.agreement())),
        zoom_in_recall: confusion(&|c| c.recall(ZoomIn)),
        zoom_out_recall: confusion(&|c| c.recall(ZoomOut)),
        zoom_in_precision: confusion(&|c| c.precision(ZoomIn)),
        zoom_out_precision: confusion(&|c| c.precision(ZoomOut)),
        clear_zoom_in_recall: confusion(&|c| c.clear_recall(ZoomIn)),
        clear_zoom_out_recall: confusion(&|c| c.clear_recall(ZoomOut)),
        scale: over(&|_, s| s.map(|s| s.median_abs_log2)),
    }
}

impl SeedRow {
    /// The row over seeds of `runs`, rows of one run each (`eval --json` of one checkpoint
    /// per NAME): each number's mean ± sd over the runs that define it, as [`seed_row`] gives
    /// for the same runs evaluated together.
    #[must_use]
    pub fn pool(name: &str, runs: &[&SeedRow]) -> SeedRow {
        let over =
            |f: &dyn Fn(&SeedRow) -> Option<Spread>| Spread::of(runs.iter().map(|r| f(r).map(|s| s.mean)));
        SeedRow {
            name: name.to_owned(),
            models: runs.iter().flat_map(|r| r.models.iter().cloned()).collect(),
            steps: runs.iter().flat_map(|r| r.steps.iter().copied()).collect(),
            l1: over(&|r| r.l1),
            rmse: over(&|r| r.rmse),
            acc_01: over(&|r| r.acc_01),
            top1: over(&|r| r.top1),
            relations: over(&|r| r.relations),
            zoom_in_recall: over(&|r| r.zoom_in_recall),
            zoom_out_recall: over(&|r| r.zoom_out_recall),
            zoom_in_precision: over(&|r| r.zoom_in_precision),
            zoom_out_precision: over(&|r| r.zoom_out_precision),
            clear_zoom_in_recall: over(&|r| r.clear_zoom_in_recall),
            clear_zoom_out_recall: over(&|r| r.clear_zoom_out_recall),
            scale: over(&|r| r.scale),
        }
    }
}

/// What pooling needs of an `eval --json` record: the pairs it scored (--pairs, and --seed
/// that drew them), the content hash of the ground truth it scored against (records of
/// binaries before it was written have none) and its rows over seeds.
#[derive(Debug, Clone, Deserialize)]
pub struct EvaluationRecord {
    pub pairs: usize,
    pub seed: u64,
    #[serde(default)]
    pub gt_hash: Option<String>,
    #[serde(default)]
    pub seeds: Vec<SeedRow>,
}

impl EvaluationRecord {
    pub fn read(path: &Path) -> crate::Result<Self> {
        let bytes = std::fs::read(path).map_err(|e| ModelError::file(path, e))?;
        serde_json::from_slice(&bytes)
            .map_err(|e| ModelError::file(path, format!("not an `eval --json` record: {e}")))
    }
}

/// Separate evaluations pooled ([`pool_seed_rows`]): the pairs, seed and ground truth they
/// share (`gt_hash`: the first record's that has one) and each NAME's row over their runs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PooledSeedRows {
    pub pairs: usize,
    pub seed: u64,
    pub gt_hash: Option<String>,
    pub seeds: Vec<SeedRow>,
}

/// The rows over seeds of separate evaluations (`eval --json`, one checkpoint per NAME and
/// record): each NAME's runs in the order of the records, pooled by [`SeedRow::pool`]. Refused:
/// records without rows over seeds, rows of several runs, and records scored on other pairs
/// or other ground truth than the first (a record without `gt_hash` is compared on its pairs).
pub fn pool_seed_rows(records: &[(PathBuf, EvaluationRecord)]) -> crate::Result<PooledSeedRows> {
    let refuse = |path: &Path, why: String| Err(ModelError::file(path, why));
    let Some((first_path, first)) = records.first() else {
        return Err(ModelError::Data("no evaluation to pool".into()));
    };
    let hashed = records.iter().find_map(|(p, r)| r.gt_hash.as_ref().map(|h| (p, h)));
    let mut groups: Vec<(&str, Vec<&SeedRow>)> = Vec::new();
    for (path, record) in records {
        if (record.pairs, record.seed) != (first.pairs, first.seed) {
            return refuse(
                path,
                format!(
                    "pairs {}, seed {}, but {} has pairs {}, seed {}: the runs must be scored on the same pairs",
                    record.pairs,
                    record.seed,
                    first_path.display(),
                    first.pairs,
                    first.seed
                ),
            );
        }
        if let (Some(hash), Some((hashed_path, expected))) = (&record.gt_hash, hashed) {
            if hash != expected {
                return refuse(
                    path,
                    format!(
                        "ground truth {hash} (gt_hash), but {} was scored on {expected}: the runs must be \
                         scored on the same ground truth",
                        hashed_path.display()
                    ),
                );
            }
        }
        if record.seeds.is_empty() {
            return refuse(path, "no rows over seeds: evaluate with --model NAME=CHECKPOINT".into());
        }
        for row in &record.seeds {
            if row.models.len() != 1 {
                return refuse(
                    path,
                    format!(
                        "{} holds {} runs: give one checkpoint per NAME and record (or all of them to one \
                         eval, which prints their rows over seeds itself)",
                        row.name,
                        row.models.len()
                    ),
                );
            }
            match groups.iter_mut().find(|(name, _)| *name == row.name) {
                Some((_, runs)) => runs.push(row),
                None => groups.push((&row.name, vec![row])),
            }
        }
    }
    Ok(PooledSeedRows {
        pairs: first.pairs,
        seed: first.seed,
        gt_hash: hashed.map(|(_, hash)| hash.clone()),
        seeds: groups.iter().map(|(name, runs)| SeedRow::pool(name, runs)).collect(),
    })
}

/// A [`SeedRow`] per name of `names` (one per row of `rows`, None for rows of no group), in
/// the order the names first appear: the runs of one recipe over seeds, aggregated. `steps`
/// is each row's training step.
#[must_use]
pub fn seed_rows(
    names: &[Option<&str>],
    rows: &[Row],
    scales: Option<&[ScaleRow]>,
    steps: &[Option<u64>],
) -> Vec<SeedRow> {
    let mut groups: Vec<&str> = Vec::new();
    for &name in names.iter().flatten() {
        if !groups.contains(&name) {
            groups.push(name);
        }
    }
    // The trained rows come first, in --model's order; the scale rows of the box models too.
    groups
        .into_iter()
        .map(|name| {
            let runs: Vec<_> = names
                .iter()
                .zip(rows)
                .zip(steps)
                .filter(|((&n, _), _)| n == Some(name))
                .map(|((_, row), &step)| {
                    let scale = scales.and_then(|s| s.iter().find(|s| s.name == row.name));
                    (row, scale, step)
                })
                .collect();
            seed_row(name, &runs)
        })
        .collect()
}

/// The `eval --predictions` CSV: one line per trained model of `rows` and pair of `pairs`
/// (frames named by `names`), with the truth, the prediction, both relations, the truth's
/// margin to the relation thresholds and both scales; written atomically.
pub fn write_predictions(
    path: &Path,
    names: &[String],
    pairs: &[(usize, usize, [f32; 2])],
    rows: &[Row],
    scale_truth: Option<&[Option<f64>]>,
) -> crate::Result<()> {
    let thresholds = RelationThresholds::default();
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record([
        "model",
        "a",
        "b",
        "nso_ab",
        "nso_ba",
        "predicted_ab",
        "predicted_ba",
        "relation",
        "predicted_relation",
        "margin",
        "scale",
        "predicted_scale",
    ])
    .map_err(|e| ModelError::file(path, e))?;
    for row in rows {
        let Some(predictions) = &row.predictions else { continue };
        for (i, (p, &(a, b, _))) in predictions.iter().zip(pairs).enumerate() {
            let ([t_ab, t_ba], [p_ab, p_ba]) = (p.truth, p.predicted);
            w.write_record([
                row.name.clone(),
                names[a].clone(),
                names[b].clone(),
                t_ab.to_string(),
                t_ba.to_string(),
                p_ab.to_string(),
                p_ba.to_string(),
                thresholds.classify(t_ab, t_ba).name().to_owned(),
                thresholds.classify(p_ab, p_ba).name().to_owned(),
                thresholds.margin(t_ab, t_ba).to_string(),
                scenes::csv_number(scale_truth.and_then(|t| t[i])),
                scenes::csv_number(scale_of(p.predicted)),
            ])
            .map_err(|e| ModelError::file(path, e))?;
        }
    }
    let bytes = w.into_inner().map_err(|e| ModelError::file(path, e.into_error()))?;
    scenes::atomic::write_bytes_atomic(path, &bytes)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scale_rows_measure_log2_errors_against_the_truth_and_keep_both_references() {
        // O(a→b) = 0.2, O(b→a) = 0.8: s = sqrt(0.8 / 0.2) = 2.
        let pairs = [(0, 1, [0.2f32, 0.8]), (1, 2, [0.5, 0.5]), (0, 2, [0.0, 0.4])];
        let exact: Vec<PairPrediction> =
            pairs.iter().map(|p| PairPrediction { truth: p.2, predicted: p.2 }).collect();
        // Predicted 4× the truth of the first pair: |log2| = 1.
        let off = vec![
            PairPrediction { truth: pairs[0].2, predicted: [0.05, 0.8] },
            PairPrediction { truth: pairs[1].2, predicted: [0.5, 0.5] },
            PairPrediction { truth: pairs[2].2, predicted: [0.1, 0.1] },
        ];
        let truth = [Some(2.0), Some(1.0), None];
        let rows = scale_rows(&[("exact", &exact), ("off", &off)], &pairs, &truth);
        let names: Vec<&str> = rows.iter().map(|r| r.name.as_str()).collect();
        assert_eq!(names, ["exact", "off", "true NSO in the formula", "no rescaling (s = 1)"]);
        assert_eq!(rows[0].pairs, 2, "a pair without a true scale is not counted");
        assert!(rows[0].median_abs_log2.abs() < 1e-9 && rows[0].within_quarter_octave == 1.0);
        // Errors 1 and 0: the median of two is the upper one.
        assert!((rows[1].median_abs_log2 - 1.0).abs() < 1e-9);
        assert!((rows[1].within_quarter_octave - 0.5).abs() < 1e-12);
        // s = 1 is 1 octave off the first pair and right on the second.
        assert!((rows[3].median_abs_log2 - 1.0).abs() < 1e-9);
    }

    #[test]
    fn a_spread_is_the_mean_and_the_sample_deviation_of_the_defined_values() {
        // 1, 2, 6: mean 3, squares 4 + 1 + 9 = 14 over n − 1 = 2: sd √7.
        let s = Spread::of([Some(1.0), None, Some(2.0), Some(6.0)]).unwrap();
        assert_eq!((s.mean, s.runs), (3.0, 3));
        assert!((s.sd - 7f64.sqrt()).abs() < 1e-12);
        assert_eq!(Spread::of([Some(0.5)]), Some(Spread { mean: 0.5, sd: 0.0, runs: 1 }));
        assert_eq!(Spread::of([None]), None);
    }

    /// A box model's row of `predicted` overlaps for `pairs`.
    fn box_row(
        name: &str,
        pairs: &[(usize, usize, [f32; 2])],
        predicted: &[[f32; 2]],
        top1: Option<f64>,
    ) -> Row {
        let predictions: Vec<PairPrediction> =
            pairs.iter().zip(predicted).map(|(p, &q)| PairPrediction { truth: p.2, predicted: q }).collect();
        Row {
            name: name.into(),
            kind: "box".into(),
            metrics: Metrics::of(&predictions).unwrap(),
            top1,
            relations: Some(relation_confusion(&predictions)),
            predictions: Some(predictions),
        }
    }

    #[test]
    fn a_seed_row_averages_each_number_of_its_runs() {
        let pairs = [(0, 1, [0.2f32, 0.8]), (1, 2, [0.3, 0.3])];
        let row = |name: &str, predicted: [[f32; 2]; 2]| box_row(name, &pairs, &predicted, None);
        let (a, b) = (row("a", [[0.2, 0.8], [0.3, 0.3]]), row("b", [[0.2, 0.8], [0.9, 0.9]]));
        let scale = |m: f64| ScaleRow {
            name: String::new(),
            pairs: 2,
            median_abs_log2: m,
            within_quarter_octave: 1.0,
        };
        let (sa, sb) = (scale(0.1), scale(0.3));
        let seeds = seed_row("box", &[(&a, Some(&sa), Some(10)), (&b, Some(&sb), None)]);
        assert_eq!(seeds.models, ["a", "b"]);
        assert_eq!(seeds.steps, [Some(10), None]);
        let mean = |s: Option<Spread>| s.unwrap().mean;
        assert!((mean(seeds.l1) - (a.metrics.l1 + b.metrics.l1) / 2.0).abs() < 1e-12);
        assert!((mean(seeds.acc_01) - (a.metrics.acc_01 + b.metrics.acc_01) / 2.0).abs() < 1e-12);
        assert!(
            (mean(seeds.scale) - 0.2).abs() < 1e-12
                && (seeds.scale.unwrap().sd - 0.02f64.sqrt()).abs() < 1e-12
        );
        // Run a reads both relations right, run b the second one wrong: 100% and 50%.
        assert!((mean(seeds.relations) - 0.75).abs() < 1e-12);
        assert!(seeds.top1.is_none(), "no run ranked");

        // Rows grouped by name in the order the names first appear; unnamed rows in none.
        let c = row("c", [[0.2, 0.8], [0.3, 0.3]]);
        let rows = [a, c, b];
        let groups = seed_rows(&[Some("box"), None, Some("box")], &rows, None, &[Some(10), None, None]);
        assert_eq!(groups.len(), 1);
        assert_eq!(groups[0].models, ["a", "b"]);
        assert_eq!(groups[0].steps, [Some(10), None]);
        assert_eq!(groups[0].l1, seeds.l1);
    }

    #[test]
    fn pooled_single_runs_give_the_row_of_the_runs_evaluated_together() {
        let pairs = [(0, 1, [0.2f32, 0.8]), (1, 2, [0.3, 0.3]), (0, 2, [0.6, 0.1])];
        let row =
            |name: &str, predicted: [[f32; 2]; 3], top1: f64| box_row(name, &pairs, &predicted, Some(top1));
        let runs = [
            row("s0", [[0.2, 0.8], [0.3, 0.3], [0.6, 0.1]], 1.0),
            row("s1", [[0.25, 0.7], [0.9, 0.9], [0.5, 0.2]], 0.8),
            row("s2", [[0.5, 0.5], [0.3, 0.35], [0.0, 0.1]], 0.7),
        ];
        let scale = |m: f64| ScaleRow {
            name: String::new(),
            pairs: 3,
            median_abs_log2: m,
            within_quarter_octave: 0.5,
        };
        let scales = [scale(0.1), scale(0.25), scale(0.05)];
        let steps = [Some(3000), Some(2999), None];
        let together: Vec<_> = (0..3).map(|i| (&runs[i], Some(&scales[i]), steps[i])).collect();
        let together = seed_row("box", &together);
        // Each run alone, written and read back as `eval --json` writes its rows over seeds.
        let records: Vec<(PathBuf, EvaluationRecord)> = (0..3)
            .map(|i| {
                let alone = seed_row("box", &[(&runs[i], Some(&scales[i]), steps[i])]);
                let json = serde_json::json!({"pairs": 3, "seed": 0, "gt_hash": "ab", "seeds": [alone]});
                (PathBuf::from(format!("s{i}.json")), serde_json::from_value(json).unwrap())
            })
            .collect();
        let pooled = pool_seed_rows(&records).unwrap();
        assert_eq!(pooled.seeds, std::slice::from_ref(&together));
        assert_eq!((pooled.pairs, pooled.seed, pooled.gt_hash.as_deref()), (3, 0, Some("ab")));
        assert!(together.zoom_in_recall.is_some() && together.scale.unwrap().runs == 3);

        // Refused: other pairs, other ground truth, a row of several runs, no rows over seeds.
        let refused = |change: &dyn Fn(&mut EvaluationRecord)| {
            let mut changed = records.clone();
            change(&mut changed[2].1);
            pool_seed_rows(&changed).unwrap_err().to_string()
        };
        assert!(refused(&|r| r.pairs = 4).contains("s2.json: pairs 4, seed 0, but s0.json has pairs 3"));
        assert!(refused(&|r| r.seed = 1).contains("the same pairs"));
        assert!(refused(&|r| r.gt_hash = Some("cd".into()))
            .contains("s2.json: ground truth cd (gt_hash), but s0.json"));
        assert!(refused(&|r| r.seeds = vec![together.clone()]).contains("box holds 3 runs"));
        assert!(refused(&|r| r.seeds.clear()).contains("NAME=CHECKPOINT"));
        // A record of an older binary (no gt_hash) pools with the others.
        let mut older = records.clone();
        older[0].1.gt_hash = None;
        let pooled = pool_seed_rows(&older).unwrap();
        assert_eq!(pooled.seeds, [together]);
        assert_eq!(pooled.gt_hash.as_deref(), Some("ab"), "the first record that has a hash names the truth");
    }

    #[test]
    fn the_predictions_file_has_a_line_per_trained_model_and_pair() {
        let pairs = [(0, 1, [0.2f32, 0.9])];
        let predictions = vec![PairPrediction { truth: pairs[0].2, predicted: [0.25, 0.85] }];
        let trained = Row {
            name: "runs/box".into(),
            kind: "box".into(),
            metrics: Metrics::of(&predictions).unwrap(),
            top1: None,
            relations: None,
            predictions: Some(predictions),
        };
        let floor = Row {
            name: "constant".into(),
            kind: "floor".into(),
            metrics: trained.metrics,
            top1: None,
            relations: None,
            predictions: None,
        };
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("predictions.csv");
        let names = ["a".to_owned(), "b".to_owned()];
        write_predictions(&path, &names, &pairs, &[floor, trained], Some(&[Some(2.0)])).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 2, "{text}");
        assert!(lines[0].starts_with("model,a,b,nso_ab,nso_ba,predicted_ab"));
        assert!(lines[1].starts_with("runs/box,a,b,0.2,0.9,0.25,0.85,zoom-in,zoom-in,"), "{}", lines[1]);
        assert!(lines[1].ends_with(",2.000000,1.843909"), "{}", lines[1]);
    }

    #[test]
    fn scale_of_is_undefined_without_overlap_both_ways() {
        assert!((scale_of([0.2, 0.8]).unwrap() - 2.0).abs() < 1e-9);
        assert_eq!(scale_of([0.0, 0.4]), None);
    }
}
