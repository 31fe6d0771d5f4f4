//! The tables of `bench overlap` and `bench train`: each row's time with its speed-up against
//! a baseline measured in the same run.

use scenes::bench::{OverlapTimes, SciPyRun};

/// `bench overlap`'s table and notes: `t` as [`scenes::bench::PreparedPairs::measure`] timed
/// it on `pairs` pairs of `points` sampled points (normals of `support`), beside SciPy's run
/// (or why it was skipped).
pub fn overlap(
    t: &OverlapTimes,
    scipy: &Result<SciPyRun, String>,
    points: usize,
    support: geometry::NormalSupport,
    pairs: usize,
) -> String {
    let mut table = crate::table(["method", "points / image", "ms per pair", "speed-up (same run)"]);
    let mut row = |name: &str, pts: String, ms: f64, baseline: Option<(&str, f64)>| {
        let ratio = baseline.map_or("baseline".to_owned(), |(what, b)| format!("{:.1}× vs {what}", b / ms));
        table.add_row([name.to_owned(), pts, format!("{ms:.2}"), ratio]);
    };
    let p = points.to_string();
    let full_pts = format!("{:.0}", t.mean_points);
    row("distance matrix (released generator's method)", p.clone(), t.brute, None);
    row("k-d tree (built once per frame)", p.clone(), t.tree, Some(("distance matrix", t.brute)));
    row("voxel grid (built once per frame)", p.clone(), t.grid, Some(("distance matrix", t.brute)));
    let full_baseline = match scipy {
        Ok(sci) => {
            row("SciPy cKDTree, both built per pair", full_pts.clone(), sci.ms, None);
            ("SciPy", sci.ms)
        }
        Err(_) => ("voxel grid", t.full_grid),
    };
    row(
        "voxel grid, both built per pair",
        full_pts.clone(),
        t.full_grid,
        scipy.as_ref().ok().map(|_| full_baseline),
    );
    row("k-d tree, both built per pair", full_pts.clone(), t.full_tree, Some(full_baseline));
    row("pixel index, both built per pair", full_pts.clone(), t.full_pixel, Some(full_baseline));
    let to_full = format!("{p} → {full_pts}");
    row("k-d tree over every pixel (built once per frame)", to_full.clone(), t.sampled_tree, None);
    row(
        "pixel index over every pixel (built once per frame)",
        to_full,
        t.sampled_pixel,
        Some(("k-d tree", t.sampled_tree)),
    );
    // What full-resolution NSO costs from the same depth maps: both clouds with normals, both
    // pixel indexes, both directions.
    let nso_pair_ms = 2.0 * t.cloud + t.full_pixel;
    row("NSO from depth maps (clouds, normals, pixel index)", full_pts.clone(), nso_pair_ms, None);
    let nso_full = Some(("NSO from depth maps", nso_pair_ms));
    row("reprojection covisibility, every pixel", full_pts.clone(), t.reprojection, nso_full);
    row("SuperGlue's score, every 10th pixel", full_pts.clone(), t.superglue, nso_full);
    row("MapAnything's, resized to 224 (resize included)", full_pts.clone(), t.mapanything_224, nso_full);
    let mut text = table.to_string();
    text += &format!(
        "\nSfM covisibility (--measure sfm) of a synthetic 1,000-image model, {} observations: {:.0} ms \
         for all 1,000,000 ordered pairs",
        t.sfm_observations, t.sfm
    );
    text += &format!(
        "\nindex build per frame at {} points: k-d tree {:.2} ms, voxel grid {:.2} ms; full cloud with normals \
         (support {}) {:.0} ms per frame, with the 3×3 fit {:.0} ms",
        points,
        t.tree_build / 2.0,
        t.grid_build / 2.0,
        support,
        t.cloud,
        t.cloud_3x3
    );
    text += &format!(
        "\nfull resolution, per frame: k-d tree build {:.1} ms (two threads above 100k points), pixel index build {:.1} ms; \
         per pair, both directions' queries: k-d tree {:.1} ms, pixel index {:.1} ms",
        t.full_tree_build / 2.0,
        t.full_pixel_build / 2.0,
        t.full_tree_query,
        t.full_pixel_query
    );
    text += &format!(
        "\nresults agree with brute force: k-d tree {}, voxel grid {}; full resolution, pixel index vs k-d tree {}, vs grid {}; \
         sampled against every pixel, pixel index vs k-d tree {}",
        t.agree_tree_brute, t.agree_grid_brute, t.agree_pixel_tree, t.agree_pixel_grid, t.agree_sampled_pixel_tree,
    );
    match scipy {
        Ok(sci) => {
            let differ: u64 =
                t.full_hits.iter().zip(&sci.hits).map(|(o, s)| o[0].abs_diff(s[0]) + o[1].abs_diff(s[1])).sum();
            text += &format!(
                "\nSciPy (float64) vs ours (float32): {differ} of {:.0} points differ in having a neighbour (ties at the radius)",
                2.0 * t.mean_points * pairs as f64
            );
        }
        Err(why) => text += &format!(
            "\nSciPy baseline skipped ({why}); issue 2 quoted SciPy's cKDTree at 380 ms per full-resolution pair on this machine"
        ),
    }
    text
}

/// `bench train`'s tables: images/s of PyTorch and of the Rust trainer (the median of the
/// rounds, each round's (images/s, [forward, loss, backward, optimizer] ms per step)), then
/// where the difference is, phase by phase.
pub fn train(
    backbone: &str,
    input: [i64; 2],
    batch: usize,
    threads: i32,
    rust: &[(f64, [f64; 4])],
    torch: &[(f64, [f64; 4])],
) -> String {
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (r, t) = (median(rust.iter().map(|x| x.0).collect()), median(torch.iter().map(|x| x.0).collect()));
    let mut table = crate::table(["trainer", "backbone", "input", "batch", "threads", "images/s", "ratio"]);
    let input = format!("{}×{}", input[0], input[1]);
    table.add_row(vec![
        "PyTorch 2.15 (baseline)".into(),
        backbone.to_owned(),
        input.clone(),
        batch.to_string(),
        threads.to_string(),
        format!("{t:.1}"),
        "1.00".into(),
    ]);
    table.add_row(vec![
        "boxoverlap (tch)".into(),
        backbone.to_owned(),
        input,
        batch.to_string(),
        threads.to_string(),
        format!("{r:.1}"),
        format!("{:.2}", r / t),
    ]);
    // Where the difference is: the same phases timed on both sides (medians over rounds).
    let mut phases =
        crate::table(["phase (ms per step, median)", "PyTorch", "boxoverlap", "boxoverlap − PyTorch"]);
    let names = ["forward", "loss", "backward", "optimizer (zero_grad + Adam)"];
    let (mut rust_total, mut torch_total) = (0.0, 0.0);
    for (k, name) in names.iter().enumerate() {
        let rust_ms = median(rust.iter().map(|x| x.1[k]).collect());
        let torch_ms = median(torch.iter().map(|x| x.1[k]).collect());
        rust_total += rust_ms;
        torch_total += torch_ms;
        phases.add_row(vec![
            (*name).into(),
            format!("{torch_ms:.1}"),
            format!("{rust_ms:.1}"),
            format!("{:+.1}", rust_ms - torch_ms),
        ]);
    }
    phases.add_row(vec![
        "sum".into(),
        format!("{torch_total:.1}"),
        format!("{rust_total:.1}"),
        format!("{:+.1}", rust_total - torch_total),
    ]);
    format!("{table}\n{phases}")
}
