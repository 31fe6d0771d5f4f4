//! Reprojection covisibility against a brute-force loop written here, and on the hand-worked
//! cases of `docs/experiments/overlap-measures-sources.md` (a doorway, an occluding panel,
//! back-to-back cameras, half-invalid depth), where every share is exact to the pixel.

use geometry::{
    reprojection_covisibility, Camera, Covisibility, Denominator, DepthMap, DepthTest, Intrinsics,
    InvalidTarget, Pose, ReprojectionOptions,
};
use nalgebra::{Matrix3, Rotation3, Vector3, Vector4};
use rand::{Rng, SeedableRng};

fn camera(w: u32, h: u32, k: Intrinsics, pose: Pose) -> Camera {
    Camera { intrinsics: k, width: w, height: h, world_from_camera: pose }
}

fn at(centre: [f64; 3]) -> Pose {
    Pose::new(Matrix3::identity(), Vector3::from(centre)).unwrap()
}

/// 640×480, fx = fy = 400, principal point at the centre: the spec's common set-up.
fn spec_camera(pose: Pose) -> Camera {
    camera(640, 480, Intrinsics::new(400.0, 400.0, 320.0, 240.0).unwrap(), pose)
}

/// A depth map of `cam` from `depth(a, b)`, with (a, b) the pixel centre's normalised
/// coordinates ((x − cx)/fx, (y − cy)/fy).
fn render(cam: &Camera, depth: impl Fn(f64, f64) -> f32) -> DepthMap {
    let k = cam.intrinsics;
    let values = (0..cam.height)
        .flat_map(|v| (0..cam.width).map(move |u| (u, v)))
        .map(|(u, v)| depth((u as f64 + 0.5 - k.cx) / k.fx, (v as f64 + 0.5 - k.cy) / k.fy))
        .collect();
    DepthMap::new(cam.width, cam.height, values).unwrap()
}

fn share(
    (src, src_cam): (&DepthMap, &Camera),
    (dst, dst_cam): (&DepthMap, &Camera),
    options: &ReprojectionOptions,
) -> f64 {
    reprojection_covisibility(src, src_cam, dst, dst_cam, options).unwrap().share()
}

fn relative(tolerance: f64) -> ReprojectionOptions {
    ReprojectionOptions { test: DepthTest::Relative { tolerance }, ..ReprojectionOptions::default() }
}

/// The definition, pixel by pixel, with 4×4 matrices: K_j · inv(T_j) · T_i · K_i⁻¹.
fn brute_force(
    src: &DepthMap,
    src_cam: &Camera,
    dst: &DepthMap,
    dst_cam: &Camera,
    o: &ReprojectionOptions,
) -> Covisibility {
    let k = |c: &Camera| {
        let i = c.intrinsics;
        Matrix3::new(i.fx, 0.0, i.cx, 0.0, i.fy, i.cy, 0.0, 0.0, 1.0)
    };
    let m = dst_cam.world_from_camera.to_matrix4().try_inverse().unwrap()
        * src_cam.world_from_camera.to_matrix4();
    let k_src_inv = k(src_cam).try_inverse().unwrap();
    let k_dst = k(dst_cam);
    let s = o.stride as usize;
    let (w, h) = (src.width() as usize, src.height() as usize);
    let (tw, th) = (dst.width() as usize, dst.height() as usize);
    let valid = |d: f32| d.is_finite() && d > 0.0;
    let mut out = Covisibility::default();
    for r in 0..h / s {
        for c in 0..w / s {
            let (u, v) = (c * s, r * s);
            out.sampled += 1;
            let d = src.values()[v * w + u];
            if !valid(d) {
                continue;
            }
            out.valid += 1;
            let p = k_src_inv * Vector3::new(u as f64 + 0.5, v as f64 + 0.5, 1.0) * d as f64;
            let q: Vector4<f64> = m * Vector4::new(p.x, p.y, p.z, 1.0);
            let z = q.z;
            if z <= o.min_depth {
                continue;
            }
            let pix = k_dst * Vector3::new(q.x, q.y, q.z);
            let (x, y) = (pix.x / z, pix.y / z);
            if x < 0.0 || y < 0.0 || x >= tw as f64 || y >= th as f64 {
                continue;
            }
            let mut t = dst.values()[y.floor() as usize * tw + x.floor() as usize] as f64;
            if !valid(t as f32) {
                match o.invalid_target {
                    InvalidTarget::Reject => continue,
                    InvalidTarget::AsZero => t = 0.0,
                }
            }
            let ok = match o.test {
                DepthTest::Relative { tolerance } => (z - t).abs() / t <= tolerance,
                DepthTest::RelativeToProjected { tolerance } => (t / z - 1.0).abs() < tolerance,
                DepthTest::Absolute { a, r } => (z - t).abs() < a + r * z,
            };
            out.covisible += ok as u64;
        }
    }
    out.denominator = match o.denominator {
        Denominator::ValidSource => out.valid,
        Denominator::AllSampled => out.sampled,
        Denominator::ValidTarget => {
            let n = (0..th / s)
                .flat_map(|r| (0..tw / s).map(move |c| (c * s, r * s)))
                .filter(|&(u, v)| valid(dst.values()[v * tw + u]))
                .count();
            n.max(1) as u64
        }
    };
    out
}

#[test]
fn agrees_with_a_brute_force_loop_on_random_views() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(36);
    let mut informative = 0;
    for trial in 0..24 {
        // Two cameras of different sizes and intrinsics looking, roughly, at a tilted plane
        // n·X = 3 near z = 3, with noisy, invalid and non-finite pixels.
        let size = |rng: &mut rand_chacha::ChaCha8Rng| (rng.random_range(17..41), rng.random_range(13..33));
        let ((w1, h1), (w2, h2)) = (size(&mut rng), size(&mut rng));
        let intrinsics = |rng: &mut rand_chacha::ChaCha8Rng, w: u32, h: u32| {
            let f = rng.random_range(0.6..1.4) * w as f64;
            Intrinsics::new(
                f,
                f * rng.random_range(0.9..1.1),
                w as f64 * rng.random_range(0.4..0.6),
                h as f64 * 0.5,
            )
            .unwrap()
        };
        let pose = |rng: &mut rand_chacha::ChaCha8Rng| {
            let r = Rotation3::from_euler_angles(
                rng.random_range(-0.2..0.2),
                rng.random_range(-0.3..0.3),
                rng.random_range(-0.2..0.2),
            );
            Pose::new(
                r.into_inner(),
                Vector3::new(
                    rng.random_range(-0.5..0.5),
                    rng.random_range(-0.3..0.3),
                    rng.random_range(-0.5..0.5),
                ),
            )
            .unwrap()
        };
        let (k1, k2) = (intrinsics(&mut rng, w1, h1), intrinsics(&mut rng, w2, h2));
        let (cam1, cam2) = (camera(w1, h1, k1, pose(&mut rng)), camera(w2, h2, k2, pose(&mut rng)));
        let normal = Vector3::new(rng.random_range(-0.3..0.3), rng.random_range(-0.3..0.3), 1.0).normalize();
        let plane_depth = |cam: &Camera, rng: &mut rand_chacha::ChaCha8Rng| {
            let pose = cam.world_from_camera;
            let mut map = render(cam, |a, b| {
                let ray = pose.rotation * Vector3::new(a, b, 1.0);
                ((3.0 - normal.dot(&pose.translation)) / normal.dot(&ray)) as f32
            })
            .into_values();
            for d in &mut map {
                match rng.random_range(0..20) {
                    0 => *d = 0.0,
                    1 => *d = f32::NAN,
                    2..=5 => *d *= rng.random_range(0.8..1.2f32),
                    _ => {}
                }
            }
            DepthMap::new(cam.width, cam.height, map).unwrap()
        };
        let (d1, d2) = (plane_depth(&cam1, &mut rng), plane_depth(&cam2, &mut rng));
        for test in [
            DepthTest::Relative { tolerance: 0.1 },
            DepthTest::RelativeToProjected { tolerance: 0.05 },
            DepthTest::mapanything(0.1, 0.005, 0.1),
        ] {
            for stride in [1, 3] {
                for denominator in
                    [Denominator::ValidSource, Denominator::AllSampled, Denominator::ValidTarget]
                {
                    for invalid_target in [InvalidTarget::Reject, InvalidTarget::AsZero] {
                        let options = ReprojectionOptions {
                            test,
                            stride,
                            denominator,
                            min_depth: 0.04,
                            invalid_target,
                        };
                        for (a, b) in [((&d1, &cam1), (&d2, &cam2)), ((&d2, &cam2), (&d1, &cam1))] {
                            let got = reprojection_covisibility(a.0, a.1, b.0, b.1, &options).unwrap();
                            let want = brute_force(a.0, a.1, b.0, b.1, &options);
                            assert_eq!(got, want, "trial {trial} {options:?}");
                            let want_share = (want.covisible as f64 / want.denominator as f64).min(1.0);
                            assert!((got.share() - want_share).abs() < 1e-12);
                            if got.covisible > 0 && got.covisible < got.valid {
                                informative += 1;
                            }
                        }
                    }
                }
            }
        }
    }
    assert!(informative > 300, "too few partial overlaps to test anything: {informative}");
}

#[test]
fn a_wall_seen_head_on_with_a_known_shift() {
    // 64×48, f = 32, wall at z = 2: a 1 m sideways shift moves every point 16 pixels, so
    // the 16 rightmost columns of the source land outside the target: 48/64.
    let k = Intrinsics::new(32.0, 32.0, 32.0, 24.0).unwrap();
    let (src_cam, dst_cam) = (camera(64, 48, k, at([1.0, 0.0, 0.0])), camera(64, 48, k, at([0.0, 0.0, 0.0])));
    let (src, dst) = (render(&src_cam, |_, _| 2.0), render(&dst_cam, |_, _| 2.0));
    let got = reprojection_covisibility(&src, &src_cam, &dst, &dst_cam, &relative(0.0)).unwrap();
    assert_eq!(
        (got.covisible, got.valid, got.sampled, got.denominator),
        (48 * 48, 64 * 48, 64 * 48, 64 * 48)
    );
    assert_eq!(got.share(), 0.75);
    // The other way the 16 leftmost columns fall off: the same share.
    assert_eq!(share((&dst, &dst_cam), (&src, &src_cam), &relative(0.0)), 0.75);
    // Stride 4: columns 0, 4, …, 60; those ≤ 47 stay, 12 of 16.
    let strided = ReprojectionOptions { stride: 4, ..relative(0.0) };
    let got = reprojection_covisibility(&src, &src_cam, &dst, &dst_cam, &strided).unwrap();
    assert_eq!((got.covisible, got.sampled), (12 * 12, 16 * 12));
}

/// Case A of the spec: a near wall at z = 1 with a doorway |X| ≤ 0.4, a far wall at z = 4;
/// j at the origin, i at z = 1.5, through the doorway.
fn doorway() -> ((DepthMap, Camera), (DepthMap, Camera)) {
    let (i_cam, j_cam) = (spec_camera(at([0.0, 0.0, 1.5])), spec_camera(at([0.0, 0.0, 0.0])));
    let i = render(&i_cam, |_, _| 2.5);
    let j = render(&j_cam, |a, _| if a.abs() <= 0.4 { 4.0 } else { 1.0 });
    ((i, i_cam), (j, j_cam))
}

#[test]
fn a_doorway_is_not_symmetric_and_points_behind_the_camera_do_not_count() {
    let ((i, i_cam), (j, j_cam)) = doorway();
    // i→j: i's columns |a| ≤ 0.64 see the far wall through the door (u = 64..575, 512 of
    // 640); the rest land on the near wall, 3 m off.
    // j→i: j's near-wall half is 0.5 m behind i; its far-wall half (320 columns) lands in
    // i's rows v = 90..389 (300 of 480): 320·300 / 640·480.
    for options in [relative(0.10), relative(0.15), ReprojectionOptions::mapanything_gt()] {
        assert_eq!(share((&i, &i_cam), (&j, &j_cam), &options), 0.8, "{options:?}");
        assert_eq!(share((&j, &j_cam), (&i, &i_cam), &options), 0.3125, "{options:?}");
    }
    // Even an absolute test that accepts any depth does not count j's near wall: behind i.
    let anything = ReprojectionOptions { test: DepthTest::Absolute { a: 100.0, r: 0.0 }, ..relative(0.0) };
    assert_eq!(share((&j, &j_cam), (&i, &i_cam), &anything), 0.3125);
    // SuperGlue's grid: columns 0, 10, …, 630, of which 70..570 are inside the door (51 of 64).
    let sg = reprojection_covisibility(&i, &i_cam, &j, &j_cam, &ReprojectionOptions::superglue()).unwrap();
    assert_eq!((sg.covisible, sg.sampled), (51 * 48, 64 * 48));
    assert_eq!(sg.share(), 51.0 / 64.0);
}

#[test]
fn back_to_back_cameras_see_nothing_of_each_other() {
    // Case C: the same centre, i turned 180° about y; each wall is 2 m in front of its camera
    // and 2 m behind the other. Dropping the sign of z would put every point in the image.
    let j_cam = spec_camera(at([0.0, 0.0, 0.0]));
    let turned = Rotation3::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI).into_inner();
    let i_cam = spec_camera(Pose::new(turned, Vector3::zeros()).unwrap());
    let (i, j) = (render(&i_cam, |_, _| 2.0), render(&j_cam, |_, _| 2.0));
    let anything = ReprojectionOptions { test: DepthTest::Absolute { a: 100.0, r: 0.0 }, ..relative(0.0) };
    for options in [relative(0.10), ReprojectionOptions::mapanything_gt(), anything] {
        assert_eq!(share((&i, &i_cam), (&j, &j_cam), &options), 0.0);
        assert_eq!(share((&j, &j_cam), (&i, &i_cam), &options), 0.0);
    }
}

#[test]
fn an_occluding_panel_separates_the_named_tolerances() {
    // Case B: a wall at z = 2.25, a panel at z = 2 over X ≥ 0.3; j at the origin, i at z = 1.5.
    let (i_cam, j_cam) = (spec_camera(at([0.0, 0.0, 1.5])), spec_camera(at([0.0, 0.0, 0.0])));
    let i = render(&i_cam, |a, _| if 0.5 * a >= 0.3 { 0.5 } else { 0.75 });
    let j = render(&j_cam, |a, _| if 2.0 * a >= 0.3 { 2.0 } else { 2.25 });
    // i's wall columns u = 500..559 are hidden from j by the panel and land on it: z = 2.25
    // against D = 2, relative error 0.125 by D, 0.111 by z, absolute 0.25. 60 of 640 columns.
    let strict = 1.0 - 60.0 / 640.0;
    let mvs = ReprojectionOptions {
        test: DepthTest::mapanything(0.5, 0.005, 0.5),
        ..ReprojectionOptions::mapanything_gt()
    };
    let projected =
        ReprojectionOptions { test: DepthTest::RelativeToProjected { tolerance: 0.03 }, ..relative(0.0) };
    let cases = [
        (relative(0.10), strict),
        (relative(0.15), 1.0),
        (ReprojectionOptions::mapanything_gt(), strict),
        (mvs, 1.0),
        (projected, strict),
    ];
    let backward = share((&j, &j_cam), (&i, &i_cam), &relative(0.10));
    for (options, want) in cases {
        assert_eq!(share((&i, &i_cam), (&j, &j_cam), &options), want, "{options:?}");
        // What j shares with i is consistent to the last digit: every tolerance agrees.
        assert_eq!(share((&j, &j_cam), (&i, &i_cam), &options), backward, "{options:?}");
    }
    // j's wall columns 213..379 in rows 160..319, its panel columns 380..399 in rows 180..299
    // (the spec's continuum value is 0.0946).
    assert_eq!(backward, (167.0 * 160.0 + 20.0 * 120.0) / (640.0 * 480.0));
}

#[test]
fn half_invalid_depth_tells_the_denominators_apart() {
    // Case D: one pose, a wall at z = 2, i's left half without depth.
    let cam = spec_camera(at([0.0, 0.0, 0.0]));
    let i = render(&cam, |a, _| if a < 0.0 { 0.0 } else { 2.0 });
    let j = render(&cam, |_, _| 2.0);
    let all = ReprojectionOptions { denominator: Denominator::AllSampled, ..relative(0.10) };
    assert_eq!(share((&i, &cam), (&j, &cam), &relative(0.10)), 1.0);
    assert_eq!(share((&i, &cam), (&j, &cam), &all), 0.5);
    assert_eq!(share((&j, &cam), (&i, &cam), &relative(0.10)), 0.5);
    assert_eq!(share((&j, &cam), (&i, &cam), &all), 0.5);
    // MapAnything's valid_target_depth: i's 153,600 valid pixels; j→i finds all of them.
    let target = ReprojectionOptions { denominator: Denominator::ValidTarget, ..relative(0.10) };
    let got = reprojection_covisibility(&j, &cam, &i, &cam, &target).unwrap();
    assert_eq!((got.covisible, got.denominator, got.share()), (153_600, 153_600, 1.0));

    // MapAnything's quirk: a wall at 0.15 m, inside its tolerance 0.169 + 0.005·z of 0 — an
    // invalid target depth (0) passes unless the target is checked.
    let i = render(&cam, |a, _| if a < 0.0 { 0.0 } else { 0.15 });
    let j = render(&cam, |_, _| 0.15);
    let parity = ReprojectionOptions::mapanything_gt();
    let checked = ReprojectionOptions { invalid_target: InvalidTarget::Reject, ..parity };
    let valid_source = ReprojectionOptions { denominator: Denominator::ValidSource, ..parity };
    assert_eq!(share((&j, &cam), (&i, &cam), &parity), 1.0);
    assert_eq!(share((&j, &cam), (&i, &cam), &checked), 0.5);
    assert_eq!(share((&i, &cam), (&j, &cam), &parity), 0.5);
    assert_eq!(share((&i, &cam), (&j, &cam), &valid_source), 1.0);
}

#[test]
fn identical_views_are_fully_covisible_on_their_valid_pixels() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let k = Intrinsics::new(50.0, 55.0, 31.0, 22.0).unwrap();
    let pose =
        Pose::new(Rotation3::from_euler_angles(0.3, -0.5, 1.0).into_inner(), Vector3::new(1.0, 2.0, -3.0))
            .unwrap();
    let cam = camera(60, 45, k, pose);
    let values: Vec<f32> = (0..60 * 45)
        .map(|_| if rng.random_range(0..5) == 0 { 0.0 } else { rng.random_range(0.1..20.0f32) })
        .collect();
    let depth = DepthMap::new(60, 45, values).unwrap();
    for test in [
        DepthTest::Relative { tolerance: 1e-9 },
        DepthTest::RelativeToProjected { tolerance: 1e-9 },
        DepthTest::Absolute { a: 1e-9, r: 0.0 },
    ] {
        let options = ReprojectionOptions { test, min_depth: 0.0, ..ReprojectionOptions::default() };
        let got = reprojection_covisibility(&depth, &cam, &depth, &cam, &options).unwrap();
        assert_eq!(got.covisible, got.valid, "{test:?}");
        assert_eq!(got.valid as usize, depth.valid_count());
        assert_eq!(got.share(), 1.0);
    }
}

#[test]
fn bad_options_and_sizes_are_refused() {
    let cam = spec_camera(at([0.0, 0.0, 0.0]));
    let d = render(&cam, |_, _| 1.0);
    let small = DepthMap::new(2, 2, vec![1.0; 4]).unwrap();
    let run = |o: ReprojectionOptions| reprojection_covisibility(&d, &cam, &d, &cam, &o);
    assert!(run(ReprojectionOptions { stride: 0, ..relative(0.1) }).is_err());
    assert!(run(relative(-0.1)).is_err());
    assert!(run(relative(f64::NAN)).is_err());
    assert!(run(ReprojectionOptions { min_depth: f64::INFINITY, ..relative(0.1) }).is_err());
    assert!(
        run(ReprojectionOptions { test: DepthTest::Absolute { a: 0.1, r: -1.0 }, ..relative(0.1) }).is_err()
    );
    assert!(reprojection_covisibility(&small, &cam, &d, &cam, &relative(0.1)).is_err());
    // A stride larger than the image samples nothing: share 0, not a division by zero.
    let none = run(ReprojectionOptions { stride: 1000, ..relative(0.1) }).unwrap();
    assert_eq!((none.sampled, none.share()), (0, 0.0));
}

#[test]
fn mapanythings_resize_by_hand() {
    // 640×480 → 224×168: output column c reads input ⌊c·640/224⌋ = ⌊c·2.857…⌋, row r ⌊r·2.857…⌋.
    let values: Vec<f32> =
        (0..480u32).flat_map(|v| (0..640u32).map(move |u| (v * 1000 + u) as f32)).collect();
    let depth = DepthMap::new(640, 480, values).unwrap();
    let k = Intrinsics::new(500.0, 510.0, 320.5, 240.5).unwrap();
    let cam = camera(640, 480, k, Pose::identity());
    let (small, small_cam) = geometry::resize_like_mapanything(&depth, &cam, 224).unwrap();
    assert_eq!((small.width(), small.height(), small_cam.width, small_cam.height), (224, 168, 224, 168));
    let at = |c: u32, r: u32| small.values()[(r * 224 + c) as usize];
    assert_eq!(at(0, 0), 0.0);
    assert_eq!(at(7, 0), 20.0, "7·640/224 = 20 exactly: float32 keeps it");
    assert_eq!(at(1, 1), 2002.0);
    assert_eq!(at(223, 167), (477 * 1000 + 637) as f32, "⌊223·2.857⌋ = 637, ⌊167·2.857⌋ = 477");
    // Scaled by 0.35 with centres at integers: (320.5 − 0.5)·0.35 + 0.5 = 112.5.
    let ks = small_cam.intrinsics;
    for (got, want) in [(ks.fx, 175.0), (ks.fy, 178.5), (ks.cx, 112.5), (ks.cy, 84.5)] {
        assert!((got - want).abs() < 1e-9, "{ks:?}");
    }
    assert_eq!(small_cam.world_from_camera, cam.world_from_camera);
    // Portrait, and upsampling (smaller than the long side) by the same rule.
    let tall = DepthMap::new(3, 5, (0..15).map(|i| i as f32).collect()).unwrap();
    let tall_cam = camera(3, 5, Intrinsics::new(4.0, 4.0, 1.5, 2.5).unwrap(), Pose::identity());
    let (up, up_cam) = geometry::resize_like_mapanything(&tall, &tall_cam, 10).unwrap();
    assert_eq!((up.width(), up.height()), (6, 10));
    assert!((up_cam.intrinsics.cx - 2.5).abs() < 1e-12, "(1.5 − 0.5)·2 + 0.5");
    assert_eq!(&up.values()[..6], &[0.0, 0.0, 1.0, 1.0, 2.0, 2.0]);
    assert!(geometry::resize_like_mapanything(&tall, &tall_cam, 0).is_err());
}
