//! `boxoverlap train`: fit a box (or vector) embedding to ground-truth overlaps.

mod args;

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use model::crops::CropAugment;
use model::data::Augment;
use model::optim::AdamConfig;
use model::train::{self, EvalSet, Progress, ScaleTarget, Start, TrainConfig, TrainSet};
use model::train_set::{Needs, Part};

use crate::data::open_scene_or_default;
use crate::ui;

pub use args::Args;

/// The training frames and targets of every --train-gt: the first of `scene`, the others of
/// their --train-scene or the scene their overlap.json names ([`TrainSet::assemble`]).
fn training_set(
    args: &Args,
    scene: &scenes::Scene,
    input: [i64; 2],
    cache: &Path,
) -> Result<(TrainSet, Option<CropAugment>)> {
    let scenes_of_sets =
        scenes_after_the_first(&args.train_gt, &args.train_scene, "train", &args.scene_options)?;
    let missing: Vec<String> = args
        .train_gt
        .iter()
        .filter(|gt| !gt.join(scenes::ground_truth::CROPS_FILE).is_file())
        .map(|gt| gt.display().to_string())
        .collect();
    if args.crops.is_some_and(|share| share > 0.0) && !missing.is_empty() {
        bail!(
            "--crops needs crop grids beside every --train-gt ({} has none): compute them with `boxoverlap \
             overlap … --crop-grid 16x20`",
            missing.join(", ")
        );
    }
    let mut parts = Vec::with_capacity(args.train_gt.len());
    for (i, gt) in args.train_gt.iter().enumerate() {
        let targets = model::OverlapTargets::read(gt)
            .with_context(|| format!("training ground truth {}", gt.display()))?;
        let set_scene = if i == 0 { scene } else { &scenes_of_sets[i - 1] };
        crate::data::check_ground_truth_scene(gt, set_scene)?;
        parts.push(Part { gt, scene: set_scene, targets });
    }
    if parts.len() > 1 {
        eprintln!("{}", report::training::parts(&parts));
    }
    // Grids are read for every set, or for none (see `missing`).
    let needs = Needs {
        input,
        cache,
        crops: args.crops != Some(0.0) && missing.is_empty(),
        geometric_scales: args.scale_target() == ScaleTarget::Geometric,
    };
    let bar = ui::spinner("training set");
    let (set, scales_from) = TrainSet::assemble(parts, &needs, &|| bar.inc(1))?;
    bar.finish_and_clear();
    for line in scales_from.iter().filter_map(report::training::computed_scales) {
        eprintln!("{line}");
    }
    let Some(crops) = &set.crops else { return Ok((set, None)) };
    let rows = crops.grid_rows();
    if let Some(asked) = args.crop_rows.filter(|&r| r > rows) {
        return Err(ui::usage(format!(
            "--crop-rows {asked} is above the {rows} rows of the ground truth's crop grid"
        )));
    }
    let augment = CropAugment {
        share: args.crops.unwrap_or(args.recipe().crop_share),
        min_rows: args.crop_rows.unwrap_or(rows / 2).max(1),
    };
    Ok((set, Some(augment)))
}

/// The scenes of every `--{role}-gt` after the first (whose scene is SCENE): its
/// `--{role}-scene`, else the scene its overlap.json names.
fn scenes_after_the_first(
    gts: &[PathBuf],
    given: &[PathBuf],
    role: &str,
    options: &crate::data::SceneOptions,
) -> Result<Vec<scenes::Scene>> {
    if !given.is_empty() && given.len() >= gts.len() {
        return Err(ui::usage(format!(
            "{} --{role}-scene for {} --{role}-gt: the first --{role}-gt's scene is SCENE, --{role}-scene \
             names the scenes of the others",
            given.len(),
            gts.len()
        )));
    }
    let mut opened = Vec::with_capacity(gts.len().saturating_sub(1));
    for (i, gt) in gts.iter().enumerate().skip(1) {
        let path = match given.get(i - 1) {
            Some(p) => p.clone(),
            None => recorded_scene(gt, role)?,
        };
        opened.push(crate::data::open_scene_with(&path, options)?);
    }
    Ok(opened)
}

/// The scene an `overlap` output folder was computed on (its overlap.json's `scene`).
fn recorded_scene(gt: &Path, role: &str) -> Result<PathBuf> {
    let summary = gt.join(scenes::ground_truth::SUMMARY_FILE);
    let scene = scenes::ground_truth::Origin::read(gt)?.and_then(|o| o.scene).filter(|p| p.is_dir());
    let what = if role == "train" { "training" } else { "validation" };
    scene.with_context(|| {
        format!(
            "{what} ground truth {}: give its scene with --{role}-scene ({} names none that exists here)",
            gt.display(),
            summary.display()
        )
    })
}

/// One validation set per --val-gt, scored against NSO (also the frustum-trained baseline, as
/// the paper does), or against the measure on request the model learns.
fn validation_sets(
    args: &Args,
    scene: &scenes::Scene,
    input: [i64; 2],
    cache: &Path,
    trained: &[String],
) -> Result<Vec<EvalSet>> {
    let others = scenes_after_the_first(&args.val_gt, &args.val_scene, "val", &args.scene_options)?;
    let scored_by = if args.target.always_computed() { model::Target::Nso } else { args.target };
    let mut sets = Vec::with_capacity(args.val_gt.len());
    for (i, gt) in args.val_gt.iter().enumerate() {
        let set_scene = if i == 0 { scene } else { &others[i - 1] };
        let targets = model::OverlapTargets::read(gt)
            .and_then(|t| t.scored_by(scored_by))
            .with_context(|| format!("validation ground truth {}", gt.display()))?;
        crate::data::check_ground_truth_scene(gt, set_scene)?;
        let images = crate::data::load_images(set_scene, &targets.names, input, cache)?;
        sets.push(EvalSet::new(images, targets, args.val_pairs, args.seed, trained)?);
    }
    Ok(sets)
}

pub fn run(args: &Args) -> Result<()> {
    if let Some(t) = args.threads {
        tch::set_num_threads(t);
    }
    let device = tch::Device::cuda_if_available();
    let mut config = TrainConfig {
        net: args.net.config(),
        target: args.target,
        batch: args.batch,
        group: args.group,
        partner_overlap: args.partner_overlap,
        lr: args.lr,
        decay: args.decay,
        decay_every: args.decay_every(),
        anneal: args.anneal(),
        adam: AdamConfig { weight_decay: args.weight_decay(), ..AdamConfig::default() },
        augment: Augment { flip: args.flip, jitter: args.jitter },
        steps: args.steps,
        minutes: args.minutes,
        val_every: args.val_every,
        seed: args.seed,
        select: args.select,
        crops: None,
        keep_every: args.keep_every,
        scale_weight: args.scale_weight(),
        scale_target: args.scale_target(),
    };
    config.net.check()?;
    // `TrainConfig::check` refuses this too, but only after the scales took their minutes.
    if config.scale_target == ScaleTarget::Geometric && config.scale_weight == 0.0 {
        return Err(ui::usage(
            "--scale-target geometric trains the scale term: give it a --scale-weight > 0 (0.05 measured)",
        ));
    }
    if args.group > args.batch {
        return Err(ui::usage(format!("--group {} is larger than --batch {}", args.group, args.batch)));
    }
    // Everything is read and checked before the first step.
    let scene = open_scene_or_default(args.scene.as_deref(), &args.scene_options)?;
    atomic::Paths::new()
        .input("the scene", &scene.root)
        .inputs("--train-gt", &args.train_gt)
        .inputs("--train-scene", &args.train_scene)
        .inputs("--val-gt", &args.val_gt)
        .inputs("--val-scene", &args.val_scene)
        .inputs("--weights", &args.weights)
        .output("--out", &args.out)
        .check()?;
    let _out = atomic::OutputFolder::lock(&args.out)?;
    let cache = args.out.join("cache");
    let (train_set, crops) = training_set(args, &scene, config.net.input, &cache)?;
    config.crops = crops;
    let val = validation_sets(args, &scene, config.net.input, &cache, &train_set.targets.names)?;
    eprintln!("{}", report::training::plan(&config, &train_set, device));
    let start = match (&args.weights, args.resume) {
        (Some(_), true) => {
            return Err(ui::usage("--weights and --resume: a resumed run continues from its own checkpoint"))
        }
        (Some(w), false) => {
            let python = crate::data::project_venv_python()?;
            Start::Fresh {
                weights: Some(model::checkpoint::readable_weights(w, &args.out, &python, args.trust_pickle)?),
            }
        }
        (None, false) => Start::Fresh { weights: None },
        (None, true) => Start::Resume,
    };
    let bar = ui::progress(config.steps, "train");
    let mut on_progress = |p: Progress<'_>| match p {
        Progress::Weights(report) => bar.suspend(|| eprintln!("initial weights: {report}")),
        Progress::Step { step, loss, acc, .. } => {
            bar.set_position(step);
            bar.set_message(format!("loss {loss:.4} acc {:.0}%", 100.0 * acc));
        }
        Progress::Point(c) => bar.suspend(|| eprintln!("{}", report::training::point(c))),
    };
    let outcome = train::train(&config, &train_set, &val, &args.out, &start, device, &mut on_progress)?;
    bar.finish_and_clear();
    report::training::curves(&args.out, &outcome.state.curves)?;
    eprintln!("{}", report::training::finished(&outcome, config.select));
    Ok(())
}
