//! COLMAP sparse models (text and binary), COLMAP dense depth, COLMAP workspaces and
//! MegaDepth, all written here and read back; and their bad input.

use std::collections::BTreeMap;
use std::path::Path;

use geometry::Intrinsics;
use nalgebra::{UnitQuaternion, Vector3};
use scenes::readers::{
    read_colmap_model, read_colmap_workspace, read_megadepth, read_megadepth_scene, CameraModel,
    ColmapDepthKind, ColmapImage, ColmapModel, ColmapPoint3D, ModelFormat, Point2D, TrackElement,
};
use scenes::{read_colmap_bin, read_megadepth_h5, DepthSource, ScenesError};

mod common;
use common::{camera, message_naming, write_colmap_binary, write_colmap_text, ColmapModel as Model};

// ---- writers (the formats of COLMAP's read_write_model) -----------------------------------

/// A world→camera rotation (as COLMAP's qvec) and translation.
fn image(id: u32, camera_id: u32, name: &str, axis_angle: Vector3<f64>, tvec: [f64; 3]) -> ColmapImage {
    let q = UnitQuaternion::from_scaled_axis(axis_angle);
    ColmapImage {
        id,
        qvec: [q.w, q.i, q.j, q.k],
        tvec,
        camera_id,
        name: name.into(),
        points2d: vec![
            Point2D { xy: [10.25, 20.5], point3d_id: Some(7) },
            Point2D { xy: [1.0, 2.0], point3d_id: None },
        ],
    }
}

fn sample_model() -> Model {
    Model {
        cameras: vec![
            camera(1, CameraModel::Pinhole, 640, 480, &[500.0, 510.0, 320.0, 240.0]),
            camera(2, CameraModel::SimplePinhole, 320, 240, &[250.0, 160.0, 120.0]),
            camera(3, CameraModel::SimpleRadial, 640, 480, &[400.0, 330.0, 250.0, 0.0]),
        ],
        images: vec![
            image(5, 1, "b.jpg", Vector3::new(0.1, -0.4, 0.2), [0.5, -1.0, 2.0]),
            image(2, 2, "a.jpg", Vector3::new(0.0, 0.3, 0.0), [0.0, 0.0, 1.0]),
            ColmapImage { points2d: vec![], ..image(9, 3, "c d.jpg", Vector3::zeros(), [1.0, 2.0, 3.0]) },
        ],
        points: vec![
            ColmapPoint3D {
                id: 7,
                xyz: [1.0, 2.0, 3.5],
                rgb: [255, 0, 17],
                error: 0.75,
                track: vec![
                    TrackElement { image_id: 5, point2d_idx: 0 },
                    TrackElement { image_id: 2, point2d_idx: 0 },
                ],
            },
            ColmapPoint3D { id: 8, xyz: [-1.0, 0.0, 0.0], rgb: [1, 2, 3], error: 0.0, track: vec![] },
        ],
    }
}

/// Frames of `model` with a fake depth source of the camera's own size.
fn frames_of(model: &ColmapModel) -> Vec<scenes::Frame> {
    model
        .frames(Path::new("/images"), |image| {
            let c = &model.cameras[&image.camera_id];
            Ok((
                DepthSource::ColmapBin(format!("/depth/{}", image.name).into()),
                c.width as u32,
                c.height as u32,
            ))
        })
        .unwrap()
}

// ---- sparse models -------------------------------------------------------------------------

#[test]
fn camera_models_ids_names_and_parameter_counts() {
    let expected = [
        ("SIMPLE_PINHOLE", 3),
        ("PINHOLE", 4),
        ("SIMPLE_RADIAL", 4),
        ("RADIAL", 5),
        ("OPENCV", 8),
        ("OPENCV_FISHEYE", 8),
        ("FULL_OPENCV", 12),
        ("FOV", 5),
        ("SIMPLE_RADIAL_FISHEYE", 4),
        ("RADIAL_FISHEYE", 5),
        ("THIN_PRISM_FISHEYE", 12),
        ("RAD_TAN_THIN_PRISM_FISHEYE", 16),
        // COLMAP 4 (pycolmap.CameraModelId lists these ids).
        ("SIMPLE_DIVISION", 4),
        ("DIVISION", 5),
        ("SIMPLE_FISHEYE", 3),
        ("FISHEYE", 4),
        ("EUCM", 6),
        ("EQUIRECTANGULAR", 2),
    ];
    assert_eq!(CameraModel::ALL.len(), expected.len());
    for (id, (model, (name, n))) in CameraModel::ALL.into_iter().zip(expected).enumerate() {
        assert_eq!((model.id(), model.name(), model.num_params()), (id as i32, name, n));
        assert_eq!(CameraModel::from_id(id as i32), Some(model));
        assert_eq!(CameraModel::from_name(name), Some(model));
    }
    assert_eq!(CameraModel::from_id(18), None);
    assert_eq!(CameraModel::from_id(-1), None);

    // Every model parses from both formats with its count, and is refused with one fewer.
    let dir = tempfile::tempdir().unwrap();
    let cameras: Vec<_> = CameraModel::ALL
        .into_iter()
        .enumerate()
        .map(|(i, m)| camera(i as u32 + 1, m, 100, 80, &vec![0.5; m.num_params()]))
        .collect();
    let model = Model { cameras: cameras.clone(), images: vec![], points: vec![] };
    write_colmap_text(&dir.path().join("text"), &model);
    write_colmap_binary(&dir.path().join("bin"), &model);
    for sub in ["text", "bin"] {
        let read = read_colmap_model(&dir.path().join(sub)).unwrap();
        assert_eq!(read.cameras.values().cloned().collect::<Vec<_>>(), cameras);
    }
    for model in CameraModel::ALL {
        let file = dir.path().join("text/cameras.txt");
        let params = vec!["1"; model.num_params() - 1].join(" ");
        std::fs::write(&file, format!("# cameras\n4 {model} 100 80 {params}\n")).unwrap();
        let msg = message_naming(read_colmap_model(&dir.path().join("text")).unwrap_err(), &file, Some(2));
        assert!(msg.contains(&format!("{model} takes {} parameters", model.num_params())), "{msg}");
    }
}

#[test]
fn text_and_binary_models_are_identical() {
    let dir = tempfile::tempdir().unwrap();
    let model = sample_model();
    write_colmap_text(&dir.path().join("text"), &model);
    write_colmap_binary(&dir.path().join("bin"), &model);
    let text = read_colmap_model(&dir.path().join("text")).unwrap();
    let bin = read_colmap_model(&dir.path().join("bin")).unwrap();
    assert_eq!((text.format, bin.format), (ModelFormat::Text, ModelFormat::Binary));
    assert_eq!(text.file("images"), dir.path().join("text/images.txt"));
    let by_id = |v: &[ColmapImage]| v.iter().map(|i| (i.id, i.clone())).collect::<BTreeMap<_, _>>();
    assert_eq!(bin.images, by_id(&model.images));
    assert_eq!(bin.cameras.values().cloned().collect::<Vec<_>>(), model.cameras);
    assert_eq!(bin.points3d.values().cloned().collect::<Vec<_>>(), model.points);
    assert_eq!((&text.cameras, &text.images, &text.points3d), (&bin.cameras, &bin.images, &bin.points3d));
    assert_eq!(text.images[&9].name, "c d.jpg");

    let frames = frames_of(&bin);
    assert_eq!(frames, frames_of(&text));
    let names: Vec<&str> = frames.iter().map(|f| f.name.as_str()).collect();
    assert_eq!(names, ["a.jpg", "b.jpg", "c d.jpg"]);
    assert_eq!(frames[0].image, Path::new("/images/a.jpg"));
    // SIMPLE_PINHOLE, and SIMPLE_RADIAL with k = 0, are pinholes; COLMAP's intrinsics are kept.
    assert_eq!(frames[0].camera.intrinsics, Intrinsics::new(250.0, 250.0, 160.0, 120.0).unwrap());
    assert_eq!(frames[2].camera.intrinsics, Intrinsics::new(400.0, 400.0, 330.0, 250.0).unwrap());
    assert_eq!((frames[1].camera.width, frames[1].camera.height), (640, 480));
}

#[test]
fn world_to_camera_poses_are_inverted() {
    let dir = tempfile::tempdir().unwrap();
    let mut model = sample_model();
    model.images.truncate(1);
    write_colmap_binary(dir.path(), &model);
    let frame = &frames_of(&read_colmap_model(dir.path()).unwrap())[0];
    // COLMAP's projection of a world point: x = K (R X + t).
    let img = &model.images[0];
    let r = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        img.qvec[0],
        img.qvec[1],
        img.qvec[2],
        img.qvec[3],
    ));
    let world = Vector3::new(0.3, -0.2, 4.0);
    let cam = r * world + Vector3::from(img.tvec);
    let expected = (500.0 * cam.x / cam.z + 320.0, 510.0 * cam.y / cam.z + 240.0);
    let ours = frame.camera.world_from_camera.inverse().transform(&world);
    let (x, y) = frame.camera.intrinsics.project(&ours).unwrap();
    assert!((x - expected.0).abs() < 1e-9 && (y - expected.1).abs() < 1e-9, "{x},{y} vs {expected:?}");
    assert!(frame.camera.sees(&world));
    // The camera centre is −Rᵀ t.
    let centre = -(r.inverse() * Vector3::from(img.tvec));
    assert!((frame.camera.world_from_camera.centre() - centre).norm() < 1e-12);
}

#[test]
fn non_pinhole_cameras_are_refused_naming_the_model() {
    let dir = tempfile::tempdir().unwrap();
    let mut model = sample_model();
    model.cameras[0] =
        camera(1, CameraModel::OpenCv, 640, 480, &[500.0, 500.0, 320.0, 240.0, 0.1, 0.0, 0.0, 0.0]);
    write_colmap_text(dir.path(), &model);
    let read = read_colmap_model(dir.path()).unwrap();
    let err = read
        .frames(Path::new("/images"), |_| Ok((DepthSource::ColmapBin("/d".into()), 640, 480)))
        .unwrap_err();
    assert!(matches!(err, ScenesError::Unsupported { .. }));
    let msg = message_naming(err, &dir.path().join("cameras.txt"), None);
    assert!(msg.contains("camera 1") && msg.contains("OPENCV") && msg.contains("image_undistorter"), "{msg}");

    // Perspective models without distortion are pinholes; fisheye models never are.
    let zero = |m: CameraModel| {
        camera(1, m, 10, 10, &[[5.0; 4].as_slice(), &vec![0.0; m.num_params() - 4]].concat())
    };
    assert_eq!(zero(CameraModel::OpenCv).pinhole_params(), Some([5.0; 4]));
    assert_eq!(zero(CameraModel::FullOpenCv).pinhole_params(), Some([5.0; 4]));
    assert_eq!(zero(CameraModel::Division).pinhole_params(), Some([5.0; 4]));
    assert_eq!(zero(CameraModel::OpenCvFisheye).pinhole_params(), None);
    assert_eq!(zero(CameraModel::Fisheye).pinhole_params(), None);
    assert_eq!(zero(CameraModel::Fov).pinhole_params(), None);
    let simple_division = |k| camera(1, CameraModel::SimpleDivision, 10, 10, &[5.0, 1.0, 2.0, k]);
    assert_eq!(simple_division(0.0).pinhole_params(), Some([5.0, 5.0, 1.0, 2.0]));
    assert_eq!(simple_division(-0.1).pinhole_params(), None);
    // EUCM is a pinhole at α = 0 whatever β is.
    let eucm = |alpha| camera(1, CameraModel::Eucm, 10, 10, &[5.0, 6.0, 1.0, 2.0, alpha, 1.0]);
    assert_eq!(eucm(0.0).pinhole_params(), Some([5.0, 6.0, 1.0, 2.0]));
    assert_eq!(eucm(0.5).pinhole_params(), None);
    assert_eq!(camera(1, CameraModel::SimpleFisheye, 10, 10, &[5.0, 1.0, 2.0]).pinhole_params(), None);
    assert_eq!(camera(1, CameraModel::Equirectangular, 10, 10, &[10.0, 10.0]).pinhole_params(), None);

    // The COLMAP 4 models that are never pinholes are refused by name, from either format.
    for (model, params, why) in [
        (CameraModel::SimpleFisheye, vec![500.0, 320.0, 240.0], "fisheye"),
        (CameraModel::Fisheye, vec![500.0, 500.0, 320.0, 240.0], "fisheye"),
        (CameraModel::Equirectangular, vec![640.0, 480.0], "spherical panorama"),
        (CameraModel::Division, vec![500.0, 500.0, 320.0, 240.0, 1e-7], "non-zero distortion"),
    ] {
        let mut model_files = sample_model();
        model_files.cameras[0] = camera(1, model, 640, 480, &params);
        for (sub, write, file) in [
            ("text", write_colmap_text as fn(&Path, &Model), "cameras.txt"),
            ("bin", write_colmap_binary, "cameras.bin"),
        ] {
            let dir = dir.path().join(format!("{model}-{sub}"));
            write(&dir, &model_files);
            let read = read_colmap_model(&dir).unwrap();
            assert_eq!(read.cameras[&1].model, model);
            let err = read
                .frames(Path::new("/images"), |_| Ok((DepthSource::ColmapBin("/d".into()), 640, 480)))
                .unwrap_err();
            let msg = message_naming(err, &dir.join(file), None);
            assert!(msg.contains(&format!("camera 1 uses the {model} model")) && msg.contains(why), "{msg}");
        }
    }
    assert_eq!(
        camera(1, CameraModel::Radial, 10, 10, &[5.0, 1.0, 2.0, 0.0, 0.0]).pinhole_params(),
        Some([5.0, 5.0, 1.0, 2.0])
    );
    assert_eq!(camera(1, CameraModel::Radial, 10, 10, &[5.0, 1.0, 2.0, 0.0, 1e-9]).pinhole_params(), None);
}

#[test]
fn malformed_colmap_text_lines_are_errors_naming_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    write_colmap_text(dir.path(), &sample_model());
    let cameras = dir.path().join("cameras.txt");
    let images = dir.path().join("images.txt");
    let points = dir.path().join("points3D.txt");
    let err = || read_colmap_model(dir.path()).unwrap_err();
    let good_images = std::fs::read_to_string(&images).unwrap();
    let good_cameras = std::fs::read_to_string(&cameras).unwrap();

    std::fs::write(&cameras, "1 PINHOL 640 480 1 2 3 4\n").unwrap();
    assert!(message_naming(err(), &cameras, Some(1)).contains("unknown camera model `PINHOL`"));
    std::fs::write(&cameras, "1 PINHOLE 640\n").unwrap();
    message_naming(err(), &cameras, Some(1));
    std::fs::write(&cameras, good_cameras).unwrap();

    std::fs::write(&images, "# c\n5 abc 0 0 0 0 0 0 1 b.jpg\n\n").unwrap();
    assert!(message_naming(err(), &images, Some(2)).contains("`abc`"));
    std::fs::write(&images, "5 1 0 0 0 0 0 0 1 b.jpg\n1 2 3 4\n").unwrap();
    assert!(message_naming(err(), &images, Some(2)).contains("triples"));
    std::fs::write(&images, "5 1 0 0 0 0 0 0 1 b.jpg\n").unwrap();
    assert!(message_naming(err(), &images, Some(1)).contains("missing"));
    std::fs::write(&images, "5 1 0 0 0 0 0 0 4 b.jpg\n\n").unwrap();
    assert!(message_naming(err(), &images, Some(1)).contains("camera 4"));
    std::fs::write(&images, "5 2 0 0 0 0 0 0 1 b.jpg\n\n").unwrap();
    assert!(message_naming(err(), &images, Some(1)).contains("quaternion norm"));
    std::fs::write(&images, "5 1 0 0 0 0 0 inf 1 b.jpg\n\n").unwrap();
    assert!(message_naming(err(), &images, Some(1)).contains("infinite"));
    std::fs::write(&images, good_images).unwrap();

    std::fs::write(&points, "7 1 2 3 255 0 300 0.5\n").unwrap();
    assert!(message_naming(err(), &points, Some(1)).contains("`300`"));
    std::fs::write(&points, "7 1 2 3 255 0 0 0.5 1\n").unwrap();
    assert!(message_naming(err(), &points, Some(1)).contains("pairs"));
}

#[test]
fn truncated_binary_files_are_errors_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    write_colmap_binary(dir.path(), &sample_model());
    for file in ["cameras.bin", "images.bin", "points3D.bin"] {
        let path = dir.path().join(file);
        let full = std::fs::read(&path).unwrap();
        for len in 0..full.len() {
            std::fs::write(&path, &full[..len]).unwrap();
            message_naming(read_colmap_model(dir.path()).unwrap_err(), &path, None);
        }
        std::fs::write(&path, [full.as_slice(), &[0]].concat()).unwrap();
        assert!(message_naming(read_colmap_model(dir.path()).unwrap_err(), &path, None)
            .contains("unexpected bytes"));
        std::fs::write(&path, &full).unwrap();
    }
    let path = dir.path().join("images.bin");
    let full = std::fs::read(&path).unwrap();
    std::fs::write(&path, &full[..full.len() - 10]).unwrap();
    let msg = message_naming(read_colmap_model(dir.path()).unwrap_err(), &path, None);
    assert!(msg.contains("truncated") && msg.contains("in image 9"), "{msg}");
    // A huge count is refused before anything is allocated for it.
    std::fs::write(&path, u64::MAX.to_le_bytes()).unwrap();
    message_naming(read_colmap_model(dir.path()).unwrap_err(), &path, None);
}

// ---- COLMAP dense depth and workspaces -----------------------------------------------------

fn write_colmap_depth(path: &Path, width: u32, height: u32, value: impl Fn(u32, u32) -> f32) {
    let mut bytes = format!("{width}&{height}&1&").into_bytes();
    for y in 0..height {
        for x in 0..width {
            bytes.extend(value(x, y).to_le_bytes());
        }
    }
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn colmap_depth_round_trip_and_layout() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("a.jpg.geometric.bin");
    write_colmap_depth(&path, 5, 3, |x, y| (x + 10 * y) as f32 + 0.5);
    let depth = read_colmap_bin(&path).unwrap();
    assert_eq!((depth.width(), depth.height()), (5, 3));
    for y in 0..3 {
        for x in 0..5 {
            assert_eq!(depth.get(x, y), Some((x + 10 * y) as f32 + 0.5));
        }
    }

    let mut bytes = std::fs::read(&path).unwrap();
    bytes.pop();
    std::fs::write(&path, &bytes).unwrap();
    assert!(message_naming(read_colmap_bin(&path).unwrap_err(), &path, None).contains("59 data bytes"));
    std::fs::write(&path, [b"5&3&3&".as_slice(), &[0; 180]].concat()).unwrap();
    assert!(message_naming(read_colmap_bin(&path).unwrap_err(), &path, None).contains("3 channels"));
    for garbage in [b"5&x&1&".as_slice(), b"5&3", b"", b"0&3&1&", b"\xff\xfe&3&1&"] {
        std::fs::write(&path, garbage).unwrap();
        message_naming(read_colmap_bin(&path).unwrap_err(), &path, None);
    }
}

#[test]
fn absurd_colmap_depths_are_invalid() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("a.jpg.photometric.bin");
    // The positive values sorted: 1, 2, 2, 2, 19999, 25000, 1e9; their median is 2, so the
    // limit is 20000.
    let values = [
        1.0,
        2.0,
        f32::NAN,
        2.0,
        -1.5,
        f32::INFINITY,
        2.0,
        0.0,
        19_999.0, // kept
        1e9,
        f32::NEG_INFINITY,
        25_000.0,
    ];
    write_colmap_depth(&path, 4, 3, |x, y| values[(x + 4 * y) as usize]);
    let depth = read_colmap_bin(&path).unwrap();
    let expected = [1.0, 2.0, 0.0, 2.0, 0.0, 0.0, 2.0, 0.0, 19_999.0, 0.0, 0.0, 0.0];
    assert_eq!(depth.values(), expected.as_slice());
    assert_eq!(depth.valid_count(), 5);

    // A map with no positive value reads as all invalid, not as an error.
    write_colmap_depth(&path, 2, 1, |x, _| [f32::NAN, -3.0][x as usize]);
    assert_eq!(read_colmap_bin(&path).unwrap().values(), [0.0, 0.0].as_slice());
}

#[test]
fn colmap_workspace_rescales_intrinsics_to_the_depth_size() {
    let ws = tempfile::tempdir().unwrap();
    let mut model = sample_model();
    model.images.truncate(1);
    write_colmap_text(&ws.path().join("sparse"), &model);
    let depth_path = ws.path().join("stereo/depth_maps/b.jpg.geometric.bin");
    write_colmap_depth(&depth_path, 320, 240, |x, _| 1.0 + x as f32);
    let scene = read_colmap_workspace(ws.path(), ColmapDepthKind::Geometric).unwrap();
    let f = &scene.frames[0];
    assert_eq!(f.image, ws.path().join("images/b.jpg"));
    assert_eq!(f.depth, DepthSource::ColmapBin(depth_path));
    assert_eq!((f.camera.width, f.camera.height), (320, 240));
    assert_eq!(f.camera.intrinsics, Intrinsics::new(250.0, 255.0, 160.0, 120.0).unwrap());
    assert_eq!(f.load_depth().unwrap().get(3, 7), Some(4.0));

    let missing = ws.path().join("stereo/depth_maps/b.jpg.photometric.bin");
    message_naming(
        read_colmap_workspace(ws.path(), ColmapDepthKind::Photometric).unwrap_err(),
        &missing,
        None,
    );
}

// ---- MegaDepth -----------------------------------------------------------------------------

fn write_h5(path: &Path, width: usize, height: usize, value: impl Fn(usize, usize) -> f32) {
    let values: Vec<f32> = (0..width * height).map(|i| value(i % width, i / width)).collect();
    let mut builder = hdf5_pure::FileBuilder::new();
    builder.create_dataset("depth").with_f32_data(&values).with_shape(&[height as u64, width as u64]);
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    builder.write(path).unwrap();
}

#[test]
fn megadepth_dense_folder_with_rescaled_intrinsics() {
    let scene_dir = tempfile::tempdir().unwrap();
    let dense = scene_dir.path().join("dense0");
    let mut model = sample_model();
    model.images.truncate(2);
    write_colmap_binary(&dense.join("sparse"), &model);
    // b.jpg: PINHOLE 640×480 SfM camera, depth 160×120; a.jpg: SIMPLE_PINHOLE 320×240, same size.
    write_h5(&dense.join("depths/b.h5"), 160, 120, |x, y| 2.0 + 0.01 * x as f32 + 0.001 * y as f32);
    write_h5(&dense.join("depths/a.h5"), 320, 240, |_, _| 0.0);
    let scenes = read_megadepth_scene(scene_dir.path()).unwrap();
    assert_eq!(scenes.len(), 1);
    let scene = &scenes[0];
    assert!(scene.name.ends_with("/dense0"), "{}", scene.name);
    let b = scene.frame("b.jpg").unwrap();
    assert_eq!(b.image, dense.join("imgs/b.jpg"));
    assert_eq!(b.depth, DepthSource::MegaDepthH5(dense.join("depths/b.h5")));
    assert_eq!((b.camera.width, b.camera.height), (160, 120));
    assert_eq!(b.camera.intrinsics, Intrinsics::new(125.0, 127.5, 80.0, 60.0).unwrap());
    let depth = b.load_depth().unwrap();
    assert!((depth.get(10, 20).unwrap() - 2.12).abs() < 1e-6);
    let a = scene.frame("a.jpg").unwrap();
    assert_eq!(a.camera.intrinsics, Intrinsics::new(250.0, 250.0, 160.0, 120.0).unwrap());
    assert_eq!(a.load_depth().unwrap().valid_count(), 0);
    assert_eq!(read_megadepth(&dense).unwrap(), *scene);

    std::fs::remove_file(dense.join("depths/a.h5")).unwrap();
    message_naming(read_megadepth(&dense).unwrap_err(), &dense.join("depths/a.h5"), None);
}

#[test]
fn megadepth_ordinal_masks_are_rejected_but_small_metric_maps_are_not() {
    let dir = tempfile::tempdir().unwrap();
    let ordinal = dir.path().join("ordinal.h5");
    write_h5(&ordinal, 64, 48, |x, y| if y < 10 { 0.0 } else { 1.0 + ((x / 20) as f32) });
    let msg = message_naming(read_megadepth_h5(&ordinal).unwrap_err(), &ordinal, None);
    assert!(msg.contains("ordinal"), "{msg}");

    let metric = dir.path().join("metric.h5");
    write_h5(&metric, 64, 48, |x, y| 1.5 + 0.03 * x as f32 + 0.02 * y as f32);
    assert_eq!(read_megadepth_h5(&metric).unwrap().valid_count(), 64 * 48);
    // Tiny whole-number maps, and constant ones, are metric.
    let tiny = dir.path().join("tiny.h5");
    write_h5(&tiny, 4, 3, |x, _| 1.0 + x as f32);
    assert_eq!(read_megadepth_h5(&tiny).unwrap().get(3, 2), Some(4.0));
    write_h5(&tiny, 64, 48, |_, _| 3.0);
    assert_eq!(read_megadepth_h5(&tiny).unwrap().get(3, 2), Some(3.0));
}

#[test]
fn bad_megadepth_files_are_errors_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("x.h5");
    std::fs::write(&path, b"not an hdf5 file at all").unwrap();
    message_naming(read_megadepth_h5(&path).unwrap_err(), &path, None);

    let mut builder = hdf5_pure::FileBuilder::new();
    builder.create_dataset("depth").with_f32_data(&[1.0; 24]).with_shape(&[2, 3, 4]);
    builder.write(&path).unwrap();
    assert!(message_naming(read_megadepth_h5(&path).unwrap_err(), &path, None).contains("shape"));

    let mut builder = hdf5_pure::FileBuilder::new();
    builder.create_dataset("depth").with_i32_data(&[1; 6]).with_shape(&[2, 3]);
    builder.write(&path).unwrap();
    assert!(message_naming(read_megadepth_h5(&path).unwrap_err(), &path, None).contains("float32"));

    let mut builder = hdf5_pure::FileBuilder::new();
    builder.create_dataset("other").with_f32_data(&[1.0; 6]).with_shape(&[2, 3]);
    builder.write(&path).unwrap();
    message_naming(read_megadepth_h5(&path).unwrap_err(), &path, None);
}

// ---- a sparse model alone -----------------------------------------------------------------

/// Four images of two distorted cameras (a radial one and a fisheye): 0 and 1 share points
/// 1–3, 1 and 2 share point 3, image 3 observes nothing.
fn distorted_tracks_model() -> Model {
    let observing = |id: u32, camera_id: u32, name: &str, points: &[u64], z: f64| ColmapImage {
        points2d: points.iter().map(|&p| Point2D { xy: [1.0, 2.0], point3d_id: Some(p) }).collect(),
        ..image(id, camera_id, name, Vector3::zeros(), [0.0, 0.0, z])
    };
    let point = |id: u64, seen: &[u32]| ColmapPoint3D {
        id,
        xyz: [0.1 * id as f64, 0.0, 2.0],
        rgb: [0, 0, 0],
        error: 0.5,
        track: seen.iter().map(|&image_id| TrackElement { image_id, point2d_idx: 0 }).collect(),
    };
    Model {
        cameras: vec![
            camera(1, CameraModel::SimpleRadial, 640, 480, &[500.0, 320.0, 240.0, -0.12]),
            camera(
                2,
                CameraModel::OpenCvFisheye,
                320,
                240,
                &[250.0, 260.0, 160.0, 120.0, 0.1, 0.0, 0.0, 0.0],
            ),
        ],
        images: vec![
            observing(1, 1, "a.jpg", &[1, 2, 3, 4], 0.0),
            observing(2, 2, "b.jpg", &[1, 2, 3], 1.0),
            observing(3, 1, "c.jpg", &[3, 5], 0.5),
            observing(4, 2, "d.jpg", &[], 0.0),
        ],
        points: vec![
            point(1, &[1, 2]),
            point(2, &[1, 2]),
            point(3, &[1, 2, 3]),
            point(4, &[1]),
            point(5, &[3]),
        ],
    }
}

#[test]
fn a_sparse_model_alone_is_a_scene_without_depth_whose_tracks_give_the_sfm_measures() {
    use scenes::ground_truth::{FolderRun, JobOptions, Layout, OverlapConfig, RunMeta, RunOutcome, Silent};
    use scenes::pairs::OverlapMatrix;
    use scenes::readers::{detect_format, open_scene, SceneFormat};
    use scenes::Measure;

    let dir = tempfile::tempdir().unwrap();
    let model = distorted_tracks_model();
    write_colmap_binary(&dir.path().join("sparse/0"), &model);
    assert_eq!(detect_format(dir.path()).unwrap(), SceneFormat::ColmapSparse);
    let scene = open_scene(dir.path(), SceneFormat::Auto).unwrap();
    assert!(scene.is_tracks_only());
    assert!(scene.can_compute(Measure::Sfm) && !scene.can_compute(Measure::Nso));
    let names: Vec<&str> = scene.frames.iter().map(|f| f.name.as_str()).collect();
    assert_eq!(names, ["a.jpg", "b.jpg", "c.jpg", "d.jpg"]);
    // The pinhole part of a distorted camera; no depth to load, said by name.
    assert_eq!(scene.frames[1].camera.intrinsics, Intrinsics::new(250.0, 260.0, 160.0, 120.0).unwrap());
    let error = scene.frames[0].load_depth().unwrap_err().to_string();
    assert!(error.contains("frame a.jpg has no depth map") && error.contains("sfm"), "{error}");

    let run = |measures: Vec<Measure>, conventions, out: &Path| {
        let config = OverlapConfig { measures, ..OverlapConfig::default() };
        FolderRun {
            scene: &scene,
            frames: scene.frames.iter().collect(),
            config,
            options: JobOptions::default(),
            meta: RunMeta::of_scene(dir.path(), &scene),
            out,
            shard: None,
            layout: Layout::Auto,
            crop_grid: None,
            scales: false,
            sfm_conventions: conventions,
        }
        .run(&Silent)
    };
    let out = dir.path().join("gt");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("nso.npy"), b"an earlier run's").unwrap();
    let outcome = run(vec![Measure::Sfm, Measure::SfmScale], geometry::SfmConventions::Nan, &out).unwrap();
    let RunOutcome::Tracks(summary) = outcome else { panic!("a tracks-only run") };
    assert_eq!((summary.frames, summary.pairs_shared), (4, 3));
    assert!(!out.join("nso.npy").exists(), "an earlier run's matrix would contradict this one");

    // Brute force over the model's own observations: |P_i ∩ P_j| / |P_i|.
    let observed: Vec<std::collections::BTreeSet<u64>> = ["a.jpg", "b.jpg", "c.jpg", "d.jpg"]
        .iter()
        .map(|n| {
            let image = model.images.iter().find(|i| i.name == *n).unwrap();
            image.points2d.iter().filter_map(|p| p.point3d_id).collect()
        })
        .collect();
    let (sfm, file) = scenes::pairs::read_measure_matrix(&out, Measure::Sfm).unwrap();
    assert_eq!(file, out.join("sfm.npy"));
    let error = scenes::pairs::read_measure_matrix(&out, Measure::Nso).unwrap_err().to_string();
    assert!(error.contains("sparse model alone has no nso"), "{error}");
    for i in 0..4 {
        for j in 0..4 {
            let shared = observed[i].intersection(&observed[j]).count() as f32;
            let want = shared / observed[i].len() as f32;
            let got = sfm.get(i, j);
            assert!((got.is_nan() && want.is_nan()) || got == want, "{i}→{j}: {got} vs {want}");
        }
    }
    assert!(sfm.get(3, 0).is_nan() && sfm.get(0, 3) == 0.0, "no points: 0/0 is undefined");
    let csv = std::fs::read_to_string(out.join("sfm_pairs.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines[0], "name_a,name_b,shared_points,sfm_ab,sfm_ba,sfm_scale_ab,sfm_scale_ba");
    assert!(lines[1].starts_with("a.jpg,b.jpg,3,0.75,1,") && lines[2].starts_with("a.jpg,c.jpg,1,0.25,0.5,"));
    assert_eq!((lines.len(), &lines[3][..14]), (4, "b.jpg,c.jpg,1,"), "{csv}");

    // D2-Net's −1: the diagonal, the image without points, no shared point for the scale.
    let d2 = dir.path().join("gt-d2net");
    std::fs::create_dir_all(&d2).unwrap();
    run(vec![Measure::Sfm, Measure::SfmScale], geometry::SfmConventions::D2Net, &d2).unwrap();
    let d2_sfm = OverlapMatrix::read(&d2.join("sfm.npy")).unwrap();
    let d2_scale = OverlapMatrix::read(&d2.join("sfm_scale.npy")).unwrap();
    assert_eq!((d2_sfm.get(0, 0), d2_sfm.get(3, 0), d2_sfm.get(0, 1)), (-1.0, -1.0, 0.75));
    assert_eq!((d2_scale.get(0, 2), d2_scale.get(1, 1)), (d2_scale.get(2, 0), -1.0));
    assert_eq!(d2_scale.get(0, 3), -1.0);

    // What a sparse model alone cannot give, refused by name.
    for (measures, conventions, says) in [
        (vec![], geometry::SfmConventions::Nan, "give --measure sfm"),
        (
            vec![Measure::Superglue, Measure::Sfm],
            geometry::SfmConventions::Nan,
            "--measure superglue needs depth maps",
        ),
    ] {
        let error = run(measures, conventions, &out).unwrap_err().to_string();
        assert!(error.contains(says), "{error}");
    }
}
