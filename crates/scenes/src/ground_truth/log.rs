//! The resume log and the shard files.
//!
//! The log is append-only JSON lines: a header (the [`JobKey`] and the shard), then one line
//! per target column (or part of one) of finished directed pairs, flushed to disk per wave.
//! A torn last line (a kill mid-write) is dropped on resume. A finished shard renames its log
//! to [`SHARD_PAIRS_FILE`] and then writes [`SHARD_FILE`], atomically, last: a shard folder
//! without it is unfinished.

use std::collections::{BTreeMap, HashMap};
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::job::{
    fixed_pair_count, fixed_pairs, pairs_hash, Column, ColumnOf, Directed, DirectedResults, GroundTruth,
    JobKey, JobStats, ResultSink,
};
use super::plan::Shard;
use crate::error::{Result, ScenesError};
use crate::MeasureValues;

/// A finished shard's summary; written last.
pub const SHARD_FILE: &str = "shard.json";
/// A finished shard's directed pairs (its resume log, complete).
pub const SHARD_PAIRS_FILE: &str = "shard.pairs.jsonl";

/// A column as one log line: `{"t": y, "r": [[x, weighted, hits, points, frustum, pruned], …]}`,
/// and `"m": [[reprojection, superglue, mapanything, sfm, sfm_scale], …]` beside `r` when the
/// job computes measures on request (`null` for those it does not; a log written before
/// `sfm_scale` existed has four).
#[derive(Serialize, Deserialize)]
struct Line {
    t: u32,
    r: Vec<(u32, f64, u32, u32, f64, bool)>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    m: Vec<MeasureValues>,
}

#[derive(Serialize, Deserialize)]
struct Header {
    key: JobKey,
    shard: Shard,
}

impl JobKey {
    /// Why `self` (a log's or shard's key) is not `wanted`, in words.
    pub fn difference(&self, wanted: &JobKey) -> String {
        if self.config != wanted.config {
            return "it was computed with other settings".into();
        }
        if self.frames != wanted.frames {
            return format!(
                "it has other frames ({} against {} now)",
                self.frames.len(),
                wanted.frames.len()
            );
        }
        let changed: Vec<&str> = self
            .frames
            .iter()
            .zip(self.fingerprints.iter().zip(&wanted.fingerprints))
            .filter(|(_, (a, b))| a != b)
            .map(|(name, _)| name.as_str())
            .collect();
        if !changed.is_empty() {
            let shown: Vec<&str> = changed.iter().take(5).copied().collect();
            return format!(
                "the inputs of {} frame(s) changed since (depth, intrinsics or pose): {}{}",
                changed.len(),
                shown.join(", "),
                if changed.len() > 5 { ", …" } else { "" }
            );
        }
        "it has other pairs".into()
    }
}

/// The append-only log of a running job or shard.
#[derive(Debug)]
pub struct ResultLog {
    file: std::fs::File,
    path: PathBuf,
}

fn parse_header(path: &Path, line: &str) -> Result<Header> {
    serde_json::from_str(line)
        .map_err(|e| ScenesError::invalid(path, format!("not a boxoverlap overlap log or shard ({e})")))
}

/// Reads the directed pairs of a log's lines after the header; stops at a torn line.
fn read_lines(
    path: &Path,
    lines: impl Iterator<Item = std::io::Result<String>>,
    strict: bool,
) -> Result<DirectedResults> {
    let mut done = HashMap::new();
    for (n, line) in lines.enumerate() {
        let line = line.map_err(|e| ScenesError::io(path, e))?;
        let parsed: Line = match serde_json::from_str(&line) {
            Ok(l) => l,
            Err(_) if !strict => break, // torn tail
            Err(e) => return Err(ScenesError::parse(path, n + 2, e.to_string())),
        };
        if !parsed.m.is_empty() && parsed.m.len() != parsed.r.len() {
            return Err(ScenesError::parse(path, n + 2, "a column with measures for some of its pairs only"));
        }
        for (k, (x, weighted, hits, points, frustum, pruned)) in parsed.r.into_iter().enumerate() {
            let measures = parsed.m.get(k).copied().unwrap_or_default();
            done.insert((x, parsed.t), Directed { weighted, hits, points, frustum, pruned, measures });
        }
    }
    Ok(done)
}

/// The resume log is where a running job's columns go: each is on disk before the next.
impl ResultSink for ResultLog {
    /// Appends columns and flushes them to disk.
    fn append(&mut self, columns: &[Column]) -> Result<()> {
        if columns.is_empty() {
            return Ok(());
        }
        let mut buf = Vec::new();
        for c in columns {
            write_line(&mut buf, c).map_err(|e| ScenesError::io(&self.path, e))?;
        }
        self.file.write_all(&buf).map_err(|e| ScenesError::io(&self.path, e))?;
        self.file.sync_data().map_err(|e| ScenesError::io(&self.path, e))
    }
}

impl ResultLog {
    /// Opens (or creates) the log of `key`'s `shard`; returns it with the results already
    /// finished. A log of another job is refused, never reused, with the reason.
    pub fn open(path: &Path, key: &JobKey, shard: Shard) -> Result<(Self, DirectedResults)> {
        let header = serde_json::to_string(&Header { key: key.clone(), shard })
            .map_err(|e| ScenesError::invalid(path, e.to_string()))?;
        let mut done = HashMap::new();
        if path.exists() {
            let file = atomic::open_capped(path, atomic::DATA_LIMIT).map_err(|e| ScenesError::io(path, e))?;
            let mut lines = std::io::BufReader::new(file).lines();
            let first = lines.next().transpose().map_err(|e| ScenesError::io(path, e))?.unwrap_or_default();
            if first != header {
                let why = match parse_header(path, &first) {
                    Ok(old) if old.key != *key => old.key.difference(key),
                    Ok(old) if old.shard != shard => format!("it is shard {} (this run: {shard})", old.shard),
                    Ok(_) => "its header differs".into(),
                    Err(_) => "it was written by another version or with other settings".into(),
                };
                return Err(ScenesError::invalid(
                    path,
                    format!("cannot resume from this log: {why}; rerun with what it was written for, or delete it to start afresh"),
                ));
            }
            done = read_lines(path, lines, false)?;
        }
        // Rewrite header + complete lines so a torn tail is dropped before appending.
        crate::atomic::write_atomic(path, |w| {
            writeln!(w, "{header}")?;
            let mut by_target: std::collections::BTreeMap<u32, Vec<(u32, Directed)>> = Default::default();
            for (&(x, y), d) in &done {
                by_target.entry(y).or_default().push((x, *d));
            }
            for (target, mut results) in by_target {
                results.sort_by_key(|r| r.0);
                write_line(w, &ColumnOf { target, results })?;
            }
            Ok(())
        })?;
        let file =
            std::fs::OpenOptions::new().append(true).open(path).map_err(|e| ScenesError::io(path, e))?;
        Ok((Self { file, path: path.to_owned() }, done))
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Removes the log once the final outputs are written.
    pub fn finish(self) -> Result<()> {
        drop(self.file);
        std::fs::remove_file(&self.path).map_err(|e| ScenesError::io(&self.path, e))
    }

    /// Turns a finished shard's log into its files in `dir`: the log becomes
    /// [`SHARD_PAIRS_FILE`], then [`SHARD_FILE`] is written (atomically, last).
    pub fn finish_shard(
        self,
        dir: &Path,
        key: &JobKey,
        shard: Shard,
        pairs: &[(u32, u32)],
        meta: serde_json::Value,
        stats: &JobStats,
    ) -> Result<()> {
        self.file.sync_all().map_err(|e| ScenesError::io(&self.path, e))?;
        let pairs_file = dir.join(SHARD_PAIRS_FILE);
        std::fs::rename(&self.path, &pairs_file).map_err(|e| ScenesError::io(&pairs_file, e))?;
        let sampled = fixed_pairs(key.frames.len(), &key.config.selection)?.is_none();
        let summary = ShardFiles {
            key: key.clone(),
            shard,
            pairs: sampled.then(|| pairs.to_vec()),
            meta,
            stats: stats.clone(),
        };
        let json =
            serde_json::to_vec_pretty(&summary).map_err(|e| ScenesError::invalid(dir, e.to_string()))?;
        crate::atomic::write_bytes_atomic(&dir.join(SHARD_FILE), &json)
    }
}

fn write_line(w: &mut dyn Write, c: &Column) -> std::io::Result<()> {
    let line = Line {
        t: c.target,
        r: c.results.iter().map(|(x, d)| (*x, d.weighted, d.hits, d.points, d.frustum, d.pruned)).collect(),
        m: if c.results.iter().all(|(_, d)| d.measures.is_empty()) {
            Vec::new()
        } else {
            c.results.iter().map(|(_, d)| d.measures).collect()
        },
    };
    serde_json::to_writer(&mut *w, &line).map_err(std::io::Error::other)?;
    w.write_all(b"\n")
}

/// What [`SHARD_FILE`] holds.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ShardFiles {
    pub key: JobKey,
    pub shard: Shard,
    /// The job's pairs, when they were sampled (otherwise they follow from the key).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pairs: Option<Vec<(u32, u32)>>,
    /// What the caller recorded about the run (scene, split, …).
    pub meta: serde_json::Value,
    pub stats: JobStats,
}

impl ShardFiles {
    /// Reads a finished shard's summary, or says that the folder holds none.
    pub fn read(dir: &Path) -> Result<Self> {
        let path = dir.join(SHARD_FILE);
        if !path.exists() {
            let why = if dir.join(super::RESUME_LOG).exists() {
                "the shard is unfinished (its log is there but no shard.json): run its `overlap … --shard` command again to finish it"
            } else {
                "no shard.json: not the output folder of `overlap … --shard I/N`, or the shard never ran"
            };
            return Err(ScenesError::invalid(dir, why));
        }
        let bytes = atomic::read_capped(&path, atomic::TEXT_LIMIT).map_err(|e| ScenesError::io(&path, e))?;
        let files: Self = serde_json::from_slice(&bytes)
            .map_err(|e| ScenesError::invalid(&path, format!("not a shard summary ({e})")))?;
        Shard::new(files.shard.index, files.shard.count)
            .map_err(|e| ScenesError::invalid(&path, format!("not a shard summary ({e})")))?;
        Ok(files)
    }
}

/// All shards of one job, joined.
#[derive(Debug)]
pub struct MergedShards {
    pub key: JobKey,
    /// The first shard's [`ShardFiles::meta`].
    pub meta: serde_json::Value,
    pub truth: GroundTruth,
    pub stats: Vec<JobStats>,
}

/// Reads and joins the shards in `dirs`: all N of one job (same key), each once, complete.
pub fn read_shards(dirs: &[PathBuf]) -> Result<MergedShards> {
    let Some(first_dir) = dirs.first() else {
        return Err(ScenesError::invalid("<merge>", "no shard folders given"));
    };
    let first = ShardFiles::read(first_dir)?;
    let count = first.shard.count;
    // By shard index; not a vector of `count`, which comes from the file.
    let mut seen: BTreeMap<usize, &Path> = BTreeMap::new();
    let mut results = HashMap::new();
    let mut stats = Vec::new();
    let mut pairs = first.pairs.clone();
    for dir in dirs {
        let shard = ShardFiles::read(dir)?;
        if shard.key != first.key {
            return Err(ScenesError::invalid(
                dir,
                format!(
                    "a shard of another job than {}: {}",
                    first_dir.display(),
                    shard.key.difference(&first.key)
                ),
            ));
        }
        if shard.shard.count != count {
            return Err(ScenesError::invalid(
                dir,
                format!("shard {} of a {count}-way split ({})", shard.shard, first_dir.display()),
            ));
        }
        if let Some(other) = seen.insert(shard.shard.index, dir) {
            return Err(ScenesError::invalid(
                dir,
                format!("shard {} is also {}", shard.shard, other.display()),
            ));
        }
        let path = dir.join(SHARD_PAIRS_FILE);
        let file = atomic::open_capped(&path, atomic::DATA_LIMIT).map_err(|e| ScenesError::io(&path, e))?;
        let mut lines = std::io::BufReader::new(file).lines();
        let header = lines.next().transpose().map_err(|e| ScenesError::io(&path, e))?.unwrap_or_default();
        let header = parse_header(&path, &header)?;
        if header.key != first.key || header.shard != shard.shard {
            return Err(ScenesError::invalid(&path, "its header does not match shard.json beside it"));
        }
        let part = read_lines(&path, lines, true)?;
        let before = results.len();
        let size = part.len();
        results.extend(part);
        if results.len() != before + size {
            return Err(ScenesError::invalid(&path, "holds pairs that another shard holds too"));
        }
        pairs = pairs.or(shard.pairs);
        stats.push(shard.stats);
    }
    // Every index is below `count` (checked by `ShardFiles::read`), so this is the number missing.
    let missing = count - seen.len();
    if missing > 0 {
        let shown: Vec<String> =
            (0..count).filter(|i| !seen.contains_key(i)).take(10).map(|i| format!("{i}/{count}")).collect();
        let more = if missing > shown.len() {
            format!(" and {} more", missing - shown.len())
        } else {
            String::new()
        };
        return Err(ScenesError::invalid(
            first_dir,
            format!("shard(s) {}{more} of this job are missing from the merge", shown.join(", ")),
        ));
    }
    // The pairs that follow from the key are counted before they are listed: a corrupt key
    // (thousands of frames) must not make us list millions of pairs the shards do not hold.
    if let Some(expected) = fixed_pair_count(first.key.frames.len(), &first.key.config.selection) {
        if expected * 2 != results.len() as u128 {
            return Err(ScenesError::invalid(
                first_dir,
                format!(
                    "the shards hold {} directed pairs, but the job has {} (both directions of {expected} pairs): \
                     recompute them",
                    results.len(),
                    expected * 2
                ),
            ));
        }
    }
    let pairs = match fixed_pairs(first.key.frames.len(), &first.key.config.selection)? {
        Some(p) => p,
        None => pairs.ok_or_else(|| ScenesError::invalid(first_dir, "sampled pairs without their list"))?,
    };
    if pairs_hash(&pairs) != first.key.pairs_hash {
        return Err(ScenesError::invalid(first_dir, "the pair list does not match the job's key"));
    }
    let truth = GroundTruth { names: first.key.frames.clone(), pairs, results };
    let absent = truth
        .pairs
        .iter()
        .flat_map(|&(i, j)| [(i, j), (j, i)])
        .filter(|p| !truth.results.contains_key(p))
        .count();
    if absent > 0 || truth.results.len() != 2 * truth.pairs.len() {
        return Err(ScenesError::invalid(
            first_dir,
            format!("the shards miss {absent} directed pairs of the job (or hold others): recompute them"),
        ));
    }
    Ok(MergedShards { key: first.key, meta: first.meta, truth, stats })
}
