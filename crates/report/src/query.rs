//! A query's hits against a gallery, and the relation and relative scale of two images.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use boxes::RelationThresholds;

/// The table of a query's hits (rank, image, enclosure, concentration, relation, the scale
/// factors) with the line that explains the scales, and its rows for `query --json`.
pub fn hits(gallery: &boxes::Gallery, hits: &[boxes::Hit]) -> (String, Vec<serde_json::Value>) {
    let thresholds = RelationThresholds::default();
    let mut table =
        crate::table(["rank", "image", "enclosure", "concentration", "relation", "scale q", "scale r"]);
    let mut rows = Vec::new();
    for (rank, h) in hits.iter().enumerate() {
        let name = &gallery.names()[h.index];
        let relation = thresholds.classify(h.enclosure, h.concentration);
        // Pixel counts are not in the gallery: the scale assumes images of equal size.
        let scale = boxes::relative_scale(
            f64::from(h.enclosure),
            f64::from(h.concentration),
            1,
            1,
            boxes::ScalePolicy::DownsampleOnly,
        )
        .ok();
        table.add_row(vec![
            (rank + 1).to_string(),
            name.clone(),
            format!("{:.3}", h.enclosure),
            format!("{:.3}", h.concentration),
            relation.name().to_owned(),
            scale.map_or("–".into(), |s| format!("{:.2}", s.factor_x)),
            scale.map_or("–".into(), |s| format!("{:.2}", s.factor_y)),
        ]);
        rows.push(serde_json::json!({
        "rank": rank + 1, "image": name, "enclosure": h.enclosure, "concentration": h.concentration,
        "relation": relation.name(), "scale_query": scale.map(|s| s.factor_x), "scale_result": scale.map(|s| s.factor_y),
    }));
    }
    let text = format!(
        "{table}\nscale q / r: factors to resize the query / the result by so the shared surface has the same size in both (downsample only; images assumed the same size)"
    );
    (text, rows)
}

/// The one-row table of two images A and B (`boxoverlap scale`): NBO both ways, the relation
/// of B to A, and the relative scale with the resize factors, or why it is undefined.
pub fn pair_scale((ab, ba): (f64, f64), pixels: (u64, u64), policy: boxes::ScalePolicy) -> String {
    let relation = RelationThresholds::default().classify(ab as f32, ba as f32);
    let mut table =
        crate::table(["NBO(A→B)", "NBO(B→A)", "relation of B to A", "s", "resize A by", "resize B by"]);
    let [s, a, b] = match boxes::relative_scale(ab, ba, pixels.0, pixels.1, policy) {
        Ok(s) => [s.raw, s.factor_x, s.factor_y].map(|v| format!("{v:.3}")),
        Err(e) => [format!("undefined ({e})"), "–".into(), "–".into()],
    };
    table.add_row(vec![format!("{ab:.3}"), format!("{ba:.3}"), relation.name().into(), s, a, b]);
    table.to_string()
}

/// The name of the query image `image` among the gallery's `images`: the one whose file it
/// is, else its own file name (the name the ground truth knows it by).
pub fn query_name(images: &HashMap<String, PathBuf>, image: &Path) -> String {
    let canonical = |p: &Path| std::fs::canonicalize(p).unwrap_or_else(|_| p.to_owned());
    let wanted = canonical(image);
    images
        .iter()
        .find(|(_, p)| canonical(p) == wanted)
        .map(|(n, _)| n.clone())
        .unwrap_or_else(|| image.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default())
}

/// The true (enclosure, concentration) of `query` with each of `names` in `matrix`, where it
/// knows both; None where the matrix has no frame `query`.
pub fn true_overlaps<'a>(
    matrix: &scenes::pairs::OverlapMatrix,
    query: &str,
    names: &[&'a str],
) -> Option<HashMap<&'a str, (f32, f32)>> {
    let overlaps = matrix.overlaps_with(query, names)?;
    let known = names.iter().zip(overlaps).filter(|(_, o)| o.iter().all(|v| v.is_finite()));
    Some(known.map(|(n, o)| (*n, (o[0], o[1]))).collect())
}

/// The rows of a pairs file (`boxoverlap pairs`): each query's first `k` hits, best first.
/// Names are the galleries'; with `scene`, frame names become their image paths relative to
/// the scene folder (the image root hloc is given).
pub fn retrieval_pairs(
    (queries, gallery): (&boxes::Gallery, &boxes::Gallery),
    hits: &[Vec<boxes::Hit>],
    k: usize,
    scene: Option<&scenes::Scene>,
) -> Vec<scenes::retrieval::RetrievalPair> {
    let renamed: Option<HashMap<&str, String>> = scene.map(|scene| {
        let relative = |f: &scenes::Frame| f.image.strip_prefix(&scene.root).unwrap_or(&f.image).to_owned();
        scene.frames.iter().map(|f| (f.name.as_str(), relative(f).to_string_lossy().into_owned())).collect()
    });
    let name = |n: &str| renamed.as_ref().and_then(|m| m.get(n).cloned()).unwrap_or_else(|| n.to_owned());
    let mut pairs = Vec::new();
    for (q, hits) in hits.iter().enumerate() {
        for (rank, h) in hits.iter().take(k).enumerate() {
            pairs.push(scenes::retrieval::RetrievalPair {
                query: name(&queries.names()[q]),
                gallery: name(&gallery.names()[h.index]),
                rank: rank as u32 + 1,
                score: h.score,
                enclosure: h.enclosure,
                concentration: h.concentration,
            });
        }
    }
    pairs
}

/// What `embed` did to a gallery folder `out`: its size, what was embedded anew, changed or
/// kept, and the embedding.
pub fn embedded(update: &model::infer::GalleryUpdate, out: &Path) -> String {
    let (all, changed) = (&update.gallery, update.changed);
    let kind = match all.kind() {
        boxes::EmbeddingKind::Box => "boxes",
        boxes::EmbeddingKind::Vector => "vectors",
    };
    format!(
        "{}: {} images ({} new, {changed} changed and embedded again, {} unchanged), {kind} D = {}",
        out.display(),
        all.len(),
        update.embedded - changed,
        update.unchanged + update.unstamped,
        all.dim()
    )
}

/// The note for the images of a gallery `out` that carry no source stamp, if any.
pub fn unstamped(update: &model::infer::GalleryUpdate, out: &Path) -> Option<String> {
    (update.unstamped > 0).then(|| {
        format!(
            "note: {} images of {} carry no source stamp (an earlier version wrote them); they are \
             kept without checking whether their files changed",
            update.unstamped,
            out.display()
        )
    })
}
