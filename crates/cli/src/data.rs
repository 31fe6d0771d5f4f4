//! Opening scenes of every supported layout, and where the built-in data lives.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use scenes::readers::{self, ColmapDepthKind, SceneFormat};
use scenes::Scene;

/// How the subcommands that read depth open their scene (flattened into their arguments).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct SceneOptions {
    /// Layout of the scene folder.
    #[arg(long, default_value_t = SceneFormat::Auto, value_parser = crate::ui::choice::<SceneFormat>())]
    pub format: SceneFormat,
    /// Which dense depth maps of a COLMAP workspace to read (other layouts have one kind).
    #[arg(long, default_value_t = ColmapDepthKind::Geometric, value_parser = crate::ui::choice::<ColmapDepthKind>())]
    pub depth_maps: ColmapDepthKind,
    #[command(flatten)]
    pub folder: FolderArgs,
}

/// What a folder of `frame-NNNNNN` files laid out by hand may lack: flattened into every
/// subcommand that opens a scene (other layouts refuse these options, their files give both).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct FolderArgs {
    /// Intrinsics of a folder scene's depth images, instead of its camera-intrinsics.txt
    /// (which then need not exist): `fx,fy,cx,cy` in pixels at the depth images' size, with
    /// pixel centres at integers as in that file, OpenCV's calibration and 7-Scenes (0.5 is
    /// added to cx, cy on read), or a FILE holding such a 3×3 K.
    #[arg(long, value_name = "FX,FY,CX,CY|FILE", value_parser = parse_intrinsics)]
    pub intrinsics: Option<geometry::Intrinsics>,
    /// Depth units per metre of a folder scene's 16-bit depth PNGs [default: 1000, millimetres
    /// as in 7-Scenes and `synth`; TUM-style files: 5000].
    #[arg(long, value_name = "UNITS_PER_METRE", value_parser = crate::ui::real(bounds::DEPTH_SCALE))]
    pub depth_scale: Option<f64>,
}

impl FolderArgs {
    fn reader_options(&self) -> readers::FolderOptions {
        readers::FolderOptions { intrinsics: self.intrinsics, depth_units_per_metre: self.depth_scale }
    }

    /// The options as given, for messages (`None` when neither was).
    pub fn given(&self) -> Option<String> {
        let k =
            self.intrinsics.map(|k| format!("--intrinsics {},{},{},{}", k.fx, k.fy, k.cx - 0.5, k.cy - 0.5));
        let scale = self.depth_scale.map(|d| format!("--depth-scale {d}"));
        let given: Vec<String> = k.into_iter().chain(scale).collect();
        (!given.is_empty()).then(|| given.join(" "))
    }
}

/// `fx,fy,cx,cy` (pixel centres at integers) or a file with a 3×3 K in that convention.
fn parse_intrinsics(text: &str) -> std::result::Result<geometry::Intrinsics, String> {
    let path = Path::new(text);
    if path.is_file() {
        return readers::read_intrinsics(path).map_err(|e| e.to_string());
    }
    let [fx, fy, cx, cy] = bounds::text::four_numbers::<f64>(text)
        .map_err(|e| format!("{e} (fx,fy,cx,cy), and no file of that name holds a 3×3 K"))?;
    geometry::Intrinsics::from_integer_centred(fx, fy, cx, cy).map_err(|e| e.to_string())
}

impl SceneOptions {
    /// The defaults with the layout given.
    pub fn with_format(format: SceneFormat) -> Self {
        Self { format, ..Self::default() }
    }

    /// The layout and a folder scene's options given (subcommands that read no depth).
    pub fn with_folder(format: SceneFormat, folder: &FolderArgs) -> Self {
        Self { format, folder: folder.clone(), ..Self::default() }
    }

    fn reader_options(&self) -> readers::OpenOptions {
        readers::OpenOptions { colmap_depth: self.depth_maps, folder: self.folder.reader_options() }
    }
}

/// Opens `path` as `options` say ([`readers::open_scene_with`]).
pub fn open_scene_with(path: &Path, options: &SceneOptions) -> Result<Scene> {
    let scene = readers::open_scene_with(path, options.format, &options.reader_options());
    match options.folder.given() {
        Some(given) => scene.with_context(|| format!("scene {} with {given}", path.display())),
        None => Ok(scene?),
    }
}

/// Opens `path`, or the built-in redkitchen scene when none is given.
pub fn open_scene_or_default(path: Option<&Path>, options: &SceneOptions) -> Result<Scene> {
    match path {
        Some(p) => open_scene_with(p, options),
        None => open_scene_with(&redkitchen()?, options),
    }
}

/// Refuses ground truth `gt` (an `overlap` output folder or a file in one) of another scene
/// than `scene`; warns where it records no scene to check.
pub fn check_ground_truth_scene(gt: &Path, scene: &Scene) -> Result<()> {
    use scenes::ground_truth::{Origin, OriginCheck};
    if Origin::check(gt, scene)? == OriginCheck::Unrecorded {
        eprintln!(
            "warning: {} records no scene fingerprint (an earlier version wrote it, or it is a bare matrix): \
             not checked to be ground truth of {}",
            gt.display(),
            scene.root.display()
        );
    }
    Ok(())
}

/// `../shared/data/<name>` next to the checkout: looked up from the working directory and
/// from the source tree the binary was built from.
pub fn shared_data(name: &str) -> Option<PathBuf> {
    let built_from = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data");
    [PathBuf::from("../shared/data"), PathBuf::from("shared/data"), built_from]
        .into_iter()
        .map(|d| d.join(name))
        .find(|p| p.exists())
}

/// The redkitchen sequence, or a clear error saying where it was looked for.
pub fn redkitchen() -> Result<PathBuf> {
    shared_data("7scenes-redkitchen").context(
        "../shared/data/7scenes-redkitchen not found (looked beside the working directory and the source tree)",
    )
}

/// The Python of the project's virtualenv (scripts/setup-libtorch.sh), looked up from the
/// working directory and from the source tree the binary was built from.
pub fn project_venv_python() -> Result<PathBuf> {
    project_venv_file("bin/python")
        .context("no .venv/bin/python: run scripts/setup-libtorch.sh, or pass --python")
}

/// The ImageNet EfficientNet-Lite0 weights that scripts/setup-libtorch.sh converts, looked
/// up as [`project_venv_python`].
fn imagenet_weights() -> Result<PathBuf> {
    project_venv_file("weights/efficientnet-lite0.safetensors").context(
        "no .venv/weights/efficientnet-lite0.safetensors: run scripts/setup-libtorch.sh, or pass --descriptor-weights",
    )
}

/// The ImageNet descriptor of `localize --baselines imagenet` and `pairs --recall-imagenet`
/// (GeM, [`model::descriptor`]) from `weights`, or else from [`imagenet_weights`].
pub fn imagenet_descriptor(weights: Option<&Path>) -> Result<model::descriptor::GlobalDescriptor> {
    let weights = match weights {
        Some(w) => w.to_owned(),
        None => imagenet_weights()?,
    };
    Ok(model::descriptor::GlobalDescriptor::imagenet(
        &weights,
        model::descriptor::Pooling::GEM,
        tch::Device::cuda_if_available(),
    )?)
}

/// `.venv/RELATIVE` of the working directory, else of the source tree the binary was built from.
fn project_venv_file(relative: &str) -> Option<PathBuf> {
    let built_from = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.venv").join(relative);
    [Path::new(".venv").join(relative), built_from].into_iter().find(|p| p.exists())
}

/// The matrix of `measure` in an `overlap` output folder (or the `.npy` given), and the file read
/// ([`scenes::pairs::read_measure_matrix`]).
pub fn read_measure_matrix(
    gt: &Path,
    measure: scenes::Measure,
) -> Result<(scenes::pairs::OverlapMatrix, PathBuf)> {
    scenes::pairs::read_measure_matrix(gt, measure)
        .with_context(|| format!("{} ground truth {}", measure.to_string().to_uppercase(), gt.display()))
}

/// Loads a checkpoint for inference.
pub fn load_model(path: &Path) -> Result<(model::OverlapNet, model::checkpoint::CheckpointConfig)> {
    model::checkpoint::load(path, tch::Device::cuda_if_available())
        .with_context(|| format!("model {}", path.display()))
}

/// [`model::infer::embed_gallery`] of `items` with the checkpoint at `model`, with a progress bar.
pub fn embed_gallery(
    net: &model::OverlapNet,
    config: &model::checkpoint::CheckpointConfig,
    model: &Path,
    items: &[(String, PathBuf)],
    batch: usize,
) -> Result<boxes::Gallery> {
    let bar = crate::ui::progress(items.len() as u64, "embed");
    let gallery = model::infer::embed_gallery(
        net,
        config.model_id(),
        model.display().to_string(),
        items,
        batch,
        &mut |n| bar.inc(n as u64),
    )?;
    bar.finish_and_clear();
    Ok(gallery)
}

/// [`model::infer::embed_into`] the gallery folder `out`, with a progress bar.
pub fn embed_into(
    out: &Path,
    model: (&model::OverlapNet, &model::checkpoint::CheckpointConfig, &Path),
    items: Vec<(String, PathBuf)>,
    scene_fingerprint: Option<String>,
    batch: usize,
) -> Result<model::infer::GalleryUpdate> {
    let bar = crate::ui::progress(items.len() as u64, "embed");
    let update =
        model::infer::embed_into(out, model, items, scene_fingerprint, batch, &mut |n| bar.inc(n as u64))?;
    bar.finish_and_clear();
    Ok(update)
}

/// The images of `names` from `scene`, decoded at `input` and cached in `cache`.
pub fn load_images(
    scene: &Scene,
    names: &[String],
    input: [i64; 2],
    cache: &Path,
) -> Result<model::data::ImageSet> {
    let bar = crate::ui::spinner("images");
    let set = model::data::ImageSet::load_frames(scene, names, input, Some(cache))?;
    bar.finish_and_clear();
    Ok(set)
}

/// [`scenes::ground_truth::geometric_scales`] with a progress bar.
pub fn geometric_scales(
    scene: &scenes::Scene,
    gt: Option<&Path>,
    names: &[String],
    pairs: &[(usize, usize, [f32; 2])],
    min_overlap: f32,
) -> Result<Vec<Option<f64>>> {
    let bars = crate::ui::StageBars::default();
    Ok(scenes::ground_truth::geometric_scales(scene, gt, names, pairs, min_overlap, &bars)?)
}
