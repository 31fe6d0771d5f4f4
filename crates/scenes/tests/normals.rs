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
        // Measured (median / 95th): Kinect 0.7° / 56.5° against 24.3° / 80.4° for the 3×3 fit,
        // RealSense 2.5° / 66.8° against 36.6° / 93.7°.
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
