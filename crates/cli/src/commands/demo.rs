//! `boxoverlap demo`: the whole pipeline on the built-in synthetic scene — render it,
//! compute its ground-truth overlaps, and summarise them with a table and pictures.

use std::path::PathBuf;

use anyhow::Result;
use scenes::synth::FrameKind;

use super::overlap::{self, Count, Weighting};
use super::synth;
use crate::ui;

#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Working folder: OUT/scene (the rendered frames) and OUT/overlap (the ground truth).
    #[arg(long, short, default_value = "runs/demo")]
    pub out: PathBuf,
    /// Frames to render (blocks of 50 follow the train/val/test split rule).
    #[arg(long, default_value_t = 150)]
    pub frames: usize,
    /// Image width (height is ¾ of it).
    #[arg(long, default_value_t = 320)]
    pub width: u32,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

pub fn run(args: &Args) -> Result<()> {
    let scene_dir = args.out.join("scene");
    println!("1/2 rendering {} synthetic frames into {}", args.frames, scene_dir.display());
    let synth_args = synth::Args {
        out: scene_dir.clone(),
        seed: args.seed,
        frames: args.frames,
        width: args.width,
        height: args.width * 3 / 4,
        supersampling: 2,
    };
    synth::run(&synth_args)?;

    println!("\n2/2 ground-truth overlap of every pair");
    let overlap_args = overlap::Args {
        scene: Some(scene_dir.clone()),
        format: crate::data::SceneFormat::Folder,
        split: None,
        limit: None,
        pairs: Count::All,
        points: 5000,
        all_points: false,
        target_points: None,
        radius: 0.05,
        weighting: Weighting::Cos01,
        seed: args.seed,
        frustum_far: 4.0,
        out: args.out.join("overlap"),
        checkpoint_every: 4000,
    };
    overlap::run(&overlap_args)?;
    relation_table(&synth_args, &overlap_args.out)?;
    println!(
        "\npictures: {} (NSO matrix, row = source frame), {} (histogram)",
        overlap_args.out.join("nso.png").display(),
        overlap_args.out.join("nso_hist.svg").display()
    );
    Ok(())
}

/// For each kind of derived view, the mean NSO from the parent to the view and back: the
/// asymmetry the box embedding has to learn (a zoom-in covers little of its parent, its
/// parent covers all of it).
fn relation_table(synth: &synth::Args, overlap_dir: &std::path::Path) -> Result<()> {
    let scene = scenes::synth::SyntheticScene::generate(&synth.config());
    let matrix = scenes::pairs::OverlapMatrix::read(&overlap_dir.join("nso.npy"))?;
    let mut table = ui::table(["derived view", "count", "NSO(parent→view)", "NSO(view→parent)"]);
    for label in &FrameKind::LABELS[1..] {
        let pairs: Vec<(f32, f32)> = scene
            .cameras()
            .iter()
            .filter(|c| c.kind.label() == *label)
            .filter_map(|c| c.kind.parent().map(|p| (matrix.get(p, c.index), matrix.get(c.index, p))))
            .collect();
        if pairs.is_empty() {
            continue;
        }
        let mean = |f: fn(&(f32, f32)) -> f32| pairs.iter().map(f).sum::<f32>() / pairs.len() as f32;
        table.add_row([
            label.replace('_', "-"),
            pairs.len().to_string(),
            format!("{:.3}", mean(|p| p.0)),
            format!("{:.3}", mean(|p| p.1)),
        ]);
    }
    println!("{table}");
    Ok(())
}
