//! The trainer's throughput (`boxoverlap bench train`): training steps on random images
//! timed by phase, and the same numbers read from the PyTorch reference script's output.

use std::time::Instant;

use crate::net::{HeadKind, NetConfig, OverlapNet};
use crate::{BackboneKind, ModelError, Result};

/// Images per second and the mean milliseconds per step of each phase (forward, loss,
/// backward, optimizer) of one timed run.
pub type Throughput = (f64, [f64; 4]);

/// What one round trains: a box network of `backbone` with `dim` dimensions on batches of
/// `batch` random images of `input` pixels, `warmup` untimed steps and then `steps` timed ones.
#[derive(Debug, Clone, Copy)]
pub struct TrainBench {
    pub backbone: BackboneKind,
    pub input: [i64; 2],
    pub batch: usize,
    pub dim: i64,
    pub steps: usize,
    pub warmup: usize,
}

impl TrainBench {
    /// One round on the CPU: a fresh network and optimizer (seed 0), as the PyTorch side
    /// builds them every round.
    pub fn run(&self) -> Result<Throughput> {
        let config = NetConfig::new(
            self.backbone,
            HeadKind::Box { volume: crate::BoxVolume::default() },
            self.dim,
            self.input,
        );
        let [h, w] = self.input;
        let b = self.batch as i64;
        let pixels = tch::Tensor::rand([b, 3, h, w], tch::kind::FLOAT_CPU);
        let truth = tch::Tensor::rand([b, b], tch::kind::FLOAT_CPU);
        tch::manual_seed(0);
        let net = OverlapNet::new(config, tch::Device::Cpu)?;
        let mut adam = crate::optim::Adam::new(&net.vs, crate::optim::AdamConfig::default());
        for _ in 0..self.warmup {
            crate::train::train_step(&net, &mut adam, &pixels, &truth, 0.0, None, 1e-4);
        }
        let start = Instant::now();
        let mut phases = [0.0; 4];
        for _ in 0..self.steps {
            let t = crate::train::train_step(&net, &mut adam, &pixels, &truth, 0.0, None, 1e-4).times;
            for (sum, seconds) in phases.iter_mut().zip([t.forward, t.loss, t.backward, t.optimizer]) {
                *sum += 1000.0 * seconds / self.steps as f64;
            }
        }
        Ok(((self.batch * self.steps) as f64 / start.elapsed().as_secs_f64(), phases))
    }
}

/// The `images_per_s R` and `phases_ms F L B O` lines of the PyTorch script's output
/// (`crates/cli/benchmarks/bench_train.py`); an error quoting `stderr` where one is missing.
pub fn read_pytorch_output(stdout: &str, stderr: &str) -> Result<Throughput> {
    let failed = || ModelError::PyTorchRun(stderr.to_owned());
    let line = |prefix: &str| stdout.lines().find_map(|l| l.strip_prefix(prefix));
    let rate: f64 = line("images_per_s ").and_then(|v| v.trim().parse().ok()).ok_or_else(failed)?;
    let phases: Vec<f64> = line("phases_ms ")
        .map(|v| v.split_whitespace().filter_map(|p| p.parse().ok()).collect())
        .unwrap_or_default();
    let phases: [f64; 4] = phases.try_into().map_err(|_| failed())?;
    Ok((rate, phases))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pytorch_lines_are_read_and_a_missing_one_quotes_its_stderr() {
        let out = "warming up\nimages_per_s 41.5\nphases_ms 10 2.5 20 3\n";
        assert_eq!(read_pytorch_output(out, "").unwrap(), (41.5, [10.0, 2.5, 20.0, 3.0]));
        let err = read_pytorch_output("images_per_s 41.5\nphases_ms 10 2.5\n", "boom").unwrap_err();
        assert_eq!(err.to_string(), "PyTorch run failed: boom");
        assert!(read_pytorch_output("", "no torch").unwrap_err().to_string().ends_with("no torch"));
    }
}
