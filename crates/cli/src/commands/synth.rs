//! `boxoverlap synth`: render the synthetic scene.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Result;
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
    #[arg(long, default_value_t = 0, value_parser = ui::whole::<u64>(bounds::SEED))]
    pub seed: u64,
    /// Frames in the sequence (blocks of 50 follow the train/val/test split rule).
    #[arg(long, default_value_t = 300, value_parser = ui::whole::<usize>(FRAMES))]
    pub frames: usize,
    /// Image width; the focal length scales with it (585 px at 640).
    #[arg(long, default_value_t = 640, value_parser = ui::whole::<u32>(SIDE))]
    pub width: u32,
    /// Image height.
    #[arg(long, default_value_t = 480, value_parser = ui::whole::<u32>(SIDE))]
    pub height: u32,
    /// Colour rays per pixel along each axis (anti-aliasing).
    #[arg(long, default_value_t = 2, value_parser = ui::whole::<u32>(SUPERSAMPLING))]
    pub supersampling: u32,
    /// Rooms side by side along x (seeds seed, seed+1, …; 1 m apart), the frames split evenly
    /// between them: one long trajectory whose rooms share no surface, as in a building-sized
    /// data set.
    #[arg(long, default_value_t = 1, value_parser = ui::count::<usize>("a number of rooms"))]
    pub rooms: usize,
    /// Sensor noise on the written depth.
    #[arg(long, default_value_t = DepthNoise::None, value_parser = ui::choice::<DepthNoise>())]
    pub depth_noise: DepthNoise,
}

/// A rendered sequence is held in memory while it is written: a million frames at most.
const FRAMES: bounds::Whole = bounds::Whole::new("a number of frames", 1, 1_000_000);
/// Image sides the renderer takes (8 px at least, for its texture and trajectory rules).
const SIDE: bounds::Whole = bounds::Whole::new("an image side in pixels", 8, 8192);
const SUPERSAMPLING: bounds::Whole = bounds::Whole::new("a number of rays per pixel side", 1, 8);
/// Rendered samples per frame (width × height × supersampling²): 4,096² at most, about
/// 1 GB of render buffers per thread.
const MAX_SAMPLES: u64 = 1 << 24;

impl Args {
    pub fn config(&self) -> SynthConfig {
        SynthConfig {
            seed: self.seed,
            frames: self.frames,
            supersampling: self.supersampling,
            depth_noise: self.depth_noise,
            ..SynthConfig::default().with_size(self.width, self.height)
        }
    }
}

pub fn run(args: &Args) -> Result<()> {
    let samples = u64::from(args.width) * u64::from(args.height) * u64::from(args.supersampling).pow(2);
    if samples > MAX_SAMPLES {
        return Err(ui::usage(format!(
            "--width {} --height {} --supersampling {} renders {samples} samples per frame, above the {MAX_SAMPLES} \
             this renderer holds at once: a smaller image or less supersampling",
            args.width, args.height, args.supersampling
        )));
    }
    if args.rooms > args.frames {
        return Err(ui::usage(format!(
            "--rooms must be between 1 and --frames ({}), got {}",
            args.frames, args.rooms
        )));
    }
    let _out = atomic::OutputFolder::lock(&args.out)?;
    let started = Instant::now();
    let rooms = SyntheticScene::rooms(&args.config(), args.rooms);
    let cameras: Vec<_> = rooms.iter().flat_map(|r| r.cameras()).collect();
    let bar = ui::progress(cameras.len() as u64, "rendering");
    write_rooms(&rooms, 1.0, &args.out, &|_| bar.inc(1))?;
    bar.finish_and_clear();
    println!("{}", report::ground_truth::frame_kinds(cameras.iter().copied()));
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
