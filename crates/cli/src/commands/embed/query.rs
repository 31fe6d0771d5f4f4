//! `boxoverlap query`: a query image against a gallery, with Fig. 4.

use std::path::PathBuf;

use anyhow::{bail, Result};
use boxes::{Gallery, GalleryIndex, RankBy, Ranking, Strategy};

use crate::data::FolderArgs;
use crate::ui;

#[derive(Debug, Clone, clap::Args)]
#[command(
    after_long_help = "Scores are hard-box NBOs (products of the overlaps of the box sides), which the index \
    can bound and prune; the smoothed boxes used in training differ from them only for nearly disjoint boxes \
    (where the smoothed value is a small positive number instead of 0).\n\n\
    Relation (from enclosure e and concentration c, thresholds high 0.5, floor 0.05): zoom-in (e < high ≤ c), \
    zoom-out (c < high ≤ e), clone-like (both ≥ high), crop-out (both < high, not both < floor), unrelated.\n\n\
    Example:\n  boxoverlap query --model runs/box/best --gallery runs/gallery ../shared/data/7scenes-redkitchen/data/frame-000210.color.jpg"
)]
pub struct QueryArgs {
    /// The query image.
    pub image: PathBuf,
    /// Checkpoint folder (the one that made the gallery).
    #[arg(long)]
    pub model: PathBuf,
    /// Gallery folder.
    #[arg(long)]
    pub gallery: PathBuf,
    /// Results.
    #[arg(long, short, default_value_t = 10, value_parser = crate::ui::count::<usize>("a number of images"))]
    pub k: usize,
    #[arg(long, default_value_t = RankBy::Enclosure, value_parser = ui::choice::<RankBy>())]
    pub rank: RankBy,
    /// Only results with enclosure in [a, b] and concentration in [c, d]: `a,b,c,d`
    /// (ranked by the symmetric score).
    #[arg(long, value_parser = parse_window)]
    pub window: Option<[f32; 4]>,
    /// Also write the results as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Draw the paper's Fig. 4 into this folder: enclosure_concentration.png/.svg (the
    /// --plot-count best results placed by their predicted values) and relations.png/.svg
    /// (the best results per relation with predicted and true values).
    #[arg(long, requires = "gallery_images")]
    pub plot: Option<PathBuf>,
    /// Where the gallery's images are, for the pictures: the scene it was embedded from
    /// (names are frame names) or a folder (names are file names).
    #[arg(long)]
    pub gallery_images: Option<PathBuf>,
    /// Results placed on the enclosure–concentration map.
    #[arg(long, default_value_t = 60, value_parser = crate::ui::whole::<usize>(bounds::Whole::new("a number of images", 1, 10_000)))]
    pub plot_count: usize,
    /// Ground truth with the query and the gallery frames (an `overlap` output folder), for
    /// the true values in the pictures.
    #[arg(long)]
    pub gt: Option<PathBuf>,
    /// For a --gallery-images folder scene.
    #[command(flatten)]
    pub folder: FolderArgs,
}

pub fn query(args: &QueryArgs) -> Result<()> {
    atomic::Paths::new()
        .input("the query image", &args.image)
        .input("--model", &args.model)
        .input("--gallery", &args.gallery)
        .inputs("--gallery-images", &args.gallery_images)
        .inputs("--gt", &args.gt)
        .maybe_output("--json", args.json.as_deref())
        .maybe_output("--plot", args.plot.as_deref())
        .check()?;
    let (net, config) = crate::data::load_model(&args.model)?;
    let gallery = Gallery::read_for(&args.gallery, &config.model_id())?;
    if gallery.is_empty() {
        bail!("{}: the gallery is empty", args.gallery.display());
    }
    let q = model::infer::embed_box(&net, &args.image)?;
    let index: GalleryIndex = gallery.index()?;
    let ranking = match (&args.window, args.rank) {
        (Some(w), _) => Ranking::Window { enclosure: (w[0], w[1]), concentration: (w[2], w[3]) },
        (None, rank) => rank.into(),
    };
    let hits = index.top_k(&q, args.k, ranking, Strategy::Auto)?;
    let (text, rows) = report::query::hits(&gallery, &hits);
    println!("{text}");
    if let Some(path) = &args.json {
        scenes::atomic::write_bytes_atomic(
            path,
            &serde_json::to_vec_pretty(&serde_json::json!({ "query": args.image, "results": rows }))?,
        )?;
    }
    if let (Some(dir), Some(images)) = (&args.plot, &args.gallery_images) {
        crate::figures::draw_query_figures(
            dir,
            (&args.image, &q),
            (&gallery, &index),
            (images, &args.folder),
            args.gt.as_deref(),
            args.plot_count,
        )?;
    }
    Ok(())
}

/// Gallery names → image paths: a scene's frame names, or file names in a folder (unless
/// `folder` options were given for a scene that then does not open).
/// `--window emin,emax,cmin,cmax`: two ranges of overlaps.
fn parse_window(text: &str) -> Result<[f32; 4], String> {
    let out = bounds::text::four_in(text, bounds::OVERLAP)?.map(|v| v as f32);
    if out[0] > out[1] || out[2] > out[3] {
        return Err(format!("{text}: each range must run from low to high (emin ≤ emax, cmin ≤ cmax)"));
    }
    Ok(out)
}
