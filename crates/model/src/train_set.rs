//! A training set from one or more ground truths, as `train` and the demo build it: each
//! part's images and targets, the crops' sources from its crop grids and the geometric scales
//! of its supervised pairs (stored beside the ground truth, or computed), joined into one
//! [`TrainSet`] where several scenes are trained on at once.

use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::crops::CropSet;
use crate::data::ImageSet;
use crate::error::{ModelError, Result};
use crate::train::{
    dense_log_scales, geometric_log_scales, scale_supervised_pairs, stored_log_scales, TrainSet,
};
use crate::OverlapTargets;

/// One ground truth to train on.
#[derive(Debug)]
pub struct Part<'a> {
    /// The ground truth's folder: its crops.safetensors and scales.csv are read from it.
    pub gt: &'a Path,
    /// The scene the ground truth was computed on (its images are read).
    pub scene: &'a scenes::Scene,
    /// The ground truth's targets.
    pub targets: OverlapTargets,
}

/// What a training set holds besides the images and targets.
#[derive(Debug, Clone, Copy)]
pub struct Needs<'a> {
    /// The network's input size (crops are cut from frames at twice this).
    pub input: [i64; 2],
    /// Where decoded images are cached.
    pub cache: &'a Path,
    /// The crop sources: every part's crop grids (crops.safetensors) and frames.
    pub crops: bool,
    /// The geometric log scales of every supervised pair (`TrainSet::log_scales`).
    pub geometric_scales: bool,
}

/// Where a part's geometric scales came from.
#[derive(Debug, Clone, PartialEq)]
pub enum ScalesFrom {
    /// Read from the ground truth's scales.csv.
    Stored(PathBuf),
    /// Computed from the scene's depth: `known` of the `pairs` supervised directed pairs share
    /// a point, in `seconds`.
    Computed { pairs: usize, known: usize, seconds: f64 },
}

impl TrainSet {
    /// The training set of `parts`: one part as it is; several with the frames of the later
    /// parts named `<i>:<frame>` (the first keeps its names, which validation compares with),
    /// pairs across parts of different scene folders 0 both ways and unknown across parts of
    /// the same folder ([`OverlapTargets::combine`]), and no scale between parts. `tick` hears
    /// each frame whose surface a scale computation reads. Also says, per part, where its
    /// scales came from (empty without [`Needs::geometric_scales`]).
    pub fn assemble(
        mut parts: Vec<Part<'_>>,
        needs: &Needs<'_>,
        tick: &(dyn Fn() + Sync),
    ) -> Result<(TrainSet, Vec<ScalesFrom>)> {
        if parts.is_empty() {
            return Err(ModelError::Data("no ground truth to train on".into()));
        }
        let mut images = Vec::with_capacity(parts.len());
        let mut grids = Vec::new();
        let mut big = Vec::new();
        let mut log_scales = Vec::new();
        let mut scales_from = Vec::new();
        let mut first = 0;
        for part in &parts {
            images.push(ImageSet::load_frames(
                part.scene,
                &part.targets.names,
                needs.input,
                Some(needs.cache),
            )?);
            if needs.geometric_scales {
                let (scales, from) = part_log_scales(part, tick)?;
                log_scales.push((first, scales));
                scales_from.push(from);
            }
            if needs.crops {
                let path = part.gt.join(scenes::ground_truth::CROPS_FILE);
                let part_grids = scenes::ground_truth::CropGrids::read(&path)?
                    .select(&part.targets.names)
                    .map_err(|e| ModelError::Data(format!("{}: {e}", path.display())))?;
                grids.push((first, part_grids));
                let twice = [2 * needs.input[0], 2 * needs.input[1]];
                big.push(ImageSet::load_frames(part.scene, &part.targets.names, twice, Some(needs.cache))?);
            }
            first += part.targets.len();
        }
        let crops =
            if needs.crops { Some(CropSet { parts: grids, images: ImageSet::concat(big)? }) } else { None };
        // Frames of different parts share no surface, so no scale: the blocks off the diagonal stay NaN.
        let log_scales = needs.geometric_scales.then(|| dense_log_scales(&log_scales, first));
        if parts.len() == 1 {
            let (targets, images) = (parts.remove(0).targets, images.remove(0));
            return Ok((TrainSet { images, targets, crops, log_scales }, scales_from));
        }
        // Scenes are told apart by their folder: two parts of one scene may overlap.
        let place =
            |p: &Part<'_>| std::fs::canonicalize(&p.scene.root).unwrap_or_else(|_| p.scene.root.clone());
        let mut places: Vec<PathBuf> = Vec::new();
        let prefixes: Vec<String> =
            (0..parts.len()).map(|i| if i == 0 { String::new() } else { format!("{i}:") }).collect();
        let mut combine = Vec::with_capacity(parts.len());
        for (part, prefix) in parts.iter().zip(&prefixes) {
            let here = place(part);
            let id = places.iter().position(|p| *p == here).unwrap_or_else(|| {
                places.push(here);
                places.len() - 1
            });
            combine.push((&part.targets, prefix.as_str(), id));
        }
        let targets = OverlapTargets::combine(&combine)?;
        let images = ImageSet { names: targets.names.clone(), pixels: ImageSet::concat(images)?.pixels };
        Ok((TrainSet { images, targets, crops, log_scales }, scales_from))
    }
}

/// The geometric scales of `part`'s supervised pairs: those of its scales.csv, else computed.
fn part_log_scales(
    part: &Part<'_>,
    tick: &(dyn Fn() + Sync),
) -> Result<(crate::train::LogScales, ScalesFrom)> {
    let pairs = scale_supervised_pairs(&part.targets);
    let stored = part.gt.join(scenes::ground_truth::SCALES_FILE);
    if stored.is_file() {
        let file = scenes::ground_truth::PairScales::read(&stored)?;
        let scales = stored_log_scales(&part.targets, &pairs, &file.directed(&stored))?;
        return Ok((scales, ScalesFrom::Stored(stored)));
    }
    let started = Instant::now();
    let scales = geometric_log_scales(part.scene, &part.targets, &pairs, tick)?;
    let known = scales.len() - part.targets.len();
    Ok((scales, ScalesFrom::Computed { pairs: pairs.len(), known, seconds: started.elapsed().as_secs_f64() }))
}
