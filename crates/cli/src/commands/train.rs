//! `boxoverlap train`: fit a box (or vector) embedding to ground-truth overlaps.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use model::crops::{CropAugment, CropSet};
use model::data::{Augment, ImageSet};
use model::net::{HeadKind, NetConfig};
use model::optim::AdamConfig;
use model::train::{self, EvalSet, Progress, ScaleTarget, Selection, Start, TrainConfig, TrainSet};
use model::{BackboneKind, BoxVolume, OverlapTargets, Target};

use crate::data::{open_scene_or_default, SceneOptions};
use crate::ui;

#[derive(Debug, Clone, clap::Args)]
#[command(after_long_help = "Every directed pair inside a batch is supervised: a batch of B images gives \
    B(B−1) labelled pairs, drawn as B/group anchors each with group−1 frames that overlap it, so batches \
    mix high and zero overlaps.\n\n\
    On Linux with glibc, train runs itself again with MALLOC_MMAP_THRESHOLD_, MALLOC_TRIM_THRESHOLD_ and \
    MALLOC_TOP_PAD_ set so that malloc keeps its memory between steps (11% more steps per hour on the CPU, \
    docs/benchmarks.md); set any of them yourself, or BOXOVERLAP_MALLOC=default, to keep your own.\n\n\
    Outputs in --out:\n  \
    last/          model.safetensors + config.json + optimizer.safetensors + state.json (for --resume)\n  \
    best/          the checkpoint with the best validation score (--select)\n  \
    step-NNNNNN/   with --keep-every N: the weights at that validation step\n  \
    curves.csv     step, epoch, lr, elapsed_s, train_loss, train_acc, val_l1, val_rmse, val_acc,\n                 val_retrieval (top-1 retrieval quality, see --select)\n  \
    curves.png / curves.svg  the same as pictures\n  \
    cache/         the decoded, resized images (reused by the next run)\n\n\
    Examples:\n  \
    boxoverlap overlap --split train --out runs/gt-train && boxoverlap overlap --split val --out runs/gt-val\n  \
    boxoverlap train --train-gt runs/gt-train --val-gt runs/gt-val --minutes 60 --out runs/box\n  \
    boxoverlap train --train-gt runs/gt-train --val-gt runs/gt-val --head vector --out runs/vector\n  \
    boxoverlap train … --out runs/box --resume       # after an interruption")]
pub struct Args {
    /// Scene the ground truth was computed on (its images are read) [default: ../shared/data/7scenes-redkitchen].
    pub scene: Option<PathBuf>,
    #[command(flatten)]
    pub scene_options: SceneOptions,
    /// Training ground truth: an `overlap` output folder (its pairs.csv) or a pairs.csv of
    /// SCENE. Repeat it to train on several scenes at once (e.g. redkitchen and `synth`
    /// rooms): batches mix their frames (in proportion to their counts), and pairs of two
    /// different scenes are learnt as overlap 0 (they share no surface).
    #[arg(long, required = true)]
    pub train_gt: Vec<PathBuf>,
    /// The scene of each --train-gt after the first, in order [default: the scene its
    /// overlap.json names]. The first one's (and --val-gt's) is SCENE.
    #[arg(long)]
    pub train_scene: Vec<PathBuf>,
    /// Validation ground truth, same forms; validation and model selection use it.
    #[arg(long)]
    pub val_gt: Option<PathBuf>,
    /// Random validation pairs (counted once, both directions).
    #[arg(long, default_value_t = 1000, value_parser = ui::count::<usize>("a number of pairs"))]
    pub val_pairs: usize,
    /// The validation score that picks best/: acc (Acc<0.1 on the validation pairs, the paper's
    /// metric) or retrieval (top-1 retrieval quality among all validation frames: the mean of
    /// NSO_sym(frame, the frame ranked first) / the highest NSO_sym it has; what retrieval for
    /// localization needs). Both are in curves.csv either way.
    #[arg(long, value_enum, default_value_t = SelectArg::Acc)]
    pub select: SelectArg,
    /// Output folder.
    #[arg(long, short)]
    pub out: PathBuf,
    /// Continue the run in --out from its last checkpoint (same arguments).
    #[arg(long)]
    pub resume: bool,
    #[command(flatten)]
    pub net: NetArgs,
    /// What the model learns: nso (the paper), frustum (the frustum-overlap vector baseline),
    /// or a measure the ground truth computed with `overlap --measure`.
    #[arg(long, default_value_t = Target::Nso, value_parser = ui::choice::<Target>())]
    pub target: Target,
    /// Images per batch (at least 2: the pairs within a batch are the supervision).
    #[arg(long, default_value_t = 32, value_parser = ui::whole::<usize>(BATCH))]
    pub batch: usize,
    /// Images per group of overlapping frames within a batch (at most --batch).
    #[arg(long, default_value_t = 4, value_parser = ui::whole::<usize>(BATCH.with_lo(1)))]
    pub group: usize,
    /// Smallest NSO_sym of a group partner.
    #[arg(long, default_value_t = 0.1, value_parser = ui::real_f32(bounds::OVERLAP))]
    pub partner_overlap: f32,
    /// Adam learning rate.
    #[arg(long, default_value_t = 1e-4, value_parser = ui::real(LEARNING_RATE))]
    pub lr: f64,
    /// Learning-rate factor per epoch (an epoch sees every training pair once).
    #[arg(long, default_value_t = 0.95, value_parser = ui::real(bounds::Real::above("a learning-rate factor", 0.0, 1.0)))]
    pub decay: f64,
    /// The last share of the run (of --minutes or --steps, whichever ends it first) in which
    /// the learning rate falls linearly to 0, so that the last checkpoint is a settled one
    /// rather than wherever the clock stopped. 0 keeps the per-epoch decay to the end.
    #[arg(long, value_name = "SHARE", default_value_t = 0.0, value_parser = crate::ui::share)]
    pub anneal: f64,
    /// Decoupled (AdamW) weight decay.
    #[arg(long, default_value_t = 0.0, value_parser = ui::real(bounds::Real::closed("a weight decay", 0.0, 1e3)))]
    pub weight_decay: f64,
    /// Probability of flipping an image horizontally (NSO does not change).
    #[arg(long, default_value_t = 0.5, value_parser = ui::share)]
    pub flip: f64,
    /// Brightness / contrast jitter: factors in [1 − j, 1 + j].
    #[arg(long, default_value_t = 0.2, value_parser = ui::real(bounds::Real::closed("a jitter", 0.0, 1.0)))]
    pub jitter: f64,
    /// Step limit (at least 1).
    #[arg(long, default_value_t = 1_000_000, value_parser = ui::count::<u64>("a number of steps"))]
    pub steps: u64,
    /// Time limit in minutes (summed over resumed runs; positive, at most a year).
    #[arg(long, value_parser = ui::real(MINUTES))]
    pub minutes: Option<f64>,
    /// Validate and checkpoint every N steps.
    #[arg(long, default_value_t = 100, value_parser = ui::count::<u64>("a number of steps"))]
    pub val_every: u64,
    /// Also keep the weights at every validation step that is a multiple of N, in
    /// OUT/step-NNNNNN/ (to compare checkpoints afterwards with eval and localize).
    #[arg(long, value_name = "N", value_parser = ui::count::<u64>("a number of steps"))]
    pub keep_every: Option<u64>,
    /// Initial weights: any compatible state dict (.safetensors; torch.save .pth/.pt/.pth.tar,
    /// also legacy pickles and checkpoints that nest it, such as the authors' released ones,
    /// converted through the project's Python); unmatched keys are reported.
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Also convert --weights files that only a full unpickling reads (checkpoints that
    /// pickle other objects than tensors): UNPICKLING RUNS ANY CODE THE FILE HOLDS, so only
    /// for files you trust. Without it such files are refused.
    #[arg(long, requires = "weights")]
    pub trust_pickle: bool,
    /// Seed of initialisation, batches and augmentation.
    #[arg(long, default_value_t = 0, value_parser = ui::seed)]
    pub seed: u64,
    /// Probability that a batch image is replaced by a crop of whole cells of its frame
    /// (resized to the input: a true zoom), trained with its exact overlaps from the ground
    /// truth's crops.safetensors (`overlap --crop-grid 16x20`) [default: 0.25 when every
    /// --train-gt has crop grids, else 0]. 0 turns crops off.
    #[arg(long, value_name = "SHARE", value_parser = crate::ui::share)]
    pub crops: Option<f64>,
    /// The smallest crop in grid rows (columns keep the aspect ratio) [default: half the
    /// grid's rows, a 2× zoom].
    #[arg(long, value_name = "ROWS", value_parser = ui::whole::<u16>(bounds::Whole::new("a number of grid rows", 1, 4096)))]
    pub crop_rows: Option<u16>,
    /// Weight of the relative-scale term: w · |ln NBO(a→b)/NBO(b→a) − ln NSO(a→b)/NSO(b→a)|,
    /// averaged over the pairs with NSO ≥ 0.1 both ways, added to the squared error. It trains
    /// the box volumes that `scale` and `eval --scale` read. 0 is the paper's loss alone; at
    /// 0.05 it cut the scale error by a fifth to a half, at a split-dependent cost in
    /// Acc<0.1 (docs/experiments/scale-term.md).
    #[arg(long, value_name = "W", default_value_t = 0.0, value_parser = ui::real(bounds::Real::closed("a weight", 0.0, 1e3)))]
    pub scale_weight: f64,
    /// What the scale term calibrates the volume ratio against: nso, the ratio of the overlaps
    /// (ln NSO(a→b)/NSO(b→a)), or geometric, the relative scale from depth and poses that
    /// `eval --scale` scores (−2 ln s(a→b); computed for every training pair with NSO ≥ 0.1
    /// both ways before the first step; crops take their parent's scale times their zoom).
    #[arg(long, value_enum, default_value_t = ScaleTargetArg::Nso)]
    pub scale_target: ScaleTargetArg,
    /// libtorch threads [default: all cores].
    #[arg(long, allow_negative_numbers = true, value_parser = ui::whole::<i32>(bounds::THREADS))]
    pub threads: Option<i32>,
}

/// Images per batch: at least 2 (the pairs within a batch are the supervision); above 4,096
/// a batch's pair matrix alone needs gigabytes.
const BATCH: bounds::Whole = bounds::Whole::new("a number of images", 2, 4096);
const LEARNING_RATE: bounds::Real = bounds::Real::above("a learning rate", 0.0, 10.0);
/// A year: beyond it the clock's arithmetic, not the user, would end the run.
const MINUTES: bounds::Real = bounds::Real::above("a number of minutes", 0.0, 525_600.0);

/// The network's shape, shared by `train` and the benchmarks.
#[derive(Debug, Clone, clap::Args)]
pub struct NetArgs {
    /// Backbone: resnet18, resnet34, resnet50 (the paper's), small (tests, demo).
    #[arg(long, default_value = "resnet18")]
    pub backbone: BackboneKind,
    /// box (NBO ≈ NSO, asymmetric) or vector (distance ≈ 1 − NSO_sym, the baseline).
    #[arg(long, value_enum, default_value_t = HeadArg::Box)]
    pub head: HeadArg,
    /// Box volumes: smooth (the released models) or gumbel (Dasgupta et al. 2020).
    #[arg(long, value_enum, default_value_t = BoxKindArg::Smooth)]
    pub box_kind: BoxKindArg,
    /// Smoothing ρ of smooth boxes (side = softplus(ρ·v)/ρ).
    #[arg(long, default_value_t = 5.0, value_parser = ui::real(TEMPERATURE.named("a smoothing ρ")))]
    pub rho: f64,
    /// Gumbel β (corner temperature) and τ (volume temperature).
    #[arg(long, default_value_t = 0.1, value_parser = ui::real(TEMPERATURE))]
    pub gumbel_beta: f64,
    #[arg(long, default_value_t = 1.0, value_parser = ui::real(TEMPERATURE))]
    pub gumbel_tau: f64,
    /// Embedding dimension D.
    #[arg(long, default_value_t = 32, value_parser = ui::whole::<i64>(bounds::DIMENSION))]
    pub dim: i64,
    /// Network input HxW; images are resized to it. 128x160 trains at ~47 img/s on 2 cores
    /// (the paper used 256x456).
    #[arg(long, default_value = "128x160", value_parser = ui::input_size)]
    pub input: [i64; 2],
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum HeadArg {
    Box,
    Vector,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BoxKindArg {
    Smooth,
    Gumbel,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SelectArg {
    Acc,
    Retrieval,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ScaleTargetArg {
    Nso,
    Geometric,
}

/// Box smoothing and Gumbel temperatures.
const TEMPERATURE: bounds::Real = bounds::Real::above("a temperature", 0.0, 1e3);

impl NetArgs {
    pub fn config(&self) -> NetConfig {
        let head = match self.head {
            HeadArg::Vector => HeadKind::Vector,
            HeadArg::Box => HeadKind::Box {
                volume: match self.box_kind {
                    BoxKindArg::Smooth => BoxVolume::Smooth { rho: self.rho },
                    BoxKindArg::Gumbel => BoxVolume::Gumbel { beta: self.gumbel_beta, tau: self.gumbel_tau },
                },
            },
        };
        NetConfig::new(self.backbone, head, self.dim, self.input)
    }
}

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
        if args.scale_target == ScaleTargetArg::Geometric {
            let part = training_log_scales(set_scene, &targets)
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
                share: share.unwrap_or(0.25),
                min_rows: args.crop_rows.unwrap_or(rows / 2).max(1),
            };
            let pixels = tch::Tensor::cat(&big_images.iter().map(|i| &i.pixels).collect::<Vec<_>>(), 0);
            let names = big_images.into_iter().flat_map(|i| i.names).collect();
            Some((augment, CropSet { parts: grids, images: ImageSet { names, pixels } }))
        }
    };
    let (augment, crops) = crops.map_or((None, None), |(a, c)| (Some(a), Some(c)));
    // Frames of different sets share no surface, so no scale: the blocks off the diagonal stay NaN.
    let log_scales = (!log_scales.is_empty()).then(|| {
        let mut dense = vec![f32::NAN; first * first];
        for (offset, part) in &log_scales {
            for &(x, y, log_s) in part {
                dense[(offset + x) * first + offset + y] = log_s;
            }
        }
        dense
    });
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

/// `(x, y, ln s(x→y))`: the geometric relative scale of every directed pair of `targets`' frames
/// that the scale term supervises (NSO ≥ [`train::SCALE_MIN_OVERLAP`] both ways), and
/// ln s(x→x) = 0, from `scene`'s depth. Pairs that share no point are left out.
fn training_log_scales(scene: &scenes::Scene, targets: &OverlapTargets) -> Result<Vec<(usize, usize, f32)>> {
    let n = targets.len();
    let nso = targets.matrix(Target::Nso);
    let supervised = |x: usize, y: usize| {
        let min = train::SCALE_MIN_OVERLAP;
        x != y && nso[x * n + y] >= min && nso[y * n + x] >= min
    };
    let pairs: Vec<(usize, usize)> =
        (0..n).flat_map(|x| (0..n).map(move |y| (x, y))).filter(|&(x, y)| supervised(x, y)).collect();
    let bar = ui::progress(scenes::ground_truth::frames_of(&pairs).len() as u64, "scales");
    let started = std::time::Instant::now();
    let scales = scenes::ground_truth::scene_pair_scales(scene, &targets.names, &pairs, &|| bar.inc(1))?;
    bar.finish_and_clear();
    eprintln!(
        "geometric scales of {} of {} directed pairs (NSO ≥ {} both ways) in {:.0} s",
        scales.iter().flatten().count(),
        pairs.len(),
        train::SCALE_MIN_OVERLAP,
        started.elapsed().as_secs_f64()
    );
    let diagonal = (0..n).map(|x| (x, x, 0.0));
    Ok(pairs
        .iter()
        .zip(scales)
        .filter_map(|(&(x, y), s)| Some((x, y, s?.ln() as f32)))
        .chain(diagonal)
        .collect())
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
        anneal: args.anneal,
        adam: AdamConfig { weight_decay: args.weight_decay, ..AdamConfig::default() },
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
        scale_weight: args.scale_weight,
        scale_target: match args.scale_target {
            ScaleTargetArg::Nso => ScaleTarget::Nso,
            ScaleTargetArg::Geometric => ScaleTarget::Geometric,
        },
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
