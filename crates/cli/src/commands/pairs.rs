//! `boxoverlap pairs`: retrieval pairs from box galleries, in the files hloc and kapture read.

use std::path::PathBuf;

use anyhow::{bail, Result};
use boxes::{Gallery, Ranking};
use scenes::retrieval::{write_retrieval_pairs, PairsFormat, RetrievalPair};

use crate::commands::embed::RankArg;
use crate::data::SceneFormat;

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum FormatArg {
    /// hloc's pairs file: `name0 name1` per line (localization and SfM pair selection).
    Hloc,
    /// kapture's pairsfile: `# kapture format: 1.1` header, `query, map, score` rows.
    Kapture,
    /// CSV: query, gallery, rank, score, enclosure, concentration.
    Csv,
}

#[derive(Debug, Clone, clap::Args)]
#[command(
    after_long_help = "For each query image, the K gallery images with the highest box score, best first: \
    `symmetric` = ½(enclosure + concentration) (retrieval for localization), `enclosure` = NBO(q→g), \
    `concentration` = NBO(g→q). Without --queries every gallery image is a query against the others \
    (pairs for structure from motion). Scores are hard-box NBOs from the exact top-k index.\n\n\
    Names are the gallery's (file names for `embed --images`, frame names for `embed --scene`); with \
    --scene, frame names become their image paths relative to the scene folder, which is the image root \
    hloc is then given.\n\n\
    Example:\n  boxoverlap embed --model runs/box/best --scene ../shared/data/7scenes-redkitchen --split train --out runs/gallery-train\n  \
    boxoverlap embed --model runs/box/best --scene ../shared/data/7scenes-redkitchen --split test --out runs/gallery-test\n  \
    boxoverlap pairs --gallery runs/gallery-train --queries runs/gallery-test --k 10 \\\n      --scene ../shared/data/7scenes-redkitchen --format hloc --out runs/pairs-boxoverlap-10.txt"
)]
pub struct PairsArgs {
    /// Gallery folder to retrieve from (`boxoverlap embed` with a box model).
    #[arg(long)]
    pub gallery: PathBuf,
    /// Gallery folder of the query images, embedded by the same model [default: the gallery
    /// against itself].
    #[arg(long)]
    pub queries: Option<PathBuf>,
    /// Gallery images per query.
    #[arg(long, short, default_value_t = 10, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
    pub k: usize,
    /// What to rank by.
    #[arg(long, value_enum, default_value_t = RankArg::Symmetric)]
    pub by: RankArg,
    #[arg(long, value_enum, default_value_t = FormatArg::Hloc)]
    pub format: FormatArg,
    /// Write each frame name of this scene as its image path relative to the scene folder.
    #[arg(long)]
    pub scene: Option<PathBuf>,
    #[arg(long = "scene-format", value_enum, default_value_t = SceneFormat::Auto)]
    pub scene_format: SceneFormat,
    /// The pairs file to write.
    #[arg(long, short)]
    pub out: PathBuf,
}

pub fn run(args: &PairsArgs) -> Result<()> {
    let gallery = Gallery::read(&args.gallery)?;
    let separate = args.queries.as_deref().map(Gallery::read).transpose()?;
    let queries = separate.as_ref().unwrap_or(&gallery);
    if queries.checkpoint() != gallery.checkpoint() {
        bail!(
            "{} was embedded by checkpoint {} and {} by {}: embed both with the same model",
            args.queries.as_ref().map_or(args.gallery.display(), |p| p.display()),
            queries.checkpoint(),
            args.gallery.display(),
            gallery.checkpoint()
        );
    }
    let ranking = match args.by {
        RankArg::Enclosure => Ranking::Enclosure,
        RankArg::Concentration => Ranking::Concentration,
        RankArg::Symmetric => Ranking::Symmetric,
    };
    let boxes: Vec<_> = (0..queries.len()).map(|i| queries.box_at(i)).collect::<boxes::Result<_>>()?;
    let hits = gallery.index()?.top_k_each(&boxes, args.k, ranking, args.queries.is_none())?;
    let renamed: Option<std::collections::HashMap<String, String>> = match &args.scene {
        Some(path) => {
            let scene = crate::data::open_scene(path, args.scene_format)?;
            Some(
                scene
                    .frames
                    .iter()
                    .map(|f| {
                        let relative = f.image.strip_prefix(&scene.root).unwrap_or(&f.image);
                        (f.name.clone(), relative.to_string_lossy().into_owned())
                    })
                    .collect(),
            )
        }
        None => None,
    };
    let name = |n: &str| renamed.as_ref().and_then(|m| m.get(n).cloned()).unwrap_or_else(|| n.to_owned());
    let mut pairs = Vec::new();
    for (q, hits) in hits.iter().enumerate() {
        for (rank, h) in hits.iter().enumerate() {
            pairs.push(RetrievalPair {
                query: name(&queries.names()[q]),
                gallery: name(&gallery.names()[h.index]),
                rank: rank as u32 + 1,
                score: h.score,
                enclosure: h.enclosure,
                concentration: h.concentration,
            });
        }
    }
    let format = match args.format {
        FormatArg::Hloc => PairsFormat::Hloc,
        FormatArg::Kapture => PairsFormat::Kapture,
        FormatArg::Csv => PairsFormat::Csv,
    };
    write_retrieval_pairs(&args.out, &pairs, format)?;
    println!(
        "{}: {} pairs ({} queries × up to {} of {} gallery images, by {:?})",
        args.out.display(),
        pairs.len(),
        queries.len(),
        args.k,
        gallery.len(),
        args.by
    );
    Ok(())
}
