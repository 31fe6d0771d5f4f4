//! Images to embed or localize that are not a scene's frames: the files of a folder or of a
//! list, named by their file names; and a scene's frames as (name, image) pairs.

use std::path::{Path, PathBuf};

use crate::error::{Result, ScenesError};
use crate::{Scene, Split};

/// The .jpg / .jpeg / .png files of a folder (but not `*.depth.png` depth maps), sorted.
pub fn image_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let entries = std::fs::read_dir(dir)
        .map_err(|e| ScenesError::invalid(dir, format!("cannot list the folder: {e}")))?;
    let mut paths: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension().is_some_and(|e| {
                ["jpg", "jpeg", "png"].contains(&e.to_string_lossy().to_lowercase().as_str())
            })
        })
        // A frame folder's depth maps are PNGs too, but not images to embed or localize.
        .filter(|p| !p.to_string_lossy().ends_with(".depth.png"))
        .collect();
    paths.sort();
    Ok(paths)
}

/// Image paths from a folder ([`image_files`]) or from a text file with one path per line.
pub fn image_folder_or_list(source: &Path) -> Result<Vec<PathBuf>> {
    if source.is_dir() {
        return image_files(source);
    }
    let text = atomic::read_text(source)
        .map_err(|e| ScenesError::invalid(source, format!("cannot read the list of images: {e}")))?;
    Ok(text.lines().map(str::trim).filter(|l| !l.is_empty()).map(PathBuf::from).collect())
}

/// (file name, path) of image files: the names a gallery of loose images holds.
pub fn named_by_file(paths: Vec<PathBuf>) -> Vec<(String, PathBuf)> {
    paths
        .into_iter()
        .map(|p| (p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(), p))
        .collect()
}

impl Scene {
    /// (frame name, image path) of the frames, of one split (in blocks of `block`) when given.
    pub fn images(&self, split: Option<Split>, block: usize) -> Vec<(String, PathBuf)> {
        self.frames
            .iter()
            .enumerate()
            .filter(|(i, _)| split.is_none_or(|s| Split::of_index_in(*i, block) == s))
            .map(|(_, f)| (f.name.clone(), f.image.clone()))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_folder_gives_its_colour_images_sorted_and_a_list_its_lines() {
        let dir = tempfile::tempdir().unwrap();
        for name in ["b.JPG", "a.png", "frame-000000.depth.png", "notes.txt", "c.jpeg"] {
            std::fs::write(dir.path().join(name), b"").unwrap();
        }
        let found = image_files(dir.path()).unwrap();
        let names: Vec<String> = named_by_file(found).into_iter().map(|(n, _)| n).collect();
        assert_eq!(names, ["a.png", "b.JPG", "c.jpeg"]);
        let list = dir.path().join("list.txt");
        std::fs::write(&list, "x/1.jpg\n\n  y/2.png \n").unwrap();
        assert_eq!(
            image_folder_or_list(&list).unwrap(),
            [PathBuf::from("x/1.jpg"), PathBuf::from("y/2.png")]
        );
        let missing = image_files(&dir.path().join("none")).unwrap_err().to_string();
        assert!(missing.contains("none: cannot list the folder"), "{missing}");
    }
}
