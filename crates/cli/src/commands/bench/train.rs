//! `boxoverlap bench train`: the Rust trainer's throughput against PyTorch's.

use anyhow::{Context, Result};

use super::TrainBenchArgs;

/// The PyTorch reference, run by the virtualenv's Python.
const PYTORCH_TRAIN: &str = include_str!("../../../benchmarks/bench_train.py");

pub(super) fn train(args: &TrainBenchArgs) -> Result<()> {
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
    let bench = model::bench::TrainBench {
        backbone: args.backbone,
        input: args.input,
        batch: args.batch,
        dim: args.dim,
        steps: args.steps,
        warmup: args.warmup,
    };
    let (mut rust, mut torch) = (Vec::new(), Vec::new());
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
        torch.push(model::bench::read_pytorch_output(
            &String::from_utf8_lossy(&out.stdout),
            &String::from_utf8_lossy(&out.stderr),
        )?);
        rust.push(bench.run()?);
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
