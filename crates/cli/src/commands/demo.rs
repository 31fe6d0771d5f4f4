//! `boxoverlap demo`: the whole pipeline on the built-in synthetic scene — render it,
//! compute its ground-truth overlaps, summarise them with a table and pictures, train small
//! box and vector models and print their Table-1 rows on held-out frames, read relations and
//! scales from the boxes, query a gallery (with Fig. 4), and localize the held-out views.

use std::path::{Path, PathBuf};

use anyhow::Result;
use model::net::{HeadKind, NetConfig};
use model::train::{EvalSet, Progress, Start, TrainConfig, TrainSet};
use model::BackboneKind;
use scenes::readers::SceneFormat;
use scenes::synth::{SynthConfig, SyntheticScene};

use crate::data::SceneOptions;
use crate::ui;

#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Working folder: OUT/scene (the rendered frames) and OUT/overlap (the ground truth).
    #[arg(long, short, default_value = "runs/demo")]
    pub out: PathBuf,
    /// Frames to render (blocks of 5 follow the train/val/test split rule: 60% train).
    #[arg(long, default_value_t = 300, value_parser = ui::whole::<usize>(bounds::Whole::new("a number of frames", 5 * DEMO_BLOCK as i128, 100_000)))]
    pub frames: usize,
    /// Image width (height is ¾ of it).
    #[arg(long, default_value_t = 320, value_parser = ui::whole::<u32>(bounds::Whole::new("an image width", 96, 2048)))]
    pub width: u32,
    #[arg(long, default_value_t = 0, value_parser = ui::whole::<u64>(bounds::SEED))]
    pub seed: u64,
    /// Training steps of the small box model (about 0.05 s each on 2 cores).
    #[arg(long, default_value_t = 2000, value_parser = ui::count::<u64>("a number of steps"))]
    pub train_steps: u64,
    /// Training steps of the small vector model (on this scene its validation score peaks
    /// within the first few hundred).
    #[arg(long, default_value_t = 400, value_parser = ui::count::<u64>("a number of steps"))]
    pub vector_steps: u64,
}

pub fn run(args: &Args) -> Result<()> {
    let scene_dir = args.out.join("scene");
    println!("1/5 rendering {} synthetic frames into {}", args.frames, scene_dir.display());
    let config = SynthConfig {
        seed: args.seed,
        frames: args.frames,
        supersampling: 2,
        depth_noise: scenes::synth::DepthNoise::None,
        ..SynthConfig::default().with_size(args.width, args.width * 3 / 4)
    };
    let synthetic = SyntheticScene::generate(&config);
    {
        let _out = atomic::OutputFolder::lock(&scene_dir)?;
        let bar = ui::progress(synthetic.cameras().len() as u64, "rendering");
        scenes::synth::write_rooms(std::slice::from_ref(&synthetic), 1.0, &scene_dir, &|_| bar.inc(1))?;
        bar.finish_and_clear();
    }
    println!("{}", report::ground_truth::frame_kinds(synthetic.cameras()));

    println!("\n2/5 ground-truth overlap of every pair");
    // Opened once: every later step reads its frames.
    let scene = crate::data::open_scene_with(&scene_dir, &SceneOptions::with_format(SceneFormat::Folder))?;
    let overlap_dir = args.out.join("overlap");
    let matrix = ground_truth(args, (&scene_dir, &scene), &overlap_dir)?;
    println!("{}", report::ground_truth::derived_views(synthetic.cameras(), &matrix));
    println!(
        "\npictures: {} (NSO matrix, row = source frame), {} (histogram)",
        overlap_dir.join("nso.png").display(),
        overlap_dir.join("nso_hist.svg").display()
    );
    let learned = learn(args, &scene, &overlap_dir)?;
    read_the_boxes(args, (&scene_dir, &scene), (&overlap_dir, &matrix), &learned)?;
    localize_test_views(args, &scene, &overlap_dir, &learned)
}

/// Step 2: the exact NSO of every pair (`overlap`'s defaults), with the crop grids the box
/// model trains on; its matrix, as written.
fn ground_truth(
    args: &Args,
    (scene_dir, scene): (&Path, &scenes::Scene),
    out: &Path,
) -> Result<scenes::pairs::OverlapMatrix> {
    use scenes::ground_truth::{
        FolderRun, JobOptions, Layout, MemoryBudget, OverlapChoices, OverlapConfig, RunMeta, RunOutcome,
    };
    let (config, radius_note) = OverlapConfig::for_units(
        scene.units,
        &OverlapChoices { seed: args.seed, ..OverlapChoices::default() },
    );
    let _out = atomic::OutputFolder::lock(out)?;
    println!("{}: {} frames, {radius_note}", scene_dir.display(), scene.frames.len());
    let bars = ui::StageBars::default();
    let run = FolderRun {
        scene,
        frames: scene.frames.iter().collect(),
        config,
        options: JobOptions { memory: MemoryBudget::for_this_machine(), prune: true },
        meta: RunMeta::of_scene(scene_dir, scene),
        out,
        shard: None,
        layout: Layout::Dense,
        crop_grid: Some(geometry::CellGrid::DEFAULT),
        scales: false,
        sfm_conventions: geometry::SfmConventions::Nan,
    };
    let RunOutcome::Whole(whole) = run.run(&bars)? else {
        anyhow::bail!("the demo's ground truth is one whole job");
    };
    drop(bars);
    report::ground_truth::pictures(out, whole.matrix.as_ref(), &whole.summary)?;
    println!("{}", report::ground_truth::summary(&whole.summary, out));
    whole.matrix.ok_or_else(|| anyhow::anyhow!("the demo's dense outputs hold the matrix"))
}

/// What step 3 leaves for the later steps.
struct Learned {
    box_model: PathBuf,
    vector_model: PathBuf,
    rows: Vec<model::table::Row>,
    pairs: Vec<(usize, usize, [f32; 2])>,
    test_names: Vec<String>,
}

/// Frames per split block in the demo: with blocks of 5 instead of 50 (block % 5 == 4 test,
/// == 2 validation), every kind of derived view is in every split.
const DEMO_BLOCK: usize = 5;

fn demo_split(index: usize) -> scenes::Split {
    scenes::Split::of_index_in(index, DEMO_BLOCK)
}

/// Trains a small box model and a small vector model on the training frames and prints
/// their Table-1 rows on the test frames.
fn learn(args: &Args, scene: &scenes::Scene, overlap_dir: &Path) -> Result<Learned> {
    let all = model::OverlapTargets::read(overlap_dir)?;
    let part = |split| all.select(|i, _| demo_split(i) == split);
    let (train_targets, val_targets, test_targets) =
        (part(scenes::Split::Train), part(scenes::Split::Val), part(scenes::Split::Test));
    println!(
        "\n3/5 training a small box model ({} steps) and a small vector model ({} steps) on {} frames; \
         validation on {}, test on {} frames",
        args.train_steps,
        args.vector_steps,
        train_targets.len(),
        val_targets.len(),
        test_targets.len()
    );
    let input = [96, 128];
    let cache = args.out.join("models/cache");
    let images = |t: &model::OverlapTargets| crate::data::load_images(scene, &t.names, input, &cache);
    // The box model also trains on crops (zooms with exact targets, `train --crops`) and its
    // scale term learns the geometric scale (`train --scale-target geometric`).
    let part = model::train_set::Part { gt: overlap_dir, scene, targets: train_targets };
    let needs = model::train_set::Needs { input, cache: &cache, crops: true, geometric_scales: true };
    let (train_set, _) = TrainSet::assemble(vec![part], &needs, &|| {})?;
    let crop_rows = train_set.crops.as_ref().map_or(1, |c| c.grid_rows() / 2);
    let val = EvalSet::new(images(&val_targets)?, val_targets, 500, args.seed, &train_set.targets.names)?;
    let mut nets = Vec::new();
    let mut checkpoints = Vec::new();
    for head in [HeadKind::Box { volume: model::BoxVolume::default() }, HeadKind::Vector] {
        let is_box = matches!(head, HeadKind::Box { .. });
        // `train`'s recipe for the box model (docs/experiments/demo-recipe.md); the vector
        // model trains without crops here.
        let recipe = model::train::Recipe::of(head);
        let net = NetConfig::new(BackboneKind::Small, head, 32, input);
        let config = TrainConfig {
            lr: 1e-3,
            // An "epoch" of this small scene is 9 steps; 0.95 per epoch would stall.
            decay: 0.99,
            decay_every: None,
            steps: if is_box { args.train_steps } else { args.vector_steps },
            crops: is_box
                .then_some(model::crops::CropAugment { share: recipe.crop_share, min_rows: crop_rows }),
            ..TrainConfig::of_recipe(net, recipe, args.seed)
        };
        let out = args.out.join("models").join(head.name());
        let _ = std::fs::remove_dir_all(&out);
        let bar = ui::progress(config.steps, head.name());
        let outcome = model::train::train(
            &config,
            &train_set,
            std::slice::from_ref(&val),
            &out,
            &Start::Fresh { weights: None },
            tch::Device::cuda_if_available(),
            &mut |p| {
                if let Progress::Step { step, .. } = p {
                    bar.set_position(step);
                }
            },
        )?;
        bar.finish_and_clear();
        println!("{}: {} steps in {:.0} s", head.name(), outcome.state.step, outcome.state.elapsed_s);
        report::training::curves(&out, &outcome.state.curves)?;
        let best = outcome.best.unwrap_or(outcome.last);
        checkpoints.push(best.clone());
        nets.push((
            format!("{} (demo)", best.display()),
            model::checkpoint::load(&best, tch::Device::cuda_if_available())?.0,
        ));
    }
    let pairs = test_targets.sample_pairs(1000, args.seed);
    let mean = (model::table::mean_overlap(&train_set.targets), "train mean");
    let queries: Vec<usize> = (0..test_targets.len()).collect();
    let rows = model::table::table_rows(&nets, &test_targets, &queries, &pairs, mean, |input| {
        crate::data::load_images(scene, &test_targets.names, input, &cache)
    })?;
    println!("Table 1 on the {} test frames ({} pairs, both directions):", test_targets.len(), pairs.len());
    println!("{}", report::metrics::rows(&rows));
    Ok(Learned {
        box_model: checkpoints[0].clone(),
        vector_model: checkpoints[1].clone(),
        rows,
        pairs,
        test_names: test_targets.names.clone(),
    })
}

/// Step 4: relations and scales read from the test boxes, then a gallery query with Fig. 4.
fn read_the_boxes(
    args: &Args,
    (scene_dir, scene): (&Path, &scenes::Scene),
    (overlap_dir, matrix): (&Path, &scenes::pairs::OverlapMatrix),
    learned: &Learned,
) -> Result<()> {
    println!("\n4/5 reading the boxes: relations, relative scale, a query");
    for row in &learned.rows {
        if let Some(confusion) = &row.relations {
            println!("{}", report::metrics::confusion(&row.name, confusion));
        }
    }
    let truth = crate::data::geometric_scales(scene, None, &learned.test_names, &learned.pairs, 0.1)?;
    let scales =
        model::table::scale_rows(&model::table::box_predictions(&learned.rows), &learned.pairs, &truth);
    let what = "the geometric scale of the test pairs with NSO ≥ 0.1 both ways";
    println!("{}", report::metrics::scale_rows(what, &scales));
    let meta: scenes::synth::SynthMetadata = serde_json::from_slice(&atomic::read_capped(
        &scene_dir.join(scenes::synth::METADATA_FILE),
        atomic::TEXT_LIMIT,
    )?)?;
    zoom_scales(&meta, matrix, scene, &learned.box_model, &args.out.join("models/cache"))?;

    let gallery_dir = args.out.join("gallery");
    let _ = std::fs::remove_dir_all(&gallery_dir);
    let (net, config) = crate::data::load_model(&learned.box_model)?;
    let gallery = {
        let _out = atomic::OutputFolder::lock(&gallery_dir)?;
        let items = scene.images(Some(scenes::Split::Train), DEMO_BLOCK);
        let model = (&net, &config, learned.box_model.as_path());
        let update = crate::data::embed_into(&gallery_dir, model, items, Some(scene.fingerprint()), 32)?;
        println!(
            "{}: {} images, boxes D = {}",
            gallery_dir.display(),
            update.gallery.len(),
            update.gallery.dim()
        );
        update.gallery
    };
    // A test zoom view whose parent is in the gallery, else the first test view.
    let is_test = |i: usize| demo_split(i) == scenes::Split::Test;
    let query = meta
        .frames
        .iter()
        .find(|f| {
            is_test(f.index) && f.kind.zoom().is_some_and(|(p, _)| demo_split(p) == scenes::Split::Train)
        })
        .or_else(|| meta.frames.iter().find(|f| is_test(f.index)))
        .map(|f| scene.frames[f.index].image.clone())
        .ok_or_else(|| anyhow::anyhow!("the demo scene has no test frame"))?;
    println!("query {} against the training frames:", query.display());
    let q = model::infer::embed_box(&net, &query)?;
    let index = gallery.index()?;
    let hits = index.top_k(&q, 5, boxes::Ranking::Symmetric, boxes::Strategy::Auto)?;
    println!("{}", report::query::hits(&gallery, &hits).0);
    let folder = crate::data::FolderArgs::default();
    crate::figures::draw_query_figures(
        &args.out.join("query"),
        (&query, &q),
        (&gallery, &index),
        (scene_dir, &folder),
        Some(overlap_dir),
        60,
    )
}

/// The predicted scale of every zoom view with a test-split child against the zoom the
/// renderer applied (defined at the parent's image centre).
fn zoom_scales(
    meta: &scenes::synth::SynthMetadata,
    matrix: &scenes::pairs::OverlapMatrix,
    scene: &scenes::Scene,
    box_model: &Path,
    cache: &Path,
) -> Result<()> {
    let mut pairs = Vec::new();
    let mut zooms = Vec::new();
    for f in &meta.frames {
        if let Some((parent, zoom)) = f.kind.zoom() {
            if demo_split(f.index) == scenes::Split::Test {
                pairs.push((parent, f.index, [matrix.get(parent, f.index), matrix.get(f.index, parent)]));
                zooms.push(Some(zoom));
            }
        }
    }
    if pairs.is_empty() {
        return Ok(());
    }
    let (net, _) = crate::data::load_model(box_model)?;
    let predictions = model::infer::evaluate_scene_pairs(&net, scene, &pairs, cache, 32)?;
    let name = box_model.display().to_string();
    let rows = model::table::scale_rows(&[(name.as_str(), &predictions)], &pairs, &zooms);
    let what = "the renderer's zoom of each test zoom view and its parent";
    println!("{}", report::metrics::scale_rows(what, &rows));
    Ok(())
}

/// Step 5: relocalize the test views against the training frames.
fn localize_test_views(
    args: &Args,
    scene: &scenes::Scene,
    overlap_dir: &Path,
    learned: &Learned,
) -> Result<()> {
    use crate::localization::{descriptor_ranker, model_ranker, truth_ranker};
    use localize::protocol::{plan_rows, FrameSelection, Frames, Method, Ranker, RowKinds, RowSettings};
    println!("\n5/5 localizing the test views against the training frames (SIFT, PnP RANSAC)");
    let selection = FrameSelection {
        gallery: scenes::Split::Train,
        queries: scenes::Split::Test,
        block: DEMO_BLOCK,
        max_queries: None,
    };
    let frames = Frames::select(scene, selection, None)?;
    let out = args.out.join("localize");
    let _out = atomic::OutputFolder::lock(&out)?;
    const MAX_ANGLE: f64 = 30.0;
    let method = |name: &str, ranker| Method { name: name.to_owned(), ranker };
    let methods = vec![
        method("pose", Ranker::Pose { max_angle: MAX_ANGLE }),
        method("random", Ranker::Random { seed: args.seed }),
        method("imagenet", descriptor_ranker(None, &frames, &out)?),
        method("nso", truth_ranker(overlap_dir, scenes::Measure::Nso, &frames)?),
        method("box", model_ranker(&learned.box_model, &frames, &out)?),
        method("vector", model_ranker(&learned.vector_model, &frames, &out)?),
    ];
    println!("{}", report::localization::selection(&frames, ("test split", "train"), &scene.root, None));
    let plan = plan_rows(&methods, &[1], &[1], RowKinds { prescale: true, pool: false, refine: true });
    let settings = RowSettings { colour: localize::ColourIntrinsics::DepthK, max_angle: MAX_ANGLE };
    crate::localization::run_and_report(&out, &methods, &frames, &plan, settings, None, None)
}
