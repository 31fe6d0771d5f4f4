//! A training run as it goes: what is trained on what, a line per curve point, how it ended,
//! and the curves' picture.

use std::path::Path;

use model::train::{CurvePoint, Selection, TrainConfig, TrainOutcome, TrainSet};
use model::train_set::{Part, ScalesFrom};

/// The line that opens a run: the network, the data and the options that shape it.
pub fn plan(config: &TrainConfig, set: &TrainSet, device: tch::Device) -> String {
    format!(
        "training a {} {} (D = {}, input {}×{}) on {} frames, {} labelled directed pairs, {} steps per epoch{}{}, on {device:?}",
        config.net.backbone,
        config.net.head.name(),
        config.net.dim,
        config.net.input[0],
        config.net.input[1],
        set.targets.len(),
        set.targets.known_pairs(),
        config.steps_per_epoch(set),
        config.crops.map_or(String::new(), |c| format!(
            ", {:.0}% of the images cropped ({} grid rows or more)",
            100.0 * c.share,
            c.min_rows
        )),
        if config.scale_weight > 0.0 { format!(", scale term weight {}", config.scale_weight) } else { String::new() },
    )
}

/// The ground truths of a run on several at once, each with its frames and scene folder.
pub fn parts(parts: &[Part<'_>]) -> String {
    let place = |s: &scenes::Scene| std::fs::canonicalize(&s.root).unwrap_or_else(|_| s.root.clone());
    let each = parts
        .iter()
        .map(|p| format!("{} ({} frames of {})", p.gt.display(), p.targets.len(), place(p.scene).display()));
    format!("training sets: {}", each.collect::<Vec<_>>().join(", "))
}

/// A line for a part whose geometric scales were computed before the first step (None where
/// they were read from the ground truth).
pub fn computed_scales(from: &ScalesFrom) -> Option<String> {
    let ScalesFrom::Computed { pairs, known, seconds } = from else { return None };
    Some(format!(
        "geometric scales of {known} of {pairs} directed pairs (NSO ≥ {} both ways) in {seconds:.0} s \
         (`overlap --scales` keeps them with the ground truth)",
        model::train::SCALE_MIN_OVERLAP,
    ))
}

/// One curve point: step, epoch, learning rate, time, the training loss and accuracy, and
/// the validation scores where the run has a validation set.
pub fn point(c: &CurvePoint) -> String {
    format!(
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
}

/// The closing line: steps, time, the last checkpoint and the best one by `select`.
pub fn finished(outcome: &TrainOutcome, select: Selection) -> String {
    let s = &outcome.state;
    format!(
        "{} steps in {:.0} s; last checkpoint {}{}",
        s.step,
        s.elapsed_s,
        outcome.last.display(),
        match (&outcome.best, s.best_step, s.best_val) {
            (Some(b), Some(step), Some(score)) => format!(
                "; best {} (step {step}, val {} {:.1}%)",
                b.display(),
                match select {
                    Selection::Acc => "Acc<0.1",
                    Selection::Retrieval => "top-1 retrieval",
                },
                100.0 * score
            ),
            _ => String::new(),
        }
    )
}

/// `curves.png` / `curves.svg` of a run in `out`: its curve points as the plot crate's samples.
pub fn curves(out: &Path, curves: &[CurvePoint]) -> plot::Result<()> {
    let samples: Vec<plot::CurveSample> = curves
        .iter()
        .map(|c| plot::CurveSample {
            step: c.step,
            train_loss: c.train_loss,
            train_acc: c.train_acc,
            val_l1: c.val_l1,
            val_rmse: c.val_rmse,
            val_acc: c.val_acc,
            val_retrieval: c.val_retrieval,
        })
        .collect();
    plot::curves(out, &samples)
}
