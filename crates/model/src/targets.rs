//! Training and evaluation targets from the ground-truth job's `pairs.csv`: dense matrices
//! of directed NSO, frustum overlap and the measures on request the file holds (NaN where a
//! pair was not computed).
use std::collections::HashMap;
use std::path::Path;

use rand::seq::SliceRandom;
use rand::SeedableRng;

use crate::error::{ModelError, Result};

/// Which overlap a model learns: NSO (the paper's), the frustum overlap (the paper's
/// frustum-trained vector baseline), or a measure on request of the ground truth
/// (`overlap --measure`).
pub type Target = scenes::Measure;

/// NSO, the frustum overlap, then `measures` (measures on request): the order of the matrices
/// [`OverlapTargets`] builds, one per target.
fn matrix_order(measures: &[Target]) -> Vec<Target> {
    [Target::Nso, Target::Frustum].into_iter().chain(measures.iter().copied()).collect()
}

/// Directed overlaps between named frames; `value(i, j)` is overlap(i→j). Frames read from
/// one ground truth are sorted by name; [`OverlapTargets::combine`] keeps its parts' order.
#[derive(Debug, Clone, PartialEq)]
pub struct OverlapTargets {
    pub names: Vec<String>,
    nso: Vec<f32>,
    frustum: Vec<f32>,
    /// The measures on request, each `n × n`.
    measures: Vec<(Target, Vec<f32>)>,
    /// What `nso` holds ([`OverlapTargets::scored_by`]).
    truth: Target,
}

impl OverlapTargets {
    /// The targets of an `overlap` output folder (dense or sparse outputs), or of a pairs.csv.
    pub fn read(path: &Path) -> Result<Self> {
        if scenes::pairs::ListedPairs::is_sparse_folder(path) {
            return Self::from_listed(&scenes::pairs::ListedPairs::read(path)?);
        }
        let csv = if path.is_dir() { path.join("pairs.csv") } else { path.to_owned() };
        Self::read_pair_csv(&csv)
    }

    /// Reads a `pairs.csv` of `boxoverlap overlap`. Frames are ordered by name; a NaN or
    /// out-of-range overlap is an error naming the row.
    pub fn read_pair_csv(path: &Path) -> Result<Self> {
        let (measures, records) = scenes::pairs::read_pair_csv_with_measures(path)?;
        if records.is_empty() {
            return Err(ModelError::file(path, "no pairs"));
        }
        let mut names: Vec<String> =
            records.iter().flat_map(|r| [r.name_a.clone(), r.name_b.clone()]).collect();
        names.sort();
        names.dedup();
        Self::from_records(path, names, &measures, &records, |_, _| false)
    }

    /// The targets of an `overlap` output folder, dense or sparse ([`scenes::pairs::ListedPairs`]):
    /// with a sparse listing, the unlisted pairs of the job have NSO exactly 0 (their frustum
    /// overlap is not recorded: NaN).
    pub fn from_listed(listed: &scenes::pairs::ListedPairs) -> Result<Self> {
        let mut order: Vec<usize> = (0..listed.names.len()).collect();
        order.sort_by(|&a, &b| listed.names[a].cmp(&listed.names[b]));
        let names = order.iter().map(|&i| listed.names[i].clone()).collect();
        Self::from_records(Path::new("pairs.csv"), names, &listed.measures, &listed.records, |i, j| {
            listed.unlisted_is_zero(order[i], order[j])
        })
    }

    /// Targets over `names` (sorted) from `records` (rows of `path`): NSO, frustum overlap
    /// and each of `measures` both ways per record; NSO and the measures 0 where
    /// `unlisted_zero(i, j)` says an unlisted pair is, NaN elsewhere, 1 on the diagonal. A NaN
    /// or out-of-range overlap, or a record of a frame not in `names`, is an error naming the
    /// row; a measure a record lacks stays NaN. A measure that is not an overlap (D2-Net's
    /// scale ratio, `sfm-scale`) is no target: it is left out.
    fn from_records(
        path: &Path,
        names: Vec<String>,
        measures: &[Target],
        records: &[scenes::pairs::PairRecord],
        unlisted_zero: impl Fn(usize, usize) -> bool,
    ) -> Result<Self> {
        let measures: Vec<Target> = measures.iter().copied().filter(|m| m.is_overlap()).collect();
        let measures = &measures[..];
        let index: HashMap<&str, usize> = names.iter().enumerate().map(|(i, n)| (n.as_str(), i)).collect();
        let n = names.len();
        let all = matrix_order(measures);
        let mut matrices = vec![vec![f32::NAN; n * n]; all.len()];
        for (m, matrix) in all.iter().zip(&mut matrices) {
            for i in 0..n {
                for j in 0..n {
                    if i == j {
                        matrix[i * n + i] = 1.0;
                    } else if *m != Target::Frustum && unlisted_zero(i, j) {
                        matrix[i * n + j] = 0.0;
                    }
                }
            }
        }
        for (row, r) in records.iter().enumerate() {
            let (Some(&a), Some(&b)) = (index.get(r.name_a.as_str()), index.get(r.name_b.as_str())) else {
                return Err(ModelError::file(
                    path,
                    format!("row {}: a frame that nso.names.txt does not list", row + 2),
                ));
            };
            for (m, matrix) in all.iter().zip(&mut matrices) {
                // A direction the record lacks stays NaN.
                for (v, at) in r.measure(*m).into_iter().zip([a * n + b, b * n + a]) {
                    let Some(v) = v else { continue };
                    if !(0.0..=1.0).contains(&v) {
                        return Err(ModelError::file(
                            path,
                            format!("row {}: overlap {v} ({m}) is not in [0, 1]", row + 2),
                        ));
                    }
                    matrix[at] = v as f32;
                }
            }
        }
        Ok(Self::from_matrices(names, measures, matrices, Target::Nso))
    }

    /// One target set from several, for training on several scenes at once: the frames of
    /// each part in order, named `prefix + name`. Between parts of different `place`s (other
    /// scenes, which share no surface) both overlaps are exactly 0 — negatives the model
    /// learns from; between parts of the same place they are unknown (NaN), since those
    /// frames may overlap. A name that occurs twice is an error.
    pub fn combine(parts: &[(&OverlapTargets, &str, usize)]) -> Result<Self> {
        let names: Vec<String> = parts
            .iter()
            .flat_map(|(t, prefix, _)| t.names.iter().map(move |n| format!("{prefix}{n}")))
            .collect();
        let mut seen = std::collections::HashSet::new();
        if let Some(dup) = names.iter().find(|n| !seen.insert(n.as_str())) {
            return Err(ModelError::Data(format!(
                "frame {dup:?} is in two training sets; give them other prefixes"
            )));
        }
        let total = names.len();
        // The measures on request that every part has.
        let measures: Vec<Target> = parts.first().map_or_else(Vec::new, |(first, _, _)| {
            first
                .measures
                .iter()
                .map(|(m, _)| *m)
                .filter(|m| parts.iter().all(|(t, _, _)| t.has(*m)))
                .collect()
        });
        let all = matrix_order(&measures);
        let mut matrices = vec![vec![f32::NAN; total * total]; all.len()];
        let starts: Vec<usize> = parts
            .iter()
            .scan(0, |start, (t, _, _)| {
                let here = *start;
                *start += t.len();
                Some(here)
            })
            .collect();
        for (a, &(ta, _, place_a)) in parts.iter().enumerate() {
            for (b, &(tb, _, place_b)) in parts.iter().enumerate() {
                for i in 0..ta.len() {
                    for j in 0..tb.len() {
                        let at = (starts[a] + i) * total + starts[b] + j;
                        for (m, matrix) in all.iter().zip(&mut matrices) {
                            if a == b {
                                matrix[at] = ta.value(*m, i, j);
                            } else if place_a != place_b {
                                matrix[at] = 0.0;
                            }
                        }
                    }
                }
            }
        }
        // Parts scored by another measure are combined by what their `nso` holds.
        let truth = parts.first().map_or(Target::Nso, |(t, _, _)| t.truth);
        Ok(Self::from_matrices(names, &measures, matrices, truth))
    }

    /// Targets from one matrix per target of [`matrix_order`]`(measures)`, in that order.
    fn from_matrices(
        names: Vec<String>,
        measures: &[Target],
        matrices: Vec<Vec<f32>>,
        truth: Target,
    ) -> Self {
        let mut matrices = matrices.into_iter();
        let (nso, frustum) = (matrices.next().unwrap_or_default(), matrices.next().unwrap_or_default());
        let measures = measures.iter().copied().zip(matrices).collect();
        OverlapTargets { names, nso, frustum, measures, truth }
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
            measures: self.measures.iter().map(|(m, values)| (*m, pick(values))).collect(),
            truth: self.truth,
        }
    }

    /// The same targets with `target` in NSO's place: what [`OverlapTargets::sample_pairs`],
    /// the Table-1 rows and the retrieval score then measure against (`eval --target`). An
    /// error names the measures the targets hold when they lack `target`.
    pub fn scored_by(mut self, target: Target) -> Result<Self> {
        self.require(target)?;
        if target != Target::Nso {
            self.nso = self.matrix(target).to_vec();
            self.truth = target;
        }
        Ok(self)
    }

    /// What [`OverlapTargets::matrix`] of [`Target::Nso`] holds: NSO, or the measure
    /// [`OverlapTargets::scored_by`] put in its place.
    #[must_use]
    pub fn truth(&self) -> Target {
        self.truth
    }

    /// Whether the targets hold `target` (NSO and the frustum overlap always; a measure on
    /// request when the ground truth computed it).
    #[must_use]
    pub fn has(&self, target: Target) -> bool {
        target.always_computed() || self.measures.iter().any(|(m, _)| *m == target)
    }

    /// The measures on request the targets hold.
    #[must_use]
    pub fn measures(&self) -> Vec<Target> {
        self.measures.iter().map(|(m, _)| *m).collect()
    }

    /// An error unless the targets hold `target`, saying how to compute it, or why it cannot
    /// be a target (a measure that is not an overlap in [0, 1]).
    pub fn require(&self, target: Target) -> Result<()> {
        if let Some(why) = target.not_an_overlap() {
            return Err(ModelError::Data(why));
        }
        if self.has(target) {
            return Ok(());
        }
        Err(ModelError::Data(
            scenes::pairs::missing_measure(Path::new("the ground truth"), target, &self.measures())
                .to_string(),
        ))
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

    /// The row-major `n × n` matrix of `target`, 1 on the diagonal; empty when the targets
    /// lack it ([`OverlapTargets::require`] it first).
    #[must_use]
    pub fn matrix(&self, target: Target) -> &[f32] {
        match target {
            Target::Nso => &self.nso,
            Target::Frustum => &self.frustum,
            _ => self.measures.iter().find(|(m, _)| *m == target).map_or(&[], |(_, values)| values),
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
        // The measures on request (none in older ground truths, whose hashes stay the same).
        for (m, values) in &self.measures {
            bytes.extend_from_slice(m.column().as_bytes());
            values.iter().for_each(|v| bytes.extend_from_slice(&v.to_le_bytes()));
        }
        boxes::fnv1a64(&bytes)
    }

    /// [`OverlapTargets::hash`] as 16 hex digits: the ground truth's identity as a trained
    /// model records it (`data_hash`) and `eval --json` too (`gt_hash`), so the two compare.
    #[must_use]
    pub fn hash_hex(&self) -> String {
        format!("{:016x}", self.hash())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pair(a: &str, b: &str, nso: [f64; 2], frustum: [f64; 2]) -> scenes::pairs::PairRecord {
        scenes::pairs::PairRecord {
            name_a: a.into(),
            name_b: b.into(),
            nso_ab: nso[0],
            nso_ba: nso[1],
            hits_ab: 0,
            hits_ba: 0,
            points_a: 0,
            points_b: 0,
            frustum_ab: frustum[0],
            frustum_ba: frustum[1],
            measures: Default::default(),
        }
    }

    fn targets(names: &[&str], records: &[scenes::pairs::PairRecord]) -> OverlapTargets {
        let names = names.iter().map(|n| (*n).to_owned()).collect();
        OverlapTargets::from_records(Path::new("pairs.csv"), names, &[], records, |_, _| false).unwrap()
    }

    #[test]
    fn combined_sets_keep_their_pairs_and_know_other_places_are_disjoint() {
        let kitchen = targets(&["a", "b"], &[pair("a", "b", [0.7, 0.4], [0.8, 0.6])]);
        let rooms = targets(&["a", "c"], &[pair("a", "c", [0.2, 0.9], [0.3, 0.5])]);
        let again = targets(&["d"], &[]);
        let all =
            OverlapTargets::combine(&[(&kitchen, "", 0), (&rooms, "synth:", 1), (&again, "k2:", 0)]).unwrap();
        assert_eq!(all.names, ["a", "b", "synth:a", "synth:c", "k2:d"]);
        let v = |t, i, j| all.value(t, i, j);
        // Within a part: as it was, both targets, both directions.
        assert_eq!((v(Target::Nso, 0, 1), v(Target::Nso, 1, 0)), (0.7, 0.4));
        assert_eq!((v(Target::Frustum, 2, 3), v(Target::Frustum, 3, 2)), (0.3, 0.5));
        assert_eq!((v(Target::Nso, 2, 3), v(Target::Nso, 3, 2)), (0.2, 0.9));
        // Other places: exactly 0 both ways; the same place in another part: unknown.
        for (i, j) in [(0, 2), (3, 1), (4, 3), (2, 4)] {
            assert_eq!((v(Target::Nso, i, j), v(Target::Frustum, i, j)), (0.0, 0.0), "{i}→{j}");
        }
        for (i, j) in [(0, 4), (4, 1)] {
            assert!(v(Target::Nso, i, j).is_nan() && v(Target::Frustum, i, j).is_nan(), "{i}→{j}");
        }
        assert!((0..5).all(|i| v(Target::Nso, i, i) == 1.0));
        // 2 + 2 known within parts, 2·(2·2 + 2·1) across places.
        assert_eq!(all.known_pairs(), 2 + 2 + 12);
        let clash = OverlapTargets::combine(&[(&kitchen, "", 0), (&kitchen, "", 1)]).unwrap_err();
        assert!(clash.to_string().contains("\"a\""), "{clash}");
    }

    #[test]
    fn measures_on_request_are_targets_that_combine_and_select_like_nso() {
        let mut record = pair("a", "b", [0.7, 0.4], [0.8, 0.6]);
        record.measures.0.set(Target::Superglue, 0.25);
        record.measures.1.set(Target::Superglue, 0.5);
        let names: Vec<String> = vec!["a".into(), "b".into()];
        let with =
            OverlapTargets::from_records(Path::new("p"), names, &[Target::Superglue], &[record], |_, _| {
                false
            })
            .unwrap();
        assert!(with.has(Target::Superglue) && !with.has(Target::Reprojection) && with.has(Target::Frustum));
        assert_eq!((with.value(Target::Superglue, 0, 1), with.value(Target::Superglue, 1, 0)), (0.25, 0.5));
        let e = with.require(Target::Mapanything).unwrap_err().to_string();
        assert!(e.contains("no mapanything (it has nso, frustum, superglue)"), "{e}");
        let picked = with.select(|_, name| name == "b");
        assert_eq!(picked.matrix(Target::Superglue), &[1.0]);
        let other = with.select(|_, _| true);
        let both = OverlapTargets::combine(&[(&with, "", 0), (&other, "x:", 1)]).unwrap();
        assert_eq!(both.value(Target::Superglue, 0, 3), 0.0, "other places share nothing");
        assert_eq!(both.value(Target::Superglue, 2, 3), 0.25);
        let without = targets(&["c"], &[]);
        let mixed = OverlapTargets::combine(&[(&with, "", 0), (&without, "y:", 1)]).unwrap();
        assert!(!mixed.has(Target::Superglue), "a measure one part lacks is not combined");
        assert_ne!(with.hash(), targets(&["a", "b"], &[pair("a", "b", [0.7, 0.4], [0.8, 0.6])]).hash());
    }

    #[test]
    fn a_scale_ratio_beside_the_overlaps_is_no_target_and_says_why() {
        // `overlap --measure all` on a COLMAP scene: sfm beside D2-Net's scale ratio (≥ 1).
        let mut record = pair("a", "b", [0.7, 0.4], [0.8, 0.6]);
        for (values, sfm) in [(&mut record.measures.0, 0.3), (&mut record.measures.1, 0.6)] {
            values.set(Target::Sfm, sfm);
            values.set(Target::SfmScale, 1.75);
        }
        let names: Vec<String> = vec!["a".into(), "b".into()];
        let measures = [Target::Sfm, Target::SfmScale];
        let read = OverlapTargets::from_records(Path::new("p"), names, &measures, &[record], |_, _| false)
            .expect("the overlaps read; the scale ratio is left out, not refused as out of [0, 1]");
        assert_eq!(read.measures(), vec![Target::Sfm]);
        assert_eq!(read.value(Target::Sfm, 1, 0), 0.6);
        let e = read.clone().scored_by(Target::SfmScale).unwrap_err().to_string();
        assert!(
            e.contains("sfm-scale is D2-Net's scale ratio") && e.contains("not an overlap in [0, 1]"),
            "{e}"
        );
    }
}
