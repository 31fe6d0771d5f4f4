//! `boxoverlap eval`: the paper's Table 1 (L1, RMSE, Acc<0.1) for trained models and the
//! trivial predictors every number should beat.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use model::table::{
    box_predictions, mean_overlap, pool_seed_rows, scale_rows, seed_rows, table_rows, write_predictions,
    EvaluationRecord, Row,
};

use crate::data::{geometric_scales, load_images, load_model, SceneOptions};
use crate::ui;

#[derive(Debug, Clone, clap::Args)]
#[command(
    override_usage = "boxoverlap eval [OPTIONS] --model <[NAME=]CHECKPOINT> --gt <GT> [SCENE]\n       \
    boxoverlap eval --pool <RECORD>... [--json <JSON>]",
    after_long_help = "Metrics (../shared/PAPER.md): over unordered pairs counted once, both directions, \
    L1 = mean of |e(a→b)| + |e(b→a)|, RMSE = sqrt(mean of e(a→b)² + e(b→a)²), Acc<0.1 = share of the \
    directed errors below 0.1.\n\n\
    Floors printed with every table: `constant` predicts the mean training NSO for every pair (the \
    mean of the evaluated pairs without --train-gt); `NSO_sym` predicts ½(NSO(a→b) + NSO(b→a)) both ways, \
    the best any symmetric predictor (a vector embedding) can do.\n\n\
    top-1: retrieval quality over the frames of --gt that --train-gt does not name: the mean of \
    NSO_sym(frame, the frame the predictor ranks first by ½(NBO(a→b) + NBO(b→a))) / the highest NSO_sym \
    that frame has (100% for NSO_sym itself). Within one split every frame has a neighbour in time and this \
    saturates; with ground truth between test and train (`overlap --split test --against train`) and \
    --train-gt, the test frames retrieve among the training frames, which is what localization does.\n\n\
    Box models also get a relation confusion matrix (zoom-in, zoom-out, clone-like, crop-out, unrelated of b \
    to a, true from NSO against read from the predictions, thresholds as in `query --help`), and with --scale the \
    relative-scale accuracy: s = sqrt(O(b→a)/O(a→b)) against the geometric scale from depth, as the median \
    |log2 error|, with the formula fed the true NSO and no rescaling as references.\n\n\
    Examples:\n  \
    boxoverlap eval --model runs/box/best --model runs/vector/best --gt runs/gt-test --train-gt runs/gt-train\n  \
    boxoverlap eval --model runs/box/best --gt runs/gt-val --pairs 1000 --json runs/box/val.json\n  \
    boxoverlap eval --model runs/box/best --gt runs/gt-test --scale\n  \
    boxoverlap eval --model box=runs/box-s0/last --model box=runs/box-s1/last --model box=runs/box-s2/last \
    --gt runs/gt-test --train-gt runs/gt-train --scale     # and the mean ± sd over the seeds\n  \
    boxoverlap eval --pool runs/eval-box-s0.json runs/eval-box-s1.json runs/eval-box-s2.json   # seeds evaluated apart"
)]
pub struct Args {
    /// Checkpoint folders (`best/` or `last/` of a training run); one table row each. As
    /// NAME=CHECKPOINT, the checkpoints of one NAME (the seeds of one recipe) also get a row of
    /// the mean ± sample standard deviation of every number, with each run's step count.
    #[arg(long = "model", required_unless_present = "pool", value_name = "[NAME=]CHECKPOINT", value_parser = bounds::text::maybe_named_path)]
    pub models: Vec<(Option<String>, PathBuf)>,
    /// Ground truth of the evaluated frames: an `overlap` output folder or its pairs.csv.
    #[arg(long, required_unless_present = "pool")]
    pub gt: Option<PathBuf>,
    /// Instead of evaluating, pool separate `eval --json` records (one checkpoint per NAME
    /// each, the same --gt, --pairs and --seed: seeds trained on other machines or days) into
    /// the rows over seeds one call with every checkpoint would print; --json writes them (with
    /// the records' names, `gt_hash`, --pairs and --seed).
    /// Records scored on other pairs or other ground truth (their `gt_hash`) are refused.
    #[arg(long, num_args = 1.., value_name = "RECORD", conflicts_with_all = ["models", "gt", "train_gt", "predictions", "scale", "pairs", "seed", "target", "scene"])]
    pub pool: Vec<PathBuf>,
    /// The overlap the models are scored against: nso (the paper), frustum, or a measure the
    /// ground truth computed with `overlap --measure` (then the symmetric floor is that
    /// measure's mean of both directions).
    #[arg(long, default_value_t = model::Target::Nso, value_parser = ui::overlap_measure())]
    pub target: model::Target,
    /// Training ground truth, for the constant-mean floor.
    #[arg(long)]
    pub train_gt: Option<PathBuf>,
    /// Random pairs (the paper: 1,000).
    #[arg(long, default_value_t = 1000, value_parser = ui::count::<usize>("a number of pairs"))]
    pub pairs: usize,
    /// Seed of the pair sample.
    #[arg(long, default_value_t = 0, value_parser = ui::whole::<u64>(bounds::SEED))]
    pub seed: u64,
    /// Scene with the images [default: ../shared/data/7scenes-redkitchen].
    pub scene: Option<PathBuf>,
    #[command(flatten)]
    pub scene_options: SceneOptions,
    /// Also write the table as JSON, with the ground truth's folder and content hash (`gt`,
    /// `gt_hash`: the `data_hash` a model trained on it records), --pairs and --seed.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Also write every evaluated pair as CSV, one line per trained model and pair, for
    /// your own error analysis: model, a, b, nso_ab, nso_ba (the truth), predicted_ab,
    /// predicted_ba, relation and predicted_relation (of b to a), margin (how far the true
    /// relation is from a threshold), scale (the geometric s(a→b), with --scale where
    /// defined) and predicted_scale (sqrt(predicted_ba / predicted_ab)).
    #[arg(long, value_name = "CSV")]
    pub predictions: Option<PathBuf>,
    /// Also measure relative-scale accuracy (box models): the predicted scale against the
    /// geometric one from the frames' depth (the median magnification of the shared surface).
    #[arg(long)]
    pub scale: bool,
    /// Pairs that share less than this (NSO, either direction) have no meaningful scale.
    #[arg(long, default_value_t = model::train::SCALE_MIN_OVERLAP, value_parser = ui::real_f32(bounds::OVERLAP))]
    pub scale_min_overlap: f32,
    /// Decoded-image cache.
    #[arg(long, default_value = "runs/cache")]
    pub cache: PathBuf,
}

/// What `eval` measured: the rows, the evaluated pairs (indices into `names`) and, with
/// --scale, each pair's geometric scale.
struct Evaluation {
    names: Vec<String>,
    pairs: Vec<(usize, usize, [f32; 2])>,
    rows: Vec<Row>,
    scale_truth: Option<Vec<Option<f64>>>,
    /// The training step of each --model's checkpoint, where it records one.
    steps: Vec<Option<u64>>,
    /// [`model::OverlapTargets::hash_hex`] of --gt as read.
    gt_hash: String,
}

pub fn run(args: &Args) -> Result<()> {
    let Some(gt) = &args.gt else { return pool(args) };
    let Evaluation { names: frame_names, pairs, rows, scale_truth, steps, gt_hash } = evaluate(args, gt)?;
    let scales = scale_truth.as_ref().map(|truth| scale_rows(&box_predictions(&rows), &pairs, truth));
    let names: Vec<Option<&str>> = args.models.iter().map(|(n, _)| n.as_deref()).collect();
    let seeds = seed_rows(&names, &rows, scales.as_deref(), &steps);
    println!("{}", report::metrics::rows(&rows));
    for row in &rows {
        if let Some(confusion) = &row.relations {
            println!("{}", report::metrics::confusion(&row.name, confusion));
        }
    }
    if let Some(scales) = &scales {
        let what =
            format!("the geometric scale of the pairs with NSO ≥ {} both ways", args.scale_min_overlap);
        println!("{}", report::metrics::scale_rows(&what, scales));
    }
    if !seeds.is_empty() {
        println!("{}", report::metrics::seed_rows(&seeds));
    }
    if let Some(path) = &args.json {
        let on = report::metrics::EvaluatedOn { gt, gt_hash: &gt_hash, pairs: args.pairs, seed: args.seed };
        let json = report::metrics::evaluation_json(on, &rows, scales.as_deref(), &seeds)?;
        scenes::atomic::write_bytes_atomic(path, &serde_json::to_vec_pretty(&json)?)?;
    }
    if let Some(path) = &args.predictions {
        write_predictions(path, &frame_names, &pairs, &rows, scale_truth.as_deref())?;
        println!("per-pair predictions: {}", path.display());
    }
    Ok(())
}

/// `--pool`: the rows over seeds of the records.
fn pool(args: &Args) -> Result<()> {
    atomic::Paths::new().inputs("--pool", &args.pool).maybe_output("--json", args.json.as_deref()).check()?;
    let records = args
        .pool
        .iter()
        .map(|path| Ok((path.clone(), EvaluationRecord::read(path)?)))
        .collect::<Result<Vec<_>>>()?;
    let pooled = pool_seed_rows(&records)?;
    println!("{}", report::metrics::seed_rows(&pooled.seeds));
    if let Some(path) = &args.json {
        let json = report::metrics::pooled_json(&args.pool, &pooled)?;
        scenes::atomic::write_bytes_atomic(path, &serde_json::to_vec_pretty(&json)?)?;
    }
    Ok(())
}

fn evaluate(args: &Args, gt: &Path) -> Result<Evaluation> {
    let what = || format!("ground truth {}", gt.display());
    let read = model::OverlapTargets::read(gt).with_context(what)?;
    let gt_hash = read.hash_hex();
    let targets = read.scored_by(args.target).with_context(what)?;
    let pairs = targets.sample_pairs(args.pairs, args.seed);
    anyhow::ensure!(!pairs.is_empty(), "{}: no pair with both directions known", gt.display());
    // Every checkpoint is read before any image is decoded.
    let mut steps = Vec::with_capacity(args.models.len());
    let nets = args
        .models
        .iter()
        .map(|(_, m)| {
            let (net, config) = load_model(m)?;
            steps.push(config.step());
            Ok((m.display().to_string(), net))
        })
        .collect::<Result<Vec<_>>>()?;
    let model_paths: Vec<PathBuf> = args.models.iter().map(|(_, m)| m.clone()).collect();
    let scene = crate::data::open_scene_or_default(args.scene.as_deref(), &args.scene_options)?;
    atomic::Paths::new()
        .input("the scene", &scene.root)
        .inputs("--model", &model_paths)
        .input("--gt", gt)
        .inputs("--train-gt", &args.train_gt)
        .maybe_output("--json", args.json.as_deref())
        .maybe_output("--predictions", args.predictions.as_deref())
        .output("--cache", &args.cache)
        .check()?;
    crate::data::check_ground_truth_scene(gt, &scene)?;
    if let Some(train_gt) = &args.train_gt {
        crate::data::check_ground_truth_scene(train_gt, &scene)?;
    }
    let train = args
        .train_gt
        .as_ref()
        .map(|t| model::OverlapTargets::read(t).and_then(|t| t.scored_by(args.target)))
        .transpose()?;
    let mean = match &train {
        Some(t) => (mean_overlap(t), "train mean"),
        None => (mean_overlap(&targets), "mean of these pairs"),
    };
    // Frames trained on are no queries: with --gt between test and train, the test frames
    // retrieve among the training frames, as localization does.
    let queries = targets.positions_not_in(train.as_ref().map_or(&[], |t| &t.names));
    let rows = table_rows(&nets, &targets, &queries, &pairs, mean, |input| {
        load_images(&scene, &targets.names, input, &args.cache)
    })?;
    let scale_truth = args
        .scale
        .then(|| geometric_scales(&scene, Some(gt), &targets.names, &pairs, args.scale_min_overlap))
        .transpose()?;
    Ok(Evaluation { names: targets.names, pairs, rows, scale_truth, steps, gt_hash })
}
