//! The train / validation / test split that every result on 7-Scenes-style sequences uses
//! (`../shared/data/README.md`): frame i belongs to block b = i / 50; test if b % 5 == 4,
//! validation if b % 5 == 2, train otherwise. Whole blocks keep near-duplicate neighbours of
//! a test frame out of training.

use serde::{Deserialize, Serialize};

use crate::frame::Frame;

/// Frames per block of the split.
pub const BLOCK: usize = 50;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    Train,
    Val,
    Test,
}

impl Split {
    /// The split of the frame at position `index` of its sequence.
    pub fn of_index(index: usize) -> Self {
        Self::of_index_in(index, BLOCK)
    }

    /// The same rule with blocks of `block` frames (short sequences such as the demo's use
    /// smaller blocks so that every split gets frames; 0 is taken as 1).
    pub fn of_index_in(index: usize, block: usize) -> Self {
        match (index / block.max(1)) % 5 {
            4 => Self::Test,
            2 => Self::Val,
            _ => Self::Train,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Train => "train",
            Self::Val => "val",
            Self::Test => "test",
        }
    }
}

impl std::fmt::Display for Split {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Split {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "train" => Ok(Self::Train),
            "val" | "validation" => Ok(Self::Val),
            "test" => Ok(Self::Test),
            other => Err(format!("unknown split {other:?}: expected train, val or test")),
        }
    }
}

/// The frames of `split`, by their position in `frames` (the sequence order), with their
/// positions.
pub fn select(frames: &[Frame], split: Split) -> Vec<(usize, &Frame)> {
    select_in(frames, split, BLOCK)
}

/// [`select`] with blocks of `block` frames.
pub fn select_in(frames: &[Frame], split: Split, block: usize) -> Vec<(usize, &Frame)> {
    frames.iter().enumerate().filter(|(i, _)| Split::of_index_in(*i, block) == split).collect()
}

/// The frames of a ground-truth job (`overlap --split --limit --against`): those of `split`
/// (every frame when None), at most `limit` of them, then with `against` every frame of that
/// split; and where that second group begins (the job's pairs run between the groups).
pub fn job_frames(
    frames: &[Frame],
    (split, against): (Option<Split>, Option<Split>),
    block: usize,
    limit: Option<usize>,
) -> (Vec<&Frame>, Option<usize>) {
    let of = |split: Split| select_in(frames, split, block).into_iter().map(|(_, f)| f);
    let mut chosen: Vec<&Frame> = match split {
        Some(split) => of(split).collect(),
        None => frames.iter().collect(),
    };
    chosen.truncate(limit.unwrap_or(usize::MAX));
    let first = chosen.len();
    match against {
        Some(against) => {
            chosen.extend(of(against));
            (chosen, Some(first))
        }
        None => (chosen, None),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn redkitchen_split_sizes_and_blocks() {
        let count = |s| (0..1000).filter(|&i| Split::of_index(i) == s).count();
        assert_eq!((count(Split::Train), count(Split::Val), count(Split::Test)), (600, 200, 200));
        assert_eq!(Split::of_index(199), Split::Train);
        assert_eq!(Split::of_index(200), Split::Test);
        assert_eq!(Split::of_index(249), Split::Test);
        assert_eq!(Split::of_index(100), Split::Val);
        assert_eq!(Split::of_index(999), Split::Test);
        assert_eq!(Split::of_index(850), Split::Val);
        assert_eq!("validation".parse::<Split>(), Ok(Split::Val));
        assert_eq!(Split::of_index_in(24, 5), Split::Test);
        assert_eq!(Split::of_index_in(25, 5), Split::Train);
        assert_eq!(Split::of_index_in(12, 5), Split::Val);
    }

    #[test]
    fn job_frames_take_the_split_then_the_limit_then_the_other_split() {
        use crate::frame::{DepthSource, Frame};
        let frame = |i: usize| Frame {
            name: format!("frame-{i:06}"),
            image: "x.png".into(),
            depth: DepthSource::ColmapBin("x.bin".into()),
            camera: geometry::Camera {
                intrinsics: geometry::Intrinsics::new(500.0, 500.0, 32.0, 24.0).unwrap(),
                width: 64,
                height: 48,
                world_from_camera: geometry::Pose::identity(),
            },
        };
        let frames: Vec<Frame> = (0..25).map(frame).collect();
        let names =
            |chosen: &[&Frame]| chosen.iter().map(|f| f.name[6..].parse().unwrap()).collect::<Vec<usize>>();
        // Blocks of 5: train 0–9 and 15–19, val 10–14, test 20–24.
        let (all, second) = job_frames(&frames, (None, None), 5, Some(3));
        assert_eq!((names(&all), second), (vec![0, 1, 2], None));
        let (test, second) = job_frames(&frames, (Some(Split::Test), None), 5, None);
        assert_eq!((names(&test), second), (vec![20, 21, 22, 23, 24], None));
        let (between, second) = job_frames(&frames, (Some(Split::Test), Some(Split::Val)), 5, Some(2));
        assert_eq!((names(&between), second), (vec![20, 21, 10, 11, 12, 13, 14], Some(2)));
    }
}
