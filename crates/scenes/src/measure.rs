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
    /// D2-Net's scale ratio of the shared points, from the same tracks
    /// ([`geometry::SfmCovisibility::scale`]): symmetric and ≥ 1, not an overlap.
    SfmScale,
    /// [`Measure::Mapanything`] after MapAnything's resize of both depth maps to a long side
    /// of 224 ([`geometry::resize_like_mapanything`]), as its shipped configurations run it.
    Mapanything224,
    /// LoFTR's ScanNet score ([`ReprojectionOptions::loftr`]): SuperGlue's at 0.15.
    Loftr,
    /// MapAnything's covisibility for MVS depth ([`ReprojectionOptions::mapanything_mvs`]),
    /// resized to 224 as its MVS configuration runs it.
    MapanythingMvs,
    /// glue-factory's shared-point count ([`geometry::SfmCovisibility::shared`]): the 3D
    /// points both frames observe, symmetric; a count, not an overlap.
    SfmCount,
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
        (
            "sfm-scale",
            "D2-Net's MegaDepth scale ratio (mihaidusmanu/d2-net megadepth_utils/preprocess_scene.py:145-152, \
             :189-193, :222-228): the minimum over the 3D points x and y share of max(d_x/d_y, d_y/d_x), d a \
             point's depth in the camera divided by its mean focal length (fx + fy)/2; symmetric, ≥ 1 (a scale \
             ratio, not an overlap: no train/eval target or oracle), NaN without a shared point. Needs a COLMAP \
             or MegaDepth scene",
            Self::SfmScale,
        ),
        (
            "mapanything-224",
            "MapAnything's covisibility as its shipped configurations run it (covisibility_gt_depth.yaml: \
             target_size 224): both depth maps first resized to a long side of 224 by nearest interpolation \
             (covis_utils.py:78-94), the intrinsics scaled with them, then the mapanything test",
            Self::Mapanything224,
        ),
        (
            "loftr",
            "LoFTR's ScanNet pair score: superglue's test with a relative tolerance of 0.15, as LoFTR's authors \
             stated it (zju3dv/LoFTR#29; the code is not released); LoFTR trained on pairs with a score > 0.4 \
             (src/datasets/scannet.py:45-47)",
            Self::Loftr,
        ),
        (
            "mapanything-mvs",
            "MapAnything's covisibility for depth from multi-view stereo (covisibility_gt_depth_mvs.yaml:17-20): \
             |z − D| < 0.847 + 0.005·z after the same resize to a long side of 224, otherwise as mapanything",
            Self::MapanythingMvs,
        ),
        (
            "sfm-count",
            "glue-factory's covisibility count (cvg/glue-factory gluefactory/datasets/eth3d.py:135-147): \
             |P_x ∩ P_y|, the number of 3D points of the sparse model both frames observe; symmetric, a count \
             (not an overlap: no train/eval target or oracle); glue-factory's ETH3D pairs need ≥ 500 \
             (min_covisibility, :68). Needs a COLMAP or MegaDepth scene",
            Self::SfmCount,
        ),
    ];
}

bounds::choice_text!(Measure);

impl Measure {
    /// Every measure, in the order outputs list them.
    pub const ALL: [Measure; 11] = [
        Self::Nso,
        Self::Frustum,
        Self::Reprojection,
        Self::Superglue,
        Self::Mapanything,
        Self::Sfm,
        Self::SfmScale,
        Self::Mapanything224,
        Self::Loftr,
        Self::MapanythingMvs,
        Self::SfmCount,
    ];
    /// The measures computed on request: [`Measure::ALL`] after NSO and the frustum overlap,
    /// in the order outputs list them (a new one goes last: resume logs list values in this
    /// order).
    pub const EXTRA: [Measure; 9] = {
        let mut extra = [Self::Reprojection; 9];
        let mut i = 0;
        while i < extra.len() {
            extra[i] = Self::ALL[i + 2];
            i += 1;
        }
        extra
    };

    /// The name of its pair-CSV columns (`<name>_ab`, `<name>_ba`) and of its dense matrix
    /// (`<name>.npy`): its name with `_` for `-` (`sfm-scale` → `sfm_scale_ab`, `sfm_scale.npy`).
    pub fn column(self) -> &'static str {
        match self {
            Self::SfmScale => "sfm_scale",
            Self::Mapanything224 => "mapanything_224",
            Self::MapanythingMvs => "mapanything_mvs",
            Self::SfmCount => "sfm_count",
            _ => bounds::Choice::name(self),
        }
    }

    /// What its dense matrix holds on the diagonal: 1 (a frame with itself), NaN for
    /// `sfm-count`, a count of pairs.
    pub fn diagonal(self) -> f32 {
        if self == Self::SfmCount {
            f32::NAN
        } else {
            1.0
        }
    }

    /// The long side both depth maps are resized to first, for the measures that resize.
    pub fn resize(self) -> Option<u32> {
        matches!(self, Self::Mapanything224 | Self::MapanythingMvs).then_some(224)
    }

    /// Its depth test, sampling and denominator, for the reprojection measures.
    pub fn reprojection(self) -> Option<ReprojectionOptions> {
        match self {
            Self::Nso | Self::Frustum | Self::Sfm | Self::SfmScale | Self::SfmCount => None,
            Self::Reprojection => Some(ReprojectionOptions::default()),
            Self::Superglue => Some(ReprojectionOptions::superglue()),
            Self::Mapanything | Self::Mapanything224 => Some(ReprojectionOptions::mapanything_gt()),
            Self::Loftr => Some(ReprojectionOptions::loftr()),
            Self::MapanythingMvs => Some(ReprojectionOptions::mapanything_mvs()),
        }
    }

    /// Whether every job computes it (NSO and the frustum overlap).
    pub fn always_computed(self) -> bool {
        matches!(self, Self::Nso | Self::Frustum)
    }

    /// Whether it comes from a sparse model's tracks ([`SceneTracks`]) rather than depth maps.
    pub fn needs_tracks(self) -> bool {
        matches!(self, Self::Sfm | Self::SfmScale | Self::SfmCount)
    }

    /// Whether it is an overlap in [0, 1] (a share of x that y sees), which models learn and
    /// rank by; D2-Net's scale ratio (≥ 1) and glue-factory's count are not.
    pub fn is_overlap(self) -> bool {
        !matches!(self, Self::SfmScale | Self::SfmCount)
    }

    /// Why it cannot be what a model learns, is scored against or an oracle ranks by
    /// (`train --target`, `eval --target`, `localize --oracle-measure`), when it cannot.
    pub fn not_an_overlap(self) -> Option<String> {
        let (what, filter) = match self {
            Self::SfmScale => {
                ("D2-Net's scale ratio of the shared points (≥ 1, symmetric)", "D2-Net's max_scale_ratio")
            }
            Self::SfmCount => {
                ("glue-factory's count of shared points (symmetric)", "glue-factory's min_covisibility")
            }
            _ => return None,
        };
        Some(format!(
            "{self} is {what}, not an overlap in [0, 1]: it cannot be learnt, scored against or ranked by; use it \
             to filter pairs (e.g. {filter}), and sfm for D2-Net's overlap"
        ))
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
/// computed). Copy-sized, so a job's results stay plain values. Serialized as a list in
/// [`Measure::EXTRA`]'s order up to the last computed value; a shorter list (a log written
/// before the later measures existed) reads with the missing ones not computed.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MeasureValues([Option<f64>; Measure::EXTRA.len()]);

impl Serialize for MeasureValues {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        // Trailing measures not computed are left out: a log of the older measures is
        // written as before them.
        let len = self.0.iter().rposition(Option::is_some).map_or(0, |i| i + 1);
        self.0[..len].serialize(serializer)
    }
}

impl<'de> Deserialize<'de> for MeasureValues {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let values = Vec::<Option<f64>>::deserialize(deserializer)?;
        let mut out = Self::default();
        if values.len() > out.0.len() {
            return Err(serde::de::Error::invalid_length(
                values.len(),
                &"at most one value per measure on request",
            ));
        }
        out.0[..values.len()].copy_from_slice(&values);
        Ok(out)
    }
}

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
        assert_eq!(Measure::extras_named(&["all"]).unwrap(), Measure::EXTRA.to_vec());
        assert_eq!(Measure::EXTRA.to_vec(), Measure::extras(&Measure::ALL), "EXTRA is ALL's order");
        assert_eq!(
            Measure::extras_named(&["mapanything", "nso", "reprojection", "mapanything"]).unwrap(),
            vec![Measure::Reprojection, Measure::Mapanything]
        );
        assert!(Measure::extras_named(&["nso", "frustum"]).unwrap().is_empty());
        let e = Measure::extras_named(&["covis"]).unwrap_err().to_string();
        assert!(e.contains("unknown overlap measure \"covis\"") && e.contains("superglue"), "{e}");
        for m in Measure::ALL {
            assert_eq!(m.to_string().parse::<Measure>().unwrap(), m);
            assert_eq!(m.reprojection().is_none(), m.always_computed() || m.needs_tracks());
            assert_eq!(m.not_an_overlap().is_some(), matches!(m, Measure::SfmScale | Measure::SfmCount));
            assert_eq!(m.not_an_overlap().is_some(), !m.is_overlap());
        }
        assert_eq!("sfm-scale".parse::<Measure>().unwrap(), Measure::SfmScale);
        assert_eq!(Measure::SfmScale.column(), "sfm_scale");
        assert!(Measure::SfmScale.not_an_overlap().unwrap().contains("not an overlap in [0, 1]"));
    }

    #[test]
    fn measure_values_of_an_older_log_read_with_the_later_measures_not_computed() {
        let old: MeasureValues = serde_json::from_str("[0.5,null,0.25,1.0]").unwrap();
        assert_eq!(old.get(Measure::Reprojection), Some(0.5));
        assert_eq!(old.get(Measure::Sfm), Some(1.0));
        assert_eq!(old.get(Measure::SfmScale), None);
        let mut now = old;
        now.set(Measure::SfmScale, 1.5);
        let text = serde_json::to_string(&now).unwrap();
        assert_eq!(text, "[0.5,null,0.25,1.0,1.5]");
        assert_eq!(serde_json::from_str::<MeasureValues>(&text).unwrap(), now);
        let too_long = format!("[{}]", vec!["1"; Measure::EXTRA.len() + 1].join(","));
        assert!(serde_json::from_str::<MeasureValues>(&too_long).is_err());
        // A later measure alone: the list runs up to it.
        let mut later = MeasureValues::default();
        later.set(Measure::SfmCount, 7.0);
        let text = serde_json::to_string(&later).unwrap();
        assert!(text.starts_with("[null,") && text.ends_with(",7.0]"), "{text}");
        assert_eq!(serde_json::from_str::<MeasureValues>(&text).unwrap(), later);
        assert_eq!(serde_json::to_string(&MeasureValues::default()).unwrap(), "[]");
    }
}
