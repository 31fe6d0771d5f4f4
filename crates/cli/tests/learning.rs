//! train → eval → embed → query → scale through the binary on a tiny synthetic scene, and
//! the errors a user meets on the way.

mod common;

use std::path::{Path, PathBuf};

use common::{boxoverlap, fails, ok, s, synth};

#[test]
fn train_eval_embed_query_scale() {
    let tmp = tempfile::tempdir().unwrap();
    let (scene, gt, run) = (tmp.path().join("scene"), tmp.path().join("gt"), tmp.path().join("run"));
    synth(&scene, 12, [64, 48]);
    ok(&boxoverlap(&["overlap", s(&scene), "--points", "500", "--out", s(&gt)]));
    let small = ["--backbone", "small", "--input", "32x48", "--batch", "6", "--group", "3", "--dim", "8"];
    let train = |extra: &[&str]| {
        let mut args = vec!["train", s(&scene), "--train-gt", s(&gt), "--val-gt", s(&gt), "--out", s(&run)];
        args.extend_from_slice(&small);
        args.extend_from_slice(extra);
        boxoverlap(&args)
    };
    ok(&train(&["--steps", "4", "--val-every", "2"]));
    for f in [
        "last/model.safetensors",
        "last/optimizer.safetensors",
        "last/state.json",
        "best/config.json",
        "curves.csv",
        "curves.png",
        "curves.svg",
    ] {
        assert!(run.join(f).exists(), "{f}");
    }
    // The same folder again without --resume is refused; with it, training goes on.
    assert!(fails(&train(&["--steps", "6", "--val-every", "2"])).contains("--resume"));
    ok(&train(&["--steps", "6", "--val-every", "2", "--resume"]));
    // `average` of a run's kept checkpoints: last/ is step 4, as step-000004/, so it counts once.
    let kept = tmp.path().join("kept");
    let keep = ["--steps", "4", "--val-every", "2", "--keep-every", "2"];
    ok(&boxoverlap(
        &[&["train", s(&scene), "--train-gt", s(&gt), "--out", s(&kept)], &small[..], &keep[..]].concat(),
    ));
    let averaged = tmp.path().join("averaged");
    let said = ok(&boxoverlap(&["average", "--run", s(&kept), "--from-step", "2", "--out", s(&averaged)]));
    assert!(said.contains("averaged 2 checkpoints") && said.contains("step-000004"), "{said}");
    let (last, step4) = (kept.join("last"), kept.join("step-000004"));
    let err = fails(&boxoverlap(&["average", s(&last), s(&step4), "--out", s(&tmp.path().join("twice"))]));
    assert!(err.contains("same weights"), "{err}");
    assert!(fails(&boxoverlap(&["average", "--out", s(&tmp.path().join("none"))])).contains("required"));
    let curves = std::fs::read_to_string(run.join("curves.csv")).unwrap();
    assert_eq!(curves.lines().count(), 1 + 3, "{curves}");
    assert!(curves.starts_with("step,") && curves.lines().next().unwrap().ends_with(",val_retrieval"));
    // Validation on the training frames has no query to score retrieval with.
    let err = fails(&boxoverlap(
        &[
            &["train", s(&scene), "--train-gt", s(&gt), "--val-gt", s(&gt), "--select", "retrieval"],
            &small[..],
            &["--steps", "2", "--out", s(&tmp.path().join("by-retrieval"))],
        ]
        .concat(),
    ));
    assert!(err.contains("retrieval needs validation frames"), "{err}");

    // A checkpoint as the authors released theirs: a legacy (pre-zip) pickle that nests the
    // state dict beside the epoch, DataParallel `module.` names and the `layer0` stem
    // spelling. `--weights` converts it through the project's Python and loads every tensor.
    let released = tmp.path().join("released.pth.tar");
    let python = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.venv/bin/python");
    let script = "import sys, torch\nfrom safetensors.torch import load_file\n\
        stem = lambda k: k.replace('encoder.conv1.', 'encoder.layer0.0.').replace('encoder.bn1.', 'encoder.layer0.1.')\n\
        sd = {'module.' + stem(k): v for k, v in load_file(sys.argv[1]).items()}\n\
        torch.save({'state_dict': sd, 'epoch': 3}, sys.argv[2], _use_new_zipfile_serialization=False)\n";
    let made = std::process::Command::new(&python)
        .args(["-c", script, s(&run.join("last/model.safetensors")), s(&released)])
        .output()
        .expect("the project's Python runs (scripts/setup-libtorch.sh)");
    assert!(made.status.success(), "{}", String::from_utf8_lossy(&made.stderr));
    let warm = tmp.path().join("warm");
    let mut args = vec!["train", s(&scene), "--train-gt", s(&gt), "--out", s(&warm), "--steps", "1"];
    args.extend_from_slice(&small);
    args.extend_from_slice(&["--weights", s(&released)]);
    let out = boxoverlap(&args);
    let log = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{log}");
    assert!(log.contains("released.pth.tar") && log.contains("initial-weights.safetensors"), "{log}");
    assert!(log.contains("initial weights:") && !log.contains("missing from the file"), "{log}");
    let err = fails(&boxoverlap(&[&args[..args.len() - 1], &[s(&scene.join("synth.json"))]].concat()));
    assert!(err.contains("synth.json") && err.contains("converting it failed"), "{err}");

    let table = ok(&boxoverlap(&[
        "eval",
        s(&scene),
        "--model",
        s(&run.join("best")),
        "--model",
        s(&averaged),
        "--gt",
        s(&gt),
        "--cache",
        s(&tmp.path().join("cache")),
        "--json",
        s(&tmp.path().join("eval.json")),
        "--predictions",
        s(&tmp.path().join("predictions.csv")),
        "--scale",
    ]));
    assert!(
        table.contains("NSO_sym") && table.contains("constant") && table.contains("small box D=8"),
        "{table}"
    );
    assert_clear_pairs_match_a_brute_force_count(&gt.join("pairs.csv"), &tmp.path().join("eval.json"));
    assert_predictions_reproduce_the_table(
        &gt.join("pairs.csv"),
        &tmp.path().join("predictions.csv"),
        &tmp.path().join("eval.json"),
    );
    // top-1 retrieval: ranking by the truth is the ceiling; the constant cannot rank.
    let nso_row = table.lines().find(|l| l.contains("NSO_sym")).unwrap();
    assert!(table.contains("top-1") && nso_row.trim_end_matches(['│', ' ']).ends_with("100.0%"), "{table}");
    assert!(table.lines().find(|l| l.contains("constant")).unwrap().contains('—'), "{table}");
    // NAME=CHECKPOINT: the rows of one name get their mean ± sd, with each run's step.
    let seeds_json = tmp.path().join("seeds.json");
    let named = |m: &Path| format!("two={}", m.display());
    let (best_named, averaged_named) = (named(&run.join("best")), named(&averaged));
    let table = ok(&boxoverlap(&[
        "eval",
        s(&scene),
        "--model",
        &best_named,
        "--model",
        &averaged_named,
        "--gt",
        s(&gt),
        "--cache",
        s(&tmp.path().join("cache")),
        "--json",
        s(&seeds_json),
        "--scale",
    ]));
    assert!(table.contains("over the runs of each NAME") && table.contains(" ± "), "{table}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&seeds_json).unwrap()).unwrap();
    let (rows, seeds) = (json["rows"].as_array().unwrap(), &json["seeds"][0]);
    // The record names its ground truth by content, as a model names the one it learnt from.
    let trained: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("best/config.json")).unwrap()).unwrap();
    assert_eq!(json["gt_hash"], trained["training"]["data_hash"], "{json}");
    assert_eq!(json["gt_hash"].as_str().map(str::len), Some(16));
    let l1: Vec<f64> = rows[..2].iter().map(|r| r["l1"].as_f64().unwrap()).collect();
    let (mean, sd) = ((l1[0] + l1[1]) / 2.0, (l1[0] - l1[1]).abs() / 2f64.sqrt());
    assert_eq!(seeds["name"], "two");
    assert!((seeds["l1"]["mean"].as_f64().unwrap() - mean).abs() < 1e-12, "{seeds}");
    assert!((seeds["l1"]["sd"].as_f64().unwrap() - sd).abs() < 1e-12, "{seeds}");
    assert!(seeds["steps"][0].as_u64().is_some() && seeds["scale"]["runs"] == 2, "{seeds}");
    // The same two runs evaluated one call each, then pooled: the same rows over seeds.
    let mut alone = Vec::new();
    for (i, model) in [&best_named, &averaged_named].into_iter().enumerate() {
        let record = tmp.path().join(format!("alone-{i}.json"));
        let cache = tmp.path().join("cache");
        ok(&boxoverlap(&[
            "eval",
            s(&scene),
            "--model",
            model,
            "--gt",
            s(&gt),
            "--cache",
            s(&cache),
            "--json",
            s(&record),
            "--scale",
        ]));
        alone.push(record);
    }
    let pooled_json = tmp.path().join("pooled.json");
    let pooled = ok(&boxoverlap(&["eval", "--pool", s(&alone[0]), s(&alone[1]), "--json", s(&pooled_json)]));
    let own = table.lines().skip_while(|l| !l.contains("over the runs of each NAME"));
    assert_eq!(pooled.lines().collect::<Vec<_>>(), own.collect::<Vec<_>>(), "{pooled}\n{table}");
    let pooled_json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&pooled_json).unwrap()).unwrap();
    assert_eq!(pooled_json["seeds"], json["seeds"], "{pooled_json}");
    assert_eq!(pooled_json["gt_hash"], json["gt_hash"]);
    // A record pooled with one of its own runs again holds two runs of `two`: refused.
    let refused = boxoverlap(&["eval", "--pool", s(&seeds_json)]);
    assert!(!refused.status.success(), "pooled a record of two runs");
    let message = String::from_utf8_lossy(&refused.stderr);
    assert!(message.contains("seeds.json") && message.contains("two holds 2 runs"), "{message}");

    let gallery = tmp.path().join("gallery");
    let best = run.join("best");
    let embed = |extra: &[&str]| {
        let mut args = vec!["embed", "--model", s(&best), "--scene", s(&scene), "--out", s(&gallery)];
        args.extend_from_slice(extra);
        boxoverlap(&args)
    };
    ok(&embed(&[]));
    let again = ok(&embed(&[]));
    assert!(again.contains("12 images (0 new, 0 changed and embedded again, 12 unchanged)"), "{again}");
    // A changed image file is embedded again (its stamp differs), then the restored one too.
    let five = scene.join("data/frame-000005.color.png");
    let original = std::fs::read(&five).unwrap();
    std::fs::copy(scene.join("data/frame-000006.color.png"), &five).unwrap();
    let changed = ok(&embed(&[]));
    assert!(changed.contains("12 images (0 new, 1 changed and embedded again, 11 unchanged)"), "{changed}");
    let held = boxes::Gallery::read(&gallery).unwrap();
    let row = |name: &str| held.names().iter().position(|n| n == name).unwrap();
    let (five_box, six_box) =
        (held.box_at(row("frame-000005")).unwrap(), held.box_at(row("frame-000006")).unwrap());
    let corners = |b: &boxes::BoxEmbedding| [b.lower(), b.upper()].concat();
    let gap =
        corners(&five_box).iter().zip(corners(&six_box)).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    assert!(gap < 1e-4, "frame 5 now holds frame 6's pixels, so its box: {gap}");
    std::fs::write(&five, original).unwrap();
    assert!(ok(&embed(&[])).contains("1 changed and embedded again"));
    let image = scene.join("data/frame-000003.color.png");
    let query = |model: &Path, extra: &[&str]| {
        let base = ["query", s(&image), "--model", s(model), "--gallery", s(&gallery)];
        boxoverlap(&[&base[..], extra].concat())
    };
    let results = ok(&query(
        &best,
        &["-k", "3", "--plot", s(&tmp.path().join("fig4")), "--gallery-images", s(&scene), "--gt", s(&gt)],
    ));
    assert!(results.contains("frame-000003"), "the query's own frame is in the gallery: {results}");
    // Fig. 4: the map holds every gallery image (fewer than --plot-count) and the query; the
    // grid shows true values, since the query is a frame of the ground truth.
    let map = std::fs::read_to_string(tmp.path().join("fig4/enclosure_concentration.svg")).unwrap();
    assert_eq!(map.matches("<image").count(), 12 + 1, "12 gallery frames and the query");
    let grid = std::fs::read_to_string(tmp.path().join("fig4/relations.svg")).unwrap();
    assert!(grid.contains("true e ") && grid.contains("n = "), "true values in the grid");
    for png in ["enclosure_concentration.png", "relations.png"] {
        image::open(tmp.path().join("fig4").join(png)).unwrap();
    }
    assert!(fails(&query(&best, &["-k", "0"])).contains("-k"));
    let scale = ok(&boxoverlap(&["scale", s(&image), s(&image), "--model", s(&run.join("best"))]));
    assert!(scale.contains("1.000"), "an image is at scale 1 to itself: {scale}");

    // A gallery made by another checkpoint is refused, and nothing is overwritten.
    let other = tmp.path().join("other");
    let mut args =
        vec!["train", s(&scene), "--train-gt", s(&gt), "--out", s(&other), "--steps", "1", "--seed", "9"];
    args.extend_from_slice(&small);
    ok(&boxoverlap(&args));
    let before = std::fs::read(gallery.join("gallery.json")).unwrap();
    let err = fails(&boxoverlap(&[
        "embed",
        "--model",
        s(&other.join("last")),
        "--scene",
        s(&scene),
        "--out",
        s(&gallery),
    ]));
    assert!(err.contains("gallery.json") && err.contains("checkpoint"), "{err}");
    assert_eq!(std::fs::read(gallery.join("gallery.json")).unwrap(), before);
    let err = fails(&query(&other.join("last"), &[]));
    assert!(err.contains("checkpoint"), "{err}");

    // An image that does not decode names the file.
    let broken = tmp.path().join("broken.png");
    std::fs::write(&broken, b"not a png").unwrap();
    let err = fails(&boxoverlap(&["scale", s(&broken), s(&image), "--model", s(&run.join("best"))]));
    assert!(err.contains("broken.png"), "{err}");
}

#[test]
fn bad_training_inputs_fail_before_training() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let missing = boxoverlap(&[
        "train",
        "--train-gt",
        s(&tmp.path().join("nope")),
        "--out",
        s(&out),
        "--backbone",
        "small",
    ]);
    assert!(fails(&missing).contains("nope"));
    let err = fails(&boxoverlap(&["train", "--train-gt", "x", "--out", s(&out), "--backbone", "alexnet"]));
    assert!(err.contains("unknown backbone") && err.contains("resnet18"), "{err}");
    let err = fails(&boxoverlap(&["eval", "--model", s(&tmp.path().join("no-model")), "--gt", "x"]));
    assert!(err.contains("x") || err.contains("no-model"), "{err}");
    assert!(!out.exists(), "nothing written");
}

#[test]
fn two_scenes_train_together_with_their_cross_pairs_as_zero_overlap() {
    let tmp = tempfile::tempdir().unwrap();
    let (kitchen, rooms) = (tmp.path().join("kitchen"), tmp.path().join("rooms"));
    synth(&kitchen, 6, [64, 48]);
    synth(&rooms, 4, [64, 48]);
    let (gt_kitchen, gt_rooms) = (tmp.path().join("gt-kitchen"), tmp.path().join("gt-rooms"));
    ok(&boxoverlap(&["overlap", s(&kitchen), "--points", "300", "--out", s(&gt_kitchen)]));
    ok(&boxoverlap(&["overlap", s(&rooms), "--points", "300", "--out", s(&gt_rooms)]));
    let small = ["--backbone", "small", "--input", "32x48", "--batch", "6", "--group", "3", "--dim", "8"];
    let train = |extra: &[&str]| {
        let mut args = vec!["train", s(&kitchen), "--train-gt", s(&gt_kitchen), "--train-gt", s(&gt_rooms)];
        args.extend_from_slice(&small);
        args.extend_from_slice(extra);
        boxoverlap(&args)
    };
    // The second set's scene is the one its overlap.json names.
    let run = train(&["--steps", "2", "--out", s(&tmp.path().join("run"))]);
    let log = String::from_utf8_lossy(&run.stderr).into_owned();
    assert!(run.status.success(), "{log}");
    // 6·5 + 4·3 pairs within the scenes and 2·6·4 between them (exactly 0).
    assert!(log.contains("on 10 frames, 90 labelled directed pairs"), "{log}");
    assert!(log.contains("training sets:") && log.contains("4 frames of"), "{log}");
    assert!(tmp.path().join("run/last/model.safetensors").exists());
    // Scenes given explicitly must be one fewer than the ground truths.
    let err = fails(&train(&[
        "--train-scene",
        s(&rooms),
        "--train-scene",
        s(&kitchen),
        "--steps",
        "1",
        "--out",
        s(&tmp.path().join("x")),
    ]));
    assert!(err.contains("2 --train-scene for 2 --train-gt"), "{err}");
    // Validation on both scenes: their pairs (all 15 and 6 here, fewer than --val-pairs) pool
    // into the one score that picks best/, and their frames into one retrieval mean.
    let val_pairs = |run: &Path| -> serde_json::Value {
        let config: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(run.join("last/config.json")).unwrap()).unwrap();
        config["metrics"]["pairs"].clone()
    };
    let one = tmp.path().join("val-one");
    ok(&train(&["--val-gt", s(&gt_kitchen), "--steps", "1", "--out", s(&one)]));
    assert_eq!(val_pairs(&one), 15);
    let both = tmp.path().join("val-both");
    ok(&train(&["--val-gt", s(&gt_kitchen), "--val-gt", s(&gt_rooms), "--steps", "1", "--out", s(&both)]));
    assert_eq!(val_pairs(&both), 15 + 6);
    let err = fails(&train(&[
        "--val-gt",
        s(&gt_kitchen),
        "--val-scene",
        s(&rooms),
        "--steps",
        "1",
        "--out",
        s(&tmp.path().join("y")),
    ]));
    assert!(err.contains("1 --val-scene for 1 --val-gt"), "{err}");
}

/// Two steps of a small model on `gt` of `scene` into `out`.
fn two_small_steps(scene: &Path, gt: &Path, out: &Path, extra: &[&str]) -> (std::process::Output, PathBuf) {
    let small = ["--backbone", "small", "--input", "32x48", "--batch", "6", "--group", "3", "--dim", "8"];
    let mut args = vec!["train", s(scene), "--train-gt", s(gt), "--steps", "2", "--out", s(out)];
    args.extend_from_slice(&small);
    args.extend_from_slice(extra);
    (boxoverlap(&args), out.to_owned())
}

/// The training state a run's `last/` checkpoint records.
fn last_state(run: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(run.join("last/state.json")).unwrap()).unwrap()
}

#[test]
fn crops_train_from_the_grids_of_overlap_and_are_refused_without_them() {
    let tmp = tempfile::tempdir().unwrap();
    let (scene, gt, plain) = (tmp.path().join("scene"), tmp.path().join("gt"), tmp.path().join("plain"));
    synth(&scene, 8, [64, 48]);
    let log =
        ok(&boxoverlap(&["overlap", s(&scene), "--points", "300", "--crop-grid", "8x10", "--out", s(&gt)]));
    assert!(log.contains("crop grids (8×10 cells)"), "{log}");
    assert!(gt.join("crops.safetensors").exists() && !gt.join("overlap.partial.jsonl").exists());
    ok(&boxoverlap(&["overlap", s(&scene), "--points", "300", "--out", s(&plain)]));
    let train =
        |gt: &Path, out: &str, extra: &[&str]| two_small_steps(&scene, gt, &tmp.path().join(out), extra);
    let config = |run: &Path| last_state(run)["config"]["crops"].clone();
    // Grids beside the ground truth: crops by default, 42% of the box model's images (a
    // quarter of the vector model's), 2× zooms at most.
    let (out, run) = train(&gt, "default", &[]);
    assert!(out.status.success(), "{}", common::stderr(&out));
    assert_eq!(config(&run), serde_json::json!({"share": 0.42, "min_rows": 4}));
    let (out, run) = train(&gt, "vector", &["--head", "vector"]);
    assert!(out.status.success(), "{}", common::stderr(&out));
    assert_eq!(config(&run), serde_json::json!({"share": 0.25, "min_rows": 4}));
    let (out, run) = train(&gt, "more", &["--crops", "0.75", "--crop-rows", "6"]);
    assert!(out.status.success(), "{}", common::stderr(&out));
    assert_eq!(config(&run), serde_json::json!({"share": 0.75, "min_rows": 6}));
    let (out, run) = train(&gt, "off", &["--crops", "0"]);
    assert!(out.status.success(), "{}", common::stderr(&out));
    assert!(config(&run).is_null(), "--crops 0: a plain run");
    // The geometric scale target, with crops: the scales of the training pairs are computed
    // first, and the run records its target; without the scale term it is refused at once.
    let geometric = ["--scale-weight", "0.05", "--scale-target", "geometric", "--crops", "0.5"];
    let (out, run) = train(&gt, "geometric", &geometric);
    let log = common::stderr(&out);
    assert!(out.status.success() && log.contains("geometric scales of"), "{log}");
    assert_eq!(last_state(&run)["config"]["scale_target"], "geometric");
    let (out, run) = train(&gt, "unweighted", &["--scale-target", "geometric", "--scale-weight", "0"]);
    let err = fails(&out);
    assert!(err.contains("--scale-weight"), "{err}");
    assert!(!run.exists(), "nothing written");
    // No grids: a plain run by default, and --crops says what to compute.
    let (out, run) = train(&plain, "none", &[]);
    assert!(out.status.success() && config(&run).is_null(), "{}", common::stderr(&out));
    let (out, run) = train(&plain, "asked", &["--crops", "0.5"]);
    let err = fails(&out);
    assert!(err.contains("--crop-grid") && err.contains(s(&plain)), "{err}");
    assert!(!run.exists(), "nothing written");
    let err = fails(&boxoverlap(&[
        "overlap",
        s(&scene),
        "--crop-grid",
        "8x10",
        "--shard",
        "0/2",
        "--out",
        s(&run),
    ]));
    assert!(err.contains("--shard"), "{err}");
    let err = fails(&boxoverlap(&["overlap", s(&scene), "--crop-grid", "8by10", "--out", s(&run)]));
    assert!(err.contains("ROWSxCOLS"), "{err}");
}

/// `bench train` runs both trainers and splits each step into the same four phases, which
/// add up (to the printed precision) to the step time each side's images/s implies.
#[test]
fn bench_train_times_the_phases_of_both_trainers() {
    let out = ok(&boxoverlap(&[
        "bench",
        "train",
        "--backbone",
        "small",
        "--input",
        "32x40",
        "--batch",
        "8",
        "--steps",
        "3",
        "--warmup",
        "1",
        "--rounds",
        "1",
        "--threads",
        "1",
    ]));
    let cells = |row: &str| -> Vec<String> {
        let line =
            out.lines().find(|l| l.contains(row)).unwrap_or_else(|| panic!("no row `{row}` in\n{out}"));
        line.split(['│', '┆']).map(|c| c.trim().to_owned()).filter(|c| !c.is_empty()).collect()
    };
    let number = |c: &str| -> f64 { c.parse().unwrap_or_else(|_| panic!("`{c}` in\n{out}")) };
    let rates = [number(&cells("PyTorch 2.15")[5]), number(&cells("boxoverlap (tch)")[5])];
    let mut sums = [0.0; 2];
    for phase in ["forward", "loss", "backward", "optimizer (zero_grad + Adam)"] {
        let row = cells(phase);
        for side in 0..2 {
            let ms = number(&row[1 + side]);
            assert!(ms >= 0.0, "{phase}: {ms}");
            sums[side] += ms;
        }
        assert!((number(&row[3]) - (number(&row[2]) - number(&row[1]))).abs() < 0.11, "{row:?}");
    }
    let total = cells("sum");
    for side in 0..2 {
        assert!((number(&total[1 + side]) - sums[side]).abs() < 0.21, "{total:?}");
        // The phases cover the step: 8 images per step at the printed rate.
        let step_ms = 1000.0 * 8.0 / rates[side];
        assert!(
            sums[side] <= step_ms * 1.05 + 0.2 && sums[side] >= step_ms * 0.8 - 0.2,
            "{sums:?} vs {step_ms}"
        );
    }
}

/// The 12-frame scene has fewer pairs than `eval` samples, so it scores them all: the clear
/// pairs per true relation in its JSON must be those whose relation no move of both overlaps
/// by up to 0.0499 changes, counted here by trying such moves on a grid.
fn assert_clear_pairs_match_a_brute_force_count(pairs_csv: &Path, eval_json: &Path) {
    let thresholds = boxes::RelationThresholds::default();
    let mut want = [0usize; 5];
    for line in std::fs::read_to_string(pairs_csv).unwrap().lines().skip(1) {
        let field: Vec<f32> = line.split(',').skip(2).take(2).map(|v| v.parse().unwrap()).collect();
        let relation = thresholds.classify(field[0], field[1]);
        let step = |k: i32| 0.0499 * (k as f32 / 10.0 - 1.0);
        let stays = (0..=20).all(|a| {
            (0..=20).all(|b| thresholds.classify(field[0] + step(a), field[1] + step(b)) == relation)
        });
        if stays {
            want[relation.index()] += 1;
        }
    }
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(eval_json).unwrap()).unwrap();
    let relations = &json["rows"][0]["relations"];
    let clear: [[usize; 5]; 5] = serde_json::from_value(relations["clear"].clone()).unwrap();
    let counts: [[usize; 5]; 5] = serde_json::from_value(relations["counts"].clone()).unwrap();
    assert_eq!(clear.map(|row| row.iter().sum::<usize>()), want, "{relations}");
    assert!(want.iter().sum::<usize>() > 0, "some pair is clear");
    for (c, all) in clear.iter().zip(&counts) {
        assert!(c.iter().zip(all).all(|(c, a)| c <= a), "{relations}");
    }
}

/// Every number of `eval`'s table, recomputed from its `--predictions` CSV: the true overlaps
/// are the ground truth's, and L1, Acc<0.1, the relation counts, their mean errors and the
/// scale table's pair count follow from the predicted columns.
fn assert_predictions_reproduce_the_table(pairs_csv: &Path, predictions_csv: &Path, eval_json: &Path) {
    let thresholds = boxes::RelationThresholds::default();
    let mut truth = std::collections::HashMap::new();
    for line in std::fs::read_to_string(pairs_csv).unwrap().lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let (ab, ba): (f32, f32) = (f[2].parse().unwrap(), f[3].parse().unwrap());
        truth.insert((f[0].to_owned(), f[1].to_owned()), [ab, ba]);
        truth.insert((f[1].to_owned(), f[0].to_owned()), [ba, ab]);
    }
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(eval_json).unwrap()).unwrap();
    let mut reader = csv::Reader::from_path(predictions_csv).unwrap();
    let lines: Vec<csv::StringRecord> = reader.records().map(Result::unwrap).collect();
    let models: Vec<&serde_json::Value> =
        json["rows"].as_array().unwrap().iter().filter(|r| r["relations"].is_object()).collect();
    assert_eq!(models.len(), 2, "two box models");
    let number = |v: &str| v.parse::<f64>().unwrap();
    for (k, row) in models.iter().enumerate() {
        let mine: Vec<&csv::StringRecord> =
            lines.iter().filter(|l| &l[0] == row["name"].as_str().unwrap()).collect();
        assert_eq!(mine.len() as u64, row["pairs"].as_u64().unwrap(), "one line per pair");
        let (mut l1, mut within, mut scaled) = (0.0, 0usize, 0u64);
        let mut counts = [[0usize; 5]; 5];
        let mut errors = [[0.0f64; 2]; 5];
        for l in &mine {
            let want = truth[&(l[1].to_owned(), l[2].to_owned())];
            let (t, p) = ([number(&l[3]), number(&l[4])], [number(&l[5]), number(&l[6])]);
            assert!((t[0] - f64::from(want[0])).abs() < 1e-6 && (t[1] - f64::from(want[1])).abs() < 1e-6);
            l1 += (p[0] - t[0]).abs() + (p[1] - t[1]).abs();
            within += (0..2).filter(|&d| (p[d] - t[d]).abs() < 0.1).count();
            let classify = |v: [f64; 2]| thresholds.classify(v[0] as f32, v[1] as f32);
            let (tr, pr) = (classify(t), classify(p));
            assert_eq!((&l[7], &l[8]), (tr.name(), pr.name()));
            assert!((number(&l[9]) - f64::from(thresholds.margin(t[0] as f32, t[1] as f32))).abs() < 1e-6);
            counts[tr.index()][pr.index()] += 1;
            errors[tr.index()][0] += p[0] - t[0];
            errors[tr.index()][1] += p[1] - t[1];
            if !l[10].is_empty() {
                scaled += 1;
                assert!(t[0] >= 0.1 && t[1] >= 0.1, "a scale only where both directions share 0.1");
            }
            assert!((number(&l[11]) - (p[1] / p[0]).sqrt()).abs() < 1e-4, "predicted scale");
        }
        let n = mine.len() as f64;
        assert!((l1 / n - row["l1"].as_f64().unwrap()).abs() < 1e-4, "L1 {} ≠ {}", l1 / n, row["l1"]);
        assert!((within as f64 / (2.0 * n) - row["acc_01"].as_f64().unwrap()).abs() < 1e-9, "Acc<0.1");
        let relations = &row["relations"];
        assert_eq!(counts, serde_json::from_value::<[[usize; 5]; 5]>(relations["counts"].clone()).unwrap());
        let sums: [[f64; 2]; 5] = serde_json::from_value(relations["errors"].clone()).unwrap();
        for (got, want) in sums.iter().flatten().zip(errors.iter().flatten()) {
            assert!((got - want).abs() < 1e-4, "error sums {sums:?} against the CSV's {errors:?}");
        }
        assert_eq!(json["scale"][k]["pairs"].as_u64().unwrap(), scaled, "the scale table's pairs");
    }
}

/// `overlap --split train` keeps what `train` reads with the ground truth (crop grids and
/// scales.csv), a training run that reads the stored scales is the very run that computes
/// them, and train's defaults are the recipe, per head.
#[test]
fn a_training_split_keeps_its_crop_grids_and_scales_and_train_defaults_to_the_recipe() {
    let tmp = tempfile::tempdir().unwrap();
    let (scene, gt) = (tmp.path().join("scene"), tmp.path().join("gt"));
    synth(&scene, 10, [80, 64]);
    let overlap = |extra: &[&str]| {
        let mut args = vec!["overlap", s(&scene), "--split", "train", "--points", "300", "--out", s(&gt)];
        args.extend_from_slice(extra);
        ok(&boxoverlap(&args))
    };
    let log = overlap(&[]);
    assert!(log.contains("crop grids (16×20 cells)") && log.contains("geometric scales of"), "{log}");
    let text = std::fs::read_to_string(gt.join("scales.csv")).unwrap();
    assert!(text.starts_with("name_a,name_b,scale_ab,scale_ba\n") && text.lines().count() > 1, "{text}");
    // Asked for nothing, a rerun leaves none of the earlier run's extras to be read as its own.
    let log = overlap(&["--no-crop-grid", "--no-scales"]);
    assert!(!log.contains("crop grids") && !log.contains("geometric scales"), "{log}");
    assert!(!gt.join("crops.safetensors").exists() && !gt.join("scales.csv").exists());
    // Other splits get them on request only.
    let val = tmp.path().join("val");
    let log = ok(&boxoverlap(&["overlap", s(&scene), "--points", "300", "--scales", "--out", s(&val)]));
    assert!(!val.join("crops.safetensors").exists() && val.join("scales.csv").exists(), "{log}");
    overlap(&[]);

    let train =
        |gt: &Path, out: &str, extra: &[&str]| two_small_steps(&scene, gt, &tmp.path().join(out), extra);
    let (out, stored) = train(&gt, "stored", &[]);
    let log = common::stderr(&out);
    assert!(out.status.success() && !log.contains("geometric scales of"), "read, not computed: {log}");
    let config = last_state(&stored)["config"].clone();
    for (key, value) in [
        ("scale_weight", serde_json::json!(0.05)),
        ("scale_target", serde_json::json!("geometric")),
        ("anneal", serde_json::json!(0.25)),
        ("decay_every", serde_json::json!(360)),
        ("decay", serde_json::json!(0.95)),
    ] {
        assert_eq!(config[key], value, "{key} in {config}");
    }
    assert_eq!(config["adam"]["weight_decay"], serde_json::json!(0.5), "{config}");
    // The same ground truth without its scales.csv: computed, and the same weights, bit for bit.
    let bare = tmp.path().join("bare");
    common::copy_tree(&gt, &bare);
    std::fs::remove_file(bare.join("scales.csv")).unwrap();
    let (out, computed) = train(&bare, "computed", &[]);
    let log = common::stderr(&out);
    assert!(out.status.success() && log.contains("geometric scales of"), "{log}");
    let weights = |run: &Path| std::fs::read(run.join("last/model.safetensors")).unwrap();
    assert!(weights(&stored) == weights(&computed), "stored and computed scales train the same model");
    // The vector baseline keeps its own settings; the old schedule is a flag away.
    let (out, vector) = train(&gt, "vector", &["--head", "vector", "--decay-per-epoch"]);
    assert!(out.status.success(), "{}", common::stderr(&out));
    let config = last_state(&vector)["config"].clone();
    assert!(config.get("scale_weight").is_none() && config.get("anneal").is_none(), "{config}");
    assert!(config.get("decay_every").is_none() && config["adam"]["weight_decay"] == 0.0, "{config}");
    // eval --scale reads them too: the same scale table as computing them.
    let scale_table = |gt: &Path| {
        let json = tmp.path().join(format!("{}.json", gt.file_name().unwrap().to_string_lossy()));
        let cache = tmp.path().join("eval-cache");
        let model = stored.join("last");
        ok(&boxoverlap(&[
            "eval",
            s(&scene),
            "--model",
            s(&model),
            "--gt",
            s(gt),
            "--scale",
            "--cache",
            s(&cache),
            "--json",
            s(&json),
        ]));
        let value: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
        value["scale"].clone()
    };
    let (read, computed) = (scale_table(&gt), scale_table(&bare));
    assert!(read == computed && read[0]["pairs"].as_u64() > Some(0), "{read} / {computed}");
    // A scales.csv that is not this ground truth's is refused, naming it.
    std::fs::write(gt.join("scales.csv"), "name_a,name_b,scale_ab,scale_ba\n").unwrap();
    let (out, run) = train(&gt, "stale", &[]);
    let err = fails(&out);
    assert!(err.contains("scales.csv") && err.contains("lists no scale"), "{err}");
    assert!(!run.join("last").exists(), "no checkpoint");
    std::fs::write(gt.join("scales.csv"), "name_a,name_b,scale_ab,scale_ba\nframe-000000,frame-000001,x,1\n")
        .unwrap();
    let err = fails(&train(&gt, "corrupt", &[]).0);
    assert!(err.contains("scales.csv:2:") && err.contains("`x`"), "{err}");
    let err = fails(&boxoverlap(&[
        "eval",
        s(&scene),
        "--model",
        s(&stored.join("last")),
        "--gt",
        s(&gt),
        "--scale",
        "--cache",
        s(&tmp.path().join("eval-cache")),
    ]));
    assert!(err.contains("scales.csv:2:"), "{err}");
}
