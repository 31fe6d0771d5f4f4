//! Memory budgets: the schedule changes (row blocks, fewer surfaces at once), the numbers do
//! not. Alone in its test binary, because the budget is measured against the process's RSS.

use std::collections::HashMap;
use std::path::Path;

use geometry::PointSampling;
use scenes::ground_truth::{
    current_rss, Directed, GroundTruth, JobOptions, JobStats, MemoryBudget, OverlapConfig, OverlapJob,
    ResultLog, Shard,
};
use scenes::readers::read_frame_folder;
use scenes::synth::{write_scene, SynthConfig, SyntheticScene};
use scenes::{Frame, Scene};

fn small_scene(dir: &Path, frames: usize) -> Scene {
    let config = SynthConfig { frames, supersampling: 1, ..SynthConfig::default().with_size(80, 60) };
    write_scene(&SyntheticScene::generate(&config), dir, &|_| {}).unwrap();
    read_frame_folder(dir, None).unwrap()
}

fn generous() -> JobOptions {
    JobOptions { memory: MemoryBudget(16 << 30), prune: true }
}

fn run(frames: &[Frame], config: &OverlapConfig, options: JobOptions, log: &Path) -> (GroundTruth, JobStats) {
    let job = OverlapJob::prepare(frames.iter().collect(), config.clone(), options, &|| {}).unwrap();
    let (mut ck, done) = ResultLog::open(log, job.key(), Shard::WHOLE).unwrap();
    let (results, stats) = job.run(Shard::WHOLE, &mut ck, done, &|_| {}).unwrap();
    ck.finish().unwrap();
    (GroundTruth { names: job.names(), pairs: job.pairs().to_vec(), results }, stats)
}

fn values(truth: &GroundTruth) -> HashMap<(u32, u32), Directed> {
    truth.results.iter().map(|(k, d)| (*k, Directed { pruned: false, ..*d })).collect()
}

#[test]
fn memory_budgets_and_row_blocks_change_nothing_but_the_schedule() {
    let dir = tempfile::tempdir().unwrap();
    let scene = small_scene(&dir.path().join("scene"), 14);
    // Every pixel as source too, so that sources can be too large to keep.
    let config = OverlapConfig { sampling: PointSampling::All, ..OverlapConfig::default() };
    let (reference, stats) = run(&scene.frames, &config, generous(), &dir.path().join("a"));
    assert_eq!(stats.row_blocks, 1);
    // Room for a few searched surfaces and sources beyond what the process holds (this test
    // is alone in its binary, so that no other test's memory counts).
    let tight = MemoryBudget(current_rss().unwrap() + (3 << 20));
    let (blocked, stats) =
        run(&scene.frames, &config, JobOptions { memory: tight, prune: true }, &dir.path().join("b"));
    assert_eq!(values(&blocked), values(&reference));
    assert!(stats.row_blocks > 1, "{stats:?}");
    assert!(stats.target_builds as usize <= 14 * stats.row_blocks);
    let job = OverlapJob::prepare(
        scene.frames.iter().collect(),
        config,
        JobOptions { memory: MemoryBudget(1 << 20), prune: true },
        &|| {},
    )
    .unwrap();
    let (mut ck, done) = ResultLog::open(&dir.path().join("c"), job.key(), Shard::WHOLE).unwrap();
    let err = job.run(Shard::WHOLE, &mut ck, done, &|_| {}).unwrap_err().to_string();
    assert!(err.contains("memory budget") && err.contains("raise --memory"), "{err}");
}
