//! Fuzz tests of every file reader of the crate (issue 14): each reader gets at least 100,000
//! generated inputs for each file format it reads — every truncation of the small valid
//! files, then valid files (written here or by the crate's own writers) with random byte
//! flips, truncations, insertions and deletions, huge integers over count and size fields,
//! NaN/inf/huge/negative tokens in text, line and structural JSON edits, with PNG CRCs and
//! HDF5 checksums mostly fixed so that the mutations reach the decoders — and must return
//! `Ok` or an error naming its file for each: no panic, no hang, no huge allocation (see
//! `fuzz/mod.rs`). Where a reader only reads a header (a depth map's size), the frames' depth
//! is then read whole too.
//!
//! At the end, regression tests with the minimal inputs of the bugs these tests found.

mod common;
mod fuzz;

use std::path::Path;

use common::{camera, colmap_binary, colmap_text, retrieval_pairs, write_colmap_text, ColmapModel as Model};
use fuzz::{fuzz, tempdir, Input, Kind, Rng, Slot, Target};
use nalgebra::{Matrix4, Rotation3, UnitQuaternion, Vector3};
use scenes::ground_truth::{
    read_shards, ColumnOf, Directed, JobKey, JobStats, OverlapConfig, PairSelection, ResultLog, ResultSink,
    Shard, ShardFiles,
};
use scenes::pairs::{read_pair_csv, read_pair_list, ListedPairs, OverlapMatrix, PairRecord};
use scenes::readers::{
    read_colmap_model, read_colmap_workspace, read_frame_folder, read_megadepth, read_seven_scenes, read_tum,
    CameraModel, ColmapDepthKind, ColmapImage, ColmapPoint3D, Point2D, TrackElement, TumOptions,
};
use scenes::retrieval::{read_hloc_pairs, read_kapture_pairs, write_retrieval_pairs, PairsFormat};
use scenes::{read_colmap_bin, read_megadepth_h5, read_png16, Scene, ScenesError};

// ---- helpers ----------------------------------------------------------------------------------

fn write(path: &Path, bytes: impl AsRef<[u8]>) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(path, bytes).unwrap();
}

fn message<T>(r: scenes::Result<T>) -> Result<(), String> {
    r.map(|_| ()).map_err(|e: ScenesError| e.to_string())
}

/// Reads every frame's depth too, so that header-only readers meet the full one.
fn load_all(scene: scenes::Result<Scene>) -> Result<(), String> {
    let scene = scene.map_err(|e| e.to_string())?;
    scene.frames.iter().try_for_each(|f| f.load_depth().map(|_| ())).map_err(|e| e.to_string())
}

fn slot_of(target: &Target, path: &Path, kind: Kind) -> Slot {
    assert!(path.starts_with(target.dir.path()));
    Slot::new(path, kind)
}

/// Each variant's files, read from the slots' paths after `write_variant` wrote them.
fn capture_variants(target: &mut Target, count: usize, mut write_variant: impl FnMut(usize)) {
    for v in 0..count {
        write_variant(v);
        let files = target.slots.iter().map(|s| std::fs::read(&s.path).unwrap()).collect();
        target.variants.push(files);
    }
}

// ---- PNG ----------------------------------------------------------------------------------------

const PNG_MAGIC: &[u8] = b"\x89PNG\r\n\x1a\n";

fn png(img: image::DynamicImage) -> Vec<u8> {
    let mut buf = std::io::Cursor::new(Vec::new());
    img.write_to(&mut buf, image::ImageFormat::Png).unwrap();
    buf.into_inner()
}

fn png16(width: u32, height: u32, value: impl Fn(u32, u32) -> u16) -> Vec<u8> {
    png(image::DynamicImage::ImageLuma16(image::ImageBuffer::from_fn(width, height, |x, y| {
        image::Luma([value(x, y)])
    })))
}

fn crc32(bytes: &[u8]) -> u32 {
    let mut c = !0u32;
    for &b in bytes {
        c ^= u32::from(b);
        for _ in 0..8 {
            c = if c & 1 != 0 { 0xedb8_8320 ^ (c >> 1) } else { c >> 1 };
        }
    }
    !c
}

/// Recomputes the CRC of every complete chunk, so that mutations reach the decoder.
fn fix_png_crcs(b: &mut [u8]) {
    let mut pos = PNG_MAGIC.len();
    while pos + 12 <= b.len() {
        let len = u32::from_be_bytes([b[pos], b[pos + 1], b[pos + 2], b[pos + 3]]) as usize;
        let Some(end) = (pos + 8).checked_add(len).filter(|e| e + 4 <= b.len()) else { break };
        let crc = crc32(&b[pos + 4..end]);
        b[end..end + 4].copy_from_slice(&crc.to_be_bytes());
        pos = end + 4;
    }
}

const PNG_SIZES: [u32; 12] =
    [0, 1, 2, 3, 0x7fff_ffff, 0x8000_0000, u32::MAX, 65_535, 65_536, 100_000, 16_384, 1 << 20];

/// For PNG inputs: now and then a huge or odd declared size in IHDR, and mostly valid CRCs.
fn png_tweak(input: &mut Input, rng: &mut Rng) {
    let b = &mut input.bytes;
    if !b.starts_with(PNG_MAGIC) {
        return;
    }
    if b.len() >= 24 && &b[12..16] == b"IHDR" && rng.chance(0.25) {
        let (w, h) = (*rng.pick(&PNG_SIZES), *rng.pick(&PNG_SIZES));
        match rng.below(3) {
            0 => b[16..20].copy_from_slice(&w.to_be_bytes()),
            1 => b[20..24].copy_from_slice(&h.to_be_bytes()),
            _ => {
                b[16..20].copy_from_slice(&w.to_be_bytes());
                b[20..24].copy_from_slice(&h.to_be_bytes());
            }
        }
        input.ops.push(format!("IHDR size {w}×{h} (or one of them)"));
    }
    if rng.chance(0.8) {
        fix_png_crcs(b);
        input.ops.push("CRCs fixed".into());
    }
}

fn png_variants() -> Vec<Vec<u8>> {
    vec![
        png16(5, 4, |x, y| (x * 1000 + y * 17) as u16),
        png16(1, 1, |_, _| 1234),
        png16(13, 2, |x, _| if x % 3 == 0 { 0 } else { u16::MAX - x as u16 }),
        png(image::DynamicImage::ImageLuma8(image::GrayImage::from_fn(3, 3, |x, _| image::Luma([x as u8])))),
        png(image::DynamicImage::ImageRgb8(image::RgbImage::new(2, 2))),
    ]
}

#[test]
fn depth_png16() {
    let dir = tempdir();
    let path = dir.path().join("depth.png");
    let p = path.clone();
    let mut t = Target::new("read_png16", 1, dir, Box::new(move || message(read_png16(&p, 0.001, true))));
    t.slots.push(Slot::new(&path, Kind::Binary));
    t.variants = png_variants().into_iter().map(|v| vec![v]).collect();
    t.tweak = Some(Box::new(png_tweak));
    fuzz("depth_png16", t);
}

// ---- COLMAP dense depth ---------------------------------------------------------------------------

fn colmap_depth(width: u32, height: u32, channels: u32, header: &str) -> Vec<u8> {
    let mut bytes = header.as_bytes().to_vec();
    for i in 0..width * height * channels {
        bytes.extend((1.0 + i as f32 * 0.5).to_le_bytes());
    }
    bytes
}

const HEADER_FIELDS: [&str; 14] = [
    "0",
    "1",
    "3",
    "-1",
    "65536",
    "1000000000",
    "2147483648",
    "4294967295",
    "4294967296",
    "99999999999999999999",
    " 7 ",
    "",
    "1e3",
    "+4",
];

/// Rewrites a field of a `width&height&channels&` header now and then.
fn colmap_header_tweak(input: &mut Input, rng: &mut Rng) {
    if !rng.chance(0.3) {
        return;
    }
    let b = &mut input.bytes;
    let amps: Vec<usize> =
        b.iter().take(64).enumerate().filter(|(_, &c)| c == b'&').map(|(i, _)| i).collect();
    if amps.len() < 3 {
        return;
    }
    let field = rng.below(3);
    let start = if field == 0 { 0 } else { amps[field - 1] + 1 };
    let new = *rng.pick(&HEADER_FIELDS);
    b.splice(start..amps[field], new.bytes());
    input.ops.push(format!("header field {field} = {new:?}"));
    if rng.chance(0.5) {
        let amps: Vec<usize> =
            b.iter().take(64).enumerate().filter(|(_, &c)| c == b'&').map(|(i, _)| i).collect();
        if amps.len() >= 2 {
            let big = *rng.pick(&["2147483648", "4294967295", "1000000000", "65536"]);
            let other = 1 - field.min(1);
            let start = if other == 0 { 0 } else { amps[0] + 1 };
            b.splice(start..amps[other], big.bytes());
            input.ops.push(format!("header field {other} = {big:?}"));
        }
    }
}

#[test]
fn colmap_depth_bin() {
    let dir = tempdir();
    let path = dir.path().join("a.jpg.geometric.bin");
    let p = path.clone();
    let mut t = Target::new("read_colmap_bin", 2, dir, Box::new(move || message(read_colmap_bin(&p))));
    t.slots.push(Slot::new(&path, Kind::Binary));
    t.variants = vec![
        vec![colmap_depth(4, 3, 1, "4&3&1&")],
        vec![colmap_depth(1, 1, 1, "1&1&1&")],
        vec![colmap_depth(2, 5, 1, " 2& 5 &1&")],
        vec![colmap_depth(3, 2, 3, "3&2&3&")],
    ];
    t.tweak = Some(Box::new(colmap_header_tweak));
    fuzz("colmap_depth_bin", t);
}

// ---- COLMAP sparse models -------------------------------------------------------------------------

fn image(id: u32, camera_id: u32, name: &str, axis_angle: [f64; 3], points2d: Vec<Point2D>) -> ColmapImage {
    let q = UnitQuaternion::from_scaled_axis(Vector3::from(axis_angle));
    ColmapImage {
        id,
        qvec: [q.w, q.i, q.j, q.k],
        tvec: [0.5, -1.0, 2.0],
        camera_id,
        name: name.into(),
        points2d,
    }
}

fn sample_model() -> Model {
    let p = |x: f64, y: f64, id: Option<u64>| Point2D { xy: [x, y], point3d_id: id };
    Model {
        cameras: vec![
            camera(1, CameraModel::Pinhole, 8, 6, &[5.0, 5.1, 4.0, 3.0]),
            camera(2, CameraModel::SimplePinhole, 320, 240, &[250.0, 160.0, 120.0]),
            camera(3, CameraModel::OpenCv, 64, 48, &[40.0, 41.0, 32.0, 24.0, 0.0, 0.0, 0.0, 0.0]),
            camera(4, CameraModel::RadialFisheye, 64, 48, &[40.0, 32.0, 24.0, 0.1, -0.01]),
        ],
        images: vec![
            image(5, 1, "a.jpg", [0.1, -0.4, 0.2], vec![p(10.25, 20.5, Some(7)), p(1.0, 2.0, None)]),
            image(2, 2, "b c.jpg", [0.0, 0.3, 0.0], vec![p(3.0, 4.0, Some(8))]),
            image(9, 3, "d.png", [0.0, 0.0, 0.0], vec![]),
        ],
        points: vec![
            ColmapPoint3D {
                id: 7,
                xyz: [1.0, 2.0, 3.5],
                rgb: [255, 0, 17],
                error: 0.75,
                track: vec![
                    TrackElement { image_id: 5, point2d_idx: 0 },
                    TrackElement { image_id: 2, point2d_idx: 0 },
                ],
            },
            ColmapPoint3D { id: 8, xyz: [-1.0, 0.0, 0.0], rgb: [1, 2, 3], error: 0.0, track: vec![] },
        ],
    }
}

fn one_image_model() -> Model {
    Model {
        cameras: vec![camera(1, CameraModel::Pinhole, 8, 6, &[5.0, 5.1, 4.0, 3.0])],
        images: vec![image(1, 1, "a.jpg", [0.1, -0.4, 0.2], vec![])],
        points: vec![],
    }
}

fn empty_model() -> Model {
    Model { cameras: vec![], images: vec![], points: vec![] }
}

#[test]
fn colmap_binary_model() {
    let dir = tempdir();
    let model_dir = dir.path().join("sparse");
    let d = model_dir.clone();
    let mut t = Target::new("COLMAP binary model", 3, dir, Box::new(move || message(read_colmap_model(&d))));
    for name in ["cameras.bin", "images.bin", "points3D.bin"] {
        t.slots.push(Slot::new(model_dir.join(name), Kind::Binary));
    }
    t.variants = [sample_model(), one_image_model(), empty_model()]
        .iter()
        .map(|m| colmap_binary(m).to_vec())
        .collect();
    std::fs::create_dir_all(&model_dir).unwrap();
    fuzz("colmap_binary_model", t);
}

#[test]
fn colmap_text_model() {
    let dir = tempdir();
    let model_dir = dir.path().join("sparse");
    let d = model_dir.clone();
    let mut t = Target::new("COLMAP text model", 4, dir, Box::new(move || message(read_colmap_model(&d))));
    for name in ["cameras.txt", "images.txt", "points3D.txt"] {
        t.slots.push(Slot::new(model_dir.join(name), Kind::Text));
    }
    t.variants = [sample_model(), one_image_model(), empty_model()]
        .iter()
        .map(|m| colmap_text(m).into_iter().map(String::into_bytes).collect())
        .collect();
    std::fs::create_dir_all(&model_dir).unwrap();
    fuzz("colmap_text_model", t);
}

/// A dense workspace of one image whose depth map header (read alone by the workspace reader)
/// is the input; the frames' depth is then read whole.
#[test]
fn colmap_workspace_depth() {
    let dir = tempdir();
    let ws = dir.path().join("ws");
    write_colmap_text(&ws.join("sparse"), &one_image_model());
    let depth = ws.join("stereo/depth_maps/a.jpg.geometric.bin");
    let w = ws.clone();
    let mut t = Target::new(
        "read_colmap_workspace (depth headers)",
        5,
        dir,
        Box::new(move || load_all(read_colmap_workspace(&w, ColmapDepthKind::Geometric))),
    );
    t.slots.push(slot_of(&t, &depth, Kind::Binary));
    t.variants = vec![vec![colmap_depth(8, 6, 1, "8&6&1&")], vec![colmap_depth(4, 3, 1, "4&3&1&")]];
    t.tweak = Some(Box::new(colmap_header_tweak));
    std::fs::create_dir_all(depth.parent().unwrap()).unwrap();
    fuzz("colmap_workspace_depth", t);
}

// ---- MegaDepth HDF5 -------------------------------------------------------------------------------

fn h5(build: impl FnOnce(&mut hdf5_pure::FileBuilder)) -> Vec<u8> {
    let dir = tempdir();
    let path = dir.path().join("x.h5");
    let mut builder = hdf5_pure::FileBuilder::new();
    build(&mut builder);
    builder.write(&path).unwrap();
    std::fs::read(&path).unwrap()
}

/// Bob Jenkins' lookup3 `hashlittle` (seed 0): HDF5's metadata checksum.
fn lookup3(data: &[u8]) -> u32 {
    let word = |b: &[u8]| u32::from_le_bytes([b[0], b[1], b[2], b[3]]);
    let mut a = 0xdead_beefu32.wrapping_add(data.len() as u32);
    let (mut b, mut c) = (a, a);
    let mut k = data;
    while k.len() > 12 {
        a = a.wrapping_add(word(&k[0..]));
        b = b.wrapping_add(word(&k[4..]));
        c = c.wrapping_add(word(&k[8..]));
        a = a.wrapping_sub(c) ^ c.rotate_left(4);
        c = c.wrapping_add(b);
        b = b.wrapping_sub(a) ^ a.rotate_left(6);
        a = a.wrapping_add(c);
        c = c.wrapping_sub(b) ^ b.rotate_left(8);
        b = b.wrapping_add(a);
        a = a.wrapping_sub(c) ^ c.rotate_left(16);
        c = c.wrapping_add(b);
        b = b.wrapping_sub(a) ^ a.rotate_left(19);
        a = a.wrapping_add(c);
        c = c.wrapping_sub(b) ^ b.rotate_left(4);
        b = b.wrapping_add(a);
        k = &k[12..];
    }
    if k.is_empty() {
        return c;
    }
    let mut tail = [0u8; 12];
    tail[..k.len()].copy_from_slice(k);
    a = a.wrapping_add(word(&tail[0..]));
    b = b.wrapping_add(word(&tail[4..]));
    c = c.wrapping_add(word(&tail[8..]));
    c = (c ^ b).wrapping_sub(b.rotate_left(14));
    a = (a ^ c).wrapping_sub(c.rotate_left(11));
    b = (b ^ a).wrapping_sub(a.rotate_left(25));
    c = (c ^ b).wrapping_sub(b.rotate_left(16));
    a = (a ^ c).wrapping_sub(c.rotate_left(4));
    b = (b ^ a).wrapping_sub(a.rotate_left(14));
    (c ^ b).wrapping_sub(b.rotate_left(24))
}

/// Writes the checksum of `b[at..at + len]` after it, when it fits.
fn stamp(b: &mut [u8], at: usize, len: usize) {
    if at.checked_add(len).is_some_and(|end| end + 4 <= b.len()) {
        let c = lookup3(&b[at..at + len]);
        b[at + len..at + len + 4].copy_from_slice(&c.to_le_bytes());
    }
}

fn find_all<'a>(b: &'a [u8], sig: &'a [u8]) -> impl Iterator<Item = usize> + 'a {
    b.windows(sig.len()).enumerate().filter(move |(_, w)| *w == sig).map(|(i, _)| i)
}

/// Recomputes the checksums of the structures hdf5-pure writes in these small files (the
/// version 2/3 superblock, version 2 object headers, fixed-array chunk indices), so that
/// mutations of their fields (a dataspace's dimensions, a layout's address) reach the reader.
fn fix_h5_checksums(b: &mut [u8]) {
    if b.starts_with(b"\x89HDF\r\n\x1a\n") && b.len() > 10 && matches!(b[8], 2 | 3) {
        stamp(b, 0, 12 + 4 * b[9] as usize);
    }
    let headers: Vec<usize> = find_all(b, b"OHDR").collect();
    for at in headers {
        let Some(&[version, flags]) = b.get(at + 4..at + 6) else { continue };
        if version != 2 {
            continue;
        }
        let mut p = at + 6 + if flags & 0x20 != 0 { 16 } else { 0 } + if flags & 0x10 != 0 { 4 } else { 0 };
        let width = 1usize << (flags & 3);
        let Some(size) = b.get(p..p + width) else { continue };
        let size = size.iter().rev().fold(0u64, |s, &x| s << 8 | u64::from(x));
        p += width;
        if let Ok(size) = usize::try_from(size) {
            stamp(b, at, (p - at).saturating_add(size));
        }
    }
    let headers: Vec<usize> = find_all(b, b"FAHD").collect();
    for at in headers {
        stamp(b, at, 24);
        let (Some(&entry), Some(n)) = (b.get(at + 6), b.get(at + 8..at + 16)) else { continue };
        let n = u64::from_le_bytes(n.try_into().unwrap());
        let blocks: Vec<usize> = find_all(b, b"FADB").collect();
        for block in blocks {
            if let Some(len) = usize::try_from(n).ok().and_then(|n| n.checked_mul(entry.into())) {
                stamp(b, block, 14usize.saturating_add(len));
            }
        }
    }
}

fn h5_tweak(input: &mut Input, rng: &mut Rng) {
    if rng.chance(0.8) {
        fix_h5_checksums(&mut input.bytes);
        input.ops.push("checksums fixed".into());
    }
}

fn depth_values(n: usize) -> Vec<f32> {
    (0..n).map(|i| if i % 5 == 0 { 0.0 } else { 1.0 + i as f32 * 0.37 }).collect()
}

fn h5_variants() -> Vec<Vec<u8>> {
    let variants = vec![
        h5(|b| {
            b.create_dataset("depth").with_f32_data(&depth_values(12)).with_shape(&[3, 4]);
        }),
        h5(|b| {
            let v: Vec<f64> = depth_values(10).into_iter().map(f64::from).collect();
            b.create_dataset("depth").with_f64_data(&v).with_shape(&[2, 5]);
        }),
        h5(|b| {
            b.create_dataset("depth")
                .with_f32_data(&depth_values(128))
                .with_shape(&[8, 16])
                .with_chunks(&[4, 8])
                .with_deflate(6);
        }),
        h5(|b| {
            b.create_dataset("depth")
                .with_f32_data(&depth_values(48))
                .with_shape(&[6, 8])
                .with_chunks(&[3, 8]);
        }),
        h5(|b| {
            b.create_dataset("depth").with_i32_data(&[1, 2, 3, 4, 5, 6]).with_shape(&[2, 3]);
        }),
        h5(|b| {
            b.create_dataset("depth").with_f32_data(&depth_values(8)).with_shape(&[2, 2, 2]);
        }),
        h5(|b| {
            b.create_dataset("other").with_f32_data(&depth_values(4)).with_shape(&[2, 2]);
        }),
    ];
    for v in &variants {
        let mut fixed = v.clone();
        fix_h5_checksums(&mut fixed);
        assert!(fixed == *v, "the checksum fix-up changes a valid file");
    }
    variants
}

#[test]
fn megadepth_h5() {
    let dir = tempdir();
    let path = dir.path().join("depth.h5");
    let p = path.clone();
    let mut t = Target::new("read_megadepth_h5", 6, dir, Box::new(move || message(read_megadepth_h5(&p))));
    t.slots.push(Slot::new(&path, Kind::Binary));
    t.variants = h5_variants().into_iter().map(|v| vec![v]).collect();
    t.tweak = Some(Box::new(h5_tweak));
    fuzz("megadepth_h5", t);
}

/// A MegaDepth dense folder of one image: its depth's size is read from the HDF5 metadata
/// alone (the streaming reader), then the depth is read whole.
#[test]
fn megadepth_dense_folder() {
    let dir = tempdir();
    let dense = dir.path().join("0001/dense0");
    write_colmap_text(&dense.join("sparse"), &one_image_model());
    let depth = dense.join("depths/a.h5");
    let d = dense.clone();
    let mut t = Target::new(
        "read_megadepth (depth metadata)",
        7,
        dir,
        Box::new(move || load_all(read_megadepth(&d))),
    );
    t.slots.push(slot_of(&t, &depth, Kind::Binary));
    t.variants = h5_variants().into_iter().take(4).map(|v| vec![v]).collect();
    t.tweak = Some(Box::new(h5_tweak));
    std::fs::create_dir_all(depth.parent().unwrap()).unwrap();
    fuzz("megadepth_dense_folder", t);
}

// ---- TUM RGB-D ------------------------------------------------------------------------------------

#[test]
fn tum_sequence() {
    let dir = tempdir();
    let seq = dir.path().join("rgbd_dataset_freiburg1_xyz");
    let (mut rgb, mut depth) =
        (String::from("# color images\n# timestamp filename\n"), String::from("# depth maps\n"));
    for i in 0..4 {
        let t = 1_305_031_102.175 + i as f64 / 30.0;
        rgb += &format!("{t:.6} rgb/{t:.6}.png\n");
        write(&seq.join(format!("rgb/{t:.6}.png")), b"colour");
        let t = t + 0.011;
        depth += &format!("{t:.6} depth/{t:.6}.png\n");
        write(&seq.join(format!("depth/{t:.6}.png")), png16(4, 3, |x, y| (5000 + x * 100 + y) as u16));
    }
    let mut truth = String::from("# ground truth trajectory\n# timestamp tx ty tz qx qy qz qw\n");
    for i in 0..16 {
        let t = 1_305_031_102.16 + i as f64 * 0.01;
        let q = UnitQuaternion::from_scaled_axis(Vector3::new(0.1 * i as f64, -0.2, 0.3));
        truth +=
            &format!("{t:.4} 1.3405 0.6266 {:.4} {} {} {} {}\n", 1.6 + i as f64 * 0.01, q.i, q.j, q.k, q.w);
    }
    let s = seq.clone();
    let mut t =
        Target::new("read_tum", 8, dir, Box::new(move || load_all(read_tum(&s, &TumOptions::default()))));
    for name in ["rgb.txt", "depth.txt", "groundtruth.txt"] {
        t.slots.push(Slot::new(seq.join(name), Kind::Text));
    }
    // A list may name an absolute path; the error then names that path.
    t.accept = Some(|message| message.starts_with('/'));
    let compact = |s: &str| s.lines().filter(|l| !l.starts_with('#')).collect::<Vec<_>>().join("\n");
    t.variants = vec![
        vec![rgb.clone().into_bytes(), depth.clone().into_bytes(), truth.clone().into_bytes()],
        vec![compact(&rgb).into_bytes(), compact(&depth).into_bytes(), compact(&truth).into_bytes()],
    ];
    fuzz("tum_sequence", t);
}

// ---- 7-Scenes folders -----------------------------------------------------------------------------

fn pose_text(i: usize, one_line: bool) -> String {
    let r = Rotation3::from_euler_angles(0.1 * i as f64, -0.2, 0.3);
    let mut m = Matrix4::identity();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(r.matrix());
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(&Vector3::new(i as f64, 1.0, -2.0));
    let rows: Vec<String> = (0..4)
        .map(|r| format!("{:e}\t{:e}\t{:e}\t{:e}", m[(r, 0)], m[(r, 1)], m[(r, 2)], m[(r, 3)]))
        .collect();
    if one_line {
        rows.join(" ") + "\n"
    } else {
        rows.join("\n") + "\n"
    }
}

fn write_frame(dir: &Path, i: usize) {
    write(&dir.join(format!("frame-{i:06}.color.png")), b"colour");
    write(&dir.join(format!("frame-{i:06}.depth.png")), png16(4, 3, |x, y| (500 + x * 10 + y) as u16));
    write(&dir.join(format!("frame-{i:06}.pose.txt")), pose_text(i, false));
    write(&dir.join("camera-intrinsics.txt"), "3 0 1.5\n0 3 1\n0 0 1\n");
}

#[test]
fn frame_folder() {
    let dir = tempdir();
    let frames = dir.path().join("frames");
    for i in 0..2 {
        write_frame(&frames, i);
    }
    let f = frames.clone();
    let mut t =
        Target::new("read_frame_folder", 9, dir, Box::new(move || load_all(read_frame_folder(&f, None))));
    t.slots.push(Slot::new(frames.join("frame-000000.pose.txt"), Kind::Text));
    t.slots.push(Slot::new(frames.join("camera-intrinsics.txt"), Kind::Text));
    t.slots.push(Slot::new(frames.join("frame-000000.depth.png"), Kind::Binary));
    t.variants = vec![
        vec![
            pose_text(0, false).into_bytes(),
            b"3 0 1.5\n0 3 1\n0 0 1\n".to_vec(),
            png16(4, 3, |x, _| 700 + x as u16),
        ],
        vec![
            pose_text(0, true).into_bytes(),
            b"# K\n3.0e0 0.0 1.5\t0 3 1 0 0 1".to_vec(),
            png16(4, 3, |x, y| if x == y { 0 } else { u16::MAX - 1 }),
        ],
    ];
    t.tweak = Some(Box::new(|input, rng| {
        if input.slot == 2 {
            png_tweak(input, rng);
        }
    }));
    fuzz("frame_folder", t);
}

#[test]
fn seven_scenes_splits() {
    let dir = tempdir();
    let scene = dir.path().join("chess");
    write_frame(&scene.join("seq-01"), 0);
    write_frame(&scene.join("seq-02"), 3);
    let s = scene.clone();
    let mut t = Target::new(
        "read_seven_scenes (splits)",
        10,
        dir,
        Box::new(move || message(read_seven_scenes(&s, None))),
    );
    // Two files of one format and parser: 100,000 inputs between them.
    t.cases = 50_000;
    t.slots.push(Slot::new(scene.join("TrainSplit.txt"), Kind::Text));
    t.slots.push(Slot::new(scene.join("TestSplit.txt"), Kind::Text));
    t.variants = vec![
        vec![b"sequence1\n".to_vec(), b"sequence2\n".to_vec()],
        vec![b"# train\nsequence1\nsequence02\n\n".to_vec(), b"  sequence2  \n".to_vec()],
    ];
    fuzz("seven_scenes_splits", t);
}

// ---- pair lists, pair CSVs, matrices, overlap folders ------------------------------------------

#[test]
fn pair_list() {
    let dir = tempdir();
    let path = dir.path().join("pairs.txt");
    let p = path.clone();
    let mut t = Target::new("read_pair_list", 11, dir, Box::new(move || message(read_pair_list(&p))));
    t.slots.push(Slot::new(&path, Kind::Text));
    t.variants = vec![
        vec![b"a b 0.500000\nb a 0.250000\n".to_vec()],
        vec![b"# pairs\n\nx/1.jpg y/2.jpg 1.000000\ny/2.jpg x/1.jpg 0.000000\n  x z 0.123456  \n".to_vec()],
    ];
    fuzz("pair_list", t);
}

fn record(a: &str, b: &str, nso: f64) -> PairRecord {
    PairRecord {
        name_a: a.into(),
        name_b: b.into(),
        nso_ab: nso,
        nso_ba: nso / 2.0,
        hits_ab: 120,
        hits_ba: 60,
        points_a: 5000,
        points_b: 4990,
        frustum_ab: 0.75,
        frustum_ba: 0.5,
        measures: Default::default(),
    }
}

#[test]
fn pair_csv() {
    let dir = tempdir();
    let path = dir.path().join("pairs.csv");
    let p = path.clone();
    let mut t = Target::new("read_pair_csv", 12, dir, Box::new(move || message(read_pair_csv(&p))));
    t.slots.push(Slot::new(&path, Kind::Csv));
    capture_variants(&mut t, 2, |v| {
        let records = if v == 0 {
            vec![record("a", "b", 0.5), record("a", "c", 0.0), record("b", "c", 1.0)]
        } else {
            vec![record("x y", "z,\"w\"", 0.125)]
        };
        scenes::pairs::write_pair_csv(&path, &[], &records).unwrap();
    });
    fuzz("pair_csv", t);
}

#[test]
fn overlap_matrix_npy() {
    let dir = tempdir();
    let npy = dir.path().join("nso.npy");
    let p = npy.clone();
    let mut t =
        Target::new("OverlapMatrix::read", 13, dir, Box::new(move || message(OverlapMatrix::read(&p))));
    t.slots.push(Slot::new(&npy, Kind::Binary));
    t.slots.push(Slot::new(scenes::pairs::names_path(&npy), Kind::Text));
    capture_variants(&mut t, 2, |v| {
        let names: Vec<String> =
            if v == 0 { vec!["a".into(), "b".into(), "c".into()] } else { vec!["x".into()] };
        let mut m = OverlapMatrix::new(names);
        m.set(0, 0, 1.0);
        if v == 0 {
            m.set(0, 2, 0.25);
            m.set(2, 1, 0.5);
        }
        m.write(&npy).unwrap();
    });
    fuzz("overlap_matrix_npy", t);
}

#[test]
fn listed_pairs() {
    let dir = tempdir();
    let out = dir.path().join("overlap");
    let o = out.clone();
    let mut t = Target::new(
        "ListedPairs::read",
        14,
        dir,
        Box::new(move || message(ListedPairs::read(&o).and_then(|l| l.matrix()))),
    );
    t.slots.push(Slot::new(out.join("overlap.json"), Kind::Json));
    t.slots.push(Slot::new(out.join("nso.names.txt"), Kind::Text));
    t.slots.push(Slot::new(out.join("pairs.csv"), Kind::Csv));
    t.names.extend(["overlap.json", "nso.names.txt", "pairs.csv"].map(String::from));
    capture_variants(&mut t, 3, |v| {
        let (listed, selection, names, records) = match v {
            0 => (
                "all",
                PairSelection::All,
                "a\nb\nc\n",
                vec![record("a", "b", 0.5), record("a", "c", 0.0), record("b", "c", 1.0)],
            ),
            1 => {
                ("nonzero", PairSelection::Between { first: 1 }, "q\ng1\ng2\n", vec![record("q", "g2", 0.25)])
            }
            _ => (
                "nonzero",
                PairSelection::Sampled { per_image: 2, seed: 7 },
                "a\nb\n",
                vec![record("b", "a", 0.75)],
            ),
        };
        let config = OverlapConfig { selection, ..OverlapConfig::default() };
        let json = serde_json::json!({ "listed": listed, "config": config, "frames": 3 });
        write(&out.join("overlap.json"), serde_json::to_vec_pretty(&json).unwrap());
        write(&out.join("nso.names.txt"), names);
        scenes::pairs::write_pair_csv(&out.join("pairs.csv"), &[], &records).unwrap();
    });
    fuzz("listed_pairs", t);
}

// ---- retrieval pairs (hloc, kapture) ------------------------------------------------------

#[test]
fn hloc_pairs() {
    let dir = tempdir();
    let path = dir.path().join("pairs-netvlad.txt");
    let p = path.clone();
    let mut t = Target::new("read_hloc_pairs", 18, dir, Box::new(move || message(read_hloc_pairs(&p))));
    t.slots.push(Slot::new(&path, Kind::Text));
    capture_variants(&mut t, 1, |_| {
        write_retrieval_pairs(&path, &retrieval_pairs(4), PairsFormat::Hloc).unwrap()
    });
    t.variants.push(vec![b"# pairs\n\n  a.jpg\tb.jpg  \nb.jpg a.jpg\n".to_vec()]);
    fuzz("hloc_pairs", t);
}

#[test]
fn kapture_pairs() {
    let dir = tempdir();
    let path = dir.path().join("pairs.txt");
    let p = path.clone();
    let mut t = Target::new("read_kapture_pairs", 19, dir, Box::new(move || message(read_kapture_pairs(&p))));
    t.slots.push(Slot::new(&path, Kind::Csv));
    capture_variants(&mut t, 1, |_| {
        write_retrieval_pairs(&path, &retrieval_pairs(4), PairsFormat::Kapture).unwrap()
    });
    t.variants.push(vec![
        b"# kapture format: 1.0\nq/a.jpg,m/b c.jpg,0.5\n\n# x\nq/b.jpg , m/a.jpg , -1e-3\n".to_vec(),
    ]);
    fuzz("kapture_pairs", t);
}

// ---- resume logs and shards -------------------------------------------------------------------

fn pairs_hash(pairs: &[(u32, u32)]) -> String {
    let fnv =
        |h: u64, bytes: &[u8]| bytes.iter().fold(h, |h, &b| (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3));
    let h =
        pairs.iter().fold(0xcbf2_9ce4_8422_2325, |h, (i, j)| fnv(fnv(h, &i.to_le_bytes()), &j.to_le_bytes()));
    format!("{h:016x}")
}

fn job_key(selection: PairSelection, pairs: &[(u32, u32)]) -> JobKey {
    JobKey {
        config: OverlapConfig { selection, ..OverlapConfig::default() },
        frames: vec!["a".into(), "b".into(), "c".into()],
        fingerprints: vec!["00f1".into(), "00f2".into(), "00f3".into()],
        pairs: pairs.len(),
        pairs_hash: pairs_hash(pairs),
    }
}

fn directed(i: u32, j: u32) -> Directed {
    Directed {
        weighted: f64::from(i + 2 * j) * 0.1,
        hits: i + j,
        points: 50,
        frustum: 0.5,
        pruned: i == 2,
        measures: Default::default(),
    }
}

/// The columns (one per target) of `pairs`, both directions.
fn columns(pairs: &[(u32, u32)], targets: impl Fn(u32) -> bool) -> Vec<ColumnOf<Directed>> {
    let mut by_target: std::collections::BTreeMap<u32, Vec<(u32, Directed)>> = Default::default();
    for &(i, j) in pairs {
        by_target.entry(j).or_default().push((i, directed(i, j)));
        by_target.entry(i).or_default().push((j, directed(j, i)));
    }
    by_target
        .into_iter()
        .filter(|(t, _)| targets(*t))
        .map(|(target, mut results)| {
            results.sort_by_key(|r| r.0);
            ColumnOf { target, results }
        })
        .collect()
}

const ALL_PAIRS: [(u32, u32); 3] = [(0, 1), (0, 2), (1, 2)];
const SAMPLED_PAIRS: [(u32, u32); 2] = [(0, 1), (1, 2)];

#[test]
fn resume_log() {
    let dir = tempdir();
    let path = dir.path().join(scenes::ground_truth::RESUME_LOG);
    let key = job_key(PairSelection::All, &ALL_PAIRS);
    let (p, k) = (path.clone(), key.clone());
    let mut t = Target::new(
        "ResultLog::open",
        15,
        dir,
        Box::new(move || message(ResultLog::open(&p, &k, Shard::WHOLE))),
    );
    t.slots.push(Slot::new(&path, Kind::Json));
    t.rewrites = true;
    capture_variants(&mut t, 2, |v| {
        let _ = std::fs::remove_file(&path);
        let (mut log, done) = ResultLog::open(&path, &key, Shard::WHOLE).unwrap();
        assert!(done.is_empty());
        let cols = columns(&ALL_PAIRS, |target| v == 0 || target != 1);
        log.append(&cols).unwrap();
    });
    fuzz("resume_log", t);
}

#[test]
fn shards() {
    let dir = tempdir();
    let dirs = [dir.path().join("shard0"), dir.path().join("shard1")];
    let ds = dirs.to_vec();
    let mut t = Target::new("read_shards", 16, dir, Box::new(move || message(read_shards(&ds))));
    // Two folders of two files each: 100,000 inputs for each of the two formats.
    t.cases = 50_000;
    for d in &dirs {
        t.slots.push(Slot::new(d.join(scenes::ground_truth::SHARD_FILE), Kind::Json));
    }
    for d in &dirs {
        t.slots.push(Slot::new(d.join(scenes::ground_truth::SHARD_PAIRS_FILE), Kind::Json));
    }
    capture_variants(&mut t, 2, |v| {
        let (selection, pairs): (_, &[(u32, u32)]) = if v == 0 {
            (PairSelection::All, &ALL_PAIRS)
        } else {
            (PairSelection::Sampled { per_image: 1, seed: 3 }, &SAMPLED_PAIRS)
        };
        write_shard_set(&dirs, &job_key(selection, pairs), pairs);
        read_shards(&dirs).unwrap();
    });
    fuzz("shards", t);
}

// ---- regressions: the minimal inputs of the bugs found ----------------------------------------

/// Two finished shards of one job over frames `a`, `b`, `c` (all pairs, or two sampled ones).
fn write_shard_set(dirs: &[std::path::PathBuf], key: &JobKey, pairs: &[(u32, u32)]) {
    for (s, d) in dirs.iter().enumerate() {
        std::fs::create_dir_all(d).unwrap();
        let shard = Shard::new(s, dirs.len()).unwrap();
        let (mut log, _) = ResultLog::open(&d.join(scenes::ground_truth::RESUME_LOG), key, shard).unwrap();
        log.append(&columns(pairs, |target| (target < 2) == (s == 0))).unwrap();
        let meta = serde_json::json!({ "scene": "test", "split": "val" });
        log.finish_shard(d, key, shard, pairs, meta, &JobStats::default()).unwrap();
    }
}

/// Edits `shard.json` in `dir`, and the header of the pairs file beside it to match.
fn patch_shard(dir: &Path, edit: impl Fn(&mut serde_json::Value)) {
    let path = dir.join(scenes::ground_truth::SHARD_FILE);
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    edit(&mut v);
    std::fs::write(&path, serde_json::to_vec(&v).unwrap()).unwrap();
    let pairs = dir.join(scenes::ground_truth::SHARD_PAIRS_FILE);
    let text = std::fs::read_to_string(&pairs).unwrap();
    let (_, rest) = text.split_once('\n').unwrap();
    let header = serde_json::json!({ "key": v["key"], "shard": v["shard"] });
    std::fs::write(&pairs, format!("{header}\n{rest}")).unwrap();
}

fn set_shard(dir: &Path, index: u64, count: u64) {
    patch_shard(dir, |v| v["shard"] = serde_json::json!({ "index": index, "count": count }));
}

/// `read_shards` indexed its table of shards by the index a `shard.json` gives, unchecked:
/// `"shard": {"index": 11, "count": 2}` panicked (index out of bounds).
#[test]
fn regression_shard_index_beyond_count_is_an_error() {
    let dir = tempdir();
    let dirs = [dir.path().join("s0"), dir.path().join("s1")];
    write_shard_set(&dirs, &job_key(PairSelection::All, &ALL_PAIRS), &ALL_PAIRS);
    set_shard(&dirs[1], 11, 2);
    let err = read_shards(&dirs).unwrap_err().to_string();
    assert!(err.contains("shard.json") && err.contains("11/2"), "{err}");
    let err = ShardFiles::read(&dirs[1]).unwrap_err().to_string();
    assert!(err.contains("shard.json") && err.contains("need 0 ≤ I < N"), "{err}");
}

/// `read_shards` allocated a table of `count` entries, the count a `shard.json` gives:
/// `"count": 2^40` tried to allocate 16 TiB (2^60: a capacity overflow panic).
#[test]
fn regression_huge_shard_count_allocates_nothing() {
    fuzz::isolated("regression_huge_shard_count_allocates_nothing", || {
        let dir = tempdir();
        let dirs = [dir.path().join("s0"), dir.path().join("s1")];
        write_shard_set(&dirs, &job_key(PairSelection::All, &ALL_PAIRS), &ALL_PAIRS);
        for count in [1u64 << 40, 1 << 60] {
            set_shard(&dirs[0], 0, count);
            let err = read_shards(&dirs[..1]).unwrap_err().to_string();
            assert!(err.contains("missing") && err.contains("more"), "{err}");
        }
    });
}

/// `read_shards` listed every pair the key's frames imply before checking them against the
/// results read: a key of 20,000 frames (all pairs) listed 2·10^8 pairs (1.6 GB) for shards
/// holding 6 directed pairs.
#[test]
fn regression_shards_of_a_huge_key_are_refused_before_listing_its_pairs() {
    fuzz::isolated("regression_shards_of_a_huge_key_are_refused_before_listing_its_pairs", || {
        let dir = tempdir();
        let dirs = [dir.path().join("s0"), dir.path().join("s1")];
        write_shard_set(&dirs, &job_key(PairSelection::All, &ALL_PAIRS), &ALL_PAIRS);
        for d in &dirs {
            patch_shard(d, |v| {
                v["key"]["frames"] = (0..20_000).map(|i| format!("f{i}")).collect();
                v["key"]["fingerprints"] = vec!["0"; 20_000].into();
            });
        }
        let err = read_shards(&dirs).unwrap_err().to_string();
        assert!(err.contains("hold 6 directed pairs") && err.contains("199990000 pairs"), "{err}");
    });
}

/// `read_png16` decoded whatever size a PNG's header declared: a 1×1 PNG whose IHDR says
/// 16384×16384 (CRC fixed, 71 bytes) allocated the 512 MiB buffer (the image crate's limit)
/// before finding no pixels.
#[test]
fn regression_png_declaring_a_huge_size_allocates_nothing() {
    fuzz::isolated("regression_png_declaring_a_huge_size_allocates_nothing", || {
        let dir = tempdir();
        let path = dir.path().join("depth.png");
        let mut bytes = png16(1, 1, |_, _| 1234);
        bytes[16..24].copy_from_slice(&[0, 0, 0x40, 0, 0, 0, 0x40, 0]);
        fix_png_crcs(&mut bytes);
        write(&path, &bytes);
        let err = read_png16(&path, 0.001, true).unwrap_err().to_string();
        assert!(err.contains("depth.png") && err.contains("declares 16384×16384"), "{err}");
        // Real PNGs that compress very well are still read.
        write(&path, png16(2000, 1000, |_, _| 0));
        let ratio = 4e6 / std::fs::metadata(&path).unwrap().len() as f64;
        assert!(ratio > 100.0, "{ratio}");
        assert_eq!(read_png16(&path, 0.001, true).unwrap().width(), 2000);
    });
}

/// `read_megadepth_h5` read whatever shape the dataspace declared: the chunked 6×8 map with
/// its width set to 2^32 − 1 (checksums fixed, 496 bytes; chunks never written read as fill
/// values) allocated 96 GiB; the dense-folder reader then read the map whole.
#[test]
fn regression_h5_declaring_a_huge_shape_allocates_nothing() {
    fuzz::isolated("regression_h5_declaring_a_huge_shape_allocates_nothing", || {
        let dir = tempdir();
        let path = dir.path().join("depth.h5");
        let mut bytes = h5_variants().swap_remove(3);
        let dims = [6u64.to_le_bytes(), 8u64.to_le_bytes()].concat();
        let at: Vec<usize> = find_all(&bytes, &dims).collect();
        assert_eq!(at.len(), 1, "the dataspace's dimensions");
        bytes[at[0] + 8..at[0] + 16].copy_from_slice(&u64::from(u32::MAX).to_le_bytes());
        fix_h5_checksums(&mut bytes);
        write(&path, &bytes);
        let err = read_megadepth_h5(&path).unwrap_err().to_string();
        assert!(err.contains("depth.h5") && err.contains("declares 6×4294967295 values of 4 bytes"), "{err}");
    });
}

/// `read_colmap_bin` computed `width·height·4` in 64 bits: a header `2147483648&2147483648&1&`
/// wrapped to 0 bytes and passed the length check with no data (a panic with overflow checks).
#[test]
fn regression_colmap_depth_size_does_not_overflow() {
    let dir = tempdir();
    let path = dir.path().join("a.jpg.geometric.bin");
    write(&path, "2147483648&2147483648&1&");
    let err = read_colmap_bin(&path).unwrap_err().to_string();
    assert!(
        err.contains("header says 2147483648×2147483648×1 float32 (18446744073709551616 bytes)"),
        "{err}"
    );
}
