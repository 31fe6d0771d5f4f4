//! `boxoverlap bench overlap`: NSO per pair by each neighbour search, the SciPy baseline, and
//! the other overlap measures, on the same pairs.

use std::time::Instant;

use anyhow::{Context, Result};
use geometry::{
    directed_overlap, pair_overlap, BruteForce, CloudOptions, KdTree, NsoParams, PairOverlap, PixelIndex,
    PointSampling, SurfaceCloud, VoxelGrid,
};

use super::{time_per, OverlapArgs};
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
    let n = scene.frames.len();
    let step = (n / args.pairs.max(1)).max(1);
    let pair_idx: Vec<(usize, usize)> =
        (0..args.pairs).map(|k| ((k * step) % n, (k * step + 7) % n)).filter(|(a, b)| a != b).collect();
    let params = NsoParams::default();
    // The bench measures the metric default (the voxel grid's cell and SciPy's radius).
    let radius = geometry::Radius::METRIC_DEFAULT;
    let load = |i: usize| -> Result<_> {
        let f = &scene.frames[i];
        Ok((f.load_depth()?, f.camera))
    };
    let depths: Vec<_> = pair_idx.iter().map(|&(a, b)| Ok((load(a)?, load(b)?))).collect::<Result<_>>()?;
    // Normals as the overlap job estimates them by default.
    let support = geometry::NormalSupport::default();
    let build_with = |(depth, camera): &(geometry::DepthMap, geometry::Camera), sampling, normals| {
        SurfaceCloud::from_depth(depth, camera, &CloudOptions { sampling, normals: Some(normals) })
            .context("cloud")
    };
    let build =
        |frame: &(geometry::DepthMap, geometry::Camera), sampling| build_with(frame, sampling, support);
    let sampled: Vec<(SurfaceCloud, SurfaceCloud)> = depths
        .iter()
        .enumerate()
        .map(|(k, (a, b))| {
            let s = |seed| PointSampling::Random { count: args.points, seed };
            Ok((build(a, s(2 * k as u64))?, build(b, s(2 * k as u64 + 1))?))
        })
        .collect::<Result<_>>()?;
    let threads = rayon::current_num_threads();
    println!(
        "{} pairs of {} ({}×{}), {} threads, radius {} m, cos01",
        pair_idx.len(),
        path.display(),
        scene.frames[0].camera.width,
        scene.frames[0].camera.height,
        threads,
        radius
    );

    // 1. Sampled clouds, indexes built once per frame (as the overlap job does).
    let (build_tree_ms, trees) =
        time_per(&sampled, |(a, b)| (KdTree::build(&a.points), KdTree::build(&b.points)));
    let (tree_ms, tree_res) =
        time_per(&sampled.iter().zip(&trees).collect::<Vec<_>>(), |((a, b), (ta, tb))| {
            pair_overlap(a, ta, b, tb, &params)
        });
    let (grid_build_ms, grids) = time_per(&sampled, |(a, b)| {
        (VoxelGrid::build(&a.points, radius), VoxelGrid::build(&b.points, radius))
    });
    let (grid_ms, grid_res) =
        time_per(&sampled.iter().zip(&grids).collect::<Vec<_>>(), |((a, b), (ga, gb))| {
            pair_overlap(a, ga, b, gb, &params)
        });
    let brute_set = &sampled[..args.brute_pairs.min(sampled.len()).max(1)];
    // The released generator's method: every distance of the |x|×|y| matrix, nearest per row.
    let (brute_ms, brute_res) = time_per(brute_set, |(a, b)| {
        pair_overlap(a, &BruteForce { points: &a.points }, b, &BruteForce { points: &b.points }, &params)
    });
    let agree = |x: &[geometry::Result<PairOverlap>], y: &[geometry::Result<PairOverlap>]| {
        x.iter().zip(y).all(|(p, q)| match (p, q) {
            (Ok(p), Ok(q)) => p.forward.hits == q.forward.hits && p.backward.hits == q.backward.hits,
            _ => false,
        })
    };

    // 2. Every valid pixel: clouds (with normals) built per frame, then per pair both indexes
    //    built and both directions queried — what SciPy's cKDTree was timed on.
    let bar = ui::progress(depths.len() as u64, "full clouds");
    let (cloud_ms, full): (f64, Vec<(SurfaceCloud, SurfaceCloud)>) = {
        let start = Instant::now();
        let full = depths
            .iter()
            .map(|(a, b)| {
                bar.inc(1);
                Ok((build(a, PointSampling::All)?, build(b, PointSampling::All)?))
            })
            .collect::<Result<Vec<_>>>()?;
        (1e3 * start.elapsed().as_secs_f64() / (2 * depths.len()) as f64, full)
    };
    bar.finish_and_clear();
    let plain_ms = {
        let start = Instant::now();
        for (a, b) in &depths {
            for frame in [a, b] {
                build_with(frame, PointSampling::All, geometry::NormalSupport::Pixels3x3)?;
            }
        }
        1e3 * start.elapsed().as_secs_f64() / (2 * depths.len()) as f64
    };
    let cams: Vec<(geometry::Camera, geometry::Camera)> = depths.iter().map(|(a, b)| (a.1, b.1)).collect();
    let pixel_index =
        |cloud: &SurfaceCloud, camera| PixelIndex::build(cloud, camera).expect("a depth map's cloud");
    let with_cams: Vec<_> = full.iter().zip(&cams).collect();
    let (full_tree_ms, full_tree_res) = time_per(&full, |(a, b)| {
        let (ta, tb) = rayon::join(|| KdTree::build(&a.points), || KdTree::build(&b.points));
        pair_overlap(a, &ta, b, &tb, &params)
    });
    let (full_pixel_ms, full_pixel_res) = time_per(&with_cams, |((a, b), (ca, cb))| {
        let (ia, ib) = rayon::join(|| pixel_index(a, ca), || pixel_index(b, cb));
        pair_overlap(a, &ia, b, &ib, &params)
    });
    let (full_grid_ms, full_grid_res) = time_per(&full, |(a, b)| {
        let (ga, gb) =
            rayon::join(|| VoxelGrid::build(&a.points, radius), || VoxelGrid::build(&b.points, radius));
        pair_overlap(a, &ga, b, &gb, &params)
    });
    // Builds and queries on their own, and the `--target-points all` case: sampled points
    // of each frame searched among every pixel of the other.
    let (tree_build_ms, full_trees) =
        time_per(&full, |(a, b)| (KdTree::build(&a.points), KdTree::build(&b.points)));
    let (pixel_build_ms, full_pixels) =
        time_per(&with_cams, |((a, b), (ca, cb))| (pixel_index(a, ca), pixel_index(b, cb)));
    let (tree_query_ms, _) =
        time_per(&full.iter().zip(&full_trees).collect::<Vec<_>>(), |((a, b), (ta, tb))| {
            pair_overlap(a, ta, b, tb, &params)
        });
    let (pixel_query_ms, _) =
        time_per(&full.iter().zip(&full_pixels).collect::<Vec<_>>(), |((a, b), (ia, ib))| {
            pair_overlap(a, ia, b, ib, &params)
        });
    let (sampled_tree_ms, sampled_tree_res) = time_per(&(0..full.len()).collect::<Vec<_>>(), |&k| {
        let ((sa, sb), (fa, fb), (ta, tb)) = (&sampled[k], &full[k], &full_trees[k]);
        Ok::<_, geometry::GeometryError>((
            directed_overlap(sa, fb, tb, &params)?,
            directed_overlap(sb, fa, ta, &params)?,
        ))
    });
    let (sampled_pixel_ms, sampled_pixel_res) = time_per(&(0..full.len()).collect::<Vec<_>>(), |&k| {
        let ((sa, sb), (fa, fb), (ia, ib)) = (&sampled[k], &full[k], &full_pixels[k]);
        Ok::<_, geometry::GeometryError>((
            directed_overlap(sa, fb, ib, &params)?,
            directed_overlap(sb, fa, ia, &params)?,
        ))
    });
    // The measures on request (`overlap --measure`), both directions of each pair, from the
    // depth maps alone.
    let covisibility = |measure: scenes::Measure| {
        let options = measure.reprojection().expect("a reprojection measure");
        time_per(&depths, |((da, ca), (db, cb))| {
            let a = geometry::reprojection_covisibility(da, ca, db, cb, &options);
            let b = geometry::reprojection_covisibility(db, cb, da, ca, &options);
            a.and(b).is_ok()
        })
    };
    let (reprojection_ms, reprojection_ok) = covisibility(scenes::Measure::Reprojection);
    let (superglue_ms, superglue_ok) = covisibility(scenes::Measure::Superglue);
    anyhow::ensure!(reprojection_ok.iter().chain(&superglue_ok).all(|ok| *ok), "a covisibility failed");
    let scipy = scipy_baseline(&full, radius, rayon::current_num_threads(), args.python.as_deref());
    let mean_points =
        full.iter().map(|(a, b)| (a.len() + b.len()) as f64 / 2.0).sum::<f64>() / full.len() as f64;

    let mut table = ui::table(["method", "points / image", "ms per pair", "speed-up (same run)"]);
    let mut row = |name: &str, pts: String, ms: f64, baseline: Option<(&str, f64)>| {
        let ratio = baseline.map_or("baseline".to_owned(), |(what, b)| format!("{:.1}× vs {what}", b / ms));
        table.add_row([name.to_owned(), pts, format!("{ms:.2}"), ratio]);
    };
    let p = args.points.to_string();
    let full_pts = format!("{mean_points:.0}");
    row("distance matrix (released generator's method)", p.clone(), brute_ms, None);
    row("k-d tree (built once per frame)", p.clone(), tree_ms, Some(("distance matrix", brute_ms)));
    row("voxel grid (built once per frame)", p.clone(), grid_ms, Some(("distance matrix", brute_ms)));
    let full_baseline = match &scipy {
        Ok(sci) => {
            row("SciPy cKDTree, both built per pair", full_pts.clone(), sci.ms, None);
            ("SciPy", sci.ms)
        }
        Err(_) => ("voxel grid", full_grid_ms),
    };
    row(
        "voxel grid, both built per pair",
        full_pts.clone(),
        full_grid_ms,
        scipy.as_ref().ok().map(|_| full_baseline),
    );
    row("k-d tree, both built per pair", full_pts.clone(), full_tree_ms, Some(full_baseline));
    row("pixel index, both built per pair", full_pts.clone(), full_pixel_ms, Some(full_baseline));
    let to_full = format!("{p} → {full_pts}");
    row("k-d tree over every pixel (built once per frame)", to_full.clone(), sampled_tree_ms, None);
    row(
        "pixel index over every pixel (built once per frame)",
        to_full,
        sampled_pixel_ms,
        Some(("k-d tree", sampled_tree_ms)),
    );
    // What full-resolution NSO costs from the same depth maps: both clouds with normals, both
    // pixel indexes, both directions.
    let nso_pair_ms = 2.0 * cloud_ms + full_pixel_ms;
    row("NSO from depth maps (clouds, normals, pixel index)", full_pts.clone(), nso_pair_ms, None);
    let nso_full = Some(("NSO from depth maps", nso_pair_ms));
    row("reprojection covisibility, every pixel", full_pts.clone(), reprojection_ms, nso_full);
    row("SuperGlue's score, every 10th pixel", full_pts.clone(), superglue_ms, nso_full);
    println!("{table}");
    // D2-Net's SfM covisibility needs no depth: a synthetic model of the size of a MegaDepth
    // scene's (1,000 images, 300,000 points).
    let model = geometry::synthetic_model(1000, 300_000);
    let observations: usize = model.iter().map(|i| i.points.len()).sum();
    let (sfm_ms, sfm_ok) =
        time_per(&[()], |_| geometry::sfm_covisibility(&model, &geometry::SfmOptions::default()).is_ok());
    anyhow::ensure!(sfm_ok.iter().all(|ok| *ok), "the SfM covisibility failed");
    println!(
        "SfM covisibility (--measure sfm) of a synthetic 1,000-image model, {observations} observations: {sfm_ms:.0} ms \
         for all 1,000,000 ordered pairs"
    );
    println!(
        "index build per frame at {} points: k-d tree {:.2} ms, voxel grid {:.2} ms; full cloud with normals \
         (support {support}) {:.0} ms per frame, with the 3×3 fit {:.0} ms",
        args.points, build_tree_ms / 2.0, grid_build_ms / 2.0, cloud_ms, plain_ms
    );
    println!(
        "full resolution, per frame: k-d tree build {:.1} ms (two threads above 100k points), pixel index build {:.1} ms; \
         per pair, both directions' queries: k-d tree {:.1} ms, pixel index {:.1} ms",
        tree_build_ms / 2.0,
        pixel_build_ms / 2.0,
        tree_query_ms,
        pixel_query_ms
    );
    println!(
        "results agree with brute force: k-d tree {}, voxel grid {}; full resolution, pixel index vs k-d tree {}, vs grid {}; \
         sampled against every pixel, pixel index vs k-d tree {}",
        agree(&tree_res[..brute_res.len()], &brute_res),
        agree(&grid_res[..brute_res.len()], &brute_res),
        agree(&full_pixel_res, &full_tree_res),
        agree(&full_pixel_res, &full_grid_res),
        sampled_pixel_res.iter().zip(&sampled_tree_res).all(|(a, b)| matches!((a, b), (Ok(a), Ok(b)) if a == b)),
    );
    match &scipy {
        Ok(sci) => {
            let ours = full_pixel_res.iter().filter_map(|r| r.as_ref().ok());
            let differ: u64 = ours
                .zip(&sci.hits)
                .map(|(o, s)| (o.forward.hits as i64 - s[0] as i64).unsigned_abs() + (o.backward.hits as i64 - s[1] as i64).unsigned_abs())
                .sum();
            println!(
                "SciPy (float64) vs ours (float32): {differ} of {:.0} points differ in having a neighbour (ties at the radius)",
                2.0 * mean_points * full.len() as f64
            );
        }
        Err(why) => println!(
            "SciPy baseline skipped ({why:#}); issue 2 quoted SciPy's cKDTree at 380 ms per full-resolution pair on this machine"
        ),
    }
    Ok(())
}
