//! Retrieval pair files (hloc, kapture, CSV): round trips and refusals.

use scenes::retrieval::{
    read_hloc_pairs, read_kapture_pairs, write_retrieval_pairs, PairsFormat, RetrievalPair,
};

fn pairs() -> Vec<RetrievalPair> {
    (0..6)
        .map(|i| RetrievalPair {
            query: format!("query/seq-01/frame-{i:06}.color.png"),
            gallery: format!("mapping/frame-{:06}.color.png", 10 * i + 3),
            rank: (i % 3 + 1) as u32,
            score: 0.1 * i as f32 + 0.012_345,
            enclosure: 0.5,
            concentration: 0.25,
        })
        .collect()
}

#[test]
fn hloc_and_kapture_files_read_back() {
    let dir = tempfile::tempdir().unwrap();
    let written = pairs();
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
    let mut bad = pairs();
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
