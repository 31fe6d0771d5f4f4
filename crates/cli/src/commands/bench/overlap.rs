//! `boxoverlap bench overlap`: NSO per pair by each neighbour search, the SciPy baseline, and
//! the other overlap measures, on the same pairs.

use anyhow::Result;
use scenes::bench::PreparedPairs;

use super::OverlapArgs;
use crate::data::open_scene_with;
use crate::ui;

pub(super) fn overlap(args: &OverlapArgs) -> Result<()> {
    let path = match &args.scene {
        Some(p) => p.clone(),
        None => crate::data::redkitchen()?,
    };
    let scene = open_scene_with(&path, &args.scene_options)?;
    let prepared = PreparedPairs::read(&scene, args.pairs, args.brute_pairs, args.points)?;
    let radius = prepared.radius;
    println!(
        "{} pairs of {} ({}×{}), {} threads, radius {} m, cos01",
        prepared.pairs.len(),
        path.display(),
        scene.frames[0].camera.width,
        scene.frames[0].camera.height,
        rayon::current_num_threads(),
        radius
    );
    let bar = ui::progress(prepared.pairs.len() as u64, "full clouds");
    let full = prepared.full(&|| bar.inc(1))?;
    bar.finish_and_clear();
    let t = prepared.measure(&full)?;
    let scipy = match &args.python {
        Some(p) => Ok(p.clone()),
        None => crate::data::project_venv_python(),
    }
    .and_then(|python| {
        Ok(scenes::bench::scipy_baseline(&full.clouds, radius, rayon::current_num_threads(), &python)?)
    })
    .map_err(|e| format!("{e:#}"));
    println!("{}", report::bench::overlap(&t, &scipy, args.points, prepared.support, full.clouds.len()));
    Ok(())
}
