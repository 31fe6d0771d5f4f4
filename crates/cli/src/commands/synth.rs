//! `boxoverlap synth`: render the synthetic scene.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Result};
use scenes::synth::{write_rooms, DepthNoise, SynthConfig, SyntheticScene};

use crate::ui;

#[derive(Debug, Clone, clap::Args)]
#[command(after_long_help = "Writes OUT/data/frame-NNNNNN.{color.png,depth.png,pose.txt}, \
    OUT/data/camera-intrinsics.txt (the 7scenes-redkitchen layout, so every command that reads \
    that data reads this) and OUT/synth.json (the config and, per frame, how it was made: \
    trajectory, zoom_in, zoom_out, near_duplicate, crop_out, oblique or unrelated, with its \
    parent frame). The same seed gives byte-identical files.\n\n\
    Example:\n  boxoverlap synth --out runs/synth --frames 300\n  boxoverlap overlap runs/synth --out runs/synth-gt")]
pub struct Args {
    /// Output folder.
    #[arg(long, short)]
    pub out: PathBuf,
    /// Seed of the room, its textures and the cameras.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Frames in the sequence (blocks of 50 follow the train/val/test split rule).
    #[arg(long, default_value_t = 300)]
    pub frames: usize,
    /// Image width; the focal length scales with it (585 px at 640).
    #[arg(long, default_value_t = 640)]
    pub width: u32,
    /// Image height.
    #[arg(long, default_value_t = 480)]
    pub height: u32,
    /// Colour rays per pixel along each axis (anti-aliasing).
    #[arg(long, default_value_t = 2)]
    pub supersampling: u32,
    /// Rooms side by side along x (seeds seed, seed+1, …; 1 m apart), the frames split evenly
    /// between them: one long trajectory whose rooms share no surface, as in a building-sized
    /// data set.
    #[arg(long, default_value_t = 1)]
    pub rooms: usize,
    /// Sensor noise on the written depth: none (exact), kinect (Kinect v1: axial noise growing
    /// with depth², disparity quantisation, dropouts at edges) or realsense (active stereo).
    #[arg(long, value_enum, default_value_t = NoiseArg::None)]
    pub depth_noise: NoiseArg,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum NoiseArg {
    None,
    Kinect,
    Realsense,
}

impl From<NoiseArg> for DepthNoise {
    fn from(n: NoiseArg) -> Self {
        match n {
            NoiseArg::None => Self::None,
            NoiseArg::Kinect => Self::Kinect,
            NoiseArg::Realsense => Self::Realsense,
        }
    }
}

impl Args {
    pub fn config(&self) -> SynthConfig {
        SynthConfig {
            seed: self.seed,
            frames: self.frames,
            supersampling: self.supersampling,
            depth_noise: self.depth_noise.into(),
            ..SynthConfig::default().with_size(self.width, self.height)
        }
    }
}

pub fn run(args: &Args) -> Result<()> {
    if args.frames == 0 || args.width < 8 || args.height < 8 || args.supersampling == 0 {
        bail!("need at least 1 frame, an image of at least 8×8 pixels and supersampling ≥ 1");
    }
    if args.rooms == 0 || args.rooms > args.frames {
        bail!("--rooms must be between 1 and --frames ({}), got {}", args.frames, args.rooms);
    }
    let started = Instant::now();
    let config = args.config();
    let rooms: Vec<SyntheticScene> = (0..args.rooms)
        .map(|r| {
            let frames = args.frames / args.rooms + usize::from(r < args.frames % args.rooms);
            SyntheticScene::generate(&SynthConfig { seed: args.seed + r as u64, frames, ..config })
        })
        .collect();
    let cameras: Vec<_> = rooms.iter().flat_map(|r| r.cameras()).collect();
    let bar = ui::progress(cameras.len() as u64, "rendering");
    write_rooms(&rooms, 1.0, &args.out, &|_| bar.inc(1))?;
    bar.finish_and_clear();
    let mut table = ui::table(["kind", "frames"]);
    for label in scenes::synth::FrameKind::LABELS {
        let n = cameras.iter().filter(|c| c.kind.label() == label).count();
        table.add_row([label.to_owned(), n.to_string()]);
    }
    println!("{table}");
    println!(
        "{} frames of {}×{} in {} room(s), {:.1} s → {}",
        cameras.len(),
        args.width,
        args.height,
        args.rooms,
        started.elapsed().as_secs_f64(),
        args.out.join("data").display()
    );
    Ok(())
}
