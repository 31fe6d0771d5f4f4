//! `boxoverlap pairs`: retrieval pairs from box or vector galleries (read, or embedded on the
//! fly), in the files hloc and kapture read, and their recall against ground truth.

use std::path::PathBuf;

mod recall;

use anyhow::{bail, Context, Result};
use boxes::{EmbeddingKind, Gallery, Hit, RankBy};
use scenes::readers::SceneFormat;
use scenes::retrieval::{write_retrieval_pairs, PairsFormat};
use scenes::{Scene, Split};

use crate::data::{FolderArgs, SceneOptions};
use recall::RecallSets;

#[derive(Debug, Clone, clap::Args)]
#[command(
    after_long_help = "For each query image, the K gallery images with the highest predicted overlap, best \
    first. Box models: `symmetric` = ½(enclosure + concentration) (retrieval for localization), `enclosure` = \
    NBO(q→g), `concentration` = NBO(g→q), hard-box NBOs from the exact top-k index. Vector models have one \
    symmetric score, max(0, 1 − ‖f_q − f_g‖), so only `--by symmetric` applies to them. Without queries every \
    gallery image is a query against the others (pairs for structure from motion), itself left out.\n\n\
    Embeddings come from galleries (`--gallery`, `--queries`: folders `boxoverlap embed` wrote) or are made \
    on the fly by `--model` (nothing is written but the pairs): the gallery is the frames of `--scene` (one \
    `--split`) or the images of `--images`; the queries the frames of `--query-split` of the same scene, the \
    images of `--query-images`, or a `--queries` gallery of the same checkpoint.\n\n\
    Names are the gallery's (file names for images, frame names for scenes); with --scene, frame names are \
    written as their image paths relative to the scene folder, which is the image root hloc is then given.\n\n\
    Recall (--recall-gt, an `overlap` output folder holding every query–gallery pair, e.g. `overlap --split \
    test --against train`): each query's true best images are the gallery images with NSO_sym = ½(NSO(q→g) + \
    NSO(g→q)) ≥ --recall-threshold; recall at N is the share of them among the first N retrieved, averaged \
    over the queries that have any. The table puts this retrieval beside references measured on the same \
    queries: the frustum overlap of the true poses (from the ground truth's pairs.csv, a geometric oracle), \
    the nearest frames in capture order (with --scene; an oracle on video), a random order (seed 0), and the \
    ground truth itself (the ceiling: below 1 where a query has more than N true best images).\n\n\
    Examples:\n  \
    boxoverlap pairs --model runs/box/best --scene ../shared/data/7scenes-redkitchen --split train \\\n      \
    --query-split test --k 10 --format hloc --out runs/pairs-boxoverlap-10.txt\n  \
    boxoverlap pairs --model runs/box/best --scene ../shared/data/7scenes-redkitchen --split train \\\n      \
    --query-split test --k 20 --format csv --out runs/pairs-box.csv --recall-gt runs/gt-test-train\n  \
    boxoverlap embed --model runs/box/best --scene ../shared/data/7scenes-redkitchen --split train --out runs/gallery-train\n  \
    boxoverlap embed --model runs/box/best --scene ../shared/data/7scenes-redkitchen --split test --out runs/gallery-test\n  \
    boxoverlap pairs --gallery runs/gallery-train --queries runs/gallery-test --k 10 \\\n      \
    --scene ../shared/data/7scenes-redkitchen --format hloc --out runs/pairs-boxoverlap-10.txt"
)]
pub struct PairsArgs {
    /// Gallery folder to retrieve from (`boxoverlap embed`, box or vector model).
    #[arg(long, conflicts_with = "model", required_unless_present = "model")]
    pub gallery: Option<PathBuf>,
    /// Checkpoint folder: embed the gallery (the frames of --scene, or --images) and the
    /// queries now instead of reading galleries.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// With --model: the gallery is this folder of .jpg/.png images, or the images listed in
    /// this text file (one path per line).
    #[arg(long, requires = "model", conflicts_with = "scene")]
    pub images: Option<PathBuf>,
    /// With --model --scene: only the frames of this split form the gallery.
    #[arg(long, requires_all = ["model", "scene"])]
    pub split: Option<Split>,
    /// Gallery folder of the query images, embedded by the same model [default: the gallery
    /// against itself].
    #[arg(long, conflicts_with_all = ["query_split", "query_images"])]
    pub queries: Option<PathBuf>,
    /// With --model --scene: the frames of this split are the queries.
    #[arg(long, requires_all = ["model", "scene"], conflicts_with = "query_images")]
    pub query_split: Option<Split>,
    /// With --model: the queries are this folder of images, or the images listed in this file.
    #[arg(long, requires = "model")]
    pub query_images: Option<PathBuf>,
    /// Frames per split block (see `overlap --help`).
    #[arg(long, default_value_t = scenes::split::BLOCK, value_parser = crate::ui::count::<usize>("a number of frames per block"))]
    pub split_block: usize,
    /// Gallery images per query.
    #[arg(long, short, default_value_t = 10, value_parser = crate::ui::count::<usize>("a number of images"))]
    pub k: usize,
    /// What to rank by (vector models: symmetric only).
    #[arg(long, default_value_t = RankBy::Symmetric, value_parser = crate::ui::choice::<RankBy>())]
    pub by: RankBy,
    #[arg(long, default_value_t = PairsFormat::Hloc, value_parser = crate::ui::choice::<PairsFormat>())]
    pub format: PairsFormat,
    /// The scene of the frames: their names are written as image paths relative to its
    /// folder; with --model its frames are the images embedded.
    #[arg(long)]
    pub scene: Option<PathBuf>,
    #[arg(long = "scene-format", default_value_t = SceneFormat::Auto, value_parser = crate::ui::choice::<SceneFormat>())]
    pub scene_format: SceneFormat,
    #[command(flatten)]
    pub folder: FolderArgs,
    /// Images per forward pass (with --model).
    #[arg(long, default_value_t = 32, value_parser = crate::ui::whole::<usize>(bounds::IMAGE_BATCH))]
    pub batch: usize,
    /// The pairs file to write.
    #[arg(long, short)]
    pub out: PathBuf,
    /// Measure recall against this ground truth (an `overlap` output folder, or its nso.npy)
    /// and print the table with the reference rows.
    #[arg(long)]
    pub recall_gt: Option<PathBuf>,
    /// Retrieved images per query at which recall is measured.
    #[arg(long, value_delimiter = ',', default_value = "5,10,20", requires = "recall_gt",
          value_parser = crate::ui::count::<usize>("a number of images"))]
    pub recall_at: Vec<usize>,
    /// A query's true best images: NSO_sym at least this.
    #[arg(long, default_value_t = 0.3, requires = "recall_gt", value_parser = crate::ui::real_f32(bounds::OVERLAP))]
    pub recall_threshold: f32,
    /// Also write the recall table as JSON.
    #[arg(long, requires = "recall_gt")]
    pub recall_json: Option<PathBuf>,
    /// Add a reference row to the recall table: the off-the-shelf ImageNet descriptor of
    /// `localize --baselines imagenet` (EfficientNet-Lite0, GeM, cosine), what a user would
    /// retrieve with before training anything. Reads the images of --scene's frames.
    #[arg(long, requires = "recall_gt")]
    pub recall_imagenet: bool,
    /// The weights of --recall-imagenet [default: the project's
    /// .venv/weights/efficientnet-lite0.safetensors, from scripts/setup-libtorch.sh].
    #[arg(long, requires = "recall_imagenet")]
    pub descriptor_weights: Option<PathBuf>,
}

/// The gallery and query embeddings (no queries: the gallery against itself), and the scene
/// they come from.
struct Embedded {
    gallery: Gallery,
    queries: Option<Gallery>,
    scene: Option<Scene>,
}

fn embeddings(args: &PairsArgs) -> Result<Embedded> {
    let options = SceneOptions::with_folder(args.scene_format, &args.folder);
    let scene = args.scene.as_deref().map(|p| crate::data::open_scene_with(p, &options)).transpose()?;
    let read_queries = || args.queries.as_deref().map(Gallery::read).transpose();
    let Some(model) = &args.model else {
        let gallery = args.gallery.as_deref().context("give --gallery or --model")?;
        return Ok(Embedded { gallery: Gallery::read(gallery)?, queries: read_queries()?, scene });
    };
    let (net, config) = crate::data::load_model(model)?;
    let gallery_items = match (&scene, &args.images) {
        (Some(scene), _) => scene.images(args.split, args.split_block),
        (None, Some(images)) => scenes::images::named_by_file(scenes::images::image_folder_or_list(images)?),
        (None, None) => {
            return Err(crate::ui::usage(
                "--model embeds the frames of --scene or the images of --images: give one",
            ))
        }
    };
    if gallery_items.is_empty() {
        bail!("no gallery images to embed");
    }
    let query_items = match (&scene, args.query_split, &args.query_images) {
        (Some(scene), Some(split), _) => Some(scene.images(Some(split), args.split_block)),
        (_, _, Some(images)) => {
            Some(scenes::images::named_by_file(scenes::images::image_folder_or_list(images)?))
        }
        _ => None,
    };
    if query_items.as_ref().is_some_and(Vec::is_empty) {
        bail!("no query images to embed");
    }
    let gallery = crate::data::embed_gallery(&net, &config, model, &gallery_items, args.batch)?;
    let queries = match query_items {
        Some(items) => Some(crate::data::embed_gallery(&net, &config, model, &items, args.batch)?),
        None => read_queries()?,
    };
    Ok(Embedded { gallery, queries, scene })
}

pub fn run(args: &PairsArgs) -> Result<()> {
    atomic::Paths::new()
        .inputs("--gallery", &args.gallery)
        .inputs("--model", &args.model)
        .inputs("--images", &args.images)
        .inputs("--queries", &args.queries)
        .inputs("--query-images", &args.query_images)
        .inputs("--scene", &args.scene)
        .inputs("--recall-gt", &args.recall_gt)
        .inputs("--descriptor-weights", &args.descriptor_weights)
        .output("--out", &args.out)
        .maybe_output("--recall-json", args.recall_json.as_deref())
        .check()?;
    let Embedded { gallery, queries: separate, scene } = embeddings(args)?;
    let queries = separate.as_ref().unwrap_or(&gallery);
    let query_source =
        || args.queries.as_ref().map_or_else(|| "the queries".to_owned(), |p| p.display().to_string());
    if queries.checkpoint() != gallery.checkpoint() {
        bail!(
            "{} were embedded by checkpoint {} and the gallery by {}: embed both with the same model",
            query_source(),
            queries.checkpoint(),
            gallery.checkpoint()
        );
    }
    if gallery.kind() == EmbeddingKind::Vector && args.by != RankBy::Symmetric {
        bail!(
            "--by {}: a vector model has one symmetric score, max(0, 1 − ‖f_q − f_g‖); enclosure and \
             concentration need a box model (use --by symmetric)",
            args.by
        );
    }
    let exclude_same = separate.is_none();
    // Recall may look deeper than the pairs written.
    let depth =
        args.k.max(args.recall_gt.as_ref().map_or(0, |_| args.recall_at.iter().copied().max().unwrap_or(0)));
    let hits = gallery.top_k_each(queries, depth, args.by.into(), exclude_same)?;
    let pairs = report::query::retrieval_pairs((queries, &gallery), &hits, args.k, scene.as_ref());
    // Recall is measured (and the ground truth checked) before anything is written.
    let recall = match &args.recall_gt {
        Some(gt) => {
            let label = format!(
                "{} model ({}), by {}",
                gallery.kind().name(),
                args.model
                    .as_ref()
                    .map_or_else(|| gallery.created_by().to_owned(), |m| m.display().to_string()),
                args.by
            );
            let retrieved: Vec<Vec<usize>> =
                hits.iter().map(|h| h.iter().map(|h: &Hit| h.index).collect()).collect();
            let sets = RecallSets { gallery: &gallery, queries, exclude_same, scene: scene.as_ref() };
            Some(recall::measure(args, gt, &sets, &label, retrieved)?)
        }
        None => None,
    };
    write_retrieval_pairs(&args.out, &pairs, args.format)?;
    println!(
        "{}: {} pairs ({} queries × up to {} of {} gallery images, {} model, by {})",
        args.out.display(),
        pairs.len(),
        queries.len(),
        args.k,
        gallery.len(),
        gallery.kind().name(),
        args.by
    );
    if let Some(table) = recall {
        recall::print(args, &table)?;
    }
    Ok(())
}
