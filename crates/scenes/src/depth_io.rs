//! Depth map files: 16-bit PNG (7-Scenes, TUM, SUN3D, the synthetic scenes), COLMAP dense
//! `.bin`, MegaDepth `.h5`.

use std::path::Path;

use geometry::DepthMap;

use crate::atomic::write_atomic;
use crate::error::{Result, ScenesError};

/// Reads a 16-bit grey PNG as metres (`value × metres_per_unit`); 0, and 65535 when
/// `max_is_invalid`, become 0 (invalid).
pub fn read_png16(path: &Path, metres_per_unit: f32, max_is_invalid: bool) -> Result<DepthMap> {
    let bytes = std::fs::read(path).map_err(|e| ScenesError::io(path, e))?;
    let img = image::load_from_memory_with_format(&bytes, image::ImageFormat::Png)
        .map_err(|source| ScenesError::Image { path: path.into(), source })?;
    let image::DynamicImage::ImageLuma16(grey) = img else {
        return Err(ScenesError::invalid(
            path,
            format!("depth PNG must be 16-bit grey, found {:?}", img.color()),
        ));
    };
    let (w, h) = grey.dimensions();
    let values = grey
        .into_raw()
        .into_iter()
        .map(|v| if v == 0 || (max_is_invalid && v == u16::MAX) { 0.0 } else { v as f32 * metres_per_unit })
        .collect();
    DepthMap::new(w, h, values).map_err(|e| ScenesError::geometry(path, e))
}

/// Writes metres as a 16-bit PNG in units of `metres_per_unit` (rounded; invalid and
/// out-of-range depth become 0), atomically.
pub fn write_png16(path: &Path, depth: &DepthMap, metres_per_unit: f32) -> Result<()> {
    let raw: Vec<u16> = depth
        .values()
        .iter()
        .map(|&d| {
            let v = (d / metres_per_unit).round();
            if d.is_finite() && d > 0.0 && v >= 1.0 && v < u16::MAX as f32 { v as u16 } else { 0 }
        })
        .collect();
    let img = image::ImageBuffer::<image::Luma<u16>, _>::from_raw(depth.width(), depth.height(), raw)
        .ok_or_else(|| ScenesError::invalid(path, "depth buffer size mismatch"))?;
    write_atomic(path, |w| {
        let mut buf = std::io::Cursor::new(Vec::new());
        img.write_to(&mut buf, image::ImageFormat::Png).map_err(std::io::Error::other)?;
        w.write_all(buf.get_ref())
    })
}

/// Reads a COLMAP dense depth map (`W&H&C&` text header, then float32 little-endian).
pub fn read_colmap_bin(path: &Path) -> Result<DepthMap> {
    Err(ScenesError::Unsupported { path: path.into(), message: "COLMAP depth maps: not yet".into() })
}

/// Reads a MegaDepth `.h5` depth map (dataset `/depth`).
pub fn read_megadepth_h5(path: &Path) -> Result<DepthMap> {
    Err(ScenesError::Unsupported { path: path.into(), message: "MegaDepth depth: not yet".into() })
}
