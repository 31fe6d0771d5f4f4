//! `boxoverlap bench`: speed against baselines measured in the same run, on the same input.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use geometry::{
    directed_overlap, pair_overlap, BruteForce, CloudOptions, KdTree, NsoParams, PairOverlap, PixelIndex,
    PointSampling, SurfaceCloud, VoxelGrid,
};

use crate::data::{open_scene_with, SceneOptions};
use crate::ui;

/// Repetitions of a benchmark: a benchmark of a thousand rounds is a mistake, not a wish.
const SHORT_COUNT: bounds::Whole = bounds::Whole::new("a count", 1, 1000);

#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub what: Bench,
}

#[derive(Debug, Clone, clap::Subcommand)]
pub enum Bench {
    /// NSO per pair: k-d tree and voxel grid at 5,000 points and at full resolution, against
    /// the released generator's brute-force distance matrix.
    Overlap(OverlapArgs),
    /// Top-k gallery queries: flat scan vs filtered scan vs box tree, on random galleries.
    Query(QueryArgs),
    /// Training throughput (images/s) of the Rust trainer against PyTorch (from .venv) on the
    /// same backbone, input, batch, loss and optimizer, measured one after the other.
    Train(TrainBenchArgs),
}

#[derive(Debug, Clone, clap::Args)]
pub struct TrainBenchArgs {
    #[arg(long, default_value = "resnet18")]
    pub backbone: model::BackboneKind,
    /// Input HxW.
    #[arg(long, default_value = "128x160", value_parser = ui::input_size)]
    pub input: [i64; 2],
    #[arg(long, default_value_t = 32, value_parser = ui::whole::<usize>(bounds::Whole::new("a number of images", 2, 1024)))]
    pub batch: usize,
    #[arg(long, default_value_t = 32, value_parser = ui::whole::<i64>(bounds::DIMENSION))]
    pub dim: i64,
    /// Timed steps per side.
    #[arg(long, default_value_t = 10, value_parser = ui::whole::<usize>(SHORT_COUNT.named("a number of steps")))]
    pub steps: usize,
    /// Untimed steps first (allocator and kernel warm-up).
    #[arg(long, default_value_t = 2, value_parser = ui::whole::<usize>(SHORT_COUNT.named("a number of steps").with_lo(0)))]
    pub warmup: usize,
    /// Threads for both sides [default: all cores].
    #[arg(long, value_parser = ui::whole::<i32>(bounds::THREADS))]
    pub threads: Option<i32>,
    /// Python with torch [default: the project's .venv/bin/python].
    #[arg(long)]
    pub python: Option<PathBuf>,
    /// Rounds: each times PyTorch then Rust; the table reports the median of each.
    #[arg(long, default_value_t = 3, value_parser = ui::whole::<usize>(SHORT_COUNT.named("a number of rounds")))]
    pub rounds: usize,
}

#[derive(Debug, Clone, clap::Args)]
pub struct QueryArgs {
    /// Gallery sizes (random boxes).
    #[arg(long, value_delimiter = ',', default_values_t = [10_000usize, 100_000, 1_000_000], value_parser = ui::whole::<usize>(bounds::Whole::new("a gallery size", 1, 100_000_000)))]
    pub sizes: Vec<usize>,
    /// Box dimension D.
    #[arg(long, default_value_t = 32, value_parser = ui::whole::<usize>(bounds::DIMENSION))]
    pub dim: usize,
    /// Results per query (ranked by enclosure).
    #[arg(long, default_value_t = 10, value_parser = ui::whole::<usize>(bounds::Whole::new("a number of images", 1, 100_000)))]
    pub k: usize,
    /// Queries timed per strategy; the time is their mean.
    #[arg(long, default_value_t = 20, value_parser = ui::whole::<usize>(SHORT_COUNT.named("a number of queries")))]
    pub queries: usize,
    /// Places the gallery covers (clusters of related boxes); 1 is the worst case for
    /// pruning, where every box is near every query.
    #[arg(long, default_value_t = 16, value_parser = ui::whole::<u64>(bounds::Whole::new("a number of places", 1, 1_000_000)))]
    pub places: u64,
}

#[derive(Debug, Clone, clap::Args)]
pub struct OverlapArgs {
    /// Scene folder [default: ../shared/data/7scenes-redkitchen].
    pub scene: Option<PathBuf>,
    #[command(flatten)]
    pub scene_options: SceneOptions,
    /// Frame pairs to time (frames i and i + 7, spread over the sequence).
    #[arg(long, default_value_t = 8, value_parser = ui::whole::<usize>(SHORT_COUNT.named("a number of pairs")))]
    pub pairs: usize,
    /// Pairs for the slow brute-force baseline (it takes tens of ms each).
    #[arg(long, default_value_t = 3, value_parser = ui::whole::<usize>(SHORT_COUNT.named("a number of pairs")))]
    pub brute_pairs: usize,
    #[arg(long, default_value_t = 5000, value_parser = ui::whole::<usize>(bounds::Whole::new("a number of points", 1, 1_000_000)))]
    pub points: usize,
    /// Python with SciPy for the cKDTree baseline [default: the project's .venv/bin/python];
    /// the row is skipped when it has no SciPy.
    #[arg(long)]
    pub python: Option<PathBuf>,
}

pub fn run(args: &Args) -> Result<()> {
    match &args.what {
        Bench::Overlap(a) => overlap(a),
        Bench::Query(a) => query(a),
        Bench::Train(a) => train(a),
    }
}

/// The SciPy reference of the full-resolution rows, run by the virtualenv's Python.
const SCIPY_OVERLAP: &str = include_str!("../../benchmarks/bench_overlap.py");

/// SciPy's timing of the same pairs: mean ms per pair and, per pair, its hits both ways.
struct SciPyRun {
    ms: f64,
    hits: Vec<[u64; 2]>,
}

fn scipy_baseline(
    pairs: &[(SurfaceCloud, SurfaceCloud)],
    radius: f32,
    workers: usize,
    python: Option<&std::path::Path>,
) -> Result<SciPyRun> {
    let python = match python {
        Some(p) => p.to_owned(),
        None => crate::data::project_venv_python()?,
    };
    let dir = tempfile::tempdir().context("temporary folder")?;
    let write = |name: String, values: &[geometry::Point3]| {
        let bytes: Vec<u8> = values.iter().flatten().flat_map(|v| v.to_le_bytes()).collect();
        std::fs::write(dir.path().join(name), bytes)
    };
    for (k, (a, b)) in pairs.iter().enumerate() {
        for (side, cloud) in [("a", a), ("b", b)] {
            write(format!("{k}-{side}-points.f32"), &cloud.points)?;
            write(format!("{k}-{side}-normals.f32"), &cloud.normals)?;
        }
    }
    let script = dir.path().join("bench_overlap.py");
    std::fs::write(&script, SCIPY_OVERLAP)?;
    let out = std::process::Command::new(&python)
        .arg(&script)
        .arg(dir.path())
        .args([pairs.len().to_string(), radius.to_string(), workers.to_string()])
        .output()
        .with_context(|| format!("running {}", python.display()))?;
    let text = String::from_utf8_lossy(&out.stdout);
    let rows: Vec<(f64, [u64; 2])> = text
        .lines()
        .filter_map(|l| {
            let f: Vec<&str> = l.strip_prefix("pair ")?.split_whitespace().collect();
            Some((f.get(1)?.parse().ok()?, [f.get(2)?.parse().ok()?, f.get(3)?.parse().ok()?]))
        })
        .collect();
    if !out.status.success() || rows.len() != pairs.len() {
        let err = String::from_utf8_lossy(&out.stderr);
        anyhow::bail!("{} failed: {}", python.display(), err.lines().last().unwrap_or("no output"));
    }
    Ok(SciPyRun {
        ms: rows.iter().map(|r| r.0).sum::<f64>() / rows.len() as f64,
        hits: rows.into_iter().map(|r| r.1).collect(),
    })
}

/// The PyTorch reference, run by the virtualenv's Python.
const PYTORCH_TRAIN: &str = include_str!("../../benchmarks/bench_train.py");

fn train(args: &TrainBenchArgs) -> Result<()> {
    use model::net::{HeadKind, NetConfig, OverlapNet};
    let threads =
        args.threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get() as i32));
    tch::set_num_threads(threads);
    let python = match &args.python {
        Some(p) => p.clone(),
        None => crate::data::project_venv_python()?,
    };
    let script = tempfile::Builder::new().suffix(".py").tempfile().context("temporary script")?;
    std::fs::write(script.path(), PYTORCH_TRAIN)?;
    let [h, w] = args.input;
    let config = NetConfig::new(
        args.backbone,
        HeadKind::Box { volume: model::BoxVolume::default() },
        args.dim,
        args.input,
    );
    let b = args.batch as i64;
    let pixels = tch::Tensor::rand([b, 3, h, w], tch::kind::FLOAT_CPU);
    let truth = tch::Tensor::rand([b, b], tch::kind::FLOAT_CPU);
    // Per round and side: images/s and the mean milliseconds per step of each phase.
    type Round = (f64, [f64; 4]);
    let (mut rust, mut torch): (Vec<Round>, Vec<Round>) = (Vec::new(), Vec::new());
    for round in 0..args.rounds {
        // PyTorch as its users run it: without the allocator settings this process was
        // started with for the Rust trainer's sake (as `train` runs), but with a user's own.
        let mut command = std::process::Command::new(&python);
        if crate::allocator::kept_by_rerun() {
            for (name, _) in crate::allocator::KEEP_MEMORY {
                command.env_remove(name);
            }
            command.env_remove(crate::allocator::OPT_OUT);
        }
        let out = command
            .arg(script.path())
            .args([args.backbone.name().to_owned(), h.to_string(), w.to_string(), args.batch.to_string()])
            .args([
                args.steps.to_string(),
                args.warmup.to_string(),
                threads.to_string(),
                args.dim.to_string(),
            ])
            .output()
            .with_context(|| format!("running {}", python.display()))?;
        let text = String::from_utf8_lossy(&out.stdout);
        let failed = || format!("PyTorch run failed: {}", String::from_utf8_lossy(&out.stderr));
        let rate: f64 = text
            .lines()
            .find_map(|l| l.strip_prefix("images_per_s "))
            .and_then(|v| v.trim().parse().ok())
            .with_context(failed)?;
        let phases: Vec<f64> = text
            .lines()
            .find_map(|l| l.strip_prefix("phases_ms "))
            .map(|v| v.split_whitespace().filter_map(|p| p.parse().ok()).collect())
            .unwrap_or_default();
        let phases: [f64; 4] = phases.try_into().ok().with_context(failed)?;
        torch.push((rate, phases));
        // A fresh network and optimizer every round, as the PyTorch side builds them.
        tch::manual_seed(0);
        let net = OverlapNet::new(config.clone(), tch::Device::Cpu)?;
        let mut adam = model::optim::Adam::new(&net.vs, model::optim::AdamConfig::default());
        for _ in 0..args.warmup {
            model::train::train_step(&net, &mut adam, &pixels, &truth, 0.0, None, 1e-4);
        }
        let start = Instant::now();
        let mut phases = [0.0; 4];
        for _ in 0..args.steps {
            let t = model::train::train_step(&net, &mut adam, &pixels, &truth, 0.0, None, 1e-4).times;
            for (sum, seconds) in phases.iter_mut().zip([t.forward, t.loss, t.backward, t.optimizer]) {
                *sum += 1000.0 * seconds / args.steps as f64;
            }
        }
        rust.push(((args.batch * args.steps) as f64 / start.elapsed().as_secs_f64(), phases));
        eprintln!(
            "round {}: PyTorch {:.1} img/s, boxoverlap {:.1} img/s",
            round + 1,
            torch[round].0,
            rust[round].0
        );
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (r, t) = (median(rust.iter().map(|x| x.0).collect()), median(torch.iter().map(|x| x.0).collect()));
    let mut table = ui::table(["trainer", "backbone", "input", "batch", "threads", "images/s", "ratio"]);
    let input = format!("{h}×{w}");
    table.add_row(vec![
        "PyTorch 2.15 (baseline)".into(),
        args.backbone.to_string(),
        input.clone(),
        args.batch.to_string(),
        threads.to_string(),
        format!("{t:.1}"),
        "1.00".into(),
    ]);
    table.add_row(vec![
        "boxoverlap (tch)".into(),
        args.backbone.to_string(),
        input,
        args.batch.to_string(),
        threads.to_string(),
        format!("{r:.1}"),
        format!("{:.2}", r / t),
    ]);
    println!("{table}");
    // Where the difference is: the same phases timed on both sides (medians over rounds).
    let mut phases =
        ui::table(["phase (ms per step, median)", "PyTorch", "boxoverlap", "boxoverlap − PyTorch"]);
    let names = ["forward", "loss", "backward", "optimizer (zero_grad + Adam)"];
    let (mut rust_total, mut torch_total) = (0.0, 0.0);
    for (k, name) in names.iter().enumerate() {
        let rust_ms = median(rust.iter().map(|x| x.1[k]).collect());
        let torch_ms = median(torch.iter().map(|x| x.1[k]).collect());
        rust_total += rust_ms;
        torch_total += torch_ms;
        phases.add_row(vec![
            (*name).into(),
            format!("{torch_ms:.1}"),
            format!("{rust_ms:.1}"),
            format!("{:+.1}", rust_ms - torch_ms),
        ]);
    }
    phases.add_row(vec![
        "sum".into(),
        format!("{torch_total:.1}"),
        format!("{rust_total:.1}"),
        format!("{:+.1}", rust_total - torch_total),
    ]);
    println!("{phases}");
    Ok(())
}

fn query(args: &QueryArgs) -> Result<()> {
    let mut config = boxes::bench::QueryBenchConfig {
        dim: args.dim,
        k: args.k,
        sizes: args.sizes.clone(),
        queries: args.queries,
        ..Default::default()
    };
    config.distribution.places = args.places;
    print!("{}", boxes::bench::run_query_bench(&config)?);
    Ok(())
}

/// Milliseconds per call of `f` over `items`, and its last result.
fn time_per<T, R>(items: &[T], mut f: impl FnMut(&T) -> R) -> (f64, Vec<R>) {
    let start = Instant::now();
    let out: Vec<R> = items.iter().map(&mut f).collect();
    (1e3 * start.elapsed().as_secs_f64() / items.len().max(1) as f64, out)
}

fn overlap(args: &OverlapArgs) -> Result<()> {
    let path = match &args.scene {
        Some(p) => p.clone(),
        None => crate::data::redkitchen()?,
    };
    let scene = open_scene_with(&path, &args.scene_options)?;
    let n = scene.frames.len();
    let step = (n / args.pairs.max(1)).max(1);
    let pair_idx: Vec<(usize, usize)> =
        (0..args.pairs).map(|k| ((k * step) % n, (k * step + 7) % n)).filter(|(a, b)| a != b).collect();
    let params = NsoParams::default();
    // The bench measures the metric default (the voxel grid's cell and SciPy's radius).
    let radius = geometry::Radius::METRIC_DEFAULT;
    let load = |i: usize| -> Result<_> {
        let f = &scene.frames[i];
        Ok((f.load_depth()?, f.camera))
    };
    let depths: Vec<_> = pair_idx.iter().map(|&(a, b)| Ok((load(a)?, load(b)?))).collect::<Result<_>>()?;
    // Normals as the overlap job estimates them by default.
    let support = geometry::NormalSupport::default();
    let build_with = |(depth, camera): &(geometry::DepthMap, geometry::Camera), sampling, normals| {
        SurfaceCloud::from_depth(depth, camera, &CloudOptions { sampling, normals: Some(normals) })
            .context("cloud")
    };
    let build =
        |frame: &(geometry::DepthMap, geometry::Camera), sampling| build_with(frame, sampling, support);
    let sampled: Vec<(SurfaceCloud, SurfaceCloud)> = depths
        .iter()
        .enumerate()
        .map(|(k, (a, b))| {
            let s = |seed| PointSampling::Random { count: args.points, seed };
            Ok((build(a, s(2 * k as u64))?, build(b, s(2 * k as u64 + 1))?))
        })
        .collect::<Result<_>>()?;
    let threads = rayon::current_num_threads();
    println!(
        "{} pairs of {} ({}×{}), {} threads, radius {} m, cos01",
        pair_idx.len(),
        path.display(),
        scene.frames[0].camera.width,
        scene.frames[0].camera.height,
        threads,
        radius
    );

    // 1. Sampled clouds, indexes built once per frame (as the overlap job does).
    let (build_tree_ms, trees) =
        time_per(&sampled, |(a, b)| (KdTree::build(&a.points), KdTree::build(&b.points)));
    let (tree_ms, tree_res) =
        time_per(&sampled.iter().zip(&trees).collect::<Vec<_>>(), |((a, b), (ta, tb))| {
            pair_overlap(a, ta, b, tb, &params)
        });
    let (grid_build_ms, grids) = time_per(&sampled, |(a, b)| {
        (VoxelGrid::build(&a.points, radius), VoxelGrid::build(&b.points, radius))
    });
    let (grid_ms, grid_res) =
        time_per(&sampled.iter().zip(&grids).collect::<Vec<_>>(), |((a, b), (ga, gb))| {
            pair_overlap(a, ga, b, gb, &params)
        });
    let brute_set = &sampled[..args.brute_pairs.min(sampled.len()).max(1)];
    // The released generator's method: every distance of the |x|×|y| matrix, nearest per row.
    let (brute_ms, brute_res) = time_per(brute_set, |(a, b)| {
        pair_overlap(a, &BruteForce { points: &a.points }, b, &BruteForce { points: &b.points }, &params)
    });
    let agree = |x: &[geometry::Result<PairOverlap>], y: &[geometry::Result<PairOverlap>]| {
        x.iter().zip(y).all(|(p, q)| match (p, q) {
            (Ok(p), Ok(q)) => p.forward.hits == q.forward.hits && p.backward.hits == q.backward.hits,
            _ => false,
        })
    };

    // 2. Every valid pixel: clouds (with normals) built per frame, then per pair both indexes
    //    built and both directions queried — what SciPy's cKDTree was timed on.
    let bar = ui::progress(depths.len() as u64, "full clouds");
    let (cloud_ms, full): (f64, Vec<(SurfaceCloud, SurfaceCloud)>) = {
        let start = Instant::now();
        let full = depths
            .iter()
            .map(|(a, b)| {
                bar.inc(1);
                Ok((build(a, PointSampling::All)?, build(b, PointSampling::All)?))
            })
            .collect::<Result<Vec<_>>>()?;
        (1e3 * start.elapsed().as_secs_f64() / (2 * depths.len()) as f64, full)
    };
    bar.finish_and_clear();
    let plain_ms = {
        let start = Instant::now();
        for (a, b) in &depths {
            for frame in [a, b] {
                build_with(frame, PointSampling::All, geometry::NormalSupport::Pixels3x3)?;
            }
        }
        1e3 * start.elapsed().as_secs_f64() / (2 * depths.len()) as f64
    };
    let cams: Vec<(geometry::Camera, geometry::Camera)> = depths.iter().map(|(a, b)| (a.1, b.1)).collect();
    let pixel_index =
        |cloud: &SurfaceCloud, camera| PixelIndex::build(cloud, camera).expect("a depth map's cloud");
    let with_cams: Vec<_> = full.iter().zip(&cams).collect();
    let (full_tree_ms, full_tree_res) = time_per(&full, |(a, b)| {
        let (ta, tb) = rayon::join(|| KdTree::build(&a.points), || KdTree::build(&b.points));
        pair_overlap(a, &ta, b, &tb, &params)
    });
    let (full_pixel_ms, full_pixel_res) = time_per(&with_cams, |((a, b), (ca, cb))| {
        let (ia, ib) = rayon::join(|| pixel_index(a, ca), || pixel_index(b, cb));
        pair_overlap(a, &ia, b, &ib, &params)
    });
    let (full_grid_ms, full_grid_res) = time_per(&full, |(a, b)| {
        let (ga, gb) =
            rayon::join(|| VoxelGrid::build(&a.points, radius), || VoxelGrid::build(&b.points, radius));
        pair_overlap(a, &ga, b, &gb, &params)
    });
    // Builds and queries on their own, and the `--target-points all` case: sampled points
    // of each frame searched among every pixel of the other.
    let (tree_build_ms, full_trees) =
        time_per(&full, |(a, b)| (KdTree::build(&a.points), KdTree::build(&b.points)));
    let (pixel_build_ms, full_pixels) =
        time_per(&with_cams, |((a, b), (ca, cb))| (pixel_index(a, ca), pixel_index(b, cb)));
    let (tree_query_ms, _) =
        time_per(&full.iter().zip(&full_trees).collect::<Vec<_>>(), |((a, b), (ta, tb))| {
            pair_overlap(a, ta, b, tb, &params)
        });
    let (pixel_query_ms, _) =
        time_per(&full.iter().zip(&full_pixels).collect::<Vec<_>>(), |((a, b), (ia, ib))| {
            pair_overlap(a, ia, b, ib, &params)
        });
    let (sampled_tree_ms, sampled_tree_res) = time_per(&(0..full.len()).collect::<Vec<_>>(), |&k| {
        let ((sa, sb), (fa, fb), (ta, tb)) = (&sampled[k], &full[k], &full_trees[k]);
        Ok::<_, geometry::GeometryError>((
            directed_overlap(sa, fb, tb, &params)?,
            directed_overlap(sb, fa, ta, &params)?,
        ))
    });
    let (sampled_pixel_ms, sampled_pixel_res) = time_per(&(0..full.len()).collect::<Vec<_>>(), |&k| {
        let ((sa, sb), (fa, fb), (ia, ib)) = (&sampled[k], &full[k], &full_pixels[k]);
        Ok::<_, geometry::GeometryError>((
            directed_overlap(sa, fb, ib, &params)?,
            directed_overlap(sb, fa, ia, &params)?,
        ))
    });
    // The measures on request (`overlap --measure`), both directions of each pair, from the
    // depth maps alone.
    let covisibility = |measure: scenes::Measure| {
        let options = measure.reprojection().expect("a reprojection measure");
        time_per(&depths, |((da, ca), (db, cb))| {
            let a = geometry::reprojection_covisibility(da, ca, db, cb, &options);
            let b = geometry::reprojection_covisibility(db, cb, da, ca, &options);
            a.and(b).is_ok()
        })
    };
    let (reprojection_ms, reprojection_ok) = covisibility(scenes::Measure::Reprojection);
    let (superglue_ms, superglue_ok) = covisibility(scenes::Measure::Superglue);
    anyhow::ensure!(reprojection_ok.iter().chain(&superglue_ok).all(|ok| *ok), "a covisibility failed");
    let scipy = scipy_baseline(&full, radius, rayon::current_num_threads(), args.python.as_deref());
    let mean_points =
        full.iter().map(|(a, b)| (a.len() + b.len()) as f64 / 2.0).sum::<f64>() / full.len() as f64;

    let mut table = ui::table(["method", "points / image", "ms per pair", "speed-up (same run)"]);
    let mut row = |name: &str, pts: String, ms: f64, baseline: Option<(&str, f64)>| {
        let ratio = baseline.map_or("baseline".to_owned(), |(what, b)| format!("{:.1}× vs {what}", b / ms));
        table.add_row([name.to_owned(), pts, format!("{ms:.2}"), ratio]);
    };
    let p = args.points.to_string();
    let full_pts = format!("{mean_points:.0}");
    row("distance matrix (released generator's method)", p.clone(), brute_ms, None);
    row("k-d tree (built once per frame)", p.clone(), tree_ms, Some(("distance matrix", brute_ms)));
    row("voxel grid (built once per frame)", p.clone(), grid_ms, Some(("distance matrix", brute_ms)));
    let full_baseline = match &scipy {
        Ok(sci) => {
            row("SciPy cKDTree, both built per pair", full_pts.clone(), sci.ms, None);
            ("SciPy", sci.ms)
        }
        Err(_) => ("voxel grid", full_grid_ms),
    };
    row(
        "voxel grid, both built per pair",
        full_pts.clone(),
        full_grid_ms,
        scipy.as_ref().ok().map(|_| full_baseline),
    );
    row("k-d tree, both built per pair", full_pts.clone(), full_tree_ms, Some(full_baseline));
    row("pixel index, both built per pair", full_pts.clone(), full_pixel_ms, Some(full_baseline));
    let to_full = format!("{p} → {full_pts}");
    row("k-d tree over every pixel (built once per frame)", to_full.clone(), sampled_tree_ms, None);
    row(
        "pixel index over every pixel (built once per frame)",
        to_full,
        sampled_pixel_ms,
        Some(("k-d tree", sampled_tree_ms)),
    );
    // What full-resolution NSO costs from the same depth maps: both clouds with normals, both
    // pixel indexes, both directions.
    let nso_pair_ms = 2.0 * cloud_ms + full_pixel_ms;
    row("NSO from depth maps (clouds, normals, pixel index)", full_pts.clone(), nso_pair_ms, None);
    let nso_full = Some(("NSO from depth maps", nso_pair_ms));
    row("reprojection covisibility, every pixel", full_pts.clone(), reprojection_ms, nso_full);
    row("SuperGlue's score, every 10th pixel", full_pts.clone(), superglue_ms, nso_full);
    println!("{table}");
    println!(
        "index build per frame at {} points: k-d tree {:.2} ms, voxel grid {:.2} ms; full cloud with normals \
         (support {support}) {:.0} ms per frame, with the 3×3 fit {:.0} ms",
        args.points, build_tree_ms / 2.0, grid_build_ms / 2.0, cloud_ms, plain_ms
    );
    println!(
        "full resolution, per frame: k-d tree build {:.1} ms (two threads above 100k points), pixel index build {:.1} ms; \
         per pair, both directions' queries: k-d tree {:.1} ms, pixel index {:.1} ms",
        tree_build_ms / 2.0,
        pixel_build_ms / 2.0,
        tree_query_ms,
        pixel_query_ms
    );
    println!(
        "results agree with brute force: k-d tree {}, voxel grid {}; full resolution, pixel index vs k-d tree {}, vs grid {}; \
         sampled against every pixel, pixel index vs k-d tree {}",
        agree(&tree_res[..brute_res.len()], &brute_res),
        agree(&grid_res[..brute_res.len()], &brute_res),
        agree(&full_pixel_res, &full_tree_res),
        agree(&full_pixel_res, &full_grid_res),
        sampled_pixel_res.iter().zip(&sampled_tree_res).all(|(a, b)| matches!((a, b), (Ok(a), Ok(b)) if a == b)),
    );
    match &scipy {
        Ok(sci) => {
            let ours = full_pixel_res.iter().filter_map(|r| r.as_ref().ok());
            let differ: u64 = ours
                .zip(&sci.hits)
                .map(|(o, s)| (o.forward.hits as i64 - s[0] as i64).unsigned_abs() + (o.backward.hits as i64 - s[1] as i64).unsigned_abs())
                .sum();
            println!(
                "SciPy (float64) vs ours (float32): {differ} of {:.0} points differ in having a neighbour (ties at the radius)",
                2.0 * mean_points * full.len() as f64
            );
        }
        Err(why) => println!(
            "SciPy baseline skipped ({why:#}); issue 2 quoted SciPy's cKDTree at 380 ms per full-resolution pair on this machine"
        ),
    }
    Ok(())
}
