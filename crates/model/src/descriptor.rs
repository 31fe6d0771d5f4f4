//! An off-the-shelf global image descriptor, the retrieval a user would try before training
//! anything: the ImageNet EfficientNet-Lite0 backbone (the weights `scripts/setup-libtorch.sh`
//! converts), its last feature map pooled (GeM or mean) and L2-normalised, images ranked by
//! cosine similarity — hloc's NetVLAD / OpenIBL retrieval step with a backbone that never saw
//! an overlap. Symmetric by construction: it gives one score per pair, no direction.
use std::path::Path;

use tch::nn::VarStore;
use tch::{Device, Kind, Tensor};

use crate::backbone::BackboneKind;
use crate::checkpoint::load_weights_into;
use crate::data::ImageSet;
use crate::efficientnet::{efficientnet_lite0, EfficientNetLite};
use crate::error::{ModelError, Result};

/// How the feature map becomes one vector.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pooling {
    /// The spatial mean (what the backbone's classifier was trained on).
    Mean,
    /// Generalised mean (Radenović et al., TPAMI 2018): (mean xᵖ)^(1/p); p = 3 is the
    /// retrieval literature's usual value, between the mean (p = 1) and the max (p → ∞).
    Gem(f64),
}

impl Pooling {
    /// GeM with p = 3.
    pub const GEM: Pooling = Pooling::Gem(3.0);

    fn pool(self, map: &Tensor) -> Tensor {
        match self {
            Pooling::Mean => map.mean_dim([2i64, 3].as_slice(), false, Kind::Float),
            Pooling::Gem(p) => map
                .clamp_min(1e-6)
                .pow_tensor_scalar(p)
                .mean_dim([2i64, 3].as_slice(), false, Kind::Float)
                .pow_tensor_scalar(1.0 / p),
        }
    }
}

/// Image size (height, width) the descriptor reads: half of the data sets' VGA frames, about
/// 2.5× the pixels of the ImageNet training size.
pub const INPUT: [i64; 2] = [240, 320];

/// The ImageNet EfficientNet-Lite0 backbone as a global descriptor.
#[derive(Debug)]
pub struct GlobalDescriptor {
    vs: VarStore,
    net: EfficientNetLite,
    pooling: Pooling,
}

impl GlobalDescriptor {
    /// The backbone with the ImageNet weights of `weights` (the converted
    /// `efficientnet-lite0.safetensors`); a file that does not fill every backbone tensor is
    /// refused, since a half-random descriptor would rank silently badly.
    pub fn imagenet(weights: &Path, pooling: Pooling, device: Device) -> Result<Self> {
        let vs = VarStore::new(device);
        let net = efficientnet_lite0(&(vs.root() / "encoder"));
        let report = load_weights_into(&vs, weights)?;
        if !report.missing.is_empty() || !report.mismatched.is_empty() {
            return Err(ModelError::file(
                weights,
                format!("not the EfficientNet-Lite0 ImageNet weights (scripts/setup-libtorch.sh converts them): {report}"),
            ));
        }
        Ok(Self { vs, net, pooling })
    }

    /// The unit-length descriptors `[N, 1280]` of `images` (read at [`INPUT`]), `batch` at a
    /// time, on the CPU.
    pub fn describe(&self, images: &ImageSet, batch: usize) -> Tensor {
        let normalisation = BackboneKind::EfficientnetLite0.normalisation();
        let n = images.len() as i64;
        let mut parts = Vec::new();
        tch::no_grad(|| {
            for start in (0..n).step_by(batch.max(1)) {
                let idx: Vec<i64> = (start..(start + batch as i64).min(n)).collect();
                let x = normalisation.apply(&images.batch(&idx, self.vs.device()));
                let pooled = self.pooling.pool(&self.net.feature_map(&x, false));
                parts.push(unit_rows(&pooled).to_device(Device::Cpu));
            }
        });
        if parts.is_empty() {
            return Tensor::zeros([0, crate::efficientnet::FEATURES], (Kind::Float, Device::Cpu));
        }
        Tensor::cat(&parts, 0)
    }

    /// The cosine similarity of each of the first `queries` images of `images` with each of
    /// the others (the gallery), row-major `[queries × gallery]`.
    pub fn query_gallery_scores(&self, images: &ImageSet, queries: usize, batch: usize) -> Result<Vec<f32>> {
        if queries > images.len() {
            return Err(ModelError::Config(format!("{queries} queries in a set of {} images", images.len())));
        }
        let all = self.describe(images, batch);
        let nq = queries as i64;
        cosine_scores(&all.narrow(0, 0, nq), &all.narrow(0, nq, all.size()[0] - nq))
    }
}

/// Each row divided by its length (a zero row stays zero).
fn unit_rows(x: &Tensor) -> Tensor {
    x / x.norm_scalaropt_dim(2, [1i64].as_slice(), true).clamp_min(1e-12)
}

/// Cosine similarity of every query row with every gallery row of two unit-row matrices,
/// row-major `[queries × gallery]`.
pub fn cosine_scores(queries: &Tensor, gallery: &Tensor) -> Result<Vec<f32>> {
    let scores = queries.matmul(&gallery.transpose(0, 1));
    Ok(Vec::<f32>::try_from(scores.to_kind(Kind::Float).contiguous().flatten(0, -1))?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gem_is_between_the_mean_and_the_max_and_p_1_is_the_mean() {
        let map = Tensor::from_slice(&[0.0f32, 1.0, 2.0, 5.0]).view([1, 1, 2, 2]);
        let value = |p: Pooling| f64::try_from(p.pool(&map).view([-1]).get(0)).unwrap();
        assert!((value(Pooling::Mean) - 2.0).abs() < 1e-6);
        assert!((value(Pooling::Gem(1.0)) - 2.0).abs() < 1e-5);
        // (0 + 1 + 8 + 125) / 4 = 33.5, its cube root by hand.
        assert!((value(Pooling::GEM) - 33.5f64.cbrt()).abs() < 1e-4);
        assert!(value(Pooling::Gem(50.0)) < 5.0 && value(Pooling::Gem(50.0)) > 4.8);
    }

    #[test]
    fn cosine_scores_of_unit_rows() {
        let q = unit_rows(&Tensor::from_slice(&[3.0f32, 4.0, 0.0, 0.0]).view([2, 2]));
        let g = unit_rows(&Tensor::from_slice(&[1.0f32, 0.0, 0.0, 2.0, 1.0, 1.0]).view([3, 2]));
        let s = cosine_scores(&q, &g).unwrap();
        let h = std::f32::consts::FRAC_1_SQRT_2;
        let expected = [0.6, 0.8, 0.6 * h + 0.8 * h, 0.0, 0.0, 0.0];
        for (a, b) in s.iter().zip(expected) {
            assert!((a - b).abs() < 1e-6, "{s:?}");
        }
    }
}
