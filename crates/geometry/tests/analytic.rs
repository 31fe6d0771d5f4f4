//! NSO and the relative scale on hand-worked cases: a camera facing a plane, and one at half
//! the distance or with double the focal length, sees a quarter of the surface, twice as large.

use geometry::{
    pair_overlap, surface_scale, Camera, CloudOptions, DepthMap, Intrinsics, KdTree, NormalWeighting,
    NsoParams, PairOverlap, PointSampling, Pose, SurfaceCloud, SurfaceScale,
};
use nalgebra::{Matrix3, Vector3};

const W: u32 = 320;
const H: u32 = 240;

/// A camera at `centre` looking along +z at the plane z = `plane_z`.
fn facing_plane(centre: [f64; 3], focal: f64, plane_z: f64) -> (Camera, DepthMap) {
    let camera = Camera {
        intrinsics: Intrinsics::new(focal, focal, W as f64 / 2.0, H as f64 / 2.0).unwrap(),
        width: W,
        height: H,
        world_from_camera: Pose::new(Matrix3::identity(), Vector3::from(centre)).unwrap(),
    };
    let depth = vec![(plane_z - centre[2]) as f32; (W * H) as usize];
    (camera, DepthMap::new(W, H, depth).unwrap())
}

fn cloud(frame: &(Camera, DepthMap)) -> SurfaceCloud {
    let options =
        CloudOptions { sampling: PointSampling::All, normals: Some(geometry::NormalSupport::Pixels3x3) };
    SurfaceCloud::from_depth(&frame.1, &frame.0, &options).unwrap()
}

/// The radius of these tests: pixels are 1 cm apart on the plane from 2 m at focal 200.
const RADIUS: f32 = 0.015;

fn overlap(a: &(Camera, DepthMap), b: &(Camera, DepthMap), weighting: NormalWeighting) -> PairOverlap {
    let (x, y) = (cloud(a), cloud(b));
    let params = NsoParams { radius: geometry::Radius::Metric(RADIUS), weighting };
    pair_overlap(&x, &KdTree::build(&x.points), &y, &KdTree::build(&y.points), &params).unwrap()
}

/// The relative scale of `a` to `b` and of `b` to `a`.
fn scales(a: &(Camera, DepthMap), b: &(Camera, DepthMap)) -> (Option<SurfaceScale>, Option<SurfaceScale>) {
    let (x, y) = (cloud(a), cloud(b));
    (
        surface_scale(&x, &a.0, &KdTree::build(&y.points), &b.0, geometry::Radius::Metric(RADIUS)),
        surface_scale(&y, &b.0, &KdTree::build(&x.points), &a.0, geometry::Radius::Metric(RADIUS)),
    )
}

#[test]
fn half_distance_sees_a_quarter() {
    // Pixel spacing on the plane: 1 cm from 2 m, 0.5 cm from 1 m; radius 1.5 cm.
    let wide = facing_plane([0.0, 0.0, 0.0], 200.0, 2.0);
    let close = facing_plane([0.0, 0.0, 1.0], 200.0, 2.0);
    for weighting in [NormalWeighting::None, NormalWeighting::Cos01, NormalWeighting::Cos] {
        let pair = overlap(&wide, &close, weighting);
        // The radius widens the shared 1.6 m × 1.2 m patch by 1.5 cm on each side.
        let with_margin = (1.6 + 0.03) * (1.2 + 0.03) / (3.2 * 2.4);
        assert!((pair.forward.nso() - with_margin).abs() < 0.005, "wide→close {}", pair.forward.nso());
        assert!((pair.forward.nso() - 0.25).abs() < 0.02);
        assert!(pair.backward.nso() > 0.999, "close→wide {}", pair.backward.nso());
    }
}

#[test]
fn double_focal_length_sees_a_quarter() {
    let wide = facing_plane([0.0, 0.0, 0.0], 200.0, 2.0);
    let zoom = facing_plane([0.0, 0.0, 0.0], 400.0, 2.0);
    let pair = overlap(&wide, &zoom, NormalWeighting::Cos01);
    assert!((pair.forward.nso() - 0.25).abs() < 0.02, "wide→zoom {}", pair.forward.nso());
    assert!(pair.backward.nso() > 0.999);
}

#[test]
fn identical_frames_give_one_and_disjoint_views_give_zero() {
    let a = facing_plane([0.0, 0.0, 0.0], 200.0, 2.0);
    let same = overlap(&a, &a, NormalWeighting::Cos01);
    assert_eq!((same.forward.nso(), same.backward.nso()), (1.0, 1.0));
    let beside = facing_plane([10.0, 0.0, 0.0], 200.0, 2.0);
    let apart = overlap(&a, &beside, NormalWeighting::None);
    assert_eq!((apart.forward.nso(), apart.backward.nso()), (0.0, 0.0));
}

#[test]
fn opposite_normals_weigh_nothing() {
    // Two cameras seeing the same plane from opposite sides: points coincide, normals flip.
    let front = facing_plane([0.0, 0.0, 0.0], 200.0, 2.0);
    let mut back = facing_plane([0.0, 0.0, 4.0], 200.0, 2.0);
    let flip = Matrix3::from_diagonal(&Vector3::new(-1.0, 1.0, -1.0));
    back.0.world_from_camera = Pose::new(flip, Vector3::new(0.0, 0.0, 4.0)).unwrap();
    back.1 = DepthMap::new(W, H, vec![2.0; (W * H) as usize]).unwrap();
    let unweighted = overlap(&front, &back, NormalWeighting::None).forward.nso();
    assert!(unweighted > 0.99);
    assert!(overlap(&front, &back, NormalWeighting::Cos).forward.nso() < 1e-6);
    // 0.5·(cos + 1) is 0 for opposite normals too.
    assert!(overlap(&front, &back, NormalWeighting::Cos01).forward.nso() < 1e-6);
}

#[test]
fn half_distance_and_double_focal_length_are_twice_as_large() {
    let wide = facing_plane([0.0, 0.0, 0.0], 200.0, 2.0);
    for close in [facing_plane([0.0, 0.0, 1.0], 200.0, 2.0), facing_plane([0.0, 0.0, 0.0], 400.0, 2.0)] {
        let (forward, backward) = scales(&wide, &close);
        let (forward, backward) = (forward.unwrap(), backward.unwrap());
        assert!((forward.scale - 2.0).abs() < 1e-6, "wide→close {forward:?}");
        assert!((backward.scale - 0.5).abs() < 1e-6, "close→wide {backward:?}");
        // Shared: wide's points inside close's image (the central 160 × 120 pixels; the
        // radius's margin around it, which NSO counts, lies outside close's image), and all
        // of close's.
        assert_eq!(forward.shared_points, 160 * 120);
        assert_eq!(backward.shared_points, (W * H) as usize);
    }
}

#[test]
fn scale_is_in_pixels_of_each_image() {
    // The same view at half the resolution (half the focal length) is half as large.
    let full = facing_plane([0.0, 0.0, 0.0], 200.0, 2.0);
    let camera =
        Camera { intrinsics: full.0.intrinsics.scaled(0.5, 0.5), width: W / 2, height: H / 2, ..full.0 };
    let half = (camera, DepthMap::new(W / 2, H / 2, vec![2.0; (W * H / 4) as usize]).unwrap());
    let (forward, backward) = scales(&full, &half);
    assert!((forward.unwrap().scale - 0.5).abs() < 1e-6, "{forward:?}");
    assert!((backward.unwrap().scale - 2.0).abs() < 1e-6, "{backward:?}");
}

#[test]
fn identical_frames_have_scale_one_and_disjoint_views_none() {
    let a = facing_plane([0.0, 0.0, 0.0], 200.0, 2.0);
    let (same, _) = scales(&a, &a);
    assert_eq!(same, Some(SurfaceScale { scale: 1.0, shared_points: (W * H) as usize }));
    let beside = facing_plane([10.0, 0.0, 0.0], 200.0, 2.0);
    assert_eq!(scales(&a, &beside), (None, None));
}

#[test]
fn one_surface_seen_60_degrees_apart_weighs_fully_with_supported_normals() {
    // The plane z = 2 head-on, and from a camera whose axis is 60° off the plane's normal:
    // the same surface, so its normals agree and the weighting keeps the whole overlap.
    let front = facing_plane([0.0, 0.0, 0.0], 200.0, 2.0);
    let angle = 60f64.to_radians();
    let rotation = Matrix3::new(angle.cos(), 0.0, angle.sin(), 0.0, 1.0, 0.0, -angle.sin(), 0.0, angle.cos());
    let centre = Vector3::new(-2.0 * angle.sin(), 0.0, 2.0 - 2.0 * angle.cos());
    let camera = Camera { world_from_camera: Pose::new(rotation, centre).unwrap(), ..front.0 };
    let depth: Vec<f32> = (0..H)
        .flat_map(|v| (0..W).map(move |u| (u, v)))
        .map(|(u, v)| {
            let ray = camera.intrinsics.ray(u as f64 + 0.5, v as f64 + 0.5);
            let dir = rotation * ray;
            let t = (2.0 - centre.z) / dir.z;
            if dir.z > 0.0 && t > 0.0 {
                t as f32
            } else {
                0.0
            }
        })
        .collect();
    let slanted = (camera, DepthMap::new(W, H, depth).unwrap());
    let supported = |frame: &(Camera, DepthMap)| {
        let options =
            CloudOptions { sampling: PointSampling::All, normals: Some(geometry::NormalSupport::default()) };
        SurfaceCloud::from_depth(&frame.1, &frame.0, &options).unwrap()
    };
    let (x, y) = (supported(&front), supported(&slanted));
    let at = |weighting| {
        let params = NsoParams { radius: geometry::Radius::Metric(RADIUS), weighting };
        pair_overlap(&x, &KdTree::build(&x.points), &y, &KdTree::build(&y.points), &params).unwrap()
    };
    let plain = at(NormalWeighting::None);
    assert!(plain.forward.nso() > 0.1 && plain.backward.nso() > 0.1, "{plain:?}");
    for weighting in [NormalWeighting::Cos01, NormalWeighting::Cos] {
        let weighted = at(weighting);
        for (w, p) in [(weighted.forward, plain.forward), (weighted.backward, plain.backward)] {
            assert!(w.nso() > 0.995 * p.nso(), "{weighting:?}: {} of {}", w.nso(), p.nso());
        }
    }
}
