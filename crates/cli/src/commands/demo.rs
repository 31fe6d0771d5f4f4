//! `boxoverlap demo`: the whole pipeline on the built-in synthetic scene.

use std::path::PathBuf;

use anyhow::Result;

#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Working folder.
    #[arg(long, short, default_value = "runs/demo")]
    pub out: PathBuf,
}

pub fn run(_args: &Args) -> Result<()> {
    anyhow::bail!("demo: being wired up")
}
