//! The pictures of a query against a gallery (the paper's Fig. 4), with the truth where a
//! ground truth knows it: `query --plot` and the demo.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use boxes::RelationThresholds;
use scenes::readers::SceneFormat;
use scenes::Scene;

use crate::data::{FolderArgs, SceneOptions};
use crate::ui;

/// Image paths by name: the frames of a scene (and the scene), or else the files of a folder.
fn image_paths(source: &Path, folder: &FolderArgs) -> Result<(HashMap<String, PathBuf>, Option<Scene>)> {
    match crate::data::open_scene_with(source, &SceneOptions::with_folder(SceneFormat::Auto, folder)) {
        Ok(scene) => {
            let paths = scene.frames.iter().map(|f| (f.name.clone(), f.image.clone())).collect();
            return Ok((paths, Some(scene)));
        }
        Err(e) if folder.given().is_some() => return Err(e),
        Err(_) => {}
    }
    let entries = std::fs::read_dir(source)
        .with_context(|| format!("{}: not a scene or a folder", source.display()))?;
    let paths = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter_map(|p| Some((p.file_name()?.to_string_lossy().into_owned(), p)))
        .collect();
    Ok((paths, None))
}

/// Writes Fig. 4 (map and per-relation grid) of the query `(image, box)` and every image of
/// `gallery` (with its `index`), best first by the symmetric score.
pub fn draw_query_figures(
    dir: &Path,
    (query_image, query): (&Path, &boxes::BoxEmbedding),
    (gallery, index): (&boxes::Gallery, &boxes::GalleryIndex),
    (gallery_images, folder): (&Path, &FolderArgs),
    gt: Option<&Path>,
    count: usize,
) -> Result<()> {
    let all = index.top_k(query, gallery.len(), boxes::Ranking::Symmetric, boxes::Strategy::Auto)?;
    let ranked: Vec<(&str, (f32, f32))> =
        all.iter().map(|h| (gallery.names()[h.index].as_str(), (h.enclosure, h.concentration))).collect();
    let (paths, scene) = image_paths(gallery_images, folder)?;
    // The query's own name, for the ground truth; the true overlaps where it knows both.
    let query_name = report::query::query_name(&paths, query_image);
    let mut truth = HashMap::new();
    if let Some(gt) = gt {
        if let Some(scene) = &scene {
            crate::data::check_ground_truth_scene(gt, scene)?;
        }
        let (matrix, npy) = crate::data::read_measure_matrix(gt, scenes::Measure::Nso)?;
        let names: Vec<&str> = ranked.iter().map(|r| r.0).collect();
        match report::query::true_overlaps(&matrix, &query_name, &names) {
            Some(known) => truth = known,
            None => eprintln!(
                "note: {} has no frame `{query_name}`: pictures show predictions only",
                npy.display()
            ),
        }
    }
    let bar = ui::spinner("pictures");
    plot::figures::query_figures(
        dir,
        (&query_name, query_image),
        &ranked,
        &paths,
        gallery_images,
        &truth,
        count,
        &RelationThresholds::default(),
    )?;
    bar.finish_and_clear();
    println!(
        "pictures: {} and {} (.png and .svg)",
        dir.join("enclosure_concentration").display(),
        dir.join("relations").display()
    );
    Ok(())
}
