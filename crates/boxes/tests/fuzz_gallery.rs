//! Fuzz test of the gallery reader (issue 14): 100,000 generated inputs for each of its two
//! files — every truncation of the valid files, then random byte, token and structural JSON
//! mutations of `gallery.json` and of the safetensors file (mostly with the header's content
//! hash updated, so that the mutations reach the safetensors parser) — for each of which
//! [`Gallery::read`] must return `Ok` or an error naming the gallery: no panic, no hang, no
//! huge allocation. The harness is the scenes crate's (`crates/scenes/tests/fuzz/mod.rs`).

#[path = "../../scenes/tests/fuzz/mod.rs"]
mod fuzz;

use boxes::gallery::{fnv1a64, EmbeddingKind, Gallery, GALLERY_JSON};
use boxes::BoxEmbedding;
use fuzz::{fuzz, tempdir, Input, Kind, Rng, Slot, Target};

/// The tensor file's name in every variant, so that the slots' paths are fixed.
const TENSORS: &str = "embeddings.safetensors";

/// `gallery.json` and the tensor file of `g`, the header naming [`TENSORS`].
fn files(g: &Gallery) -> Vec<Vec<u8>> {
    let dir = tempfile::tempdir().unwrap();
    g.write(dir.path()).unwrap();
    let mut header: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join(GALLERY_JSON)).unwrap()).unwrap();
    let tensors = std::fs::read(dir.path().join(header["tensors"].as_str().unwrap())).unwrap();
    header["tensors"] = TENSORS.into();
    vec![serde_json::to_vec_pretty(&header).unwrap(), tensors]
}

/// A mutated tensor file mostly gets a header with its hash, to get past the hash check.
fn rehash(input: &mut Input, rng: &mut Rng, headers: &[Vec<u8>]) {
    if input.slot != 1 || !rng.chance(0.85) {
        return;
    }
    let Ok(mut header) = serde_json::from_slice::<serde_json::Value>(&headers[input.variant]) else { return };
    header["tensors_fnv1a64"] = format!("{:016x}", fnv1a64(&input.bytes)).into();
    input.extra.push((0, serde_json::to_vec_pretty(&header).unwrap()));
    input.ops.push("gallery.json given the mutated file's hash".into());
}

fn vectors() -> Gallery {
    let mut vectors = Gallery::new(EmbeddingKind::Vector, 3, "ckpt-v", "fuzz 0.1").unwrap();
    vectors.push_vector("x", &[1.0, 2.0, -0.5]).unwrap();
    vectors.push_vector("y", &[-3.0, 4.5, 0.0]).unwrap();
    vectors
}

#[test]
fn gallery() {
    let dir = tempdir();
    let d = dir.path().to_path_buf();
    let read = Box::new(move || Gallery::read(&d).map(|_| ()).map_err(|e| e.to_string()));
    let mut t = Target::new("Gallery::read", 21, dir, read);
    t.slots.push(Slot::new(t.dir.path().join(GALLERY_JSON), Kind::Json));
    t.slots.push(Slot::new(t.dir.path().join(TENSORS), Kind::Binary));

    let mut boxes = Gallery::new(EmbeddingKind::Box, 4, "ckpt-a", "fuzz 0.1").unwrap();
    for (i, name) in ["a.jpg", "b.jpg", "c d.jpg"].iter().enumerate() {
        let c = i as f32;
        boxes
            .push_box(
                name,
                &BoxEmbedding::new(vec![c, -c, 0.5, -2.0], vec![c + 1.0, 1.0, 0.75, 2.0]).unwrap(),
            )
            .unwrap();
    }
    t.variants = vec![files(&boxes), files(&vectors())];
    let headers: Vec<Vec<u8>> = t.variants.iter().map(|v| v[0].clone()).collect();
    t.tweak = Some(Box::new(move |input, rng| rehash(input, rng, &headers)));
    fuzz("gallery", t);
}

/// `Gallery::read` refused a `gallery.json` with `"count": 0` or `"names": []` with
/// `EmptyGallery`, "the gallery is empty", naming no file (with a query gallery and a
/// gallery, which one?).
#[test]
fn regression_empty_gallery_json_is_an_error_naming_it() {
    let dir = tempdir();
    let mut header: serde_json::Value = serde_json::from_slice(&files(&vectors())[0]).unwrap();
    header["names"] = serde_json::json!([]);
    std::fs::write(dir.path().join(GALLERY_JSON), serde_json::to_vec(&header).unwrap()).unwrap();
    let err = Gallery::read(dir.path()).unwrap_err().to_string();
    assert!(err.contains(GALLERY_JSON) && err.contains("no images (count 2, 0 names)"), "{err}");
}
