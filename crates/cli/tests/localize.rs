//! `boxoverlap localize` through the binary on a synthetic scene: oracle, random and model
//! retrieval, pre-scaling, the output files, and clear errors.

mod common;

use std::path::Path;

use common::{boxoverlap, fails, ok, s, synth};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use scenes::Split;

#[test]
fn localize_with_oracles_a_model_and_pre_scaling() {
    let tmp = tempfile::tempdir().unwrap();
    let path = |name: &str| tmp.path().join(name);
    let (scene, gt, all_gt, run, out) = (path("scene"), path("gt"), path("all-gt"), path("run"), path("loc"));
    synth(&scene, 50, [256, 192]);
    // Blocks of 5: frames 20–24 and 45–49 are the queries, 30 train frames the gallery.
    let block = ["--split-block", "5"];
    let cross = [&["overlap", s(&scene), "--split", "test", "--against", "train"][..], &block].concat();
    ok(&boxoverlap(&[&cross[..], &["--points", "2000", "--out", s(&gt)]].concat()));
    let pairs = scenes::pairs::read_pair_csv(&gt.join("pairs.csv")).unwrap();
    assert_eq!(pairs.len(), 10 * 30, "every query with every gallery frame, nothing within a split");

    // A tiny box model to retrieve with (its quality is not the point here).
    ok(&boxoverlap(&["overlap", s(&scene), "--points", "500", "--out", s(&all_gt)]));
    ok(&boxoverlap(&[
        "train",
        s(&scene),
        "--train-gt",
        s(&all_gt),
        "--val-gt",
        s(&all_gt),
        "--out",
        s(&run),
        "--backbone",
        "small",
        "--input",
        "32x48",
        "--batch",
        "6",
        "--group",
        "3",
        "--dim",
        "8",
        "--steps",
        "2",
    ]));
    let model = format!("box={}", run.join("last").display());
    let stdout = ok(&boxoverlap(
        &[
            &[
                "localize",
                s(&scene),
                "--nso-gt",
                s(&gt),
                "--model",
                &model,
                "--k",
                "1,2",
                "--prescale",
                "--refine",
            ][..],
            &block,
            &["--out", s(&out)],
        ]
        .concat(),
    ));
    assert!(stdout.contains("10 queries") && stdout.contains("30 gallery frames"), "{stdout}");

    let summary: Vec<serde_json::Value> =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    let row = |method: &str, k: u64, prescaled: bool| {
        summary
            .iter()
            .find(|r| {
                r["method"] == method && r["k"] == k && r["prescaled"] == prescaled && r["refined"] == false
            })
            .unwrap_or_else(|| panic!("no row {method} k={k} prescaled={prescaled}"))
    };
    // time, pose, random, nso, box at k = 1 and 2; nso and box also pre-scaled; each of them
    // but pose also refined.
    let unrefined = 5 * 2 + 2 * 2;
    assert_eq!(summary.len(), unrefined + (unrefined - 2));
    assert_eq!(summary.iter().filter(|r| r["refined"] == true).count(), unrefined - 2);
    for r in &summary {
        assert_eq!(r["queries"], 10);
        let (failures, within) = (r["failures"].as_u64().unwrap(), r["within_5cm_5deg"].as_f64().unwrap());
        assert!(within <= 1.0 - failures as f64 / 10.0 + 1e-9, "{r}");
    }
    // The true-overlap oracle finds a frame that localizes: exact synthetic depth and K.
    let nso = row("nso", 1, false);
    assert!(nso["within_5cm_5deg"].as_f64().unwrap() >= 0.7, "{nso}");
    assert!(nso["median_rotation_deg"].as_f64().unwrap() < 2.0, "{nso}");
    assert!(row("nso", 1, true)["within_5cm_5deg"].as_f64().unwrap() >= 0.5);
    assert!(row("box", 2, true)["queries"] == 10);

    let csv = std::fs::read_to_string(out.join("queries.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 1 + summary.len() * 10);
    assert!(lines[0].starts_with("method,k,candidates,pooled,prescaled,refined,query,gallery,refined_from"));
    // Pre-scaled rows record the factors they used; downsampling only.
    let header: Vec<&str> = lines[0].split(',').collect();
    let column = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let mut scaled = 0;
    for line in lines.iter().skip(1).filter(|l| l.starts_with("nso,1,1,false,true,false")) {
        let fields: Vec<&str> = line.split(',').collect();
        let (qs, gs): (f64, f64) = (
            fields[column("query_scale")].parse().unwrap(),
            fields[column("gallery_scale")].parse().unwrap(),
        );
        assert!(qs <= 1.0 && gs <= 1.0 && (qs == 1.0 || gs == 1.0), "{line}");
        scaled += usize::from(qs < 1.0 || gs < 1.0);
    }
    assert!(scaled > 0, "the synthetic zoom pairs need some rescaling");
    assert!(refinements_moved(&csv, &scene) > 0, "some first estimates have a nearer train camera");
    for picture in ["rotation_errors.svg", "rotation_errors.png", "summary.csv"] {
        assert!(out.join(picture).metadata().unwrap().len() > 100, "{picture}");
    }

    // Geometric verification: the best of three candidates by inliers, and the three pooled.
    let verified = path("verified");
    let stdout = ok(&boxoverlap(
        &[
            &[
                "localize",
                s(&scene),
                "--nso-gt",
                s(&gt),
                "--baselines",
                "none",
                "--candidates",
                "3",
                "--pool",
            ][..],
            &block,
            &["--out", s(&verified)],
        ]
        .concat(),
    ));
    assert!(stdout.contains("3 pooled"), "{stdout}");
    let rows: Vec<serde_json::Value> =
        serde_json::from_slice(&std::fs::read(verified.join("summary.json")).unwrap()).unwrap();
    assert_eq!(rows.len(), 2);
    for (row, pooled) in rows.iter().zip([false, true]) {
        assert_eq!((row["candidates"].as_u64(), row["pooled"].as_bool()), (Some(3), Some(pooled)), "{row}");
        assert!(row["within_5cm_5deg"].as_f64().unwrap() >= 0.7, "{row}");
    }
    let csv = std::fs::read_to_string(verified.join("queries.csv")).unwrap();
    let rows_of = |prefix: &str| -> Vec<Vec<&str>> {
        csv.lines().filter(|l| l.starts_with(prefix)).map(|l| l.split(',').collect()).collect()
    };
    let (best, pooled) = (rows_of("nso,1,3,false,false"), rows_of("nso,1,3,true,false"));
    assert_eq!((best.len(), pooled.len()), (10, 10));
    let matches = column("matches");
    for (b, p) in best.iter().zip(&pooled) {
        // The three frames' names, and at least the matches of the best one alone.
        assert_eq!(p[column("gallery")].split('+').count(), 3, "{p:?}");
        assert!(p[column("gallery")].contains(b[column("gallery")]), "{p:?} {b:?}");
        assert!(p[matches].parse::<u32>().unwrap() >= b[matches].parse::<u32>().unwrap(), "{p:?} {b:?}");
    }

    // Images without poses: model and random retrieval, estimates without errors.
    let list = tmp.path().join("queries.txt");
    let images: Vec<String> = [20, 21, 45]
        .iter()
        .map(|i| s(&scene.join(format!("data/frame-0000{i}.color.png"))).to_owned())
        .collect();
    std::fs::write(&list, images.join("\n")).unwrap();
    let unposed = path("unposed");
    let with_list = |extra: &[&str]| {
        let base =
            ["localize", s(&scene), "--query-images", s(&list), "--model", &model, "--out", s(&unposed)];
        boxoverlap(&[&base[..], &block, extra].concat())
    };
    let err = fails(&with_list(&[]));
    assert!(err.contains("no poses") && err.contains("time"), "{err}");
    let stdout = ok(&with_list(&["--baselines", "random"]));
    assert!(stdout.contains("3 queries (from") && stdout.contains("camera centre"), "{stdout}");
    let csv = std::fs::read_to_string(unposed.join("queries.csv")).unwrap();
    let rows: Vec<Vec<&str>> = csv.lines().skip(1).map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 2 * 3, "random and box, three queries each");
    assert!(rows.iter().all(|r| r[column("translation_error_m")].is_empty()), "no errors without poses");
    assert!(rows.iter().any(|r| !r[column("centre_x")].is_empty()), "some query gets a pose");
}

/// Checks every refined line of `queries.csv` against the unrefined line it started from: the
/// first refinement step goes to the train camera nearest to the first estimate (centre,
/// viewing direction within 30°), found here by brute force over the scene's poses. Returns
/// how many queries moved to another frame.
fn refinements_moved(csv: &str, scene: &Path) -> usize {
    let frames = scenes::readers::read_frame_folder(scene, None).unwrap().frames;
    let train: Vec<&scenes::Frame> =
        scenes::split::select_in(&frames, Split::Train, 5).into_iter().map(|(_, f)| f).collect();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let key = |r: &[&str]| {
        ["method", "k", "candidates", "pooled", "prescaled", "query"].map(|c| r[col(c)].to_owned())
    };
    let mut moved = 0;
    for refined in rows.iter().filter(|r| r[col("refined")] == "true") {
        let first = rows
            .iter()
            .find(|r| r[col("refined")] == "false" && key(r) == key(refined))
            .expect("the unrefined line");
        if first[col("centre_x")].is_empty() {
            // No first estimate: nothing to refine.
            assert_eq!((refined[col("gallery")], refined[col("refined_from")]), (first[col("gallery")], ""));
            continue;
        }
        let number = |name: &str| first[col(name)].parse::<f64>().unwrap();
        let centre = Vector3::new(number("centre_x"), number("centre_y"), number("centre_z"));
        let rotation = UnitQuaternion::from_quaternion(Quaternion::new(
            number("qw"),
            number("qx"),
            number("qy"),
            number("qz"),
        ));
        let view = rotation * Vector3::z();
        let distance = |f: &&scenes::Frame| (f.camera.world_from_camera.centre() - centre).norm();
        let nearest = train
            .iter()
            .filter(|f| {
                (f.camera.world_from_camera.rotation * Vector3::z()).dot(&view) >= 30f64.to_radians().cos()
            })
            .min_by(|a, b| distance(a).total_cmp(&distance(b)));
        if refined[col("refined_from")].is_empty() {
            // The first frame was the nearest, or PnP failed on the nearest: the first pose stays.
            assert_eq!(refined[col("centre_x")], first[col("centre_x")], "{refined:?}");
            assert_eq!(refined[col("gallery")], first[col("gallery")], "{refined:?}");
        } else {
            // The path starts at the first frame; the next one is the nearest to the first
            // estimate (a wrong first pose may look where no train camera looks: then nothing
            // moves).
            let path: Vec<&str> =
                refined[col("refined_from")].split('>').chain([refined[col("gallery")]]).collect();
            assert_eq!(path[0], first[col("gallery")], "{refined:?}");
            assert_eq!(Some(path[1]), nearest.map(|f| f.name.as_str()), "{refined:?}");
            assert!((1..path.len()).all(|i| !path[..i].contains(&path[i])), "no frame twice: {path:?}");
            moved += 1;
        }
    }
    moved
}

#[test]
fn bad_localize_inputs_are_clear_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let scene = tmp.path().join("scene");
    synth(&scene, 25, [64, 48]);
    let out = tmp.path().join("loc");
    let localize = |extra: &[&str]| {
        boxoverlap(&[&["localize", s(&scene), "--split-block", "5", "--out", s(&out)][..], extra].concat())
    };
    assert!(fails(&localize(&["--k", "0"])).contains("--k"));
    assert!(fails(&localize(&["--model", "runs/x"])).contains("NAME=CHECKPOINT"));
    assert!(fails(&localize(&["--query-split", "train"])).contains("differ"));
    // Ground truth that does not hold the queries names itself and the fix.
    let gt = tmp.path().join("gt");
    ok(&boxoverlap(&["overlap", s(&scene), "--split", "train", "--split-block", "5", "--out", s(&gt)]));
    let err = fails(&localize(&["--nso-gt", s(&gt)]));
    assert!(err.contains("nso.npy") && err.contains("--against"), "{err}");
    assert!(!out.join("summary.json").exists(), "nothing written on failure");
    // Weights that are not there, or not EfficientNet-Lite0's, are named.
    let missing = tmp.path().join("lite0.safetensors");
    let err = fails(&localize(&["--baselines", "imagenet", "--descriptor-weights", s(&missing)]));
    assert!(err.contains("lite0.safetensors"), "{err}");
    assert!(!out.join("summary.json").exists(), "nothing written on failure");
}

/// The `imagenet` baseline (the ImageNet EfficientNet-Lite0 descriptor, no training) ranks
/// by one symmetric score: it gets a row and its refined copy, no pre-scaled one, and the
/// views it retrieves overlap their queries far more than random ones do (true NSO_sym of
/// the picks, from the ground truth).
#[test]
fn the_imagenet_descriptor_retrieves_overlapping_views_without_training() {
    let tmp = tempfile::tempdir().unwrap();
    let (scene, gt, out) = (tmp.path().join("scene"), tmp.path().join("gt"), tmp.path().join("loc"));
    synth(&scene, 50, [256, 192]);
    let block = ["--split-block", "5"];
    let cross = [&["overlap", s(&scene), "--split", "test", "--against", "train"][..], &block].concat();
    ok(&boxoverlap(&[&cross[..], &["--points", "2000", "--out", s(&gt)]].concat()));
    let args =
        [&["localize", s(&scene), "--baselines", "random,imagenet", "--seed", "3"][..], &block].concat();
    let stdout = ok(&boxoverlap(&[&args[..], &["--refine", "--prescale", "--out", s(&out)]].concat()));
    assert!(stdout.contains("imagenet"), "{stdout}");
    let rows: Vec<serde_json::Value> =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    let imagenet: Vec<_> = rows.iter().filter(|r| r["method"] == "imagenet").collect();
    assert_eq!(imagenet.len(), 2, "a row and its refined copy, no pre-scaled one: {rows:?}");
    assert!(imagenet.iter().all(|r| r["prescaled"] == false));

    let truth: std::collections::HashMap<(String, String), f64> =
        scenes::pairs::read_pair_csv(&gt.join("pairs.csv"))
            .unwrap()
            .into_iter()
            .map(|p| ((p.name_a, p.name_b), 0.5 * (p.nso_ab + p.nso_ba)))
            .collect();
    let csv = std::fs::read_to_string(out.join("queries.csv")).unwrap();
    let mean_overlap = |method: &str| -> f64 {
        let picks: Vec<f64> = csv
            .lines()
            .map(|l| l.split(',').collect::<Vec<_>>())
            .filter(|f| f[0] == method && f[5] == "false")
            .map(|f| {
                let (q, g) = (f[6].to_owned(), f[7].to_owned());
                truth.get(&(q.clone(), g.clone())).or_else(|| truth.get(&(g, q))).copied().unwrap()
            })
            .collect();
        assert_eq!(picks.len(), 10, "{method}: one pick per query");
        picks.iter().sum::<f64>() / picks.len() as f64
    };
    let (by_descriptor, by_chance) = (mean_overlap("imagenet"), mean_overlap("random"));
    // The best each query could pick: its largest NSO_sym with any gallery frame (the
    // queries come first in an `--against` ground truth's pairs).
    let mut best: std::collections::HashMap<&str, f64> = std::collections::HashMap::new();
    for ((query, _), &o) in &truth {
        let entry = best.entry(query.as_str()).or_insert(0.0);
        *entry = entry.max(o);
    }
    assert_eq!(best.len(), 10);
    let ceiling = best.values().sum::<f64>() / best.len() as f64;
    // Measured: 0.150 against 0.098 (a weak scene for appearance: 30 gallery views of
    // repeated textures); a descriptor of untrained weights sits at chance.
    assert!(
        by_descriptor > by_chance + 0.03 && by_descriptor <= ceiling,
        "mean NSO_sym of the picks: imagenet {by_descriptor}, random {by_chance}, best possible {ceiling}"
    );
}
