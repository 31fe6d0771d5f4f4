//! The overlap measures a ground-truth job computes, by name: the vocabulary the job, its
//! outputs (a pair-CSV column per measure and direction, a dense matrix per measure) and
//! their readers share. Every job computes NSO and the frustum overlap; the reprojection
//! covisibilities are computed on request (`overlap --measure`).

use geometry::ReprojectionOptions;
use serde::{Deserialize, Serialize};

/// One overlap measure of a pair's direction x→y.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Measure {
    /// The normalized surface overlap (the paper's).
    Nso,
    /// The frustum overlap of the true poses (the paper's baseline).
    Frustum,
    /// Reprojection covisibility at every pixel ([`ReprojectionOptions::default`]).
    Reprojection,
    /// SuperGlue's and LoFTR's ScanNet score ([`ReprojectionOptions::superglue`]).
    Superglue,
    /// MapAnything's ground-truth-depth covisibility ([`ReprojectionOptions::mapanything_gt`]).
    Mapanything,
    /// D2-Net's SfM covisibility from a sparse model's tracks ([`geometry::sfm_covisibility`]).
    Sfm,
}

impl bounds::Choice for Measure {
    const WHAT: &'static str = "overlap measure";
    const CHOICES: &'static [(&'static str, &'static str, Self)] = &[
        (
            "nso",
            "Normalized surface overlap (Rau et al. 2020): the share of x's measured points with a neighbour on \
             y's surface within the radius, weighted by normal agreement. Always computed",
            Self::Nso,
        ),
        (
            "frustum",
            "vol(F_x ∩ F_y) / vol(F_x) of the camera frustums truncated at --frustum-far. Always computed",
            Self::Frustum,
        ),
        (
            "reprojection",
            "Share of x's valid pixels that, moved into y with x's depth and both poses, land inside y in front \
             of it and within 10% of y's depth there (|z − D| ≤ 0.1·D); every pixel. SuperGlue's test without \
             its subsampling",
            Self::Reprojection,
        ),
        (
            "superglue",
            "SuperGlue's / LoFTR's ScanNet pair score as mkhorr/supergluetraining \
             scripts/compute_overlap_scores.py computes it: the same test on every 10th pixel, divided by all \
             sampled pixels, valid or not (SuperGlue trained on pairs with the mean of both ways in [0.4, 0.8])",
            Self::Superglue,
        ),
        (
            "mapanything",
            "MapAnything's ground-truth-depth covisibility (data_processing/wai_processing/scripts/\
             covisibility.py): |z − D| < 0.169 + 0.005·z, z > 0.04 m, all pixels in the denominator, an \
             invalid depth in y read as 0; at the depth maps' own resolution (MapAnything resizes to a long \
             side of 224 first)",
            Self::Mapanything,
        ),
        (
            "sfm",
            "D2-Net's MegaDepth overlap (mihaidusmanu/d2-net megadepth_utils/preprocess_scene.py:211-219): \
             |P_x ∩ P_y| / |P_x| over the 3D points of the sparse model's tracks that each image observes; no \
             depth maps. Needs a COLMAP or MegaDepth scene",
            Self::Sfm,
        ),
    ];
}

bounds::choice_text!(Measure);

impl Measure {
    /// Every measure, in the order outputs list them.
    pub const ALL: [Measure; 6] =
        [Self::Nso, Self::Frustum, Self::Reprojection, Self::Superglue, Self::Mapanything, Self::Sfm];
    /// The measures computed on request, in the order outputs list them.
    pub const EXTRA: [Measure; 4] = [Self::Reprojection, Self::Superglue, Self::Mapanything, Self::Sfm];

    /// The name of its pair-CSV columns (`<name>_ab`, `<name>_ba`) and of its dense matrix
    /// (`<name>.npy`).
    pub fn column(self) -> &'static str {
        bounds::Choice::name(self)
    }

    /// Its depth test, sampling and denominator, for the reprojection measures.
    pub fn reprojection(self) -> Option<ReprojectionOptions> {
        match self {
            Self::Nso | Self::Frustum | Self::Sfm => None,
            Self::Reprojection => Some(ReprojectionOptions::default()),
            Self::Superglue => Some(ReprojectionOptions::superglue()),
            Self::Mapanything => Some(ReprojectionOptions::mapanything_gt()),
        }
    }

    /// Whether every job computes it (NSO and the frustum overlap).
    pub fn always_computed(self) -> bool {
        matches!(self, Self::Nso | Self::Frustum)
    }

    /// The measures a job computes besides the ones it always does, from names (`all` for
    /// every one), in [`Measure::ALL`]'s order without repeats.
    pub fn extras_named<S: AsRef<str>>(names: &[S]) -> Result<Vec<Measure>, bounds::UnknownChoice> {
        let mut chosen = Vec::new();
        for name in names {
            if name.as_ref().trim() == "all" {
                chosen.extend(Self::ALL);
            } else {
                chosen.push(name.as_ref().parse()?);
            }
        }
        Ok(Self::extras(&chosen))
    }

    /// `measures` without the always computed ones, in [`Measure::ALL`]'s order without
    /// repeats.
    pub fn extras(measures: &[Measure]) -> Vec<Measure> {
        Self::ALL.into_iter().filter(|m| !m.always_computed() && measures.contains(m)).collect()
    }
}

/// What a sparse model says each frame observes: the input of the SfM covisibility
/// (`--measure sfm`), by frame name. COLMAP and MegaDepth scenes have it.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SceneTracks {
    frames: std::collections::HashMap<String, geometry::SfmImage>,
}

impl SceneTracks {
    pub fn new(frames: std::collections::HashMap<String, geometry::SfmImage>) -> Self {
        Self { frames }
    }

    /// The observations of frame `name`, when the model has the frame.
    pub fn of(&self, name: &str) -> Option<&geometry::SfmImage> {
        self.frames.get(name)
    }
}

/// One direction's values of the measures computed on request, by measure (`None`: not
/// computed). Copy-sized, so a job's results stay plain values.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct MeasureValues([Option<f64>; 4]);

impl MeasureValues {
    fn slot(measure: Measure) -> Option<usize> {
        Measure::EXTRA.iter().position(|&m| m == measure)
    }

    /// The value of `measure`, when it is one computed on request and was computed.
    pub fn get(&self, measure: Measure) -> Option<f64> {
        Self::slot(measure).and_then(|i| self.0[i])
    }

    /// Records `value` for `measure` (ignored for the always computed measures); a value that
    /// is not finite (undefined, as SfM covisibility is for a frame without tracks) is none.
    pub fn set(&mut self, measure: Measure, value: f64) {
        if let Some(i) = Self::slot(measure) {
            self.0[i] = value.is_finite().then_some(value);
        }
    }

    /// Whether no value is recorded.
    pub fn is_empty(&self) -> bool {
        self.0.iter().all(Option::is_none)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_all_expands_and_extras_come_in_one_order() {
        assert_eq!(
            Measure::extras_named(&["all"]).unwrap(),
            vec![Measure::Reprojection, Measure::Superglue, Measure::Mapanything, Measure::Sfm]
        );
        assert_eq!(
            Measure::extras_named(&["mapanything", "nso", "reprojection", "mapanything"]).unwrap(),
            vec![Measure::Reprojection, Measure::Mapanything]
        );
        assert!(Measure::extras_named(&["nso", "frustum"]).unwrap().is_empty());
        let e = Measure::extras_named(&["covis"]).unwrap_err().to_string();
        assert!(e.contains("unknown overlap measure \"covis\"") && e.contains("superglue"), "{e}");
        for m in Measure::ALL {
            assert_eq!(m.to_string().parse::<Measure>().unwrap(), m);
            assert_eq!(m.reprojection().is_none(), m.always_computed() || m == Measure::Sfm);
        }
    }
}
