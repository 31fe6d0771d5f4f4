//! The gallery file format: round trips, appending, and clear errors.

use std::fs;
use std::path::Path;

use boxes::gallery::{EmbeddingKind, Gallery, GALLERY_JSON};
use boxes::{BoxEmbedding, BoxesError};

fn boxes_gallery(checkpoint: &str, names: &[&str]) -> Gallery {
    let mut g = Gallery::new(EmbeddingKind::Box, 3, checkpoint, "test 0.1").unwrap();
    for (i, n) in names.iter().enumerate() {
        let c = i as f32;
        g.push_box(n, &BoxEmbedding::new(vec![c, -c, 0.5], vec![c + 1.0, 1.0, 0.75]).unwrap()).unwrap();
    }
    g
}

fn tensor_files(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n != GALLERY_JSON)
        .collect();
    v.sort();
    v
}

#[test]
fn boxes_and_vectors_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let g = boxes_gallery("ckpt-a", &["a.png", "b.png"]);
    g.write(dir.path()).unwrap();
    let r = Gallery::read(dir.path()).unwrap();
    assert_eq!(r.names(), g.names());
    assert_eq!(r.corners().unwrap(), g.corners().unwrap());
    assert_eq!(
        (r.kind(), r.dim(), r.checkpoint(), r.created_by()),
        (EmbeddingKind::Box, 3, "ckpt-a", "test 0.1")
    );
    assert_eq!(r.box_at(1).unwrap(), g.box_at(1).unwrap());
    assert_eq!(r.index().unwrap().len(), 2);

    let vdir = tempfile::tempdir().unwrap();
    let mut v = Gallery::new(EmbeddingKind::Vector, 2, "ckpt-v", "test").unwrap();
    v.push_vector("x", &[1.0, 2.0]).unwrap();
    v.push_vector("y", &[-3.0, 4.5]).unwrap();
    v.write(vdir.path()).unwrap();
    let rv = Gallery::read(vdir.path()).unwrap();
    assert_eq!(rv.vector_at(1).unwrap(), &[-3.0, 4.5]);
    assert!(matches!(rv.box_at(0), Err(BoxesError::WrongKind { .. })));
    assert!(rv.index().is_err());
}

#[test]
fn append_adds_new_images_and_keeps_one_tensor_file() {
    let dir = tempfile::tempdir().unwrap();
    Gallery::append(dir.path(), &boxes_gallery("ckpt", &["a", "b"])).unwrap();
    let before = tensor_files(dir.path());
    let mut new = Gallery::new(EmbeddingKind::Box, 3, "ckpt", "test 0.1").unwrap();
    new.push_box("c", &BoxEmbedding::new(vec![0.0; 3], vec![2.0; 3]).unwrap()).unwrap();
    let all = Gallery::append(dir.path(), &new).unwrap();
    assert_eq!(all.names(), &["a", "b", "c"]);
    let r = Gallery::read(dir.path()).unwrap();
    assert_eq!(r.names(), &["a", "b", "c"]);
    assert_eq!(r.box_at(2).unwrap().upper(), &[2.0; 3]);
    assert_eq!(r.box_at(0).unwrap(), boxes_gallery("ckpt", &["a"]).box_at(0).unwrap());
    let after = tensor_files(dir.path());
    assert_eq!(after.len(), 1, "old tensor file removed, no temporary left: {after:?}");
    assert_ne!(before, after);
    assert!(r.contains("c") && !r.contains("d"));
}

#[test]
fn update_replaces_changed_images_in_place_and_keeps_their_source_stamps() {
    let dir = tempfile::tempdir().unwrap();
    let mut g = boxes_gallery("ckpt", &["a", "b"]);
    g.set_source("a", "10:aaaa").unwrap();
    g.set_source("b", "12:bbbb").unwrap();
    assert!(g.set_source("zz", "1:00").is_err(), "only images of the gallery get stamps");
    Gallery::append(dir.path(), &g).unwrap();
    let r = Gallery::read(dir.path()).unwrap();
    assert_eq!((r.source("a"), r.source("b"), r.source("c")), (Some("10:aaaa"), Some("12:bbbb"), None));

    // "b" changed and "c" is new: b's row is replaced where it was, c appended.
    let mut new = Gallery::new(EmbeddingKind::Box, 3, "ckpt", "test 0.1").unwrap();
    let b2 = BoxEmbedding::new(vec![-5.0; 3], vec![5.0; 3]).unwrap();
    let c = BoxEmbedding::new(vec![0.0; 3], vec![2.0; 3]).unwrap();
    new.push_box("b", &b2).unwrap();
    new.set_source("b", "13:b2b2").unwrap();
    new.push_box("c", &c).unwrap();
    assert!(Gallery::append(dir.path(), &new).is_err(), "append refuses a held name");
    let all = Gallery::update(dir.path(), &new).unwrap();
    let r = Gallery::read(dir.path()).unwrap();
    assert_eq!(r.names(), &["a", "b", "c"]);
    assert_eq!(all.names(), r.names());
    assert_eq!(r.box_at(0).unwrap(), g.box_at(0).unwrap());
    assert_eq!((r.box_at(1).unwrap(), r.box_at(2).unwrap()), (b2, c));
    assert_eq!((r.source("a"), r.source("b"), r.source("c")), (Some("10:aaaa"), Some("13:b2b2"), None));
    assert_eq!(tensor_files(dir.path()).len(), 1);
}

#[test]
fn a_gallery_without_source_stamps_still_reads() {
    let dir = tempfile::tempdir().unwrap();
    boxes_gallery("ckpt", &["a"]).write(dir.path()).unwrap();
    let json = fs::read_to_string(dir.path().join(GALLERY_JSON)).unwrap();
    assert!(!json.contains("sources"), "no stamps, no field (as earlier versions wrote): {json}");
    let r = Gallery::read(dir.path()).unwrap();
    assert_eq!(r.source("a"), None);
    // A stamp list of the wrong length is named.
    let with = json.replace("\"names\"", "\"sources\": [\"1:00\", \"2:00\"],\n  \"names\"");
    fs::write(dir.path().join(GALLERY_JSON), with).unwrap();
    let msg = Gallery::read(dir.path()).unwrap_err().to_string();
    assert!(msg.contains("2 source stamps for 1 images"), "{msg}");
}

#[test]
fn the_next_write_removes_what_a_killed_write_left() {
    let dir = tempfile::tempdir().unwrap();
    boxes_gallery("ckpt", &["a"]).write(dir.path()).unwrap();
    // A write killed after its tensor file and before gallery.json; and one killed while
    // writing gallery.json's temporary file (its process, pid 1 << 22 + 1, no longer runs).
    let orphan = dir.path().join("embeddings-00000000deadbeef.safetensors");
    fs::write(&orphan, b"orphan").unwrap();
    let stray = dir.path().join(format!(".boxoverlap-{}-Ab12Cd.tmp", (1u32 << 22) + 1));
    fs::write(&stray, b"half").unwrap();
    std::thread::sleep(std::time::Duration::from_millis(20));
    let mut more = Gallery::new(EmbeddingKind::Box, 3, "ckpt", "test 0.1").unwrap();
    more.push_box("b", &BoxEmbedding::new(vec![0.0; 3], vec![1.0; 3]).unwrap()).unwrap();
    Gallery::append(dir.path(), &more).unwrap();
    assert!(!orphan.exists(), "orphan tensor file removed");
    if std::path::Path::new("/proc/self").exists() {
        assert!(!stray.exists(), "a dead writer's temporary file removed");
    }
    assert_eq!(tensor_files(dir.path()).len(), 1, "{:?}", tensor_files(dir.path()));
    assert_eq!(Gallery::read(dir.path()).unwrap().names(), &["a", "b"]);
}

#[test]
fn appending_from_another_checkpoint_fails_and_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    boxes_gallery("ckpt-a", &["a"]).write(dir.path()).unwrap();
    let json = fs::read(dir.path().join(GALLERY_JSON)).unwrap();
    let files = tensor_files(dir.path());
    let err = Gallery::append(dir.path(), &boxes_gallery("ckpt-b", &["z"])).unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, BoxesError::CheckpointMismatch { .. }), "{msg}");
    assert!(msg.contains("ckpt-a") && msg.contains("ckpt-b") && msg.contains(GALLERY_JSON), "{msg}");
    assert_eq!(fs::read(dir.path().join(GALLERY_JSON)).unwrap(), json);
    assert_eq!(tensor_files(dir.path()), files);
    assert!(Gallery::read_for(dir.path(), "ckpt-b").is_err());
    assert!(Gallery::read_for(dir.path(), "ckpt-a").is_ok());
    // A duplicate name is refused too, and nothing is written.
    let err = Gallery::append(dir.path(), &boxes_gallery("ckpt-a", &["a"])).unwrap_err();
    assert!(matches!(err, BoxesError::DuplicateName(ref n) if n == "a"), "{err}");
    assert_eq!(fs::read(dir.path().join(GALLERY_JSON)).unwrap(), json);
}

#[test]
fn empty_galleries_and_bad_pushes_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let target = dir.path().join("g");
    let empty = Gallery::new(EmbeddingKind::Box, 3, "c", "t").unwrap();
    assert!(matches!(empty.write(&target), Err(BoxesError::EmptyGallery)));
    assert!(!target.exists());
    let mut g = boxes_gallery("c", &["a"]);
    assert!(matches!(
        g.push_box("a", &BoxEmbedding::new(vec![0.0; 3], vec![1.0; 3]).unwrap()),
        Err(BoxesError::DuplicateName(_))
    ));
    assert!(g.push_box("b", &BoxEmbedding::new(vec![0.0; 2], vec![1.0; 2]).unwrap()).is_err());
    assert!(g.push_vector("v", &[0.0; 3]).is_err());
    assert!(Gallery::new(EmbeddingKind::Box, 0, "c", "t").is_err());
    assert_eq!(g.len(), 1);
}

#[test]
fn corrupt_or_mismatched_files_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    boxes_gallery("c", &["a", "b"]).write(dir.path()).unwrap();
    let tensors = tensor_files(dir.path()).pop().unwrap();
    let path = dir.path().join(&tensors);
    let good = fs::read(&path).unwrap();

    // A flipped byte in the tensor data.
    let mut bad = good.clone();
    let last = bad.len() - 1;
    bad[last] ^= 0x55;
    fs::write(&path, &bad).unwrap();
    let msg = Gallery::read(dir.path()).unwrap_err().to_string();
    assert!(msg.contains(&tensors) && msg.contains("hash"), "{msg}");

    // A missing tensor file.
    fs::remove_file(&path).unwrap();
    let msg = Gallery::read(dir.path()).unwrap_err().to_string();
    assert!(msg.contains(&tensors), "{msg}");
    fs::write(&path, &good).unwrap();
    assert!(Gallery::read(dir.path()).is_ok());

    // A header that is not JSON, or whose count disagrees with its names.
    let json_path = dir.path().join(GALLERY_JSON);
    let json = fs::read_to_string(&json_path).unwrap();
    fs::write(&json_path, "{ not json").unwrap();
    let msg = Gallery::read(dir.path()).unwrap_err().to_string();
    assert!(msg.contains(GALLERY_JSON), "{msg}");
    fs::write(&json_path, json.replace("\"count\": 2", "\"count\": 3")).unwrap();
    let msg = Gallery::read(dir.path()).unwrap_err().to_string();
    assert!(msg.contains(GALLERY_JSON) && msg.contains("names"), "{msg}");
    fs::write(&json_path, json.replace("\"dim\": 3", "\"dim\": 2")).unwrap();
    let msg = Gallery::read(dir.path()).unwrap_err().to_string();
    assert!(msg.contains(&tensors) && msg.contains("expected F32 [2, 2]"), "{msg}");

    // No gallery at all.
    let none = tempfile::tempdir().unwrap();
    let msg = Gallery::read(none.path()).unwrap_err().to_string();
    assert!(msg.contains(GALLERY_JSON), "{msg}");
}

/// An update embeds the images a gallery lacks and those whose file changed (hashing each
/// file once), keeps the unchanged ones, and keeps unstamped ones without a check.
#[test]
fn pending_images_are_the_new_and_the_changed_ones() {
    let dir = tempfile::tempdir().unwrap();
    let file = |name: &str, bytes: &[u8]| {
        let path = dir.path().join(name);
        fs::write(&path, bytes).unwrap();
        (name.to_owned(), path)
    };
    let items = vec![file("a.png", b"a"), file("b.png", b"b"), file("c.png", b"c")];
    let mut held = boxes_gallery("ckpt", &["a.png", "b.png", "old.png"]);
    let everything = boxes::PendingImages::of(None, items.clone());
    assert_eq!((everything.items.len(), everything.changed, everything.unchanged), (3, 0, 0));
    everything.stamp(&mut boxes_gallery("ckpt", &["a.png", "b.png", "c.png"])).unwrap();
    held.set_source("a.png", boxes::file_stamp(&items[0].1).unwrap()).unwrap();
    held.set_source("b.png", boxes::file_stamp(&items[1].1).unwrap()).unwrap();
    let unstamped = [file("old.png", b"o")];
    let items = [items, unstamped.to_vec()].concat();
    fs::write(&items[1].1, b"b, edited").unwrap();
    let pending = boxes::PendingImages::of(Some(&held), items.clone());
    let names: Vec<&str> = pending.items.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["b.png", "c.png"]);
    assert_eq!((pending.changed, pending.unchanged, pending.unstamped), (1, 1, 1));
    let mut embedded = boxes_gallery("ckpt", &["b.png", "c.png"]);
    pending.stamp(&mut embedded).unwrap();
    assert_eq!(embedded.source("b.png").unwrap(), boxes::file_stamp(&items[1].1).unwrap());
    assert_eq!(embedded.source("c.png").unwrap(), boxes::file_stamp(&items[2].1).unwrap());
}
