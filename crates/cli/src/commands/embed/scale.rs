//! `boxoverlap scale`: the relative scale of two images from their boxes.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use boxes::ScalePolicy;

#[derive(Debug, Clone, clap::Args)]
#[command(
    after_long_help = "s = sqrt((N_b/N_a) · NBO(b→a)/NBO(a→b)) makes the shared surface as large in A as in B \
    (N = pixel counts). By default only downsampling is used, as in the released code: if A would have to grow, \
    B shrinks by 1/s instead.\n\n\
    Example:\n  boxoverlap scale --model runs/box/best a.jpg b.jpg"
)]
pub struct ScaleArgs {
    pub a: PathBuf,
    pub b: PathBuf,
    #[arg(long)]
    pub model: PathBuf,
    /// Allow upsampling A (apply s to A, leave B).
    #[arg(long)]
    pub allow_upsampling: bool,
}

pub fn scale(args: &ScaleArgs) -> Result<()> {
    let (net, _) = crate::data::load_model(&args.model)?;
    let (a, b) = (model::infer::embed_box(&net, &args.a)?, model::infer::embed_box(&net, &args.b)?);
    let (ab, ba) = (boxes::hard_nbo(&a, &b)?, boxes::hard_nbo(&b, &a)?);
    let pixels = |p: &Path| -> Result<u64> {
        let (w, h) = image::image_dimensions(p)
            .with_context(|| format!("{}: cannot read the image size", p.display()))?;
        Ok(u64::from(w) * u64::from(h))
    };
    let policy = if args.allow_upsampling { ScalePolicy::ScaleFirst } else { ScalePolicy::DownsampleOnly };
    let pixels = (pixels(&args.a)?, pixels(&args.b)?);
    println!("{}", report::query::pair_scale((ab, ba), pixels, policy));
    Ok(())
}
