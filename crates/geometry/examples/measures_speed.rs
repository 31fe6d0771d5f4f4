//! Rough timings of the overlap measures (issue 36), printed, not asserted:
//! reprojection covisibility of one 640×480 pair against full-resolution NSO of the same
//! pair, and SfM covisibility of a synthetic 1,000-image model.
//!
//! `cargo run --release -p boxoverlap-geometry --example measures_speed [-- sfm]`: the
//! argument `pair` or `sfm` runs one part only. Each line gives the wall time of the fastest
//! run and, on Linux, the process's CPU time over all its threads for that part (what a
//! shared machine's load does not inflate).

use std::time::{Duration, Instant};

use geometry::{
    pair_overlap, reprojection_covisibility, sfm_covisibility, synthetic_model, Camera, CloudIndex,
    CloudOptions, DepthMap, Intrinsics, NormalSupport, NsoParams, PointSampling, Pose, ReprojectionOptions,
    SfmOptions, SurfaceCloud,
};
use nalgebra::{Rotation3, Vector3};

/// The fastest of `runs` runs of `f`, and its last result.
fn best<T>(runs: usize, mut f: impl FnMut() -> T) -> (Duration, T) {
    let mut fastest = Duration::MAX;
    let mut out = None;
    for _ in 0..runs {
        let start = Instant::now();
        out = Some(f());
        fastest = fastest.min(start.elapsed());
    }
    #[allow(clippy::unwrap_used, reason = "runs ≥ 1")]
    (fastest, out.unwrap())
}

/// A camera inside the room [−3, 3] × [−1.5, 1.5] × [−3, 3], yawed by `yaw` degrees, and
/// its depth map of the room's inner walls.
fn frame(centre: [f64; 3], yaw: f64) -> (Camera, DepthMap) {
    let (w, h) = (640u32, 480u32);
    let pose = Pose::new(
        Rotation3::from_euler_angles(0.0, yaw.to_radians(), 0.0).into_inner(),
        Vector3::from(centre),
    )
    .unwrap();
    let camera = Camera {
        intrinsics: Intrinsics::new(525.0, 525.0, 320.0, 240.0).unwrap(),
        width: w,
        height: h,
        world_from_camera: pose,
    };
    let half = [3.0, 1.5, 3.0];
    let values = (0..h)
        .flat_map(|v| (0..w).map(move |u| (u, v)))
        .map(|(u, v)| {
            let d = pose.rotation * camera.intrinsics.ray(u as f64 + 0.5, v as f64 + 0.5);
            // z-depth: the ray has unit z, so the distance along it in those units is the depth.
            (0..3)
                .map(|k| (d[k].signum() * half[k] - centre[k]) / d[k])
                .filter(|t| *t > 0.0)
                .fold(f64::INFINITY, f64::min) as f32
        })
        .collect();
    (camera, DepthMap::new(w, h, values).unwrap())
}

/// The process's user + system CPU time (Linux `/proc/self/stat`, clock ticks of 10 ms).
fn cpu_time() -> Option<Duration> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let fields: Vec<&str> = stat.rsplit_once(')')?.1.split_whitespace().collect();
    let ticks: u64 = fields.get(11)?.parse::<u64>().ok()? + fields.get(12)?.parse::<u64>().ok()?;
    Some(Duration::from_millis(ticks * 10))
}

/// `cpu_time` since `start`, in ms, or "?" where it cannot be read.
fn cpu_since(start: Option<Duration>) -> String {
    match (start, cpu_time()) {
        (Some(a), Some(b)) => format!("{} ms", (b - a).as_millis()),
        _ => "?".into(),
    }
}

fn main() {
    let part = std::env::args().nth(1).unwrap_or_default();
    if part != "sfm" {
        pair();
    }
    if part != "pair" {
        sfm();
    }
}

/// Reprojection covisibility and NSO of one 640×480 pair.
fn pair() {
    let (ci, di) = frame([0.2, 0.0, -1.0], 0.0);
    let (cj, dj) = frame([-0.3, 0.1, -0.5], 20.0);
    for (name, options) in [
        ("reprojection, stride 1 (both directions)", ReprojectionOptions::default()),
        ("reprojection, stride 10 (SuperGlue)", ReprojectionOptions::superglue()),
    ] {
        let cpu = cpu_time();
        let (t, (a, b)) = best(20, || {
            let a = reprojection_covisibility(&di, &ci, &dj, &cj, &options).unwrap();
            let b = reprojection_covisibility(&dj, &cj, &di, &ci, &options).unwrap();
            (a, b)
        });
        println!(
            "{name}: {:.2} ms  (i→j {:.4}, j→i {:.4}; CPU for 20 runs {})",
            t.as_secs_f64() * 1e3,
            a.share(),
            b.share(),
            cpu_since(cpu)
        );
    }
    let params = NsoParams::default();
    let cloud_options = CloudOptions {
        sampling: PointSampling::All,
        normals: Some(NormalSupport::for_radius(params.radius)),
    };
    let (t_clouds, (x, y)) = best(3, || {
        (
            SurfaceCloud::from_depth(&di, &ci, &cloud_options).unwrap(),
            SurfaceCloud::from_depth(&dj, &cj, &cloud_options).unwrap(),
        )
    });
    let (t_index, (xi, yi)) = best(3, || (CloudIndex::build(&x, &ci), CloudIndex::build(&y, &cj)));
    let cpu = cpu_time();
    let (t_search, pair) = best(3, || pair_overlap(&x, &xi, &y, &yi, &params).unwrap());
    let cpu = cpu_since(cpu);
    println!(
        "NSO, full resolution ({} + {} points): clouds with normals {:.1} ms, indexes {:.1} ms, search {:.1} ms  \
         (i→j {:.4}, j→i {:.4}; CPU for 3 searches {cpu})",
        x.len(),
        y.len(),
        t_clouds.as_secs_f64() * 1e3,
        t_index.as_secs_f64() * 1e3,
        t_search.as_secs_f64() * 1e3,
        pair.forward.nso(),
        pair.backward.nso()
    );
}

/// SfM covisibility of a synthetic 1,000-image model.
fn sfm() {
    // 1,000 images along a path; 300,000 points, each seen by 5 to 20 consecutive images.
    let n = 1000usize;
    let images = synthetic_model(n, 300_000);
    let observations: usize = images.iter().map(|i| i.points.len()).sum();
    let cpu = cpu_time();
    let (t, m) = best(3, || sfm_covisibility(&images, &SfmOptions::default()).unwrap());
    println!(
        "SfM covisibility, {n} images, {observations} observations: {:.1} ms  (overlap[0][1] {:.3}; CPU for 3 runs {})",
        t.as_secs_f64() * 1e3,
        m.overlap(0, 1),
        cpu_since(cpu)
    );
}
