//! The gallery file format: embeddings of N images with their names and the identity of the
//! checkpoint that made them.
//!
//! A gallery is a directory holding
//! - `gallery.json`: format name and version, kind (`box` or `vector`), dimension D, count
//!   N, checkpoint identity, `created_by`, the image names (in row order), optionally a
//!   source stamp per image (what the image file was when it was embedded, so that a
//!   changed file is embedded again), and the name and FNV-1a 64 hash of the tensor file;
//! - `embeddings-<hash>.safetensors`: f32 tensors of shape [N, D] — `lower` and `upper`
//!   for boxes, `vectors` for vectors — with the checkpoint identity in its metadata.
//!
//! Writes are atomic and `gallery.json` is the commit point: the tensor file gets a new,
//! content-derived name and is renamed into place first, then `gallery.json` is replaced
//! by a rename, then the superseded tensor file is removed. A reader therefore sees either
//! the old gallery or the new one, never a mix. An interrupted write leaves at most a stray
//! file, which the next write removes (tensor files that `gallery.json` does not name, and
//! temporary files of writers that no longer run). One writer per gallery at a time.

use std::collections::HashMap;
use std::fs;
use std::path::{Path, PathBuf};

use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};

use crate::algebra::BoxEmbedding;
use crate::error::{BoxesError, Result};
use crate::index::GalleryIndex;

/// File name of a gallery's header inside its directory.
pub const GALLERY_JSON: &str = "gallery.json";

/// The `format` field of `gallery.json`.
pub const FORMAT_NAME: &str = "boxoverlap-gallery";

/// The format version this crate writes and reads.
pub const FORMAT_VERSION: u32 = 1;

/// What a gallery stores per image.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EmbeddingKind {
    /// A box: lower and upper corners.
    Box,
    /// A vector (the paper's vector baseline).
    Vector,
}

impl EmbeddingKind {
    /// `box` or `vector`, as galleries and messages name it.
    pub fn name(self) -> &'static str {
        match self {
            EmbeddingKind::Box => "box",
            EmbeddingKind::Vector => "vector",
        }
    }
}

#[derive(Debug, Serialize, Deserialize)]
struct Header {
    format: String,
    version: u32,
    kind: EmbeddingKind,
    dim: usize,
    count: usize,
    checkpoint: String,
    created_by: String,
    tensors: String,
    tensors_fnv1a64: String,
    names: Vec<String>,
    /// One per name when present ("" where unknown); absent in galleries written before.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    sources: Vec<String>,
    /// The fingerprint of the scene every image is a frame of, when they all are of one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    scene_fingerprint: Option<String>,
}

/// Embeddings of named images, made by one checkpoint.
#[derive(Debug, Clone)]
pub struct Gallery {
    kind: EmbeddingKind,
    dim: usize,
    checkpoint: String,
    created_by: String,
    names: Vec<String>,
    /// Row of each name.
    rows: HashMap<String, usize>,
    /// Source stamp of each row ("" where unknown).
    sources: Vec<String>,
    /// The scene every image is a frame of, where they all are of one (`None`: unknown or mixed).
    scene_fingerprint: Option<String>,
    /// Row-major N×D: lower corners (boxes) or the vectors.
    first: Vec<f32>,
    /// Row-major N×D upper corners (boxes only).
    second: Vec<f32>,
}

impl Gallery {
    /// An empty gallery to fill with [`Gallery::push_box`] or [`Gallery::push_vector`].
    pub fn new(
        kind: EmbeddingKind,
        dim: usize,
        checkpoint: impl Into<String>,
        created_by: impl Into<String>,
    ) -> Result<Self> {
        if dim == 0 {
            return Err(BoxesError::InvalidParameter("gallery dimension must be at least 1".into()));
        }
        Ok(Gallery {
            kind,
            dim,
            checkpoint: checkpoint.into(),
            created_by: created_by.into(),
            names: Vec::new(),
            rows: HashMap::new(),
            sources: Vec::new(),
            scene_fingerprint: None,
            first: Vec::new(),
            second: Vec::new(),
        })
    }

    /// Box or vector.
    #[must_use]
    pub fn kind(&self) -> EmbeddingKind {
        self.kind
    }

    /// Dimension D.
    #[must_use]
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Number of images.
    #[must_use]
    pub fn len(&self) -> usize {
        self.names.len()
    }

    /// Whether the gallery holds no image.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }

    /// Identity of the checkpoint that made the embeddings.
    #[must_use]
    pub fn checkpoint(&self) -> &str {
        &self.checkpoint
    }

    /// The program (and version) that wrote the gallery.
    #[must_use]
    pub fn created_by(&self) -> &str {
        &self.created_by
    }

    /// The fingerprint of the scene whose frames these are (a scene's own fingerprint, such
    /// as `scenes::Scene::fingerprint`), when every image is a frame of that one scene.
    #[must_use]
    pub fn scene_fingerprint(&self) -> Option<&str> {
        self.scene_fingerprint.as_deref()
    }

    /// Records that every image is a frame of the scene with `fingerprint`.
    pub fn set_scene_fingerprint(&mut self, fingerprint: impl Into<String>) {
        self.scene_fingerprint = Some(fingerprint.into());
    }

    /// Image names in row order.
    #[must_use]
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// Whether an image of this name is in the gallery (to skip it when appending).
    #[must_use]
    pub fn contains(&self, name: &str) -> bool {
        self.rows.contains_key(name)
    }

    /// The source stamp recorded for image `name` (see [`Gallery::set_source`]); `None` when
    /// the image is not here or was stored without one.
    #[must_use]
    pub fn source(&self, name: &str) -> Option<&str> {
        self.rows.get(name).map(|&i| self.sources[i].as_str()).filter(|s| !s.is_empty())
    }

    /// Records what image `name` was made from — any text that changes when the image
    /// does, e.g. [`file_stamp`] — so that a later embed can tell a changed file.
    pub fn set_source(&mut self, name: &str, stamp: impl Into<String>) -> Result<()> {
        let &i = self
            .rows
            .get(name)
            .ok_or_else(|| BoxesError::InvalidParameter(format!("no image {name:?} in the gallery")))?;
        self.sources[i] = stamp.into();
        Ok(())
    }

    fn check_kind(&self, kind: EmbeddingKind) -> Result<()> {
        if self.kind != kind {
            return Err(BoxesError::WrongKind {
                expected: kind.name().into(),
                found: self.kind.name().into(),
            });
        }
        Ok(())
    }

    fn add_name(&mut self, name: &str) -> Result<()> {
        if name.is_empty() {
            return Err(BoxesError::InvalidParameter("image names must not be empty".into()));
        }
        if self.rows.contains_key(name) {
            return Err(BoxesError::DuplicateName(name.to_owned()));
        }
        self.rows.insert(name.to_owned(), self.names.len());
        self.names.push(name.to_owned());
        self.sources.push(String::new());
        Ok(())
    }

    /// Adds a box for image `name`.
    pub fn push_box(&mut self, name: &str, b: &BoxEmbedding) -> Result<()> {
        self.check_kind(EmbeddingKind::Box)?;
        if b.dim() != self.dim {
            return Err(BoxesError::DimensionMismatch { expected: self.dim, got: b.dim() });
        }
        self.add_name(name)?;
        self.first.extend_from_slice(b.lower());
        self.second.extend_from_slice(b.upper());
        Ok(())
    }

    /// Adds a vector for image `name`.
    pub fn push_vector(&mut self, name: &str, v: &[f32]) -> Result<()> {
        self.check_kind(EmbeddingKind::Vector)?;
        if v.len() != self.dim {
            return Err(BoxesError::DimensionMismatch { expected: self.dim, got: v.len() });
        }
        if v.iter().any(|x| !x.is_finite()) {
            return Err(BoxesError::InvalidParameter(format!("vector of {name:?} is not finite")));
        }
        self.add_name(name)?;
        self.first.extend_from_slice(v);
        Ok(())
    }

    /// The box of image `i`.
    pub fn box_at(&self, i: usize) -> Result<BoxEmbedding> {
        self.check_kind(EmbeddingKind::Box)?;
        let (d, n) = (self.dim, self.len());
        if i >= n {
            return Err(BoxesError::InvalidParameter(format!("image {i} of a gallery of {n}")));
        }
        BoxEmbedding::new(self.first[i * d..(i + 1) * d].to_vec(), self.second[i * d..(i + 1) * d].to_vec())
    }

    /// The vector of image `i`.
    pub fn vector_at(&self, i: usize) -> Result<&[f32]> {
        self.check_kind(EmbeddingKind::Vector)?;
        let n = self.len();
        if i >= n {
            return Err(BoxesError::InvalidParameter(format!("image {i} of a gallery of {n}")));
        }
        Ok(&self.first[i * self.dim..(i + 1) * self.dim])
    }

    /// Row-major N×D lower and upper corners (boxes only).
    pub fn corners(&self) -> Result<(&[f32], &[f32])> {
        self.check_kind(EmbeddingKind::Box)?;
        Ok((&self.first, &self.second))
    }

    /// Row-major N×D vectors (vector galleries only).
    pub fn vectors(&self) -> Result<&[f32]> {
        self.check_kind(EmbeddingKind::Vector)?;
        Ok(&self.first)
    }

    /// An index over the gallery's boxes (gallery row i is index i).
    pub fn index(&self) -> Result<GalleryIndex> {
        let (lower, upper) = self.corners()?;
        GalleryIndex::from_corners(self.dim, lower, upper)
    }

    /// Adds every image of `other`; it must be of the same checkpoint, kind and dimension,
    /// and hold no name that is already here. Nothing is added when any check fails.
    pub fn extend(&mut self, other: &Gallery) -> Result<()> {
        self.merge(other, false)
    }

    /// Like [`Gallery::extend`], but an image of `other` whose name is here replaces that
    /// row (in place, keeping the order) instead of being refused.
    pub fn replace_or_extend(&mut self, other: &Gallery) -> Result<()> {
        self.merge(other, true)
    }

    fn merge(&mut self, other: &Gallery, replace: bool) -> Result<()> {
        if other.checkpoint != self.checkpoint {
            return Err(BoxesError::CheckpointMismatch {
                path: PathBuf::from("(in memory)"),
                expected: other.checkpoint.clone(),
                found: self.checkpoint.clone(),
            });
        }
        other.check_kind(self.kind)?;
        if other.dim != self.dim {
            return Err(BoxesError::DimensionMismatch { expected: self.dim, got: other.dim });
        }
        // Images of two scenes, or of an unknown one, are of no one scene.
        if self.scene_fingerprint != other.scene_fingerprint {
            self.scene_fingerprint = None;
        }
        if !replace {
            if let Some(dup) = other.names.iter().find(|n| self.rows.contains_key(*n)) {
                return Err(BoxesError::DuplicateName(dup.clone()));
            }
        }
        let d = self.dim;
        let boxes = self.kind == EmbeddingKind::Box;
        for (j, name) in other.names.iter().enumerate() {
            let row = |v: &[f32]| v[j * d..(j + 1) * d].to_vec();
            match self.rows.get(name) {
                Some(&i) => {
                    self.first[i * d..(i + 1) * d].copy_from_slice(&other.first[j * d..(j + 1) * d]);
                    if boxes {
                        self.second[i * d..(i + 1) * d].copy_from_slice(&other.second[j * d..(j + 1) * d]);
                    }
                    self.sources[i].clone_from(&other.sources[j]);
                }
                None => {
                    self.rows.insert(name.clone(), self.names.len());
                    self.names.push(name.clone());
                    self.sources.push(other.sources[j].clone());
                    self.first.extend(row(&other.first));
                    if boxes {
                        self.second.extend(row(&other.second));
                    }
                }
            }
        }
        Ok(())
    }

    /// Writes the gallery into directory `dir` (created if missing), atomically, replacing a
    /// gallery there. An empty gallery is an error and writes nothing.
    pub fn write(&self, dir: &Path) -> Result<()> {
        if self.is_empty() {
            return Err(BoxesError::EmptyGallery);
        }
        fs::create_dir_all(dir).map_err(|e| BoxesError::io(dir, e))?;
        let (n, d) = (self.len(), self.dim);
        let first = f32_bytes(&self.first);
        let second = f32_bytes(&self.second);
        let mut views = Vec::new();
        let to_err =
            |e: safetensors::SafeTensorError| BoxesError::corrupt(dir, format!("cannot serialise: {e}"));
        let view = |data| TensorView::new(Dtype::F32, vec![n, d], data).map_err(to_err);
        match self.kind {
            EmbeddingKind::Box => {
                views.push(("lower", view(&first)?));
                views.push(("upper", view(&second)?));
            }
            EmbeddingKind::Vector => views.push(("vectors", view(&first)?)),
        }
        let metadata = [
            ("checkpoint".to_owned(), self.checkpoint.clone()),
            ("kind".to_owned(), self.kind.name().to_owned()),
            ("count".to_owned(), n.to_string()),
        ]
        .into_iter()
        .collect();
        let bytes =
            atomic::sorted_safetensors(safetensors::serialize(views, Some(metadata)).map_err(to_err)?);
        let hash = format!("{:016x}", fnv1a64(&bytes));
        let tensors = format!("embeddings-{hash}.safetensors");
        let started = std::time::SystemTime::now();
        write_atomic(&dir.join(&tensors), &bytes)?;
        let header = Header {
            format: FORMAT_NAME.into(),
            version: FORMAT_VERSION,
            kind: self.kind,
            dim: d,
            count: n,
            checkpoint: self.checkpoint.clone(),
            created_by: self.created_by.clone(),
            tensors: tensors.clone(),
            tensors_fnv1a64: hash,
            names: self.names.clone(),
            scene_fingerprint: self.scene_fingerprint.clone(),
            sources: if self.sources.iter().all(String::is_empty) {
                Vec::new()
            } else {
                self.sources.clone()
            },
        };
        let json = serde_json::to_vec_pretty(&header)
            .map_err(|e| BoxesError::corrupt(dir.join(GALLERY_JSON), format!("cannot serialise: {e}")))?;
        write_atomic(&dir.join(GALLERY_JSON), &json)?;
        remove_unnamed_tensor_files(dir, &tensors, started);
        // Gallery writes are rare: sweep on each, not only on this process's first.
        let _ = atomic::sweep_stale(dir);
        Ok(())
    }

    /// Reads the gallery in directory `dir`, checking that both files agree.
    pub fn read(dir: &Path) -> Result<Self> {
        let (header, json_path) = read_header(dir)?;
        let corrupt_json = |reason: String| BoxesError::corrupt(&json_path, reason);
        if header.format != FORMAT_NAME || header.version != FORMAT_VERSION {
            return Err(corrupt_json(format!(
                "format {:?} version {} is not {FORMAT_NAME:?} version {FORMAT_VERSION}",
                header.format, header.version
            )));
        }
        if header.count == 0 || header.names.is_empty() {
            // Never written so (`write` refuses an empty gallery); named, unlike `EmptyGallery`.
            return Err(corrupt_json(format!(
                "it holds no images (count {}, {} names)",
                header.count,
                header.names.len()
            )));
        }
        if header.dim == 0 {
            return Err(corrupt_json("dimension 0".into()));
        }
        if header.names.len() != header.count {
            return Err(corrupt_json(format!("{} names for {} images", header.names.len(), header.count)));
        }
        if !header.sources.is_empty() && header.sources.len() != header.count {
            return Err(corrupt_json(format!(
                "{} source stamps for {} images",
                header.sources.len(),
                header.count
            )));
        }
        if !is_plain_file_name(&header.tensors) {
            return Err(corrupt_json(format!(
                "tensor file name {:?} is not a plain file name",
                header.tensors
            )));
        }
        let tensor_path = dir.join(&header.tensors);
        let bytes = atomic::read_capped(&tensor_path, atomic::DATA_LIMIT)
            .map_err(|e| BoxesError::io(&tensor_path, e))?;
        let corrupt = |reason: String| BoxesError::corrupt(&tensor_path, reason);
        let hash = format!("{:016x}", fnv1a64(&bytes));
        if hash != header.tensors_fnv1a64 {
            return Err(corrupt(format!(
                "content hash {hash} does not match {} ({}): the file is damaged or from another gallery",
                json_path.display(),
                header.tensors_fnv1a64
            )));
        }
        let st =
            SafeTensors::deserialize(&bytes).map_err(|e| corrupt(format!("not a safetensors file: {e}")))?;
        let load = |name: &str| -> Result<Vec<f32>> {
            let t = st.tensor(name).map_err(|e| corrupt(format!("tensor {name:?}: {e}")))?;
            if t.dtype() != Dtype::F32 || t.shape() != [header.count, header.dim] {
                return Err(corrupt(format!(
                    "tensor {name:?} is {:?} {:?}, expected F32 [{}, {}]",
                    t.dtype(),
                    t.shape(),
                    header.count,
                    header.dim
                )));
            }
            let v: Vec<f32> =
                t.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
            if let Some(pos) = v.iter().position(|x| !x.is_finite()) {
                return Err(corrupt(format!("tensor {name:?} has a non-finite value at {pos}")));
            }
            Ok(v)
        };
        let (first, second) = match header.kind {
            EmbeddingKind::Box => {
                let (lower, upper) = (load("lower")?, load("upper")?);
                if let Some(pos) = lower.iter().zip(&upper).position(|(m, mx)| m > mx) {
                    return Err(corrupt(format!(
                        "box {} has lower corner above upper in dimension {}",
                        pos / header.dim,
                        pos % header.dim
                    )));
                }
                (lower, upper)
            }
            EmbeddingKind::Vector => (load("vectors")?, Vec::new()),
        };
        let mut rows = HashMap::with_capacity(header.count);
        for (i, name) in header.names.iter().enumerate() {
            if rows.insert(name.clone(), i).is_some() {
                return Err(corrupt_json(format!("image name {name:?} appears twice")));
            }
        }
        let sources =
            if header.sources.is_empty() { vec![String::new(); header.count] } else { header.sources };
        Ok(Gallery {
            kind: header.kind,
            dim: header.dim,
            checkpoint: header.checkpoint,
            created_by: header.created_by,
            names: header.names,
            rows,
            sources,
            scene_fingerprint: header.scene_fingerprint,
            first,
            second,
        })
    }

    /// Reads the gallery in `dir` and checks that `checkpoint` made it.
    pub fn read_for(dir: &Path, checkpoint: &str) -> Result<Self> {
        let g = Self::read(dir)?;
        if g.checkpoint != checkpoint {
            return Err(BoxesError::CheckpointMismatch {
                path: dir.join(GALLERY_JSON),
                expected: checkpoint.to_owned(),
                found: g.checkpoint,
            });
        }
        Ok(g)
    }

    /// Appends the images of `new` to the gallery in `dir` (or writes `new` there if `dir`
    /// holds no gallery yet) and returns the whole gallery. Errors, writing nothing, when
    /// the gallery there was made by another checkpoint, is of another kind or dimension,
    /// or already holds one of the names; callers skip known names with
    /// [`Gallery::contains`] first, so old images are never embedded again.
    pub fn append(dir: &Path, new: &Gallery) -> Result<Gallery> {
        Self::write_merged(dir, new, false)
    }

    /// Like [`Gallery::append`], but images of `new` that the gallery holds replace their
    /// rows: for images whose file changed since they were embedded (see
    /// [`Gallery::source`]).
    pub fn update(dir: &Path, new: &Gallery) -> Result<Gallery> {
        Self::write_merged(dir, new, true)
    }

    fn write_merged(dir: &Path, new: &Gallery, replace: bool) -> Result<Gallery> {
        if !dir.join(GALLERY_JSON).exists() {
            new.write(dir)?;
            return Ok(new.clone());
        }
        let mut g = Self::read_for(dir, &new.checkpoint)?;
        if new.is_empty() {
            return Ok(g);
        }
        g.merge(new, replace)?;
        g.write(dir)?;
        Ok(g)
    }
}

/// What an update of a gallery must embed ([`PendingImages::of`]).
#[derive(Debug, Default)]
pub struct PendingImages {
    /// (name, path) of the images to embed: those the gallery does not hold, and those whose
    /// file changed since it was embedded.
    pub items: Vec<(String, PathBuf)>,
    /// The stamps already taken of changed files, so that each file is hashed once.
    stamps: HashMap<String, String>,
    /// Of `items`, the images the gallery holds whose file changed (or cannot be read: embedding
    /// it again names the problem).
    pub changed: usize,
    /// Images the gallery holds with an unchanged file, left out.
    pub unchanged: usize,
    /// Images the gallery holds without a source stamp (written by an earlier version): kept
    /// without checking their files.
    pub unstamped: usize,
}

impl PendingImages {
    /// The images of `items` that an update of `existing` (none: a new gallery) must embed.
    #[must_use]
    pub fn of(existing: Option<&Gallery>, mut items: Vec<(String, PathBuf)>) -> Self {
        let mut pending = PendingImages::default();
        let Some(gallery) = existing else {
            pending.items = items;
            return pending;
        };
        let before = items.len();
        items.retain(|(name, path)| {
            if !gallery.contains(name) {
                return true;
            }
            let Some(stamp) = gallery.source(name) else {
                pending.unstamped += 1;
                return false;
            };
            match file_stamp(path) {
                Ok(now) if now == stamp => false,
                Ok(now) => {
                    pending.stamps.insert(name.clone(), now);
                    pending.changed += 1;
                    true
                }
                Err(_) => {
                    pending.changed += 1;
                    true
                }
            }
        });
        pending.unchanged = before - items.len() - pending.unstamped;
        pending.items = items;
        pending
    }

    /// Records in `embedded` (the gallery of [`PendingImages::items`]) the source stamp of each
    /// of its images, so that a later update can tell a changed file.
    pub fn stamp(mut self, embedded: &mut Gallery) -> Result<()> {
        for (name, path) in &self.items {
            let stamp = match self.stamps.remove(name) {
                Some(stamp) => stamp,
                None => file_stamp(path)?,
            };
            embedded.set_source(name, stamp)?;
        }
        Ok(())
    }
}

/// A source stamp of the file at `path`: its size and the FNV-1a hash of its bytes, which
/// change when the file does (a copy keeps them, unlike a modification time).
pub fn file_stamp(path: &Path) -> Result<String> {
    let bytes = atomic::read_capped(path, atomic::TEXT_LIMIT).map_err(|e| BoxesError::io(path, e))?;
    Ok(format!("{}:{:016x}", bytes.len(), fnv1a64(&bytes)))
}

/// After `gallery.json` names `current`: removes the other tensor files in `dir` from
/// before `started` — superseded by this write, or orphaned by a write that was killed
/// before its commit. Best effort: a stray file is harmless, as nothing names it.
fn remove_unnamed_tensor_files(dir: &Path, current: &str, started: std::time::SystemTime) {
    let Ok(entries) = fs::read_dir(dir) else { return };
    for entry in entries.flatten() {
        let name = entry.file_name();
        let Some(name) = name.to_str() else { continue };
        let ours = name.starts_with("embeddings-") && name.ends_with(".safetensors") && name != current;
        let older = entry.metadata().and_then(|m| m.modified()).is_ok_and(|t| t < started);
        if ours && older {
            let _ = fs::remove_file(entry.path());
        }
    }
}

fn read_header(dir: &Path) -> Result<(Header, PathBuf)> {
    let path = dir.join(GALLERY_JSON);
    let text = atomic::read_capped(&path, atomic::TEXT_LIMIT).map_err(|e| BoxesError::io(&path, e))?;
    let header: Header = serde_json::from_slice(&text)
        .map_err(|e| BoxesError::corrupt(&path, format!("not a gallery header: {e}")))?;
    Ok((header, path))
}

fn is_plain_file_name(name: &str) -> bool {
    !name.is_empty() && Path::new(name).file_name().is_some_and(|f| f == name) && !name.starts_with('.')
}

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// FNV-1a, 64 bit: a fast content check that ties gallery.json to its tensor file (not a
/// defence against tampering).
#[must_use]
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3))
}

fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    atomic::write_bytes(path, bytes).map_err(|e| BoxesError::io(path, e))
}
