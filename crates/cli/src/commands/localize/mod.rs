//! `boxoverlap localize`: camera relocalization by retrieval, SIFT, FLANN and PnP RANSAC —
//! the paper's Table 2 and Fig. 5 protocol, with every retrieval method side by side.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use localize::protocol::{
    plan_rows, FrameSelection, Frames, Method, QueryItem, Ranker, RowKinds, RowSettings, UnposedQueries,
};
use localize::ColourIntrinsics;
use scenes::Split;

use crate::data::SceneOptions;

#[derive(Debug, Clone, clap::Args)]
#[command(
    after_long_help = "For every query frame, each retrieval method picks the k-th best gallery frame; \
    SIFT (OpenCV defaults) on both, FLANN (5 trees, 50 checks) with Lowe's ratio 0.8, the gallery keypoints \
    lifted to 3D with its depth and pose, solvePnPRansac (1,000 iterations, 8 px), and the estimate compared \
    with the query's pose (rotations projected onto SO(3) first). Failures (too few matches, PnP without a \
    solution, an unreadable gallery frame) are counted as infinite errors, not dropped.\n\n\
    Retrieval methods:\n  \
    time     the gallery frame nearest in capture order (an oracle on video data)\n  \
    pose     the gallery camera nearest in centre among those looking within --max-angle (an oracle)\n  \
    random   a random gallery frame (a floor)\n  \
    imagenet the most similar gallery image by an off-the-shelf global descriptor: the ImageNet EfficientNet-Lite0 \
    backbone at 240×320, its last feature map GeM-pooled (p = 3) and L2-normalised, cosine similarity (hloc's \
    NetVLAD / OpenIBL step without training; what a user would try first)\n  \
    nso      the largest true ½(NSO(q→g) + NSO(g→q)) from --nso-gt (the oracle the models imitate)\n  \
    NAME     each --model NAME=CHECKPOINT: ½(NBO(q→g) + NBO(g→q)) for boxes (smoothed NBO, as trained), \
    the vector overlap max(0, 1 − ‖f_q − f_g‖) for vectors\n\n\
    --prescale adds, for the methods that predict both directions (box models, nso), rows where the query or \
    the gallery image is first downsampled by the relative scale s = sqrt(O(g→q)/O(q→g)) (the paper's Fig. 5; \
    intrinsics scaled to match).\n\n\
    --candidates N verifies the frames ranked k … k + N − 1 and keeps the pose with the most RANSAC inliers; \
    --pool adds rows where their matches go into one PnP instead (the gallery column joins their names with +).\n\n\
    --refine adds, for every row but the pose oracle's, a row that starts from its estimate: the gallery camera \
    nearest to the estimated one (centre distance; viewing directions within --max-angle) is localized against, \
    and again from that pose, up to 3 rounds, until the nearest camera is one already tried; the last pose PnP \
    gave is kept (refined_from in queries.csv lists the frames before it, joined by >). Retrieval finds the \
    place; the map's poses then find the view nearest to the query, which a retrieval by appearance need not \
    rank first.\n\n\
    Outputs in --out:\n  \
    queries.csv        one line per method, k, candidates, pooling, pre-scaling, refinement and query: the gallery frame \
    (and refined_from), scales, matches, \
    inliers, errors, failure, estimated camera centre and rotation (quaternion w x y z), seconds per stage\n  \
    summary.csv/.json  one line per method, k, candidates, pooling, pre-scaling, refinement: median errors, share < 5 cm & 5°, failures, seconds\n  \
    poses/ROW.txt      hloc's results file of each row (ROW e.g. box_k1, box_k1_refined, nso_k10_best5_prescaled): \
    `name qw qx qy qz tx ty tz` per localized query, world→camera, the name relative to the scene folder \
    (or the --query-images folder)\n  \
    rotation_errors.svg/.png  share of queries under each rotation error, one line per k = first --k row (the paper's Fig. 5)\n\n\
    Examples:\n  \
    boxoverlap overlap --split test --against train --out runs/gt-test-train\n  \
    boxoverlap localize --model box=runs/box/best --model vector=runs/vector/best \\\n      \
    --nso-gt runs/gt-test-train --k 1,10,30 --prescale --out runs/localize\n  \
    boxoverlap localize --queries 20 --out runs/localize-quick          # the oracle and random rows only"
)]
pub struct Args {
    /// Scene folder [default: ../shared/data/7scenes-redkitchen].
    pub scene: Option<PathBuf>,
    #[command(flatten)]
    pub scene_options: SceneOptions,
    /// Split whose frames form the gallery (with depth and poses).
    #[arg(long, default_value = "train")]
    pub gallery_split: Split,
    /// Split whose frames are localized.
    #[arg(long, default_value = "test")]
    pub query_split: Split,
    /// Frames per split block (the split rule of `overlap --help`; 50 for 7-Scenes-style
    /// sequences, smaller for short ones such as the demo's 5).
    #[arg(long, default_value_t = scenes::split::BLOCK, value_parser = crate::ui::count::<usize>("a number of frames per block"))]
    pub split_block: usize,
    /// Localize these images instead of --query-split: a folder of .jpg/.png or a file with
    /// one path per line. They have no poses, so only model (and random) retrieval applies
    /// and errors are not computed; the estimated poses are in queries.csv.
    #[arg(long)]
    pub query_images: Option<PathBuf>,
    /// Intrinsics of the --query-images, `fx,fy,cx,cy` in pixels at their size, with pixel
    /// centres at integer coordinates as OpenCV calibrations, camera-intrinsics.txt and
    /// --intrinsics write them [default: the gallery's, scaled to each image's size].
    #[arg(long, value_parser = |t: &str| bounds::text::four_in(t, bounds::PIXELS), requires = "query_images")]
    pub query_intrinsics: Option<[f64; 4]>,
    /// At most this many queries, evenly spread over the split.
    #[arg(long, value_parser = crate::ui::count::<usize>("a number of queries"))]
    pub queries: Option<usize>,
    /// Retrieval by a trained model, `NAME=CHECKPOINT` (repeatable).
    #[arg(long = "model", value_parser = bounds::text::named_checkpoint)]
    pub models: Vec<(String, PathBuf)>,
    /// Ground truth between the query and gallery frames (`overlap --split test --against
    /// train`): enables the `nso` oracle.
    #[arg(long)]
    pub nso_gt: Option<PathBuf>,
    /// The measure of --nso-gt the oracle ranks by: nso, or one the ground truth computed
    /// with `overlap --measure` (the method is then named after it, e.g. `superglue`).
    #[arg(long, default_value_t = scenes::Measure::Nso, value_parser = crate::ui::overlap_measure(), requires = "nso_gt")]
    pub oracle_measure: scenes::Measure,
    /// Methods that need no trained model (`none` for only --model and --nso-gt).
    #[arg(long, value_enum, value_delimiter = ',', default_value = "time,pose,random")]
    pub baselines: Vec<Baseline>,
    /// The ImageNet EfficientNet-Lite0 weights of the `imagenet` baseline [default: the
    /// project's .venv/weights/efficientnet-lite0.safetensors, from scripts/setup-libtorch.sh].
    #[arg(long)]
    pub descriptor_weights: Option<PathBuf>,
    /// Ranks to localize against (1 = the best match; the paper also used 10 and 30).
    #[arg(long, value_delimiter = ',', default_value = "1", value_parser = crate::ui::whole::<usize>(RETRIEVED))]
    pub k: Vec<usize>,
    /// Candidates to verify, as a list (rows for each): with N > 1 the query is localized
    /// against the gallery frames ranked k … k + N − 1 and the pose with the most RANSAC
    /// inliers is kept (retrieval, then geometric verification; costs N localizations).
    #[arg(long, value_delimiter = ',', default_value = "1", value_parser = crate::ui::whole::<usize>(RETRIEVED))]
    pub candidates: Vec<usize>,
    /// Also run each --candidates N > 1 pooled: the query's matches with all N frames go
    /// into one PnP RANSAC (the frames share the world frame), so the pose rests on more,
    /// and more spread out, inliers than any one frame gives.
    #[arg(long)]
    pub pool: bool,
    /// Also run the direction-aware methods with pre-scaling by the relative scale.
    #[arg(long)]
    pub prescale: bool,
    /// Also give every row (but the `pose` oracle's) a refined copy: the gallery camera
    /// nearest to the first estimate (centre, viewing direction within --max-angle) is
    /// localized against, and again from that pose (up to 3 rounds); the last pose PnP gave
    /// is kept.
    #[arg(long)]
    pub refine: bool,
    /// Colour focal length in pixels at the depth image's width, about the image centre
    /// (7-Scenes' colour camera: about 525). Default: the data set's documented K for colour
    /// and depth (585 on 7-Scenes), i.e. colour and depth treated as registered.
    #[arg(long, value_parser = crate::ui::real(bounds::PIXELS))]
    pub colour_focal: Option<f64>,
    /// Largest angle between viewing directions for the `pose` oracle and --refine (degrees).
    #[arg(long, default_value_t = 30.0, allow_negative_numbers = true, value_parser = crate::ui::real(bounds::Real::closed("an angle in degrees", 0.0, 180.0)))]
    pub max_angle: f64,
    /// Seed of the `random` method.
    #[arg(long, default_value_t = 0, value_parser = crate::ui::whole::<u64>(bounds::SEED))]
    pub seed: u64,
    /// Worker threads (queries run in parallel) [default: all cores].
    #[arg(long, value_parser = crate::ui::whole::<usize>(bounds::THREADS))]
    pub threads: Option<usize>,
    /// Output folder.
    #[arg(long, short)]
    pub out: PathBuf,
}

/// Retrieval that needs no trained model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Baseline {
    Time,
    Pose,
    Random,
    /// The ImageNet descriptor's cosine similarity.
    Imagenet,
    None,
}

/// Retrieved images per query (`--k`, `--candidates`): at least 1, and a gallery of a
/// million at most.
const RETRIEVED: bounds::Whole = bounds::Whole::new("a number of retrieved images", 1, 1_000_000);

pub fn run(args: &Args) -> Result<()> {
    let scene = crate::data::open_scene_or_default(args.scene.as_deref(), &args.scene_options)?;
    let models: Vec<&PathBuf> = args.models.iter().map(|(_, p)| p).collect();
    atomic::Paths::new()
        .input("the scene", &scene.root)
        .inputs("--query-images", &args.query_images)
        .inputs("--model", models)
        .inputs("--nso-gt", &args.nso_gt)
        .inputs("--descriptor-weights", &args.descriptor_weights)
        .output("--out", &args.out)
        .check()?;
    if let Some(gt) = &args.nso_gt {
        crate::data::check_ground_truth_scene(gt, &scene)?;
    }
    let selection = FrameSelection {
        gallery: args.gallery_split,
        queries: args.query_split,
        block: args.split_block,
        max_queries: args.queries,
    };
    let unposed = match &args.query_images {
        Some(source) => {
            let gallery_camera =
                scenes::split::select_in(&scene.frames, args.gallery_split, args.split_block)
                    .first()
                    .map(|(_, f)| f.camera);
            let queries = match gallery_camera {
                Some(camera) => unposed_queries(source, args, &camera)?,
                None => Vec::new(),
            };
            Some(UnposedQueries { source, queries })
        }
        None => None,
    };
    let frames = Frames::select(&scene, selection, unposed)?;
    let colour = match args.colour_focal {
        Some(f) => ColourIntrinsics::Focal(f),
        None => ColourIntrinsics::DepthK,
    };
    let _out = atomic::OutputFolder::lock(&args.out)?;

    if !frames.posed() {
        let needs_pose: Vec<&str> = args
            .baselines
            .iter()
            .filter_map(|b| match b {
                Baseline::Time => Some("time"),
                Baseline::Pose => Some("pose"),
                _ => None,
            })
            .chain(args.nso_gt.as_ref().map(|_| "nso"))
            .collect();
        if !needs_pose.is_empty() {
            bail!(
                "the --query-images have no poses, which the {} method(s) need: pass --baselines random \
                 (or none) and retrieve with --model",
                needs_pose.join(", ")
            );
        }
    }
    let methods = build_methods(args, &frames)?;
    if methods.is_empty() {
        bail!("no retrieval method: give --baselines, --model or --nso-gt");
    }
    let source = match &args.query_images {
        Some(p) => format!("from {}, without poses", p.display()),
        None => format!("{} split", args.query_split),
    };
    let gallery = args.gallery_split.to_string();
    println!("{}", report::localization::selection(&frames, (&source, &gallery), &scene.root, Some(colour)));
    let kinds = RowKinds { prescale: args.prescale, pool: args.pool, refine: args.refine };
    let plan = plan_rows(&methods, &args.k, &args.candidates, kinds);
    let settings = RowSettings { colour, max_angle: args.max_angle };
    crate::localization::run_and_report(
        &args.out,
        &methods,
        &frames,
        &plan,
        settings,
        args.threads,
        args.query_images.as_deref(),
    )
}

/// Images without poses (a folder of .jpg/.png or a list file), all with the camera of
/// --query-intrinsics, or else the gallery's intrinsics scaled to each image's size.
fn unposed_queries(source: &Path, args: &Args, gallery_camera: &geometry::Camera) -> Result<Vec<QueryItem>> {
    let paths = scenes::images::image_folder_or_list(source)?;
    paths
        .into_iter()
        .map(|image| {
            let size = image::image_dimensions(&image)
                .with_context(|| format!("{}: cannot read the image size", image.display()))?;
            QueryItem::unposed(image, size, args.query_intrinsics, gallery_camera).with_context(|| {
                format!("--query-intrinsics {:?}", args.query_intrinsics.unwrap_or_default())
            })
        })
        .collect()
}

fn build_methods(args: &Args, frames: &Frames<'_>) -> Result<Vec<Method>> {
    use crate::localization::{descriptor_ranker, model_ranker, truth_ranker};
    let mut methods = Vec::new();
    for b in &args.baselines {
        let (name, ranker) = match b {
            Baseline::Time => ("time", Ranker::Time),
            Baseline::Pose => ("pose", Ranker::Pose { max_angle: args.max_angle }),
            Baseline::Random => ("random", Ranker::Random { seed: args.seed }),
            Baseline::Imagenet => {
                ("imagenet", descriptor_ranker(args.descriptor_weights.as_deref(), frames, &args.out)?)
            }
            Baseline::None => continue,
        };
        methods.push(Method { name: name.to_owned(), ranker });
    }
    if let Some(gt) = &args.nso_gt {
        let ranker = truth_ranker(gt, args.oracle_measure, frames)?;
        methods.push(Method { name: args.oracle_measure.to_string(), ranker });
    }
    for (name, checkpoint) in &args.models {
        if methods.iter().any(|m| &m.name == name) {
            bail!("two methods are called `{name}`: give each --model its own name");
        }
        methods.push(Method { name: name.clone(), ranker: model_ranker(checkpoint, frames, &args.out)? });
    }
    Ok(methods)
}
