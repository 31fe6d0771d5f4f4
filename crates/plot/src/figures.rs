//! The paper's Fig. 4 for one query against a gallery, as PNG and SVG: the
//! enclosure–concentration map with every result as a dot at its predicted coordinates and
//! its thumbnail at the nearest free spot, and a grid of the best results per relation with
//! predicted and true values.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use boxes::{Relation, RelationThresholds};
use image::{imageops, RgbImage};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::{
    axes, font, legend, rgb, Axis, Entry, Figure, Overlay, Swatch, ENTRY_H, INK, MUTED, SMALL, TEXT, TITLE,
};
use crate::{PlotError, Result};

/// One gallery image placed by its overlaps with the query.
#[derive(Debug, Clone)]
pub struct Placed {
    pub name: String,
    pub thumbnail: RgbImage,
    /// Predicted enclosure NBO(q→r) and concentration NBO(r→q).
    pub predicted: (f32, f32),
    /// True NSO(q→r) and NSO(r→q), when known.
    pub truth: Option<(f32, f32)>,
}

impl Placed {
    fn score(&self) -> f32 {
        0.5 * (self.predicted.0 + self.predicted.1)
    }

    fn tooltip(&self, relation: Relation) -> String {
        let truth = self.truth.map_or(String::new(), |t| format!(", true {:.2} / {:.2}", t.0, t.1));
        format!(
            "{} ({}): predicted {:.2} / {:.2}{truth}",
            self.name,
            relation.name(),
            self.predicted.0,
            self.predicted.1
        )
    }
}

/// The image at `path` decoded and shrunk to `width` pixels across (aspect kept).
pub fn thumbnail(path: &Path, width: u32) -> Result<RgbImage> {
    let read = |what| move |error| PlotError::ReadImage { path: path.to_owned(), what, error };
    let img = image::ImageReader::open(path)
        .map_err(read("open"))?
        .with_guessed_format()
        .map_err(read("read"))?
        .decode()
        .map_err(|error| PlotError::DecodeImage { path: path.to_owned(), error })?
        .to_rgb8();
    let height = (u64::from(width) * u64::from(img.height()) / u64::from(img.width().max(1))).max(1) as u32;
    Ok(imageops::thumbnail(&img, width, height))
}

/// Frame, dot and legend colour of each relation.
fn colour(relation: Relation) -> [u8; 3] {
    match relation {
        Relation::ZoomIn => super::PALETTE[0],
        Relation::ZoomOut => super::PALETTE[1],
        Relation::CloneLike => super::PALETTE[2],
        Relation::CropOut => super::PALETTE[3],
        Relation::Unrelated => super::PALETTE[6],
    }
}

/// Width of a thumbnail's frame, in pixels.
const FRAME: u32 = 2;

/// A framed photo at (x, y) with its tooltip.
fn framed(x: i32, y: i32, image: &RgbImage, frame: [u8; 3], title: String) -> Overlay {
    Overlay { frame: Some((frame, FRAME)), title: Some(title), ..Overlay::new(x, y, image.clone()) }
}

/// Left-aligned text with its top at (x, y).
fn text<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    s: &str,
    (x, y): (i32, i32),
    size: f64,
    colour: RGBColor,
) -> Result<()> {
    area.draw(&Text::new(s.to_owned(), (x, y), font(size, colour).pos(Pos::new(HPos::Left, VPos::Top))))?;
    Ok(())
}

/// Top-left corners for boxes of `sizes` wanted centred on `points` (in that order: the best
/// first get the spots nearest their points) inside `bounds` = [left, top, right, bottom]:
/// each at the spot on a 4-px grid around its point, at most `reach` away, that overlaps no box
/// placed before it and is nearest its point, counting every other point it would cover as
/// 30 px farther (so that dots stay visible; points on its own do not count: a cluster of
/// equal predictions still gets its first thumbnail centred). None where no spot is free: that result is
/// shown by its dot alone. Deterministic, so both drawings of a figure agree.
fn place(
    points: &[(i32, i32)],
    sizes: &[(u32, u32)],
    bounds: [i32; 4],
    reach: i32,
) -> Vec<Option<(i32, i32)>> {
    const STEP: usize = 4;
    const GAP: i32 = FRAME as i32 + 3;
    const COVER: f64 = 30.0;
    let mut placed: Vec<[i32; 4]> = Vec::new();
    points
        .iter()
        .zip(sizes)
        .enumerate()
        .map(|(k, (&(px, py), &(w, h)))| {
            let (w, h) = (w as i32, h as i32);
            let mut best: Option<(f64, (i32, i32))> = None;
            for dy in (-reach..=reach).step_by(STEP) {
                for dx in (-reach..=reach).step_by(STEP) {
                    let d = f64::from(dx * dx + dy * dy).sqrt();
                    if d > f64::from(reach) || best.is_some_and(|(c, _)| c <= d) {
                        continue;
                    }
                    let (x, y) = (px - w / 2 + dx, py - h / 2 + dy);
                    let r = [x - GAP, y - GAP, x + w + GAP, y + h + GAP];
                    let inside = x >= bounds[0] && y >= bounds[1] && x + w <= bounds[2] && y + h <= bounds[3];
                    if !inside
                        || placed.iter().any(|p| r[0] < p[2] && p[0] < r[2] && r[1] < p[3] && p[1] < r[3])
                    {
                        continue;
                    }
                    let covered = points
                        .iter()
                        .enumerate()
                        .filter(|&(i, &(qx, qy))| {
                            let own = (qx - px).abs() < 6 && (qy - py).abs() < 6;
                            i != k && !own && (x..x + w).contains(&qx) && (y..y + h).contains(&qy)
                        })
                        .count();
                    let cost = d + COVER * covered as f64;
                    if best.is_none_or(|(c, _)| cost < c) {
                        best = Some((cost, (x, y)));
                    }
                }
            }
            let (x, y) = best?.1;
            placed.push([x - GAP, y - GAP, x + w + GAP, y + h + GAP]);
            Some((x, y))
        })
        .collect()
}

/// `(w, h)` times `scale`, at least a pixel.
fn scaled((w, h): (u32, u32), scale: f32) -> (u32, u32) {
    (((w as f32 * scale).round() as u32).max(1), ((h as f32 * scale).round() as u32).max(1))
}

/// Fig. 4 (right).
struct Map<'a> {
    query: &'a Placed,
    items: &'a [Placed],
    thresholds: &'a RelationThresholds,
    /// The thumbnails' scale and spots (best first), found by the first drawing and kept
    /// for the second.
    layout: std::cell::OnceCell<(f32, Vec<Spot>)>,
}

/// A thumbnail's top-left corner, if it has a place.
type Spot = Option<(i32, i32)>;

/// Width of the map's side panel (query and legend).
const PANEL: u32 = 250;

impl Figure for Map<'_> {
    fn size(&self) -> (u32, u32) {
        (940 + PANEL, 960)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<Vec<Overlay>> {
        let t = self.thresholds;
        let (plot, panel) = root.split_horizontally(root.dim_in_pixel().0 - PANEL);
        let title = format!("{} against {} gallery images", self.query.name, self.items.len());
        let mut chart = axes(
            &plot,
            &title,
            &Axis { label: "enclosure NBO(q→r): how much of the query r shows", range: 0.0..1.0 },
            &Axis { label: "concentration NBO(r→q): how much of r lies in the query", range: 0.0..1.0 },
            true,
        )?;
        // Each relation's region lightly tinted and named in its corner.
        let (h, f) = (f64::from(t.high), f64::from(t.floor));
        let regions = [
            (Relation::ZoomIn, [(0.0, h), (h, 1.0)], (0.01, 0.99), Pos::new(HPos::Left, VPos::Top)),
            (Relation::CloneLike, [(h, h), (1.0, 1.0)], (0.99, 0.99), Pos::new(HPos::Right, VPos::Top)),
            (Relation::ZoomOut, [(h, 0.0), (1.0, h)], (0.99, 0.01), Pos::new(HPos::Right, VPos::Bottom)),
            (Relation::CropOut, [(0.0, 0.0), (h, h)], (h - 0.01, h - 0.01), Pos::new(HPos::Right, VPos::Top)),
            (Relation::Unrelated, [(0.0, 0.0), (f, f)], (f, f), Pos::new(HPos::Left, VPos::Bottom)),
        ];
        for (relation, corners, at, pos) in regions {
            let c = rgb(colour(relation));
            chart.draw_series([Rectangle::new(corners, c.mix(0.08).filled())])?;
            if relation != Relation::Unrelated {
                chart.draw_series([Text::new(relation.name(), at, font(TEXT, c).pos(pos))])?;
            }
        }
        let line = RGBColor(130, 130, 130).stroke_width(1);
        chart.draw_series([PathElement::new(vec![(h, 0.0), (h, 1.0)], line)])?;
        chart.draw_series([PathElement::new(vec![(0.0, h), (1.0, h)], line)])?;

        // The best first: they get the spots nearest their dots.
        let mut order: Vec<&Placed> = self.items.iter().collect();
        order.sort_by(|a, b| b.score().total_cmp(&a.score()));
        let at = |p: &Placed| {
            chart.backend_coord(&(
                f64::from(p.predicted.0.clamp(0.0, 1.0)),
                f64::from(p.predicted.1.clamp(0.0, 1.0)),
            ))
        };
        let points: Vec<(i32, i32)> = order.iter().map(|p| at(p)).collect();
        let (xs, ys) = chart.plotting_area().get_pixel_range();
        let bounds = [xs.start + 3, ys.start + 3, xs.end - 3, ys.end - 3];
        let (scale, spots) = self.layout.get_or_init(|| {
            // Smaller thumbnails where the full-size ones do not all fit, down to 72 %: past
            // that a thumbnail shows too little, and the rest are shown by their dots.
            let mut best: (f32, Vec<Spot>) = (1.0, Vec::new());
            for scale in [1.0, 0.85, 0.72] {
                let sizes: Vec<(u32, u32)> =
                    order.iter().map(|p| scaled(p.thumbnail.dimensions(), scale)).collect();
                let spots = place(&points, &sizes, bounds, 360);
                let count = |s: &[Spot]| s.iter().filter(|s| s.is_some()).count();
                if best.1.is_empty() || count(&spots) > count(&best.1) {
                    best = (scale, spots);
                }
                if count(&best.1) == order.len() {
                    break;
                }
            }
            best
        });
        let mut overlays = Vec::new();
        for ((p, &(px, py)), spot) in order.iter().zip(&points).zip(spots) {
            let relation = t.classify(p.predicted.0, p.predicted.1);
            let c = rgb(colour(relation));
            if let Some((x, y)) = *spot {
                let (w, h) = scaled(p.thumbnail.dimensions(), *scale);
                // A leader from the dot to the nearest point of the thumbnail, when apart.
                let near = (px.clamp(x, x + w as i32), py.clamp(y, y + h as i32));
                if near != (px, py) {
                    root.draw(&PathElement::new(vec![(px, py), near], c.stroke_width(1)))?;
                }
                let thumbnail =
                    if *scale < 1.0 { imageops::thumbnail(&p.thumbnail, w, h) } else { p.thumbnail.clone() };
                overlays.push(framed(x, y, &thumbnail, colour(relation), p.tooltip(relation)));
            }
        }
        for (p, &pt) in order.iter().zip(&points) {
            let c = rgb(colour(t.classify(p.predicted.0, p.predicted.1)));
            root.draw(&Circle::new(pt, 5, WHITE.filled()))?;
            root.draw(&Circle::new(pt, 4, c.filled()))?;
        }

        // The query, the legend and how to read the map beside it.
        let x = 16;
        text(&panel, "query", (x, 48), TEXT, INK)?;
        let (qx, qy) = panel.get_base_pixel();
        overlays.push(framed(qx + x, qy + 74, &self.query.thumbnail, [30, 30, 30], self.query.name.clone()));
        let mut y = 74 + self.query.thumbnail.height() as i32 + 10;
        text(&panel, &self.query.name, (x, y), SMALL, MUTED)?;
        y += 40;
        text(&panel, "predicted relation", (x, y), TEXT, INK)?;
        y += 28;
        let entries: Vec<Entry> = Relation::ALL
            .iter()
            .map(|&relation| {
                let n = self
                    .items
                    .iter()
                    .filter(|p| t.classify(p.predicted.0, p.predicted.1) == relation)
                    .count();
                Entry {
                    name: format!("{} ({n})", relation.name()),
                    colour: rgb(colour(relation)),
                    swatch: Swatch::Dot,
                }
            })
            .collect();
        legend(&panel, &entries, (x - 6, y), (0, 1))?;
        y += (ENTRY_H * entries.len() as u32) as i32 + 16;
        let shown = spots.iter().filter(|s| s.is_some()).count();
        let notes = [
            "dot: predicted (enclosure,".to_owned(),
            "concentration); thumbnail".to_owned(),
            "at the nearest free spot,".to_owned(),
            "linked to its dot".to_owned(),
            format!("{shown} of {} with thumbnails", self.items.len()),
        ];
        for note in notes {
            text(&panel, &note, (x, y), SMALL, MUTED)?;
            y += 20;
        }
        Ok(overlays)
    }
}

/// Fig. 4 (right): x = enclosure, y = concentration, each result a dot at its predicted
/// point and its thumbnail, framed in its relation's colour, as near as it fits without
/// covering another; the query beside the plot. Writes `<stem>.png` and `<stem>.svg`.
pub fn enclosure_concentration_map(
    stem: &Path,
    query: &Placed,
    items: &[Placed],
    thresholds: &RelationThresholds,
) -> Result<()> {
    super::write(stem, &Map { query, items, thresholds, layout: Default::default() })
}

/// Fig. 4 (left).
struct Grid<'a> {
    query: &'a Placed,
    items: &'a [Placed],
    counts: &'a [usize; 5],
    per_row: usize,
    thresholds: &'a RelationThresholds,
}

const ROWS: [Relation; 4] = [Relation::ZoomIn, Relation::ZoomOut, Relation::CloneLike, Relation::CropOut];
const LABEL: u32 = 130;
const CAPTION: u32 = 66;

impl Grid<'_> {
    fn cell(&self) -> (u32, u32) {
        let w = self.items.iter().map(|p| p.thumbnail.width()).max().unwrap_or(150).max(150);
        let h = self.items.iter().map(|p| p.thumbnail.height()).max().unwrap_or(96);
        (w + 24, h + CAPTION + 16)
    }

    fn header(&self) -> u32 {
        self.query.thumbnail.height() + 84
    }

    /// The results of `relation`, best first.
    fn members(&self, relation: Relation) -> Vec<&Placed> {
        let mut members: Vec<&Placed> = self
            .items
            .iter()
            .filter(|p| self.thresholds.classify(p.predicted.0, p.predicted.1) == relation)
            .collect();
        members.sort_by(|a, b| b.score().total_cmp(&a.score()));
        members
    }

    /// Top of each row and the bottom of the last; a row without results is low.
    fn tops(&self) -> [u32; ROWS.len() + 1] {
        let mut tops = [self.header(); ROWS.len() + 1];
        for (i, relation) in ROWS.iter().enumerate() {
            tops[i + 1] = tops[i] + if self.members(*relation).is_empty() { 80 } else { self.cell().1 };
        }
        tops
    }
}

impl Figure for Grid<'_> {
    fn size(&self) -> (u32, u32) {
        let w = self.cell().0;
        (LABEL + w * self.per_row.max(1) as u32 + 8, self.tops()[ROWS.len()])
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<Vec<Overlay>> {
        let title = format!(
            "query {}: best results per relation (e = enclosure, c = concentration)",
            self.query.name
        );
        text(root, &title, (12, 10), TITLE, INK)?;
        text(root, "query", (12, 44), TEXT, INK)?;
        let mut overlays =
            vec![framed(LABEL as i32, 44, &self.query.thumbnail, [30, 30, 30], self.query.name.clone())];
        let cell_w = self.cell().0;
        let tops = self.tops();
        for (row, relation) in ROWS.iter().enumerate() {
            let top = tops[row] as i32;
            let c = colour(*relation);
            root.draw(&PathElement::new(
                vec![(12, top - 8), (root.dim_in_pixel().0 as i32 - 12, top - 8)],
                RGBColor(220, 220, 220),
            ))?;
            text(root, relation.name(), (12, top + 20), TEXT + 2.0, rgb(c))?;
            text(root, &format!("n = {}", self.counts[relation.index()]), (12, top + 46), SMALL, MUTED)?;
            let members = self.members(*relation);
            if members.is_empty() {
                text(root, "none among the results", (LABEL as i32, top + 20), SMALL, MUTED)?;
            }
            for (col, p) in members.iter().take(self.per_row).enumerate() {
                let x = (LABEL + cell_w * col as u32) as i32;
                overlays.push(framed(x, top, &p.thumbnail, c, p.tooltip(*relation)));
                let y = top + p.thumbnail.height() as i32 + 8;
                let truth =
                    p.truth.map_or("true -".to_owned(), |t| format!("true e {:.2} c {:.2}", t.0, t.1));
                text(
                    root,
                    &format!("pred e {:.2} c {:.2}", p.predicted.0, p.predicted.1),
                    (x, y),
                    SMALL,
                    INK,
                )?;
                text(root, &truth, (x, y + 20), SMALL, MUTED)?;
                text(root, &p.name, (x, y + 40), SMALL, MUTED)?;
            }
        }
        Ok(overlays)
    }
}

/// Fig. 4 (left): one row per relation (zoom-in, zoom-out, clone-like, crop-out), the `per_row`
/// results of that relation among `items` with the highest ½(enclosure + concentration), each
/// with its predicted and (when known) true values; `counts` (by [`Relation::index`]) are
/// the gallery's totals per relation. Writes `<stem>.png` and `<stem>.svg`.
pub fn relation_grid(
    stem: &Path,
    query: &Placed,
    items: &[Placed],
    counts: &[usize; 5],
    per_row: usize,
    thresholds: &RelationThresholds,
) -> Result<()> {
    super::write(stem, &Grid { query, items, counts, per_row, thresholds })
}

/// Thumbnail widths and how many results per relation the grid shows.
const MAP_THUMB: u32 = 72;
const MAP_QUERY_THUMB: u32 = 160;
const GRID_THUMB: u32 = 150;
const GRID_PER_RELATION: usize = 5;

/// Fig. 4 of one query into `dir` (`enclosure_concentration` and `relations`, .png and .svg):
/// `ranked` is every result best first as (name, predicted (enclosure, concentration)), of
/// which up to `count` go on the map ([`spread`]); `images` holds each result's image file
/// (`images_from` names where they were looked up, for the error) and `truth` the true
/// overlaps where known.
#[allow(clippy::too_many_arguments, reason = "one picture's inputs, each a different thing")]
pub fn query_figures(
    dir: &Path,
    query: (&str, &Path),
    ranked: &[(&str, (f32, f32))],
    images: &HashMap<String, PathBuf>,
    images_from: &Path,
    truth: &HashMap<&str, (f32, f32)>,
    count: usize,
    thresholds: &RelationThresholds,
) -> Result<()> {
    use rayon::prelude::*;
    let mut counts = [0usize; 5];
    for (_, p) in ranked {
        counts[thresholds.classify(p.0, p.1).index()] += 1;
    }
    let build = |items: &[(&str, (f32, f32))], width: u32| -> Result<Vec<Placed>> {
        items
            .par_iter()
            .map(|&(name, predicted)| {
                let path = images.get(name).ok_or_else(|| PlotError::MissingImage {
                    name: name.to_owned(),
                    folder: images_from.to_owned(),
                })?;
                Ok(Placed {
                    name: name.to_owned(),
                    thumbnail: thumbnail(path, width)?,
                    predicted,
                    truth: truth.get(name).copied(),
                })
            })
            .collect()
    };
    let placed_query = |width: u32| -> Result<Placed> {
        Ok(Placed {
            name: query.0.to_owned(),
            thumbnail: thumbnail(query.1, width)?,
            predicted: (1.0, 1.0),
            truth: None,
        })
    };
    std::fs::create_dir_all(dir).map_err(|e| scenes::ScenesError::io(dir, e))?;
    enclosure_concentration_map(
        &dir.join("enclosure_concentration"),
        &placed_query(MAP_QUERY_THUMB)?,
        &build(&spread(ranked, count.max(1), thresholds), MAP_THUMB)?,
        thresholds,
    )?;
    relation_grid(
        &dir.join("relations"),
        &placed_query(GRID_THUMB)?,
        &build(&spread(ranked, 4 * GRID_PER_RELATION, thresholds), GRID_THUMB)?,
        &counts,
        GRID_PER_RELATION,
        thresholds,
    )
}

/// The results shown in pictures, from all results best first: up to `count / 4` of each
/// relation but `unrelated` (so that every quadrant of the map is populated when the gallery
/// allows), then the best of the rest until `count`.
#[must_use]
pub fn spread<'a>(
    ranked: &[(&'a str, (f32, f32))],
    count: usize,
    thresholds: &RelationThresholds,
) -> Vec<(&'a str, (f32, f32))> {
    let relation = |p: (f32, f32)| thresholds.classify(p.0, p.1);
    let mut taken = vec![false; ranked.len()];
    let mut per_relation = [0usize; 5];
    for (i, &(_, p)) in ranked.iter().enumerate() {
        let r = relation(p);
        if r != Relation::Unrelated && per_relation[r.index()] < count / 4 {
            per_relation[r.index()] += 1;
            taken[i] = true;
        }
    }
    let mut left = count.saturating_sub(taken.iter().filter(|&&t| t).count());
    for t in taken.iter_mut().filter(|t| !**t) {
        if left == 0 {
            break;
        }
        *t = true;
        left -= 1;
    }
    ranked.iter().zip(&taken).filter(|(_, &t)| t).map(|(r, _)| *r).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Rgb;

    #[test]
    fn spread_takes_a_quarter_per_relation_then_the_best_of_the_rest_in_rank_order() {
        let t = RelationThresholds::default();
        // Best first: three clone-likes, two unrelated, a zoom-in, a zoom-out.
        let ranked = [
            ("c1", (0.9, 0.9)),
            ("c2", (0.8, 0.8)),
            ("c3", (0.7, 0.7)),
            ("u1", (0.01, 0.01)),
            ("u2", (0.0, 0.0)),
            ("zi", (0.2, 0.9)),
            ("zo", (0.9, 0.2)),
        ];
        let names = |count| spread(&ranked, count, &t).into_iter().map(|r| r.0).collect::<Vec<_>>();
        // count 4: one of each relation but unrelated (c1, zi, zo), then the best left (c2).
        assert_eq!(names(4), ["c1", "c2", "zi", "zo"]);
        // count 8: two per relation (c1, c2, zi, zo), then the rest in rank order.
        assert_eq!(names(8), ["c1", "c2", "c3", "u1", "u2", "zi", "zo"]);
        assert_eq!(names(1), ["c1"]);
    }

    fn placed(name: &str, shade: u8, predicted: (f32, f32)) -> Placed {
        Placed {
            name: name.into(),
            thumbnail: RgbImage::from_pixel(40, 30, Rgb([shade, 0, 0])),
            predicted,
            truth: Some((0.5, 0.5)),
        }
    }

    #[test]
    fn a_thumbnail_that_fails_names_its_file_and_what_failed() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("photo.png");
        let missing = thumbnail(&path, 10).unwrap_err().to_string();
        assert!(missing.starts_with(&format!("{}: cannot open the image: ", path.display())), "{missing}");
        std::fs::write(&path, b"not an image").unwrap();
        let garbage = thumbnail(&path, 10).unwrap_err().to_string();
        assert!(garbage.starts_with(&format!("{}: cannot decode the image: ", path.display())), "{garbage}");
    }

    #[test]
    fn boxes_do_not_overlap_and_sit_on_their_points_when_free() {
        // Ten boxes wanted at one point, one far away.
        let mut points = vec![(200, 200); 10];
        points.push((500, 500));
        let sizes = vec![(40, 30); 11];
        let spots = place(&points, &sizes, [0, 0, 600, 600], 280);
        let rects: Vec<[i32; 4]> =
            spots.iter().map(|s| s.unwrap()).map(|(x, y)| [x, y, x + 40, y + 30]).collect();
        for (i, a) in rects.iter().enumerate() {
            assert!(a[0] >= 0 && a[1] >= 0 && a[2] <= 600 && a[3] <= 600);
            for b in &rects[i + 1..] {
                assert!(a[2] <= b[0] || b[2] <= a[0] || a[3] <= b[1] || b[3] <= a[1], "{a:?} overlaps {b:?}");
            }
        }
        assert_eq!(spots[0], Some((180, 185)), "the first is centred on its point");
        assert_eq!(spots[10], Some((480, 485)), "a lone one too");
        // Without room, a box is left out.
        let crowded = place(&[(20, 15), (20, 15)], &[(40, 30), (40, 30)], [0, 0, 40, 30], 280);
        assert_eq!(crowded, vec![Some((0, 0)), None]);
    }

    #[test]
    fn thumbnails_are_framed_in_their_relation_and_rows_hold_their_relation() {
        let dir = tempfile::tempdir().unwrap();
        let query = placed("q", 10, (1.0, 1.0));
        // A zoom-in (low enclosure, high concentration) and a zoom-out.
        let items = [placed("in", 201, (0.2, 0.9)), placed("out", 202, (0.9, 0.2))];
        let t = RelationThresholds::default();
        enclosure_concentration_map(&dir.path().join("map"), &query, &items, &t).unwrap();
        let map = image::open(dir.path().join("map.png")).unwrap().to_rgb8();
        assert_eq!(
            map.dimensions(),
            Map { query: &query, items: &items, thresholds: &t, layout: Default::default() }.size()
        );
        let svg = std::fs::read_to_string(dir.path().join("map.svg")).unwrap();
        assert_eq!(svg.matches("data:image/jpeg;base64,").count(), 3, "two results and the query");
        // Each thumbnail is on the map, the zoom-in left of and above the zoom-out.
        let find = |shade: u8| {
            let (mut sx, mut sy, mut n) = (0u64, 0u64, 0u64);
            for (x, y, p) in map.enumerate_pixels() {
                if p.0 == [shade, 0, 0] {
                    (sx, sy, n) = (sx + u64::from(x), sy + u64::from(y), n + 1);
                }
            }
            assert_eq!(n, 40 * 30, "the whole thumbnail {shade} shows");
            (sx / n, sy / n)
        };
        let (zin, zout) = (find(201), find(202));
        assert!(zin.0 < zout.0 && zin.1 < zout.1, "{zin:?} {zout:?}");
        let axes = [
            "enclosure NBO(q→r): how much of the query r shows",
            "concentration NBO(r→q): how much of r lies in the query",
        ];
        for t in axes.iter().chain(&[
            "zoom-in (1)",
            "zoom-out (1)",
            "clone-like (0)",
            "crop-out (0)",
            "unrelated (0)",
        ]) {
            assert!(super::super::has_text(&svg, t), "no text `{t}`");
        }

        relation_grid(&dir.path().join("grid"), &query, &items, &[1, 1, 0, 0, 0], 3, &t).unwrap();
        let grid = image::open(dir.path().join("grid.png")).unwrap().to_rgb8();
        let g = Grid { query: &query, items: &items, counts: &[1, 1, 0, 0, 0], per_row: 3, thresholds: &t };
        let tops = g.tops();
        assert_eq!(grid.dimensions(), g.size());
        // Row 0 (zoom-in) holds "in", row 1 (zoom-out) holds "out".
        assert_eq!(grid.get_pixel(LABEL + 5, tops[0] + 5).0, [201, 0, 0]);
        assert_eq!(grid.get_pixel(LABEL + 5, tops[1] + 5).0, [202, 0, 0]);
        let svg = std::fs::read_to_string(dir.path().join("grid.svg")).unwrap();
        for t in ["pred e 0.20 c 0.90", "true e 0.50 c 0.50", "zoom-in", "n = 1", "none among the results"] {
            assert!(super::super::has_text(&svg, t), "no text `{t}`");
        }
    }
}
