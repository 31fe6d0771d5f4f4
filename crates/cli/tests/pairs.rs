//! `boxoverlap pairs` through the binary on a tiny synthetic scene: box and vector models,
//! galleries read or embedded on the fly, and the recall table against the ground truth.

mod common;

use std::collections::HashMap;
use std::path::Path;

use common::{boxoverlap, fails, ok, s, synth};

/// (query, gallery, rank) rows of a CSV pairs file.
fn csv_pairs(path: &Path) -> Vec<(String, String, usize)> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("query,gallery,rank,score,enclosure,concentration"));
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[0].to_owned(), f[1].to_owned(), f[2].parse().unwrap())
        })
        .collect()
}

/// Recall at `n` computed here from the written pairs and the ground-truth matrix, without
/// the library's recall code: per query, the share of the gallery frames with
/// ½(NSO(q→g) + NSO(g→q)) ≥ `threshold` among its first n pairs, averaged over the queries
/// that have any.
fn recall_from_files(
    pairs: &[(String, String, usize)],
    gt: &Path,
    gallery: &[&str],
    threshold: f32,
    n: usize,
) -> f64 {
    let m = scenes::pairs::OverlapMatrix::read(&gt.join("nso.npy")).unwrap();
    let at = |name: &str| m.names.iter().position(|x| x == name).unwrap();
    let mut retrieved: HashMap<&str, Vec<&str>> = HashMap::new();
    for (q, g, rank) in pairs {
        if *rank <= n {
            retrieved.entry(q).or_default().push(g);
        }
    }
    let mut shares = Vec::new();
    for (q, found) in &retrieved {
        let relevant: Vec<&str> = gallery
            .iter()
            .copied()
            .filter(|g| g != q && 0.5 * (m.get(at(q), at(g)) + m.get(at(g), at(q))) >= threshold)
            .collect();
        if !relevant.is_empty() {
            shares.push(relevant.iter().filter(|g| found.contains(g)).count() as f64 / relevant.len() as f64);
        }
    }
    shares.iter().sum::<f64>() / shares.len() as f64
}

#[test]
fn box_and_vector_pairs_from_galleries_or_on_the_fly_with_recall() {
    let tmp = tempfile::tempdir().unwrap();
    let (scene, gt) = (tmp.path().join("scene"), tmp.path().join("gt"));
    synth(&scene, 12, [64, 48]);
    ok(&boxoverlap(&["overlap", s(&scene), "--points", "500", "--out", s(&gt)]));
    let small = ["--backbone", "small", "--input", "32x48", "--batch", "6", "--group", "3", "--dim", "8"];
    for head in ["box", "vector"] {
        let run = tmp.path().join(head);
        let mut args = vec!["train", s(&scene), "--train-gt", s(&gt), "--out", s(&run), "--steps", "2"];
        args.extend_from_slice(&small);
        args.extend_from_slice(&["--head", head]);
        ok(&boxoverlap(&args));
    }
    let out = |name: &str| tmp.path().join(name);
    let pairs = |extra: &[&str]| boxoverlap(&[&["pairs", "--format", "csv"], extra].concat());

    for head in ["box", "vector"] {
        let model = tmp.path().join(head).join("last");
        let gallery = out(&format!("gallery-{head}"));
        ok(&boxoverlap(&["embed", "--model", s(&model), "--scene", s(&scene), "--out", s(&gallery)]));
        // The gallery read from disk and the one embedded on the fly give the same file.
        let (read, fly) = (out(&format!("{head}-read.csv")), out(&format!("{head}-fly.csv")));
        let printed =
            ok(&pairs(&["--gallery", s(&gallery), "--scene", s(&scene), "-k", "3", "--out", s(&read)]));
        assert!(printed.contains(&format!("{head} model")), "{printed}");
        ok(&pairs(&["--model", s(&model), "--scene", s(&scene), "-k", "3", "--out", s(&fly)]));
        let text = |p: &Path| std::fs::read_to_string(p).unwrap();
        assert_eq!(text(&read), text(&fly), "{head}");
        let written = csv_pairs(&read);
        assert_eq!(written.len(), 12 * 3, "every frame against the 11 others");
        // Names became image paths relative to the scene (--scene), and no frame is its own pair.
        assert!(written.iter().all(|(q, g, _)| q != g && q.ends_with(".color.png")), "{written:?}");
    }

    // A folder of images as the gallery and a list of images as the queries: named by file.
    let images = out("images");
    std::fs::create_dir_all(&images).unwrap();
    for i in 0..12 {
        let name = format!("frame-{i:06}.color.png");
        std::fs::copy(scene.join("data").join(&name), images.join(&name)).unwrap();
    }
    let box_model = tmp.path().join("box/last");
    let from_folder = out("box-folder.csv");
    ok(&pairs(&["--model", s(&box_model), "--images", s(&images), "-k", "3", "--out", s(&from_folder)]));
    let from_scene: Vec<_> = csv_pairs(&out("box-fly.csv"))
        .into_iter()
        .map(|(q, g, r)| {
            (q.trim_start_matches("data/").to_owned(), g.trim_start_matches("data/").to_owned(), r)
        })
        .collect();
    assert_eq!(csv_pairs(&from_folder), from_scene, "the same images, named by file");
    let list = out("queries.txt");
    std::fs::write(
        &list,
        format!(
            "{}\n{}\n",
            s(&images.join("frame-000002.color.png")),
            s(&images.join("frame-000007.color.png"))
        ),
    )
    .unwrap();
    let against = out("box-list.csv");
    ok(&pairs(&[
        "--model",
        s(&box_model),
        "--images",
        s(&images),
        "--query-images",
        s(&list),
        "-k",
        "3",
        "--out",
        s(&against),
    ]));
    let listed = csv_pairs(&against);
    assert_eq!(listed.len(), 2 * 3);
    assert_eq!(listed[0].0, "frame-000002.color.png");
    // Queries apart from the gallery keep their own image among the results.
    assert_eq!(listed[0].1, "frame-000002.color.png", "an image is its own best match: {listed:?}");

    // Vector models have one symmetric score: directional rankings are refused by name.
    let vector = tmp.path().join("vector/last");
    let err = fails(&pairs(&[
        "--model",
        s(&vector),
        "--scene",
        s(&scene),
        "--by",
        "enclosure",
        "--out",
        s(&out("x.csv")),
    ]));
    assert!(err.contains("--by") && err.contains("box model"), "{err}");
    assert!(!out("x.csv").exists());
    let err = fails(&pairs(&["--model", s(&vector), "--out", s(&out("x.csv"))]));
    assert!(err.contains("--scene") && err.contains("--images"), "{err}");
    // Galleries of two checkpoints do not mix.
    let err = fails(&pairs(&[
        "--gallery",
        s(&out("gallery-box")),
        "--queries",
        s(&out("gallery-vector")),
        "--out",
        s(&out("x.csv")),
    ]));
    assert!(err.contains("checkpoint") && err.contains("gallery-vector"), "{err}");

    // Test frames against training frames (blocks of 2: frames 8, 9 are test), with recall.
    let split = ["--scene", s(&scene), "--split", "train", "--query-split", "test", "--split-block", "2"];
    let train_frames = ["000000", "000001", "000002", "000003", "000006", "000007", "000010", "000011"]
        .map(|n| format!("frame-{n}"));
    let train_frames: Vec<&str> = train_frames.iter().map(String::as_str).collect();
    for head in ["box", "vector"] {
        let model = tmp.path().join(head).join("last");
        let (file, json) = (out(&format!("{head}-test.csv")), out(&format!("{head}-recall.json")));
        let table = ok(&pairs(
            &[
                &["--model", s(&model), "-k", "2", "--out", s(&file), "--recall-gt", s(&gt)][..],
                &["--recall-at", "1,4", "--recall-threshold", "0.2", "--recall-json", s(&json)],
                &split,
                &["--recall-imagenet"],
            ]
            .concat(),
        ));
        for row in ["frustum overlap", "capture order", "random", "ImageNet", "the ceiling", "recall@4"] {
            assert!(table.contains(row), "{row}: {table}");
        }
        let written = csv_pairs(&file);
        assert_eq!(written.len(), 2 * 2, "-k 2 pairs for the two test frames, though recall looked at 4");
        assert!(written.iter().all(|(q, _, _)| q.contains("000008") || q.contains("000009")));
        let json: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
        let rows = json["rows"].as_array().unwrap();
        let recall = |row: usize, at: usize| rows[row]["recall"][at][1].as_f64().unwrap();
        // The model's row against the same recall computed from its pairs file, without the
        // scene's renaming (names back to frames) and at N = 1.
        let by_frame: Vec<(String, String, usize)> = written
            .iter()
            .map(|(q, g, r)| {
                let frame = |p: &str| p.rsplit('/').next().unwrap().trim_end_matches(".color.png").to_owned();
                (frame(q), frame(g), *r)
            })
            .collect();
        let expected = recall_from_files(&by_frame, &gt, &train_frames, 0.2, 1);
        assert!((recall(0, 0) - expected).abs() < 1e-9, "{head}: {} vs {expected}", recall(0, 0));
        // The ground truth ranking itself finds every true best frame within 4 when at most
        // 4 exist, and no row beats it.
        let ceiling = rows.len() - 1;
        assert_eq!(rows[ceiling]["method"], "NSO_sym itself (the ceiling)");
        for row in 0..rows.len() {
            assert!(recall(row, 1) <= recall(ceiling, 1) + 1e-12, "{table}");
        }
    }
    // A ground truth without the images is refused, naming the frame.
    let other = tmp.path().join("other-gt");
    ok(&boxoverlap(&[
        "overlap",
        s(&scene),
        "--points",
        "200",
        "--split",
        "train",
        "--split-block",
        "2",
        "--out",
        s(&other),
    ]));
    let err = fails(&pairs(
        &[&["--model", s(&vector), "--out", s(&out("y.csv")), "--recall-gt", s(&other)][..], &split].concat(),
    ));
    assert!(err.contains("frame-000008") && err.contains("nso.npy"), "{err}");
    // The ImageNet row reads the frames' images, so it needs the scene.
    let err = fails(&pairs(&[
        "--gallery",
        s(&tmp.path().join("gallery-box")),
        "--out",
        s(&out("z.csv")),
        "--recall-gt",
        s(&gt),
        "--recall-imagenet",
    ]));
    assert!(err.contains("--recall-imagenet") && err.contains("--scene"), "{err}");
    assert!(!out("y.csv").exists(), "the ground truth is checked before the pairs are written");
}
