//! Adam with optional decoupled weight decay, with its state in plain tensors so that a
//! checkpoint can store it and `--resume` continues bit for bit.
use std::collections::BTreeMap;
use std::path::Path;

use tch::{nn, Tensor};

use crate::error::{ModelError, Result};

/// Adam's hyper-parameters.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AdamConfig {
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    /// Decoupled (AdamW) weight decay per unit learning rate; 0 is plain Adam.
    pub weight_decay: f64,
}

impl Default for AdamConfig {
    fn default() -> Self {
        AdamConfig { beta1: 0.9, beta2: 0.999, eps: 1e-8, weight_decay: 0.0 }
    }
}

/// The optimizer over a var store's trainable variables, in name order.
#[derive(Debug)]
pub struct Adam {
    config: AdamConfig,
    /// Steps taken (for the bias correction).
    pub steps: i64,
    params: BTreeMap<String, (Tensor, Tensor, Tensor)>,
}

impl Adam {
    /// Zero moments for every trainable variable of `vs`.
    #[must_use]
    pub fn new(vs: &nn::VarStore, config: AdamConfig) -> Self {
        let params = vs
            .variables()
            .into_iter()
            .filter(|(_, t)| t.requires_grad())
            .map(|(name, t)| {
                let (m, v) = (t.zeros_like(), t.zeros_like());
                (name, (t, m, v))
            })
            .collect();
        Adam { config, steps: 0, params }
    }

    /// Clears the gradients.
    pub fn zero_grad(&mut self) {
        for (p, _, _) in self.params.values_mut() {
            p.zero_grad();
        }
    }

    /// One update with learning rate `lr` from the gradients of the last backward pass.
    pub fn step(&mut self, lr: f64) {
        self.steps += 1;
        let AdamConfig { beta1, beta2, eps, weight_decay } = self.config;
        let bias1 = 1.0 - beta1.powi(self.steps as i32);
        let bias2 = 1.0 - beta2.powi(self.steps as i32);
        tch::no_grad(|| {
            for (p, m, v) in self.params.values_mut() {
                let g = p.grad();
                if !g.defined() {
                    continue;
                }
                // In place with two temporaries per tensor (tch does not expose libtorch's
                // fused Adam): m ← β1·m + (1 − β1)·g, v ← β2·v + (1 − β2)·g²,
                // p ← p·(1 − lr·wd) − lr·(m / b1) / (sqrt(v / b2) + ε).
                let _ = m.lerp_(&g, 1.0 - beta1);
                let _ = v.g_mul_scalar_(beta2);
                let _ = v.addcmul_(&g, &(&g * (1.0 - beta2)));
                let mut denominator = v.sqrt();
                let _ = denominator.g_div_scalar_(bias2.sqrt());
                let _ = denominator.g_add_scalar_(eps);
                // addcdiv_ adds m / denominator; folding −b1 / lr into it gives −lr·m̂ / (…).
                let _ = denominator.g_mul_scalar_(-bias1 / lr);
                if weight_decay > 0.0 {
                    let _ = p.g_mul_scalar_(1.0 - lr * weight_decay);
                }
                let _ = p.addcdiv_(&*m, &denominator);
            }
        });
    }

    /// Writes the moments (`m.<name>`, `v.<name>`) to a safetensors file.
    pub fn save(&self, path: &Path) -> Result<()> {
        let mut named: Vec<(String, &Tensor)> = Vec::with_capacity(2 * self.params.len());
        for (name, (_, m, v)) in &self.params {
            named.push((format!("m.{name}"), m));
            named.push((format!("v.{name}"), v));
        }
        crate::tensors::write(path, &named)
    }

    /// Reads what [`Adam::save`] wrote; every moment must be there with the right shape.
    pub fn load(&mut self, path: &Path, steps: i64) -> Result<()> {
        let stored: BTreeMap<String, Tensor> = crate::tensors::read(path)?.into_iter().collect();
        tch::no_grad(|| {
            for (name, (p, m, v)) in &mut self.params {
                for (prefix, dst) in [("m", &mut *m), ("v", &mut *v)] {
                    let key = format!("{prefix}.{name}");
                    let src = stored
                        .get(&key)
                        .ok_or_else(|| ModelError::file(path, format!("no optimizer state `{key}`")))?;
                    if src.size() != p.size() {
                        return Err(ModelError::file(
                            path,
                            format!("`{key}` has shape {:?}, the model {:?}", src.size(), p.size()),
                        ));
                    }
                    dst.copy_(src);
                }
            }
            Ok(())
        })?;
        self.steps = steps;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Three steps on gradients set through a linear loss, against the textbook update
    /// computed in f64 scalars.
    fn check(config: AdamConfig) {
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let start = [0.5f64, -1.0, 2.0, 0.0];
        let p = vs.root().var_copy("p", &Tensor::from_slice(&start.map(|x| x as f32)));
        let mut adam = Adam::new(&vs, config);
        let grads = [[0.1, -0.2, 0.3, 0.0], [1.0, 0.5, -0.5, 2.0], [-0.3, 0.0, 0.2, 1.0]];
        let lr = [1e-2, 5e-3, 2e-2];
        let (mut x, mut m, mut v) = (start, [0.0; 4], [0.0; 4]);
        for (step, g) in grads.iter().enumerate() {
            adam.zero_grad();
            (&p * Tensor::from_slice(&g.map(|x| x as f32))).sum(tch::Kind::Float).backward();
            adam.step(lr[step]);
            let t = (step + 1) as i32;
            for i in 0..4 {
                m[i] = config.beta1 * m[i] + (1.0 - config.beta1) * g[i];
                v[i] = config.beta2 * v[i] + (1.0 - config.beta2) * g[i] * g[i];
                let update = (m[i] / (1.0 - config.beta1.powi(t)))
                    / ((v[i] / (1.0 - config.beta2.powi(t))).sqrt() + config.eps);
                x[i] = x[i] * (1.0 - lr[step] * config.weight_decay) - lr[step] * update;
            }
        }
        let got = Vec::<f32>::try_from(&p).unwrap();
        for (a, b) in got.iter().zip(x) {
            assert!((f64::from(*a) - b).abs() < 1e-6, "{got:?} vs {x:?}");
        }
        assert_eq!(adam.steps, 3);
    }

    #[test]
    fn steps_match_the_textbook_update() {
        check(AdamConfig::default());
        check(AdamConfig { weight_decay: 0.1, ..AdamConfig::default() });
    }
}
