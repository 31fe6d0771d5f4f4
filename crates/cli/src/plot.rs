//! Pictures: the overlap matrix as a PNG heat map, histograms as SVG.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Result;
use scenes::atomic::{write_atomic, write_bytes_atomic};
use scenes::pairs::OverlapMatrix;

/// Viridis, sampled at 5 stops; values in [0, 1].
fn viridis(t: f32) -> [u8; 3] {
    const STOPS: [[f32; 3]; 5] = [
        [68.0, 1.0, 84.0],
        [59.0, 82.0, 139.0],
        [33.0, 145.0, 140.0],
        [94.0, 201.0, 98.0],
        [253.0, 231.0, 37.0],
    ];
    let x = t.clamp(0.0, 1.0) * (STOPS.len() - 1) as f32;
    let i = (x as usize).min(STOPS.len() - 2);
    let f = x - i as f32;
    std::array::from_fn(|c| (STOPS[i][c] * (1.0 - f) + STOPS[i + 1][c] * f).round() as u8)
}

/// Row i, column j = NSO(i→j); NaN (not computed) is grey. Each cell is scaled to at least
/// 600 px across in all.
pub fn matrix_png(path: &Path, matrix: &OverlapMatrix) -> Result<()> {
    let n = matrix.len().max(1);
    let cell = (600 / n).max(1) as u32;
    let side = n as u32 * cell;
    let img = image::RgbImage::from_fn(side, side, |x, y| {
        let v = matrix.get((y / cell) as usize, (x / cell) as usize);
        image::Rgb(if v.is_nan() { [128, 128, 128] } else { viridis(v) })
    });
    let mut bytes = std::io::Cursor::new(Vec::new());
    img.write_to(&mut bytes, image::ImageFormat::Png)?;
    write_bytes_atomic(path, bytes.get_ref())?;
    Ok(())
}

/// Bars of `counts` over ten equal bins of [0, 1], with axes and labels.
pub fn histogram_svg(path: &Path, label: &str, counts: &[usize]) -> Result<()> {
    let (w, h, left, bottom, top) = (640.0, 360.0, 60.0, 40.0, 20.0);
    let max = counts.iter().copied().max().unwrap_or(1).max(1) as f64;
    let bar_w = (w - left - 20.0) / counts.len() as f64;
    let mut svg = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" font-family=\"sans-serif\" font-size=\"12\">\n\
         <rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n"
    );
    for (i, &c) in counts.iter().enumerate() {
        let bh = (h - bottom - top) * c as f64 / max;
        let x = left + i as f64 * bar_w;
        let _ = writeln!(
            svg,
            "<rect x=\"{x:.1}\" y=\"{:.1}\" width=\"{:.1}\" height=\"{bh:.1}\" fill=\"rgb(33,145,140)\"><title>{c}</title></rect>",
            h - bottom - bh,
            bar_w - 2.0
        );
        let _ = writeln!(
            svg,
            "<text x=\"{x:.1}\" y=\"{:.1}\">{:.1}</text>",
            h - bottom + 15.0,
            i as f64 / counts.len() as f64
        );
    }
    let _ = writeln!(svg, "<text x=\"{:.1}\" y=\"{:.1}\">1.0</text>", w - 20.0 - 10.0, h - bottom + 15.0);
    let _ = writeln!(
        svg,
        "<line x1=\"{left}\" y1=\"{0}\" x2=\"{1}\" y2=\"{0}\" stroke=\"black\"/>\n\
         <line x1=\"{left}\" y1=\"{top}\" x2=\"{left}\" y2=\"{0}\" stroke=\"black\"/>\n\
         <text x=\"{2}\" y=\"{3}\" text-anchor=\"middle\">{label}</text>\n\
         <text x=\"10\" y=\"{top}\">{max}</text>\n<text x=\"10\" y=\"{0}\">0</text>\n</svg>",
        h - bottom,
        w - 20.0,
        (w + left) / 2.0,
        h - 5.0,
    );
    write_atomic(path, |out| out.write_all(svg.as_bytes()))?;
    Ok(())
}
