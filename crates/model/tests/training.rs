//! Networks, checkpoints, weight loading and training on small synthetic data.
mod common;

use model::checkpoint::{self, load_weights};
use model::data::Augment;
use model::infer::embed_images;
use model::net::{Embedding, HeadKind, NetConfig, OverlapNet};
use model::optim::AdamConfig;
use model::train::{self, EvalSet, Progress, ScaleTarget, Selection, Start, TrainConfig, TrainSet};
use model::{BackboneKind, BoxVolume, Target};
use tch::{Device, Tensor};

const INPUT: [i64; 2] = [32, 48];

fn box_config() -> NetConfig {
    NetConfig::new(BackboneKind::Small, HeadKind::Box { volume: BoxVolume::default() }, 8, INPUT)
}

fn train_config(steps: u64) -> TrainConfig {
    TrainConfig {
        net: box_config(),
        target: Target::Nso,
        batch: 6,
        group: 3,
        partner_overlap: 0.1,
        lr: 1e-3,
        decay: 0.95,
        decay_every: None,
        adam: AdamConfig::default(),
        augment: Augment::default(),
        steps,
        minutes: None,
        val_every: 3,
        seed: 7,
        select: Selection::Acc,
        crops: None,
        keep_every: None,
        scale_weight: 0.0,
        scale_target: ScaleTarget::Nso,
        anneal: 0.0,
    }
}

fn weights(net: &OverlapNet) -> Vec<(String, Vec<f32>)> {
    let mut v: Vec<_> = net
        .vs
        .variables()
        .into_iter()
        .map(|(k, t)| (k, Vec::<f32>::try_from(t.flatten(0, -1).to_kind(tch::Kind::Float)).unwrap()))
        .collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

#[test]
fn boxes_are_valid_and_vectors_have_d_dims() {
    let images = common::random_images(5, INPUT, 1);
    let net = OverlapNet::seeded(box_config(), 0, Device::Cpu).unwrap();
    match embed_images(&net, &images, 2) {
        Embedding::Box { lower, upper } => {
            assert_eq!(lower.size(), [5, 8]);
            let side = Vec::<f32>::try_from((upper - lower).flatten(0, -1)).unwrap();
            assert!(side.iter().all(|&s| s >= 0.1 - 1e-6), "sides ≥ the 0.1 offset");
        }
        Embedding::Vector(_) => panic!("a box head"),
    }
    let vector = OverlapNet::new(NetConfig { head: HeadKind::Vector, ..box_config() }, Device::Cpu).unwrap();
    assert!(matches!(embed_images(&vector, &images, 4), Embedding::Vector(v) if v.size() == [5, 8]));
}

#[test]
fn a_save_killed_at_any_step_leaves_a_complete_checkpoint_that_resume_finds() {
    let dir = tempfile::tempdir().unwrap();
    let (a_net, b_net) = (
        OverlapNet::seeded(box_config(), 1, Device::Cpu).unwrap(),
        OverlapNet::seeded(box_config(), 2, Device::Cpu).unwrap(),
    );
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    checkpoint::save(&a, &a_net, None, None, &|_| Ok(())).unwrap();
    checkpoint::save(&b, &b_net, None, None, &|_| Ok(())).unwrap();
    let copy = |from: &std::path::Path, to: &std::path::Path, files: &[&str]| {
        std::fs::create_dir_all(to).unwrap();
        for f in files {
            std::fs::copy(from.join(f), to.join(f)).unwrap();
        }
    };
    // The save of B over A, step by step: tmp made, weights, config.json (last), last → old,
    // tmp → last, old removed. Killed after each step, then resumed.
    for killed_after in 0..=6 {
        let case = dir.path().join(format!("case-{killed_after}"));
        let (last, tmp, old) = (case.join("last"), case.join(".last.tmp"), case.join(".last.old"));
        copy(&a, &last, &["model.safetensors", "config.json"]);
        let steps: [&dyn Fn(); 6] = [
            &|| std::fs::create_dir_all(&tmp).unwrap(),
            &|| copy(&b, &tmp, &["model.safetensors"]),
            &|| copy(&b, &tmp, &["config.json"]),
            &|| std::fs::rename(&last, &old).unwrap(),
            &|| std::fs::rename(&tmp, &last).unwrap(),
            &|| std::fs::remove_dir_all(&old).unwrap(),
        ];
        steps.iter().take(killed_after).for_each(|step| step());
        let complete = [&last, &tmp, &old].iter().any(|d| d.join("config.json").exists());
        assert!(complete, "after step {killed_after} no complete checkpoint is on disk");
        checkpoint::recover(&last).unwrap();
        let (net, _) = checkpoint::load(&last, Device::Cpu).unwrap();
        let want = if killed_after >= 3 { &b_net } else { &a_net };
        assert_eq!(weights(&net), weights(want), "killed after step {killed_after}");
        assert!(!tmp.exists() && !old.exists(), "leftovers after step {killed_after}");
    }
    // Killed between the renames (no last/ at all), the next save still keeps a checkpoint.
    let case = dir.path().join("resave");
    let (last, tmp, old) = (case.join("last"), case.join(".last.tmp"), case.join(".last.old"));
    copy(&a, &old, &["model.safetensors", "config.json"]);
    copy(&b, &tmp, &["model.safetensors"]);
    let c_net = OverlapNet::seeded(box_config(), 3, Device::Cpu).unwrap();
    checkpoint::save(&last, &c_net, None, None, &|_| Ok(())).unwrap();
    assert_eq!(weights(&checkpoint::load(&last, Device::Cpu).unwrap().0), weights(&c_net));
    assert!(!tmp.exists() && !old.exists());
}

#[test]
fn checkpoints_round_trip_and_report_foreign_keys() {
    let dir = tempfile::tempdir().unwrap();
    let net = OverlapNet::seeded(box_config(), 1, Device::Cpu).unwrap();
    let saved = checkpoint::save(&dir.path().join("ck"), &net, None, None, &|_| Ok(())).unwrap();
    let (back, config) = checkpoint::load(&dir.path().join("ck"), Device::Cpu).unwrap();
    assert_eq!(config, saved);
    assert_eq!(weights(&net), weights(&back));
    // A state dict with a stranger's tensor, a misshapen one and a bare backbone name.
    let conv = net.vs.variables()["encoder.conv1.weight"].shallow_clone();
    let foreign = dir.path().join("foreign.safetensors");
    Tensor::write_safetensors(
        &[
            ("conv1.weight", conv),
            ("fc.weight", Tensor::zeros([3, 3], tch::kind::FLOAT_CPU)),
            ("classifier.bias", Tensor::zeros([10], tch::kind::FLOAT_CPU)),
        ],
        &foreign,
    )
    .unwrap();
    let mut fresh = OverlapNet::new(box_config(), Device::Cpu).unwrap();
    let report = load_weights(&mut fresh, &foreign).unwrap();
    assert_eq!(report.loaded, 1, "{report}");
    assert_eq!(report.unexpected, ["classifier.bias"]);
    assert_eq!(report.mismatched.len(), 1, "{report}");
    assert!(report.missing.contains(&"fc2.weight".to_owned()));
    // Swapped weights are refused by their hash, before anything is loaded.
    std::fs::copy(&foreign, dir.path().join("ck/model.safetensors")).unwrap();
    let err = checkpoint::load(&dir.path().join("ck"), Device::Cpu).unwrap_err().to_string();
    assert!(err.contains("model.safetensors") && err.contains("replaced"), "{err}");
    // With a config.json that records their hash, weights of another shape still do not load.
    let config_path = dir.path().join("ck/config.json");
    let mut config: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&config_path).unwrap()).unwrap();
    config["weights_fnv1a64"] = format!("{:016x}", boxes::fnv1a64(&std::fs::read(&foreign).unwrap())).into();
    std::fs::write(&config_path, serde_json::to_vec(&config).unwrap()).unwrap();
    let err = checkpoint::load(&dir.path().join("ck"), Device::Cpu).unwrap_err().to_string();
    assert!(err.contains("model.safetensors") && err.contains("missing"), "{err}");
}

#[test]
fn a_fresh_box_head_can_start_every_box_at_one_centre() {
    let images = common::random_images(4, INPUT, 3);
    let spread = |t: &Tensor| f64::try_from((t - t.get(0)).abs().max()).unwrap();
    let mut net = OverlapNet::seeded(box_config(), 5, Device::Cpu).unwrap();
    let Embedding::Box { lower, upper } = embed_images(&net, &images, 4) else { panic!("a box head") };
    assert!(spread(&((&lower + &upper) / 2.0)) > 1e-4, "default initialisation: centres differ");
    net.start_boxes_at_one_centre();
    let Embedding::Box { lower, upper } = embed_images(&net, &images, 4) else { panic!("a box head") };
    assert!(spread(&((&lower + &upper) / 2.0)) < 1e-6, "one centre");
    assert!(spread(&(&upper - &lower)) > 1e-4, "the sizes still differ between images");
    let mut vector =
        OverlapNet::seeded(NetConfig { head: HeadKind::Vector, ..box_config() }, 5, Device::Cpu).unwrap();
    let before = weights(&vector);
    vector.start_boxes_at_one_centre();
    assert_eq!(weights(&vector), before, "a vector head is left alone");
}

#[test]
fn a_flip_average_network_embeds_an_image_as_its_mirror_image() {
    let images = common::random_images(3, INPUT, 4);
    let pixels = images.batch(&[0, 1, 2], Device::Cpu);
    let plain = OverlapNet::seeded(box_config(), 6, Device::Cpu).unwrap();
    let flip = OverlapNet::seeded(NetConfig { flip_average: true, ..box_config() }, 6, Device::Cpu).unwrap();
    let corners = |e: Embedding| match e {
        Embedding::Box { lower, upper } => Tensor::cat(&[lower, upper], 1),
        Embedding::Vector(_) => panic!("a box head"),
    };
    let gap = |a: &Tensor, b: &Tensor| f64::try_from((a - b).abs().max()).unwrap();
    let (straight, mirrored) = tch::no_grad(|| {
        (corners(flip.forward(&pixels, false)), corners(flip.forward(&pixels.flip([3]), false)))
    });
    assert!(gap(&straight, &mirrored) < 1e-5, "an image and its mirror get one box");
    let mean = tch::no_grad(|| {
        (corners(plain.forward(&pixels, false)) + corners(plain.forward(&pixels.flip([3]), false))) / 2.0
    });
    assert!(gap(&straight, &mean) < 1e-6, "the mean of the two views' corners");
    assert!(gap(&straight, &tch::no_grad(|| corners(plain.forward(&pixels, false)))) > 1e-4, "not one view");
    // It is recorded with the checkpoint, and galleries tell the two apart.
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("plain"), dir.path().join("flip"));
    let (plain_config, flip_config) = (
        checkpoint::save(&a, &plain, None, None, &|_| Ok(())).unwrap(),
        checkpoint::save(&b, &flip, None, None, &|_| Ok(())).unwrap(),
    );
    assert!(checkpoint::load(&b, Device::Cpu).unwrap().0.config.flip_average);
    assert_eq!(flip_config.weights_fnv1a64, plain_config.weights_fnv1a64, "the same weights");
    assert_eq!(flip_config.model_id(), format!("{}+flip", plain_config.weights_fnv1a64));
    let text = std::fs::read_to_string(a.join("config.json")).unwrap();
    assert!(!text.contains("flip_average"), "off is not written: older readers see the same file");
}

#[test]
fn an_average_of_checkpoints_is_the_mean_of_their_weights() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let nets: Vec<_> =
        (1..=3).map(|seed| OverlapNet::seeded(box_config(), seed, Device::Cpu).unwrap()).collect();
    // A run folder as `train --keep-every 100` leaves it: step-000100, step-000200, last (step 250).
    for (net, (name, step)) in nets.iter().zip([("step-000100", 100), ("step-000200", 200), ("last", 250)]) {
        let training = serde_json::json!({ "config": {}, "step": step });
        checkpoint::save(&run.join(name), net, Some(training), None, &|_| Ok(())).unwrap();
    }
    assert_eq!(
        checkpoint::run_checkpoints(&run, 150).unwrap(),
        [run.join("step-000200"), run.join("last")],
        "kept steps from 150 on, then the newer last/"
    );
    let all = checkpoint::run_checkpoints(&run, 0).unwrap();
    assert_eq!(all, [run.join("step-000100"), run.join("step-000200"), run.join("last")]);
    let err = checkpoint::run_checkpoints(&run, 300).unwrap_err().to_string();
    assert!(err.contains("no checkpoint from step 300") && err.contains("--keep-every"), "{err}");

    let out = dir.path().join("average");
    let config = checkpoint::save_average(&all, &out, false, Device::Cpu).unwrap();
    let (averaged, read) = checkpoint::load(&out, Device::Cpu).unwrap();
    assert_eq!(config, read);
    let parts: Vec<_> = nets.iter().map(weights).collect();
    for (i, (name, mean)) in weights(&averaged).into_iter().enumerate() {
        assert_eq!(name, parts[0][i].0);
        for (j, got) in mean.iter().enumerate() {
            // In f64, independently of the f32 sums of `average`.
            let want = parts.iter().map(|p| f64::from(p[i].1[j])).sum::<f64>() / 3.0;
            assert!(
                (f64::from(*got) - want).abs() <= 1e-6 * (1.0 + want.abs()),
                "{name}[{j}]: {got} vs {want}"
            );
        }
    }
    // Batch-norm running statistics are averaged too (they are variables of the store).
    assert!(parts[0].iter().any(|(k, _)| k.ends_with("running_mean")));
    let training = config.training.unwrap();
    let sources = training["averaged_from"].as_array().unwrap();
    let steps: Vec<_> = sources.iter().map(|s| s["step"].as_u64().unwrap()).collect();
    assert_eq!(steps, [100, 200, 250]);
    assert_eq!(training["step"], 250, "the last source's training record is kept");
    assert!(config.metrics.is_none(), "an average has not been validated");

    // Refused: a source twice, another network, the output among the sources, nothing at all.
    let twice = [run.join("last"), run.join("step-000100"), run.join("last")];
    let err =
        checkpoint::save_average(&twice, &dir.path().join("x"), false, Device::Cpu).unwrap_err().to_string();
    assert!(err.contains("same weights") && err.contains("last"), "{err}");
    let vector =
        OverlapNet::seeded(NetConfig { head: HeadKind::Vector, ..box_config() }, 4, Device::Cpu).unwrap();
    checkpoint::save(&dir.path().join("vector"), &vector, None, None, &|_| Ok(())).unwrap();
    let mixed = [run.join("last"), dir.path().join("vector")];
    let err =
        checkpoint::save_average(&mixed, &dir.path().join("y"), false, Device::Cpu).unwrap_err().to_string();
    assert!(err.contains("vector") && err.contains("another network"), "{err}");
    let err = checkpoint::save_average(&all, &run.join("last"), false, Device::Cpu).unwrap_err().to_string();
    assert!(err.contains("one of the averaged"), "{err}");
    assert!(checkpoint::average(&[], Device::Cpu).is_err());
    assert!(!dir.path().join("x").exists() && !dir.path().join("y").exists(), "nothing written on refusal");
}

/// `n` frames of ground truth with random images (`seed`), validated on the same frames:
/// `val_pairs` pairs, and retrieval of the frames `trained` does not name.
fn small_problem(
    n: usize,
    seed: u64,
    val_pairs: usize,
    trained: &[String],
) -> (tempfile::TempDir, TrainSet, EvalSet) {
    let dir = tempfile::tempdir().unwrap();
    let targets = common::ground_truth(dir.path(), n);
    let set =
        TrainSet { images: common::random_images(n, INPUT, seed), targets, crops: None, log_scales: None };
    let val = EvalSet::new(common::random_images(n, INPUT, seed), set.targets.clone(), val_pairs, 0, trained)
        .unwrap();
    (dir, set, val)
}

fn run(
    config: &TrainConfig,
    set: &TrainSet,
    val: &EvalSet,
    out: &std::path::Path,
    start: &Start,
) -> train::TrainOutcome {
    train::train(config, set, std::slice::from_ref(val), out, start, Device::Cpu, &mut |_: Progress<'_>| {})
        .unwrap()
}

/// The error of a run that must be refused, as text.
fn refusal(
    config: &TrainConfig,
    set: &TrainSet,
    val: Option<&EvalSet>,
    out: &std::path::Path,
    start: &Start,
) -> String {
    let val = val.map_or(&[][..], std::slice::from_ref);
    train::train(config, set, val, out, start, Device::Cpu, &mut |_: Progress<'_>| {})
        .unwrap_err()
        .to_string()
}

#[test]
fn resume_continues_bit_for_bit() {
    tch::set_num_threads(1);
    let (dir, set, val) = small_problem(10, 2, 20, &[]);
    // Keeping checkpoints changes nothing else, and may change when resuming.
    let keep = |k, c: TrainConfig| TrainConfig { keep_every: Some(k), ..c };
    let straight =
        run(&keep(3, train_config(6)), &set, &val, &dir.path().join("a"), &Start::Fresh { weights: None });
    assert_eq!(straight.state.step, 6);
    let first = run(&train_config(3), &set, &val, &dir.path().join("b"), &Start::Fresh { weights: None });
    assert_eq!(first.state.step, 3);
    let resumed = run(&keep(6, train_config(6)), &set, &val, &dir.path().join("b"), &Start::Resume);
    assert_eq!(resumed.state.step, 6);
    let a = checkpoint::load(&straight.last, Device::Cpu).unwrap().0;
    let b = checkpoint::load(&resumed.last, Device::Cpu).unwrap().0;
    assert_eq!(weights(&a), weights(&b), "resumed weights differ from an uninterrupted run");
    let kept =
        |run: &str, step: &str| checkpoint::load(&dir.path().join(run).join(step), Device::Cpu).map(|c| c.0);
    assert_eq!(weights(&kept("a", "step-000006").unwrap()), weights(&a), "the kept step is the last");
    assert_ne!(weights(&kept("a", "step-000003").unwrap()), weights(&a));
    assert!(
        kept("b", "step-000003").is_err() && kept("b", "step-000006").is_ok(),
        "kept from when it was asked"
    );
    let untimed = |o: &train::TrainOutcome| {
        o.state.curves.iter().map(|c| train::CurvePoint { elapsed_s: 0.0, ..c.clone() }).collect::<Vec<_>>()
    };
    assert_eq!(untimed(&straight), untimed(&resumed));
    // Another setting refuses to resume this run, and a fresh start refuses to overwrite it.
    let other = TrainConfig { lr: 5e-4, ..train_config(9) };
    let err = refusal(&other, &set, Some(&val), &dir.path().join("b"), &Start::Resume);
    assert!(err.contains("other settings"), "{err}");
    let err =
        refusal(&train_config(6), &set, Some(&val), &dir.path().join("b"), &Start::Fresh { weights: None });
    assert!(err.contains("--resume"), "{err}");
}

#[test]
fn training_fits_a_small_problem() {
    tch::set_num_threads(1);
    let (dir, set, val) = small_problem(8, 3, 28, &[]);
    let config = TrainConfig {
        batch: 8,
        group: 2,
        augment: Augment::NONE,
        lr: 3e-3,
        val_every: 60,
        ..train_config(120)
    };
    let out = run(&config, &set, &val, &dir.path().join("fit"), &Start::Fresh { weights: None });
    let first = out.state.curves.first().unwrap();
    let last = out.state.curves.last().unwrap();
    // The same images as validation: a network that learns anything fits them.
    assert!(last.val_l1.unwrap() < 0.5 * first.val_l1.unwrap().max(0.2), "{:?}", out.state.curves);
    assert!(dir.path().join("fit/curves.csv").exists() && out.best.is_some());
}

#[test]
fn several_validation_sets_pool_their_pairs_and_queries() {
    tch::set_num_threads(1);
    // Validation does not touch training: three runs of the same seed learn the same network,
    // validated on set a, on set b, and on both.
    let (dir, set, a) = small_problem(8, 5, 28, &["f0".to_string()]);
    let (_other, _, b) = small_problem(6, 9, 15, &[]);
    let (na, nb) = (a.pairs.len() as f64, b.pairs.len() as f64);
    // The queries that get a top-1 score: those with a partner of positive overlap.
    let scored = |v: &EvalSet| {
        let sym = |i, j| 0.5 * (v.targets.value(Target::Nso, i, j) + v.targets.value(Target::Nso, j, i));
        let n = v.targets.len();
        v.queries.iter().filter(|&&i| (0..n).any(|j| j != i && sym(i, j) > 0.0)).count() as f64
    };
    let (qa, qb) = (scored(&a), scored(&b));
    assert!(qa > 0.0 && qb > 0.0);
    let train = |val: &[EvalSet], name: &str| {
        train::train(
            &train_config(3),
            &set,
            val,
            &dir.path().join(name),
            &Start::Fresh { weights: None },
            Device::Cpu,
            &mut |_: Progress<'_>| {},
        )
        .unwrap()
        .state
        .curves
    };
    let (on_a, on_b) = (train(std::slice::from_ref(&a), "a"), train(std::slice::from_ref(&b), "b"));
    let both = train(&[a, b], "both");
    assert_eq!((on_a.len(), on_b.len(), both.len()), (1, 1, 1), "one validation point each");
    assert_ne!(on_a[0].val_l1, on_b[0].val_l1, "two sets that score differently");
    for ((pa, pb), p) in on_a.iter().zip(&on_b).zip(&both) {
        let pooled = |x: Option<f64>, y: Option<f64>, wx: f64, wy: f64| {
            (wx * x.unwrap() + wy * y.unwrap()) / (wx + wy)
        };
        assert!((p.val_l1.unwrap() - pooled(pa.val_l1, pb.val_l1, na, nb)).abs() < 1e-9, "{p:?}");
        assert!((p.val_acc.unwrap() - pooled(pa.val_acc, pb.val_acc, na, nb)).abs() < 1e-9, "{p:?}");
        let squares = pooled(pa.val_rmse.map(|r| r * r), pb.val_rmse.map(|r| r * r), na, nb);
        assert!((p.val_rmse.unwrap() - squares.sqrt()).abs() < 1e-9, "{p:?}");
        let top1 = pooled(pa.val_retrieval, pb.val_retrieval, qa, qb);
        assert!((p.val_retrieval.unwrap() - top1).abs() < 1e-9, "{p:?}");
        assert_eq!(p.train_loss, pa.train_loss, "validation changed training");
    }
}

#[test]
fn retrieval_selection_keeps_the_checkpoint_with_the_best_top1() {
    tch::set_num_threads(1);
    // Frames f0 and f1 count as trained on: only the other six are scored as queries.
    let (dir, set, val) = small_problem(8, 5, 28, &["f0".to_string(), "f1".to_string()]);
    assert_eq!(val.queries, (2..8).collect::<Vec<_>>());
    let config = TrainConfig { val_every: 2, select: Selection::Retrieval, ..train_config(10) };
    let out = run(&config, &set, &val, &dir.path().join("r"), &Start::Fresh { weights: None });
    let scores: Vec<f64> = out.state.curves.iter().map(|c| c.val_retrieval.unwrap()).collect();
    assert!(scores.iter().all(|s| (0.0..=1.0 + 1e-9).contains(s)), "{scores:?}");
    let (best_step, best) =
        out.state
            .curves
            .iter()
            .zip(&scores)
            .fold((0, f64::MIN), |acc, (c, &s)| if s > acc.1 { (c.step, s) } else { acc });
    assert_eq!((out.state.best_step, out.state.best_val), (Some(best_step), Some(best)));
    // best/ holds that step's network: its top-1 score on the validation frames is the one recorded.
    let net = checkpoint::load(out.best.as_ref().unwrap(), Device::Cpu).unwrap().0;
    let again = model::infer::retrieval_quality(
        &embed_images(&net, &val.images, 4),
        &net.config.head,
        &val.targets,
        &val.queries,
    )
    .mean();
    assert!((again.unwrap() - best).abs() < 1e-6, "{again:?} vs {best}");
    let csv = std::fs::read_to_string(dir.path().join("r/curves.csv")).unwrap();
    assert!(csv.lines().next().unwrap().ends_with(",val_acc,val_retrieval"), "{csv}");
}

#[test]
fn bad_training_data_is_refused_before_training() {
    let dir = tempfile::tempdir().unwrap();
    let targets = common::ground_truth(dir.path(), 6);
    let set = TrainSet { images: common::random_images(5, INPUT, 4), targets, crops: None, log_scales: None };
    let val = EvalSet::new(common::random_images(6, INPUT, 4), set.targets.clone(), 0, 0, &[]).unwrap();
    let err = EvalSet::new(common::random_images(5, INPUT, 4), set.targets.clone(), 3, 0, &[]).unwrap_err();
    assert!(err.to_string().contains("validation images and targets"), "{err}");
    let err = refusal(&train_config(3), &set, None, &dir.path().join("x"), &Start::Fresh { weights: None });
    assert!(err.contains("different frames"), "{err}");
    let set = TrainSet {
        images: common::random_images(6, INPUT, 4),
        targets: set.targets,
        crops: None,
        log_scales: None,
    };
    let err =
        refusal(&train_config(3), &set, Some(&val), &dir.path().join("x"), &Start::Fresh { weights: None });
    assert!(err.contains("no pairs"), "{err}");
    // NaN in a pairs.csv names the row.
    let csv = dir.path().join("nan.csv");
    std::fs::write(&csv, "name_a,name_b,nso_ab,nso_ba,hits_ab,hits_ba,points_a,points_b,frustum_ab,frustum_ba\na,b,0.5,NaN,1,1,2,2,0,0\n").unwrap();
    let err = model::OverlapTargets::read_pair_csv(&csv).unwrap_err().to_string();
    assert!(err.contains("nan.csv") && err.contains("row 2"), "{err}");
}

/// The box loss against the same sums in plain f64 over the `boxes` crate's NBO: the
/// squared error over the known off-diagonal pairs, plus w times the mean absolute error of
/// the log ratios ln NBO(a→b)/NBO(b→a) against ln NSO(a→b)/NSO(b→a) over the pairs with
/// NSO ≥ 0.1 both ways.
#[test]
fn the_scale_term_adds_the_log_ratio_error_of_the_pairs_measured_both_ways() {
    let (lower, upper) = (
        [[0.0f32, 0.0], [0.2, -0.1], [0.5, 0.4], [-0.3, 0.1]],
        [[1.0f32, 0.8], [0.9, 1.2], [1.6, 1.0], [0.4, 0.7]],
    );
    let boxes: Vec<boxes::BoxEmbedding> = lower
        .iter()
        .zip(&upper)
        .map(|(l, u)| boxes::BoxEmbedding::new(l.to_vec(), u.to_vec()).unwrap())
        .collect();
    let nan = f32::NAN;
    // Row a, column b: NSO(a→b). Pair (0, 1) is measured both ways; (0, 2) and (1, 2) too;
    // (0, 3) has a side below 0.1; (1, 3) is unknown one way; (2, 3) is unknown.
    let truth = [[1.0, 0.6, 0.3, 0.05], [0.4, 1.0, 0.5, nan], [0.2, 0.7, 1.0, nan], [0.3, 0.2, nan, 1.0]];
    let rho = boxes::algebra::DEFAULT_RHO;
    let nbo = |a: usize, b: usize| f64::from(boxes::algebra::smooth_nbo(&boxes[a], &boxes[b], rho).unwrap());
    let (mut squared, mut known, mut ratio, mut measured) = (0.0, 0.0, 0.0, 0.0);
    for (a, row) in truth.iter().enumerate() {
        for b in (0..4).filter(|&b| b != a) {
            let (t, back) = (f64::from(row[b]), f64::from(truth[b][a]));
            if t.is_finite() {
                squared += (nbo(a, b) - t).powi(2);
                known += 1.0;
            }
            if t >= 0.1 && back >= 0.1 {
                ratio += ((nbo(a, b) / nbo(b, a)).ln() - (t / back).ln()).abs();
                measured += 1.0;
            }
        }
    }
    assert_eq!((known, measured), (9.0, 6.0), "the hand-made mask");
    let flat = |m: &[[f32; 2]; 4]| Tensor::from_slice(m.as_flattened()).view([4, 2]);
    let embedding = Embedding::Box { lower: flat(&lower), upper: flat(&upper) };
    let head = HeadKind::Box { volume: BoxVolume::default() };
    let truth = Tensor::from_slice(truth.as_flattened()).view([4, 4]);
    for weight in [0.0, 0.5, 2.0] {
        let (loss, _) = train::batch_loss(&embedding, &head, &truth, weight, None);
        let expected = squared / known + weight * ratio / measured;
        assert!((loss.double_value(&[]) - expected).abs() < 1e-5 * expected.max(1.0), "w = {weight}");
    }
    // Boxes whose volume ratios are the truth's own get no scale term: here the truth is the
    // boxes' NBO, so the loss is 0 (to float rounding) for any weight.
    let own = embedding.pairwise_overlap(&head);
    let (loss, _) = train::batch_loss(&embedding, &head, &own, 3.0, None);
    assert!(loss.double_value(&[]).abs() < 1e-6, "{}", loss.double_value(&[]));

    // A geometric target: |ln NBO(a→b)/NBO(b→a) + 2 ln s(a→b)| over the same measured pairs
    // where s is known ((2, 0) and (0, 2) are not).
    let log_s = [[0.0, 0.3, nan, 0.1], [-0.25, 0.0, 0.4, 0.2], [nan, -0.5, 0.0, nan], [0.0, 0.1, nan, 0.0]];
    let (mut geometric, mut counted) = (0.0, 0.0);
    let truth_rows: Vec<f32> = Vec::try_from(truth.flatten(0, -1)).unwrap();
    for a in 0..4 {
        for b in (0..4).filter(|&b| b != a) {
            let (t, back, s) = (truth_rows[a * 4 + b], truth_rows[b * 4 + a], f64::from(log_s[a][b]));
            if t >= 0.1 && back >= 0.1 && s.is_finite() {
                geometric += ((nbo(a, b) / nbo(b, a)).ln() + 2.0 * s).abs();
                counted += 1.0;
            }
        }
    }
    assert_eq!(counted, 4.0, "the hand-made mask");
    let log_s = Tensor::from_slice(log_s.as_flattened()).view([4, 4]);
    let (loss, _) = train::batch_loss(&embedding, &head, &truth, 0.5, Some(&log_s));
    let expected = squared / known + 0.5 * geometric / counted;
    assert!((loss.double_value(&[]) - expected).abs() < 1e-5 * expected, "{}", loss.double_value(&[]));
}

#[test]
fn a_geometric_scale_target_needs_its_scales_and_a_weight() {
    let (dir, set, val) = small_problem(6, 1, 10, &[]);
    let geometric = |weight| TrainConfig {
        net: box_config(),
        scale_weight: weight,
        scale_target: ScaleTarget::Geometric,
        ..train_config(2)
    };
    for (config, wanted) in [(geometric(0.5), "log scales"), (geometric(0.0), "scale weight > 0")] {
        let err = refusal(&config, &set, Some(&val), &dir.path().join("x"), &Start::Fresh { weights: None });
        assert!(err.contains(wanted), "{err}");
    }
}

#[test]
fn a_scale_term_without_boxes_is_refused() {
    let (dir, set, val) = small_problem(6, 1, 10, &[]);
    let vector = NetConfig::new(BackboneKind::Small, HeadKind::Vector, 8, INPUT);
    for (net, weight) in [(vector, 1.0), (box_config(), -1.0), (box_config(), f64::NAN)] {
        let config = TrainConfig { net, scale_weight: weight, ..train_config(2) };
        let err = refusal(&config, &set, Some(&val), &dir.path().join("x"), &Start::Fresh { weights: None });
        assert!(err.contains("scale"), "{err}");
    }
}

/// lr · decay^epoch (or per `decay_every` steps) until the last `anneal` share of the run, then linearly to 0: by steps
/// for a step limit, by the clock for a time limit, whichever is further along.
#[test]
fn the_learning_rate_anneals_to_zero_over_the_last_share_of_the_run() {
    let config = TrainConfig { lr: 1e-3, decay: 0.5, anneal: 0.2, ..train_config(100) };
    let lr = |step, elapsed| config.learning_rate(10, step, elapsed);
    let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
    assert!(close(lr(0, 0.0), 1e-3) && close(lr(15, 0.0), 5e-4), "per-epoch decay");
    // Step 79 of 100 is before the last fifth; 90 is half-way through it.
    assert!(close(lr(79, 0.0), 1e-3 * 0.5f64.powi(7)));
    assert!(close(lr(90, 0.0), 1e-3 * 0.5f64.powi(9) * 0.5));
    assert!(close(lr(100, 0.0), 0.0));
    let timed = TrainConfig { minutes: Some(10.0), steps: 1_000_000, ..config.clone() };
    let lr = |step, elapsed| timed.learning_rate(10, step, elapsed);
    assert!(close(lr(5, 450.0), 1e-3), "75% of the minutes");
    assert!(close(lr(5, 540.0), 1e-3 * 0.5), "90% of the minutes");
    assert!(close(lr(5, 700.0), 0.0), "past the limit");
    let every = TrainConfig { decay_every: Some(4), ..config.clone() };
    assert!(
        close(every.learning_rate(10, 15, 0.0), 1e-3 * 0.5f64.powi(3)),
        "per 4 steps, whatever the epoch"
    );
    let off = TrainConfig { anneal: 0.0, ..config };
    assert!(close(off.learning_rate(10, 99, 0.0), 1e-3 * 0.5f64.powi(9)), "no anneal");
    let (dir, set, val) = small_problem(6, 1, 10, &[]);
    let err = refusal(
        &TrainConfig { anneal: 1.5, ..train_config(2) },
        &set,
        Some(&val),
        &dir.path().join("x"),
        &Start::Fresh { weights: None },
    );
    assert!(err.contains("anneal"), "{err}");
}
