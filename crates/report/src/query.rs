//! A query's hits against a gallery.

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
