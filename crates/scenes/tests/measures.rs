//! The measures on request in the overlap job (`overlap --measure`): each directed value is
//! what the geometry crate's function gives for the two depth maps, pruned pairs included;
//! they change nothing else, resume from a log, and reach the outputs and their readers.

mod job;

use geometry::reprojection_covisibility;
use job::{generous, run, small_scene, values};
use scenes::ground_truth::{
    write_outputs, GroundTruth, JobOptions, OverlapConfig, OverlapJob, ResultLog, RunMeta, RunReport, Shard,
    Summary,
};
use scenes::pairs::{Listed, ListedPairs, OverlapMatrix};
use scenes::{Frame, Measure, Units};

fn two_rooms(frames: &[Frame]) -> Vec<Frame> {
    let mut all = frames.to_vec();
    for f in frames {
        let mut far = f.clone();
        far.name = format!("far-{}", f.name);
        far.camera.world_from_camera.translation.x += 50.0;
        all.push(far);
    }
    all
}

/// The measures from depth maps (the synthetic scenes have no sparse model for `sfm`).
fn reprojections() -> Vec<Measure> {
    Measure::EXTRA.into_iter().filter(|m| m.reprojection().is_some()).collect()
}

fn measured() -> OverlapConfig {
    OverlapConfig { measures: reprojections(), ..OverlapConfig::default() }
}

#[test]
fn every_directed_value_is_the_geometry_functions_pruned_pairs_included() {
    let dir = tempfile::tempdir().unwrap();
    let scene = small_scene(&dir.path().join("scene"), 8);
    let frames = two_rooms(&scene.frames);
    let (truth, stats) = run(&frames, &measured(), generous(), &dir.path().join("log"));
    assert!(stats.pruned_pairs >= 2 * 8 * 8, "the rooms apart are pruned: {}", stats.pruned_pairs);
    assert_eq!(stats.pruned_pairs + stats.searched_pairs, stats.directed_pairs);
    let depths: Vec<_> = frames.iter().map(|f| f.load_depth().unwrap()).collect();
    let mut positive = vec![0usize; reprojections().len()];
    for (&(x, y), d) in &truth.results {
        let (x, y) = (x as usize, y as usize);
        for (k, m) in reprojections().into_iter().enumerate() {
            let options = m.reprojection().unwrap();
            // mapanything-224: both depth maps resized first, as MapAnything does.
            let at = |i: usize| match m.resize() {
                Some(side) => geometry::resize_like_mapanything(&depths[i], &frames[i].camera, side).unwrap(),
                None => (depths[i].clone(), frames[i].camera),
            };
            let ((dx, cx), (dy, cy)) = (at(x), at(y));
            let want = reprojection_covisibility(&dx, &cx, &dy, &cy, &options).unwrap().share();
            assert_eq!(d.measures.get(m), Some(want), "{m} {x}→{y}");
            positive[k] += usize::from(want > 0.0);
        }
    }
    assert!(positive.iter().all(|&p| p > 20), "the measures see overlap within a room: {positive:?}");
    // NSO and the frustum overlap are those of a job without the measures.
    let (plain, _) = run(&frames, &OverlapConfig::default(), generous(), &dir.path().join("plain"));
    let strip = |t: &GroundTruth| {
        let mut v = values(t);
        v.values_mut().for_each(|d| d.measures = Default::default());
        v
    };
    assert_eq!(strip(&truth), values(&plain));
    let (unpruned, _) =
        run(&frames, &measured(), JobOptions { prune: false, ..generous() }, &dir.path().join("unpruned"));
    assert_eq!(values(&unpruned), values(&truth), "pruning changes no measure");
}

#[test]
fn a_torn_log_with_measures_resumes_to_the_same_values() {
    let dir = tempfile::tempdir().unwrap();
    let scene = small_scene(&dir.path().join("scene"), 10);
    let config = measured();
    let (reference, _) = run(&scene.frames, &config, generous(), &dir.path().join("reference"));
    let path = dir.path().join("partial.jsonl");
    let job = OverlapJob::prepare(scene.frames.iter().collect(), config, generous(), &|| {}).unwrap();
    let (mut log, done) = ResultLog::open(&path, job.key(), Shard::WHOLE).unwrap();
    job.run(Shard::WHOLE, &mut log, done, &|_| {}).unwrap();
    drop(log);
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.contains("\"m\":[["), "the log holds the measures: {}", &text[..200.min(text.len())]);
    let lines: Vec<&str> = text.lines().collect();
    let kept = lines.len() / 2;
    std::fs::write(&path, format!("{}\n{}", lines[..kept].join("\n"), &lines[kept][..lines[kept].len() / 3]))
        .unwrap();
    let (mut log, done) = ResultLog::open(&path, job.key(), Shard::WHOLE).unwrap();
    assert!(!done.is_empty() && done.values().all(|d| !d.measures.is_empty()));
    let (results, stats) = job.run(Shard::WHOLE, &mut log, done, &|_| {}).unwrap();
    assert!(stats.resumed_pairs > 0);
    assert_eq!(values(&GroundTruth { results, ..reference.clone() }), values(&reference));
}

#[test]
fn outputs_hold_a_column_pair_and_a_matrix_per_measure_and_readers_find_them() {
    let dir = tempfile::tempdir().unwrap();
    let scene = small_scene(&dir.path().join("scene"), 6);
    let config = OverlapConfig { measures: vec![Measure::Superglue], ..OverlapConfig::default() };
    let (truth, stats) = run(&scene.frames, &config, generous(), &dir.path().join("log"));
    let meta = meta_of(&dir.path().join("scene"));
    for listed in [Listed::All, Listed::Nonzero] {
        let out = dir.path().join(format!("{listed:?}"));
        std::fs::create_dir_all(&out).unwrap();
        // A stale matrix of a measure this run did not compute is removed.
        std::fs::write(out.join("mapanything.npy"), "stale").unwrap();
        let report = RunReport { shards: vec![stats.clone()], ..RunReport::default() };
        let mut summary = Summary::new(meta.clone(), config.clone(), &truth, listed, report).unwrap();
        write_outputs(&out, &truth, &mut summary).unwrap();
        assert!(!out.join("mapanything.npy").exists());
        let header = std::fs::read_to_string(out.join("pairs.csv")).unwrap();
        assert!(
            header.lines().next().unwrap().ends_with(",frustum_ba,superglue_ab,superglue_ba"),
            "{header}"
        );
        let read = ListedPairs::read(&out).unwrap();
        assert_eq!(read.measures, vec![Measure::Superglue]);
        let from_pairs = read.measure_matrix(Measure::Superglue).unwrap();
        let from_job = truth.matrix_of(Measure::Superglue);
        if listed == Listed::All {
            assert_eq!(OverlapMatrix::read(&out.join("superglue.npy")).unwrap(), from_job);
        } else {
            assert!(!out.join("superglue.npy").exists());
        }
        for i in 0..6 {
            for j in 0..6 {
                assert!((from_pairs.get(i, j) - from_job.get(i, j)).abs() < 1e-6, "{listed:?} {i}→{j}");
            }
        }
        let e = read.measure_matrix(Measure::Reprojection).unwrap_err().to_string();
        assert!(e.contains("--measure reprojection"), "{e}");
    }
}

#[test]
fn sfm_needs_tracks_and_a_frame_the_model_lacks_has_no_value() {
    let dir = tempfile::tempdir().unwrap();
    let scene = small_scene(&dir.path().join("scene"), 4);
    let config = OverlapConfig { measures: vec![Measure::Sfm], ..OverlapConfig::default() };
    let frames: Vec<&Frame> = scene.frames.iter().collect();
    let e = OverlapJob::prepare(frames.clone(), config.clone(), generous(), &|| {}).unwrap_err().to_string();
    assert!(e.contains("--measure sfm needs a sparse model's tracks"), "{e}");
    // Frames 0–2 observe points {0..6}, {3..9}, {} ; frame 3 is not in the model.
    let k = scene.frames[0].camera.intrinsics;
    let image = |points: std::ops::Range<u64>| geometry::SfmImage::new(points.collect(), vec![], &k);
    let tracks = scenes::SceneTracks::new(
        [(0, image(0..6)), (1, image(3..9)), (2, image(0..0))]
            .into_iter()
            .map(|(i, im)| (scene.frames[i].name.clone(), im))
            .collect(),
    );
    let config = OverlapConfig { measures: vec![Measure::Sfm, Measure::SfmCount], ..config };
    let job = OverlapJob::prepare_with_tracks(frames, Some(&tracks), config, generous(), &|| {}).unwrap();
    let (results, _) =
        job.run(Shard::WHOLE, &mut scenes::ground_truth::InMemory, Default::default(), &|_| {}).unwrap();
    let sfm = |x: u32, y: u32| results[&(x, y)].measures.get(Measure::Sfm);
    assert_eq!((sfm(0, 1), sfm(1, 0)), (Some(0.5), Some(0.5)));
    assert_eq!((sfm(0, 2), sfm(2, 0)), (Some(0.0), None), "0/0 for a frame without points");
    assert_eq!((sfm(0, 3), sfm(3, 0)), (None, None), "a frame the model lacks");
    // glue-factory's count: {3, 4, 5} shared; 0 with a frame without points; none outside the model.
    let count = |x: u32, y: u32| results[&(x, y)].measures.get(Measure::SfmCount);
    assert_eq!(
        (count(0, 1), count(1, 0), count(0, 2), count(2, 1)),
        (Some(3.0), Some(3.0), Some(0.0), Some(0.0))
    );
    assert_eq!((count(0, 3), count(3, 2)), (None, None), "a frame the model lacks");
    let truth = GroundTruth { names: job.names(), pairs: job.pairs().to_vec(), results };
    let matrix = truth.matrix_of(Measure::SfmCount);
    assert!(matrix.get(1, 1).is_nan() && matrix.get(0, 1) == 3.0, "a count has no diagonal");
    assert_eq!(Measure::SfmCount.not_an_overlap().is_some(), !Measure::SfmCount.is_overlap());
}

/// D2-Net's scale ratio of x and y by brute force from the tracks a test writes: the shared
/// ids with a positive depth in both, nd = z / ((fx + fy)/2), the smallest max(nd_x/nd_y,
/// nd_y/nd_x); none without such a point or where either frame is not in the model.
fn brute_force_scale(x: Option<&geometry::SfmImage>, y: Option<&geometry::SfmImage>) -> Option<f64> {
    let (x, y) = (x?, y?);
    let mut best: Option<f64> = None;
    for (a, &id) in x.points.iter().enumerate() {
        for (b, _) in y.points.iter().enumerate().filter(|(_, &other)| other == id) {
            let (za, zb) = (x.depths[a], y.depths[b]);
            if za <= 0.0 || zb <= 0.0 {
                continue;
            }
            let (na, nb) = (za / x.focal, zb / y.focal);
            let ratio = (na / nb).max(nb / na);
            best = Some(best.map_or(ratio, |r: f64| r.min(ratio)));
        }
    }
    best
}

#[test]
fn sfm_scale_is_d2nets_scale_ratio_of_the_tracks_and_reaches_the_outputs() {
    let dir = tempfile::tempdir().unwrap();
    let scene = small_scene(&dir.path().join("scene"), 4);
    // Frames 0–3 in one room, 4–7 the same 50 m away: NSO 0 between the rooms.
    let frames = two_rooms(&scene.frames);
    // Frame f < 6 observes ids 5f … 5f + 11 (f and f + 1 share 7, f and f + 2 share 2, f and
    // f + 3 none; 3 and 4 share across the rooms), frame 6 none, frame 7 is not in the model.
    // Depths vary with frame and point, focal lengths with frame; frame 2 sees point 12 behind
    // it (left out: no usable depth), frame 1 twice as far as frame 0 sees it.
    let depth = |f: u64, id: u64| -> f64 {
        match (f, id) {
            (2, 12) => -3.0,
            (1, 7) => 4.0,
            (0, 7) => 2.0,
            _ => 0.75 + ((id * 7 + f * 13) % 17) as f64 / 4.0,
        }
    };
    let image = |f: u64| {
        let k =
            geometry::Intrinsics::new(300.0 + 40.0 * f as f64, 310.0 + 25.0 * f as f64, 40.0, 30.0).unwrap();
        let ids: Vec<u64> = if f < 6 { (5 * f..5 * f + 12).collect() } else { vec![] };
        let depths = ids.iter().map(|&id| depth(f, id)).collect();
        geometry::SfmImage::new(ids, depths, &k)
    };
    let model: Vec<Option<geometry::SfmImage>> = (0..8u64).map(|f| (f < 7).then(|| image(f))).collect();
    let tracks = scenes::SceneTracks::new(
        model.iter().enumerate().filter_map(|(f, im)| Some((frames[f].name.clone(), im.clone()?))).collect(),
    );
    // In the order callers give them (`Measure::extras`, as `--measure sfm-scale --measure sfm`).
    let measures = Measure::extras(&[Measure::SfmScale, Measure::Sfm]);
    let config = OverlapConfig { measures, ..OverlapConfig::default() };
    let chosen: Vec<&Frame> = frames.iter().collect();
    let e = OverlapJob::prepare(chosen.clone(), config.clone(), generous(), &|| {}).unwrap_err().to_string();
    assert!(e.contains("--measure sfm needs a sparse model's tracks"), "{e}");
    let alone = OverlapConfig { measures: vec![Measure::SfmScale], ..OverlapConfig::default() };
    let e = OverlapJob::prepare(chosen.clone(), alone, generous(), &|| {}).unwrap_err().to_string();
    assert!(e.contains("--measure sfm-scale needs a sparse model's tracks"), "{e}");
    let job =
        OverlapJob::prepare_with_tracks(chosen, Some(&tracks), config.clone(), generous(), &|| {}).unwrap();
    let (results, stats) =
        job.run(Shard::WHOLE, &mut scenes::ground_truth::InMemory, Default::default(), &|_| {}).unwrap();
    let truth = GroundTruth { names: job.names(), pairs: job.pairs().to_vec(), results };
    // The job's frames are in name order: map them back to the model's.
    let at: Vec<usize> =
        truth.names.iter().map(|n| frames.iter().position(|f| &f.name == n).unwrap()).collect();
    let (mut defined, mut above_one) = (0, 0);
    for (&(x, y), d) in &truth.results {
        let (fx, fy) = (at[x as usize], at[y as usize]);
        let want = brute_force_scale(model[fx].as_ref(), model[fy].as_ref());
        let got = d.measures.get(Measure::SfmScale);
        match (got, want) {
            (Some(g), Some(w)) => assert!((g - w).abs() <= 1e-12 * w, "{fx}→{fy}: {g} vs {w}"),
            _ => assert_eq!(got, want, "{fx}→{fy}"),
        }
        assert_eq!(got, truth.results[&(y, x)].measures.get(Measure::SfmScale), "symmetric");
        assert!(d.measures.get(Measure::Sfm).is_some() || fx >= 6 || fy == 7, "{fx}→{fy}: sfm beside it");
        defined += usize::from(want.is_some());
        above_one += usize::from(want.is_some_and(|w| w > 1.0 + 1e-9));
    }
    // 0–1, 1–2, 2–3, 3–4, 4–5 and 0–2, 1–3, 2–4, 3–5, both ways.
    assert_eq!(defined, 18, "pairs with a shared point");
    assert!(above_one >= 16, "the depths differ: {above_one}");
    let (f0, f1) = (
        truth.names.iter().position(|n| *n == frames[0].name).unwrap() as u32,
        truth.names.iter().position(|n| *n == frames[1].name).unwrap() as u32,
    );
    let d01 = truth.results[&(f0, f1)].measures.get(Measure::SfmScale).unwrap();
    assert!(d01 <= (4.0 / ((340.0 + 335.0) / 2.0)) / (2.0 / 305.0), "at most point 7's ratio: {d01}");

    // The outputs: a column pair per direction, a matrix, and readers that find them.
    let meta = meta_of(&dir.path().join("scene"));
    for listed in [Listed::All, Listed::Nonzero] {
        let out = dir.path().join(format!("scale-{listed:?}"));
        std::fs::create_dir_all(&out).unwrap();
        let report = RunReport { shards: vec![stats.clone()], ..RunReport::default() };
        let mut summary = Summary::new(meta.clone(), config.clone(), &truth, listed, report).unwrap();
        write_outputs(&out, &truth, &mut summary).unwrap();
        let header = std::fs::read_to_string(out.join("pairs.csv")).unwrap();
        assert!(
            header.lines().next().unwrap().ends_with(",sfm_ab,sfm_ba,sfm_scale_ab,sfm_scale_ba"),
            "{header}"
        );
        let read = ListedPairs::read(&out).unwrap();
        assert_eq!(read.measures, vec![Measure::Sfm, Measure::SfmScale]);
        let from_pairs = read.measure_matrix(Measure::SfmScale).unwrap();
        let from_job = truth.matrix_of(Measure::SfmScale);
        if listed == Listed::All {
            // NaN where no point is shared: compared bit for bit.
            let bits = |m: &OverlapMatrix| {
                (m.names.clone(), m.values.iter().map(|v| v.to_bits()).collect::<Vec<_>>())
            };
            assert_eq!(bits(&OverlapMatrix::read(&out.join("sfm_scale.npy")).unwrap()), bits(&from_job));
            let (matrix, file) = scenes::pairs::read_measure_matrix(&out, Measure::SfmScale).unwrap();
            assert_eq!((bits(&matrix), file), (bits(&from_job), out.join("sfm_scale.npy")));
        } else {
            assert!(!out.join("sfm_scale.npy").exists());
            assert!(read.records.len() < truth.pairs.len(), "some pairs are unlisted");
        }
        let n = truth.names.len();
        for i in 0..n {
            for j in 0..n {
                let (p, q) = (from_pairs.get(i, j), from_job.get(i, j));
                // Unlisted pairs share no point: NaN, not the 0 of an unlisted overlap.
                assert!((p.is_nan() && q.is_nan()) || (p - q).abs() < 1e-6, "{listed:?} {i}→{j}: {p} vs {q}");
            }
        }
        // NSO's statistics are NSO's alone.
        assert!(summary.histogram.iter().sum::<usize>() == 2 * truth.pairs.len());
    }
}

/// What the outputs record of a test scene at `scene`: metric, no split, no fingerprint.
fn meta_of(scene: &std::path::Path) -> RunMeta {
    RunMeta {
        scene: scene.to_owned(),
        scene_fingerprint: None,
        units: Units::Metric,
        metric_scale: None,
        split: None,
        against: None,
        empty_frames: vec![],
    }
}
