//! Overlap outputs in plain formats other tools read:
//! - the pair list of the authors' released MegaDepth splits: one directed overlap per line,
//!   `name_a name_b nso(a→b)`, the reverse direction on its own line;
//! - a CSV with a header and both directions, frustum overlap and point counts per pair;
//! - the dense NSO matrix as a NumPy `.npy` file (float32, row i = source frame i,
//!   NaN where not computed) with the frame names, one per line, in a text file beside it.

use std::io::BufRead;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::atomic::write_atomic;
use crate::error::{Result, ScenesError};
use crate::{Measure, MeasureValues};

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

/// One directed ground-truth overlap.
#[derive(Debug, Clone, PartialEq)]
pub struct DirectedPair {
    pub a: String,
    pub b: String,
    /// NSO(a→b)
    pub nso: f32,
}

/// Both directions of one pair, as a CSV row.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PairRecord {
    pub name_a: String,
    pub name_b: String,
    pub nso_ab: f64,
    pub nso_ba: f64,
    pub hits_ab: u32,
    pub hits_ba: u32,
    pub points_a: u32,
    pub points_b: u32,
    pub frustum_ab: f64,
    pub frustum_ba: f64,
    /// The measures computed on request, a→b and b→a: columns `<measure>_ab`, `<measure>_ba`
    /// after the others, for the measures the file names.
    #[serde(skip)]
    pub measures: (MeasureValues, MeasureValues),
}

/// The columns every pair CSV has, in order.
pub const PAIR_COLUMNS: [&str; 10] = [
    "name_a",
    "name_b",
    "nso_ab",
    "nso_ba",
    "hits_ab",
    "hits_ba",
    "points_a",
    "points_b",
    "frustum_ab",
    "frustum_ba",
];

/// One row of a pair CSV: [`PairRecord`]'s fields, then both directions of each of
/// `measures` (empty where not computed).
struct CsvRow<'a> {
    record: &'a PairRecord,
    measures: &'a [Measure],
}

impl Serialize for CsvRow<'_> {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> std::result::Result<S::Ok, S::Error> {
        use serde::ser::SerializeTuple;
        let r = self.record;
        let mut row = serializer.serialize_tuple(PAIR_COLUMNS.len() + 2 * self.measures.len())?;
        row.serialize_element(&r.name_a)?;
        row.serialize_element(&r.name_b)?;
        row.serialize_element(&r.nso_ab)?;
        row.serialize_element(&r.nso_ba)?;
        row.serialize_element(&r.hits_ab)?;
        row.serialize_element(&r.hits_ba)?;
        row.serialize_element(&r.points_a)?;
        row.serialize_element(&r.points_b)?;
        row.serialize_element(&r.frustum_ab)?;
        row.serialize_element(&r.frustum_ba)?;
        for &m in self.measures {
            row.serialize_element(&r.measures.0.get(m))?;
            row.serialize_element(&r.measures.1.get(m))?;
        }
        row.end()
    }
}

/// The header of a pair CSV with `measures`.
pub fn pair_csv_header(measures: &[Measure]) -> Vec<String> {
    PAIR_COLUMNS.iter().map(|c| (*c).to_owned()).chain(measure_columns(measures)).collect()
}

/// Both directions' columns of each of `measures`: `<measure>_ab`, `<measure>_ba`.
pub fn measure_columns(measures: &[Measure]) -> impl Iterator<Item = String> + '_ {
    measures.iter().flat_map(|m| [format!("{}_ab", m.column()), format!("{}_ba", m.column())])
}

impl PairRecord {
    /// The value of `measure` a→b and b→a, each when the record holds it.
    pub fn measure(&self, measure: Measure) -> [Option<f64>; 2] {
        match measure {
            Measure::Nso => [Some(self.nso_ab), Some(self.nso_ba)],
            Measure::Frustum => [Some(self.frustum_ab), Some(self.frustum_ba)],
            _ => [self.measures.0.get(measure), self.measures.1.get(measure)],
        }
    }

    /// The two directed lines of the pair list.
    pub fn directed(&self) -> [DirectedPair; 2] {
        [
            DirectedPair { a: self.name_a.clone(), b: self.name_b.clone(), nso: self.nso_ab as f32 },
            DirectedPair { a: self.name_b.clone(), b: self.name_a.clone(), nso: self.nso_ba as f32 },
        ]
    }
}

/// Writes a pair list atomically (streamed: `pairs` may be a lazy iterator).
pub fn write_pair_list<P: std::borrow::Borrow<DirectedPair>>(
    path: &Path,
    pairs: impl IntoIterator<Item = P>,
) -> Result<()> {
    write_atomic(path, |w| {
        for p in pairs {
            let p = p.borrow();
            writeln!(w, "{} {} {:.6}", p.a, p.b, p.nso)?;
        }
        Ok(())
    })
}

/// Reads a pair list; blank lines and `#` comments are skipped. Names must not contain
/// whitespace; overlaps must be finite and in [0, 1].
pub fn read_pair_list(path: &Path) -> Result<Vec<DirectedPair>> {
    let file = atomic::open_capped(path, atomic::DATA_LIMIT).map_err(|e| ScenesError::io(path, e))?;
    let mut pairs = Vec::new();
    for (n, line) in std::io::BufReader::new(file).lines().enumerate() {
        let line = line.map_err(|e| ScenesError::io(path, e))?;
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = line.split_whitespace().collect();
        let [a, b, nso] = fields[..] else {
            return Err(ScenesError::parse(
                path,
                n + 1,
                format!("expected `name_a name_b nso`, found {} fields", fields.len()),
            ));
        };
        let nso: f32 = nso
            .parse()
            .map_err(|_| ScenesError::parse(path, n + 1, format!("overlap {nso:?} is not a number")))?;
        if !(0.0..=1.0).contains(&nso) {
            return Err(ScenesError::parse(path, n + 1, format!("overlap {nso} is outside [0, 1]")));
        }
        pairs.push(DirectedPair { a: a.to_owned(), b: b.to_owned(), nso });
    }
    Ok(pairs)
}

/// Writes the pair CSV atomically (streamed: `records` may be a lazy iterator), with a pair
/// of columns for each of `measures` (the measures computed on request) after the others.
pub fn write_pair_csv<R: std::borrow::Borrow<PairRecord>>(
    path: &Path,
    measures: &[Measure],
    records: impl IntoIterator<Item = R>,
) -> Result<()> {
    write_atomic(path, |w| {
        let mut csv = csv::WriterBuilder::new().has_headers(false).from_writer(w);
        csv.write_record(pair_csv_header(measures)).map_err(std::io::Error::other)?;
        for r in records {
            csv.serialize(CsvRow { record: r.borrow(), measures }).map_err(std::io::Error::other)?;
        }
        csv.flush()
    })
}

/// Reads a pair CSV written by [`write_pair_csv`].
pub fn read_pair_csv(path: &Path) -> Result<Vec<PairRecord>> {
    Ok(read_pair_csv_with_measures(path)?.1)
}

/// Reads a pair CSV written by [`write_pair_csv`], and which measures on request it holds
/// (the columns `<measure>_ab`, `<measure>_ba` after the others). An empty cell of such a
/// column is a measure not computed for that pair.
pub fn read_pair_csv_with_measures(path: &Path) -> Result<(Vec<Measure>, Vec<PairRecord>)> {
    let file = atomic::open_capped(path, atomic::DATA_LIMIT).map_err(|e| ScenesError::io(path, e))?;
    let mut reader = csv::Reader::from_reader(file);
    let headers = reader.headers().map_err(|e| ScenesError::parse(path, 1, e.to_string()))?.clone();
    let column = |name: String| headers.iter().position(|h| h == name);
    let mut measures = Vec::new();
    for m in Measure::EXTRA {
        match (column(format!("{}_ab", m.column())), column(format!("{}_ba", m.column()))) {
            (Some(ab), Some(ba)) => measures.push((m, ab, ba)),
            (None, None) => {}
            _ => {
                return Err(ScenesError::parse(path, 1, format!("{m} has a column for one direction only")));
            }
        }
    }
    let records = reader
        .records()
        .enumerate()
        .map(|(i, row)| {
            let error = |e: String| ScenesError::parse(path, i + 2, e);
            let row = row.map_err(|e| error(e.to_string()))?;
            let mut record: PairRecord = row.deserialize(Some(&headers)).map_err(|e| error(e.to_string()))?;
            for &(m, ab, ba) in &measures {
                for (cell, values) in [(ab, &mut record.measures.0), (ba, &mut record.measures.1)] {
                    let text = row.get(cell).unwrap_or("").trim();
                    if text.is_empty() {
                        continue;
                    }
                    let value: f64 =
                        text.parse().map_err(|_| error(format!("{m} {text:?} is not a number")))?;
                    values.set(m, value);
                }
            }
            Ok(record)
        })
        .collect::<Result<_>>()?;
    Ok((measures.into_iter().map(|(m, _, _)| m).collect(), records))
}

/// A dense matrix of directed overlaps between named frames: `values[i·n + j]` is
/// NSO(frame i → frame j), NaN where not computed.
#[derive(Debug, Clone, PartialEq)]
pub struct OverlapMatrix {
    pub names: Vec<String>,
    pub values: Vec<f32>,
}

impl OverlapMatrix {
    pub fn new(names: Vec<String>) -> Self {
        let n = names.len();
        Self { names, values: vec![f32::NAN; n * n] }
    }

    pub fn len(&self) -> usize {
        self.names.len()
    }

    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }

    pub fn get(&self, i: usize, j: usize) -> f32 {
        self.values[i * self.len() + j]
    }

    pub fn set(&mut self, i: usize, j: usize, value: f32) {
        let n = self.len();
        self.values[i * n + j] = value;
    }

    /// [M[from→t], M[t→from]] for each frame `t` of `to` (NaN where unknown or `t` is not
    /// in the matrix), or None when `from` is not in it.
    pub fn overlaps_with(&self, from: &str, to: &[&str]) -> Option<Vec<[f32; 2]>> {
        let index: std::collections::HashMap<&str, usize> =
            self.names.iter().enumerate().map(|(i, n)| (n.as_str(), i)).collect();
        let q = *index.get(from)?;
        Some(
            to.iter()
                .map(|t| index.get(t).map_or([f32::NAN; 2], |&j| [self.get(q, j), self.get(j, q)]))
                .collect(),
        )
    }

    /// Writes `<stem>.npy` and `<stem>.names.txt` atomically.
    pub fn write(&self, npy: &Path) -> Result<()> {
        let n = self.len();
        let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({n}, {n}), }}");
        // NPY 1.0: magic (6) + version (2) + header length (2) + header, padded to 64 bytes.
        let pad = 64 - (10 + header.len() + 1) % 64;
        header.push_str(&" ".repeat(pad % 64));
        header.push('\n');
        write_atomic(npy, |w| {
            w.write_all(b"\x93NUMPY\x01\x00")?;
            w.write_all(&(header.len() as u16).to_le_bytes())?;
            w.write_all(header.as_bytes())?;
            for v in &self.values {
                w.write_all(&v.to_le_bytes())?;
            }
            Ok(())
        })?;
        write_atomic(&names_path(npy), |w| self.names.iter().try_for_each(|name| writeln!(w, "{name}")))
    }

    /// Reads what [`OverlapMatrix::write`] wrote.
    pub fn read(npy: &Path) -> Result<Self> {
        let bytes = atomic::read_capped(npy, atomic::DATA_LIMIT).map_err(|e| ScenesError::io(npy, e))?;
        let bad = |m: &str| ScenesError::invalid(npy, m.to_owned());
        if bytes.len() < 10 || &bytes[..8] != b"\x93NUMPY\x01\x00" {
            return Err(bad("not an NPY 1.0 file"));
        }
        let header_len = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
        let header =
            std::str::from_utf8(bytes.get(10..10 + header_len).ok_or_else(|| bad("truncated header"))?)
                .map_err(|_| bad("header is not text"))?;
        if !header.contains("'<f4'") || header.contains("'fortran_order': True") {
            return Err(bad("expected a C-ordered little-endian float32 matrix"));
        }
        let names_file = names_path(npy);
        let names: Vec<String> = atomic::read_text(&names_file)
            .map_err(|e| ScenesError::io(&names_file, e))?
            .lines()
            .map(str::to_owned)
            .collect();
        let n = names.len();
        if !header.contains(&format!("({n}, {n})")) {
            return Err(bad(&format!("shape does not match the {n} names in {}", names_file.display())));
        }
        let data = &bytes[10 + header_len..];
        if data.len() != n * n * 4 {
            return Err(bad(&format!("expected {} bytes of data, found {}", n * n * 4, data.len())));
        }
        let values = data.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
        Ok(Self { names, values })
    }
}

/// Which pairs an `overlap` output folder lists (overlap.json's `listed`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Listed {
    /// Every computed pair, and the dense matrix `nso.npy`.
    All,
    /// Only pairs with a non-zero direction, no dense matrix (for scenes of tens of thousands
    /// of frames); every other pair of the job is exactly 0.
    Nonzero,
}

/// The pairs of an `overlap` output folder, dense or sparse.
#[derive(Debug, Clone, PartialEq)]
pub struct ListedPairs {
    /// Every frame of the job (`nso.names.txt`), in job order.
    pub names: Vec<String>,
    pub records: Vec<PairRecord>,
    /// The measures on request its pairs.csv holds.
    pub measures: Vec<Measure>,
    pub listed: Listed,
    /// The job's pair selection, which says which unlisted pairs are 0 when sparse.
    pub selection: PairSelection,
}

impl ListedPairs {
    /// Whether `path` is an `overlap` output folder without a dense matrix (`--outputs
    /// sparse`), whose pairs only [`ListedPairs::read`] can read.
    pub fn is_sparse_folder(path: &Path) -> bool {
        // A tracks-only run's folder (sfm_pairs.csv, no pairs.csv) has no nso.npy either.
        path.is_dir()
            && !path.join("nso.npy").exists()
            && path.join("overlap.json").exists()
            && path.join("pairs.csv").exists()
    }

    /// Reads `dir`'s `pairs.csv`, `nso.names.txt` and `overlap.json`.
    pub fn read(dir: &Path) -> Result<Self> {
        let json_path = dir.join("overlap.json");
        let bytes = atomic::read_capped(&json_path, atomic::TEXT_LIMIT)
            .map_err(|e| ScenesError::io(&json_path, e))?;
        #[derive(Deserialize)]
        struct Header {
            #[serde(default = "all")]
            listed: Listed,
            config: HeaderConfig,
        }
        #[derive(Deserialize)]
        struct HeaderConfig {
            selection: PairSelection,
        }
        fn all() -> Listed {
            Listed::All
        }
        let header: Header = serde_json::from_slice(&bytes)
            .map_err(|e| ScenesError::invalid(&json_path, format!("not an overlap summary ({e})")))?;
        let names_file = dir.join("nso.names.txt");
        let names = atomic::read_text(&names_file)
            .map_err(|e| ScenesError::io(&names_file, e))?
            .lines()
            .map(str::to_owned)
            .collect();
        let (measures, records) = read_pair_csv_with_measures(&dir.join("pairs.csv"))?;
        Ok(Self { names, records, measures, listed: header.listed, selection: header.config.selection })
    }

    /// Whether the job computed pair (i, j) (positions in `names`): listed pairs, and for a
    /// sparse listing every pair of the selection (unlisted ones are 0).
    pub fn unlisted_is_zero(&self, i: usize, j: usize) -> bool {
        self.listed == Listed::Nonzero
            && i != j
            && match self.selection {
                PairSelection::All => true,
                PairSelection::Between { first } => (i < first) != (j < first),
                PairSelection::Sampled { .. } => false,
            }
    }

    /// The dense matrix: NSO(i→j) of listed pairs, 0 for the unlisted pairs a sparse listing
    /// implies, NaN for pairs not computed, 1 on the diagonal.
    pub fn matrix(&self) -> Result<OverlapMatrix> {
        self.measure_matrix(Measure::Nso)
    }

    /// The frustum overlaps of the true poses, vol(F_i ∩ F_j) / vol(F_i), as a matrix: listed
    /// pairs only (pruned pairs of a sparse listing have NSO 0, not necessarily frustum
    /// overlap 0), NaN elsewhere, 1 on the diagonal.
    pub fn frustum_matrix(&self) -> Result<OverlapMatrix> {
        self.measure_matrix(Measure::Frustum)
    }

    /// The dense matrix of `measure`, as [`ListedPairs::matrix`] for NSO (a sparse listing
    /// leaves out pairs where NSO and every measure on request are 0 both ways) and
    /// [`ListedPairs::frustum_matrix`] for the frustum overlap; the scale ratio (`sfm-scale`)
    /// is NaN, not 0, where a pair is unlisted (its shared-point count is 0). An error names the measures the folder has
    /// when it lacks `measure`.
    pub fn measure_matrix(&self, measure: Measure) -> Result<OverlapMatrix> {
        if !measure.always_computed() && !self.measures.contains(&measure) {
            return Err(missing_measure(Path::new("pairs.csv"), measure, &self.measures));
        }
        // Each direction on its own: one may be undefined (SfM of a frame without points). An
        // unlisted pair has no frustum overlap recorded, and no shared point (a scale ratio
        // would have listed it): NaN for both.
        let unlisted_zero = !matches!(measure, Measure::Frustum | Measure::SfmScale);
        let value = |r: &PairRecord| r.measure(measure).map(|v| v.unwrap_or(f64::NAN));
        self.matrix_of(value, unlisted_zero, measure.diagonal())
    }

    fn matrix_of(
        &self,
        value: impl Fn(&PairRecord) -> [f64; 2],
        unlisted_zero: bool,
        diagonal: f32,
    ) -> Result<OverlapMatrix> {
        let mut m = OverlapMatrix::new(self.names.clone());
        let n = self.names.len();
        for i in 0..n {
            for j in 0..n {
                if i == j {
                    m.set(i, i, diagonal);
                } else if unlisted_zero && self.unlisted_is_zero(i, j) {
                    m.set(i, j, 0.0);
                }
            }
        }
        let index: std::collections::HashMap<&str, usize> =
            self.names.iter().enumerate().map(|(i, n)| (n.as_str(), i)).collect();
        for (row, r) in self.records.iter().enumerate() {
            let (Some(&a), Some(&b)) = (index.get(r.name_a.as_str()), index.get(r.name_b.as_str())) else {
                return Err(ScenesError::parse(
                    "pairs.csv",
                    row + 2,
                    "a frame that nso.names.txt does not list",
                ));
            };
            let [ab, ba] = value(r);
            m.set(a, b, ab as f32);
            m.set(b, a, ba as f32);
        }
        Ok(m)
    }
}

/// The matrix of `measure` in `gt` — an `overlap` output folder, dense (`<measure>.npy`) or
/// sparse (from its pairs.csv), or a `.npy` file itself (for NSO) — and the file read.
pub fn read_measure_matrix(gt: &Path, measure: Measure) -> Result<(OverlapMatrix, std::path::PathBuf)> {
    if ListedPairs::is_sparse_folder(gt) {
        return Ok((ListedPairs::read(gt)?.measure_matrix(measure)?, gt.join("pairs.csv")));
    }
    if !gt.is_dir() {
        if measure != Measure::Nso {
            return Err(ScenesError::invalid(
                gt,
                format!("a matrix file holds one measure: give the `overlap` output folder for {measure}"),
            ));
        }
        return Ok((OverlapMatrix::read(gt)?, gt.to_owned()));
    }
    let npy = gt.join(format!("{}.npy", measure.column()));
    if measure == Measure::Frustum {
        // No dense frustum matrix is written: it comes from the pairs.
        return Ok((ListedPairs::read(gt)?.frustum_matrix()?, gt.join("pairs.csv")));
    }
    if !npy.exists() && gt.join(crate::ground_truth::TRACKS_PAIRS_FILE).exists() {
        return Err(ScenesError::invalid(
            gt,
            format!(
                "this ground truth of a sparse model alone has no {measure}: it holds only the SfM measures its \
                 overlap run computed from the tracks (see overlap.json)"
            ),
        ));
    }
    if !npy.exists() && measure != Measure::Nso {
        let has = read_pair_csv_with_measures(&gt.join("pairs.csv")).map(|(m, _)| m).unwrap_or_default();
        return Err(missing_measure(gt, measure, &has));
    }
    Ok((OverlapMatrix::read(&npy)?, npy))
}

/// `measure` is not among the measures an output holds (`has`, besides NSO and the frustum
/// overlap).
pub fn missing_measure(path: &Path, measure: Measure, has: &[Measure]) -> ScenesError {
    let has: Vec<String> =
        [Measure::Nso, Measure::Frustum].iter().chain(has).map(Measure::to_string).collect();
    ScenesError::invalid(
        path,
        format!(
            "this ground truth has no {measure} (it has {}); compute it with `boxoverlap overlap --measure {measure}`",
            has.join(", ")
        ),
    )
}

/// Writes only `<stem>.names.txt` (sparse outputs have no dense matrix).
pub fn write_names(npy: &Path, names: &[String]) -> Result<()> {
    write_atomic(&names_path(npy), |w| names.iter().try_for_each(|name| writeln!(w, "{name}")))
}

/// `nso.npy` → `nso.names.txt`.
pub fn names_path(npy: &Path) -> std::path::PathBuf {
    npy.with_extension("names.txt")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matrix_overlaps_read_both_directions() {
        let mut m = OverlapMatrix::new(vec!["a".into(), "b".into(), "c".into()]);
        m.set(0, 1, 0.2);
        m.set(1, 0, 0.6);
        let s = m.overlaps_with("a", &["b", "c", "zz"]).unwrap();
        assert_eq!(s[0], [0.2, 0.6]);
        assert!(s[1].iter().chain(&s[2]).all(|v| v.is_nan()));
        assert!(m.overlaps_with("zz", &["a"]).is_none());
    }

    #[test]
    fn a_pair_csv_without_measures_is_the_serde_rows_and_measures_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let mut record = PairRecord {
            name_a: "a".into(),
            name_b: "b b".into(),
            nso_ab: 0.1 + 0.2,
            nso_ba: 1.0 / 3.0,
            hits_ab: 7,
            hits_ba: 0,
            points_a: 5000,
            points_b: 4999,
            frustum_ab: 1e-7,
            frustum_ba: 0.0,
            measures: Default::default(),
        };
        // The writer before measures existed: the derived header and rows.
        let mut serde_rows = csv::Writer::from_writer(Vec::new());
        serde_rows.serialize(&record).unwrap();
        let want = serde_rows.into_inner().unwrap();
        let path = dir.path().join("pairs.csv");
        write_pair_csv(&path, &[], [&record]).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), want);
        assert_eq!(read_pair_csv_with_measures(&path).unwrap(), (vec![], vec![record.clone()]));

        record.measures.0.set(Measure::Reprojection, 0.25);
        record.measures.1.set(Measure::Reprojection, 0.5);
        record.measures.1.set(Measure::Mapanything, 0.75);
        let measures = [Measure::Reprojection, Measure::Mapanything];
        write_pair_csv(&path, &measures, [&record]).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(
            text.starts_with(&format!(
                "{},reprojection_ab,reprojection_ba,mapanything_ab,mapanything_ba\n",
                PAIR_COLUMNS.join(",")
            )),
            "{text}"
        );
        assert!(text.trim_end().ends_with(",0.25,0.5,,0.75"), "{text}");
        let (read_measures, records) = read_pair_csv_with_measures(&path).unwrap();
        assert_eq!((read_measures, records), (measures.to_vec(), vec![record.clone()]));
        assert_eq!(record.measure(Measure::Mapanything), [None, Some(0.75)]);
        assert_eq!(record.measure(Measure::Reprojection), [Some(0.25), Some(0.5)]);

        std::fs::write(&path, text.replace("mapanything_ba", "other")).unwrap();
        let e = read_pair_csv(&path).unwrap_err().to_string();
        assert!(e.contains("mapanything has a column for one direction only"), "{e}");
    }

    #[test]
    fn frustum_matrix_holds_the_listed_pairs_only() {
        let record = |a: &str, b: &str, nso: [f64; 2], frustum: [f64; 2]| PairRecord {
            name_a: a.into(),
            name_b: b.into(),
            nso_ab: nso[0],
            nso_ba: nso[1],
            hits_ab: 0,
            hits_ba: 0,
            points_a: 1,
            points_b: 1,
            frustum_ab: frustum[0],
            frustum_ba: frustum[1],
            measures: Default::default(),
        };
        let mut listed = ListedPairs {
            names: vec!["a".into(), "b".into(), "c".into()],
            records: vec![record("a", "b", [0.5, 0.25], [0.75, 0.625])],
            measures: vec![],
            listed: Listed::Nonzero,
            selection: PairSelection::All,
        };
        let e = listed.measure_matrix(Measure::Superglue).unwrap_err().to_string();
        assert!(e.contains("no superglue (it has nso, frustum)") && e.contains("--measure superglue"), "{e}");
        listed.measures.push(Measure::Superglue);
        listed.records[0].measures.0.set(Measure::Superglue, 0.125);
        let superglue = listed.measure_matrix(Measure::Superglue).unwrap();
        // Computed one way only: NaN the other; unlisted in a sparse listing: 0.
        assert_eq!(superglue.get(0, 1), 0.125);
        assert!(superglue.get(1, 0).is_nan());
        assert_eq!((superglue.get(0, 2), superglue.get(2, 2)), (0.0, 1.0));
        let nso = listed.matrix().unwrap();
        let frustum = listed.frustum_matrix().unwrap();
        assert_eq!((nso.get(0, 1), nso.get(1, 0)), (0.5, 0.25));
        assert_eq!((frustum.get(0, 1), frustum.get(1, 0)), (0.75, 0.625));
        // Unlisted in a sparse listing: NSO 0, frustum overlap unknown.
        assert_eq!(nso.get(0, 2), 0.0);
        assert!(frustum.get(0, 2).is_nan());
        assert_eq!(frustum.get(2, 2), 1.0);
    }

    #[test]
    fn pair_list_round_trip_and_errors() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("pairs.txt");
        let pairs = vec![
            DirectedPair { a: "x".into(), b: "y".into(), nso: 0.25 },
            DirectedPair { a: "y".into(), b: "x".into(), nso: 1.0 },
        ];
        write_pair_list(&path, &pairs).unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "x y 0.250000\ny x 1.000000\n");
        assert_eq!(read_pair_list(&path).unwrap(), pairs);
        std::fs::write(&path, "x y 0.5\nx y\n").unwrap();
        let err = read_pair_list(&path).unwrap_err().to_string();
        assert!(err.contains("pairs.txt:2") && err.contains("found 2 fields"), "{err}");
        std::fs::write(&path, "x y NaN\n").unwrap();
        assert!(read_pair_list(&path).unwrap_err().to_string().contains("outside [0, 1]"));
    }

    #[test]
    fn npy_matrix_round_trip_has_numpy_layout() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("nso.npy");
        let mut m = OverlapMatrix::new(vec!["a".into(), "b".into(), "c".into()]);
        m.set(0, 1, 0.5);
        m.set(2, 0, 0.125);
        m.write(&path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let header_len = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
        assert_eq!((10 + header_len) % 64, 0, "data must be 64-byte aligned");
        assert_eq!(bytes.len(), 10 + header_len + 9 * 4);
        let back = OverlapMatrix::read(&path).unwrap();
        assert_eq!(back.names, m.names);
        assert_eq!(back.get(0, 1), 0.5);
        assert_eq!(back.get(2, 0), 0.125);
        assert!(back.get(1, 1).is_nan());
        std::fs::write(names_path(&path), "a\nb\n").unwrap();
        assert!(OverlapMatrix::read(&path).is_err());
    }
}
