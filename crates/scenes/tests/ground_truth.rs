//! The overlap job: exactness against brute force, resume, changed inputs, pruning, memory
//! budgets, row blocks, shards and their merge, pair selection and the relative scale, on
//! small synthetic scenes.

mod job;

use geometry::{BruteForce, CloudOptions, NeighbourIndex, PointSampling, SurfaceCloud};
use job::{generous, run, small_scene, values};
use scenes::ground_truth::{
    read_shards, FrameSurface, GroundTruth, JobOptions, OverlapConfig, OverlapJob, PairSelection, ResultLog,
    Shard, SHARD_FILE,
};
use scenes::synth::{FrameKind, SynthMetadata, METADATA_FILE};
use scenes::{Frame, Scene};

/// The scene's frames, then the same frames in a copy of the room 50 m away along x: every
/// pair across the two rooms is disjoint.
fn two_rooms(scene: &Scene) -> Vec<Frame> {
    let mut frames = scene.frames.clone();
    for f in &scene.frames {
        let mut far = f.clone();
        far.name = format!("far-{}", f.name);
        far.camera.world_from_camera.translation.x += 50.0;
        frames.push(far);
    }
    frames
}

#[test]
fn every_pixel_against_every_pixel_equals_brute_force() {
    let dir = tempfile::tempdir().unwrap();
    let scene = small_scene(&dir.path().join("scene"), 12);
    let config = OverlapConfig { sampling: PointSampling::All, ..OverlapConfig::default() };
    let (truth, _) = run(&scene.frames, &config, generous(), &dir.path().join("log"));
    let cloud = |f: &Frame| {
        let options = CloudOptions { sampling: PointSampling::All, normals: Some(config.normals) };
        SurfaceCloud::from_depth(&f.load_depth().unwrap(), &f.camera, &options).unwrap()
    };
    let r = config.nso.radius.as_metric().unwrap();
    let r2 = r * r;
    let mut partial = 0;
    for (i, j) in [(0, 1), (2, 0), (1, 3), (10, 3), (0, 9), (5, 7)] {
        let (x, y) = (cloud(&scene.frames[i]), cloud(&scene.frames[j]));
        let brute = BruteForce { points: &y.points };
        let weighted: f64 = x
            .points
            .iter()
            .zip(&x.normals)
            .filter_map(|(p, n)| {
                let hit = brute.nearest_within(p, r2)?;
                let m = y.normals[hit.index as usize];
                let cos = (n[0] * m[0] + n[1] * m[1] + n[2] * m[2]) as f64;
                Some(if cos.is_finite() { 0.5 * (cos.clamp(-1.0, 1.0) + 1.0) } else { 0.0 })
            })
            .sum();
        let want = weighted / x.len() as f64;
        let got = truth.results[&(i as u32, j as u32)].nso();
        assert!((got - want).abs() < 1e-9, "{i}→{j}: job {got}, brute force {want}");
        partial += usize::from(want > 0.05 && want < 0.95);
    }
    assert!(partial >= 4, "the pairs should include partial overlaps");
}

/// The scene ten times larger: depths and pose translations × 10.
fn scaled(frames: &[Frame], factor: f32) -> Vec<Frame> {
    frames
        .iter()
        .map(|f| {
            let mut big = f.clone();
            let scenes::DepthSource::Png16 { metres_per_unit, .. } = &mut big.depth else {
                panic!("synthetic depth is PNG")
            };
            *metres_per_unit *= factor;
            big.camera.world_from_camera.translation *= factor as f64;
            big
        })
        .collect()
}

#[test]
fn a_relative_radius_gives_the_same_overlaps_at_any_scale_and_a_metric_one_does_not() {
    let dir = tempfile::tempdir().unwrap();
    let scene = small_scene(&dir.path().join("scene"), 14);
    let big = scaled(&scene.frames, 10.0);
    let overlaps = |frames: &[Frame], radius: geometry::Radius, log: &str| {
        let config = OverlapConfig {
            nso: geometry::NsoParams { radius, ..Default::default() },
            normals: geometry::NormalSupport::for_radius(radius),
            ..OverlapConfig::default()
        };
        let (truth, _) = run(frames, &config, generous(), &dir.path().join(log));
        truth.records().unwrap().flat_map(|r| [r.nso_ab, r.nso_ba]).collect::<Vec<f64>>()
    };
    let relative = geometry::Radius::Relative(0.025);
    let (small, large) = (overlaps(&scene.frames, relative, "a"), overlaps(&big, relative, "b"));
    // The same pixels are sampled and every distance scales by 10; only points at the radius
    // itself may flip with single-precision rounding (1 of 4,800 points: 2e-4).
    let worst = small.iter().zip(&large).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(worst < 5e-4, "relative radius: NSO moved by {worst} when the scene was scaled");
    assert!(small.iter().filter(|v| **v > 0.1).count() > 20, "the scene should have overlaps");
    let metric = geometry::Radius::Metric(0.05);
    let (small, large) = (overlaps(&scene.frames, metric, "c"), overlaps(&big, metric, "d"));
    let mean = small.iter().zip(&large).map(|(a, b)| a - b).sum::<f64>() / small.len() as f64;
    assert!(mean > 0.05, "a metric radius must see the scaled scene differently: mean change {mean}");
}

#[test]
fn interrupted_run_resumes_to_the_same_result_and_changed_inputs_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let scene = small_scene(&dir.path().join("scene"), 16);
    let config = OverlapConfig::default();
    let (reference, stats) = run(&scene.frames, &config, generous(), &dir.path().join("reference.jsonl"));
    assert_eq!(reference.pairs.len(), 16 * 15 / 2);
    assert_eq!(stats.directed_pairs, 16 * 15);
    assert!(stats.target_builds <= 16, "each target is built at most once: {}", stats.target_builds);

    // A log that a kill cut after some columns, mid-line.
    let path = dir.path().join("partial.jsonl");
    let job = OverlapJob::prepare(scene.frames.iter().collect(), config.clone(), generous(), &|| {}).unwrap();
    let (mut ck, done) = ResultLog::open(&path, job.key(), Shard::WHOLE).unwrap();
    job.run(Shard::WHOLE, &mut ck, done, &|_| {}).unwrap();
    drop(ck);
    let text = std::fs::read_to_string(&path).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let kept = lines.len() / 2;
    let torn = format!("{}\n{}", lines[..kept].join("\n"), &lines[kept][..lines[kept].len() / 2]);
    std::fs::write(&path, torn).unwrap();

    let (mut ck, done) = ResultLog::open(&path, job.key(), Shard::WHOLE).unwrap();
    let resumed_count = done.len();
    assert!(resumed_count > 0 && resumed_count < 240, "{resumed_count} pairs kept, the torn line dropped");
    let ticks = std::sync::atomic::AtomicU64::new(0);
    let (results, stats) = job
        .run(Shard::WHOLE, &mut ck, done, &|n| {
            ticks.fetch_add(n, std::sync::atomic::Ordering::Relaxed);
        })
        .unwrap();
    assert_eq!(values(&GroundTruth { results, ..reference.clone() }), values(&reference));
    assert_eq!(ticks.into_inner(), 240);
    assert_eq!(stats.resumed_pairs as usize, resumed_count, "finished pairs are not recomputed");
    assert_eq!((stats.searched_pairs + stats.pruned_pairs) as usize, 240 - resumed_count);
    drop(ck);

    // Other settings, or one frame's pose edited: the log is refused, naming why.
    let other = OverlapConfig { frustum_far: 9.0, ..config.clone() };
    let job = OverlapJob::prepare(scene.frames.iter().collect(), other, generous(), &|| {}).unwrap();
    let err = ResultLog::open(&path, job.key(), Shard::WHOLE).unwrap_err().to_string();
    assert!(err.contains("partial.jsonl") && err.contains("other settings"), "{err}");
    let mut edited = scene.frames.clone();
    edited[3].camera.world_from_camera.translation.y += 0.01;
    let job = OverlapJob::prepare(edited.iter().collect(), config, generous(), &|| {}).unwrap();
    let err = ResultLog::open(&path, job.key(), Shard::WHOLE).unwrap_err().to_string();
    assert!(err.contains("inputs of 1 frame") && err.contains(&scene.frames[3].name), "{err}");
}

#[test]
fn pruning_is_exact_and_skips_the_pairs_of_rooms_apart() {
    let dir = tempfile::tempdir().unwrap();
    let scene = small_scene(&dir.path().join("scene"), 20);
    let frames = two_rooms(&scene);
    let config = OverlapConfig::default();
    let (pruned, stats) = run(&frames, &config, generous(), &dir.path().join("a"));
    let (searched, all) =
        run(&frames, &config, JobOptions { prune: false, ..generous() }, &dir.path().join("b"));
    assert_eq!(all.pruned_pairs, 0);
    assert_eq!(values(&pruned), values(&searched), "pruned values equal searched values");
    // Half of all directed pairs cross the rooms: all of them must be pruned, and only
    // pairs that are truly 0.
    let across = 2 * 20 * 20;
    assert!(stats.pruned_pairs >= across, "{} pruned of {} across", stats.pruned_pairs, across);
    for (k, d) in &pruned.results {
        if d.pruned {
            assert_eq!((d.hits, d.weighted), (0, 0.0), "{k:?}");
        }
    }
}

#[test]
fn shards_merge_into_the_whole_and_bad_sets_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let scene = small_scene(&dir.path().join("scene"), 18);
    let frames = two_rooms(&scene);
    let config = OverlapConfig::default();
    let (whole, _) = run(&frames, &config, generous(), &dir.path().join("whole"));
    let job = OverlapJob::prepare(frames.iter().collect(), config.clone(), generous(), &|| {}).unwrap();
    let shard_dir = |i: usize| dir.path().join(format!("shard-{i}"));
    let mut sizes = Vec::new();
    for i in 0..3 {
        let shard = Shard::new(i, 3).unwrap();
        std::fs::create_dir_all(shard_dir(i)).unwrap();
        let (mut ck, done) = ResultLog::open(&shard_dir(i).join("log"), job.key(), shard).unwrap();
        let (results, stats) = job.run(shard, &mut ck, done, &|_| {}).unwrap();
        sizes.push(results.len());
        let meta = serde_json::json!({ "shard": i });
        ck.finish_shard(&shard_dir(i), job.key(), shard, job.pairs(), meta, &stats).unwrap();
    }
    assert_eq!(sizes.iter().sum::<usize>(), 2 * whole.pairs.len(), "each directed pair in one shard");
    assert!(sizes.iter().all(|&s| s > 0), "{sizes:?}");
    let merged = read_shards(&[shard_dir(2), shard_dir(0), shard_dir(1)]).unwrap();
    assert_eq!(merged.truth.pairs, whole.pairs);
    assert_eq!(values(&merged.truth), values(&whole));
    assert_eq!(merged.meta, serde_json::json!({ "shard": 2 }), "the first folder's description");

    let err = read_shards(&[shard_dir(0), shard_dir(2)]).unwrap_err().to_string();
    assert!(err.contains("1/3") && err.contains("missing"), "{err}");
    let err = read_shards(&[shard_dir(0), shard_dir(0), shard_dir(1)]).unwrap_err().to_string();
    assert!(err.contains("also"), "{err}");
    std::fs::create_dir_all(dir.path().join("empty")).unwrap();
    let err = read_shards(&[dir.path().join("empty")]).unwrap_err().to_string();
    assert!(err.contains("no shard.json"), "{err}");
    // A shard of another job (other frames).
    let other = OverlapJob::prepare(frames[..30].iter().collect(), config, generous(), &|| {}).unwrap();
    let odd = dir.path().join("odd");
    std::fs::create_dir_all(&odd).unwrap();
    let shard = Shard::new(1, 3).unwrap();
    let (mut ck, done) = ResultLog::open(&odd.join("log"), other.key(), shard).unwrap();
    let (_, stats) = other.run(shard, &mut ck, done, &|_| {}).unwrap();
    ck.finish_shard(&odd, other.key(), shard, other.pairs(), serde_json::json!({}), &stats).unwrap();
    let err = read_shards(&[shard_dir(0), odd.clone(), shard_dir(2)]).unwrap_err().to_string();
    assert!(err.contains("another job") && err.contains("other frames"), "{err}");
    // An unfinished shard says so.
    std::fs::remove_file(shard_dir(1).join(SHARD_FILE)).unwrap();
    std::fs::write(shard_dir(1).join("overlap.partial.jsonl"), "").unwrap();
    let err = read_shards(&[shard_dir(0), shard_dir(1), shard_dir(2)]).unwrap_err().to_string();
    assert!(err.contains("unfinished"), "{err}");
}

#[test]
fn sampled_pairs_spread_over_overlap_ranges() {
    let dir = tempfile::tempdir().unwrap();
    let scene = small_scene(&dir.path().join("scene"), 100);
    let config = OverlapConfig {
        selection: PairSelection::Sampled { per_image: 12, seed: 3 },
        ..OverlapConfig::default()
    };
    let (truth, _) = run(&scene.frames, &config, generous(), &dir.path().join("a"));
    let (again, _) = run(&scene.frames, &config, generous(), &dir.path().join("b"));
    assert_eq!(truth.pairs, again.pairs, "deterministic");
    let pairs = truth.pairs.len();
    assert!((100 * 12 / 2..=100 * 12).contains(&pairs), "{pairs} pairs");
    let sym: Vec<f64> = truth.records().unwrap().map(|r| 0.5 * (r.nso_ab + r.nso_ba)).collect();
    let share =
        |lo: f64, hi: f64| sym.iter().filter(|v| **v >= lo && **v < hi).count() as f64 / sym.len() as f64;
    // All pairs of this scene are ~75% zeros; the sample must not be.
    assert!(share(0.0, 0.02) < 0.4, "zeros {:.2}", share(0.0, 0.02));
    assert!(
        share(0.2, 0.6) > 0.15 && share(0.6, 1.01) > 0.1,
        "{:.2} {:.2}",
        share(0.2, 0.6),
        share(0.6, 1.01)
    );
}

#[test]
fn between_pairs_join_the_two_groups_only() {
    let dir = tempfile::tempdir().unwrap();
    let scene = small_scene(&dir.path().join("scene"), 7);
    let config = OverlapConfig { selection: PairSelection::Between { first: 3 }, ..OverlapConfig::default() };
    let (truth, _) = run(&scene.frames, &config, generous(), &dir.path().join("a"));
    assert_eq!(truth.pairs.len(), 3 * 4);
    assert!(truth.pairs.iter().all(|&(i, j)| i < 3 && (3..7).contains(&j)));
    for first in [0, 7] {
        let config = OverlapConfig { selection: PairSelection::Between { first }, ..config.clone() };
        let err = OverlapJob::prepare(scene.frames.iter().collect(), config, generous(), &|| {})
            .unwrap_err()
            .to_string();
        assert!(err.contains("both groups"), "{err}");
    }
}

#[test]
fn zooms_have_the_geometric_scale_they_were_made_with() {
    let dir = tempfile::tempdir().unwrap();
    let scene = small_scene(dir.path(), 150);
    let metadata: SynthMetadata =
        serde_json::from_slice(&std::fs::read(dir.path().join(METADATA_FILE)).unwrap()).unwrap();
    // As `eval` measures scales: 5,000 searched points per frame.
    let defaults = OverlapConfig::default();
    let config = OverlapConfig { target_sampling: defaults.sampling, ..defaults };
    let surface = |index: usize| {
        let frame = scene.frame(&metadata.frames[index].name).unwrap();
        FrameSurface::build(frame, &config).unwrap()
    };
    let mut errors = Vec::new();
    for meta in &metadata.frames {
        let (FrameKind::ZoomIn { parent, zoom, forward_m } | FrameKind::ZoomOut { parent, zoom, forward_m }) =
            meta.kind
        else {
            continue;
        };
        let (from, to) = (surface(parent), surface(meta.index));
        let forward = from.surface_scale(&to, config.nso.radius).unwrap();
        let backward = to.surface_scale(&from, config.nso.radius).unwrap();
        // The zoom holds at the depth of the parent's image centre; a point at depth z in the
        // parent is magnified z / (z − forward_m). Predicted from the parent's median depth
        // over the points the child sees (no neighbour search, so occlusion is ignored).
        let (parent_camera, child_camera) = (from.frustum.camera, to.frustum.camera);
        let parent_from_world = parent_camera.world_from_camera.inverse();
        let mut depths: Vec<f64> = from
            .source
            .points
            .iter()
            .map(|p| nalgebra::Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64))
            .filter(|p| child_camera.sees(p))
            .map(|p| parent_from_world.transform(&p).z)
            .collect();
        depths.sort_by(f64::total_cmp);
        let median_depth = depths[depths.len() / 2];
        let predicted = median_depth / (median_depth - forward_m);
        let log2 = |s: f64| (s / zoom).log2();
        eprintln!(
            "{} {:8}: zoom {zoom:.3}, scale {:.3} ({} shared), 1/back {:.3} ({} shared), \
             at median depth {predicted:.3}; log2(scale/zoom) {:+.3}, {:+.3}",
            meta.name,
            meta.kind.label(),
            forward.scale,
            forward.shared_points,
            1.0 / backward.scale,
            backward.shared_points,
            log2(forward.scale),
            log2(1.0 / backward.scale),
        );
        assert!(
            (forward.scale / predicted).log2().abs() < 0.1,
            "{}: scale {} but {predicted} at the median depth",
            meta.name,
            forward.scale
        );
        errors.extend([log2(forward.scale).abs(), log2(1.0 / backward.scale).abs()]);
    }
    // Measured on this scene (18 zooms, 9 in, 9 out; both directions): |log2(scale/zoom)| has
    // median 0.08 and maximum 0.35 (frame 133, a zoom-out whose centre is farther than most
    // of the view); the scale is within |log2| 0.07 of the median-depth prediction (frame
    // 132; 0.05 or less for the rest). In the 300-frame scene of the same seed the worst was
    // 0.56 (a zoom-in centred on a near object: centre at 1.58 m, median depth 2.28 m, scale
    // 1.73 for zoom 2.54), so single frames are bounded loosely and the typical error
    // tightly. The scale inverted (1/zoom) would be off by at least 2·log2(1.5) ≈ 1.17.
    assert!(errors.len() >= 2 * 12, "{} zooms", errors.len() / 2);
    errors.sort_by(f64::total_cmp);
    let (median, worst) = (errors[errors.len() / 2], errors[errors.len() - 1]);
    assert!(median < 0.15, "median |log2(scale/zoom)| {median}");
    assert!(worst < 0.5, "worst |log2(scale/zoom)| {worst}");
}
