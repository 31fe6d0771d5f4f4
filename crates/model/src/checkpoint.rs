//! Checkpoints: a directory with `model.safetensors` and `config.json` (and, while training,
//! `optimizer.safetensors` + `state.json`), written into a temporary sibling and renamed.
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use tch::{Device, Tensor};

use crate::error::{ModelError, Result};
use crate::net::{NetConfig, OverlapNet};

pub const MODEL_FILE: &str = "model.safetensors";
pub const CONFIG_FILE: &str = "config.json";
pub const OPTIMIZER_FILE: &str = "optimizer.safetensors";
pub const STATE_FILE: &str = "state.json";

/// `config.json`: the network and where it came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointConfig {
    pub net: NetConfig,
    /// An identity for galleries: the FNV-1a hash of the weights file, hex.
    pub weights_fnv1a64: String,
    /// The training run's settings and data hash, when it came from `train`.
    #[serde(default)]
    pub training: Option<serde_json::Value>,
    /// The validation metrics when it was written.
    #[serde(default)]
    pub metrics: Option<serde_json::Value>,
}

impl CheckpointConfig {
    /// The training step it was written at, when `train` wrote it.
    #[must_use]
    pub fn step(&self) -> Option<u64> {
        self.training.as_ref().and_then(|t| t.get("step")).and_then(serde_json::Value::as_u64)
    }

    /// What galleries record as the checkpoint that made their boxes: the weights' hash, with
    /// `+flip` for a [`NetConfig::flip_average`] network (the same weights, other boxes).
    #[must_use]
    pub fn model_id(&self) -> String {
        if self.net.flip_average {
            format!("{}+flip", self.weights_fnv1a64)
        } else {
            self.weights_fnv1a64.clone()
        }
    }
}

/// Writes `net` as a checkpoint directory `dir`, replacing any old one only once the new
/// one is complete. `extra` files (optimizer state, training state) are written beside.
pub fn save(
    dir: &Path,
    net: &OverlapNet,
    training: Option<serde_json::Value>,
    metrics: Option<serde_json::Value>,
    extra: &dyn Fn(&Path) -> Result<()>,
) -> Result<CheckpointConfig> {
    // An earlier save that was killed leaves its pieces: sort them out before writing anew.
    recover(dir)?;
    let tmp = sibling(dir, "tmp");
    std::fs::create_dir_all(&tmp).map_err(|e| ModelError::file(&tmp, e))?;
    let weights = tmp.join(MODEL_FILE);
    let variables = net.vs.variables();
    let mut named: Vec<(String, &Tensor)> = variables.iter().map(|(k, t)| (k.clone(), t)).collect();
    named.sort_by(|a, b| a.0.cmp(&b.0));
    crate::tensors::write(&weights, &named)?;
    let bytes =
        atomic::read_capped(&weights, atomic::DATA_LIMIT).map_err(|e| ModelError::file(&weights, e))?;
    let config = CheckpointConfig {
        net: net.config.clone(),
        weights_fnv1a64: format!("{:016x}", boxes::fnv1a64(&bytes)),
        training,
        metrics,
    };
    extra(&tmp)?;
    // config.json last: a folder that has it is complete (see `recover`).
    #[allow(clippy::expect_used, reason = "a derived Serialize of plain fields cannot fail")]
    let json = serde_json::to_vec_pretty(&config).expect("config serialises");
    std::fs::write(tmp.join(CONFIG_FILE), json).map_err(|e| ModelError::file(&tmp.join(CONFIG_FILE), e))?;
    promote(dir)?;
    Ok(config)
}

/// Puts the complete `.NAME.tmp` in place of `dir`: `dir` → `.NAME.old`, `.NAME.tmp` → `dir`,
/// then `.NAME.old` is removed. Killed at any point, a complete checkpoint is left that
/// [`recover`] puts back.
fn promote(dir: &Path) -> Result<()> {
    let (tmp, old) = (sibling(dir, "tmp"), sibling(dir, "old"));
    if dir.exists() {
        if old.exists() {
            std::fs::remove_dir_all(&old).map_err(|e| ModelError::file(&old, e))?;
        }
        std::fs::rename(dir, &old).map_err(|e| ModelError::file(dir, e))?;
    }
    std::fs::rename(&tmp, dir).map_err(|e| ModelError::file(dir, e))?;
    if old.exists() {
        std::fs::remove_dir_all(&old).map_err(|e| ModelError::file(&old, e))?;
    }
    Ok(())
}

/// Whether a checkpoint folder was written to the end (its config.json comes last).
fn complete(dir: &Path) -> bool {
    dir.join(CONFIG_FILE).is_file()
}

/// Finishes or rolls back a [`save`] that was interrupted (a kill between its steps), so that
/// `dir` holds the newest complete checkpoint: a complete `.NAME.tmp` is promoted; otherwise,
/// when `dir` is missing, the complete `.NAME.old` is put back; leftovers that a complete
/// `dir` supersedes are removed. A complete copy is only ever removed once a newer or equal
/// complete one is in place. Call it before deciding whether a run can resume.
pub fn recover(dir: &Path) -> Result<()> {
    let (tmp, old) = (sibling(dir, "tmp"), sibling(dir, "old"));
    if complete(&tmp) {
        return promote(dir);
    }
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| ModelError::file(&tmp, e))?;
    }
    if !dir.exists() && complete(&old) {
        std::fs::rename(&old, dir).map_err(|e| ModelError::file(&old, e))?;
    }
    if complete(dir) && old.exists() {
        std::fs::remove_dir_all(&old).map_err(|e| ModelError::file(&old, e))?;
    }
    Ok(())
}

fn sibling(dir: &Path, what: &str) -> PathBuf {
    let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    dir.with_file_name(atomic::sibling_name(&name, what))
}

/// Reads a checkpoint's `config.json`.
pub fn read_config(dir: &Path) -> Result<CheckpointConfig> {
    let path = dir.join(CONFIG_FILE);
    let text = atomic::read_text(&path)
        .map_err(|e| ModelError::file(&path, format!("not a checkpoint directory ({e})")))?;
    serde_json::from_str(&text)
        .map_err(|e| ModelError::file(&path, format!("malformed checkpoint config: {e}")))
}

/// Loads a checkpoint directory: the network its config describes, with every variable
/// taken from its weights (a missing or misshapen one is an error).
pub fn load(dir: &Path, device: Device) -> Result<(OverlapNet, CheckpointConfig)> {
    let config = read_config(dir)?;
    let weights = dir.join(MODEL_FILE);
    // The weights must be the ones config.json describes (galleries trust that hash).
    let bytes =
        atomic::read_capped(&weights, atomic::DATA_LIMIT).map_err(|e| ModelError::file(&weights, e))?;
    let hash = format!("{:016x}", boxes::fnv1a64(&bytes));
    if hash != config.weights_fnv1a64 {
        return Err(ModelError::file(
            &weights,
            format!(
                "its hash {hash} is not the {} that config.json records: the weights were replaced or \
                 belong to another checkpoint",
                config.weights_fnv1a64
            ),
        ));
    }
    let net = OverlapNet::new(config.net.clone(), device)?;
    let report = apply_state_dict(&net.vs, crate::tensors::parse(&weights, &bytes)?);
    // Exactly the model's tensors: a box head's `fc2` under a vector config.json is refused too.
    if !report.missing.is_empty() || !report.mismatched.is_empty() || !report.unexpected.is_empty() {
        return Err(ModelError::file(&weights, format!("does not fit its config.json: {report}")));
    }
    Ok((net, config))
}

/// One checkpoint of an [`average`]: where it was and what it held.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AveragedSource {
    pub checkpoint: PathBuf,
    pub weights_fnv1a64: String,
    /// The training step it was written at, when `train` wrote it.
    pub step: Option<u64>,
}

/// The mean of the weights of several checkpoints of one network (stochastic weight
/// averaging, Izmailov et al. 2018, over a run's kept checkpoints): every variable,
/// batch-norm running statistics included, is the plain mean of the sources'. Late
/// checkpoints of one run lie in one basin, so their mean is a working network that does not
/// swing with the last step (docs/experiments/checkpoint-averaging.md, for what it scored); checkpoints
/// of unrelated runs (other seeds, other initial weights) do not average into one. The
/// sources must share one network config, and each may appear once. Returns the averaged
/// network, the sources in the order given, and the last source's training record.
pub fn average(
    dirs: &[PathBuf],
    device: Device,
) -> Result<(OverlapNet, Vec<AveragedSource>, Option<serde_json::Value>)> {
    let Some((first, rest)) = dirs.split_first() else {
        return Err(ModelError::Config("averaging needs at least one checkpoint".into()));
    };
    let (sum, config) = load(first, device)?;
    let mut sources = vec![source(first, &config)];
    let mut last_training = config.training.clone();
    let mut sum_vars = sum.vs.variables();
    for dir in rest {
        let (net, other) = load(dir, device)?;
        if other.net != config.net {
            return Err(ModelError::file(
                dir,
                format!("is another network than {} (its config.json's net differs)", first.display()),
            ));
        }
        if let Some(same) = sources.iter().find(|s| s.weights_fnv1a64 == other.weights_fnv1a64) {
            return Err(ModelError::file(
                dir,
                format!(
                    "holds the same weights as {}: each checkpoint counts once",
                    same.checkpoint.display()
                ),
            ));
        }
        let vars = net.vs.variables();
        for (name, total) in &mut sum_vars {
            // Same config, same variables: `load` checked every name and shape.
            let Some(add) = vars.get(name) else {
                return Err(ModelError::file(dir, format!("lacks the variable {name}")));
            };
            let _ = tch::no_grad(|| total.f_add_(add))?;
        }
        sources.push(source(dir, &other));
        last_training = other.training;
    }
    let n = sources.len() as f64;
    for total in sum_vars.values_mut() {
        let _ = tch::no_grad(|| total.f_div_scalar_(n))?;
    }
    Ok((sum, sources, last_training))
}

fn source(dir: &Path, config: &CheckpointConfig) -> AveragedSource {
    AveragedSource {
        checkpoint: dir.to_owned(),
        weights_fnv1a64: config.weights_fnv1a64.clone(),
        step: config.step(),
    }
}

/// The checkpoints a training run folder holds from step `from_step` on: its kept
/// `step-NNNNNN/` folders (`train --keep-every`) in step order, then `last/` when it is
/// newer than all of them (a run that ended on a kept step has the same weights in both).
pub fn run_checkpoints(run: &Path, from_step: u64) -> Result<Vec<PathBuf>> {
    let entries = std::fs::read_dir(run)
        .map_err(|e| ModelError::file(run, format!("not a training run folder ({e})")))?;
    let mut kept: Vec<(u64, PathBuf)> = Vec::new();
    for entry in entries {
        let path = entry.map_err(|e| ModelError::file(run, e))?.path();
        let step = path.file_name().and_then(|n| n.to_str()).and_then(|n| n.strip_prefix("step-"));
        if let Some(step) = step.and_then(|n| n.parse::<u64>().ok()) {
            if step >= from_step && complete(&path) {
                kept.push((step, path));
            }
        }
    }
    kept.sort();
    let last = run.join("last");
    let last_step = read_config(&last)?.step();
    let newest = kept.last().map(|(step, _)| *step);
    let mut dirs: Vec<PathBuf> = kept.into_iter().map(|(_, path)| path).collect();
    if last_step.is_some_and(|l| l >= from_step && newest.is_none_or(|n| l > n)) {
        dirs.push(last);
    }
    if dirs.is_empty() {
        return Err(ModelError::file(
            run,
            format!("has no checkpoint from step {from_step} on (train with --keep-every N to keep some)"),
        ));
    }
    Ok(dirs)
}

/// [`average`] written as the checkpoint `out`: its config.json's `training` is the last
/// source's, with `averaged_from` (the [`AveragedSource`]s) added, and it has no metrics
/// (`eval` them). `flip_average` sets [`NetConfig::flip_average`] on it. `out` may not be
/// one of the sources.
pub fn save_average(
    dirs: &[PathBuf],
    out: &Path,
    flip_average: bool,
    device: Device,
) -> Result<CheckpointConfig> {
    let out_real = out.canonicalize().ok();
    let is_out = |d: &PathBuf| d == out || (out_real.is_some() && d.canonicalize().ok() == out_real);
    if dirs.iter().any(is_out) {
        return Err(ModelError::file(out, "is one of the averaged checkpoints: write the average elsewhere"));
    }
    let (mut net, sources, last_training) = average(dirs, device)?;
    net.config.flip_average |= flip_average;
    let mut training = match last_training {
        Some(serde_json::Value::Object(map)) => map,
        _ => serde_json::Map::new(),
    };
    #[allow(clippy::expect_used, reason = "a derived Serialize of plain fields cannot fail")]
    training.insert("averaged_from".into(), serde_json::to_value(&sources).expect("sources serialise"));
    save(out, &net, Some(serde_json::Value::Object(training)), None, &|_| Ok(()))
}

/// What [`load_weights`] did with a weights file.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct WeightReport {
    /// Variables of the model that were set.
    pub loaded: usize,
    /// Variables of the model the file lacks (left as initialised).
    pub missing: Vec<String>,
    /// Tensors of the file the model has no place for.
    pub unexpected: Vec<String>,
    /// Names in both with different shapes (left as initialised).
    pub mismatched: Vec<String>,
    /// Batch-norm step counters (`*.num_batches_tracked`), which libtorch's C++ batch norm
    /// does not keep and which fixed-momentum batch norm never reads.
    pub ignored: usize,
}

impl std::fmt::Display for WeightReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let list = |v: &[String]| {
            let head: Vec<_> = v.iter().take(6).cloned().collect();
            if v.len() > 6 {
                format!("{} … ({} in all)", head.join(", "), v.len())
            } else {
                head.join(", ")
            }
        };
        write!(f, "{} tensors loaded", self.loaded)?;
        if self.ignored > 0 {
            write!(f, " ({} batch-norm counters ignored)", self.ignored)?;
        }
        for (what, v) in [
            ("missing from the file", &self.missing),
            ("not in the model", &self.unexpected),
            ("of another shape", &self.mismatched),
        ] {
            if !v.is_empty() {
                write!(f, "; {} {what}: {}", v.len(), list(v))?;
            }
        }
        Ok(())
    }
}

/// The converter of legacy and nested PyTorch checkpoints (`scripts/convert-weights.py` is
/// this file), run by the project's Python as `python - [--trust-pickle] IN OUT`.
pub const CONVERT_WEIGHTS_SCRIPT: &str = include_str!("../python/convert_weights.py");

/// `weights` as a file the trainer reads: the file itself, or — for a legacy (pre-1.6)
/// pickle or a checkpoint that nests its state dict, such as the authors' `.pth.tar` — its
/// conversion to `out/initial-weights.safetensors` by [`CONVERT_WEIGHTS_SCRIPT`] under
/// `python`. The converter loads tensors only, unless `trust_pickle` allows a full
/// unpickling (which runs whatever code the file holds).
pub fn readable_weights(weights: &Path, out: &Path, python: &Path, trust_pickle: bool) -> Result<PathBuf> {
    use std::io::Write as _;
    match read_state_dict(weights) {
        Ok(_) => return Ok(weights.to_owned()),
        Err(e) if !weights.exists() => return Err(e),
        Err(_) => {}
    }
    std::fs::create_dir_all(out).map_err(|e| ModelError::file(out, e))?;
    let converted = out.join("initial-weights.safetensors");
    let failed =
        |e: std::io::Error| ModelError::file(python, format!("cannot run the weights converter: {e}"));
    let mut child = std::process::Command::new(python)
        .arg("-")
        .args(trust_pickle.then_some("--trust-pickle"))
        .arg(weights)
        .arg(&converted)
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .map_err(failed)?;
    if let Some(mut stdin) = child.stdin.take() {
        stdin.write_all(CONVERT_WEIGHTS_SCRIPT.as_bytes()).map_err(failed)?;
    }
    let output = child.wait_with_output().map_err(failed)?;
    if !output.status.success() {
        return Err(ModelError::file(
            weights,
            format!(
                "not a state dict that libtorch reads directly, and converting it failed:\n{}",
                String::from_utf8_lossy(&output.stderr).trim()
            ),
        ));
    }
    eprintln!("{}", String::from_utf8_lossy(&output.stdout).trim());
    Ok(converted)
}

/// The tensors of a state dict file: `.safetensors`, or a PyTorch zip pickle of a flat state
/// dict (`.pth`, `.pt`, `.pth.tar`). Legacy (pre-1.6) pickles and checkpoints that nest the
/// state dict (`{"state_dict": …, "epoch": …}`) do not read here: convert them with
/// `scripts/convert-weights.py` (the `train` command does so itself).
pub fn read_state_dict(path: &Path) -> Result<Vec<(String, Tensor)>> {
    if !path.exists() {
        return Err(ModelError::file(path, "no such weights file"));
    }
    let is_safetensors = path.extension().is_some_and(|e| e == "safetensors");
    if is_safetensors {
        crate::tensors::read(path)
    } else {
        Tensor::loadz_multi(path).map_err(|e| ModelError::file(path, format!("cannot read the weights: {e}")))
    }
}

/// The name a state-dict key has in this crate's networks: without a `module.` prefix
/// (DataParallel), and with the authors' ResNet stem (`layer0` = conv1, bn1, relu, maxpool
/// as one `Sequential`) spelled as torchvision's `conv1` / `bn1`.
fn canonical_key(key: &str) -> String {
    let bare = key.strip_prefix("module.").unwrap_or(key);
    let (prefix, rest) = match bare.strip_prefix("encoder.") {
        Some(rest) => ("encoder.", rest),
        None => ("", bare),
    };
    let rest = match (rest.strip_prefix("layer0.0."), rest.strip_prefix("layer0.1.")) {
        (Some(tail), _) => format!("conv1.{tail}"),
        (_, Some(tail)) => format!("bn1.{tail}"),
        _ => rest.to_owned(),
    };
    format!("{prefix}{rest}")
}

/// Loads any compatible state dict into `net` ([`read_state_dict`]). Keys are matched as
/// they are, then with an `encoder.` prefix (torchvision checkpoints name the backbone's
/// tensors bare), after [`canonical_key`]. Everything that did not match is reported.
pub fn load_weights(net: &mut OverlapNet, path: &Path) -> Result<WeightReport> {
    load_weights_into(&net.vs, path)
}

/// [`load_weights`] into any variable store (a network that is not an [`OverlapNet`], such
/// as [`crate::descriptor::GlobalDescriptor`]'s backbone).
pub fn load_weights_into(vs: &tch::nn::VarStore, path: &Path) -> Result<WeightReport> {
    Ok(apply_state_dict(vs, read_state_dict(path)?))
}

/// Copies the tensors whose names match (see [`load_weights`]) into the store's variables.
fn apply_state_dict(vs: &tch::nn::VarStore, tensors: Vec<(String, Tensor)>) -> WeightReport {
    let mut vars = vs.variables();
    let mut report = WeightReport::default();
    let mut seen = BTreeMap::new();
    for (key, src) in tensors {
        if key.ends_with("num_batches_tracked") {
            report.ignored += 1;
            continue;
        }
        let bare = canonical_key(&key);
        let target = [bare.clone(), format!("encoder.{bare}")].into_iter().find(|k| vars.contains_key(k));
        match target.and_then(|name| vars.get_mut(&name).map(|dst| (name, dst))) {
            Some((name, dst)) => {
                if dst.size() != src.size() {
                    report.mismatched.push(format!("{key} {:?} vs {:?}", src.size(), dst.size()));
                } else {
                    tch::no_grad(|| dst.copy_(&src));
                    report.loaded += 1;
                }
                seen.insert(name, ());
            }
            None => report.unexpected.push(key),
        }
    }
    report.missing = vars.keys().filter(|k| !seen.contains_key(*k)).cloned().collect();
    report.missing.sort();
    report.unexpected.sort();
    report
}

#[cfg(test)]
mod tests {
    use super::canonical_key;

    #[test]
    fn released_and_data_parallel_names_map_to_torchvision() {
        assert_eq!(canonical_key("encoder.layer0.0.weight"), "encoder.conv1.weight");
        assert_eq!(canonical_key("encoder.layer0.1.running_var"), "encoder.bn1.running_var");
        assert_eq!(canonical_key("module.encoder.layer2.1.conv2.weight"), "encoder.layer2.1.conv2.weight");
        assert_eq!(canonical_key("layer0.0.weight"), "conv1.weight");
        assert_eq!(canonical_key("fc1.bias"), "fc1.bias");
        assert_eq!(canonical_key("encoder.layer0.10.weight"), "encoder.layer0.10.weight");
    }
}
