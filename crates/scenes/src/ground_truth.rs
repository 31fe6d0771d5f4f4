//! The ground-truth job: NSO in both directions and frustum overlap for many pairs of a
//! scene's frames, with every frame's cloud, normals and search index built once, rayon over
//! pairs, and a checkpoint so an interrupted run resumes without recomputing finished pairs.

use std::collections::HashSet;
use std::io::{BufRead, Write};
use std::path::Path;

use geometry::{
    directed_overlap, frustum_overlap, CloudIndex, CloudOptions, Frustum, NsoParams, PairOverlap,
    PointSampling, SurfaceCloud, SurfaceScale,
};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{Result, ScenesError};
use crate::frame::Frame;
use crate::pairs::PairRecord;

/// Everything that determines the numbers; stored with the outputs and the checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OverlapConfig {
    pub nso: NsoParams,
    /// The points of each frame whose overlap is measured (the source of NSO(x→y)).
    pub sampling: PointSampling,
    /// The points of each frame searched for neighbours (the target); `None`: the same
    /// points as `sampling`, as the paper and the released generator did. A sampled target
    /// misses some true neighbours, so NSO reads low (by 0.02 on average on redkitchen at
    /// 5,000 points); a full target makes sampled NSO an unbiased estimate of the
    /// full-resolution value (within 0.002 there).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target_sampling: Option<PointSampling>,
    /// Frustums are truncated at this depth for the frustum-overlap baseline.
    pub frustum_far: f64,
    pub selection: PairSelection,
}

impl Default for OverlapConfig {
    fn default() -> Self {
        Self {
            nso: NsoParams::default(),
            sampling: PointSampling::Random { count: 5000, seed: 0 },
            target_sampling: None,
            frustum_far: 4.0,
            selection: PairSelection::All,
        }
    }
}

/// Which pairs to compute.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PairSelection {
    /// Every unordered pair (both directions each).
    All,
    /// About `per_image` partners per frame, stratified by a coarse overlap estimate so
    /// that every overlap range is represented instead of mostly zeros.
    Sampled { per_image: usize, seed: u64 },
    /// Every pair of one of the first `first` frames with one of the others (e.g. queries
    /// against a gallery), both directions each; no pair within either group.
    Between { first: usize },
}

/// One frame ready for overlap queries.
#[derive(Debug)]
pub struct FrameSurface {
    /// The points whose overlap with other frames is measured.
    pub source: SurfaceCloud,
    /// The points other frames' points look for; `None` when they are `source`.
    target: Option<SurfaceCloud>,
    /// Indexes the target points (a k-d tree, or a pixel index when they are every pixel).
    pub index: CloudIndex,
    pub frustum: Frustum,
}

impl FrameSurface {
    /// Loads the frame's depth and builds its clouds (seeded per frame name), index and
    /// frustum.
    pub fn build(frame: &Frame, config: &OverlapConfig) -> Result<Self> {
        let depth = frame.load_depth()?;
        let path = frame.depth.path();
        let cloud = |sampling: PointSampling, salt: u64| {
            let sampling = match sampling {
                PointSampling::Random { count, seed } => {
                    PointSampling::Random { count, seed: seed ^ name_hash(&frame.name) ^ salt }
                }
                all => all,
            };
            let options = CloudOptions { sampling, normals: config.nso.weighting.needs_normals() };
            SurfaceCloud::from_depth(&depth, &frame.camera, &options)
                .map_err(|e| ScenesError::geometry(path, e))
        };
        let source = cloud(config.sampling, 0)?;
        let target = match config.target_sampling {
            Some(t) if t != config.sampling => Some(cloud(t, 0x007a_67e7)?),
            _ => None,
        };
        let frustum = Frustum::new(frame.camera, 0.0, config.frustum_far)
            .map_err(|e| ScenesError::geometry(path, e))?;
        let index = CloudIndex::build(target.as_ref().unwrap_or(&source), &frame.camera);
        Ok(Self { source, target, index, frustum })
    }

    /// The points searched for neighbours (indexed by `index`).
    pub fn target(&self) -> &SurfaceCloud {
        self.target.as_ref().unwrap_or(&self.source)
    }

    /// The geometric relative scale of this frame to `y` ([`geometry::surface_scale`]): the
    /// median magnification from this frame's image to y's over this frame's source points
    /// that have a neighbour among y's target points within `radius` (usually the NSO
    /// radius) and lie inside y's image; > 1 when the shared surface appears larger in y.
    pub fn surface_scale(&self, y: &FrameSurface, radius: f32) -> Option<SurfaceScale> {
        geometry::surface_scale(&self.source, &self.frustum.camera, &y.index, &y.frustum.camera, radius)
    }
}

/// FNV-1a, so a frame's sample does not depend on which other frames are in the job.
fn name_hash(name: &str) -> u64 {
    name.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| (h ^ b as u64).wrapping_mul(0x100_0000_01b3))
}

/// Builds all surfaces in parallel; `tick` is called once per finished frame.
pub fn build_surfaces(
    frames: &[&Frame],
    config: &OverlapConfig,
    tick: &(dyn Fn() + Sync),
) -> Result<Vec<FrameSurface>> {
    frames
        .par_iter()
        .map(|f| {
            let s = FrameSurface::build(f, config);
            tick();
            s
        })
        .collect()
}

/// The unordered pairs (i < j) to compute, deterministic for a given config.
pub fn select_pairs(surfaces: &[FrameSurface], config: &OverlapConfig) -> Result<Vec<(usize, usize)>> {
    let n = surfaces.len();
    match config.selection {
        PairSelection::All => Ok((0..n).flat_map(|i| (i + 1..n).map(move |j| (i, j))).collect()),
        PairSelection::Sampled { per_image, seed } => sample_pairs(surfaces, &config.nso, per_image, seed),
        PairSelection::Between { first } => {
            if first == 0 || first >= n {
                return Err(ScenesError::invalid(
                    "<pair selection>",
                    format!(
                        "pairs between the first {first} frames and the rest need both groups ({n} frames)"
                    ),
                ));
            }
            Ok((0..first).flat_map(|i| (first..n).map(move |j| (i, j))).collect())
        }
    }
}

/// Upper edges of the coarse-overlap strata used by [`PairSelection::Sampled`].
const STRATA: [f64; 6] = [0.02, 0.2, 0.4, 0.6, 0.8, f64::INFINITY];
/// Every `COARSE_STRIDE`-th point of a cloud estimates its overlap for stratification.
const COARSE_STRIDE: usize = 10;

fn sample_pairs(
    surfaces: &[FrameSurface],
    params: &NsoParams,
    per_image: usize,
    seed: u64,
) -> Result<Vec<(usize, usize)>> {
    let n = surfaces.len();
    let coarse: Vec<SurfaceCloud> = surfaces
        .iter()
        .map(|s| SurfaceCloud {
            points: s.source.points.iter().step_by(COARSE_STRIDE).copied().collect(),
            normals: s.source.normals.iter().step_by(COARSE_STRIDE).copied().collect(),
            valid_pixels: s.source.valid_pixels,
            pixels: s.source.pixels.iter().step_by(COARSE_STRIDE).copied().collect(),
        })
        .collect();
    let chosen: Vec<Vec<(usize, usize)>> = (0..n)
        .into_par_iter()
        .map(|i| -> Result<Vec<(usize, usize)>> {
            let mut strata: Vec<Vec<usize>> = vec![Vec::new(); STRATA.len()];
            for j in (0..n).filter(|&j| j != i) {
                let fwd = directed_overlap(&coarse[i], surfaces[j].target(), &surfaces[j].index, params)
                    .map_err(|e| ScenesError::invalid("<pair sampling>", e.to_string()))?;
                let bwd = directed_overlap(&coarse[j], surfaces[i].target(), &surfaces[i].index, params)
                    .map_err(|e| ScenesError::invalid("<pair sampling>", e.to_string()))?;
                let sym = 0.5 * (fwd.nso() + bwd.nso());
                strata[STRATA.iter().position(|&edge| sym < edge).unwrap_or(STRATA.len() - 1)].push(j);
            }
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ (i as u64).wrapping_mul(0x9e37_79b9));
            strata.iter_mut().for_each(|s| s.shuffle(&mut rng));
            // Round-robin over strata: equal shares, and a short stratum's share goes to the rest.
            let mut picked = Vec::with_capacity(per_image);
            let mut cursor = vec![0usize; strata.len()];
            while picked.len() < per_image && strata.iter().zip(&cursor).any(|(s, &c)| c < s.len()) {
                for (s, c) in strata.iter().zip(cursor.iter_mut()) {
                    if picked.len() < per_image && *c < s.len() {
                        picked.push((i.min(s[*c]), i.max(s[*c])));
                        *c += 1;
                    }
                }
            }
            Ok(picked)
        })
        .collect::<Result<_>>()?;
    let mut pairs: Vec<(usize, usize)> =
        chosen.into_iter().flatten().collect::<HashSet<_>>().into_iter().collect();
    pairs.sort_unstable();
    Ok(pairs)
}

/// Computes one pair's record.
pub fn compute_pair(
    names: (&str, &str),
    a: &FrameSurface,
    b: &FrameSurface,
    params: &NsoParams,
) -> geometry::Result<PairRecord> {
    let pair = PairOverlap {
        forward: directed_overlap(&a.source, b.target(), &b.index, params)?,
        backward: directed_overlap(&b.source, a.target(), &a.index, params)?,
    };
    Ok(PairRecord {
        name_a: names.0.to_owned(),
        name_b: names.1.to_owned(),
        nso_ab: pair.forward.nso(),
        nso_ba: pair.backward.nso(),
        hits_ab: pair.forward.hits,
        hits_ba: pair.backward.hits,
        points_a: pair.forward.points,
        points_b: pair.backward.points,
        frustum_ab: frustum_overlap(&a.frustum, &b.frustum),
        frustum_ba: frustum_overlap(&b.frustum, &a.frustum),
    })
}

/// An append-only log of finished pairs: a JSON line with the config, then one JSON
/// record per line, flushed to disk per batch. A torn last line (a kill mid-write) is
/// ignored on resume.
#[derive(Debug)]
pub struct Checkpoint {
    file: std::fs::File,
    path: std::path::PathBuf,
}

impl Checkpoint {
    /// Opens (or creates) the log; returns it with the records already finished. `job`
    /// identifies what is computed (the config, and whatever else decides the numbers, such as
    /// the scene); a log written for another job is refused, never reused.
    pub fn open(path: &Path, job: &impl Serialize) -> Result<(Self, Vec<PairRecord>)> {
        let header = serde_json::to_string(job).map_err(|e| ScenesError::invalid(path, e.to_string()))?;
        let mut done = Vec::new();
        if path.exists() {
            let file = std::fs::File::open(path).map_err(|e| ScenesError::io(path, e))?;
            let mut lines = std::io::BufReader::new(file).lines();
            let first = lines.next().transpose().map_err(|e| ScenesError::io(path, e))?.unwrap_or_default();
            if first != header {
                return Err(ScenesError::invalid(
                    path,
                    "this checkpoint was written with other settings or frames; \
                     rerun with those or delete it to start afresh",
                ));
            }
            for line in lines {
                let line = line.map_err(|e| ScenesError::io(path, e))?;
                match serde_json::from_str::<PairRecord>(&line) {
                    Ok(r) => done.push(r),
                    Err(_) => break, // torn tail
                }
            }
        }
        // Rewrite header + complete records so a torn tail is dropped before appending.
        crate::atomic::write_atomic(path, |w| {
            writeln!(w, "{header}")?;
            for r in &done {
                writeln!(w, "{}", serde_json::to_string(r).map_err(std::io::Error::other)?)?;
            }
            Ok(())
        })?;
        let file =
            std::fs::OpenOptions::new().append(true).open(path).map_err(|e| ScenesError::io(path, e))?;
        Ok((Self { file, path: path.to_owned() }, done))
    }

    pub fn append(&mut self, records: &[PairRecord]) -> Result<()> {
        let mut buf = String::new();
        for r in records {
            buf.push_str(
                &serde_json::to_string(r).map_err(|e| ScenesError::invalid(&self.path, e.to_string()))?,
            );
            buf.push('\n');
        }
        self.file.write_all(buf.as_bytes()).map_err(|e| ScenesError::io(&self.path, e))?;
        self.file.sync_data().map_err(|e| ScenesError::io(&self.path, e))
    }

    /// Removes the log once the final outputs are written.
    pub fn finish(self) -> Result<()> {
        drop(self.file);
        std::fs::remove_file(&self.path).map_err(|e| ScenesError::io(&self.path, e))
    }
}

/// Computes `pairs` (indices into `names`/`surfaces`) that are not yet in the checkpoint, in
/// batches of `batch` pairs, appending each batch. `tick(n)` reports n more finished pairs.
/// Returns all records, previously finished ones included, in `pairs` order.
pub fn compute_pairs(
    names: &[&str],
    surfaces: &[FrameSurface],
    pairs: &[(usize, usize)],
    params: &NsoParams,
    checkpoint: &mut Checkpoint,
    done: Vec<PairRecord>,
    batch: usize,
    tick: &(dyn Fn(usize) + Sync),
) -> Result<Vec<PairRecord>> {
    let mut finished: std::collections::HashMap<(String, String), PairRecord> =
        done.into_iter().map(|r| ((r.name_a.clone(), r.name_b.clone()), r)).collect();
    let todo: Vec<(usize, usize)> = pairs
        .iter()
        .copied()
        .filter(|&(i, j)| !finished.contains_key(&(names[i].to_owned(), names[j].to_owned())))
        .collect();
    tick(pairs.len() - todo.len());
    for chunk in todo.chunks(batch.max(1)) {
        let records: Vec<PairRecord> = chunk
            .par_iter()
            .map(|&(i, j)| {
                let r = compute_pair((names[i], names[j]), &surfaces[i], &surfaces[j], params);
                tick(1);
                r
            })
            .collect::<geometry::Result<_>>()
            .map_err(|e| ScenesError::invalid(&checkpoint.path, e.to_string()))?;
        checkpoint.append(&records)?;
        finished.extend(records.into_iter().map(|r| ((r.name_a.clone(), r.name_b.clone()), r)));
    }
    pairs
        .iter()
        .map(|&(i, j)| {
            finished.remove(&(names[i].to_owned(), names[j].to_owned())).ok_or_else(|| {
                ScenesError::invalid(&checkpoint.path, format!("pair {} {} missing", names[i], names[j]))
            })
        })
        .collect()
}
