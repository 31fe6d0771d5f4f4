//! Shared fixtures: tiny image sets and ground truth written to a temporary folder.
#![allow(dead_code)]
use std::path::Path;

use model::data::ImageSet;
use model::OverlapTargets;
use rand::{Rng, SeedableRng};
use scenes::pairs::{write_pair_csv, PairRecord};
use tch::Tensor;

/// `n` random images of `[h, w]` named `f0`, `f1`, ….
pub fn random_images(n: usize, [h, w]: [i64; 2], seed: u64) -> ImageSet {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let bytes: Vec<u8> = (0..n as i64 * 3 * h * w).map(|_| rng.random()).collect();
    ImageSet {
        names: (0..n).map(|i| format!("f{i}")).collect(),
        pixels: Tensor::from_slice(&bytes).view([n as i64, 3, h, w]),
    }
}

/// All pairs of `n` frames with overlaps that fall off with index distance, asymmetric.
pub fn ground_truth(dir: &Path, n: usize) -> OverlapTargets {
    let mut records = Vec::new();
    for a in 0..n {
        for b in a + 1..n {
            let d = (b - a) as f64;
            records.push(PairRecord {
                name_a: format!("f{a}"),
                name_b: format!("f{b}"),
                nso_ab: (1.0 - 0.2 * d).max(0.0),
                nso_ba: (0.8 - 0.25 * d).max(0.0),
                hits_ab: 0,
                hits_ba: 0,
                points_a: 100,
                points_b: 100,
                frustum_ab: 0.5,
                frustum_ba: 0.5,
                measures: Default::default(),
            });
        }
    }
    let csv = dir.join("pairs.csv");
    write_pair_csv(&csv, &[], &records).unwrap();
    OverlapTargets::read_pair_csv(&csv).unwrap()
}
