//! `boxoverlap train`: fit a box (or vector) embedding to ground-truth overlaps.

mod args;

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use model::crops::{CropAugment, CropSet};
use model::data::{Augment, ImageSet};
use model::optim::AdamConfig;
use model::train::{self, EvalSet, Progress, ScaleTarget, Selection, Start, TrainConfig, TrainSet};
use model::OverlapTargets;

use crate::data::open_scene_or_default;
use crate::ui;

pub use args::{Args, SelectArg};

/// The training frames and targets of every --train-gt: the first of `scene`, the others of
/// their --train-scene or the scene their overlap.json names. Frames of the later sets are
/// named `<set>:<frame>` (the first set's keep their names, which validation compares with).
fn training_set(
    args: &Args,
    scene: &scenes::Scene,
    input: [i64; 2],
    cache: &Path,
) -> Result<(TrainSet, Option<CropAugment>)> {
    if args.train_scene.len() >= args.train_gt.len() {
        return Err(ui::usage(format!(
            "{} --train-scene for {} --train-gt: the first --train-gt's scene is SCENE, --train-scene \
             names the scenes of the others",
            args.train_scene.len(),
            args.train_gt.len()
        )));
    }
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
    let mut grids = Vec::new();
    let mut big_images = Vec::new();
    let mut log_scales = Vec::new();
    let mut first = 0;
    for (i, gt) in args.train_gt.iter().enumerate() {
        let targets = model::OverlapTargets::read(gt)
            .with_context(|| format!("training ground truth {}", gt.display()))?;
        let own;
        let set_scene = if i == 0 {
            scene
        } else {
            let path = match args.train_scene.get(i - 1) {
                Some(p) => p.clone(),
                None => recorded_scene(gt)?,
            };
            own = crate::data::open_scene_with(&path, &args.scene_options)?;
            &own
        };
        crate::data::check_ground_truth_scene(gt, set_scene)?;
        let images = crate::data::load_images(set_scene, &targets.names, input, cache)?;
        if args.scale_target() == ScaleTarget::Geometric {
            let part = training_log_scales(set_scene, &targets, gt)
                .with_context(|| format!("the geometric scales of {}", gt.display()))?;
            log_scales.push((first, part));
        }
        if args.crops != Some(0.0) && missing.is_empty() {
            let (set_grids, images) = crate::data::crop_source(set_scene, gt, &targets.names, input, cache)?;
            grids.push((first, set_grids));
            big_images.push(images);
        }
        first += targets.len();
        // Scenes are told apart by their folder: two sets of one scene may overlap.
        let place = std::fs::canonicalize(&set_scene.root).unwrap_or_else(|_| set_scene.root.clone());
        parts.push((targets, images, if i == 0 { String::new() } else { format!("{i}:") }, place));
    }
    // Grids were read for every set, or for none (see `missing`).
    let crops = match args.crops {
        Some(0.0) => None,
        _ if grids.is_empty() => None,
        share => {
            let rows = grids.iter().map(|(_, g)| g.grid.rows).min().unwrap_or(2);
            if let Some(asked) = args.crop_rows.filter(|&r| r > rows) {
                return Err(ui::usage(format!(
                    "--crop-rows {asked} is above the {rows} rows of the ground truth's crop grid"
                )));
            }
            let augment = CropAugment {
                share: share.unwrap_or(args.recipe().crop_share),
                min_rows: args.crop_rows.unwrap_or(rows / 2).max(1),
            };
            let pixels = tch::Tensor::cat(&big_images.iter().map(|i| &i.pixels).collect::<Vec<_>>(), 0);
            let names = big_images.into_iter().flat_map(|i| i.names).collect();
            Some((augment, CropSet { parts: grids, images: ImageSet { names, pixels } }))
        }
    };
    let (augment, crops) = crops.map_or((None, None), |(a, c)| (Some(a), Some(c)));
    // Frames of different sets share no surface, so no scale: the blocks off the diagonal stay NaN.
    let log_scales = (!log_scales.is_empty()).then(|| train::dense_log_scales(&log_scales, first));
    if parts.len() == 1 {
        let (targets, images, _, _) = parts.remove(0);
        return Ok((TrainSet { images, targets, crops, log_scales }, augment));
    }
    let mut places: Vec<&PathBuf> = Vec::new();
    let mut combine = Vec::with_capacity(parts.len());
    for (targets, _, prefix, place) in &parts {
        let id = places.iter().position(|p| *p == place).unwrap_or_else(|| {
            places.push(place);
            places.len() - 1
        });
        combine.push((targets, prefix.as_str(), id));
    }
    let targets = OverlapTargets::combine(&combine)?;
    let pixels =
        tch::Tensor::cat(&parts.iter().map(|(_, images, _, _)| &images.pixels).collect::<Vec<_>>(), 0);
    let names = targets.names.clone();
    eprintln!(
        "training sets: {}",
        parts
            .iter()
            .zip(&args.train_gt)
            .map(|((t, _, _, place), gt)| format!(
                "{} ({} frames of {})",
                gt.display(),
                t.len(),
                place.display()
            ))
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok((TrainSet { images: ImageSet { names, pixels }, targets, crops, log_scales }, augment))
}

/// The geometric scales of the supervised pairs: those `gt`'s scales.csv holds, else
/// [`train::geometric_log_scales`] with a progress bar and a line on what it measured.
fn training_log_scales(
    scene: &scenes::Scene,
    targets: &OverlapTargets,
    gt: &Path,
) -> Result<train::LogScales> {
    let pairs = train::scale_supervised_pairs(targets);
    let stored = gt.join(scenes::ground_truth::SCALES_FILE);
    if stored.is_file() {
        let scales = scenes::ground_truth::PairScales::read(&stored)?;
        return train::stored_log_scales(targets, &pairs, &scales)
            .with_context(|| stored.display().to_string());
    }
    let bar = ui::progress(scenes::ground_truth::frames_of(&pairs).len() as u64, "scales");
    let started = std::time::Instant::now();
    let scales = train::geometric_log_scales(scene, targets, &pairs, &|| bar.inc(1))?;
    bar.finish_and_clear();
    eprintln!(
        "geometric scales of {} of {} directed pairs (NSO ≥ {} both ways) in {:.0} s (`overlap --scales` \
         keeps them with the ground truth)",
        scales.len() - targets.len(),
        pairs.len(),
        train::SCALE_MIN_OVERLAP,
        started.elapsed().as_secs_f64()
    );
    Ok(scales)
}

/// The scene an `overlap` output folder was computed on (its overlap.json's `scene`).
fn recorded_scene(gt: &Path) -> Result<PathBuf> {
    let summary = gt.join(scenes::ground_truth::SUMMARY_FILE);
    let scene = scenes::ground_truth::Origin::read(gt)?.and_then(|o| o.scene).filter(|p| p.is_dir());
    scene.with_context(|| {
        format!(
            "training ground truth {}: give its scene with --train-scene ({} names none that exists here)",
            gt.display(),
            summary.display()
        )
    })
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
        select: match args.select {
            SelectArg::Acc => Selection::Acc,
            SelectArg::Retrieval => Selection::Retrieval,
        },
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
        .inputs("--weights", &args.weights)
        .output("--out", &args.out)
        .check()?;
    let _out = atomic::OutputFolder::lock(&args.out)?;
    let cache = args.out.join("cache");
    let (train_set, crops) = training_set(args, &scene, config.net.input, &cache)?;
    config.crops = crops;
    let train_targets = &train_set.targets;
    let val = match &args.val_gt {
        Some(v) => {
            // Validation scores against NSO (also the frustum-trained baseline, as the paper
            // does), or against the measure on request the model learns.
            let scored_by = if args.target.always_computed() { model::Target::Nso } else { args.target };
            let targets = model::OverlapTargets::read(v)
                .and_then(|t| t.scored_by(scored_by))
                .with_context(|| format!("validation ground truth {}", v.display()))?;
            crate::data::check_ground_truth_scene(v, &scene)?;
            let images = crate::data::load_images(&scene, &targets.names, config.net.input, &cache)?;
            Some(EvalSet::new(images, targets, args.val_pairs, args.seed, &train_targets.names)?)
        }
        None => None,
    };
    eprintln!(
        "training a {} {} (D = {}, input {}×{}) on {} frames, {} labelled directed pairs, {} steps per epoch{}{}, on {device:?}",
        config.net.backbone,
        config.net.head.name(),
        config.net.dim,
        config.net.input[0],
        config.net.input[1],
        train_set.targets.len(),
        train_set.targets.known_pairs(),
        config.steps_per_epoch(&train_set),
        config.crops.map_or(String::new(), |c| format!(
            ", {:.0}% of the images cropped ({} grid rows or more)",
            100.0 * c.share,
            c.min_rows
        )),
        if config.scale_weight > 0.0 { format!(", scale term weight {}", config.scale_weight) } else { String::new() },
    );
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
        Progress::Point(c) => bar.suspend(|| {
            eprintln!(
                "step {:>6}  epoch {:>3}  lr {:.2e}  {:>6.0} s  train loss {:.4} acc {:.1}%{}{}",
                c.step,
                c.epoch,
                c.lr,
                c.elapsed_s,
                c.train_loss,
                100.0 * c.train_acc,
                match (c.val_l1, c.val_rmse, c.val_acc) {
                    (Some(l1), Some(rmse), Some(acc)) =>
                        format!("  val L1 {l1:.3} RMSE {rmse:.3} Acc<0.1 {:.1}%", 100.0 * acc),
                    _ => String::new(),
                },
                c.val_retrieval.map_or(String::new(), |r| format!(" top-1 {:.1}%", 100.0 * r))
            )
        }),
    };
    let outcome =
        train::train(&config, &train_set, val.as_ref(), &args.out, &start, device, &mut on_progress)?;
    bar.finish_and_clear();
    ui::training_curves(&args.out, &outcome.state.curves)?;
    let s = &outcome.state;
    eprintln!(
        "{} steps in {:.0} s; last checkpoint {}{}",
        s.step,
        s.elapsed_s,
        outcome.last.display(),
        match (&outcome.best, s.best_step, s.best_val) {
            (Some(b), Some(step), Some(score)) => format!(
                "; best {} (step {step}, val {} {:.1}%)",
                b.display(),
                match config.select {
                    Selection::Acc => "Acc<0.1",
                    Selection::Retrieval => "top-1 retrieval",
                },
                100.0 * score
            ),
            _ => String::new(),
        }
    );
    Ok(())
}
