//! Images decoded and resized once, kept as one `u8` tensor, cached on disk; batches with
//! augmentation drawn from it.
use std::path::{Path, PathBuf};

use rand::Rng;
use rayon::prelude::*;
use tch::{Device, Kind, Tensor};

use crate::error::{ModelError, Result};

/// Named images at one input size: `pixels` is `[N, 3, H, W]` `u8` on the CPU.
#[derive(Debug)]
pub struct ImageSet {
    pub names: Vec<String>,
    pub pixels: Tensor,
}

/// Decodes one image and resizes it (anisotropically, triangle filter) to `[h, w]`; the
/// error names the file.
pub fn load_image(path: &Path, [h, w]: [i64; 2]) -> Result<Vec<u8>> {
    let img =
        image::open(path).map_err(|e| ModelError::file(path, format!("cannot decode the image: {e}")))?;
    let rgb =
        image::imageops::resize(&img.to_rgb8(), w as u32, h as u32, image::imageops::FilterType::Triangle);
    // HWC → CHW.
    let (hw, raw) = ((h * w) as usize, rgb.into_raw());
    let mut chw = vec![0u8; 3 * hw];
    for (i, px) in raw.chunks_exact(3).enumerate() {
        for c in 0..3 {
            chw[c * hw + i] = px[c];
        }
    }
    Ok(chw)
}

impl ImageSet {
    /// The images of `sets` one after the other (the names and pixels of each in order; one
    /// set is returned as it is).
    pub fn concat(mut sets: Vec<ImageSet>) -> Result<ImageSet> {
        match sets.len() {
            0 => Err(ModelError::Data("no images to join".into())),
            1 => Ok(sets.remove(0)),
            _ => {
                let pixels = Tensor::cat(&sets.iter().map(|s| &s.pixels).collect::<Vec<_>>(), 0);
                Ok(ImageSet { names: sets.into_iter().flat_map(|s| s.names).collect(), pixels })
            }
        }
    }

    /// The images of the frames `names` of `scene`, decoded at `input` ([`ImageSet::load`]).
    pub fn load_frames(
        scene: &scenes::Scene,
        names: &[String],
        input: [i64; 2],
        cache_dir: Option<&Path>,
    ) -> Result<Self> {
        let by_name: std::collections::HashMap<&str, &Path> =
            scene.frames.iter().map(|f| (f.name.as_str(), f.image.as_path())).collect();
        let items = names
            .iter()
            .map(|n| match by_name.get(n.as_str()) {
                Some(p) => Ok((n.clone(), p.to_path_buf())),
                None => Err(ModelError::FrameNotInScene { frame: n.clone(), scene: scene.root.clone() }),
            })
            .collect::<Result<Vec<_>>>()?;
        Self::load(&items, input, cache_dir)
    }

    /// Loads `(name, path)` images at `input` = `[h, w]`, in parallel. With `cache_dir`, the
    /// decoded set is stored there under a key of the names, paths, file sizes, modification
    /// times and size, and read back on the next call instead of decoding again.
    pub fn load(items: &[(String, PathBuf)], input: [i64; 2], cache_dir: Option<&Path>) -> Result<Self> {
        if items.is_empty() {
            return Err(ModelError::Data("no images to load".into()));
        }
        let [h, w] = input;
        let per_image = (3 * h * w) as usize;
        let cache = cache_dir.map(|dir| dir.join(format!("images-{h}x{w}-{:016x}.u8", cache_key(items))));
        let names: Vec<String> = items.iter().map(|(n, _)| n.clone()).collect();
        let shape = [items.len() as i64, 3, h, w];
        if let Some(bytes) = cache.as_ref().and_then(|c| atomic::read_capped(c, atomic::DATA_LIMIT).ok()) {
            if bytes.len() == per_image * items.len() {
                return Ok(ImageSet { names, pixels: Tensor::from_slice(&bytes).view(shape) });
            }
        }
        let decoded: Vec<Vec<u8>> =
            items.par_iter().map(|(_, p)| load_image(p, input)).collect::<Result<_>>()?;
        let bytes = decoded.concat();
        if let Some(cache) = &cache {
            scenes::atomic::write_bytes_atomic(cache, &bytes)?;
        }
        Ok(ImageSet { names, pixels: Tensor::from_slice(&bytes).view(shape) })
    }

    /// Number of images.
    #[must_use]
    pub fn len(&self) -> usize {
        self.names.len()
    }

    /// Whether the set is empty.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }

    /// The images at `indices` as floats in [0, 1] on `device`, `[B, 3, H, W]`.
    pub fn batch(&self, indices: &[i64], device: Device) -> Tensor {
        let idx = Tensor::from_slice(indices);
        self.pixels.index_select(0, &idx).to_device(device).to_kind(Kind::Float) / 255.0
    }
}

fn cache_key(items: &[(String, PathBuf)]) -> u64 {
    let mut text = String::new();
    for (name, path) in items {
        let meta = std::fs::metadata(path).ok();
        let size = meta.as_ref().map_or(0, std::fs::Metadata::len);
        let mtime = meta
            .and_then(|m| m.modified().ok())
            .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
            .map_or(0, |d| d.as_nanos());
        text.push_str(&format!("{name}\t{}\t{size}\t{mtime}\n", path.display()));
    }
    boxes::fnv1a64(text.as_bytes())
}

/// Augmentations that leave NSO unchanged: a horizontal flip (the same pixels, so the same
/// share of them overlaps) and photometric changes.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Augment {
    /// Probability of a horizontal flip per image.
    pub flip: f64,
    /// Brightness and contrast factors drawn from [1 − j, 1 + j] per image.
    pub jitter: f64,
}

impl Default for Augment {
    fn default() -> Self {
        Augment { flip: 0.5, jitter: 0.2 }
    }
}

impl Augment {
    /// None at all (evaluation).
    pub const NONE: Augment = Augment { flip: 0.0, jitter: 0.0 };

    /// Applies the augmentation to a float batch `[B, 3, H, W]` in [0, 1].
    pub fn apply(&self, x: &Tensor, rng: &mut impl Rng) -> Tensor {
        let b = x.size()[0];
        if self.flip <= 0.0 && self.jitter <= 0.0 {
            return x.shallow_clone();
        }
        let flips: Vec<bool> = (0..b).map(|_| rng.random_bool(self.flip.clamp(0.0, 1.0))).collect();
        let draw = |rng: &mut dyn rand::RngCore| 1.0 + self.jitter * (2.0 * rng.random::<f64>() - 1.0);
        let brightness: Vec<f32> = (0..b).map(|_| draw(rng) as f32).collect();
        let contrast: Vec<f32> = (0..b).map(|_| draw(rng) as f32).collect();
        let device = x.device();
        let mask = Tensor::from_slice(&flips).view([b, 1, 1, 1]).to_device(device);
        let x = x.flip([3]).where_self(&mask, x);
        let mean = x.mean_dim([1i64, 2, 3].as_slice(), true, Kind::Float);
        let c = Tensor::from_slice(&contrast).view([b, 1, 1, 1]).to_device(device);
        let k = Tensor::from_slice(&brightness).view([b, 1, 1, 1]).to_device(device);
        (((x - &mean) * c + mean) * k).clamp(0.0, 1.0)
    }
}
