//! `boxoverlap bench train`: the Rust trainer's throughput against PyTorch's.

use std::time::Instant;

use anyhow::{Context, Result};

use super::TrainBenchArgs;

/// The PyTorch reference, run by the virtualenv's Python.
const PYTORCH_TRAIN: &str = include_str!("../../../benchmarks/bench_train.py");

pub(super) fn train(args: &TrainBenchArgs) -> Result<()> {
    use model::net::{HeadKind, NetConfig, OverlapNet};
    let threads =
        args.threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get() as i32));
    tch::set_num_threads(threads);
    let python = match &args.python {
        Some(p) => p.clone(),
        None => crate::data::project_venv_python()?,
    };
    let script = tempfile::Builder::new().suffix(".py").tempfile().context("temporary script")?;
    std::fs::write(script.path(), PYTORCH_TRAIN)?;
    let [h, w] = args.input;
    let config = NetConfig::new(
        args.backbone,
        HeadKind::Box { volume: model::BoxVolume::default() },
        args.dim,
        args.input,
    );
    let b = args.batch as i64;
    let pixels = tch::Tensor::rand([b, 3, h, w], tch::kind::FLOAT_CPU);
    let truth = tch::Tensor::rand([b, b], tch::kind::FLOAT_CPU);
    // Per round and side: images/s and the mean milliseconds per step of each phase.
    type Round = (f64, [f64; 4]);
    let (mut rust, mut torch): (Vec<Round>, Vec<Round>) = (Vec::new(), Vec::new());
    for round in 0..args.rounds {
        // PyTorch as its users run it: without the allocator settings this process was
        // started with for the Rust trainer's sake (as `train` runs), but with a user's own.
        let mut command = std::process::Command::new(&python);
        if crate::allocator::kept_by_rerun() {
            for (name, _) in crate::allocator::KEEP_MEMORY {
                command.env_remove(name);
            }
            command.env_remove(crate::allocator::OPT_OUT);
        }
        let out = command
            .arg(script.path())
            .args([args.backbone.name().to_owned(), h.to_string(), w.to_string(), args.batch.to_string()])
            .args([
                args.steps.to_string(),
                args.warmup.to_string(),
                threads.to_string(),
                args.dim.to_string(),
            ])
            .output()
            .with_context(|| format!("running {}", python.display()))?;
        let text = String::from_utf8_lossy(&out.stdout);
        let failed = || format!("PyTorch run failed: {}", String::from_utf8_lossy(&out.stderr));
        let rate: f64 = text
            .lines()
            .find_map(|l| l.strip_prefix("images_per_s "))
            .and_then(|v| v.trim().parse().ok())
            .with_context(failed)?;
        let phases: Vec<f64> = text
            .lines()
            .find_map(|l| l.strip_prefix("phases_ms "))
            .map(|v| v.split_whitespace().filter_map(|p| p.parse().ok()).collect())
            .unwrap_or_default();
        let phases: [f64; 4] = phases.try_into().ok().with_context(failed)?;
        torch.push((rate, phases));
        // A fresh network and optimizer every round, as the PyTorch side builds them.
        tch::manual_seed(0);
        let net = OverlapNet::new(config.clone(), tch::Device::Cpu)?;
        let mut adam = model::optim::Adam::new(&net.vs, model::optim::AdamConfig::default());
        for _ in 0..args.warmup {
            model::train::train_step(&net, &mut adam, &pixels, &truth, 0.0, None, 1e-4);
        }
        let start = Instant::now();
        let mut phases = [0.0; 4];
        for _ in 0..args.steps {
            let t = model::train::train_step(&net, &mut adam, &pixels, &truth, 0.0, None, 1e-4).times;
            for (sum, seconds) in phases.iter_mut().zip([t.forward, t.loss, t.backward, t.optimizer]) {
                *sum += 1000.0 * seconds / args.steps as f64;
            }
        }
        rust.push(((args.batch * args.steps) as f64 / start.elapsed().as_secs_f64(), phases));
        eprintln!(
            "round {}: PyTorch {:.1} img/s, boxoverlap {:.1} img/s",
            round + 1,
            torch[round].0,
            rust[round].0
        );
    }
    println!(
        "{}",
        report::bench::train(args.backbone.name(), args.input, args.batch, threads, &rust, &torch)
    );
    Ok(())
}
