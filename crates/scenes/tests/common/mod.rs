//! Helpers shared by the reader tests: error messages, COLMAP models written as COLMAP
//! writes them (text and binary, the formats of its read_write_model), retrieval pairs.
#![allow(dead_code)]

use std::path::Path;

use scenes::readers::{CameraModel, ColmapCamera, ColmapImage, ColmapPoint3D};
use scenes::retrieval::RetrievalPair;
use scenes::ScenesError;

/// The error's message, asserting that it names `file` (and `file:line` when given).
pub fn message_naming(err: ScenesError, file: &Path, line: Option<usize>) -> String {
    let msg = err.to_string();
    let want = match line {
        Some(l) => format!("{}:{l}:", file.display()),
        None => file.display().to_string(),
    };
    assert!(msg.contains(&want), "`{msg}` does not name `{want}`");
    msg
}

/// A COLMAP sparse model to write.
pub struct ColmapModel {
    pub cameras: Vec<ColmapCamera>,
    pub images: Vec<ColmapImage>,
    pub points: Vec<ColmapPoint3D>,
}

pub fn camera(id: u32, model: CameraModel, width: u64, height: u64, params: &[f64]) -> ColmapCamera {
    ColmapCamera { id, model, width, height, params: params.to_vec() }
}

/// `cameras.txt`, `images.txt`, `points3D.txt`.
pub fn colmap_text(m: &ColmapModel) -> [String; 3] {
    let join = |v: &[f64]| v.iter().map(|p| p.to_string()).collect::<Vec<_>>().join(" ");
    let mut cameras = String::from("# Camera list with one line of data per camera:\n");
    for c in &m.cameras {
        cameras += &format!("{} {} {} {} {}\n", c.id, c.model.name(), c.width, c.height, join(&c.params));
    }
    let mut images = String::from("# Image list with two lines of data per image:\n# comment\n");
    for i in &m.images {
        images += &format!("{} {} {} {} {}\n", i.id, join(&i.qvec), join(&i.tvec), i.camera_id, i.name);
        let points: Vec<String> = i
            .points2d
            .iter()
            .map(|p| format!("{} {} {}", p.xy[0], p.xy[1], p.point3d_id.map_or(-1, |id| id as i64)))
            .collect();
        images += &(points.join(" ") + "\n");
    }
    let mut points = String::from("# 3D point list\n");
    for p in &m.points {
        let track: Vec<String> =
            p.track.iter().map(|t| format!("{} {}", t.image_id, t.point2d_idx)).collect();
        let [r, g, b] = p.rgb;
        points += &format!("{} {} {r} {g} {b} {} {}\n", p.id, join(&p.xyz), p.error, track.join(" "));
    }
    [cameras, images, points]
}

/// `cameras.bin`, `images.bin`, `points3D.bin`.
pub fn colmap_binary(m: &ColmapModel) -> [Vec<u8>; 3] {
    let f64s = |b: &mut Vec<u8>, v: &[f64]| v.iter().for_each(|x| b.extend(x.to_le_bytes()));
    let mut cameras = (m.cameras.len() as u64).to_le_bytes().to_vec();
    for c in &m.cameras {
        cameras.extend(c.id.to_le_bytes());
        cameras.extend(c.model.id().to_le_bytes());
        cameras.extend(c.width.to_le_bytes());
        cameras.extend(c.height.to_le_bytes());
        f64s(&mut cameras, &c.params);
    }
    let mut images = (m.images.len() as u64).to_le_bytes().to_vec();
    for i in &m.images {
        images.extend(i.id.to_le_bytes());
        f64s(&mut images, &i.qvec);
        f64s(&mut images, &i.tvec);
        images.extend(i.camera_id.to_le_bytes());
        images.extend(i.name.as_bytes());
        images.push(0);
        images.extend((i.points2d.len() as u64).to_le_bytes());
        for p in &i.points2d {
            f64s(&mut images, &p.xy);
            images.extend(p.point3d_id.unwrap_or(u64::MAX).to_le_bytes());
        }
    }
    let mut points = (m.points.len() as u64).to_le_bytes().to_vec();
    for p in &m.points {
        points.extend(p.id.to_le_bytes());
        f64s(&mut points, &p.xyz);
        points.extend(p.rgb);
        points.extend(p.error.to_le_bytes());
        points.extend((p.track.len() as u64).to_le_bytes());
        for t in &p.track {
            points.extend(t.image_id.to_le_bytes());
            points.extend(t.point2d_idx.to_le_bytes());
        }
    }
    [cameras, images, points]
}

/// Writes [`colmap_text`] into `dir` (created).
pub fn write_colmap_text(dir: &Path, m: &ColmapModel) {
    write_files(dir, &["cameras.txt", "images.txt", "points3D.txt"], colmap_text(m).map(String::into_bytes));
}

/// Writes [`colmap_binary`] into `dir` (created).
pub fn write_colmap_binary(dir: &Path, m: &ColmapModel) {
    write_files(dir, &["cameras.bin", "images.bin", "points3D.bin"], colmap_binary(m));
}

fn write_files(dir: &Path, names: &[&str; 3], contents: [Vec<u8>; 3]) {
    std::fs::create_dir_all(dir).unwrap();
    for (name, bytes) in names.iter().zip(contents) {
        std::fs::write(dir.join(name), bytes).unwrap();
    }
}

/// `n` retrieval pairs with names hloc and kapture accept.
pub fn retrieval_pairs(n: usize) -> Vec<RetrievalPair> {
    (0..n)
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
