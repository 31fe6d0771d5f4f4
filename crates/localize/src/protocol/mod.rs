//! The paper's Table-2 protocol with any retrieval method: each method ranks the gallery for
//! every query (an oracle, a floor, or score matrices such as a model's predicted overlaps),
//! each row of the table localizes every query against what its method picked (the k-th
//! best frame, the best of N candidates, N pooled, pre-scaled, refined), and [`summarise`]
//! gives the row's medians. No model here: a model enters as its score matrices, so a front
//! end that embeds images (the CLI, Python) brings those.

mod outputs;
mod select;

use std::path::PathBuf;
use std::time::Instant;

use boxes::{relative_scale, ScalePolicy};
use rayon::prelude::*;
use scenes::{Frame, Scene};
use serde::Serialize;

pub use outputs::{write_hloc_poses, write_outputs, write_queries_csv, write_summary};
pub use select::{FrameSelection, UnposedQueries};

use crate::{
    retrieval, ColourIntrinsics, DetectedQuery, GalleryCache, LocalizeConfig, LocalizeError, PosedGallery,
    Query, QueryResult, Result, Timings,
};

/// How a method ranks the gallery for one query.
#[derive(Debug, Clone)]
pub enum Ranker {
    /// The gallery frame nearest in capture order (an oracle on video data).
    Time,
    /// The gallery camera nearest in centre among those looking within `max_angle` degrees.
    Pose { max_angle: f64 },
    /// A random gallery frame (a floor).
    Random { seed: u64 },
    /// Directed overlaps, row-major `[query][gallery]`: `forward` = O(q→g), `backward` =
    /// O(g→q); `directional` when the two differ (boxes, NSO), so pre-scaling applies.
    Overlaps { forward: Vec<f32>, backward: Vec<f32>, directional: bool, seconds_per_query: f64 },
}

/// A named retrieval method: one line of the table per row it runs.
#[derive(Debug, Clone)]
pub struct Method {
    pub name: String,
    pub ranker: Ranker,
}

/// The gallery frame a method picked for a query.
#[derive(Debug, Clone, Copy)]
pub struct Pick {
    /// Index into the gallery.
    pub gallery: usize,
    /// (O(q→g), O(g→q)) of the picked pair, for direction-aware methods.
    pub overlaps: Option<(f32, f32)>,
    pub retrieval_s: f64,
}

/// An image to localize: a frame of the scene (with its pose), or an image without a pose
/// (its camera given or guessed).
#[derive(Debug, Clone)]
pub struct QueryItem {
    pub name: String,
    pub image: PathBuf,
    pub camera: geometry::Camera,
    pub truth: Option<geometry::Pose>,
    /// Position in the scene, for the capture-order oracle.
    pub scene_index: Option<usize>,
}

impl QueryItem {
    /// A frame of the scene as a query, with its pose as the truth.
    pub fn from_frame(scene: &Scene, index: usize) -> Self {
        let f = &scene.frames[index];
        QueryItem {
            name: f.name.clone(),
            image: f.image.clone(),
            camera: f.camera,
            truth: Some(f.camera.world_from_camera),
            scene_index: Some(index),
        }
    }

    /// An image without a pose as a query, of `width` × `height` pixels: its camera from
    /// `intrinsics` (fx, fy, cx, cy at its size, pixel centres at integer coordinates, as
    /// OpenCV calibrations write them), or else the gallery camera's intrinsics scaled to its
    /// size. Named by its file name.
    pub fn unposed(
        image: PathBuf,
        (width, height): (u32, u32),
        intrinsics: Option<[f64; 4]>,
        gallery: &geometry::Camera,
    ) -> std::result::Result<Self, geometry::GeometryError> {
        let intrinsics = match intrinsics {
            Some([fx, fy, cx, cy]) => geometry::Intrinsics::from_integer_centred(fx, fy, cx, cy)?,
            None => gallery.intrinsics.scaled(
                f64::from(width) / f64::from(gallery.width),
                f64::from(height) / f64::from(gallery.height),
            ),
        };
        let camera =
            geometry::Camera { intrinsics, width, height, world_from_camera: geometry::Pose::identity() };
        let name = image.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        Ok(QueryItem { name, image, camera, truth: None, scene_index: None })
    }

    pub fn query(&self) -> Query<'_> {
        Query { name: &self.name, image: &self.image, camera: &self.camera, truth: self.truth.as_ref() }
    }
}

/// The gallery frames of a scene and the queries localized against them.
pub struct Frames<'a> {
    pub scene: &'a Scene,
    /// Scene indices of the gallery frames.
    pub gallery: Vec<usize>,
    /// The same frames with their poses, for searches by pose.
    pub posed: PosedGallery<'a>,
    pub queries: Vec<QueryItem>,
}

impl std::fmt::Debug for Frames<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Frames")
            .field("scene", &self.scene.root)
            .field("gallery", &self.gallery.len())
            .field("queries", &self.queries.len())
            .finish()
    }
}

impl<'a> Frames<'a> {
    pub fn new(scene: &'a Scene, gallery: Vec<usize>, queries: Vec<QueryItem>) -> Self {
        let posed = PosedGallery::new(gallery.iter().map(|&i| &scene.frames[i]).collect());
        Frames { scene, gallery, posed, queries }
    }

    pub fn gallery_frame(&self, g: usize) -> &Frame {
        self.posed.frames()[g]
    }

    /// Every query has a true pose, so errors can be computed.
    pub fn posed(&self) -> bool {
        self.queries.iter().all(|q| q.truth.is_some())
    }
}

impl Method {
    /// The gallery frame at `rank` (0 = best) for query `q`; None when there is none.
    pub fn pick(&self, frames: &Frames<'_>, q: usize, rank: usize) -> Option<Pick> {
        let started = Instant::now();
        let ng = frames.gallery.len();
        let (gallery, overlaps, extra) = match &self.ranker {
            Ranker::Time => {
                (retrieval::by_time(frames.queries[q].scene_index?, &frames.gallery, rank)?, None, 0.0)
            }
            Ranker::Pose { max_angle } => {
                let query = frames.queries[q].truth.as_ref()?;
                (retrieval::by_pose(query, frames.posed.poses(), rank, *max_angle)?, None, 0.0)
            }
            Ranker::Random { seed } => (retrieval::random(ng, *seed ^ rank as u64, q as u64)?, None, 0.0),
            Ranker::Overlaps { forward, backward, directional, seconds_per_query } => {
                let row = q * ng..(q + 1) * ng;
                let scores: Vec<f32> =
                    forward[row.clone()].iter().zip(&backward[row]).map(|(f, b)| 0.5 * (f + b)).collect();
                let g = retrieval::by_score(&scores, rank)?;
                let pair = (forward[q * ng + g], backward[q * ng + g]);
                (g, directional.then_some(pair), *seconds_per_query)
            }
        };
        Some(Pick { gallery, overlaps, retrieval_s: started.elapsed().as_secs_f64() + extra })
    }

    /// Seconds per query that every pick repeats in its `retrieval_s` although they are
    /// spent once (embedding the query).
    fn per_query_s(&self) -> f64 {
        match self.ranker {
            Ranker::Overlaps { seconds_per_query, .. } => seconds_per_query,
            _ => 0.0,
        }
    }

    /// The method predicts both directions, so its rows can be pre-scaled.
    pub fn directional(&self) -> bool {
        matches!(self.ranker, Ranker::Overlaps { directional: true, .. })
    }
}

/// One line of the summary table.
#[derive(Debug, Serialize)]
pub struct SummaryRow {
    pub method: String,
    pub k: usize,
    /// Gallery frames tried per query (the one with the most inliers kept, or all pooled).
    pub candidates: usize,
    /// The candidates' matches pooled into one PnP.
    pub pooled: bool,
    pub prescaled: bool,
    /// Re-localized against the gallery camera nearest to the first estimate (--refine).
    pub refined: bool,
    pub queries: usize,
    /// Medians over all queries, failures counted as infinite (None when over half failed).
    pub median_translation_m: Option<f64>,
    pub median_rotation_deg: Option<f64>,
    /// Share of all queries within 5 cm and 5°.
    pub within_5cm_5deg: f64,
    pub failures: usize,
    /// Mean seconds per query.
    pub seconds_retrieval: f64,
    pub seconds_features: f64,
    pub seconds_matching: f64,
    pub seconds_pnp: f64,
}

/// What one query came to in one row.
#[derive(Debug)]
pub struct Outcome {
    pub pick: Option<Pick>,
    pub query_scale: f64,
    pub gallery_scale: f64,
    pub result: Option<QueryResult>,
    /// When refinement replaced the first pose: the frames localized against before the one
    /// whose pose is kept, the first localization's first, joined by `>`.
    pub refined_from: Option<String>,
}

/// What one row of the table runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RowSpec {
    /// Index into the methods.
    pub method: usize,
    pub k: usize,
    /// Gallery frames tried (ranks k … k + candidates − 1); the most inliers wins, or
    /// with `pooled` their matches go into one PnP.
    pub candidates: usize,
    pub pooled: bool,
    pub prescaled: bool,
    /// Re-localized from the row without refinement, which runs before it.
    pub refined: bool,
}

impl RowSpec {
    /// The name of the row's hloc poses file: the method (characters other than letters,
    /// digits, `.`, `_` and `-` as `-`), then `_k{k}`, `_best{n}` or `_pooled{n}`,
    /// `_prescaled`, `_refined`.
    pub fn file_stem(&self, method: &str) -> String {
        let mut stem: String = method
            .chars()
            .map(|c| if c.is_ascii_alphanumeric() || "._-".contains(c) { c } else { '-' })
            .collect();
        stem += &format!("_k{}", self.k);
        if self.pooled {
            stem += &format!("_pooled{}", self.candidates);
        } else if self.candidates > 1 {
            stem += &format!("_best{}", self.candidates);
        }
        if self.prescaled {
            stem += "_prescaled";
        }
        if self.refined {
            stem += "_refined";
        }
        stem
    }

    /// The row as a person reads it, e.g. "box k = 1, best of 3, pre-scaled".
    pub fn label(&self, method: &str) -> String {
        let mut label = format!("{method} k = {}", self.k);
        if self.pooled {
            label += &format!(", top {} pooled", self.candidates);
        } else if self.candidates > 1 {
            label += &format!(", best of {}", self.candidates);
        }
        if self.prescaled {
            label += ", pre-scaled";
        }
        if self.refined {
            label += ", refined";
        }
        label
    }
}

/// The rows of the table besides the plain one per method, k and candidate count.
#[derive(Debug, Clone, Copy, Default)]
pub struct RowKinds {
    /// A pre-scaled row for each method that predicts both directions.
    pub prescale: bool,
    /// A pooled row for each candidate count above one.
    pub pool: bool,
    /// A refined row after each row but the pose oracle's.
    pub refine: bool,
}

/// Every row to run, in order: per method, k and candidate count the plain row, then its
/// pre-scaled and pooled variants, each followed by its refined row.
pub fn plan_rows(methods: &[Method], k: &[usize], candidates: &[usize], kinds: RowKinds) -> Vec<RowSpec> {
    let mut plan = Vec::new();
    for (m, method) in methods.iter().enumerate() {
        for &k in k {
            for &candidates in candidates {
                let row =
                    RowSpec { method: m, k, candidates, pooled: false, prescaled: false, refined: false };
                let mut rows = vec![row];
                if kinds.prescale && method.directional() {
                    rows.push(RowSpec { prescaled: true, ..row });
                }
                // Pooled frames have a scale each, so pooled rows are not pre-scaled.
                if kinds.pool && candidates > 1 {
                    rows.push(RowSpec { pooled: true, ..row });
                }
                for row in rows {
                    plan.push(row);
                    // Refining the pose oracle would look for the frame it already has.
                    if kinds.refine && !matches!(method.ranker, Ranker::Pose { .. }) {
                        plan.push(RowSpec { refined: true, ..row });
                    }
                }
            }
        }
    }
    plan
}

/// A row and what each query came to.
#[derive(Debug)]
pub struct RowRun {
    pub spec: RowSpec,
    pub outcomes: Vec<Outcome>,
}

/// How every row localizes.
#[derive(Debug, Clone, Copy)]
pub struct RowSettings {
    pub colour: ColourIntrinsics,
    /// Degrees between viewing directions that a refinement's nearest camera may have.
    pub max_angle: f64,
}

/// Runs every row of `plan` in order, each over every query (on the current rayon pool):
/// `on_query` after each query, `on_row` with each finished row's index and summary.
pub fn run_rows(
    plan: &[RowSpec],
    methods: &[Method],
    frames: &Frames<'_>,
    settings: RowSettings,
    cache: &GalleryCache,
    on_query: &(dyn Fn() + Sync),
    on_row: &mut (dyn FnMut(usize, &RowSpec, &SummaryRow) + Send),
) -> Result<Vec<RowRun>> {
    let mut runs: Vec<RowRun> = Vec::with_capacity(plan.len());
    for (row, &spec) in plan.iter().enumerate() {
        let run = run_row(spec, &runs, methods, frames, settings, cache, on_query)?;
        on_row(row, &spec, &summarise(&methods[spec.method].name, &run));
        runs.push(run);
    }
    Ok(runs)
}

/// Runs one row over every query (in parallel, on the current rayon pool), calling
/// `on_query` after each. A refined row starts from the outcomes of the same row unrefined,
/// which must be among `done`.
pub fn run_row(
    spec: RowSpec,
    done: &[RowRun],
    methods: &[Method],
    frames: &Frames<'_>,
    settings: RowSettings,
    cache: &GalleryCache,
    on_query: &(dyn Fn() + Sync),
) -> Result<RowRun> {
    let first = match spec.refined {
        true => {
            Some(done.iter().find(|r| r.spec == RowSpec { refined: false, ..spec }).ok_or_else(|| {
                LocalizeError::Config(format!(
                    "{}: its unrefined row must run first",
                    spec.label(&methods[spec.method].name)
                ))
            })?)
        }
        false => None,
    };
    let outcomes = (0..frames.queries.len())
        .into_par_iter()
        .map(|q| {
            let outcome = match first {
                Some(first) => refine(&first.outcomes[q], frames, q, settings, cache),
                None => localize_one(&methods[spec.method], frames, q, spec, settings.colour, cache),
            };
            on_query();
            outcome
        })
        .collect();
    Ok(RowRun { spec, outcomes })
}

fn localize_one(
    method: &Method,
    frames: &Frames<'_>,
    q: usize,
    spec: RowSpec,
    colour: ColourIntrinsics,
    cache: &GalleryCache,
) -> Outcome {
    let picks: Vec<Pick> =
        (spec.k..spec.k + spec.candidates).map_while(|rank| method.pick(frames, q, rank)).collect();
    if picks.is_empty() {
        return Outcome::NO_PICK;
    }
    // The query is embedded once however many candidates are ranked.
    let retrieval_s =
        picks.iter().map(|p| p.retrieval_s).sum::<f64>() - (picks.len() - 1) as f64 * method.per_query_s();
    if spec.pooled {
        return localize_pooled(frames, q, &picks, retrieval_s, colour, cache);
    }
    let mut best: Option<Outcome> = None;
    let mut spent = Timings::default();
    // The query's SIFT, per query scale (one unless pre-scaling), shared by the candidates.
    let mut detected: Vec<DetectedQuery> = Vec::new();
    for &pick in &picks {
        let outcome = localize_pick(frames, q, pick, spec.prescaled, colour, cache, &mut detected);
        if let Some(result) = &outcome.result {
            spent += result.timings;
        }
        let inliers = |o: &Outcome| o.result.as_ref().filter(|r| r.estimate.is_some()).map(|r| r.inliers);
        if best.as_ref().is_none_or(|b| inliers(&outcome) > inliers(b)) {
            best = Some(outcome);
        }
    }
    let Some(mut best) = best else { return Outcome::NO_PICK };
    spent.features += detected.iter().map(|d| d.seconds).sum::<f64>();
    // The row pays for every candidate it tried.
    if let (Some(pick), Some(result)) = (best.pick.as_mut(), best.result.as_mut()) {
        pick.retrieval_s = retrieval_s;
        result.timings = spent;
    }
    best
}

/// Localizes query `q` against all of `picks` at once; the outcome's pick is the first of
/// them (its overlaps), with the retrieval time of all.
fn localize_pooled(
    frames: &Frames<'_>,
    q: usize,
    picks: &[Pick],
    retrieval_s: f64,
    colour: ColourIntrinsics,
    cache: &GalleryCache,
) -> Outcome {
    let galleries: Vec<&Frame> = picks.iter().map(|p| frames.gallery_frame(p.gallery)).collect();
    let cfg = LocalizeConfig { colour, ..LocalizeConfig::default() };
    let result = crate::localize_query_pooled(&frames.queries[q].query(), &galleries, &cfg, cache);
    Outcome {
        pick: Some(Pick { retrieval_s, ..picks[0] }),
        query_scale: 1.0,
        gallery_scale: 1.0,
        result: Some(result),
        refined_from: None,
    }
}

/// Localizes query `q` against the picked gallery frame, pre-scaled when asked, with the
/// query's features from `detected` (detected and added there when not yet at this scale);
/// the result's feature seconds leave out the query's detection.
fn localize_pick(
    frames: &Frames<'_>,
    q: usize,
    pick: Pick,
    prescaled: bool,
    colour: ColourIntrinsics,
    cache: &GalleryCache,
    detected: &mut Vec<DetectedQuery>,
) -> Outcome {
    let (query, gallery) = (&frames.queries[q], frames.gallery_frame(pick.gallery));
    let (mut query_scale, mut gallery_scale) = (1.0, 1.0);
    if let (true, Some((forward, backward))) = (prescaled, pick.overlaps) {
        let pixels = |c: &geometry::Camera| u64::from(c.width) * u64::from(c.height);
        // No shared surface predicted: no scale is defined, so the images stay as they are.
        if let Ok(s) = relative_scale(
            f64::from(forward),
            f64::from(backward),
            pixels(&query.camera),
            pixels(&gallery.camera),
            ScalePolicy::DownsampleOnly,
        ) {
            (query_scale, gallery_scale) = (s.factor_x, s.factor_y);
        }
    }
    let cfg = LocalizeConfig { query_scale, gallery_scale, colour, ..LocalizeConfig::default() };
    let at = match detected.iter().position(|d| d.fits(&cfg)) {
        Some(i) => i,
        None => {
            detected.push(DetectedQuery::detect(&query.query(), &cfg));
            detected.len() - 1
        }
    };
    let result = crate::localize_detected(&query.query(), &detected[at], &[gallery], &cfg, cache);
    Outcome { pick: Some(pick), query_scale, gallery_scale, result: Some(result), refined_from: None }
}

/// [`crate::refine_by_pose`] of query `q`, starting from its `first` outcome; the refined
/// outcome pays for the first localization and every round.
fn refine(
    first: &Outcome,
    frames: &Frames<'_>,
    q: usize,
    settings: RowSettings,
    cache: &GalleryCache,
) -> Outcome {
    let Some(first_result) = first.result.as_ref() else {
        return Outcome { result: None, refined_from: None, ..*first };
    };
    let cfg = LocalizeConfig { colour: settings.colour, ..LocalizeConfig::default() };
    let refined = crate::refine_by_pose(
        &frames.queries[q].query(),
        first_result,
        &frames.posed,
        settings.max_angle,
        &cfg,
        cache,
    );
    let moved = !refined.path.is_empty();
    let (query_scale, gallery_scale) =
        if moved { (1.0, 1.0) } else { (first.query_scale, first.gallery_scale) };
    Outcome {
        pick: first.pick.map(|p| Pick { retrieval_s: p.retrieval_s + refined.search_seconds, ..p }),
        query_scale,
        gallery_scale,
        result: Some(refined.result),
        refined_from: moved.then(|| refined.path.join(">")),
    }
}

impl Outcome {
    /// No gallery frame at the asked rank.
    pub const NO_PICK: Outcome =
        Outcome { pick: None, query_scale: 1.0, gallery_scale: 1.0, result: None, refined_from: None };

    /// (translation m, rotation °) when localized.
    pub fn errors(&self) -> Option<(f64, f64)> {
        let e = self.result.as_ref()?.errors?;
        Some((e.translation, e.rotation_deg))
    }

    /// The gallery frame localized against (`+`-joined when pooled); empty without a pick.
    pub fn gallery_name(&self, frames: &Frames<'_>) -> String {
        match (&self.result, &self.pick) {
            (Some(r), _) => r.gallery.clone(),
            (None, Some(p)) => frames.gallery_frame(p.gallery).name.clone(),
            (None, None) => String::new(),
        }
    }

    /// Why the query was not localized; empty when it was.
    pub fn failure(&self) -> String {
        match (&self.pick, &self.result) {
            (None, _) => "no gallery frame at this rank".into(),
            (_, Some(r)) => r.failure.clone().unwrap_or_default(),
            (_, None) => String::new(),
        }
    }
}

/// The median with failures counted as +∞ (None when they are the majority).
fn median_with_failures(mut values: Vec<f64>, total: usize) -> Option<f64> {
    values.sort_by(f64::total_cmp);
    values.get(total / 2).copied()
}

/// The summary line of a row of method `name`.
pub fn summarise(name: &str, run: &RowRun) -> SummaryRow {
    let n = run.outcomes.len();
    let errors: Vec<(f64, f64)> = run.outcomes.iter().filter_map(Outcome::errors).collect();
    let mean = |f: &dyn Fn(&Outcome) -> f64| run.outcomes.iter().map(f).sum::<f64>() / n.max(1) as f64;
    let timing = |f: fn(&Timings) -> f64| mean(&|o| o.result.as_ref().map_or(0.0, |r| f(&r.timings)));
    SummaryRow {
        method: name.to_owned(),
        k: run.spec.k,
        candidates: run.spec.candidates,
        pooled: run.spec.pooled,
        prescaled: run.spec.prescaled,
        refined: run.spec.refined,
        queries: n,
        median_translation_m: median_with_failures(errors.iter().map(|e| e.0).collect(), n),
        median_rotation_deg: median_with_failures(errors.iter().map(|e| e.1).collect(), n),
        within_5cm_5deg: errors.iter().filter(|(t, r)| *t < 0.05 && *r < 5.0).count() as f64
            / n.max(1) as f64,
        failures: n - errors.len(),
        seconds_retrieval: mean(&|o| o.pick.as_ref().map_or(0.0, |p| p.retrieval_s)),
        seconds_features: timing(|t| t.features),
        seconds_matching: timing(|t| t.matching),
        seconds_pnp: timing(|t| t.pnp),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn medians_count_failures_as_infinite() {
        assert_eq!(median_with_failures(vec![3.0, 1.0, 2.0], 3), Some(2.0));
        // 2 of 5 failed: the median is the third smallest of all five.
        assert_eq!(median_with_failures(vec![5.0, 1.0, 4.0], 5), Some(5.0));
        assert_eq!(median_with_failures(vec![1.0, 2.0], 5), None);
    }

    #[test]
    fn unposed_queries_take_the_given_camera_or_the_gallery_one_scaled() {
        let gallery = geometry::Camera {
            intrinsics: geometry::Intrinsics::new(585.0, 585.0, 320.0, 240.0).unwrap(),
            width: 640,
            height: 480,
            world_from_camera: geometry::Pose::identity(),
        };
        let half = QueryItem::unposed("q/a.jpg".into(), (320, 240), None, &gallery).unwrap();
        assert_eq!(half.name, "a.jpg");
        assert_eq!((half.camera.width, half.camera.height), (320, 240));
        let k = half.camera.intrinsics;
        assert_eq!((k.fx, k.fy, k.cx, k.cy), (292.5, 292.5, 160.0, 120.0));
        assert!(half.truth.is_none() && half.scene_index.is_none());
        // Given in OpenCV's convention (pixel centres at integers): +0.5 on the principal point.
        let given =
            QueryItem::unposed("b.png".into(), (100, 80), Some([90.0, 91.0, 49.5, 39.5]), &gallery).unwrap();
        let k = given.camera.intrinsics;
        assert_eq!((k.fx, k.fy, k.cx, k.cy), (90.0, 91.0, 50.0, 40.0));
        assert!(QueryItem::unposed("c.png".into(), (100, 80), Some([-1.0, 1.0, 0.0, 0.0]), &gallery).is_err());
    }

    fn method(name: &str, ranker: Ranker) -> Method {
        Method { name: name.into(), ranker }
    }

    #[test]
    fn rows_are_planned_per_method_with_their_variants() {
        let overlaps =
            Ranker::Overlaps { forward: vec![], backward: vec![], directional: true, seconds_per_query: 0.0 };
        let methods = [method("pose", Ranker::Pose { max_angle: 30.0 }), method("box", overlaps)];
        let kinds = RowKinds { prescale: true, pool: true, refine: true };
        let stems: Vec<String> = plan_rows(&methods, &[1], &[1, 3], kinds)
            .iter()
            .map(|r| r.file_stem(&methods[r.method].name))
            .collect();
        // The pose oracle is neither pre-scaled (one direction) nor refined (it has the pose).
        assert_eq!(
            stems,
            [
                "pose_k1",
                "pose_k1_best3",
                "pose_k1_pooled3",
                "box_k1",
                "box_k1_refined",
                "box_k1_prescaled",
                "box_k1_prescaled_refined",
                "box_k1_best3",
                "box_k1_best3_refined",
                "box_k1_best3_prescaled",
                "box_k1_best3_prescaled_refined",
                "box_k1_pooled3",
                "box_k1_pooled3_refined",
            ]
        );
        assert_eq!(
            RowSpec { method: 0, k: 2, candidates: 3, pooled: true, prescaled: false, refined: true }
                .label("a b"),
            "a b k = 2, top 3 pooled, refined"
        );
        assert_eq!(
            RowSpec { method: 0, k: 1, candidates: 1, pooled: false, prescaled: false, refined: false }
                .file_stem("a/b c"),
            "a-b-c_k1"
        );
    }
}
