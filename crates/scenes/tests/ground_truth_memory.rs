//! Memory budgets: the schedule changes (row blocks, fewer surfaces at once), the numbers do
//! not. Alone in its test binary, because the budget is measured against the process's RSS.

mod job;

use geometry::PointSampling;
use job::{generous, run, small_scene, values};
use scenes::ground_truth::{
    current_rss, JobOptions, MemoryBudget, OverlapConfig, OverlapJob, ResultLog, Shard,
};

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
