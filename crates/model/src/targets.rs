//! Training and evaluation targets from the ground-truth job's `pairs.csv`: dense matrices
//! of directed NSO and frustum overlap (NaN where a pair was not computed).
use std::collections::HashMap;
use std::path::Path;

use rand::seq::SliceRandom;
use rand::SeedableRng;
use serde::{Deserialize, Serialize};

use crate::error::{ModelError, Result};

/// Which overlap a model learns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Target {
    /// The normalized surface overlap (the paper's).
    Nso,
    /// The frustum overlap (the paper's frustum-trained vector baseline).
    Frustum,
}

/// Directed overlaps between named frames; `value(i, j)` is overlap(i→j).
#[derive(Debug, Clone, PartialEq)]
pub struct OverlapTargets {
    pub names: Vec<String>,
    nso: Vec<f32>,
    frustum: Vec<f32>,
}

impl OverlapTargets {
    /// Reads a `pairs.csv` of `boxoverlap overlap`. Frames are ordered by name; a NaN or
    /// out-of-range overlap is an error naming the row.
    pub fn read_pair_csv(path: &Path) -> Result<Self> {
        let records = scenes::pairs::read_pair_csv(path)?;
        if records.is_empty() {
            return Err(ModelError::file(path, "no pairs"));
        }
        let mut names: Vec<String> =
            records.iter().flat_map(|r| [r.name_a.clone(), r.name_b.clone()]).collect();
        names.sort();
        names.dedup();
        Self::from_records(path, names, &records, |_, _| false)
    }

    /// The targets of an `overlap` output folder, dense or sparse ([`scenes::pairs::ListedPairs`]):
    /// with a sparse listing, the unlisted pairs of the job have NSO exactly 0 (their frustum
    /// overlap is not recorded: NaN).
    pub fn from_listed(listed: &scenes::pairs::ListedPairs) -> Result<Self> {
        let mut order: Vec<usize> = (0..listed.names.len()).collect();
        order.sort_by(|&a, &b| listed.names[a].cmp(&listed.names[b]));
        let names = order.iter().map(|&i| listed.names[i].clone()).collect();
        Self::from_records(Path::new("pairs.csv"), names, &listed.records, |i, j| {
            listed.unlisted_is_zero(order[i], order[j])
        })
    }

    /// Targets over `names` (sorted) from `records` (rows of `path`): NSO and frustum
    /// overlap both ways per record, NSO 0 where `unlisted_zero(i, j)` says an unlisted pair
    /// is, NaN elsewhere, 1 on the diagonal. A NaN or out-of-range overlap, or a record of a
    /// frame not in `names`, is an error naming the row.
    fn from_records(
        path: &Path,
        names: Vec<String>,
        records: &[scenes::pairs::PairRecord],
        unlisted_zero: impl Fn(usize, usize) -> bool,
    ) -> Result<Self> {
        let index: HashMap<&str, usize> = names.iter().enumerate().map(|(i, n)| (n.as_str(), i)).collect();
        let n = names.len();
        let (mut nso, mut frustum) = (vec![f32::NAN; n * n], vec![f32::NAN; n * n]);
        for i in 0..n {
            for j in 0..n {
                if i == j {
                    nso[i * n + i] = 1.0;
                    frustum[i * n + i] = 1.0;
                } else if unlisted_zero(i, j) {
                    nso[i * n + j] = 0.0;
                }
            }
        }
        for (row, r) in records.iter().enumerate() {
            for v in [r.nso_ab, r.nso_ba, r.frustum_ab, r.frustum_ba] {
                if !(0.0..=1.0).contains(&v) {
                    return Err(ModelError::file(
                        path,
                        format!("row {}: overlap {v} is not in [0, 1]", row + 2),
                    ));
                }
            }
            let (Some(&a), Some(&b)) = (index.get(r.name_a.as_str()), index.get(r.name_b.as_str())) else {
                return Err(ModelError::file(
                    path,
                    format!("row {}: a frame that nso.names.txt does not list", row + 2),
                ));
            };
            nso[a * n + b] = r.nso_ab as f32;
            nso[b * n + a] = r.nso_ba as f32;
            frustum[a * n + b] = r.frustum_ab as f32;
            frustum[b * n + a] = r.frustum_ba as f32;
        }
        Ok(OverlapTargets { names, nso, frustum })
    }

    /// The targets among the frames whose (sorted) position and name pass `keep`.
    #[must_use]
    pub fn select(&self, keep: impl Fn(usize, &str) -> bool) -> OverlapTargets {
        let n = self.len();
        let kept: Vec<usize> = (0..n).filter(|&i| keep(i, &self.names[i])).collect();
        let pick = |m: &[f32]| kept.iter().flat_map(|&i| kept.iter().map(move |&j| m[i * n + j])).collect();
        OverlapTargets {
            names: kept.iter().map(|&i| self.names[i].clone()).collect(),
            nso: pick(&self.nso),
            frustum: pick(&self.frustum),
        }
    }

    /// Positions of the frames that `names` does not name (in order): the queries of a
    /// retrieval score when `names` are the frames trained on.
    #[must_use]
    pub fn positions_not_in(&self, names: &[String]) -> Vec<usize> {
        let names: std::collections::HashSet<&str> = names.iter().map(String::as_str).collect();
        (0..self.len()).filter(|&i| !names.contains(self.names[i].as_str())).collect()
    }

    /// Number of frames.
    #[must_use]
    pub fn len(&self) -> usize {
        self.names.len()
    }

    /// Whether there are no frames.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }

    /// The row-major `n × n` matrix of `target`, 1 on the diagonal.
    #[must_use]
    pub fn matrix(&self, target: Target) -> &[f32] {
        match target {
            Target::Nso => &self.nso,
            Target::Frustum => &self.frustum,
        }
    }

    /// overlap(i→j) of `target`.
    #[must_use]
    pub fn value(&self, target: Target, i: usize, j: usize) -> f32 {
        self.matrix(target)[i * self.len() + j]
    }

    /// Number of known directed pairs (off the diagonal).
    #[must_use]
    pub fn known_pairs(&self) -> usize {
        let n = self.len();
        (0..n)
            .flat_map(|i| (0..n).map(move |j| (i, j)))
            .filter(|&(i, j)| i != j && self.nso[i * n + j].is_finite())
            .count()
    }

    /// `count` distinct unordered pairs (i < j) with both directions known, drawn uniformly
    /// with `seed`, each with its NSO both ways: the paper's "random test pairs". All of them
    /// when fewer exist.
    #[must_use]
    pub fn sample_pairs(&self, count: usize, seed: u64) -> Vec<(usize, usize, [f32; 2])> {
        let n = self.len();
        let mut all: Vec<(usize, usize)> = (0..n)
            .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
            .filter(|&(i, j)| self.nso[i * n + j].is_finite() && self.nso[j * n + i].is_finite())
            .collect();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        all.shuffle(&mut rng);
        all.truncate(count);
        all.sort_unstable();
        all.into_iter().map(|(i, j)| (i, j, [self.nso[i * n + j], self.nso[j * n + i]])).collect()
    }

    /// A content hash of the names and both matrices, recorded with trained models.
    #[must_use]
    pub fn hash(&self) -> u64 {
        let mut bytes: Vec<u8> = self.names.join("\n").into_bytes();
        for v in self.nso.iter().chain(&self.frustum) {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        boxes::fnv1a64(&bytes)
    }
}
