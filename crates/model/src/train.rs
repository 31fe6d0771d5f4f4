//! Training: every directed pair inside a batch is supervised, batches are built from
//! groups of overlapping frames, Adam with exponential decay, validation, best and
//! last checkpoints, and a resume that continues bit for bit.
use std::path::{Path, PathBuf};
use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tch::{Device, Kind, Tensor};

use crate::checkpoint::{self, OPTIMIZER_FILE, STATE_FILE};
use crate::crops::{CropAugment, CropSet};
use crate::data::{Augment, ImageSet};
use crate::error::{ModelError, Result};
use crate::infer::{embed_images, pair_predictions, retrieval_quality};
use crate::metrics::{Metrics, Top1};
use crate::net::{Embedding, HeadKind, NetConfig, OverlapNet};
use crate::optim::{Adam, AdamConfig};
use crate::targets::{OverlapTargets, Target};

/// Everything that defines a training run (stored in every checkpoint it writes).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    pub net: NetConfig,
    pub target: Target,
    /// Images per batch; all B(B−1) directed pairs among them are supervised.
    pub batch: usize,
    /// Images per group: a batch is B / group random anchors, each with group − 1 partners
    /// that overlap it (NSO_sym ≥ `partner_overlap`), so batches mix high and zero overlaps.
    pub group: usize,
    pub partner_overlap: f32,
    pub lr: f64,
    /// Learning-rate factor per `decay_every` steps (per epoch where that is absent).
    pub decay: f64,
    /// Steps between two learning-rate decays. Absent (runs from before it existed): an
    /// epoch, as many steps as it takes to see every known directed training pair once
    /// (pairs / (B(B−1))) — which makes one schedule mean different things on scenes of
    /// different sizes (60 steps on TUM fr1 xyz's 244 training frames, 363 on redkitchen's 600).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub decay_every: Option<u64>,
    pub adam: AdamConfig,
    pub augment: Augment,
    /// Step limit.
    pub steps: u64,
    /// Wall-clock limit in minutes (training time, summed over resumed runs).
    pub minutes: Option<f64>,
    /// Validate and write `last/` every this many steps.
    pub val_every: u64,
    pub seed: u64,
    /// The validation score that picks `best/` (absent in runs from before it existed: Acc<0.1).
    #[serde(default)]
    pub select: Selection,
    /// Crops of whole grid cells with their exact overlaps (absent: none, as in runs from
    /// before it existed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub crops: Option<CropAugment>,
    /// Also keep the weights of every validation step that is a multiple of this, in
    /// `step-NNNNNN/` (for choosing or comparing checkpoints afterwards). Like the limits,
    /// it may change between resumed runs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub keep_every: Option<u64>,
    /// Weight of the relative-scale term of the box loss ([`batch_loss`]); 0 (and absent in
    /// runs from before it existed) is the paper's loss alone.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub scale_weight: f64,
    /// What the scale term calibrates the box volumes against (absent in runs from before it
    /// existed: the NSO ratio).
    #[serde(default, skip_serializing_if = "ScaleTarget::is_nso")]
    pub scale_target: ScaleTarget,
    /// The last share of the run in which the learning rate falls linearly to 0
    /// ([`TrainConfig::learning_rate`]); 0 (and absent in runs from before it existed) keeps
    /// the per-epoch decay to the end.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub anneal: f64,
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

/// The settings of a run beyond the network's shape that `train` defaults to, per head: for
/// the box head the recipe that measured best (docs/experiments/crops-42-seeds.md,
/// docs/experiments/recipe-default.md), for the vector baseline the settings its Table-1 row
/// was trained with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Recipe {
    /// Step limit: a recipe's numbers are those of its steps, not of a machine's minutes.
    pub steps: u64,
    pub decay: f64,
    pub decay_every: u64,
    /// [`CropAugment::share`] where the ground truth has crop grids.
    pub crop_share: f64,
    pub scale_weight: f64,
    pub scale_target: ScaleTarget,
    pub anneal: f64,
    pub weight_decay: f64,
}

impl TrainConfig {
    /// `recipe` for `net`, the rest at `train`'s defaults (batch 32 in groups of 4, partners
    /// of overlap ≥ 0.1, learning rate 1e-4, [`Augment::default`], validation every 100
    /// steps, selection by accuracy). Crops are the caller's: they need the ground truth's
    /// crop grids.
    #[must_use]
    pub fn of_recipe(net: NetConfig, recipe: Recipe, seed: u64) -> Self {
        TrainConfig {
            net,
            target: Target::Nso,
            batch: 32,
            group: 4,
            partner_overlap: 0.1,
            lr: 1e-4,
            decay: recipe.decay,
            decay_every: Some(recipe.decay_every),
            adam: AdamConfig { weight_decay: recipe.weight_decay, ..AdamConfig::default() },
            augment: Augment::default(),
            steps: recipe.steps,
            minutes: None,
            val_every: 100,
            seed,
            select: Selection::Acc,
            crops: None,
            keep_every: None,
            scale_weight: recipe.scale_weight,
            scale_target: recipe.scale_target,
            anneal: recipe.anneal,
        }
    }
}

impl Recipe {
    /// `--crops 0.42 --scale-weight 0.05 --scale-target geometric --anneal 0.25 --weight-decay
    /// 0.5`, 3,000 steps, ×0.95 every 360 steps (about one pass over redkitchen's 600 training
    /// frames' pairs, the epoch the recipe was measured with).
    pub const BOX: Recipe = Recipe {
        steps: 3000,
        decay: 0.95,
        decay_every: 360,
        crop_share: 0.42,
        scale_weight: 0.05,
        scale_target: ScaleTarget::Geometric,
        anneal: 0.25,
        weight_decay: 0.5,
    };
    /// The symmetric baseline: no scale term (it has no volumes), plain Adam, no anneal.
    pub const VECTOR: Recipe = Recipe {
        crop_share: 0.25,
        scale_weight: 0.0,
        scale_target: ScaleTarget::Nso,
        anneal: 0.0,
        weight_decay: 0.0,
        ..Recipe::BOX
    };

    #[must_use]
    pub fn of(head: HeadKind) -> Recipe {
        match head {
            HeadKind::Box { .. } => Recipe::BOX,
            HeadKind::Vector => Recipe::VECTOR,
        }
    }
}

/// The log volume ratio that the relative-scale term of [`batch_loss`] trains towards.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ScaleTarget {
    /// ln NSO(a→b)/NSO(b→a): the ratio that the overlaps themselves imply. The scale it gives
    /// is itself 0.045 (median |log2|) from the geometric scale on the redkitchen test pairs.
    #[default]
    Nso,
    /// −2 ln s(a→b), the geometric relative scale from depth and poses
    /// ([`TrainSet::log_scales`]): what `eval --scale` scores the volumes against.
    Geometric,
}

impl bounds::Choice for ScaleTarget {
    const WHAT: &'static str = "scale target";
    const CHOICES: &'static [(&'static str, &'static str, Self)] = &[
        ("nso", "The ratio of the overlaps, ln NSO(a→b)/NSO(b→a)", Self::Nso),
        ("geometric", "The relative scale from depth and poses that `eval --scale` scores", Self::Geometric),
    ];
}

bounds::choice_text!(ScaleTarget);

impl ScaleTarget {
    fn is_nso(&self) -> bool {
        *self == Self::Nso
    }
}

/// The smallest NSO, both ways, of a pair that the relative-scale term supervises: the pairs
/// `eval --scale` scores and the ground truth's scales.csv lists.
pub use scenes::ground_truth::SCALE_MIN_OVERLAP;

/// `(x, y, ln s(x→y))` for the directed pairs whose geometric relative scale is known.
pub type LogScales = Vec<(usize, usize, f32)>;

/// The directed pairs of `targets`' frames that the scale term supervises: NSO ≥
/// [`SCALE_MIN_OVERLAP`] both ways.
#[must_use]
pub fn scale_supervised_pairs(targets: &OverlapTargets) -> Vec<(usize, usize)> {
    let n = targets.len();
    let nso = targets.matrix(Target::Nso);
    let supervised = |x: usize, y: usize| {
        x != y && nso[x * n + y] >= SCALE_MIN_OVERLAP && nso[y * n + x] >= SCALE_MIN_OVERLAP
    };
    (0..n).flat_map(|x| (0..n).map(move |y| (x, y))).filter(|&(x, y)| supervised(x, y)).collect()
}

/// `(x, y, ln s(x→y))`: the geometric relative scale of each of `pairs` (of `targets`' frames,
/// [`scale_supervised_pairs`]) and ln s(x→x) = 0, from `scene`'s depth; pairs that share no
/// point are left out. `done` hears each frame whose surface is read.
pub fn geometric_log_scales(
    scene: &scenes::Scene,
    targets: &OverlapTargets,
    pairs: &[(usize, usize)],
    done: &(dyn Fn() + Sync),
) -> Result<LogScales> {
    let scales = scenes::ground_truth::scene_pair_scales(scene, &targets.names, pairs, done)?;
    let diagonal = (0..targets.len()).map(|x| (x, x, 0.0));
    Ok(pairs
        .iter()
        .zip(scales)
        .filter_map(|(&(x, y), s)| Some((x, y, s?.ln() as f32)))
        .chain(diagonal)
        .collect())
}

/// [`geometric_log_scales`] as a ground truth's scales.csv stored them
/// (`scenes::ground_truth::PairScales`, computed with the same function when `overlap` ran):
/// the same pairs, the same values; a supervised pair the file does not list is an error
/// ([`scenes::ground_truth::DirectedScales::scale`]).
pub fn stored_log_scales(
    targets: &OverlapTargets,
    pairs: &[(usize, usize)],
    stored: &scenes::ground_truth::DirectedScales<'_>,
) -> Result<LogScales> {
    let mut scales = Vec::with_capacity(pairs.len() + targets.len());
    for &(x, y) in pairs {
        if let Some(s) = stored.scale(&targets.names[x], &targets.names[y])? {
            scales.push((x, y, s.ln() as f32));
        }
    }
    scales.extend((0..targets.len()).map(|x| (x, x, 0.0)));
    Ok(scales)
}

/// The dense `n × n` matrix of [`TrainSet::log_scales`] from the [`geometric_log_scales`] of
/// each training set, placed at its first frame's offset; NaN elsewhere (frames of different
/// sets share no surface, so no scale).
#[must_use]
pub fn dense_log_scales(parts: &[(usize, LogScales)], n: usize) -> Vec<f32> {
    let mut dense = vec![f32::NAN; n * n];
    for (offset, part) in parts {
        for &(x, y, log_s) in part {
            dense[(offset + x) * n + offset + y] = log_s;
        }
    }
    dense
}

/// Which validation score decides the `best/` checkpoint.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Selection {
    /// Acc<0.1 on the sampled validation pairs (the paper's Table-1 metric).
    #[default]
    Acc,
    /// Top-1 retrieval quality of the validation queries ([`EvalSet::queries`],
    /// [`crate::metrics::top1_retrieval`]): what retrieval for localization needs.
    Retrieval,
}

impl bounds::Choice for Selection {
    const WHAT: &'static str = "checkpoint selection";
    const CHOICES: &'static [(&'static str, &'static str, Self)] = &[
        ("acc", "Acc<0.1 on the validation pairs (the paper's metric)", Self::Acc),
        ("retrieval", "Top-1 retrieval quality among all validation frames", Self::Retrieval),
    ];
}

bounds::choice_text!(Selection);

/// Which pairs of which set a model is validated on.
#[derive(Debug)]
pub struct EvalSet {
    pub images: ImageSet,
    pub pairs: Vec<(usize, usize, [f32; 2])>,
    /// All targets among the images (same order), for the retrieval score.
    pub targets: OverlapTargets,
    /// The frames whose retrieval is scored: those not trained on. With ground truth
    /// between the validation and the training split (`overlap --split val --against
    /// train`) they retrieve among the training frames, as localization queries do.
    pub queries: Vec<usize>,
}

impl EvalSet {
    /// Validation on `pairs` random pairs of `targets` (drawn with `seed`, see
    /// [`OverlapTargets::sample_pairs`]) and on the retrieval of its frames that `trained`
    /// does not name.
    pub fn new(
        images: ImageSet,
        targets: OverlapTargets,
        pairs: usize,
        seed: u64,
        trained: &[String],
    ) -> Result<Self> {
        if images.names != targets.names {
            return Err(ModelError::Data("the validation images and targets name different frames".into()));
        }
        let queries = targets.positions_not_in(trained);
        Ok(EvalSet { pairs: targets.sample_pairs(pairs, seed), images, targets, queries })
    }
}

/// Training images with their targets, in the same order, and what crops are cut from.
#[derive(Debug)]
pub struct TrainSet {
    pub images: ImageSet,
    pub targets: OverlapTargets,
    /// Needed when the config crops ([`TrainConfig::crops`]).
    pub crops: Option<CropSet>,
    /// ln s(x→y), the geometric relative scale of every training pair the scale term
    /// supervises (`scenes::ground_truth::scene_pair_scales`), dense row-major `[N × N]`,
    /// NaN where unknown. Needed for [`ScaleTarget::Geometric`].
    pub log_scales: Option<Vec<f32>>,
}

/// One row of `curves.csv`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    pub step: u64,
    pub epoch: u64,
    pub lr: f64,
    pub elapsed_s: f64,
    pub train_loss: f64,
    /// Acc<0.1 over the supervised directed pairs of the batches since the last point.
    pub train_acc: f64,
    pub val_l1: Option<f64>,
    pub val_rmse: Option<f64>,
    pub val_acc: Option<f64>,
    /// Top-1 retrieval quality of the validation queries (`EvalSet::queries`).
    #[serde(default)]
    pub val_retrieval: Option<f64>,
}

/// `state.json` beside the optimizer state in `last/`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainState {
    pub step: u64,
    pub elapsed_s: f64,
    /// The best validation score of `config.select` so far.
    #[serde(alias = "best_val_acc")]
    pub best_val: Option<f64>,
    pub best_step: Option<u64>,
    pub curves: Vec<CurvePoint>,
    pub config: TrainConfig,
    pub data_hash: String,
}

/// How a run starts.
#[derive(Debug, Clone, PartialEq)]
pub enum Start {
    /// A new network, initialised by libtorch, or from a state dict (see
    /// [`checkpoint::load_weights`]; what did not match is reported).
    Fresh { weights: Option<PathBuf> },
    /// Continue from `out/last` (written with the same config and data).
    Resume,
}

/// Reports while training runs.
#[derive(Debug)]
pub enum Progress<'a> {
    Weights(&'a checkpoint::WeightReport),
    Step { step: u64, total: u64, loss: f64, acc: f64 },
    Point(&'a CurvePoint),
}

/// How a run ended.
#[derive(Debug)]
pub struct TrainOutcome {
    pub state: TrainState,
    pub last: PathBuf,
    pub best: Option<PathBuf>,
}

impl TrainConfig {
    fn check(&self, train: &TrainSet) -> Result<()> {
        self.net.check()?;
        if self.batch < 2 || self.group == 0 || self.group > self.batch {
            return Err(ModelError::Config(format!(
                "batch {} / group {}: need a batch of at least 2 and 1 ≤ group ≤ batch",
                self.batch, self.group
            )));
        }
        if !(self.lr > 0.0
            && self.decay > 0.0
            && self.decay <= 1.0
            && self.val_every > 0
            && self.decay_every != Some(0))
        {
            return Err(ModelError::Config(
                "need lr > 0, 0 < decay ≤ 1, decay-every > 0, val-every > 0".into(),
            ));
        }
        if !(0.0..=1.0).contains(&self.anneal) {
            return Err(ModelError::Config(format!(
                "anneal {}: need a share of the run in [0, 1]",
                self.anneal
            )));
        }
        if !(self.scale_weight >= 0.0 && self.scale_weight.is_finite()) {
            return Err(ModelError::Config(format!(
                "scale weight {}: need a finite weight ≥ 0",
                self.scale_weight
            )));
        }
        if self.scale_weight > 0.0 && self.net.head == HeadKind::Vector {
            return Err(ModelError::Config(
                "the scale term reads the ratio of box volumes: a vector head has none".into(),
            ));
        }
        if self.scale_target == ScaleTarget::Geometric {
            let n = train.targets.len();
            if self.scale_weight == 0.0 {
                return Err(ModelError::Config(
                    "a geometric scale target needs the scale term (a scale weight > 0)".into(),
                ));
            }
            if train.log_scales.as_ref().is_none_or(|s| s.len() != n * n) {
                return Err(ModelError::Data(format!(
                    "a geometric scale target needs the log scales of the {n} × {n} training pairs"
                )));
            }
        }
        if train.images.names != train.targets.names {
            return Err(ModelError::Data("the training images and targets name different frames".into()));
        }
        if train.targets.known_pairs() == 0 {
            return Err(ModelError::Data("the training split has no labelled pairs".into()));
        }
        train.targets.require(self.target)?;
        if let Some(crops) = &self.crops {
            let Some(set) = &train.crops else {
                return Err(ModelError::Config(
                    "cropping needs the ground truth's crop grids (`overlap --crop-grid`)".into(),
                ));
            };
            if self.target != Target::Nso {
                return Err(ModelError::Config("crop grids hold NSO: crop only when learning NSO".into()));
            }
            if !(0.0..=1.0).contains(&crops.share) || crops.min_rows == 0 {
                return Err(ModelError::Config(format!(
                    "crop share {} / smallest crop {} rows: need a share in [0, 1] and at least one row",
                    crops.share, crops.min_rows
                )));
            }
            set.check(&train.targets.names, train.targets.matrix(Target::Nso))?;
        }
        Ok(())
    }

    /// The learning rate of step `step` (0-based) after `elapsed_s` seconds of training:
    /// lr · decay^⌊step / period⌋ (the period: `decay_every`, else `steps_per_epoch`), times
    /// (1 − p) / anneal once the run's progress p (the larger of
    /// step / steps and elapsed / minutes) is in its last `anneal` share. A run that ends on
    /// its minutes therefore ends at a learning rate near 0, whatever step that is; its
    /// schedule then depends on the wall clock, so such a run resumes without repeating bit
    /// for bit.
    #[must_use]
    pub fn learning_rate(&self, steps_per_epoch: u64, step: u64, elapsed_s: f64) -> f64 {
        let period = self.decay_every.unwrap_or(steps_per_epoch).max(1);
        let decayed = self.lr * self.decay.powi((step / period) as i32);
        if self.anneal == 0.0 {
            return decayed;
        }
        let by_steps = step as f64 / self.steps.max(1) as f64;
        let by_time = self.minutes.map_or(0.0, |m| elapsed_s / (60.0 * m));
        let progress = by_steps.max(by_time).min(1.0);
        decayed * ((1.0 - progress) / self.anneal).min(1.0)
    }

    /// Steps per epoch for `train`.
    #[must_use]
    pub fn steps_per_epoch(&self, train: &TrainSet) -> u64 {
        let per_step = (self.batch * (self.batch - 1)) as u64;
        (train.targets.known_pairs() as u64).div_ceil(per_step).max(1)
    }
}

/// Anchors and their overlapping partners, for batch sampling.
struct Sampler {
    partners: Vec<Vec<usize>>,
    n: usize,
}

impl Sampler {
    fn new(targets: &OverlapTargets, target: Target, min: f32) -> Self {
        let n = targets.len();
        let partners = (0..n)
            .map(|i| {
                (0..n)
                    .filter(|&j| {
                        let (a, b) = (targets.value(target, i, j), targets.value(target, j, i));
                        j != i && a.is_finite() && b.is_finite() && 0.5 * (a + b) >= min
                    })
                    .collect()
            })
            .collect();
        Sampler { partners, n }
    }

    /// The batch of step `step`: a function of (seed, step) only, so a resumed run draws
    /// the same batches.
    fn batch(&self, config: &TrainConfig, step: u64) -> (Vec<i64>, ChaCha8Rng) {
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed ^ step.wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let mut idx = Vec::with_capacity(config.batch);
        while idx.len() < config.batch {
            let anchor = rng.random_range(0..self.n);
            idx.push(anchor as i64);
            for _ in 1..config.group {
                if idx.len() == config.batch {
                    break;
                }
                let p = &self.partners[anchor];
                let j =
                    if p.is_empty() { rng.random_range(0..self.n) } else { p[rng.random_range(0..p.len())] };
                idx.push(j as i64);
            }
        }
        (idx, rng)
    }
}

/// The loss on one batch of embeddings against its directed targets `truth` `[B, B]`
/// (NaN = unknown; the diagonal is ignored), and the share of supervised pairs predicted
/// within 0.1.
///
/// Boxes: the mean of (NBO(a→b) − NSO(a→b))² over the supervised pairs, plus, with
/// `scale_weight` w > 0, w times the mean over the pairs with NSO ≥ [`SCALE_MIN_OVERLAP`] both
/// ways of |ln NBO(a→b)/NBO(b→a) − ln NSO(a→b)/NSO(b→a)|. The box ratio is vol(b)/vol(a) (the
/// intersection cancels), so this term calibrates the log volumes, which are all that the
/// relative scale sqrt(NBO(b→a)/NBO(a→b)) reads; the squared error alone weighs a 0.05 miss
/// of a 0.2 overlap like one of a 0.9 overlap, though the first moves the scale five times
/// as much. Absolute, not squared: the scale is judged by its median error, and a squared
/// log ratio lets the few pairs with a sliver of overlap one way (ln 0.9/0.1 = 2.2) dominate
/// (measured: weight 0.5 squared held validation Acc<0.1 at 52% after 1,800 steps).
///
/// With `log_scales` (`[B, B]`, ln s(a→b) of the geometric scale, NaN = unknown) the term's
/// target is −2 ln s(a→b) instead of the NSO ratio, over the same pairs where it is known:
/// the ratio sqrt(vol(a)/vol(b)) is the scale `eval --scale` compares with s(a→b).
///
/// Vectors: the paper's |NSO_sym − 1 + ‖f(a) − f(b)‖|² over pairs known both ways.
pub fn batch_loss(
    embedding: &Embedding,
    head: &HeadKind,
    truth: &Tensor,
    scale_weight: f64,
    log_scales: Option<&Tensor>,
) -> (Tensor, Tensor) {
    let b = truth.size()[0];
    let off_diagonal = Tensor::eye(b, (Kind::Bool, truth.device())).logical_not();
    let mask = truth.isfinite().logical_and(&off_diagonal);
    let truth = truth.nan_to_num(0.0, None, None);
    let count = mask.sum(Kind::Float).clamp_min(1.0);
    let residual = embedding.pairwise_overlap(head) - &truth;
    let maskf = mask.to_kind(Kind::Float);
    let loss = match (embedding, head) {
        (Embedding::Vector(v), _) => {
            // The paper's vector loss |NSO_sym − 1 + ‖f(x) − f(y)‖|², over pairs known both ways.
            let sym = (&truth + truth.transpose(0, 1)) * 0.5;
            let sym_mask = mask.logical_and(&mask.transpose(0, 1)).to_kind(Kind::Float);
            let d = crate::algebra::pairwise_distance(v);
            ((sym - 1.0 + d).square() * &sym_mask).sum(Kind::Float) / sym_mask.sum(Kind::Float).clamp_min(1.0)
        }
        (Embedding::Box { lower, upper }, HeadKind::Box { volume }) => {
            let squared = (residual.square() * &maskf).sum(Kind::Float) / &count;
            if scale_weight > 0.0 {
                let log_volume = volume.log_volume(lower, upper);
                // [a, b] = ln vol(b) − ln vol(a) = ln NBO(a→b) − ln NBO(b→a).
                let predicted = log_volume.unsqueeze(0) - log_volume.unsqueeze(1);
                let measured = truth.ge(f64::from(SCALE_MIN_OVERLAP)).logical_and(&mask);
                let both = measured.logical_and(&measured.transpose(0, 1));
                let (target, both) = match log_scales {
                    Some(log_s) => {
                        (log_s.nan_to_num(0.0, None, None) * -2.0, both.logical_and(&log_s.isfinite()))
                    }
                    None => {
                        let log_truth = truth.clamp_min(f64::from(SCALE_MIN_OVERLAP)).log();
                        (&log_truth - log_truth.transpose(0, 1), both)
                    }
                };
                let both = both.to_kind(Kind::Float);
                let scale = ((predicted - target).abs() * &both).sum(Kind::Float)
                    / both.sum(Kind::Float).clamp_min(1.0);
                squared + scale * scale_weight
            } else {
                squared
            }
        }
        (Embedding::Box { .. }, HeadKind::Vector) => unreachable!("a vector head makes vectors"),
    };
    let hits = (residual.abs().lt(0.1).logical_and(&mask)).sum(Kind::Float) / count;
    (loss, hits)
}

/// Wall-clock seconds of the phases of one training step. On the CPU every op runs
/// synchronously, so the phases add up to the step; `bench train` compares them with
/// PyTorch's, phase by phase.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepTimes {
    /// Normalisation, backbone and head.
    pub forward: f64,
    /// Pairwise overlaps, the masked loss and the accuracy.
    pub loss: f64,
    pub backward: f64,
    /// Clearing the gradients and the Adam update.
    pub optimizer: f64,
}

/// What one training step returns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOutcome {
    pub loss: f64,
    /// The share of supervised pairs predicted within 0.1.
    pub acc: f64,
    pub times: StepTimes,
}

/// One optimisation step on a batch of float pixels `[B, 3, H, W]` with its directed
/// targets `[B, B]` (NaN = unknown), on [`batch_loss`].
pub fn train_step(
    net: &OverlapNet,
    adam: &mut Adam,
    pixels: &Tensor,
    truth: &Tensor,
    scale_weight: f64,
    log_scales: Option<&Tensor>,
    lr: f64,
) -> StepOutcome {
    let mut clock = Instant::now();
    let mut lap = || {
        let now = Instant::now();
        let seconds = now.duration_since(clock).as_secs_f64();
        clock = now;
        seconds
    };
    let embedding = net.forward(pixels, true);
    let forward = lap();
    let (loss, acc) = batch_loss(&embedding, &net.config.head, truth, scale_weight, log_scales);
    let loss_value = loss.double_value(&[]);
    let loss_time = lap();
    adam.zero_grad();
    let zero_grad = lap();
    loss.backward();
    let backward = lap();
    adam.step(lr);
    let optimizer = zero_grad + lap();
    StepOutcome {
        loss: loss_value,
        acc: acc.double_value(&[]),
        times: StepTimes { forward, loss: loss_time, backward, optimizer },
    }
}

/// Trains into `out` (`last/`, `best/`, `curves.csv`), validating on `val`: none, or one set
/// per scene, whose pairs pool into one L1 / RMSE / Acc<0.1 and whose queries into one
/// top-1 retrieval mean (so that `best/` is chosen on every scene trained on).
pub fn train(
    config: &TrainConfig,
    train_set: &TrainSet,
    val: &[EvalSet],
    out: &Path,
    start: &Start,
    device: Device,
    progress: &mut dyn FnMut(Progress<'_>),
) -> Result<TrainOutcome> {
    config.check(train_set)?;
    if val.iter().any(|v| v.pairs.is_empty()) {
        return Err(ModelError::Data("the validation split has no pairs".into()));
    }
    if config.select == Selection::Retrieval && val.iter().all(|v| v.queries.is_empty()) {
        return Err(ModelError::Config(
            "selecting by retrieval needs validation frames that are not trained on (--val-gt of another \
             split, best `overlap --split val --against train`)"
                .into(),
        ));
    }
    let data_hash = train_set.targets.hash_hex();
    let last = out.join("last");
    let best = out.join("best");
    // A save killed midway leaves `.last.tmp` / `.last.old`: make `last/` the newest complete
    // checkpoint again before deciding whether this run can start or resume.
    checkpoint::recover(&last)?;
    checkpoint::recover(&best)?;
    let (net, mut adam, mut state) = if let Start::Fresh { weights } = start {
        if last.exists() {
            return Err(ModelError::file(
                &last,
                "exists: pass --resume to continue that run, or choose a new --out",
            ));
        }
        let mut net = OverlapNet::seeded(config.net.clone(), config.seed, device)?;
        if let Some(w) = weights {
            let report = checkpoint::load_weights(&mut net, w)?;
            if report.loaded == 0 {
                return Err(ModelError::file(w, format!("no tensor fits this network: {report}")));
            }
            // Pretrained features with a head the file lacks: boxes would start scattered.
            if report.missing.iter().any(|k| k == "fc1.weight") {
                net.start_boxes_at_one_centre();
            }
            progress(Progress::Weights(&report));
        }
        let adam = Adam::new(&net.vs, config.adam);
        let state = TrainState {
            step: 0,
            elapsed_s: 0.0,
            best_val: None,
            best_step: None,
            curves: Vec::new(),
            config: config.clone(),
            data_hash: data_hash.clone(),
        };
        (net, adam, state)
    } else {
        let state_path = last.join(STATE_FILE);
        let text = atomic::read_text(&state_path)
            .map_err(|e| ModelError::file(&state_path, format!("cannot resume: {e}")))?;
        let state: TrainState = serde_json::from_str(&text)
            .map_err(|e| ModelError::file(&state_path, format!("malformed training state: {e}")))?;
        // The limits may change between runs (train longer); nothing else may.
        let limits = |c: &TrainConfig| TrainConfig { steps: 0, minutes: None, keep_every: None, ..c.clone() };
        if limits(&state.config) != limits(config) || state.data_hash != data_hash {
            return Err(ModelError::file(
                &state_path,
                "was written by a run with other settings or data; resume with the same arguments, or train into a new folder",
            ));
        }
        let (net, _) = checkpoint::load(&last, device)?;
        let mut adam = Adam::new(&net.vs, config.adam);
        adam.load(&last.join(OPTIMIZER_FILE), state.step as i64)?;
        let state = TrainState { config: config.clone(), ..state };
        (net, adam, state)
    };
    let n = train_set.targets.len() as i64;
    let full = Tensor::from_slice(train_set.targets.matrix(config.target)).view([n, n]);
    let dense_log_scales = match config.scale_target {
        ScaleTarget::Geometric => train_set.log_scales.as_deref(),
        ScaleTarget::Nso => None,
    };
    let full_log_scales = dense_log_scales.map(|s| Tensor::from_slice(s).view([n, n]));
    let sampler = Sampler::new(&train_set.targets, config.target, config.partner_overlap);
    let steps_per_epoch = config.steps_per_epoch(train_set);
    let started = Instant::now();
    let elapsed_before = state.elapsed_s;
    let (mut loss_sum, mut acc_sum, mut since) = (0.0f64, 0.0f64, 0u64);
    let out_of_time = |s: &TrainState| config.minutes.is_some_and(|m| s.elapsed_s >= m * 60.0);
    while state.step < config.steps && !out_of_time(&state) {
        let epoch = state.step / steps_per_epoch;
        let lr = config.learning_rate(steps_per_epoch, state.step, state.elapsed_s);
        let (idx, mut rng) = sampler.batch(config, state.step);
        let images = train_set.images.batch(&idx, device);
        let b = idx.len() as i64;
        let (pixels, truth, log_scales) = match (&config.crops, &train_set.crops) {
            (Some(augment), Some(crops)) => {
                let plan = crops.plan(&idx, augment, &mut rng);
                let truth = crops.truth(&idx, &plan, train_set.targets.matrix(config.target), n as usize);
                let batch = |m: Vec<f32>| Tensor::from_slice(&m).view([b, b]).to_device(device);
                let log_scales =
                    dense_log_scales.map(|s| batch(crops.log_scales(&idx, &plan, s, n as usize)));
                (crops.apply(&images, &idx, &plan), batch(truth), log_scales)
            }
            _ => {
                let index = Tensor::from_slice(&idx);
                let batch = |m: &Tensor| m.index_select(0, &index).index_select(1, &index).to_device(device);
                (images, batch(&full), full_log_scales.as_ref().map(batch))
            }
        };
        let pixels = config.augment.apply(&pixels, &mut rng);
        let StepOutcome { loss, acc, .. } =
            train_step(&net, &mut adam, &pixels, &truth, config.scale_weight, log_scales.as_ref(), lr);
        if !loss.is_finite() {
            return Err(ModelError::Data(format!("the loss became {loss} at step {}", state.step)));
        }
        state.step += 1;
        state.elapsed_s = elapsed_before + started.elapsed().as_secs_f64();
        loss_sum += loss;
        acc_sum += acc;
        since += 1;
        progress(Progress::Step { step: state.step, total: config.steps, loss, acc });
        let finished = state.step >= config.steps || out_of_time(&state);
        if state.step % config.val_every == 0 || finished {
            let embedded: Vec<_> = val.iter().map(|v| (v, embed_images(&net, &v.images, 32))).collect();
            let predictions: Vec<_> =
                embedded.iter().flat_map(|(v, e)| pair_predictions(e, &config.net.head, &v.pairs)).collect();
            let metrics = Metrics::of(&predictions);
            let retrieval = embedded
                .iter()
                .map(|(v, e)| retrieval_quality(e, &config.net.head, &v.targets, &v.queries))
                .sum::<Top1>()
                .mean();
            let point = CurvePoint {
                step: state.step,
                epoch,
                lr,
                elapsed_s: state.elapsed_s,
                train_loss: loss_sum / since as f64,
                train_acc: acc_sum / since as f64,
                val_l1: metrics.map(|m| m.l1),
                val_rmse: metrics.map(|m| m.rmse),
                val_acc: metrics.map(|m| m.acc_01),
                val_retrieval: retrieval,
            };
            (loss_sum, acc_sum, since) = (0.0, 0.0, 0);
            progress(Progress::Point(&point));
            state.curves.push(point);
            let summary = serde_json::json!({ "config": config, "data_hash": data_hash, "step": state.step });
            let metrics_json = metrics.map(|m| {
                #[allow(clippy::expect_used, reason = "a derived Serialize of numbers cannot fail")]
                let mut json = serde_json::to_value(m).expect("metrics serialise");
                json["top1"] = serde_json::json!(retrieval);
                json
            });
            let score = match config.select {
                Selection::Acc => metrics.map(|m| m.acc_01),
                Selection::Retrieval => retrieval,
            };
            if let Some(score) = score {
                if state.best_val.is_none_or(|b| score > b) {
                    state.best_val = Some(score);
                    state.best_step = Some(state.step);
                    checkpoint::save(&best, &net, Some(summary.clone()), metrics_json.clone(), &|_| Ok(()))?;
                }
            }
            if config.keep_every.is_some_and(|k| k > 0 && state.step % k == 0) {
                let kept = out.join(format!("step-{:06}", state.step));
                checkpoint::save(&kept, &net, Some(summary.clone()), metrics_json.clone(), &|_| Ok(()))?;
            }
            #[allow(clippy::expect_used, reason = "a derived Serialize of plain fields cannot fail")]
            let state_json = serde_json::to_vec_pretty(&state).expect("state serialises");
            checkpoint::save(&last, &net, Some(summary), metrics_json, &|dir| {
                adam.save(&dir.join(OPTIMIZER_FILE))?;
                std::fs::write(dir.join(STATE_FILE), &state_json)
                    .map_err(|e| ModelError::file(&dir.join(STATE_FILE), e))
            })?;
            write_curves(&out.join("curves.csv"), &state.curves)?;
        }
    }
    let best = best.exists().then_some(best);
    Ok(TrainOutcome { state, last, best })
}

/// Writes the curves as CSV, atomically.
pub fn write_curves(path: &Path, curves: &[CurvePoint]) -> Result<()> {
    let fmt = scenes::csv_number;
    let mut text =
        String::from("step,epoch,lr,elapsed_s,train_loss,train_acc,val_l1,val_rmse,val_acc,val_retrieval\n");
    for c in curves {
        text.push_str(&format!(
            "{},{},{:.3e},{:.1},{:.6},{:.6},{},{},{},{}\n",
            c.step,
            c.epoch,
            c.lr,
            c.elapsed_s,
            c.train_loss,
            c.train_acc,
            fmt(c.val_l1),
            fmt(c.val_rmse),
            fmt(c.val_acc),
            fmt(c.val_retrieval)
        ));
    }
    Ok(scenes::atomic::write_bytes_atomic(path, text.as_bytes())?)
}
