//! NSO on hand-worked cases: a camera facing a plane, and one at half the distance or with
//! double the focal length, sees a quarter of the surface.

use geometry::{
    pair_overlap, Camera, CloudOptions, DepthMap, Intrinsics, KdTree, NormalWeighting, NsoParams,
    PairOverlap, PointSampling, Pose, SurfaceCloud,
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

fn overlap(a: &(Camera, DepthMap), b: &(Camera, DepthMap), weighting: NormalWeighting) -> PairOverlap {
    let options = CloudOptions { sampling: PointSampling::All, normals: true };
    let x = SurfaceCloud::from_depth(&a.1, &a.0, &options).unwrap();
    let y = SurfaceCloud::from_depth(&b.1, &b.0, &options).unwrap();
    let params = NsoParams { radius: 0.015, weighting };
    pair_overlap(&x, &KdTree::build(&x.points), &y, &KdTree::build(&y.points), &params).unwrap()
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
