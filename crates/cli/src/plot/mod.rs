//! Pictures: the overlap matrix as a PNG heat map, histograms as SVG, line charts, and the
//! enclosure–concentration figures of a query (`figures`).

pub mod figures;
pub mod text;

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

/// Line and category colours, in order, shared by every picture.
pub const PALETTE: [[u8; 3]; 8] = [
    [33, 145, 140],
    [253, 150, 37],
    [180, 30, 60],
    [59, 82, 139],
    [120, 120, 120],
    [94, 201, 98],
    [200, 80, 200],
    [20, 20, 20],
];

/// One line of a chart: its legend, colour and (x, y) points.
pub type Series<'a> = (&'a str, [u8; 3], Vec<(f64, f64)>);

/// A line chart over x ∈ [0, x_max] and y ∈ [0, y_max] (values above are drawn at y_max),
/// as SVG and as PNG with the same lines, grid and labels.
#[derive(Debug)]
pub struct LineChart<'a> {
    pub title: &'a str,
    pub x_label: &'a str,
    pub y_max: f64,
    pub series: Vec<Series<'a>>,
}

/// Legend entries per row and their spacing.
const LEGEND: (usize, f64) = (4, 165.0);

fn legend_at(i: usize) -> (f64, f64) {
    (CHART.2 + 10.0 + LEGEND.1 * (i % LEGEND.0) as f64, 24.0 + 16.0 * (i / LEGEND.0) as f64)
}

const CHART: (f64, f64, f64, f64) = (720.0, 400.0, 60.0, 40.0); // width, height, left, bottom margin

impl LineChart<'_> {
    fn x_max(&self) -> f64 {
        self.series.iter().flat_map(|s| s.2.iter().map(|p| p.0)).fold(1.0, f64::max)
    }

    fn to_px(&self, (x, y): (f64, f64)) -> (f64, f64) {
        let (w, h, left, bottom) = CHART;
        let top = 24.0 + 16.0 * self.series.len().div_ceil(LEGEND.0) as f64;
        let y = (y / self.y_max).clamp(0.0, 1.0);
        (left + (w - left - 20.0) * x / self.x_max(), (h - bottom) - (h - bottom - top) * y)
    }

    /// Writes `<stem>.svg` and `<stem>.png`.
    pub fn write(&self, stem: &Path) -> Result<()> {
        let (w, h, left, bottom) = CHART;
        let mut svg = format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" font-family=\"sans-serif\" font-size=\"12\">\n\
             <rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n<text x=\"{left}\" y=\"14\">{}</text>\n",
            self.title
        );
        for k in 0..=10 {
            let value = self.y_max * f64::from(k) / 10.0;
            let (_, y) = self.to_px((0.0, value));
            let _ = writeln!(
                svg,
                "<line x1=\"{left}\" y1=\"{y:.1}\" x2=\"{:.1}\" y2=\"{y:.1}\" stroke=\"#ddd\"/><text x=\"25\" y=\"{:.1}\">{}</text>",
                w - 20.0,
                y + 4.0,
                format_tick(value)
            );
        }
        let _ = writeln!(
            svg,
            "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{}</text><text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\">{:.0}</text>",
            (w + left) / 2.0,
            h - 8.0,
            self.x_label,
            w - 20.0,
            h - bottom + 15.0,
            self.x_max()
        );
        for (i, (name, [r, g, b], points)) in self.series.iter().enumerate() {
            let path: Vec<String> = points
                .iter()
                .map(|&p| {
                    let (x, y) = self.to_px(p);
                    format!("{x:.1},{y:.1}")
                })
                .collect();
            let (lx, ly) = legend_at(i);
            let _ = writeln!(
                svg,
                "<polyline fill=\"none\" stroke=\"rgb({r},{g},{b})\" stroke-width=\"2\" points=\"{}\"/>\n\
                 <rect x=\"{lx:.1}\" y=\"{ly:.1}\" width=\"12\" height=\"12\" fill=\"rgb({r},{g},{b})\"/><text x=\"{:.1}\" y=\"{:.1}\">{name}</text>",
                path.join(" "),
                lx + 16.0,
                ly + 10.0
            );
        }
        svg.push_str("</svg>\n");
        write_bytes_atomic(&stem.with_extension("svg"), svg.as_bytes())?;

        let mut img = image::RgbImage::from_pixel(w as u32, h as u32, image::Rgb([255, 255, 255]));
        const INK: [u8; 3] = [0, 0, 0];
        text::draw(&mut img, left as i64, 4, self.title, INK, 1);
        for k in 0..=10 {
            let value = self.y_max * f64::from(k) / 10.0;
            let a = self.to_px((0.0, value));
            let grey = if k == 0 { INK } else { [221, 221, 221] };
            draw_line(&mut img, a, (w - 20.0, a.1), grey);
            text::draw(&mut img, 20, a.1 as i64 - 4, &format_tick(value), INK, 1);
        }
        text::draw(
            &mut img,
            ((w + left) / 2.0) as i64 - i64::from(text::width(self.x_label, 1) / 2),
            (h - 16.0) as i64,
            self.x_label,
            INK,
            1,
        );
        let x_max = format!("{:.0}", self.x_max());
        text::draw(
            &mut img,
            (w - 20.0) as i64 - i64::from(text::width(&x_max, 1)),
            (h - bottom + 8.0) as i64,
            &x_max,
            INK,
            1,
        );
        for (i, (name, colour, points)) in self.series.iter().enumerate() {
            let (lx, ly) = legend_at(i);
            for x in 0..12 {
                for y in 0..12 {
                    img.put_pixel(lx as u32 + x, ly as u32 + y, image::Rgb(*colour));
                }
            }
            text::draw(&mut img, lx as i64 + 16, ly as i64 + 2, name, INK, 1);
            for seg in points.windows(2) {
                draw_line(&mut img, self.to_px(seg[0]), self.to_px(seg[1]), *colour);
            }
        }
        let mut bytes = std::io::Cursor::new(Vec::new());
        img.write_to(&mut bytes, image::ImageFormat::Png)?;
        write_bytes_atomic(&stem.with_extension("png"), bytes.get_ref())?;
        Ok(())
    }
}

/// A grid label: as few decimals as the value needs (0.1, 2.5, 30).
fn format_tick(v: f64) -> String {
    let s = format!("{v:.2}");
    s.trim_end_matches('0').trim_end_matches('.').to_owned()
}

/// A two-pixel-wide line by sampling along it.
fn draw_line(img: &mut image::RgbImage, a: (f64, f64), b: (f64, f64), colour: [u8; 3]) {
    let steps = ((b.0 - a.0).abs().max((b.1 - a.1).abs()) as usize).max(1);
    for s in 0..=steps {
        let t = s as f64 / steps as f64;
        let (x, y) = (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1));
        for (dx, dy) in [(0.0, 0.0), (0.0, 1.0)] {
            let (px, py) = ((x + dx) as i64, (y + dy) as i64);
            if px >= 0 && py >= 0 && (px as u32) < img.width() && (py as u32) < img.height() {
                img.put_pixel(px as u32, py as u32, image::Rgb(colour));
            }
        }
    }
}

/// `curves.svg` / `curves.png` of a training run: train and validation Acc<0.1, validation
/// L1 (halved, so that it fits [0, 1]), the training loss and the validation top-1
/// retrieval quality, over steps.
pub fn curves(out: &Path, curves: &[model::train::CurvePoint]) -> Result<()> {
    let series = |f: &dyn Fn(&model::train::CurvePoint) -> Option<f64>| -> Vec<(f64, f64)> {
        curves.iter().filter_map(|c| f(c).map(|v| (c.step as f64, v))).collect()
    };
    LineChart {
        title: "training curves",
        x_label: "step",
        y_max: 1.0,
        series: vec![
            ("train Acc<0.1", PALETTE[0], series(&|c| Some(c.train_acc))),
            ("val Acc<0.1", PALETTE[1], series(&|c| c.val_acc)),
            ("val L1 / 2", PALETTE[2], series(&|c| c.val_l1.map(|v| v / 2.0))),
            ("train loss", PALETTE[3], series(&|c| Some(c.train_loss))),
            ("val top-1 retrieval", PALETTE[4], series(&|c| c.val_retrieval)),
        ],
    }
    .write(&out.join("curves"))
}
