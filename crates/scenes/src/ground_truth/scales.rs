//! `scales.csv`: the geometric relative scale of every pair of a ground truth that training's
//! scale term supervises (NSO ≥ [`SCALE_MIN_OVERLAP`] both ways), computed once by `overlap`
//! beside its pairs so that no training run spends minutes on it before its first step.
//!
//! One line per unordered pair, in the ground truth's pair order: `name_a,name_b,scale_ab,scale_ba`,
//! with s(a→b) as [`scene_pair_scales`] measures it (the median magnification of a's shared
//! surface seen from b); an empty cell where the two share no point.
use std::collections::HashMap;
use std::path::Path;

use super::{scene_pair_scales, GroundTruth};
use crate::atomic::write_atomic;
use crate::error::{Result, ScenesError};

/// Name of the scales file in a ground-truth folder.
pub const SCALES_FILE: &str = "scales.csv";

/// The smallest NSO, both ways, of a pair whose scale is kept: a scale is only defined where
/// both images see the shared surface (the pairs `eval --scale` scores).
pub const SCALE_MIN_OVERLAP: f32 = 0.1;

const HEADER: [&str; 4] = ["name_a", "name_b", "scale_ab", "scale_ba"];

/// The scales of one ground truth's pairs, by frame names.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PairScales {
    /// s(a→b) and s(b→a) of each listed pair `(a, b)`.
    pub pairs: Vec<(String, String, [Option<f64>; 2])>,
}

impl PairScales {
    /// The scales of `truth`'s pairs with NSO ≥ [`SCALE_MIN_OVERLAP`] both ways, from the
    /// depth of `scene`'s frames; `tick` hears each frame whose surface is read.
    pub fn compute(scene: &crate::Scene, truth: &GroundTruth, tick: &(dyn Fn() + Sync)) -> Result<Self> {
        let mut kept = Vec::new();
        for &(i, j) in &truth.pairs {
            // In f32, as training reads the overlaps, so both pick the same pairs.
            let nso = |x: u32, y: u32| truth.results.get(&(x, y)).map_or(0.0, |d| d.nso() as f32);
            if nso(i, j) >= SCALE_MIN_OVERLAP && nso(j, i) >= SCALE_MIN_OVERLAP {
                kept.push((i as usize, j as usize));
            }
        }
        let directed: Vec<(usize, usize)> = kept.iter().flat_map(|&(i, j)| [(i, j), (j, i)]).collect();
        let scales = scene_pair_scales(scene, &truth.names, &directed, tick)?;
        Ok(Self {
            pairs: kept
                .iter()
                .zip(scales.chunks_exact(2))
                .map(|(&(i, j), s)| (truth.names[i].clone(), truth.names[j].clone(), [s[0], s[1]]))
                .collect(),
        })
    }

    /// s(a→b) of every directed pair listed either way, by names; `path` is the file they were
    /// read from, which a lookup's error names.
    pub fn directed<'a>(&'a self, path: &'a Path) -> DirectedScales<'a> {
        let scales = self
            .pairs
            .iter()
            .flat_map(|(a, b, [ab, ba])| [((a.as_str(), b.as_str()), *ab), ((b.as_str(), a.as_str()), *ba)])
            .collect();
        DirectedScales { scales, path }
    }

    /// Writes `path` atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        write_atomic(path, |w| {
            let mut csv = csv::Writer::from_writer(w);
            csv.write_record(HEADER).map_err(std::io::Error::other)?;
            let cell = |s: Option<f64>| s.map_or(String::new(), |s| s.to_string());
            for (a, b, [ab, ba]) in &self.pairs {
                csv.write_record([a.as_str(), b.as_str(), &cell(*ab), &cell(*ba)])
                    .map_err(std::io::Error::other)?;
            }
            csv.flush()
        })
    }

    /// Reads a file [`PairScales::write`] wrote; a malformed line is an error naming the file
    /// and the line.
    pub fn read(path: &Path) -> Result<Self> {
        let file = atomic::open_capped(path, atomic::DATA_LIMIT).map_err(|e| ScenesError::io(path, e))?;
        let mut reader = csv::Reader::from_reader(file);
        let headers = reader.headers().map_err(|e| ScenesError::parse(path, 1, e.to_string()))?;
        if headers.iter().ne(HEADER) {
            return Err(ScenesError::parse(path, 1, format!("expected the header {}", HEADER.join(","))));
        }
        let mut pairs = Vec::new();
        for (n, record) in reader.records().enumerate() {
            let line = n + 2;
            let record = record.map_err(|e| ScenesError::parse(path, line, e.to_string()))?;
            let scale = |k: usize| -> Result<Option<f64>> {
                match &record[k] {
                    "" => Ok(None),
                    text => match text.parse::<f64>() {
                        Ok(s) if s.is_finite() && s > 0.0 => Ok(Some(s)),
                        _ => Err(ScenesError::parse(
                            path,
                            line,
                            format!("{}: `{text}` is not a positive finite scale", HEADER[k]),
                        )),
                    },
                }
            };
            pairs.push((record[0].to_owned(), record[1].to_owned(), [scale(2)?, scale(3)?]));
        }
        Ok(Self { pairs })
    }
}

/// The scales of a [`PairScales`] by directed pair ([`PairScales::directed`]).
#[derive(Debug)]
pub struct DirectedScales<'a> {
    scales: HashMap<(&'a str, &'a str), Option<f64>>,
    path: &'a Path,
}

impl DirectedScales<'_> {
    /// s(a→b), `None` where the two share no point. A pair the file does not list means it was
    /// written for another ground truth: every pair with NSO ≥ [`SCALE_MIN_OVERLAP`] both ways
    /// is listed, so a gap is an error, not a missing scale.
    pub fn scale(&self, a: &str, b: &str) -> Result<Option<f64>> {
        self.scales.get(&(a, b)).copied().ok_or_else(|| {
            ScenesError::invalid(
                self.path,
                format!(
                    "lists no scale for {a} → {b} (NSO ≥ {SCALE_MIN_OVERLAP} both ways): it was not written \
                     with this ground truth"
                ),
            )
        })
    }
}

/// The geometric scale ([`super::scene_pair_scales`]) of each pair whose NSO
/// is at least `min_overlap` both ways (None otherwise): read from the scales.csv of the
/// ground-truth folder `gt` where it has one that covers them (the same values), else
/// computed from the frames' depth.
pub fn geometric_scales(
    scene: &crate::Scene,
    gt: Option<&Path>,
    names: &[String],
    pairs: &[(usize, usize, [f32; 2])],
    min_overlap: f32,
    progress: &dyn super::RunProgress,
) -> Result<Vec<Option<f64>>> {
    let kept = |p: &(usize, usize, [f32; 2])| p.2[0] >= min_overlap && p.2[1] >= min_overlap;
    let stored = gt.map(|gt| gt.join(super::SCALES_FILE)).filter(|p| p.is_file());
    if let Some(path) = stored.filter(|_| min_overlap >= super::SCALE_MIN_OVERLAP) {
        let file = super::PairScales::read(&path)?;
        let directed = file.directed(&path);
        return pairs
            .iter()
            .map(|p| if kept(p) { directed.scale(&names[p.0], &names[p.1]) } else { Ok(None) })
            .collect();
    }
    let kept_pairs: Vec<(usize, usize)> = pairs.iter().filter(|p| kept(p)).map(|p| (p.0, p.1)).collect();
    progress.stage("surfaces", super::frames_of(&kept_pairs).len() as u64);
    let scales = super::scene_pair_scales(scene, names, &kept_pairs, &|| progress.advance(1))?;
    let mut scales = scales.into_iter();
    Ok(pairs
        .iter()
        // scene_pair_scales gives one scale per kept pair, in order.
        .map(|p| if kept(p) { scales.next().flatten() } else { None })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_written_file_reads_back_exactly_and_a_bad_cell_names_its_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(SCALES_FILE);
        let scales = PairScales {
            pairs: vec![
                ("a".into(), "b".into(), [Some(1.0 / 3.0), Some(2.999_999_999_1)]),
                ("a".into(), "c".into(), [None, Some(1e-7)]),
            ],
        };
        scales.write(&path).unwrap();
        assert_eq!(PairScales::read(&path).unwrap(), scales);
        let directed = scales.directed(&path);
        assert_eq!(directed.scale("b", "a").unwrap(), Some(2.999_999_999_1));
        assert_eq!(directed.scale("a", "c").unwrap(), None);
        let err = directed.scale("b", "c").unwrap_err().to_string();
        assert!(err.contains(SCALES_FILE) && err.contains("lists no scale for b → c"), "{err}");
        std::fs::write(&path, "name_a,name_b,scale_ab,scale_ba\na,b,1.5,2\na,c,-1,\n").unwrap();
        let err = PairScales::read(&path).unwrap_err().to_string();
        assert!(err.contains(SCALES_FILE) && err.contains('3') && err.contains("`-1`"), "{err}");
        std::fs::write(&path, "x,y\n").unwrap();
        let err = PairScales::read(&path).unwrap_err().to_string();
        assert!(err.contains("header"), "{err}");
    }
}
