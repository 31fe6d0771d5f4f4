//! The binary end to end: outputs, resumes and shards (bad inputs: `bad_input.rs`).

mod common;

use std::path::Path;

use common::{boxoverlap, stderr};

/// The small scenes of these tests.
fn synth(dir: &Path, frames: usize) {
    common::synth(dir, frames, [64, 48]);
}

#[test]
fn synth_then_overlap_writes_consistent_outputs() {
    let tmp = tempfile::tempdir().unwrap();
    let scene = tmp.path().join("scene");
    synth(&scene, 60);
    let gt = tmp.path().join("gt");
    let out =
        boxoverlap(&["overlap", scene.to_str().unwrap(), "--pairs", "8", "--out", gt.to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    let csv = scenes::pairs::read_pair_csv(&gt.join("pairs.csv")).unwrap();
    let list = scenes::pairs::read_pair_list(&gt.join("pairs.txt")).unwrap();
    assert_eq!(list.len(), 2 * csv.len());
    let matrix = scenes::pairs::OverlapMatrix::read(&gt.join("nso.npy")).unwrap();
    assert_eq!(matrix.len(), 60);
    let index = |name: &str| matrix.names.iter().position(|n| n == name).unwrap();
    for p in &list {
        assert!((matrix.get(index(&p.a), index(&p.b)) - p.nso).abs() < 1e-6);
    }
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(gt.join("overlap.json")).unwrap()).unwrap();
    assert_eq!(summary["pairs"], csv.len());
    assert_eq!(summary["config"]["nso"]["radius"]["metric"], 0.05);
    assert_eq!(summary["units"], "metric");
    for picture in ["nso.png", "nso_hist.svg"] {
        assert!(gt.join(picture).metadata().unwrap().len() > 100, "{picture}");
    }
    assert!(!gt.join("overlap.partial.jsonl").exists(), "the checkpoint is removed when done");

    // A second run starts afresh (the log is gone) and gives the same numbers.
    let again =
        boxoverlap(&["overlap", scene.to_str().unwrap(), "--pairs", "8", "--out", gt.to_str().unwrap()]);
    assert!(again.status.success());
    assert_eq!(scenes::pairs::read_pair_csv(&gt.join("pairs.csv")).unwrap(), csv, "deterministic");
}

#[test]
fn help_teaches_the_outputs() {
    let out = boxoverlap(&["overlap", "--help"]);
    let text = String::from_utf8_lossy(&out.stdout);
    for word in ["pairs.txt", "pairs.csv", "nso.npy", "--split", "resumes"] {
        assert!(text.contains(word), "overlap --help should mention {word}");
    }
}

#[test]
fn a_checkpoint_of_another_job_is_refused_not_reused() {
    let tmp = tempfile::tempdir().unwrap();
    let scene = tmp.path().join("scene");
    synth(&scene, 6);
    let gt = tmp.path().join("gt");
    std::fs::create_dir_all(&gt).unwrap();
    let log = gt.join("overlap.partial.jsonl");
    std::fs::write(&log, "{\"config\":\"something else\"}\n").unwrap();
    let out = boxoverlap(&["overlap", scene.to_str().unwrap(), "--out", gt.to_str().unwrap()]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("overlap.partial.jsonl") && stderr(&out).contains("other settings"));
    assert_eq!(std::fs::read_to_string(&log).unwrap(), "{\"config\":\"something else\"}\n", "left as it was");
}

/// The data files of an `overlap` output folder, and its overlap.json without the "run" part.
fn outputs(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<(String, Vec<u8>)> =
        ["pairs.txt", "pairs.csv", "nso.npy", "nso.names.txt", "nso.png", "nso_hist.svg"]
            .iter()
            .map(|f| (f.to_string(), std::fs::read(dir.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"))))
            .collect();
    let mut summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("overlap.json")).unwrap()).unwrap();
    summary.as_object_mut().unwrap().remove("run");
    files.push(("overlap.json".into(), serde_json::to_vec(&summary).unwrap()));
    files
}

#[test]
fn shards_merge_byte_for_byte_into_a_single_run() {
    let tmp = tempfile::tempdir().unwrap();
    let scene = tmp.path().join("scene");
    synth(&scene, 24);
    let dir = |name: &str| tmp.path().join(name);
    let run = |extra: &[&str], out: &Path| {
        let mut args = vec!["overlap", common::s(&scene), "--split-block", "5", "--out", common::s(out)];
        args.extend(extra);
        common::ok(&boxoverlap(&args))
    };
    run(&[], &dir("single"));
    for i in 0..3 {
        let text = run(&["--shard", &format!("{i}/3")], &dir(&format!("shard-{i}")));
        assert!(text.contains(&format!("shard {i}/3")), "{text}");
        assert!(!dir(&format!("shard-{i}")).join("pairs.csv").exists(), "a shard writes no final outputs");
    }
    // A finished shard's command again does nothing.
    let again = run(&["--shard", "1/3"], &dir("shard-1"));
    assert!(again.contains("already complete"), "{again}");
    let merge = |dirs: &[&str], out: &Path| {
        let mut args = vec!["overlap-merge"];
        let paths: Vec<String> = dirs.iter().map(|d| dir(d).to_string_lossy().into_owned()).collect();
        args.extend(paths.iter().map(String::as_str));
        args.extend(["--out", common::s(out)]);
        boxoverlap(&args)
    };
    common::ok(&merge(&["shard-2", "shard-0", "shard-1"], &dir("merged")));
    assert_eq!(outputs(&dir("merged")), outputs(&dir("single")), "merged outputs equal the single run's");
    // Pruning changes nothing either.
    run(&["--no-prune"], &dir("unpruned"));
    assert_eq!(outputs(&dir("unpruned")), outputs(&dir("single")));

    let err = common::fails(&merge(&["shard-0", "shard-2"], &dir("partial")));
    assert!(err.contains("1/3") && err.contains("missing"), "{err}");
    assert!(!dir("partial").join("pairs.csv").exists(), "nothing written");
    // A shard of other settings is refused, by the merge and by a shard run into its folder.
    run(&["--shard", "1/3", "--radius", "0.08"], &dir("other-1"));
    let err = common::fails(&merge(&["shard-0", "other-1", "shard-2"], &dir("mixed")));
    assert!(err.contains("other-1") && err.contains("other settings"), "{err}");
    let err = common::fails(&boxoverlap(&[
        "overlap",
        common::s(&scene),
        "--split-block",
        "5",
        "--shard",
        "1/3",
        "--out",
        common::s(&dir("other-1")),
    ]));
    assert!(err.contains("another job"), "{err}");
}

#[test]
fn a_frame_without_valid_depth_is_skipped_with_a_warning() {
    let tmp = tempfile::tempdir().unwrap();
    let scene = tmp.path().join("scene");
    synth(&scene, 6);
    let out = tmp.path().join("gt");
    // A frame whose depth is all invalid: a warning, and its overlaps are 0.
    let depth = scene.join("data/frame-000004.depth.png");
    let invalid = geometry::DepthMap::new(64, 48, vec![0.0; 64 * 48]).unwrap();
    scenes::write_png16(&depth, &invalid, 0.001).unwrap();
    let run = boxoverlap(&["overlap", common::s(&scene), "--out", common::s(&out)]);
    assert!(run.status.success(), "{}", stderr(&run));
    assert!(
        stderr(&run).contains("frame-000004") && stderr(&run).contains("no valid depth"),
        "{}",
        stderr(&run)
    );
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("overlap.json")).unwrap()).unwrap();
    assert_eq!(summary["empty_frames"][0], "frame-000004");
    for r in scenes::pairs::read_pair_csv(&out.join("pairs.csv")).unwrap() {
        if r.name_a == "frame-000004" || r.name_b == "frame-000004" {
            assert_eq!((r.nso_ab, r.nso_ba), (0.0, 0.0), "{r:?}");
        }
    }
}

#[test]
fn sparse_outputs_list_only_overlapping_pairs_and_read_back_as_the_dense_ones() {
    let tmp = tempfile::tempdir().unwrap();
    let scene = tmp.path().join("scene");
    common::ok(&boxoverlap(&[
        "synth",
        "--out",
        common::s(&scene),
        "--frames",
        "24",
        "--rooms",
        "2",
        "--width",
        "64",
        "--height",
        "48",
        "--supersampling",
        "1",
    ]));
    let run = |outputs: &str| {
        let out = tmp.path().join(outputs);
        common::ok(&boxoverlap(&[
            "overlap",
            common::s(&scene),
            "--outputs",
            outputs,
            "--out",
            common::s(&out),
        ]));
        out
    };
    let (dense, sparse) = (run("dense"), run("sparse"));
    assert!(!sparse.join("nso.npy").exists() && !sparse.join("nso.png").exists());
    let (all, nonzero) = (
        scenes::pairs::read_pair_csv(&dense.join("pairs.csv")).unwrap(),
        scenes::pairs::read_pair_csv(&sparse.join("pairs.csv")).unwrap(),
    );
    assert_eq!(all.len(), 24 * 23 / 2);
    assert!(nonzero.len() < all.len() / 2, "rooms apart: {} of {} pairs overlap", nonzero.len(), all.len());
    assert!(nonzero.iter().all(|r| r.nso_ab > 0.0 || r.nso_ba > 0.0));
    let listed = scenes::pairs::ListedPairs::read(&sparse).unwrap();
    assert_eq!(listed.listed, scenes::pairs::Listed::Nonzero);
    let from_sparse = listed.matrix().unwrap();
    assert_eq!(from_sparse, scenes::pairs::OverlapMatrix::read(&dense.join("nso.npy")).unwrap());
    let targets = model::OverlapTargets::from_listed(&listed).unwrap();
    let want = model::OverlapTargets::read_pair_csv(&dense.join("pairs.csv")).unwrap();
    assert_eq!(targets.names, want.names);
    assert_eq!(targets.matrix(model::Target::Nso), want.matrix(model::Target::Nso));
    let err = common::fails(&boxoverlap(&[
        "overlap",
        common::s(&scene),
        "--pairs",
        "5",
        "--outputs",
        "sparse",
        "--out",
        common::s(&tmp.path().join("x")),
    ]));
    assert!(err.contains("--outputs sparse"), "{err}");
}

#[test]
fn four_number_options_take_the_documented_comma_form() {
    // Parsed: the run gets as far as the (missing) model.
    let err = common::fails(&boxoverlap(&[
        "query",
        "--model",
        "/nonexistent-model",
        "--gallery",
        "/nonexistent",
        "--window",
        "0.1,0.9,0.2,0.8",
        "q.jpg",
    ]));
    assert!(err.contains("/nonexistent-model") && !err.contains("--window"), "{err}");
}
