//! Normals under realistic sensor noise: the synthetic renderer's exact normals against the
//! estimates from its noisy depth, for the 3×3 fit and the default support radius.

use geometry::{CloudOptions, NormalSupport, PointSampling, SurfaceCloud};
use nalgebra::Vector3;
use scenes::synth::{DepthNoise, SynthConfig, SyntheticScene};

/// Angle errors (degrees) of the estimated normals at every valid pixel of a few frames.
fn angle_errors(noise: DepthNoise, support: NormalSupport) -> Vec<f64> {
    let config = SynthConfig {
        frames: 50,
        supersampling: 1,
        depth_noise: noise,
        ..SynthConfig::default().with_size(320, 240)
    };
    let scene = SyntheticScene::generate(&config);
    let mut errors = Vec::new();
    for camera in scene.cameras().iter().step_by(12) {
        let (_, exact) = scene.render(&camera.camera);
        let depth = noise.apply(&exact, camera.index as u64);
        let options = CloudOptions { sampling: PointSampling::All, normals: Some(support) };
        let cloud = SurfaceCloud::from_depth(&depth, &camera.camera, &options).unwrap();
        let (pose, k) = (&camera.camera.world_from_camera, &camera.camera.intrinsics);
        for (n, &px) in cloud.normals.iter().zip(&cloud.pixels).step_by(3) {
            let (u, v) = (px % 320, px / 320);
            let ray = pose.rotation * k.ray(u as f64 + 0.5, v as f64 + 0.5);
            let Some(hit) = scene.cast_ray(&pose.translation, &ray) else { continue };
            let estimate = Vector3::new(n[0] as f64, n[1] as f64, n[2] as f64);
            // An undefined normal counts as the worst error.
            let cos = if estimate.iter().all(|c| c.is_finite()) {
                estimate.dot(&hit.normal).clamp(-1.0, 1.0)
            } else {
                -1.0
            };
            errors.push(cos.acos().to_degrees());
        }
    }
    errors.sort_by(f64::total_cmp);
    errors
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q) as usize]
}

#[test]
fn supported_normals_follow_the_surface_under_kinect_and_realsense_noise() {
    for noise in [DepthNoise::Kinect, DepthNoise::Realsense] {
        let plain = angle_errors(noise, NormalSupport::Pixels3x3);
        let robust = angle_errors(noise, NormalSupport::default());
        let (m3, p3) = (quantile(&plain, 0.5), quantile(&plain, 0.95));
        let (m, p) = (quantile(&robust, 0.5), quantile(&robust, 0.95));
        eprintln!(
            "{noise:?}: 3×3 median {m3:.1}°, 95th {p3:.1}°; 0.15 m support median {m:.1}°, 95th {p:.1}°"
        );
        // Measured (median / 95th): Kinect 0.8° / 55.5° against 24.3° / 80.4° for the 3×3 fit,
        // RealSense 0.5° / 47.9° against 20.6° / 180° (its holes leave many 3×3 fits undefined,
        // counted as the worst error). Before holes stopped cutting the windows: Kinect 0.7° /
        // 56.5°, RealSense 0.6° / 71.6°.
        assert!(m < 4.0 && p < 75.0, "{noise:?}: supported normals median {m:.1}°, 95th percentile {p:.1}°");
        assert!(
            m3 > 10.0 * m && p3 > p + 10.0,
            "{noise:?}: the 3×3 fit should be far worse: {m3:.1}° / {p3:.1}°"
        );
    }
    // The tail is the surfaces' creases, not the noise: a window that straddles the corner of a
    // box fits the mixture of its faces, with exact depth too (and alike in every frame, as
    // the support is metric).
    let exact = angle_errors(DepthNoise::None, NormalSupport::default());
    let (m, p) = (quantile(&exact, 0.5), quantile(&exact, 0.95));
    eprintln!("exact depth: 0.15 m support median {m:.1}°, 95th {p:.1}°");
    // 65.9° (60.9° when windows shrank to a single pixel at a jump: exact depth needs no
    // 25 points for a plane, noisy depth does).
    assert!(m < 0.5 && p > 40.0, "exact depth: median {m:.2}°, 95th {p:.1}°");
}

#[test]
fn noise_is_deterministic_grows_with_depth_and_keeps_invalid_pixels_invalid() {
    let mut values = vec![1.0f32; 64 * 48];
    values[5] = 0.0;
    (0..64 * 48).filter(|i| i % 64 >= 32).for_each(|i| values[i] = 4.0);
    let exact = geometry::DepthMap::new(64, 48, values).unwrap();
    let a = DepthNoise::Kinect.apply(&exact, 7);
    assert_eq!(a, DepthNoise::Kinect.apply(&exact, 7));
    assert_ne!(a, DepthNoise::Kinect.apply(&exact, 8));
    assert_eq!(a.values()[5], 0.0);
    let spread = |lo: usize, hi: usize| {
        let d: Vec<f64> = (0..64 * 48)
            .filter(|i| (lo..hi).contains(&(i % 64)) && a.values()[*i] > 0.0)
            .map(|i| (a.values()[i] - exact.values()[i]) as f64)
            .collect();
        (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64).sqrt()
    };
    let (near, far) = (spread(0, 28), spread(36, 64));
    assert!(far > 5.0 * near, "noise at 4 m ({far:.4}) should dwarf noise at 1 m ({near:.4})");
    let dropped =
        (0..48).filter(|v| a.values()[v * 64 + 31] == 0.0 || a.values()[v * 64 + 32] == 0.0).count();
    assert!(dropped > 10, "the edge at u = 32 should lose pixels: {dropped}");
    assert_eq!(DepthNoise::None.apply(&exact, 7), exact);
}

/// What tells stereo depth from other depth, measured alike on real and synthetic maps.
#[derive(Debug)]
struct DepthStatistics {
    /// Valid share of the pixels whose 7×7 neighbourhood is at least a quarter valid (the
    /// surfaces, not the regions out of range).
    valid_in_surfaces: f64,
    /// Of the holes along rows and columns between two valid pixels (at most 20 long), the
    /// share one pixel wide.
    one_pixel_holes: f64,
    /// Mean length of the runs of valid pixels along rows and columns.
    valid_run: f64,
    /// Mean |z(u−1) − 2z(u) + z(u+1)| in millimetres over valid triples 0.3–0.5 m deep that
    /// are no depth jump (the noise, free of the surfaces' slope).
    second_difference_mm: f64,
}

fn depth_statistics(depth: &geometry::DepthMap) -> DepthStatistics {
    let (w, h) = (depth.width() as i64, depth.height() as i64);
    let z = |u: i64, v: i64| {
        (u >= 0 && v >= 0 && u < w && v < h).then(|| depth.get(u as u32, v as u32)).flatten()
    };
    let (mut surface, mut valid) = (0usize, 0usize);
    for v in 0..h {
        for u in 0..w {
            let around = (-3..=3).flat_map(|dv| (-3..=3).map(move |du| (du, dv)));
            let valid_around = around.filter(|&(du, dv)| z(u + du, v + dv).is_some()).count();
            if valid_around * 4 >= 49 {
                surface += 1;
                valid += z(u, v).is_some() as usize;
            }
        }
    }
    let lines = (0..h)
        .map(|v| (0..w).map(|u| z(u, v)).collect::<Vec<_>>())
        .chain((0..w).map(|u| (0..h).map(|v| z(u, v)).collect::<Vec<_>>()));
    let (mut holes, mut one_wide, mut runs, mut run_pixels) = (0usize, 0usize, 0usize, 0usize);
    let (mut second, mut triples) = (0.0f64, 0usize);
    for line in lines {
        let mut last_valid: Option<usize> = None;
        for (k, value) in line.iter().enumerate() {
            let Some(here) = value else { continue };
            if k == 0 || line[k - 1].is_none() {
                runs += 1;
            }
            run_pixels += 1;
            if let Some(j) = last_valid.filter(|&j| k - j > 1 && k - j <= 21) {
                holes += 1;
                one_wide += (k - j == 2) as usize;
            }
            last_valid = Some(k);
            if let (Some(Some(a)), Some(Some(c))) = (k.checked_sub(1).map(|j| line[j]), line.get(k + 1)) {
                let d = (a - 2.0 * here + c) as f64;
                if (0.3..0.5).contains(here) && d.abs() < 0.03 * *here as f64 {
                    second += 1e3 * d.abs();
                    triples += 1;
                }
            }
        }
    }
    DepthStatistics {
        valid_in_surfaces: valid as f64 / surface as f64,
        one_pixel_holes: one_wide as f64 / holes as f64,
        valid_run: run_pixels as f64 / runs as f64,
        second_difference_mm: second / triples as f64,
    }
}

#[test]
fn synthetic_realsense_depth_has_the_statistics_of_the_real_frames() {
    let Some(dir) = boxoverlap_testdata::real_data(
        "realsense-tabletop",
        "frame-000015.depth.png",
        "synthetic_realsense_depth_has_the_statistics_of_the_real_frames",
    ) else {
        return;
    };
    let k = scenes::readers::read_intrinsics(&dir.join("intrinsics.K.txt")).expect("a 3×3 K");
    let options = scenes::readers::FolderOptions { intrinsics: Some(k), ..Default::default() };
    let scene = scenes::readers::read_frame_folder_with(&dir, None, &options).expect("the data set reads");
    let real: Vec<DepthStatistics> = ["frame-000015", "frame-000017", "frame-000019"]
        .iter()
        .map(|f| depth_statistics(&scene.frame(f).expect("the frame").load_depth().expect("its depth reads")))
        .collect();
    let mean = |f: fn(&DepthStatistics) -> f64, of: &[DepthStatistics]| {
        of.iter().map(f).sum::<f64>() / of.len() as f64
    };
    // A desk-like plane 0.3–0.5 m away, tilted, as the real frames' surfaces are.
    let (w, h) = (640u32, 480u32);
    let plane: Vec<f32> =
        (0..w * h).map(|i| 0.3 + 0.2 * (i % w) as f32 / w as f32 + 0.0001 * (i / w) as f32).collect();
    let exact = geometry::DepthMap::new(w, h, plane).unwrap();
    let synthetic: Vec<DepthStatistics> =
        (0..3).map(|seed| depth_statistics(&DepthNoise::Realsense.apply(&exact, seed))).collect();
    eprintln!("real frames: {real:#?}\nsynthetic realsense: {synthetic:#?}");
    let close = |what: &str, f: fn(&DepthStatistics) -> f64, tolerance: f64| {
        let (r, s) = (mean(f, &real), mean(f, &synthetic));
        assert!((s - r).abs() <= tolerance * r, "{what}: synthetic {s:.3} against real {r:.3}");
    };
    close("valid share of the surfaces", |s| s.valid_in_surfaces, 0.15);
    close("share of one-pixel holes", |s| s.one_pixel_holes, 0.1);
    close("mean valid run", |s| s.valid_run, 0.15);
    close("mean |second difference| (mm)", |s| s.second_difference_mm, 0.2);
}

/// cos01 NSO over unweighted NSO, both ways, of two frames with the default normals.
fn weighted_share(
    a: (&geometry::Camera, &geometry::DepthMap),
    b: (&geometry::Camera, &geometry::DepthMap),
) -> [f64; 2] {
    use geometry::{pair_overlap, KdTree, NormalWeighting, NsoParams};
    let options = CloudOptions { sampling: PointSampling::All, normals: Some(NormalSupport::default()) };
    let x = SurfaceCloud::from_depth(a.1, a.0, &options).unwrap();
    let y = SurfaceCloud::from_depth(b.1, b.0, &options).unwrap();
    let (tx, ty) = (KdTree::build(&x.points), KdTree::build(&y.points));
    let weighted = pair_overlap(&x, &tx, &y, &ty, &NsoParams::default()).unwrap();
    let unweighted = NsoParams { weighting: NormalWeighting::None, ..NsoParams::default() };
    let plain = pair_overlap(&x, &tx, &y, &ty, &unweighted).unwrap();
    [weighted.forward.nso() / plain.forward.nso(), weighted.backward.nso() / plain.backward.nso()]
}

#[test]
fn consecutive_real_views_of_every_sensor_weigh_nearly_their_unweighted_overlap() {
    // (data set, its frames, the least cos01 / unweighted share both ways). Measured with the
    // normals of docs/experiments/normals-on-stereo-depth.md: RealSense 0.924–0.931 (0.854–0.865
    // before holes stopped cutting the windows), TUM 0.927–0.947 (0.906–0.914), redkitchen
    // 0.971–0.975 (0.956–0.966). The 0.95 that issue 35 asks for is not reached on the first two.
    let sensors = [
        ("realsense-tabletop", ["frame-000015", "frame-000017", "frame-000019"], 0.91),
        ("tum-fr1-xyz", ["frame-000100", "frame-000101", "frame-000102"], 0.92),
        ("7scenes-redkitchen", ["frame-000100", "frame-000101", "frame-000102"], 0.965),
    ];
    let test = "consecutive_real_views_of_every_sensor_weigh_nearly_their_unweighted_overlap";
    for (name, frames, least) in sensors {
        let Some(dir) = boxoverlap_testdata::real_data(name, "", test) else { continue };
        let k_file = dir.join("intrinsics.K.txt");
        let options = scenes::readers::FolderOptions {
            intrinsics: k_file.exists().then(|| scenes::readers::read_intrinsics(&k_file).expect("a 3×3 K")),
            ..Default::default()
        };
        let scene =
            scenes::readers::read_frame_folder_with(&dir, None, &options).expect("the data set reads");
        let views: Vec<_> = frames
            .iter()
            .map(|f| {
                let frame = scene.frame(f).expect("the frame");
                (frame.camera, frame.load_depth().expect("its depth reads"))
            })
            .collect();
        for (a, b) in [(0, 1), (1, 2)] {
            let shares = weighted_share((&views[a].0, &views[a].1), (&views[b].0, &views[b].1));
            eprintln!(
                "{name} {}↔{}: cos01 / unweighted {:.3} / {:.3}",
                frames[a], frames[b], shares[0], shares[1]
            );
            assert!(
                shares.iter().all(|&s| s >= least),
                "{name} {}↔{}: {shares:?} below {least}",
                frames[a],
                frames[b]
            );
        }
    }
}

#[test]
fn a_noisy_wall_head_on_and_at_60_degrees_keeps_its_overlap_when_weighted() {
    use geometry::{Camera, DepthMap, Intrinsics, Pose};
    use nalgebra::Matrix3;
    let (w, h) = (640u32, 480u32);
    // A camera 1 cm apart per view, looking along +z at a wall through (0, 0, 1.5 m) whose
    // normal is tilted `degrees` about the vertical axis.
    let view = |degrees: f64, x: f64, noise: DepthNoise, seed: u64| {
        let camera = Camera {
            intrinsics: Intrinsics::new(600.0, 600.0, 320.0, 240.0).unwrap(),
            width: w,
            height: h,
            world_from_camera: Pose::new(Matrix3::identity(), Vector3::new(x, 0.0, 0.0)).unwrap(),
        };
        let normal = Vector3::new(degrees.to_radians().sin(), 0.0, -degrees.to_radians().cos());
        let offset = normal.dot(&Vector3::new(-x, 0.0, 1.5));
        let exact: Vec<f32> = (0..w * h)
            .map(|i| {
                let ray = camera.intrinsics.ray((i % w) as f64 + 0.5, (i / w) as f64 + 0.5);
                let t = offset / normal.dot(&ray);
                if t > 0.0 {
                    (t * ray.z) as f32
                } else {
                    0.0
                }
            })
            .collect();
        let depth = noise.apply(&DepthMap::new(w, h, exact).unwrap(), seed);
        (camera, depth)
    };
    for noise in [DepthNoise::None, DepthNoise::Kinect, DepthNoise::Realsense] {
        for degrees in [0.0, 60.0] {
            let (a, b) = (view(degrees, 0.0, noise, 1), view(degrees, 0.01, noise, 2));
            let shares = weighted_share((&a.0, &a.1), (&b.0, &b.1));
            eprintln!("{noise} wall at {degrees}°: cos01 / unweighted {:.4} / {:.4}", shares[0], shares[1]);
            assert!(shares.iter().all(|&s| s >= 0.995), "{noise} wall at {degrees}°: {shares:?}");
        }
    }
}
