//! Retrieval pairs in the files other localization and SfM tools read:
//! - hloc's pairs file: `name0 name1` per line (names relative to the image root, no
//!   whitespace; hloc splits lines on whitespace);
//! - kapture's pairsfile: the `# kapture format: 1.1` header, a `# query_image, map_image,
//!   score` comment, then `query, map, score` rows (kapture reads them with
//!   `kapture.io.csv.table_from_file`: fields split on commas and stripped);
//! - a CSV with a header: `query,gallery,rank,score,enclosure,concentration`.
//!
//! And how good a retrieval is: the recall of each query's true best images (by ground-truth
//! overlap) among the first N retrieved ([`relevant_images`], [`recall_at`]).

use std::io::BufRead;
use std::path::Path;

use crate::atomic::write_atomic;
use crate::error::{Result, ScenesError};
use crate::pairs::OverlapMatrix;

/// One retrieved gallery image for a query.
#[derive(Debug, Clone, PartialEq)]
pub struct RetrievalPair {
    pub query: String,
    pub gallery: String,
    /// 1 for the best.
    pub rank: u32,
    /// What the gallery images were ranked by.
    pub score: f32,
    /// NBO(query→gallery).
    pub enclosure: f32,
    /// NBO(gallery→query).
    pub concentration: f32,
}

/// The formats [`write_retrieval_pairs`] writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PairsFormat {
    Hloc,
    Kapture,
    Csv,
}

impl bounds::Choice for PairsFormat {
    const WHAT: &'static str = "pairs format";
    const CHOICES: &'static [(&'static str, &'static str, Self)] = &[
        (
            "hloc",
            "hloc's pairs file: `name0 name1` per line (localization and SfM pair selection)",
            Self::Hloc,
        ),
        (
            "kapture",
            "kapture's pairsfile: `# kapture format: 1.1` header, `query, map, score` rows",
            Self::Kapture,
        ),
        ("csv", "CSV: query, gallery, rank, score, enclosure, concentration", Self::Csv),
    ];
}

bounds::choice_text!(PairsFormat);

/// The first line of a kapture pairsfile (the kapture version this writes).
pub const KAPTURE_HEADER: &str = "# kapture format: 1.1";

/// Writes `pairs` atomically in `format`. Names with whitespace (hloc) or commas (kapture)
/// are refused, by name: those readers would split them.
pub fn write_retrieval_pairs(path: &Path, pairs: &[RetrievalPair], format: PairsFormat) -> Result<()> {
    let forbidden: fn(char) -> bool = match format {
        PairsFormat::Hloc => char::is_whitespace,
        PairsFormat::Kapture => |c| c == ',' || c == '\n' || c == '\r',
        PairsFormat::Csv => |c| c == '\n' || c == '\r',
    };
    let file = format!("a {format:?} pairs file");
    for p in pairs {
        for name in [&p.query, &p.gallery] {
            check_name(path, name, forbidden, &file)?;
        }
    }
    write_atomic(path, |w| {
        match format {
            PairsFormat::Hloc => {
                for p in pairs {
                    writeln!(w, "{} {}", p.query, p.gallery)?;
                }
            }
            PairsFormat::Kapture => {
                writeln!(w, "{KAPTURE_HEADER}")?;
                writeln!(w, "# query_image, map_image, score")?;
                for p in pairs {
                    writeln!(w, "{}, {}, {}", p.query, p.gallery, p.score)?;
                }
            }
            PairsFormat::Csv => {
                let mut csv = csv::Writer::from_writer(w);
                csv.write_record(["query", "gallery", "rank", "score", "enclosure", "concentration"])
                    .map_err(std::io::Error::other)?;
                for p in pairs {
                    let fields = [p.rank.to_string(), p.score.to_string(), p.enclosure.to_string()];
                    csv.write_record([
                        &p.query,
                        &p.gallery,
                        &fields[0],
                        &fields[1],
                        &fields[2],
                        &p.concentration.to_string(),
                    ])
                    .map_err(std::io::Error::other)?;
                }
                csv.flush()?;
            }
        }
        Ok(())
    })
}

/// Refuses, naming `path`, an image name that the reader of `file` would split or skip:
/// empty, holding a `forbidden` character, or starting with `#` (a comment).
pub(crate) fn check_name(path: &Path, name: &str, forbidden: fn(char) -> bool, file: &str) -> Result<()> {
    if name.is_empty() || name.contains(forbidden) || name.starts_with('#') {
        return Err(ScenesError::invalid(path, format!("image name {name:?} cannot be written in {file}")));
    }
    Ok(())
}

fn lines(path: &Path) -> Result<Vec<(usize, String)>> {
    let file = atomic::open_capped(path, atomic::DATA_LIMIT).map_err(|e| ScenesError::io(path, e))?;
    std::io::BufReader::new(file)
        .lines()
        .enumerate()
        .map(|(n, line)| line.map(|l| (n + 1, l)).map_err(|e| ScenesError::io(path, e)))
        .collect()
}

/// Reads an hloc pairs file: (name0, name1) per line; blank lines and `#` comments skipped.
pub fn read_hloc_pairs(path: &Path) -> Result<Vec<(String, String)>> {
    let mut pairs = Vec::new();
    for (n, line) in lines(path)? {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = line.split_whitespace().collect();
        let [a, b] = fields[..] else {
            return Err(ScenesError::parse(
                path,
                n,
                format!("expected `name0 name1`, found {} fields", fields.len()),
            ));
        };
        pairs.push((a.to_owned(), b.to_owned()));
    }
    Ok(pairs)
}

/// Reads a kapture pairsfile: (query, map, score) per row. The `# kapture format: X.Y`
/// header, when present, must be version 1.x; other `#` lines are comments.
pub fn read_kapture_pairs(path: &Path) -> Result<Vec<(String, String, f32)>> {
    let mut pairs = Vec::new();
    for (n, line) in lines(path)? {
        if let Some(version) = line.strip_prefix("# kapture format:") {
            let version = version.trim();
            if !version.starts_with("1.") {
                return Err(ScenesError::parse(path, n, format!("kapture format {version}: this reads 1.x")));
            }
            continue;
        }
        if line.trim().is_empty() || line.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let [query, map, score] = fields[..] else {
            return Err(ScenesError::parse(
                path,
                n,
                format!("expected `query, map, score`, found {} fields", fields.len()),
            ));
        };
        let score: f32 =
            score.parse().ok().filter(|s: &f32| s.is_finite()).ok_or_else(|| {
                ScenesError::parse(path, n, format!("score {score:?} is not a finite number"))
            })?;
        pairs.push((query.to_owned(), map.to_owned(), score));
    }
    Ok(pairs)
}

/// Recall of a retrieval at one N ([`recall_at`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Recall {
    /// Images retrieved per query.
    pub n: usize,
    /// Mean over the queries that have any relevant image of the share of their relevant
    /// images among the first N retrieved; `None` when no query has any.
    pub recall: Option<f64>,
    /// Queries with at least one relevant image (those averaged).
    pub queries: usize,
}

/// The symmetric overlaps ½(M[q→g] + M[g→q]) of each query with each gallery frame in
/// `matrix` (NSO, or the frustum overlap of [`crate::pairs::ListedPairs::frustum_matrix`]),
/// one row per query, NaN where the matrix holds no value. Errors, naming `source` and the
/// frame, when `matrix` lacks a query or gallery frame.
pub fn symmetric_overlaps(
    matrix: &OverlapMatrix,
    source: &Path,
    queries: &[&str],
    gallery: &[&str],
) -> Result<Vec<Vec<f32>>> {
    let position: std::collections::HashMap<&str, usize> =
        matrix.names.iter().enumerate().map(|(i, n)| (n.as_str(), i)).collect();
    let find = |name: &str, side: &str| {
        position.get(name).copied().ok_or_else(|| {
            ScenesError::invalid(source, format!("the ground truth has no frame {name:?} (a {side} image)"))
        })
    };
    let gallery_at: Vec<usize> = gallery.iter().map(|g| find(g, "gallery")).collect::<Result<_>>()?;
    queries
        .iter()
        .map(|&q| {
            let qi = find(q, "query")?;
            Ok(gallery_at.iter().map(|&gi| 0.5 * (matrix.get(qi, gi) + matrix.get(gi, qi))).collect())
        })
        .collect()
}

/// For each query, the gallery positions whose symmetric overlap with it
/// ([`symmetric_overlaps`] of `truth`) is at least `threshold`: the true best images of a
/// recall measurement. A gallery image with the query's own name is never relevant (a
/// gallery against itself). Errors, naming `source` and the frame, when `truth` lacks a
/// query or gallery frame or a pair between them (NaN: not computed).
pub fn relevant_images(
    truth: &OverlapMatrix,
    source: &Path,
    queries: &[&str],
    gallery: &[&str],
    threshold: f32,
) -> Result<Vec<Vec<usize>>> {
    let overlaps = symmetric_overlaps(truth, source, queries, gallery)?;
    queries
        .iter()
        .zip(overlaps)
        .map(|(&q, row)| {
            let mut relevant = Vec::new();
            for (g, overlap) in row.into_iter().enumerate().filter(|&(g, _)| gallery[g] != q) {
                if overlap.is_nan() {
                    return Err(ScenesError::invalid(
                        source,
                        format!(
                            "the ground truth lacks the pair {q} – {}; compute it with `overlap`",
                            gallery[g]
                        ),
                    ));
                }
                if overlap >= threshold {
                    relevant.push(g);
                }
            }
            Ok(relevant)
        })
        .collect()
}

/// Recall at `n` of `retrieved` (per query, gallery positions best first) against
/// `relevant` (per query, as [`relevant_images`] gives): for each query with any relevant
/// image, the share of them among its first `n` retrieved, averaged over those queries.
/// When a query has more than `n` relevant images its recall is below 1 even for a perfect
/// ranking.
///
/// # Panics
/// When the two lists are of different lengths (one entry per query each).
#[must_use]
pub fn recall_at(retrieved: &[Vec<usize>], relevant: &[Vec<usize>], n: usize) -> Recall {
    assert_eq!(retrieved.len(), relevant.len(), "one retrieval and one relevant set per query");
    let shares: Vec<f64> = retrieved
        .iter()
        .zip(relevant)
        .filter(|(_, rel)| !rel.is_empty())
        .map(|(ret, rel)| {
            let top = &ret[..n.min(ret.len())];
            rel.iter().filter(|g| top.contains(g)).count() as f64 / rel.len() as f64
        })
        .collect();
    let recall = (!shares.is_empty()).then(|| shares.iter().sum::<f64>() / shares.len() as f64);
    Recall { n, recall, queries: shares.len() }
}
