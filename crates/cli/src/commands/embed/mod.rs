//! `boxoverlap embed`, `query` and `scale`: what a user does with a trained model.

mod query;
mod scale;

use std::path::PathBuf;

use anyhow::{bail, Result};
use scenes::readers::SceneFormat;

use crate::data::{FolderArgs, SceneOptions};

pub use query::{query, QueryArgs};
pub use scale::{scale, ScaleArgs};

#[derive(Debug, Clone, clap::Args)]
#[command(
    after_long_help = "Image sources (one of): a scene (--scene, any layout `overlap` reads, optionally \
    one --split), a folder of .jpg/.png images (--images), or a text file with one image path per line (--list). \
    Names in the gallery are the scene's frame names or the file names.\n\n\
    The gallery (gallery.json + gallery.safetensors, see docs/src/using-boxes.md) records the checkpoint's identity; \
    embedding into an existing gallery appends the images it does not hold yet, embeds again those whose \
    file changed since (the gallery records each file's size and content hash), and refuses a gallery \
    made by another checkpoint.\n\n\
    Example:\n  boxoverlap embed --model runs/box/best --scene ../shared/data/7scenes-redkitchen --split train --out runs/gallery"
)]
pub struct EmbedArgs {
    /// Checkpoint folder.
    #[arg(long)]
    pub model: PathBuf,
    /// Scene whose frames to embed.
    #[arg(long, conflicts_with_all = ["images", "list"])]
    pub scene: Option<PathBuf>,
    #[arg(long, default_value_t = SceneFormat::Auto, value_parser = crate::ui::choice::<SceneFormat>())]
    pub format: SceneFormat,
    #[command(flatten)]
    pub folder: FolderArgs,
    /// Only this split of the scene (frame blocks of 50; see `overlap --help`).
    #[arg(long, requires = "scene")]
    pub split: Option<scenes::Split>,
    /// Frames per split block.
    #[arg(long, default_value_t = scenes::split::BLOCK, value_parser = crate::ui::count::<usize>("a number of frames per block"))]
    pub split_block: usize,
    /// A folder of images.
    #[arg(long, conflicts_with = "list")]
    pub images: Option<PathBuf>,
    /// A file listing image paths, one per line.
    #[arg(long)]
    pub list: Option<PathBuf>,
    /// Gallery folder (created, or appended to).
    #[arg(long, short)]
    pub out: PathBuf,
    /// Images per forward pass.
    #[arg(long, default_value_t = 32, value_parser = crate::ui::whole::<usize>(bounds::IMAGE_BATCH))]
    pub batch: usize,
}

/// (name, path) of each image to embed.
type NamedImages = Vec<(String, PathBuf)>;

/// The images to embed, and the fingerprint of the scene they are frames of.
fn sources(args: &EmbedArgs) -> Result<(NamedImages, Option<String>)> {
    if let Some(scene) = &args.scene {
        let scene =
            crate::data::open_scene_with(scene, &SceneOptions::with_folder(args.format, &args.folder))?;
        return Ok((scene.images(args.split, args.split_block), Some(scene.fingerprint())));
    }
    let paths = match (&args.images, &args.list) {
        (Some(dir), _) => scenes::images::image_files(dir)?,
        (None, Some(list)) => scenes::images::image_folder_or_list(list)?,
        (None, None) => bail!("give the images to embed: --scene, --images or --list"),
    };
    Ok((scenes::images::named_by_file(paths), None))
}

pub fn embed(args: &EmbedArgs) -> Result<()> {
    atomic::Paths::new()
        .input("--model", &args.model)
        .inputs("--scene", &args.scene)
        .inputs("--images", &args.images)
        .inputs("--list", &args.list)
        .output("--out", &args.out)
        .check()?;
    let _out = atomic::OutputFolder::lock(&args.out)?;
    let (net, config) = crate::data::load_model(&args.model)?;
    let (items, scene_fingerprint) = sources(args)?;
    if items.is_empty() {
        bail!("no images to embed");
    }
    let update = crate::data::embed_into(
        &args.out,
        (&net, &config, &args.model),
        items,
        scene_fingerprint,
        args.batch,
    )?;
    if let Some(note) = report::query::unstamped(&update, &args.out) {
        eprintln!("{note}");
    }
    println!("{}", report::query::embedded(&update, &args.out));
    Ok(())
}
