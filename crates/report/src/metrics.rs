//! Table 1, the relation confusion, the rows over seeds and the relative-scale table.

use boxes::{Relation, RelationConfusion, RelationThresholds, CLEAR_MARGIN};
use model::table::{PooledSeedRows, Row, ScaleRow, SeedRow, Spread};

/// Table 1: L1, RMSE, Acc<0.1 and top-1 of each predictor ([`model::table::table_rows`]).
pub fn rows(rows: &[Row]) -> String {
    let mut table = crate::table(["predictor", "kind", "pairs", "L1", "RMSE", "Acc<0.1", "top-1"]);
    for r in rows {
        table.add_row(vec![
            r.name.clone(),
            r.kind.clone(),
            r.metrics.pairs.to_string(),
            format!("{:.3}", r.metrics.l1),
            format!("{:.3}", r.metrics.rmse),
            format!("{:.1}%", 100.0 * r.metrics.acc_01),
            r.top1.map_or("—".into(), |t| format!("{:.1}%", 100.0 * t)),
        ]);
    }
    table.to_string()
}

/// A confusion matrix with recall per true relation and precision per predicted one.
pub fn confusion(name: &str, c: &RelationConfusion) -> String {
    let mut header = vec!["true \\ predicted".to_owned()];
    header.extend(Relation::ALL.iter().map(|r| r.name().to_owned()));
    header.extend([
        "recall".into(),
        format!("margin ≥ {CLEAR_MARGIN}"),
        "their recall".into(),
        "mean error enc / conc".into(),
    ]);
    let columns = header.len();
    let mut table = crate::table(header);
    let share = |v: Option<f64>| v.map_or("–".into(), |v| format!("{:.0}%", 100.0 * v));
    let bias = |v: Option<[f64; 2]>| v.map_or("–".into(), |[e, c]| format!("{e:+.3} / {c:+.3}"));
    for r in Relation::ALL {
        let mut line = vec![r.name().to_owned()];
        line.extend(c.counts[r.index()].iter().map(usize::to_string));
        line.extend([
            share(c.recall(r)),
            share(c.clear_share(r)),
            share(c.clear_recall(r)),
            bias(c.mean_error(r)),
        ]);
        table.add_row(line);
    }
    let mut line = vec!["precision".to_owned()];
    line.extend(Relation::ALL.iter().map(|&r| share(c.precision(r))));
    line.resize(columns, String::new());
    table.add_row(line);
    format!(
        "relations of {name} (thresholds high {}, floor {}): {:.1}% of {} pairs agree with the true relation\n{table}\n\
         margin ≥ {CLEAR_MARGIN}: the share of the true pairs whose relation survives an error of {CLEAR_MARGIN} in \
         each direction, and the recall over them (near a threshold, recall measures small errors); mean \
         error: predicted − true enclosure O(a→b) and concentration O(b→a) over the true pairs, which way \
         the predictions pull them",
        RelationThresholds::default().high,
        RelationThresholds::default().floor,
        100.0 * c.agreement(),
        c.total()
    )
}

/// The rows over seeds: mean ± standard deviation.
pub fn seed_rows(rows: &[SeedRow]) -> String {
    let mut table = crate::table([
        "predictor",
        "runs",
        "steps",
        "L1",
        "RMSE",
        "Acc<0.1",
        "relations",
        "zoom-in recall",
        "zoom-out recall",
        "clear zoom-in recall",
        "clear zoom-out recall",
        "zoom-in precision",
        "zoom-out precision",
        "scale",
    ]);
    let number = |s: Option<Spread>| s.map_or("–".into(), |s| format!("{:.3} ± {:.3}", s.mean, s.sd));
    let share = |s: Option<Spread>| {
        s.map_or("–".into(), |s| format!("{:.1} ± {:.1}%", 100.0 * s.mean, 100.0 * s.sd))
    };
    for r in rows {
        let steps: Vec<String> = r.steps.iter().map(|s| s.map_or("?".into(), |s| s.to_string())).collect();
        table.add_row(vec![
            r.name.clone(),
            r.models.len().to_string(),
            steps.join(", "),
            number(r.l1),
            number(r.rmse),
            share(r.acc_01),
            share(r.relations),
            share(r.zoom_in_recall),
            share(r.zoom_out_recall),
            share(r.clear_zoom_in_recall),
            share(r.clear_zoom_out_recall),
            share(r.zoom_in_precision),
            share(r.zoom_out_precision),
            number(r.scale),
        ]);
    }
    format!(
        "over the runs of each NAME (mean ± sample standard deviation):\n{table}\n\
         clear: the recall over the true zooms whose relation survives an error of {CLEAR_MARGIN} in each direction"
    )
}

/// The relative-scale table.
pub fn scale_rows(what: &str, rows: &[ScaleRow]) -> String {
    let mut table = crate::table(["predictor", "pairs", "median |log2 error|", "within 2^±0.25"]);
    for r in rows {
        table.add_row(vec![
            r.name.clone(),
            r.pairs.to_string(),
            format!("{:.3}", r.median_abs_log2),
            format!("{:.1}%", 100.0 * r.within_quarter_octave),
        ]);
    }
    format!("relative scale against {what}:\n{table}")
}

/// What an evaluation scored against: the ground truth's folder and content hash
/// ([`model::OverlapTargets::hash_hex`], as a trained model's `data_hash` records it), the
/// pairs asked for and the seed that drew them.
#[derive(Debug, Clone, Copy)]
pub struct EvaluatedOn<'a> {
    pub gt: &'a std::path::Path,
    pub gt_hash: &'a str,
    pub pairs: usize,
    pub seed: u64,
}

/// `eval --json`: what it scored against ([`EvaluatedOn`]), the
/// rows, the scale rows, and the rows over seeds where there are any.
pub fn evaluation_json(
    on: EvaluatedOn<'_>,
    rows: &[Row],
    scales: Option<&[ScaleRow]>,
    seeds: &[SeedRow],
) -> serde_json::Result<serde_json::Value> {
    let mut json = serde_json::json!({
        "gt": on.gt,
        "gt_hash": on.gt_hash,
        "pairs": on.pairs,
        "seed": on.seed,
        "rows": rows,
        "scale": scales,
    });
    if !seeds.is_empty() {
        json["seeds"] = serde_json::to_value(seeds)?;
    }
    Ok(json)
}

/// `eval --pool --json`: the records pooled (their paths, as given) and what they share
/// ([`PooledSeedRows`]: pairs, seed, `gt_hash`, the rows over seeds).
pub fn pooled_json(
    records: &[std::path::PathBuf],
    pooled: &PooledSeedRows,
) -> serde_json::Result<serde_json::Value> {
    let mut json = serde_json::to_value(pooled)?;
    json["pooled"] = serde_json::to_value(records)?;
    Ok(json)
}
