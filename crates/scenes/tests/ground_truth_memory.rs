//! Memory budgets: the schedule changes (row blocks, fewer surfaces at once), the numbers do
//! not. Alone in its test binary, because the budget is measured against the process's RSS.

mod job;

use geometry::PointSampling;
use job::{generous, run, small_scene, try_run, values};
use scenes::ground_truth::{current_rss, JobOptions, MemoryBudget, OverlapConfig};
use scenes::Measure;

#[test]
fn memory_budgets_and_row_blocks_change_nothing_but_the_schedule() {
    let dir = tempfile::tempdir().unwrap();
    let scene = small_scene(&dir.path().join("scene"), 14);
    // Every pixel as source too, so that sources can be too large to keep; and with the
    // measures on request, whose depth samples a row block builds beside its sources.
    let plain = OverlapConfig { sampling: PointSampling::All, ..OverlapConfig::default() };
    let reprojections = Measure::EXTRA.into_iter().filter(|m| m.reprojection().is_some()).collect();
    let measured = OverlapConfig { measures: reprojections, ..plain.clone() };
    for config in [plain, measured] {
        budgets_change_nothing_but_the_schedule(dir.path(), &scene, &config);
    }
}

fn budgets_change_nothing_but_the_schedule(
    dir: &std::path::Path,
    scene: &scenes::Scene,
    config: &OverlapConfig,
) {
    let dir = dir.join(format!("measures-{}", config.measures.len()));
    std::fs::create_dir_all(&dir).unwrap();
    let config = config.clone();
    let (reference, stats) = run(&scene.frames, &config, generous(), &dir.join("a"));
    assert_eq!(stats.row_blocks, 1);
    // Room for a searched surface and a few sources beyond what the process holds (this test
    // is alone in its binary, so that no other test's memory counts). The window between
    // "too small" and "every source fits" is a few MiB wide and the process's RSS drifts
    // between runs, so the room grows in half-MiB steps until the job splits into row blocks.
    let mut blocked_run = None;
    for half_mib in 4..=12u64 {
        let tight = MemoryBudget(current_rss().unwrap() + (half_mib << 19));
        let log = dir.join(format!("b{half_mib}"));
        match try_run(&scene.frames, &config, JobOptions { memory: tight, prune: true }, &log) {
            Err(err) => assert!(err.to_string().contains("raise --memory"), "{err}"),
            Ok((blocked, stats)) => {
                assert_eq!(values(&blocked), values(&reference), "budget {tight}");
                if stats.row_blocks > 1 {
                    blocked_run = Some(stats);
                    break;
                }
            }
        }
    }
    let stats = blocked_run.expect("some budget between 2 and 6 MiB of room splits the job into row blocks");
    assert!(stats.target_builds as usize <= 14 * stats.row_blocks);
    let one_mib = JobOptions { memory: MemoryBudget(1 << 20), prune: true };
    let err = try_run(&scene.frames, &config, one_mib, &dir.join("c")).unwrap_err().to_string();
    assert!(err.contains("memory budget") && err.contains("raise --memory"), "{err}");
}
