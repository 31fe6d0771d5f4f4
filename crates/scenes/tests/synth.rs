//! The synthetic scene renderer: exact depth, determinism, the written 7-Scenes layout, the
//! labelled camera set and texture richness.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::sync::Mutex;

use geometry::{Camera, Pose};
use nalgebra::{Matrix3, Rotation3, Vector2, Vector3};
use scenes::synth::{
    write_scene, FrameKind, Object, Room, Shape, SynthCamera, SynthConfig, SynthMetadata, SyntheticScene,
    Texture, METADATA_FILE,
};

fn small(seed: u64, frames: usize, width: u32, height: u32) -> SynthConfig {
    SynthConfig { seed, frames, ..SynthConfig::default() }.with_size(width, height)
}

/// The project's split rule on 7-Scenes-style indices.
fn split(index: usize) -> &'static str {
    match (index / 50) % 5 {
        4 => "test",
        2 => "val",
        _ => "train",
    }
}

/// A camera at `centre` looking along `forward` with image-up towards +z (independent of
/// the crate's own helper).
fn looking(centre: Vector3<f64>, forward: Vector3<f64>, config: &SynthConfig) -> Camera {
    let f = forward.normalize();
    let right = f.cross(&Vector3::z()).normalize();
    let down = f.cross(&right);
    Camera {
        intrinsics: config.intrinsics(),
        width: config.width,
        height: config.height,
        world_from_camera: Pose { rotation: Matrix3::from_columns(&[right, down, f]), translation: centre },
    }
}

fn world_ray(camera: &Camera, u: u32, v: u32) -> Vector3<f64> {
    camera.world_from_camera.rotation * camera.intrinsics.ray(u as f64 + 0.5, v as f64 + 0.5)
}

/// Smallest positive t over the six inner faces of an axis-aligned room.
fn room_t(min: &Vector3<f64>, max: &Vector3<f64>, o: &Vector3<f64>, d: &Vector3<f64>) -> f64 {
    (0..3)
        .flat_map(|k| [(min[k] - o[k]) / d[k], (max[k] - o[k]) / d[k]])
        .filter(|t| *t > 0.0)
        .fold(f64::INFINITY, f64::min)
}

/// Entry t of an axis-aligned box (classic slab test), if in front.
fn box_t(lo: &Vector3<f64>, hi: &Vector3<f64>, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<f64> {
    let (mut near, mut far) = (f64::NEG_INFINITY, f64::INFINITY);
    for k in 0..3 {
        let (a, b) = ((lo[k] - o[k]) / d[k], (hi[k] - o[k]) / d[k]);
        near = near.max(a.min(b));
        far = far.min(a.max(b));
    }
    (near <= far && near > 0.0).then_some(near)
}

/// Entry t of an upright cylinder: the nearer root on the side, or a cap.
fn cylinder_t(
    axis: &Vector2<f64>,
    r: f64,
    z0: f64,
    z1: f64,
    o: &Vector3<f64>,
    d: &Vector3<f64>,
) -> Option<f64> {
    let (px, py) = (o.x - axis.x, o.y - axis.y);
    let a = d.x * d.x + d.y * d.y;
    let b = 2.0 * (px * d.x + py * d.y);
    let c = px * px + py * py - r * r;
    let mut best = None::<f64>;
    let disc = b * b - 4.0 * a * c;
    if disc >= 0.0 {
        let t = (-b - disc.sqrt()) / (2.0 * a);
        let z = o.z + t * d.z;
        if t > 0.0 && z >= z0 && z <= z1 {
            best = Some(t);
        }
    }
    for z in [z0, z1] {
        let t = (z - o.z) / d.z;
        let (x, y) = (px + t * d.x, py + t * d.y);
        if t > 0.0 && x * x + y * y <= r * r && best.is_none_or(|b| t < b) {
            best = Some(t);
        }
    }
    best
}

fn random_textures(seed: u64) -> [Texture; 6] {
    std::array::from_fn(|i| Texture::random(seed + i as u64))
}

#[test]
fn fronto_parallel_wall_has_constant_depth() {
    let config = small(0, 1, 64, 48);
    let room =
        Room::new(Vector3::new(-10.0, -10.0, -10.0), Vector3::new(10.0, 10.0, 10.0), random_textures(1));
    let scene = SyntheticScene::from_parts(config, room, Vec::new(), Vec::new());
    // 9 m from the x = 10 wall, looking straight at it; the image spans ±5 m of it.
    let camera = looking(Vector3::new(1.0, 0.0, 0.0), Vector3::x(), &config);
    let (_, depth) = scene.render(&camera);
    assert_eq!(depth.valid_count(), 64 * 48);
    for &d in depth.values() {
        assert!((d - 9.0).abs() < 1e-4, "depth {d}, expected 9 m everywhere");
    }
}

#[test]
fn depth_equals_independent_ray_casts_of_a_hand_built_room() {
    let config = small(0, 1, 64, 48);
    let (min, max) = (Vector3::new(0.0, 0.0, 0.0), Vector3::new(6.0, 5.0, 3.0));
    let (lo, hi) = (Vector3::new(3.5, 1.0, 0.0), Vector3::new(4.3, 2.2, 0.9));
    let (axis, radius, z0, z1) = (Vector2::new(4.0, 3.4), 0.3, 0.0, 1.7);
    let objects = vec![
        Object::new(
            Shape::Cuboid { centre: (lo + hi) / 2.0, half: (hi - lo) / 2.0, yaw: 0.0 },
            Texture::random(10),
        ),
        Object::new(Shape::Cylinder { axis, radius, z_min: z0, z_max: z1 }, Texture::random(11)),
    ];
    let scene =
        SyntheticScene::from_parts(config, Room::new(min, max, random_textures(2)), objects, Vec::new());
    let cameras = [
        // Oblique to the walls, looking down at the box and the cylinder.
        looking(Vector3::new(1.0, 1.5, 1.6), Vector3::new(1.0, 0.45, -0.35), &config),
        // From behind the box towards a corner, rolled by the frame's construction.
        looking(Vector3::new(5.5, 0.4, 2.5), Vector3::new(-0.6, 1.0, -0.4), &config),
    ];
    let (mut on_box, mut on_cylinder) = (0, 0);
    for camera in &cameras {
        let (_, depth) = scene.render(camera);
        let o = camera.world_from_camera.translation;
        for v in 0..48 {
            for u in 0..64 {
                // The camera-space ray has z = 1, so its world ray parameter is z-depth.
                let d = world_ray(camera, u, v);
                let t_box = box_t(&lo, &hi, &o, &d);
                let t_cyl = cylinder_t(&axis, radius, z0, z1, &o, &d);
                let expected =
                    [t_box, t_cyl].into_iter().flatten().fold(room_t(&min, &max, &o, &d), f64::min);
                on_box += usize::from(t_box == Some(expected));
                on_cylinder += usize::from(t_cyl == Some(expected));
                let got = depth.get(u, v).expect("every ray inside the room hits something") as f64;
                assert!((got - expected).abs() < 1e-4, "pixel ({u}, {v}): depth {got}, expected {expected}");
            }
        }
    }
    assert!(on_box > 100 && on_cylinder > 50, "objects in view: box {on_box}, cylinder {on_cylinder} pixels");
}

#[test]
fn rotated_box_depth_matches_a_cast_in_its_own_frame() {
    let config = small(0, 1, 48, 36);
    let (centre, half, yaw) = (Vector3::new(3.0, 2.5, 0.6), Vector3::new(0.5, 0.3, 0.6), 0.6f64);
    let objects = vec![Object::new(Shape::Cuboid { centre, half, yaw }, Texture::random(3))];
    let (min, max) = (Vector3::zeros(), Vector3::new(6.0, 5.0, 3.0));
    let scene =
        SyntheticScene::from_parts(config, Room::new(min, max, random_textures(4)), objects, Vec::new());
    let camera = looking(Vector3::new(1.0, 1.0, 1.5), centre - Vector3::new(1.0, 1.0, 1.5), &config);
    let (_, depth) = scene.render(&camera);
    let to_local = Rotation3::from_axis_angle(&Vector3::z_axis(), -yaw);
    let o = camera.world_from_camera.translation;
    let mut on_box = 0;
    for v in 0..36 {
        for u in 0..48 {
            let d = world_ray(&camera, u, v);
            // Rotation keeps t, so intersect the axis-aligned box in the box's frame.
            let t_box = box_t(&-half, &half, &(to_local * (o - centre)), &(to_local * d));
            let expected = t_box.map_or(room_t(&min, &max, &o, &d), |t| t.min(room_t(&min, &max, &o, &d)));
            on_box += usize::from(t_box.is_some());
            let got = depth.get(u, v).unwrap() as f64;
            assert!((got - expected).abs() < 1e-4, "pixel ({u}, {v}): depth {got}, expected {expected}");
        }
    }
    assert!(on_box > 200, "box covers {on_box} pixels");
}

#[test]
fn generated_depth_is_z_depth_of_the_cast_ray() {
    let scene = SyntheticScene::generate(&small(3, 300, 40, 30));
    // Every pixel of several views, including ones with objects beside and behind the camera
    // (which the renderer's per-object image bounds must not lose).
    for c in scene.cameras().iter().step_by(23) {
        let camera = c.camera;
        let (_, depth) = scene.render(&camera);
        let o = camera.world_from_camera.translation;
        for v in 0..30 {
            for u in 0..40 {
                let hit = scene.cast_ray(&o, &world_ray(&camera, u, v)).unwrap();
                assert_eq!(depth.get(u, v), Some(hit.distance as f32), "frame {} pixel ({u}, {v})", c.index);
            }
        }
    }
    let camera = scene.cameras()[5].camera;
    let (_, depth) = scene.render(&camera);
    let o = camera.world_from_camera.translation;
    let camera_from_world = camera.world_from_camera.inverse();
    for (v, u) in [(0, 0), (3, 37), (15, 20), (29, 39), (22, 4)] {
        let d = world_ray(&camera, u, v);
        let hit = scene.cast_ray(&o, &d.normalize()).unwrap();
        let z = camera_from_world.transform(&hit.point).z;
        let got = depth.get(u, v).unwrap() as f64;
        assert!((got - z).abs() < 1e-4, "({u}, {v}): depth {got}, hit at camera z {z}");
        assert!(hit.distance > got + 1e-3 || (u, v) == (20, 15), "depth must be z, not ray length");
        assert!(hit.normal.dot(&d) < 0.0);
    }
}

#[test]
fn same_seed_same_frames_other_seed_other_scene() {
    let a = SyntheticScene::generate(&small(5, 60, 40, 30));
    let b = SyntheticScene::generate(&small(5, 60, 40, 30));
    assert_eq!(a.cameras(), b.cameras());
    for i in [0, 33, 45] {
        assert_eq!(a.render(&a.cameras()[i].camera), b.render(&b.cameras()[i].camera));
    }
    let other = SyntheticScene::generate(&small(6, 60, 40, 30));
    assert_ne!(a.room().size(), other.room().size());
    assert_ne!(a.render(&a.cameras()[0].camera).0, other.render(&other.cameras()[0].camera).0);
    // The room does not depend on the number of frames or the image size.
    let longer = SyntheticScene::generate(&small(5, 120, 64, 48));
    assert_eq!((longer.room(), longer.objects()), (a.room(), a.objects()));
}

fn read_matrix(path: &Path) -> Vec<Vec<f64>> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|line| line.split_whitespace().map(|x| x.parse().unwrap()).collect())
        .collect()
}

/// Every file under `dir`, by path relative to it.
fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(folder) = stack.pop() {
        for entry in std::fs::read_dir(&folder).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                let name = path.strip_prefix(dir).unwrap().to_string_lossy().into_owned();
                out.insert(name, std::fs::read(&path).unwrap());
            }
        }
    }
    out
}

#[test]
fn written_folder_round_trips_and_is_byte_identical() {
    let config = small(11, 60, 40, 30);
    let scene = SyntheticScene::generate(&config);
    let (first, second) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let written = Mutex::new(Vec::new());
    write_scene(&scene, first.path(), &|i| written.lock().unwrap().push(i)).unwrap();
    let mut written = written.into_inner().unwrap();
    written.sort_unstable();
    assert_eq!(written, (0..60).collect::<Vec<_>>(), "progress once per frame");

    let data = first.path().join("data");
    assert_eq!(std::fs::read_dir(&data).unwrap().count(), 3 * 60 + 1);
    let k = read_matrix(&data.join("camera-intrinsics.txt"));
    let rendered = config.intrinsics();
    assert_eq!(k[0], [rendered.fx, 0.0, rendered.cx - 0.5]);
    assert_eq!((k[1][1], k[1][2] + 0.5, k[0][2] + 0.5), (rendered.fy, rendered.cy, rendered.cx));
    assert_eq!(k[2], [0.0, 0.0, 1.0]);
    let text = std::fs::read_to_string(data.join("frame-000000.pose.txt")).unwrap();
    assert!(
        text.lines().all(|l| l.split(' ').all(|x| x.len() >= 24 && x.contains("e"))),
        "%.18e format: {text}"
    );

    for camera in scene.cameras().iter().filter(|c| c.index % 7 == 0) {
        let name = camera.name();
        let pose = read_matrix(&data.join(format!("{name}.pose.txt")));
        let want = camera.camera.world_from_camera.to_matrix4();
        for (r, row) in pose.iter().enumerate() {
            assert_eq!(row.len(), 4);
            for (c, x) in row.iter().enumerate() {
                assert_eq!(*x, want[(r, c)] + 0.0, "{name} pose ({r}, {c})");
            }
        }
        let (rgb, depth) = scene.render(&camera.camera);
        let png = image::open(data.join(format!("{name}.color.png"))).unwrap();
        assert_eq!(png.as_rgb8().expect("8-bit RGB"), &rgb);
        let read = scenes::read_png16(&data.join(format!("{name}.depth.png")), 0.001, false).unwrap();
        assert_eq!(read.valid_count(), depth.valid_count());
        for (a, b) in read.values().iter().zip(depth.values()) {
            assert!((a - b).abs() <= 0.0005 + 1e-6, "{name}: depth {a} read back, {b} rendered");
        }
    }
    let metadata: SynthMetadata =
        serde_json::from_slice(&std::fs::read(first.path().join(METADATA_FILE)).unwrap()).unwrap();
    let want = SynthMetadata::of(&scene);
    assert_eq!(
        (metadata.seed, metadata.config, metadata.room_size),
        (want.seed, want.config, want.room_size)
    );
    assert_eq!(metadata.frames.len(), want.frames.len());
    for (got, want) in metadata.frames.iter().zip(&want.frames) {
        assert_eq!(
            (got.index, &got.name, got.kind.label(), got.kind.parent()),
            (want.index, &want.name, want.kind.label(), want.kind.parent())
        );
        // serde_json may read a float back one ulp off; compare the numbers loosely.
        let numbers = |k: &FrameKind| {
            serde_json::to_value(k)
                .unwrap()
                .as_object()
                .unwrap()
                .values()
                .filter_map(|v| v.as_f64())
                .collect::<Vec<_>>()
        };
        for (a, b) in numbers(&got.kind).into_iter().zip(numbers(&want.kind)) {
            assert!((a - b).abs() <= 1e-12 * b.abs().max(1.0), "{}: {a} != {b}", got.name);
        }
    }
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(first.path().join(METADATA_FILE)).unwrap()).unwrap();
    assert_eq!(json["seed"], 11);
    assert_eq!(json["frames"][32]["kind"], "zoom_in");
    assert!(json["frames"][32]["parent"].is_u64() && json["frames"][32]["zoom"].is_f64());

    write_scene(&scene, second.path(), &|_| {}).unwrap();
    let (a, b) = (files(first.path()), files(second.path()));
    assert_eq!(a.len(), 3 * 60 + 2);
    assert!(a.keys().eq(b.keys()) && a.values().eq(b.values()), "same seed, same bytes");
}

#[test]
fn camera_set_has_every_kind_in_every_split() {
    let scene = SyntheticScene::generate(&SynthConfig::default());
    let cameras = scene.cameras();
    assert_eq!(cameras.len(), 300);
    let mut kinds_by_split: BTreeMap<&str, BTreeSet<&str>> = BTreeMap::new();
    for c in cameras {
        kinds_by_split.entry(split(c.index)).or_default().insert(c.kind.label());
    }
    assert_eq!(kinds_by_split.values().flatten().collect::<BTreeSet<_>>().len(), FrameKind::LABELS.len());
    for (name, kinds) in &kinds_by_split {
        assert!(kinds.len() >= 5, "{name} has only {kinds:?}");
    }
    assert_eq!(kinds_by_split.len(), 3);
    for c in cameras {
        if let Some(parent) = c.kind.parent() {
            assert_eq!(
                cameras[parent].kind,
                FrameKind::Trajectory,
                "frame {} derives from a trajectory frame",
                c.index
            );
        }
    }
    // Test and validation frames have related (zoomed, near-duplicate) training frames.
    for held_out in ["test", "val"] {
        let linked: BTreeSet<&str> = cameras
            .iter()
            .filter(|c| split(c.index) == held_out)
            .filter(|c| c.kind.parent().is_some_and(|p| split(p) == "train"))
            .map(|c| c.kind.label())
            .collect();
        for kind in ["zoom_in", "zoom_out", "near_duplicate"] {
            assert!(linked.contains(kind), "no {kind} in {held_out} derived from a train frame: {linked:?}");
        }
    }
    // Consecutive trajectory frames move a little.
    let trajectory: Vec<&SynthCamera> = cameras.iter().filter(|c| c.kind == FrameKind::Trajectory).collect();
    for pair in trajectory.windows(2) {
        let (a, b) = (&pair[0].camera.world_from_camera, &pair[1].camera.world_from_camera);
        assert!((a.translation - b.translation).norm() < 0.15 && a.rotation_angle_deg(b) < 15.0);
    }
}

fn axis(pose: &Pose) -> Vector3<f64> {
    pose.rotation.column(2).into_owned()
}

#[test]
fn derived_views_are_what_their_labels_say() {
    let scene = SyntheticScene::generate(&SynthConfig { seed: 2, ..SynthConfig::default() });
    let cameras = scene.cameras();
    let mut counts = BTreeMap::new();
    for c in cameras {
        *counts.entry(c.kind.label()).or_insert(0) += 1;
        let Some(parent) = c.kind.parent() else { continue };
        let (child, parent) = (&c.camera.world_from_camera, &cameras[parent].camera.world_from_camera);
        let depth_along_axis = |pose: &Pose| scene.cast_ray(&pose.translation, &axis(pose)).unwrap().distance;
        match c.kind {
            FrameKind::ZoomIn { zoom, forward_m, .. } | FrameKind::ZoomOut { zoom, forward_m, .. } => {
                assert!(child.rotation_angle_deg(parent) < 1e-6);
                assert!((child.translation - (parent.translation + axis(parent) * forward_m)).norm() < 1e-9);
                // The surface at the centre appears `zoom` times as large: its distance shrinks.
                let ratio = depth_along_axis(parent) / depth_along_axis(child);
                assert!((ratio - zoom).abs() < 1e-6, "frame {}: zoom {zoom}, depth ratio {ratio}", c.index);
                let range = if zoom > 1.0 { 1.5..=3.0 } else { 1.0 / 3.0..=1.0 / 1.5 };
                assert!(range.contains(&zoom));
            }
            FrameKind::NearDuplicate { translation_m, rotation_deg, .. } => {
                assert!(((child.translation - parent.translation).norm() - translation_m).abs() < 1e-9);
                assert!(
                    (child.rotation_angle_deg(parent) - rotation_deg).abs() < 1e-6 && rotation_deg <= 2.0
                );
            }
            FrameKind::CropOut { rotation_deg, .. } => {
                assert_eq!(child.translation, parent.translation);
                assert!(
                    (child.rotation_angle_deg(parent) - rotation_deg).abs() < 1e-6 && rotation_deg >= 18.0
                );
            }
            FrameKind::Oblique { angle_deg, .. } => {
                let target = scene.cast_ray(&parent.translation, &axis(parent)).unwrap();
                let seen = scene.cast_ray(&child.translation, &axis(child)).unwrap();
                assert!(
                    (seen.point - target.point).norm() < 1e-3,
                    "frame {} sees its parent's centre",
                    c.index
                );
                let angle = (-axis(child)).dot(&target.normal).acos().to_degrees();
                assert!((angle - angle_deg).abs() < 1e-6 && (45.0..=70.0).contains(&angle));
            }
            FrameKind::Unrelated { .. } => assert!(axis(child).dot(&axis(parent)) < 0.0),
            FrameKind::Trajectory => unreachable!("has no parent"),
        }
    }
    assert_eq!(counts["trajectory"], 192);
    for label in &FrameKind::LABELS[1..] {
        assert!(counts[label] >= 15, "{label}: {}", counts[label]);
    }
}

/// Whether `p` is inside a solid, tested from the shape's definition.
fn inside(shape: &Shape, p: &Vector3<f64>) -> bool {
    match *shape {
        Shape::Cuboid { centre, half, yaw } => {
            let local = Rotation3::from_axis_angle(&Vector3::z_axis(), -yaw) * (p - centre);
            (0..3).all(|k| local[k].abs() <= half[k])
        }
        Shape::Cylinder { axis, radius, z_min, z_max } => {
            (p.xy() - axis).norm() <= radius && p.z >= z_min && p.z <= z_max
        }
    }
}

#[test]
fn cameras_are_in_free_space_and_trajectory_depth_is_valid() {
    for seed in [0, 1, 7] {
        let scene = SyntheticScene::generate(&small(seed, 300, 48, 36));
        let (min, max) = (scene.room().min(), scene.room().max());
        assert!(scene.objects().len() >= 10, "seed {seed}: {} objects", scene.objects().len());
        for c in scene.cameras() {
            let p = c.camera.world_from_camera.translation;
            assert!(
                (0..3).all(|k| p[k] > min[k] + 0.25 && p[k] < max[k] - 0.25),
                "frame {} at {p:?}",
                c.index
            );
            assert!(
                !scene.objects().iter().any(|o| inside(o.shape(), &p)),
                "frame {} inside an object",
                c.index
            );
            assert!(scene.clearance(&p) >= 0.25, "frame {} too close to a surface", c.index);
        }
        for c in scene.cameras().iter().filter(|c| c.kind == FrameKind::Trajectory).step_by(6) {
            let (_, depth) = scene.render(&c.camera);
            let valid = depth.valid_count() as f64 / (48.0 * 36.0);
            assert!(valid >= 0.95, "seed {seed} frame {}: {valid:.3} valid", c.index);
            assert!(depth.values().iter().all(|d| *d < 10.0));
        }
    }
}

/// Fraction of pixels whose grey-level gradient (central differences) exceeds 20 / 255, and
/// the number of distinct colours.
fn richness(rgb: &image::RgbImage) -> (f64, usize) {
    let grey = image::DynamicImage::ImageRgb8(rgb.clone()).to_luma8();
    let (w, h) = grey.dimensions();
    let g = |x: u32, y: u32| grey.get_pixel(x, y)[0] as f64;
    let mut strong = 0;
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let (gx, gy) = ((g(x + 1, y) - g(x - 1, y)) / 2.0, (g(x, y + 1) - g(x, y - 1)) / 2.0);
            strong += usize::from(gx.hypot(gy) > 20.0);
        }
    }
    let colours: BTreeSet<[u8; 3]> = rgb.pixels().map(|p| p.0).collect();
    (strong as f64 / ((w - 2) * (h - 2)) as f64, colours.len())
}

#[test]
fn rendered_frames_are_richly_textured() {
    let scene = SyntheticScene::generate(&small(4, 300, 160, 120));
    for c in scene.cameras().iter().filter(|c| c.index % 50 == 10 || c.index % 50 == 44) {
        let (rgb, _) = scene.render(&c.camera);
        let (strong, colours) = richness(&rgb);
        assert!(
            strong > 0.08 && colours > 1000,
            "frame {}: {strong:.3} strong gradients, {colours} colours",
            c.index
        );
    }
    // The proxy rejects flat surfaces: the same room with one colour per face fails it.
    let flat = std::array::from_fn(|i| Texture::flat([0.2 + 0.1 * i as f32; 3]));
    let plain = SyntheticScene::from_parts(
        *scene.config(),
        Room::new(scene.room().min(), scene.room().max(), flat),
        Vec::new(),
        Vec::new(),
    );
    let (strong, colours) = richness(&plain.render(&scene.cameras()[10].camera).0);
    assert!(strong < 0.05 && colours < 1000, "flat room: {strong:.3}, {colours} colours");
}
