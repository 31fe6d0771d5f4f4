//! The tables that more than one command prints: Table 1, the relation confusion and the
//! relative-scale rows ([`model::table`]), a query's hits, a ground truth's summary.

use boxes::{Relation, RelationConfusion, RelationThresholds, CLEAR_MARGIN};
use model::table::{Row, ScaleRow, SeedRow, Spread};

use crate::ui;

/// The table of [`table_rows`].
pub fn print_rows(rows: &[Row]) {
    let mut table = ui::table(["predictor", "kind", "pairs", "L1", "RMSE", "Acc<0.1", "top-1"]);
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
    println!("{table}");
}

/// A confusion matrix with recall per true relation and precision per predicted one.
pub fn print_confusion(name: &str, c: &RelationConfusion) {
    let mut header = vec!["true \\ predicted".to_owned()];
    header.extend(Relation::ALL.iter().map(|r| r.name().to_owned()));
    header.extend([
        "recall".into(),
        format!("margin ≥ {CLEAR_MARGIN}"),
        "their recall".into(),
        "mean error enc / conc".into(),
    ]);
    let columns = header.len();
    let mut table = ui::table(header);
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
    println!(
        "relations of {name} (thresholds high {}, floor {}): {:.1}% of {} pairs agree with the true relation\n{table}\n\
         margin ≥ {CLEAR_MARGIN}: the share of the true pairs whose relation survives an error of {CLEAR_MARGIN} in \
         each direction, and the recall over them (near a threshold, recall measures small errors); mean \
         error: predicted − true enclosure O(a→b) and concentration O(b→a) over the true pairs, which way \
         the predictions pull them",
        RelationThresholds::default().high,
        RelationThresholds::default().floor,
        100.0 * c.agreement(),
        c.total()
    );
}

/// The rows over seeds: mean ± standard deviation.
pub fn print_seed_rows(rows: &[SeedRow]) {
    let mut table = ui::table([
        "predictor",
        "runs",
        "steps",
        "L1",
        "RMSE",
        "Acc<0.1",
        "relations",
        "zoom-in recall",
        "zoom-out recall",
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
            share(r.zoom_in_precision),
            share(r.zoom_out_precision),
            number(r.scale),
        ]);
    }
    println!("over the runs of each NAME (mean ± sample standard deviation):\n{table}");
}

/// The relative-scale table.
pub fn print_scale_rows(what: &str, rows: &[ScaleRow]) {
    let mut table = ui::table(["predictor", "pairs", "median |log2 error|", "within 2^±0.25"]);
    for r in rows {
        table.add_row(vec![
            r.name.clone(),
            r.pairs.to_string(),
            format!("{:.3}", r.median_abs_log2),
            format!("{:.1}%", 100.0 * r.within_quarter_octave),
        ]);
    }
    println!("relative scale against {what}:\n{table}");
}

/// The table of a query's hits (rank, image, enclosure, concentration, relation, the scale
/// factors), printed; returns its rows for `query --json`.
pub fn print_hits(gallery: &boxes::Gallery, hits: &[boxes::Hit]) -> Vec<serde_json::Value> {
    let thresholds = RelationThresholds::default();
    let mut table =
        ui::table(["rank", "image", "enclosure", "concentration", "relation", "scale q", "scale r"]);
    let mut rows = Vec::new();
    for (rank, h) in hits.iter().enumerate() {
        let name = &gallery.names()[h.index];
        let relation = thresholds.classify(h.enclosure, h.concentration);
        // Pixel counts are not in the gallery: the scale assumes images of equal size.
        let scale = boxes::relative_scale(
            f64::from(h.enclosure),
            f64::from(h.concentration),
            1,
            1,
            boxes::ScalePolicy::DownsampleOnly,
        )
        .ok();
        table.add_row(vec![
            (rank + 1).to_string(),
            name.clone(),
            format!("{:.3}", h.enclosure),
            format!("{:.3}", h.concentration),
            relation.name().to_owned(),
            scale.map_or("–".into(), |s| format!("{:.2}", s.factor_x)),
            scale.map_or("–".into(), |s| format!("{:.2}", s.factor_y)),
        ]);
        rows.push(serde_json::json!({
        "rank": rank + 1, "image": name, "enclosure": h.enclosure, "concentration": h.concentration,
        "relation": relation.name(), "scale_query": scale.map(|s| s.factor_x), "scale_result": scale.map(|s| s.factor_y),
    }));
    }
    println!("{table}");
    println!("scale q / r: factors to resize the query / the result by so the shared surface has the same size in both (downsample only; images assumed the same size)");
    rows
}

/// The histogram of a ground truth's directed NSO, its summary line and its run's.
pub fn print_ground_truth(s: &scenes::ground_truth::Summary, out: &std::path::Path) {
    let mut table = ui::table(["NSO range", "directed pairs", "share"]);
    for (i, count) in s.histogram.iter().enumerate() {
        let share = *count as f64 / s.directed.max(1) as f64;
        table.add_row([
            format!("{:.1}–{:.1}", i as f64 / 10.0, (i + 1) as f64 / 10.0),
            count.to_string(),
            format!("{:.1}%", 100.0 * share),
        ]);
    }
    println!("{table}");
    println!(
        "{} frames, {} pairs ({} directed); mean NSO {:.3} (sampling error ≤ {:.4} mean, {:.4} max), {:.1}% zero, \
         mean |NSO(a→b) − NSO(b→a)| {:.3}",
        s.frames,
        s.pairs,
        s.directed,
        s.mean_nso,
        s.sampling_error.mean,
        s.sampling_error.max,
        100.0 * s.share_zero,
        s.mean_asymmetry
    );
    print_ground_truth_run(&s.run, out);
}

/// How a ground-truth run went: times, pairs resumed, pruned and searched, memory.
pub fn print_ground_truth_run(r: &scenes::ground_truth::RunReport, out: &std::path::Path) {
    let sum = |f: fn(&scenes::ground_truth::JobStats) -> u64| r.shards.iter().map(f).sum::<u64>();
    let searched = sum(|s| s.searched_pairs);
    println!(
        "surveys {:.1} s, pairs {:.1} s ({:.2} ms per searched directed pair on {} threads); {} resumed, {} pruned \
         ({:.1}%), {} searched; {} target builds, {} at once; peak RSS {} of a {} budget; outputs in {}",
        r.seconds_surveys,
        r.seconds_pairs,
        1e3 * r.seconds_pairs / searched.max(1) as f64,
        r.threads,
        sum(|s| s.resumed_pairs),
        sum(|s| s.pruned_pairs),
        100.0 * r.pruned_share,
        searched,
        sum(|s| s.target_builds),
        r.shards.iter().map(|s| s.concurrent_targets).max().unwrap_or(0),
        r.peak_rss_bytes.map_or("?".into(), scenes::ground_truth::human_bytes),
        scenes::ground_truth::human_bytes(r.memory_budget_bytes),
        out.display()
    );
}

/// How many frames of each kind a synthetic sequence has.
pub fn print_frame_kinds<'a>(cameras: impl IntoIterator<Item = &'a scenes::synth::SynthCamera>) {
    let cameras: Vec<&scenes::synth::SynthCamera> = cameras.into_iter().collect();
    let mut table = ui::table(["kind", "frames"]);
    for label in scenes::synth::FrameKind::LABELS {
        let n = cameras.iter().filter(|c| c.kind.label() == label).count();
        table.add_row([label.to_owned(), n.to_string()]);
    }
    println!("{table}");
}
