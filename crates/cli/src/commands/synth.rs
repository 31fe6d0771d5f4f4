//! `boxoverlap synth`: render the synthetic scene.

use std::path::PathBuf;

use anyhow::Result;

#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Output folder (frames go to OUT/data in the redkitchen layout).
    #[arg(long, short)]
    pub out: PathBuf,
}

pub fn run(_args: &Args) -> Result<()> {
    anyhow::bail!("synth: being wired up")
}
