//! `boxoverlap train`'s options and the network settings they make.

use std::path::PathBuf;

use model::net::{HeadKind, NetConfig};
use model::train::{Recipe, ScaleTarget, Selection};
use model::{BackboneKind, BoxVolume, Target};

use crate::data::SceneOptions;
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
    boxoverlap train --train-gt runs/gt-train --val-gt runs/gt-val --out runs/box    # the recipe, 3,000 steps\n  \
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
    /// overlap.json names]. The first one's is SCENE.
    #[arg(long)]
    pub train_scene: Vec<PathBuf>,
    /// Validation ground truth, same forms; validation and model selection use it. Repeat it
    /// when training on several scenes, so that best/ is chosen on all of them: the pairs of
    /// every set (--val-pairs each) pool into one L1 / RMSE / Acc<0.1, their frames into one
    /// retrieval score.
    #[arg(long)]
    pub val_gt: Vec<PathBuf>,
    /// The scene of each --val-gt after the first, in order [default: the scene its
    /// overlap.json names]. The first one's is SCENE.
    #[arg(long)]
    pub val_scene: Vec<PathBuf>,
    /// Random validation pairs of each --val-gt (counted once, both directions).
    #[arg(long, default_value_t = 1000, value_parser = ui::count::<usize>("a number of pairs"))]
    pub val_pairs: usize,
    /// The validation score that picks best/: acc (Acc<0.1 on the validation pairs, the paper's
    /// metric) or retrieval (top-1 retrieval quality among all validation frames: the mean of
    /// NSO_sym(frame, the frame ranked first) / the highest NSO_sym it has; what retrieval for
    /// localization needs). Both are in curves.csv either way.
    #[arg(long, default_value_t = Selection::Acc, value_parser = ui::choice::<Selection>())]
    pub select: Selection,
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
    #[arg(long, default_value_t = Target::Nso, value_parser = ui::overlap_measure())]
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
    /// Learning-rate factor per --decay-every steps.
    #[arg(long, default_value_t = Recipe::BOX.decay, value_parser = ui::real(bounds::Real::above("a learning-rate factor", 0.0, 1.0)))]
    pub decay: f64,
    /// Steps between two learning-rate decays: the same schedule on every scene (360 is about
    /// one pass over redkitchen's training pairs, where the recipe was measured).
    #[arg(long, value_name = "STEPS", default_value_t = Recipe::BOX.decay_every, value_parser = ui::count::<u64>("a number of steps"))]
    pub decay_every: u64,
    /// Decay once per epoch instead (a pass over every training pair: its steps depend on the
    /// scene's size), as runs did before --decay-every.
    #[arg(long, conflicts_with = "decay_every")]
    pub decay_per_epoch: bool,
    /// The last share of the run (of --minutes or --steps, whichever ends it first) in which
    /// the learning rate falls linearly to 0, so that the last checkpoint is a settled one
    /// rather than wherever the clock stopped. 0 keeps the decay to the end [default: 0.25
    /// for box, 0 for vector].
    #[arg(long, value_name = "SHARE", value_parser = crate::ui::real(bounds::SHARE))]
    pub anneal: Option<f64>,
    /// Decoupled (AdamW) weight decay [default: 0.5 for box, 0 for vector].
    #[arg(long, value_parser = ui::real(bounds::Real::closed("a weight decay", 0.0, 1e3)))]
    pub weight_decay: Option<f64>,
    /// Probability of flipping an image horizontally (NSO does not change).
    #[arg(long, default_value_t = 0.5, value_parser = ui::real(bounds::SHARE))]
    pub flip: f64,
    /// Brightness / contrast jitter: factors in [1 − j, 1 + j].
    #[arg(long, default_value_t = 0.2, value_parser = ui::real(bounds::Real::closed("a jitter", 0.0, 1.0)))]
    pub jitter: f64,
    /// Step limit (at least 1): the recipe's numbers are those of its 3,000 steps (about an
    /// hour on 2 CPU cores), whatever the machine's speed.
    #[arg(long, default_value_t = Recipe::BOX.steps, value_parser = ui::count::<u64>("a number of steps"))]
    pub steps: u64,
    /// Time limit in minutes as well (summed over resumed runs; positive, at most a year);
    /// the run ends at whichever limit comes first.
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
    #[arg(long, default_value_t = 0, value_parser = ui::whole::<u64>(bounds::SEED))]
    pub seed: u64,
    /// Probability that a batch image is replaced by a crop of whole cells of its frame
    /// (resized to the input: a true zoom), trained with its exact overlaps from the ground
    /// truth's crops.safetensors (`overlap --split train` writes them) [default where every
    /// --train-gt has crop grids: 0.42 for box, 0.25 for vector; else 0]. 0 turns crops off.
    #[arg(long, value_name = "SHARE", value_parser = crate::ui::real(bounds::SHARE))]
    pub crops: Option<f64>,
    /// The smallest crop in grid rows (columns keep the aspect ratio) [default: half the
    /// grid's rows, a 2× zoom].
    #[arg(long, value_name = "ROWS", value_parser = ui::whole::<u16>(bounds::Whole::new("a number of grid rows", 1, 4096)))]
    pub crop_rows: Option<u16>,
    /// Weight of the relative-scale term: w · |ln NBO(a→b)/NBO(b→a) − ln NSO(a→b)/NSO(b→a)|,
    /// averaged over the pairs with NSO ≥ 0.1 both ways, added to the squared error. It trains
    /// the box volumes that `scale` and `eval --scale` read. 0 is the paper's loss alone; at
    /// 0.05 it cut the scale error by a fifth to a half, at a split-dependent cost in
    /// Acc<0.1 (docs/experiments/scale-term.md) [default: 0.05 for box; a vector has no volumes].
    #[arg(long, value_name = "W", value_parser = ui::real(bounds::Real::closed("a weight", 0.0, 1e3)))]
    pub scale_weight: Option<f64>,
    /// What the scale term calibrates the volume ratio against: nso, the ratio of the overlaps
    /// (ln NSO(a→b)/NSO(b→a)), or geometric, the relative scale from depth and poses that
    /// `eval --scale` scores (−2 ln s(a→b), for every training pair with NSO ≥ 0.1 both ways:
    /// read from the ground truth's scales.csv, which `overlap --split train` writes, or
    /// computed before the first step; crops take their parent's scale times their zoom)
    /// [default: geometric where the scale term is on].
    #[arg(long, value_parser = ui::choice::<ScaleTarget>())]
    pub scale_target: Option<ScaleTarget>,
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
    #[arg(long, default_value = "128x160", value_parser = bounds::text::input_size)]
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

impl Args {
    /// The settings --net's head defaults to ([`Recipe::of`]).
    pub fn recipe(&self) -> Recipe {
        Recipe::of(self.net.config().head)
    }

    pub fn scale_weight(&self) -> f64 {
        self.scale_weight.unwrap_or(self.recipe().scale_weight)
    }

    /// The given target, else the recipe's where the scale term is on (and NSO, which then
    /// nothing reads, where it is off).
    pub fn scale_target(&self) -> ScaleTarget {
        match self.scale_target {
            Some(target) => target,
            None if self.scale_weight() > 0.0 => self.recipe().scale_target,
            None => ScaleTarget::Nso,
        }
    }

    pub fn anneal(&self) -> f64 {
        self.anneal.unwrap_or(self.recipe().anneal)
    }

    pub fn weight_decay(&self) -> f64 {
        self.weight_decay.unwrap_or(self.recipe().weight_decay)
    }

    /// `None`: decay per epoch.
    pub fn decay_every(&self) -> Option<u64> {
        (!self.decay_per_epoch).then_some(self.decay_every)
    }
}
