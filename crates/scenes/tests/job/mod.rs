//! Helpers shared by the overlap-job tests: a small synthetic scene and one whole run.
// Each test binary uses a part of these.
#![allow(dead_code)]

use std::collections::HashMap;
use std::path::Path;

use scenes::ground_truth::{
    Directed, GroundTruth, JobOptions, JobStats, MemoryBudget, OverlapConfig, OverlapJob, ResultLog, Shard,
};
use scenes::readers::read_frame_folder;
use scenes::synth::{write_scene, SynthConfig, SyntheticScene};
use scenes::{Frame, Scene};

/// A synthetic scene of `frames` frames at 80×60, written to `dir` and read back.
pub fn small_scene(dir: &Path, frames: usize) -> Scene {
    let config = SynthConfig { frames, supersampling: 1, ..SynthConfig::default().with_size(80, 60) };
    write_scene(&SyntheticScene::generate(&config), dir, &|_| {}).unwrap();
    read_frame_folder(dir, None).unwrap()
}

/// Options with a budget no test scene comes near.
pub fn generous() -> JobOptions {
    JobOptions { memory: MemoryBudget(16 << 30), prune: true }
}

/// The whole job on `frames`, logged to `log`.
pub fn run(
    frames: &[Frame],
    config: &OverlapConfig,
    options: JobOptions,
    log: &Path,
) -> (GroundTruth, JobStats) {
    try_run(frames, config, options, log).unwrap()
}

/// [`run`], with the job's refusal (e.g. a budget too small) returned instead of a panic.
pub fn try_run(
    frames: &[Frame],
    config: &OverlapConfig,
    options: JobOptions,
    log: &Path,
) -> scenes::Result<(GroundTruth, JobStats)> {
    let job = OverlapJob::prepare(frames.iter().collect(), config.clone(), options, &|| {})?;
    let (mut ck, done) = ResultLog::open(log, job.key(), Shard::WHOLE)?;
    let (results, stats) = job.run(Shard::WHOLE, &mut ck, done, &|_| {})?;
    ck.finish()?;
    Ok((GroundTruth { names: job.names(), pairs: job.pairs().to_vec(), results }, stats))
}

/// Results without the pruned flag, which says how a value was found, not what it is.
pub fn values(truth: &GroundTruth) -> HashMap<(u32, u32), Directed> {
    truth.results.iter().map(|(k, d)| (*k, Directed { pruned: false, ..*d })).collect()
}
