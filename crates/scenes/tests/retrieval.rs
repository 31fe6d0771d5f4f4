//! Retrieval pair files (hloc, kapture, CSV): round trips and refusals.

mod common;
use common::retrieval_pairs;
use scenes::retrieval::{read_hloc_pairs, read_kapture_pairs, write_retrieval_pairs, PairsFormat};

#[test]
fn hloc_and_kapture_files_read_back() {
    let dir = tempfile::tempdir().unwrap();
    let written = retrieval_pairs(6);
    let hloc = dir.path().join("pairs-netvlad.txt");
    write_retrieval_pairs(&hloc, &written, PairsFormat::Hloc).unwrap();
    let text = std::fs::read_to_string(&hloc).unwrap();
    assert_eq!(
        text.lines().next(),
        Some("query/seq-01/frame-000000.color.png mapping/frame-000003.color.png")
    );
    let read = read_hloc_pairs(&hloc).unwrap();
    assert_eq!(read, written.iter().map(|p| (p.query.clone(), p.gallery.clone())).collect::<Vec<_>>());

    let kapture = dir.path().join("pairs.txt");
    write_retrieval_pairs(&kapture, &written, PairsFormat::Kapture).unwrap();
    let text = std::fs::read_to_string(&kapture).unwrap();
    assert!(text.starts_with("# kapture format: 1.1\n# query_image, map_image, score\n"), "{text}");
    let read = read_kapture_pairs(&kapture).unwrap();
    assert_eq!(read.len(), written.len());
    for (r, w) in read.iter().zip(&written) {
        assert_eq!((&r.0, &r.1, r.2), (&w.query, &w.gallery, w.score));
    }

    let csv = dir.path().join("pairs.csv");
    write_retrieval_pairs(&csv, &written, PairsFormat::Csv).unwrap();
    let text = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(text.lines().next(), Some("query,gallery,rank,score,enclosure,concentration"));
    assert_eq!(text.lines().count(), written.len() + 1);
}

#[test]
fn names_the_readers_would_split_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let mut bad = retrieval_pairs(6);
    bad[2].gallery = "my photo.jpg".into();
    let path = dir.path().join("pairs.txt");
    let err = write_retrieval_pairs(&path, &bad, PairsFormat::Hloc).unwrap_err().to_string();
    assert!(err.contains("my photo.jpg") && err.contains("Hloc"), "{err}");
    assert!(!path.exists(), "nothing is written on refusal");
    // A space is fine for kapture (fields are split on commas), a comma is not.
    write_retrieval_pairs(&path, &bad, PairsFormat::Kapture).unwrap();
    bad[2].gallery = "a,b.jpg".into();
    assert!(write_retrieval_pairs(&path, &bad, PairsFormat::Kapture).is_err());
}

#[test]
fn malformed_files_name_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.txt");
    std::fs::write(&path, "a.jpg b.jpg\n\n# comment\nc.jpg\n").unwrap();
    let err = read_hloc_pairs(&path).unwrap_err().to_string();
    assert!(err.contains("bad.txt:4") && err.contains("1 fields"), "{err}");
    std::fs::write(&path, "# kapture format: 1.1\na.jpg, b.jpg, nan\n").unwrap();
    let err = read_kapture_pairs(&path).unwrap_err().to_string();
    assert!(err.contains("bad.txt:2") && err.contains("not a finite number"), "{err}");
    std::fs::write(&path, "# kapture format: 2.0\na.jpg, b.jpg, 0.5\n").unwrap();
    let err = read_kapture_pairs(&path).unwrap_err().to_string();
    assert!(err.contains("2.0"), "{err}");
    std::fs::write(&path, "a.jpg, b.jpg\n").unwrap();
    assert!(read_kapture_pairs(&path).unwrap_err().to_string().contains("2 fields"));
}

/// Three queries and four gallery frames; symmetric overlaps (threshold 0.25):
/// q0: g0 0.7, g1 0.125, g2 0.25, g3 0 → relevant g0, g2;
/// q1: g0 0.1, g1 0.5, g2 0.3, g3 0.4 → relevant g1, g2, g3;
/// q2: all 0 → none (left out of the mean).
fn hand_truth() -> scenes::pairs::OverlapMatrix {
    let names = ["q0", "q1", "q2", "g0", "g1", "g2", "g3"].map(String::from).to_vec();
    let mut m = scenes::pairs::OverlapMatrix::new(names);
    // (query, gallery, q→g, g→q)
    let pairs = [
        (0, 3, 0.8, 0.6),
        (0, 4, 0.25, 0.0),
        (0, 5, 0.5, 0.0),
        (0, 6, 0.0, 0.0),
        (1, 3, 0.2, 0.0),
        (1, 4, 0.5, 0.5),
        (1, 5, 0.1, 0.5),
        (1, 6, 0.3, 0.5),
        (2, 3, 0.0, 0.0),
        (2, 4, 0.0, 0.0),
        (2, 5, 0.0, 0.0),
        (2, 6, 0.0, 0.0),
    ];
    for (q, g, ab, ba) in pairs {
        m.set(q, g, ab);
        m.set(g, q, ba);
    }
    m
}

#[test]
fn recall_counts_the_true_best_frames_among_the_first_n() {
    use scenes::retrieval::{recall_at, relevant_images, symmetric_overlaps};
    let truth = hand_truth();
    let source = std::path::Path::new("gt");
    let rows = symmetric_overlaps(&truth, source, &["q0", "q1"], &["g0", "g1", "g2", "g3"]).unwrap();
    let expected = [[0.7, 0.125, 0.25, 0.0], [0.1, 0.5, 0.3, 0.4]];
    for (row, want) in rows.iter().zip(expected) {
        assert!(row.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-6), "{row:?} vs {want:?}");
    }
    let relevant =
        relevant_images(&truth, source, &["q0", "q1", "q2"], &["g0", "g1", "g2", "g3"], 0.25).unwrap();
    assert_eq!(relevant, [vec![0, 2], vec![1, 2, 3], vec![]]);
    let retrieved = [vec![2, 1, 0, 3], vec![0, 1, 3, 2], vec![0, 1, 2, 3]];
    let at = |n| recall_at(&retrieved, &relevant, n);
    // q0: 1/2, 1/2, 1; q1: 0, 1/3, 2/3; q2 has no true best frame and is not averaged.
    assert_eq!(at(1).recall, Some(0.25));
    assert!((at(2).recall.unwrap() - 5.0 / 12.0).abs() < 1e-12);
    assert!((at(3).recall.unwrap() - 5.0 / 6.0).abs() < 1e-12);
    assert_eq!(at(10).recall, Some(1.0));
    assert_eq!(at(2).queries, 2);
    assert_eq!(at(2).n, 2);
    assert_eq!(recall_at(&retrieved[2..], &relevant[2..], 5).recall, None);
}

#[test]
fn recall_truth_leaves_the_query_out_and_names_what_it_lacks() {
    use scenes::retrieval::relevant_images;
    let mut truth = hand_truth();
    let source = std::path::Path::new("runs/gt");
    // A gallery against itself: a frame is not its own true best frame.
    truth.set(3, 4, 0.9);
    truth.set(4, 3, 0.9);
    let relevant = relevant_images(&truth, source, &["g0", "g1"], &["g0", "g1"], 0.25).unwrap();
    assert_eq!(relevant, [vec![1], vec![0]]);
    let err = relevant_images(&truth, source, &["q9"], &["g0"], 0.25).unwrap_err().to_string();
    assert!(err.contains("runs/gt") && err.contains("\"q9\"") && err.contains("query"), "{err}");
    let err = relevant_images(&truth, source, &["q0"], &["g7"], 0.25).unwrap_err().to_string();
    assert!(err.contains("\"g7\"") && err.contains("gallery"), "{err}");
    // q0 – q1 was never computed.
    let err = relevant_images(&truth, source, &["q0"], &["q1"], 0.25).unwrap_err().to_string();
    assert!(err.contains("q0 – q1"), "{err}");
}
