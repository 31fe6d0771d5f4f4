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
    let bytes = std::fs::read(&weights).map_err(|e| ModelError::file(&weights, e))?;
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
    dir.with_file_name(format!(".{name}.{what}"))
}

/// Reads a checkpoint's `config.json`.
pub fn read_config(dir: &Path) -> Result<CheckpointConfig> {
    let path = dir.join(CONFIG_FILE);
    let text = std::fs::read_to_string(&path)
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
    let bytes = std::fs::read(&weights).map_err(|e| ModelError::file(&weights, e))?;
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
    let mut net = OverlapNet::new(config.net.clone(), device)?;
    let report = apply_state_dict(&mut net, crate::tensors::parse(&weights, &bytes)?);
    // Exactly the model's tensors: a box head's `fc2` under a vector config.json is refused too.
    if !report.missing.is_empty() || !report.mismatched.is_empty() || !report.unexpected.is_empty() {
        return Err(ModelError::file(&weights, format!("does not fit its config.json: {report}")));
    }
    Ok((net, config))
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
    Ok(apply_state_dict(net, read_state_dict(path)?))
}

/// Copies the tensors whose names match (see [`load_weights`]) into `net`'s variables.
fn apply_state_dict(net: &mut OverlapNet, tensors: Vec<(String, Tensor)>) -> WeightReport {
    let mut vars = net.vs.variables();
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
