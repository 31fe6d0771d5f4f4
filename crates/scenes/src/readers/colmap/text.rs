//! COLMAP's text model format: `cameras.txt`, `images.txt`, `points3D.txt`.

use std::collections::BTreeMap;
use std::path::Path;

use super::{CameraModel, ColmapCamera, ColmapImage, ColmapPoint3D, Point2D, TrackElement};
use crate::error::Result;
use crate::readers::text::{read_text, Line};

/// `CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]` lines.
pub(super) fn read_cameras(path: &Path) -> Result<BTreeMap<u32, ColmapCamera>> {
    let text = read_text(path)?;
    let mut cameras = BTreeMap::new();
    for line in Line::content(path, &text) {
        let fields = line.fields();
        let [id, model, width, height, params @ ..] = &fields[..] else {
            return Err(line.error(format!(
                "expected `CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]`, found {} fields",
                fields.len()
            )));
        };
        let id: u32 = line.parse(id, "a camera id")?;
        let model = CameraModel::from_name(model)
            .ok_or_else(|| line.error(format!("camera {id}: unknown camera model `{model}`")))?;
        if params.len() != model.num_params() {
            return Err(line.error(format!(
                "camera {id}: {model} takes {} parameters, found {}",
                model.num_params(),
                params.len()
            )));
        }
        let camera = ColmapCamera {
            id,
            model,
            width: line.parse(width, "the width")?,
            height: line.parse(height, "the height")?,
            params: params.iter().map(|p| line.number(p, "a camera parameter")).collect::<Result<_>>()?,
        };
        if cameras.insert(id, camera).is_some() {
            return Err(line.error(format!("camera {id} is defined twice")));
        }
    }
    Ok(cameras)
}

/// Two lines per image: `IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME`, then its 2D points
/// as `X Y POINT3D_ID` triples (possibly an empty line; `POINT3D_ID` −1 for none).
pub(super) fn read_images(
    path: &Path,
    cameras: &BTreeMap<u32, ColmapCamera>,
) -> Result<BTreeMap<u32, ColmapImage>> {
    let text = read_text(path)?;
    let mut lines = Line::all(path, &text);
    let mut images = BTreeMap::new();
    while let Some(line) = lines.by_ref().find(|l| !l.is_blank_or_comment()) {
        let fields = line.fields();
        let [id, qw, qx, qy, qz, tx, ty, tz, camera_id, _, ..] = &fields[..] else {
            return Err(line.error(format!(
                "expected `IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME`, found {} fields",
                fields.len()
            )));
        };
        let id: u32 = line.parse(id, "an image id")?;
        let camera_id = line.parse(camera_id, "a camera id")?;
        if !cameras.contains_key(&camera_id) {
            return Err(line.error(format!(
                "image {id} refers to camera {camera_id}, which cameras.txt does not define"
            )));
        }
        let image = ColmapImage {
            id,
            qvec: line.numbers_in([*qw, *qx, *qy, *qz], "an image pose")?,
            tvec: line.numbers_in([*tx, *ty, *tz], "an image pose")?,
            camera_id,
            // The name is the rest of the line, so that names with spaces survive.
            name: nth_field_onwards(line.text, 9).to_owned(),
            points2d: Vec::new(),
        };
        image.world_from_camera().map_err(|e| line.error(format!("image {id}: {e}")))?;
        let points_line = lines
            .next()
            .ok_or_else(|| line.error(format!("image {id}: the line of its 2D points is missing")))?;
        let image = ColmapImage { points2d: read_points2d(&points_line, id)?, ..image };
        if images.insert(id, image).is_some() {
            return Err(line.error(format!("image {id} is defined twice")));
        }
    }
    Ok(images)
}

fn read_points2d(line: &Line, image_id: u32) -> Result<Vec<Point2D>> {
    let fields = line.fields();
    if !fields.len().is_multiple_of(3) {
        return Err(line.error(format!(
            "image {image_id}: 2D points must be `X Y POINT3D_ID` triples, found {} fields",
            fields.len()
        )));
    }
    fields
        .chunks_exact(3)
        .map(|p| {
            let point3d: i64 = line.parse(p[2], "a 3D point id")?;
            let point3d_id = match point3d {
                -1 => None,
                id => Some(u64::try_from(id).map_err(|_| line.error(format!("invalid 3D point id {id}")))?),
            };
            Ok(Point2D { xy: line.numbers_in([p[0], p[1]], "a 2D point")?, point3d_id })
        })
        .collect()
}

/// `POINT3D_ID X Y Z R G B ERROR TRACK[]` lines, the track as `IMAGE_ID POINT2D_IDX` pairs.
pub(super) fn read_points3d(path: &Path) -> Result<BTreeMap<u64, ColmapPoint3D>> {
    let text = read_text(path)?;
    let mut points = BTreeMap::new();
    for line in Line::content(path, &text) {
        let fields = line.fields();
        let [id, x, y, z, r, g, b, error, track @ ..] = &fields[..] else {
            return Err(line.error(format!(
                "expected `POINT3D_ID X Y Z R G B ERROR TRACK[]`, found {} fields",
                fields.len()
            )));
        };
        let id: u64 = line.parse(id, "a 3D point id")?;
        if !track.len().is_multiple_of(2) {
            return Err(line.error(format!("point {id}: the track must be `IMAGE_ID POINT2D_IDX` pairs")));
        }
        let point = ColmapPoint3D {
            id,
            xyz: line.numbers_in([*x, *y, *z], "a 3D point")?,
            rgb: [line.parse(r, "a colour")?, line.parse(g, "a colour")?, line.parse(b, "a colour")?],
            error: line.parse(error, "a reprojection error")?,
            track: track
                .chunks_exact(2)
                .map(|t| {
                    Ok(TrackElement {
                        image_id: line.parse(t[0], "an image id")?,
                        point2d_idx: line.parse(t[1], "a 2D point index")?,
                    })
                })
                .collect::<Result<_>>()?,
        };
        if points.insert(id, point).is_some() {
            return Err(line.error(format!("3D point {id} is defined twice")));
        }
    }
    Ok(points)
}

/// The text of `line` from its `n`-th whitespace-separated field (0-based) on, trimmed.
fn nth_field_onwards(line: &str, n: usize) -> &str {
    let mut rest = line.trim_start();
    for _ in 0..n {
        rest = rest.trim_start_matches(|c: char| !c.is_whitespace()).trim_start();
    }
    rest.trim_end()
}
