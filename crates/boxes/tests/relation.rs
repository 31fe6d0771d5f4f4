//! Relations and relative scale, with hand-worked cases.

use boxes::relation::{relative_scale, Relation, RelationThresholds, ScalePolicy};
use boxes::BoxesError;

#[test]
fn relations_follow_the_quadrants() {
    let t = RelationThresholds::default();
    assert_eq!(t.classify(0.2, 0.9), Relation::ZoomIn);
    assert_eq!(t.classify(0.9, 0.2), Relation::ZoomOut);
    assert_eq!(t.classify(0.8, 0.7), Relation::CloneLike);
    assert_eq!(t.classify(0.3, 0.2), Relation::CropOut);
    assert_eq!(t.classify(0.01, 0.3), Relation::CropOut);
    assert_eq!(t.classify(0.01, 0.04), Relation::Unrelated);
    assert_eq!(t.classify(0.0, 0.0), Relation::Unrelated);
    // Boundaries: `high` itself is high, `floor` itself is not unrelated.
    assert_eq!(t.classify(0.5, 0.5), Relation::CloneLike);
    assert_eq!(t.classify(0.05, 0.0), Relation::CropOut);
    let strict = RelationThresholds { high: 0.9, floor: 0.2 };
    assert_eq!(strict.classify(0.8, 0.7), Relation::CropOut);
    assert_eq!(strict.classify(0.1, 0.15), Relation::Unrelated);
    assert_eq!(Relation::ZoomIn.to_string(), "zoom-in");
}

#[test]
fn thresholds_are_validated() {
    assert!(RelationThresholds::default().validate().is_ok());
    assert!(RelationThresholds { high: 0.2, floor: 0.3 }.validate().is_err());
    assert!(RelationThresholds { high: 1.5, floor: 0.1 }.validate().is_err());
}

#[test]
fn a_2x_centred_zoom_gives_scale_2_and_downsamples_the_other_image() {
    // y is a 2× zoom into the centre of x, both 640×480: y sees the centre quarter of x.
    let n = 640 * 480;
    let s = relative_scale(0.25, 1.0, n, n, ScalePolicy::DownsampleOnly).unwrap();
    assert!((s.raw - 2.0).abs() < 1e-12);
    assert_eq!(s.factor_x, 1.0);
    assert!((s.factor_y - 0.5).abs() < 1e-12);
    let s = relative_scale(0.25, 1.0, n, n, ScalePolicy::ScaleFirst).unwrap();
    assert_eq!((s.factor_x, s.factor_y), (2.0, 1.0));
    // The other direction: x is the zoom of y; x must shrink by 2.
    let s = relative_scale(1.0, 0.25, n, n, ScalePolicy::DownsampleOnly).unwrap();
    assert!((s.raw - 0.5).abs() < 1e-12 && s.factor_y == 1.0);
}

#[test]
fn pixel_counts_enter_the_scale() {
    // The same view at 640×480 (x) and 320×240 (y): x must be halved to match y.
    let s = relative_scale(1.0, 1.0, 640 * 480, 320 * 240, ScalePolicy::DownsampleOnly).unwrap();
    assert!((s.raw - 0.5).abs() < 1e-12);
    assert!((s.factor_x - 0.5).abs() < 1e-12 && s.factor_y == 1.0);
    // A 3× zoom with y at half resolution: A_y/A_x = (N/4)·1 / (N/9) = 9/4.
    let n = 640 * 480;
    let s = relative_scale(1.0 / 9.0, 1.0, n, n / 4, ScalePolicy::DownsampleOnly).unwrap();
    assert!((s.raw - 1.5).abs() < 1e-12);
    assert!((s.factor_y - 1.0 / 1.5).abs() < 1e-12);
}

#[test]
fn scale_is_undefined_without_overlap() {
    assert!(matches!(
        relative_scale(0.0, 0.5, 10, 10, ScalePolicy::default()),
        Err(BoxesError::ScaleUndefined(_))
    ));
    assert!(relative_scale(0.5, f64::NAN, 10, 10, ScalePolicy::default()).is_err());
    assert!(relative_scale(0.5, 0.5, 0, 10, ScalePolicy::default()).is_err());
}
