//! `boxoverlap bench overlap`: NSO per pair by each neighbour search, the SciPy baseline, and
//! the other overlap measures, on the same pairs.

use anyhow::{Context, Result};
use geometry::SurfaceCloud;
use scenes::bench::PreparedPairs;

use super::OverlapArgs;
use crate::data::open_scene_with;
use crate::ui;

/// The SciPy reference of the full-resolution rows, run by the virtualenv's Python.
const SCIPY_OVERLAP: &str = include_str!("../../../benchmarks/bench_overlap.py");

/// SciPy's timing of the same pairs: mean ms per pair and, per pair, its hits both ways.
struct SciPyRun {
    ms: f64,
    hits: Vec<[u64; 2]>,
}

fn scipy_baseline(
    pairs: &[(SurfaceCloud, SurfaceCloud)],
    radius: f32,
    workers: usize,
    python: Option<&std::path::Path>,
) -> Result<SciPyRun> {
    let python = match python {
        Some(p) => p.to_owned(),
        None => crate::data::project_venv_python()?,
    };
    let dir = tempfile::tempdir().context("temporary folder")?;
    let write = |name: String, values: &[geometry::Point3]| {
        let bytes: Vec<u8> = values.iter().flatten().flat_map(|v| v.to_le_bytes()).collect();
        std::fs::write(dir.path().join(name), bytes)
    };
    for (k, (a, b)) in pairs.iter().enumerate() {
        for (side, cloud) in [("a", a), ("b", b)] {
            write(format!("{k}-{side}-points.f32"), &cloud.points)?;
            write(format!("{k}-{side}-normals.f32"), &cloud.normals)?;
        }
    }
    let script = dir.path().join("bench_overlap.py");
    std::fs::write(&script, SCIPY_OVERLAP)?;
    let out = std::process::Command::new(&python)
        .arg(&script)
        .arg(dir.path())
        .args([pairs.len().to_string(), radius.to_string(), workers.to_string()])
        .output()
        .with_context(|| format!("running {}", python.display()))?;
    let text = String::from_utf8_lossy(&out.stdout);
    let rows: Vec<(f64, [u64; 2])> = text
        .lines()
        .filter_map(|l| {
            let f: Vec<&str> = l.strip_prefix("pair ")?.split_whitespace().collect();
            Some((f.get(1)?.parse().ok()?, [f.get(2)?.parse().ok()?, f.get(3)?.parse().ok()?]))
        })
        .collect();
    if !out.status.success() || rows.len() != pairs.len() {
        let err = String::from_utf8_lossy(&out.stderr);
        anyhow::bail!("{} failed: {}", python.display(), err.lines().last().unwrap_or("no output"));
    }
    Ok(SciPyRun {
        ms: rows.iter().map(|r| r.0).sum::<f64>() / rows.len() as f64,
        hits: rows.into_iter().map(|r| r.1).collect(),
    })
}

pub(super) fn overlap(args: &OverlapArgs) -> Result<()> {
    let path = match &args.scene {
        Some(p) => p.clone(),
        None => crate::data::redkitchen()?,
    };
    let scene = open_scene_with(&path, &args.scene_options)?;
    let prepared = PreparedPairs::read(&scene, args.pairs, args.brute_pairs, args.points)?;
    let radius = prepared.radius;
    println!(
        "{} pairs of {} ({}×{}), {} threads, radius {} m, cos01",
        prepared.pairs.len(),
        path.display(),
        scene.frames[0].camera.width,
        scene.frames[0].camera.height,
        rayon::current_num_threads(),
        radius
    );
    let bar = ui::progress(prepared.pairs.len() as u64, "full clouds");
    let full = prepared.full(&|| bar.inc(1))?;
    bar.finish_and_clear();
    let t = prepared.measure(&full)?;
    let scipy = scipy_baseline(&full.clouds, radius, rayon::current_num_threads(), args.python.as_deref());

    let mut table = ui::table(["method", "points / image", "ms per pair", "speed-up (same run)"]);
    let mut row = |name: &str, pts: String, ms: f64, baseline: Option<(&str, f64)>| {
        let ratio = baseline.map_or("baseline".to_owned(), |(what, b)| format!("{:.1}× vs {what}", b / ms));
        table.add_row([name.to_owned(), pts, format!("{ms:.2}"), ratio]);
    };
    let p = args.points.to_string();
    let full_pts = format!("{:.0}", t.mean_points);
    row("distance matrix (released generator's method)", p.clone(), t.brute, None);
    row("k-d tree (built once per frame)", p.clone(), t.tree, Some(("distance matrix", t.brute)));
    row("voxel grid (built once per frame)", p.clone(), t.grid, Some(("distance matrix", t.brute)));
    let full_baseline = match &scipy {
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
    println!("{table}");
    println!(
        "SfM covisibility (--measure sfm) of a synthetic 1,000-image model, {} observations: {:.0} ms \
         for all 1,000,000 ordered pairs",
        t.sfm_observations, t.sfm
    );
    println!(
        "index build per frame at {} points: k-d tree {:.2} ms, voxel grid {:.2} ms; full cloud with normals \
         (support {}) {:.0} ms per frame, with the 3×3 fit {:.0} ms",
        args.points,
        t.tree_build / 2.0,
        t.grid_build / 2.0,
        prepared.support,
        t.cloud,
        t.cloud_3x3
    );
    println!(
        "full resolution, per frame: k-d tree build {:.1} ms (two threads above 100k points), pixel index build {:.1} ms; \
         per pair, both directions' queries: k-d tree {:.1} ms, pixel index {:.1} ms",
        t.full_tree_build / 2.0,
        t.full_pixel_build / 2.0,
        t.full_tree_query,
        t.full_pixel_query
    );
    println!(
        "results agree with brute force: k-d tree {}, voxel grid {}; full resolution, pixel index vs k-d tree {}, vs grid {}; \
         sampled against every pixel, pixel index vs k-d tree {}",
        t.agree_tree_brute, t.agree_grid_brute, t.agree_pixel_tree, t.agree_pixel_grid, t.agree_sampled_pixel_tree,
    );
    match &scipy {
        Ok(sci) => {
            let differ: u64 =
                t.full_hits.iter().zip(&sci.hits).map(|(o, s)| o[0].abs_diff(s[0]) + o[1].abs_diff(s[1])).sum();
            println!(
                "SciPy (float64) vs ours (float32): {differ} of {:.0} points differ in having a neighbour (ties at the radius)",
                2.0 * t.mean_points * full.clouds.len() as f64
            );
        }
        Err(why) => println!(
            "SciPy baseline skipped ({why:#}); issue 2 quoted SciPy's cKDTree at 380 ms per full-resolution pair on this machine"
        ),
    }
    Ok(())
}
