//! A ground truth's histogram and summary, how its run went, a synthetic sequence's frames.

use std::path::Path;

/// The histogram of a ground truth's directed NSO, its summary line and its run's.
pub fn summary(s: &scenes::ground_truth::Summary, out: &Path) -> String {
    let mut table = crate::table(["NSO range", "directed pairs", "share"]);
    for (i, count) in s.histogram.iter().enumerate() {
        let share = *count as f64 / s.directed.max(1) as f64;
        table.add_row([
            format!("{:.1}–{:.1}", i as f64 / 10.0, (i + 1) as f64 / 10.0),
            count.to_string(),
            format!("{:.1}%", 100.0 * share),
        ]);
    }
    format!(
        "{table}\n{} frames, {} pairs ({} directed); mean NSO {:.3} (sampling error ≤ {:.4} mean, {:.4} max), {:.1}% zero, \
         mean |NSO(a→b) − NSO(b→a)| {:.3}\n{}",
        s.frames,
        s.pairs,
        s.directed,
        s.mean_nso,
        s.sampling_error.mean,
        s.sampling_error.max,
        100.0 * s.share_zero,
        s.mean_asymmetry,
        run(&s.run, out)
    )
}

/// What a whole run wrote beside its pairs: the crop grids (of `grid`) and the geometric
/// scales, where it wrote them.
pub fn written_beside(
    whole: &scenes::ground_truth::WholeRun,
    grid: Option<geometry::CellGrid>,
) -> Vec<String> {
    let mut lines = Vec::new();
    if let (Some(grid), Some((path, pairs, seconds))) = (grid, &whole.crops) {
        lines.push(format!(
            "crop grids ({}×{} cells) of {pairs} directed pairs in {seconds:.0} s: {}",
            grid.rows,
            grid.cols,
            path.display()
        ));
    }
    if let Some((path, pairs, seconds)) = &whole.scales {
        lines.push(format!(
            "geometric scales of {pairs} pairs (NSO ≥ {} both ways) in {seconds:.0} s: {}",
            scenes::ground_truth::SCALE_MIN_OVERLAP,
            path.display()
        ));
    }
    lines
}

/// What a tracks-only run (a sparse model alone) wrote.
pub fn tracks(s: &scenes::ground_truth::TracksSummary, out: &Path) -> String {
    let files: Vec<String> = s.measures.iter().map(|m| format!("{}.npy", m.column())).collect();
    format!(
        "{} frames, {} pairs share a 3D point; mean SfM overlap {:.3} (undefined entries: {}), in {:.2} s\n\
         wrote {}, {} and {} in {}",
        s.frames,
        s.pairs_shared,
        s.mean_sfm,
        s.sfm_conventions,
        s.seconds,
        files.join(", "),
        scenes::ground_truth::TRACKS_PAIRS_FILE,
        scenes::ground_truth::SUMMARY_FILE,
        out.display()
    )
}

/// How a ground-truth run went: times, pairs resumed, pruned and searched, memory.
pub fn run(r: &scenes::ground_truth::RunReport, out: &Path) -> String {
    let sum = |f: fn(&scenes::ground_truth::JobStats) -> u64| r.shards.iter().map(f).sum::<u64>();
    let searched = sum(|s| s.searched_pairs);
    format!(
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
    )
}

/// How many frames of each kind a synthetic sequence has.
pub fn frame_kinds<'a>(cameras: impl IntoIterator<Item = &'a scenes::synth::SynthCamera>) -> String {
    let cameras: Vec<&scenes::synth::SynthCamera> = cameras.into_iter().collect();
    let mut table = crate::table(["kind", "frames"]);
    for label in scenes::synth::FrameKind::LABELS {
        let n = cameras.iter().filter(|c| c.kind.label() == label).count();
        table.add_row([label.to_owned(), n.to_string()]);
    }
    table.to_string()
}

/// The mean overlap of each kind of derived view of a synthetic sequence with its parent,
/// both ways, from the ground-truth `matrix` of its frames.
pub fn derived_views(
    cameras: &[scenes::synth::SynthCamera],
    matrix: &scenes::pairs::OverlapMatrix,
) -> String {
    let mut table = crate::table(["derived view", "count", "NSO(parent→view)", "NSO(view→parent)"]);
    for label in &scenes::synth::FrameKind::LABELS[1..] {
        let pairs: Vec<(f32, f32)> = cameras
            .iter()
            .filter(|c| c.kind.label() == *label)
            .filter_map(|c| c.kind.parent().map(|p| (matrix.get(p, c.index), matrix.get(c.index, p))))
            .collect();
        if pairs.is_empty() {
            continue;
        }
        let mean = |f: fn(&(f32, f32)) -> f32| pairs.iter().map(f).sum::<f32>() / pairs.len() as f32;
        table.add_row([
            label.replace('_', "-"),
            pairs.len().to_string(),
            format!("{:.3}", mean(|p| p.0)),
            format!("{:.3}", mean(|p| p.1)),
        ]);
    }
    table.to_string()
}

/// The pictures of a ground truth in `out`: the matrix `nso.png/.svg` (where the outputs are
/// dense) and the histogram `nso_hist.png/.svg`.
pub fn pictures(
    out: &Path,
    matrix: Option<&scenes::pairs::OverlapMatrix>,
    summary: &scenes::ground_truth::Summary,
) -> plot::Result<()> {
    if let Some(matrix) = matrix {
        plot::matrix(&out.join("nso"), matrix)?;
    }
    plot::histogram(&out.join("nso_hist"), "directed NSO", "directed pairs", &summary.histogram)
}
