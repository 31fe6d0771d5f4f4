"""The ecosystem's files: COLMAP models written by pycolmap and read by boxoverlap, and the
LoFTR / D2-Net scene-info files written from boxoverlap's ground truth, loaded as LoFTR loads
them.

Run: `bash scripts/setup-python.sh && .venv/bin/python -m pytest tests/python -q` after
`cargo build --release` (target/release/boxoverlap, or BOXOVERLAP_BIN).
"""

from __future__ import annotations

import json
import os
import pickle
import shlex
import subprocess
from pathlib import Path

import numpy as np
import pytest

import boxoverlap as bo

REPO = Path(__file__).resolve().parents[2]
BINARY = Path(os.environ.get("BOXOVERLAP_BIN", REPO / "target" / "release" / "boxoverlap")).absolute()


def run_cli(*args: str) -> str:
    return subprocess.run([str(BINARY), *args], check=True, capture_output=True, text=True).stdout


# ---- COLMAP: pycolmap writes, boxoverlap reads -----------------------------------------------

try:
    import pycolmap
except ImportError:  # scripts/setup-python.sh installs it
    pycolmap = None
needs_pycolmap = pytest.mark.skipif(pycolmap is None, reason="pycolmap is not installed")

# Cameras boxoverlap uses as pinholes: the pinhole models, and the distortion models of
# COLMAP 4 with their distortion 0 (EUCM: α = 0, any β).
PINHOLE_CAMERAS = [
    ("SIMPLE_PINHOLE", 64, 48, [50.0, 32.5, 24.25]),
    ("PINHOLE", 80, 60, [70.0, 72.5, 40.1, 29.9]),
    ("SIMPLE_RADIAL", 64, 48, [55.0, 31.0, 25.0, 0.0]),
    ("OPENCV", 64, 48, [51.0, 52.0, 33.0, 23.0, 0.0, 0.0, 0.0, 0.0]),
    ("SIMPLE_DIVISION", 64, 48, [45.0, 32.0, 24.0, 0.0]),
    ("DIVISION", 72, 40, [60.0, 61.0, 36.5, 20.5, 0.0]),
    ("EUCM", 64, 48, [48.0, 49.0, 32.0, 24.0, 0.0, 1.3]),
]


def write_colmap_depth(path: Path, depth: np.ndarray) -> None:
    """COLMAP's dense map format as its scripts/python/read_write_dense.py writes it: the
    header `width&height&channels&`, then the values column by column of the W×H×C array in
    Fortran order."""
    path.parent.mkdir(parents=True, exist_ok=True)
    h, w = depth.shape
    with open(path, "wb") as f:
        f.write(f"{w}&{h}&1&".encode())
        np.transpose(depth[:, :, None], (1, 0, 2)).astype("<f4").flatten(order="F").tofile(f)


def reconstruction(cameras, seed: int = 0) -> "pycolmap.Reconstruction":
    """One image per camera, random poses, names in a subfolder, and a 3D point seen by two."""
    rng = np.random.default_rng(seed)
    rec = pycolmap.Reconstruction()
    for cam_id, (model, w, h, params) in enumerate(cameras, start=1):
        rec.add_camera_with_trivial_rig(
            pycolmap.Camera(model=model, width=w, height=h, params=params, camera_id=cam_id))
        q = rng.normal(size=4)
        rotation = pycolmap.Rotation3d(q / np.linalg.norm(q))  # x, y, z, w
        image = pycolmap.Image(name=f"seq/im{cam_id:02d}.png", keypoints=rng.uniform(0, 40, size=(3, 2)),
                               camera_id=cam_id, image_id=10 + cam_id)
        rec.add_image_with_trivial_frame(image, pycolmap.Rigid3d(rotation, rng.normal(size=3)))
    track = pycolmap.Track()
    track.add_element(11, 0)
    track.add_element(12, 2)
    rec.add_point3D(np.array([0.1, 0.2, 3.0]), track, np.array([10, 20, 30], dtype=np.uint8))
    return rec


def workspace(root: Path, rec, binary: bool, depth_size=lambda cam: (cam.width, cam.height)) -> Path:
    """A dense workspace: the model in sparse/, geometric maps of `depth_size` (constant 2,
    one absurd value), photometric maps of the camera's size (constant 3)."""
    (root / "sparse").mkdir(parents=True)
    (rec.write_binary if binary else rec.write_text)(str(root / "sparse"))
    for image in rec.images.values():
        w, h = depth_size(image.camera)
        geometric = np.full((h, w), 2.0, dtype=np.float32)
        geometric[0, 0] = 1e30
        write_colmap_depth(root / "stereo" / "depth_maps" / f"{image.name}.geometric.bin", geometric)
        photometric = np.full((image.camera.height, image.camera.width), 3.0, dtype=np.float32)
        write_colmap_depth(root / "stereo" / "depth_maps" / f"{image.name}.photometric.bin", photometric)
    return root


@needs_pycolmap
@pytest.mark.parametrize("binary", [False, True], ids=["text", "binary"])
def test_pycolmap_models_read_back(tmp_path: Path, binary: bool) -> None:
    rec = reconstruction(PINHOLE_CAMERAS)
    # The first camera's depth maps are half its size: K is rescaled as COLMAP rescales it.
    half = lambda cam: (cam.width // 2, cam.height // 2) if cam.camera_id == 1 else (cam.width, cam.height)
    ws = workspace(tmp_path / "ws", rec, binary, half)
    assert {p.name for p in (ws / "sparse").iterdir()} >= {"cameras" + (".bin" if binary else ".txt")}
    scene = bo.open_scene(ws, format="colmap")
    assert scene.units == "arbitrary"
    images = sorted(rec.images.values(), key=lambda im: im.name)
    assert scene.names == [im.name for im in images]
    for frame, image in zip(scene.frames, images):
        camera = pycolmap.Camera(image.camera.todict())
        if camera.camera_id == 1:
            camera.rescale(new_width=camera.width // 2, new_height=camera.height // 2)
        assert frame.size == (camera.width, camera.height), camera.model_name
        np.testing.assert_allclose(frame.K, camera.calibration_matrix(), rtol=0, atol=1e-9)
        world_from_camera = image.cam_from_world().inverse().matrix()
        np.testing.assert_allclose(frame.pose[:3], world_from_camera, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(frame.pose[3], [0, 0, 0, 1])
        assert Path(frame.image) == ws / "images" / image.name

        # K is COLMAP's own projection of these cameras (pixel centres at +0.5 alike).
        rng = np.random.default_rng(camera.camera_id)
        points = np.column_stack([rng.uniform(-0.5, 0.5, (20, 2)), rng.uniform(1, 3, 20)])
        projected = (points / points[:, 2:]) @ frame.K.T
        np.testing.assert_allclose(camera.img_from_cam(points), projected[:, :2], rtol=0, atol=1e-9)

        # Absurd depth (1e30 against a median of 2) reads as invalid.
        depth = frame.depth()
        assert depth[0, 0] == 0 and np.all(depth.ravel()[1:] == 2.0)

    photometric = bo.open_scene(ws, format="colmap", depth_maps="photometric")
    assert photometric[0].size == (images[0].camera.width, images[0].camera.height)
    assert np.all(photometric[0].depth() == 3.0)
    with pytest.raises(ValueError, match="depth maps"):
        bo.open_scene(ws, format="colmap", depth_maps="stereo")


@needs_pycolmap
@pytest.mark.parametrize("binary", [False, True], ids=["text", "binary"])
@pytest.mark.parametrize("model,params,why", [
    ("FISHEYE", [50.0, 50.0, 32.0, 24.0], "fisheye"),
    ("SIMPLE_FISHEYE", [50.0, 32.0, 24.0], "fisheye"),
    ("EQUIRECTANGULAR", [64.0, 48.0], "spherical"),
    ("DIVISION", [50.0, 50.0, 32.0, 24.0, -0.2], "non-zero distortion"),
    ("EUCM", [50.0, 50.0, 32.0, 24.0, 0.6, 1.1], "non-zero distortion"),
])
def test_cameras_that_are_not_pinholes_are_refused_by_name(tmp_path: Path, binary: bool, model: str,
                                                           params: list, why: str) -> None:
    rec = reconstruction([PINHOLE_CAMERAS[0], (model, 64, 48, params)])
    ws = workspace(tmp_path / "ws", rec, binary)
    cameras = "cameras.bin" if binary else "cameras.txt"
    with pytest.raises(ValueError) as error:
        bo.open_scene(ws, format="colmap")
    message = str(error.value)
    assert cameras in message and f"camera 2 uses the {model} model" in message and why in message, message


# ---- LoFTR / D2-Net scene info --------------------------------------------------------------


@pytest.fixture(scope="module")
def synth_overlap(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A synthetic room with zoom views (50 frames: one block) and its `overlap` outputs."""
    root = tmp_path_factory.mktemp("scene-info")
    scene, gt = root / "room", root / "gt"
    run_cli("synth", "--out", str(scene), "--frames", "50", "--width", "64", "--height", "48",
            "--supersampling", "1", "--seed", "5")
    run_cli("overlap", str(scene), "--out", str(gt))
    return scene, gt


def loftr_pairs(path: Path, min_overlap_score: float):
    """What LoFTR's MegaDepthDataset (src/datasets/megadepth.py) does with a scene-info file:
    the same calls on the same objects, up to its per-pair data (torch left out)."""
    scene_info = np.load(path, allow_pickle=True)
    pair_infos = scene_info["pair_infos"].copy()
    del scene_info["pair_infos"]
    pair_infos = [pair_info for pair_info in pair_infos if pair_info[1] > min_overlap_score]
    out = []
    for pair_info in pair_infos:
        (idx0, idx1), overlap_score, central_matches = pair_info
        K_0 = np.array(scene_info["intrinsics"][idx0].copy(), dtype=np.float32).reshape(3, 3)
        K_1 = np.array(scene_info["intrinsics"][idx1].copy(), dtype=np.float32).reshape(3, 3)
        T0 = scene_info["poses"][idx0]
        T1 = scene_info["poses"][idx1]
        T_0to1 = np.matmul(T1, np.linalg.inv(T0))[:4, :4]
        out.append(dict(idx=(idx0, idx1), score=overlap_score, central=central_matches, K0=K_0, K1=K_1,
                        T_0to1=T_0to1, image0=scene_info["image_paths"][idx0],
                        depth1=scene_info["depth_paths"][idx1]))
    return scene_info, out


def central_match_brute_force(fi, fj, tolerance: float = 0.025) -> np.ndarray:
    """The central match by brute force in NumPy: every valid pixel of i moved into j, the
    agreeing one nearest i's image centre (ties in row-major order)."""
    depth_i, depth_j = fi.depth().astype(np.float64), fj.depth().astype(np.float64)
    (h, w), (hj, wj) = depth_i.shape, depth_j.shape
    v, u = np.mgrid[0:h, 0:w]
    u, v, z = u.ravel() + 0.5, v.ravel() + 0.5, depth_i.ravel()
    cam_i = np.stack([(u - fi.K[0, 2]) / fi.K[0, 0] * z, (v - fi.K[1, 2]) / fi.K[1, 1] * z, z], axis=1)
    j_from_i = np.linalg.inv(fj.pose) @ fi.pose
    cam_j = cam_i @ j_from_i[:3, :3].T + j_from_i[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        xj = fj.K[0, 0] * cam_j[:, 0] / cam_j[:, 2] + fj.K[0, 2]
        yj = fj.K[1, 1] * cam_j[:, 1] / cam_j[:, 2] + fj.K[1, 2]
        inside = (z > 0) & np.isfinite(z) & (cam_j[:, 2] > 0) & (xj >= 0) & (xj < wj) & (yj >= 0) & (yj < hj)
    agrees = np.zeros(len(z), dtype=bool)
    seen = depth_j[np.floor(yj[inside]).astype(int), np.floor(xj[inside]).astype(int)]
    agrees[inside] = np.isfinite(seen) & (np.abs(seen - cam_j[inside, 2]) <= tolerance * cam_j[inside, 2])
    if not agrees.any():
        return np.full(4, np.nan)
    distance = (u - w / 2) ** 2 + (v - h / 2) ** 2
    k = np.flatnonzero(agrees)[np.argmin(distance[agrees])]
    return np.array([u[k], v[k], xj[k], yj[k]])


def test_scene_info_is_loftr_loadable_and_holds_the_ground_truth(tmp_path: Path, synth_overlap) -> None:
    scene_dir, gt = synth_overlap
    scene = bo.open_scene(scene_dir)
    path = tmp_path / "room.npz"
    written = bo.write_scene_info(path, scene, gt, min_overlap=0.2, max_overlap=0.9)

    names = (gt / "nso.names.txt").read_text().split()
    nso = np.load(gt / "nso.npy").astype(np.float64)
    n = len(names)
    frames = [scene[name] for name in names]

    # As LoFTR loads it: a dict (LoFTR deletes a key from it), its pairs, K, relative poses.
    scene_info, pairs = loftr_pairs(path, 0.0)
    assert isinstance(scene_info, dict)
    assert {"image_paths", "depth_paths", "intrinsics", "poses", "overlap_matrix", "scale_ratio_matrix"} <= set(scene_info)
    for p in pairs:
        i, j = p["idx"]
        assert i < j
        np.testing.assert_allclose(p["K0"], frames[i].K.astype(np.float32))
        np.testing.assert_allclose(p["K1"], frames[j].K.astype(np.float32))
        # T_0to1 maps camera-0 coordinates to camera-1's: pose_j⁻¹ · pose_i in our convention.
        np.testing.assert_allclose(p["T_0to1"], np.linalg.inv(frames[j].pose) @ frames[i].pose, atol=1e-9)
        assert Path(scene.root) / p["image0"] == Path(frames[i].image)
        assert Path(scene.root) / p["depth1"] == Path(frames[j].depth_path)
        assert p["score"] == pytest.approx(min(nso[i, j], nso[j, i]), abs=0)

    # The overlap filter is exact: pair_infos lists every i < j scored in [0.2, 0.9], and only those.
    both = np.minimum(nso, nso.T)
    expected = {(i, j) for i in range(n) for j in range(i + 1, n) if 0.2 <= both[i, j] <= 0.9}
    assert {p["idx"] for p in pairs} == expected and len(pairs) == len(expected) > 5
    assert len(loftr_pairs(path, 0.5)[1]) == sum(both[i, j] > 0.5 for i, j in expected)

    # overlap_matrix is D2-Net's direction, NSO(i→j), with its −1 on the diagonal.
    m = scene_info["overlap_matrix"]
    assert m.dtype == np.float64 and m.shape == (n, n)
    off = ~np.eye(n, dtype=bool)
    np.testing.assert_array_equal(m[off], nso[off])
    assert np.all(np.diag(m) == -1)

    # scale_ratio_matrix: max(s, 1/s) of the geometric scale, symmetric; −1 where nothing is shared.
    ratio = scene_info["scale_ratio_matrix"]
    np.testing.assert_array_equal(ratio, ratio.T)
    shared = (both > 0) & off
    assert np.all(ratio[~shared] == -1)
    # Undefined (−1) also where the sampled points of a slight overlap share none.
    defined = ratio[shared] >= 1
    assert np.all(defined | (ratio[shared] == -1)) and defined.mean() > 0.8
    upper = np.argwhere(np.triu(shared, 1))
    scales = bo.surface_scales(scene, [(names[i], names[j]) for i, j in upper])
    np.testing.assert_array_equal(ratio[upper[:, 0], upper[:, 1]],
                                  np.where(np.isnan(scales), -1, np.maximum(scales, 1 / scales)))
    # Independently: a zoom-in view against its parent reads the renderer's zoom.
    meta = json.loads((scene_dir / "synth.json").read_text())
    zooms = [f for f in meta["frames"] if f["kind"] == "zoom_in" and f.get("parent", n) < n]
    assert zooms
    for z in zooms:
        r = ratio[names.index(meta["frames"][z["parent"]]["name"]), names.index(z["name"])]
        assert r == pytest.approx(z["zoom"], rel=0.2), z

    # Central matches: inside both images, and the two pixels' depths give one 3D point.
    for p in pairs:
        i, j = p["idx"]
        x_i, y_i, x_j, y_j = p["central"]
        points = []
        for f, x, y in ((frames[i], x_i, y_i), (frames[j], x_j, y_j)):
            w, h = f.size
            assert 0 <= x < w and 0 <= y < h
            z = f.depth()[int(y), int(x)]
            assert z > 0
            camera = np.array([(x - f.K[0, 2]) / f.K[0, 0] * z, (y - f.K[1, 2]) / f.K[1, 1] * z, z])
            points.append(f.pose[:3, :3] @ camera + f.pose[:3, 3])
        # Within the depth tolerance plus one pixel's footprint of j at that depth.
        z = frames[j].depth()[int(y_j), int(x_j)]
        assert np.linalg.norm(points[0] - points[1]) <= 0.03 * z + 2 * z / frames[j].K[0, 0]
    # And it is the agreeing pixel nearest i's centre, as a brute-force search finds it.
    for p in pairs[:: max(1, len(pairs) // 25)]:
        i, j = p["idx"]
        np.testing.assert_allclose(p["central"], central_match_brute_force(frames[i], frames[j]), atol=1e-6)

    # read_scene_info gives back what was written.
    read = bo.read_scene_info(path)
    assert read.image_paths == written.image_paths == [os.path.relpath(f.image, scene.root) for f in frames]
    for i in range(n):
        np.testing.assert_allclose(read.world_from_camera(i), frames[i].pose, atol=1e-12)
    assert [(q[0], q[1]) for q in read.pair_infos] == [(p["idx"], p["score"]) for p in pairs]
    np.testing.assert_array_equal(read.overlap_matrix, m)


def test_reads_existing_loftr_and_d2net_files(tmp_path: Path) -> None:
    """Files laid out as LoFTR's assets (a pickled dict, None for skipped images, pair_infos
    a list, no matrices) and as D2-Net's preprocess_scene.py writes them (np.savez)."""
    K = np.array([[1750.01, 0, 800.0], [0, 1749.62, 599.5], [0, 0, 1]])
    angle = 0.3
    pose = np.eye(4)
    pose[:3, :3] = [[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]]
    pose[:3, 3] = [-5.9, -2.2, -5.1]

    def objects(values):
        out = np.empty(len(values), dtype=object)
        out[:] = values
        return out

    loftr = {
        "image_paths": objects(["Undistorted_SfM/0015/images/a.jpg", None, "Undistorted_SfM/0015/images/c.jpg"]),
        "depth_paths": objects(["phoenix/S6/zl548/MegaDepth_v1/0015/dense0/depths/a.h5", None,
                                "phoenix/S6/zl548/MegaDepth_v1/0015/dense0/depths/c.h5"]),
        "intrinsics": objects([K, None, K]),
        "poses": objects([pose, None, np.eye(4)]),
        "pair_infos": [(np.array([0, 2]), np.float64(0.2326), np.array([873.151, 502.523, 824.958, 573.615]))],
    }
    path = tmp_path / "0015_0.1_0.3.npz"
    with open(path, "wb") as f:
        pickle.dump(loftr, f, protocol=4)
    info = bo.read_scene_info(path)
    assert len(info) == 3 and info.image_paths[1] is None and info.intrinsics[1] is None
    np.testing.assert_array_equal(info.intrinsics[0], K)
    np.testing.assert_allclose(info.world_from_camera(0) @ pose, np.eye(4), atol=1e-12)
    assert info.pair_infos[0][:2] == ((0, 2), 0.2326)
    assert info.overlap_matrix is None and info.scale_ratio_matrix is None

    d2net = tmp_path / "0015.npz"
    overlap = np.array([[-1, 0.5, 0.1], [0.4, -1, 0], [0.2, 0, -1]])
    np.savez(d2net, image_paths=loftr["image_paths"], depth_paths=loftr["depth_paths"],
             intrinsics=loftr["intrinsics"], poses=loftr["poses"], overlap_matrix=overlap,
             scale_ratio_matrix=np.where(overlap > 0, 1.5, -1.0))
    info = bo.read_scene_info(d2net)
    np.testing.assert_array_equal(info.overlap_matrix, overlap)
    assert info.pair_infos is None and info.poses[1] is None

    # Bad files are refused naming the file and the key.
    broken = dict(loftr, poses=objects([pose, None]))
    with open(path, "wb") as f:
        pickle.dump(broken, f, protocol=4)
    with pytest.raises(ValueError, match=f"{path.name}.*poses has 2 entries for 3 images"):
        bo.read_scene_info(path)
    broken = dict(loftr, pair_infos=[(np.array([0, 7]), 0.5, np.zeros(4))])
    with open(path, "wb") as f:
        pickle.dump(broken, f, protocol=4)
    with pytest.raises(ValueError, match=r"pair_infos\[0\] names image 7 of 3"):
        bo.read_scene_info(path)


class CreatesAFile:
    """Unpickling this runs a shell command that creates `path`."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __reduce__(self):
        return (os.system, (f"touch {shlex.quote(str(self.path))}",))


def test_scene_info_pickles_that_call_functions_are_refused(tmp_path: Path) -> None:
    """Only NumPy's arrays, dtypes and scalars are unpickled, from a pickled dict and from an
    npz archive's object arrays alike; trust_pickle=True opts into full unpickling."""
    marker = tmp_path / "ran"
    paths = np.empty(2, dtype=object)
    paths[:] = ["a.jpg", CreatesAFile(marker)]
    K = np.eye(3)
    info = {"image_paths": paths, "depth_paths": paths, "intrinsics": [K, K], "poses": [np.eye(4)] * 2}
    pickled = tmp_path / "0015_0.1_0.3.npz"
    with open(pickled, "wb") as f:
        pickle.dump(info, f, protocol=4)
    archive = tmp_path / "0015.npz"
    np.savez(archive, **info)
    for path in (pickled, archive):
        with pytest.raises(ValueError, match=rf"{path.name}.*posix\.system.*trust_pickle=True"):
            bo.read_scene_info(path)
        assert not marker.exists(), path
    bo.read_scene_info(archive, trust_pickle=True)
    assert marker.exists()


# ---- hloc poses from `boxoverlap localize` ----------------------------------------------------


def test_localize_writes_hloc_poses_that_match_its_estimates(tmp_path: Path) -> None:
    from scipy.spatial.transform import Rotation

    scene = tmp_path / "room"
    run_cli("synth", "--out", str(scene), "--frames", "50", "--width", "160", "--height", "120",
            "--supersampling", "1", "--seed", "2")
    out = tmp_path / "loc"
    run_cli("localize", str(scene), "--split-block", "5", "--baselines", "time,random", "--k", "1,2",
            "--refine", "--out", str(out))
    files = sorted(p.name for p in (out / "poses").iterdir())
    assert files == ["random_k1.txt", "random_k1_refined.txt", "random_k2.txt", "random_k2_refined.txt",
                     "time_k1.txt", "time_k1_refined.txt", "time_k2.txt", "time_k2_refined.txt"]
    opened = bo.open_scene(scene)
    root = Path(opened.root)
    with open(out / "queries.csv") as f:
        import csv
        rows = list(csv.DictReader(f))
    checked = 0
    for name in files:
        stem = name[: -len(".txt")]
        method, k = stem.split("_")[:2]
        refined = stem.endswith("_refined")
        expected = {r["query"]: r for r in rows if r["method"] == method and r["k"] == k[1:]
                    and r["refined"] == str(refined).lower() and r["qw"]}
        lines = (out / "poses" / name).read_text().splitlines()
        assert len(lines) == len(expected)  # one line per localized query, none for failures
        for line in lines:
            # hloc's own parsing (hloc/pipelines/Cambridge/utils.py: evaluate).
            data = line.split()
            image = data[0]
            q, t = np.split(np.array(data[1:], float), [4])
            frame = opened[Path(image).name.split(".")[0]]
            assert root / image == Path(frame.image)
            r = expected[frame.name]
            # queries.csv: the estimate's world_from_camera rotation (w x y z) and centre.
            world_from_camera = Rotation.from_quat([float(r[c]) for c in ("qx", "qy", "qz", "qw")])
            centre = np.array([float(r[c]) for c in ("centre_x", "centre_y", "centre_z")])
            # hloc: camera_from_world, scalar first.
            camera_from_world = Rotation.from_quat(np.roll(q, -1))
            assert q[0] >= 0 and abs(np.linalg.norm(q) - 1) < 1e-12
            np.testing.assert_allclose(camera_from_world.as_matrix(), world_from_camera.inv().as_matrix(), atol=2e-6)
            np.testing.assert_allclose(t, -camera_from_world.apply(centre), atol=2e-5)
            # And the camera centre −Rᵀt is the one in queries.csv, as hloc's evaluation computes it.
            np.testing.assert_allclose(-camera_from_world.as_matrix().T @ t, centre, atol=2e-6)
            checked += 1
    assert checked >= 10
