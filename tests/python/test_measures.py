"""The overlap measures on request (`overlap --measure`, `overlap_matrix(measure=…)`) against
NumPy implementations written here from their sources' definitions, on real redkitchen and
TUM fr1 frames; and the CLI's outputs against the Python package's job.

The sources (docs/src/overlap-measures.md): SuperGlue's score as mkhorr/supergluetraining
`scripts/compute_overlap_scores.py` computes it (every 10th pixel, |z − D| / D ≤ 0.1,
divided by all sampled pixels); MapAnything's `covisibility.py` (|z − D| < 0.1 + ln 2 · 0.1 +
0.005 z, z > 0.04, an invalid target depth read as 0, all pixels in the denominator).
"""

from __future__ import annotations

import csv
import math
import os
import subprocess
from pathlib import Path
from typing import Optional

import numpy as np
import pytest

import boxoverlap as bo

REPO = Path(__file__).resolve().parents[2]
BINARY = Path(os.environ.get("BOXOVERLAP_BIN", REPO / "target" / "release" / "boxoverlap")).absolute()
DATA = (REPO / ".." / "shared" / "data").resolve()


def mapanything_resize(depth: np.ndarray, K: np.ndarray, long_side: int) -> tuple[np.ndarray, np.ndarray]:
    """MapAnything's resize before its covisibility (covis_utils.py:78-94, ops.py:410-436): the
    long side to `long_side`, the short side int(short·long_side/long); PyTorch's nearest
    interpolation (output i reads input min(floor(i·(in/out)), in−1), in float32); fx, cx
    scaled by W'/W and fy, cy by H'/H with pixel centres at integers (K here has them at +0.5)."""
    h, w = depth.shape
    out_h, out_w = (long_side, int(w * long_side / h)) if h > w else (int(h * long_side / w), long_side)

    def nearest(size: int, out: int) -> np.ndarray:
        index = np.floor(np.arange(out, dtype=np.float32) * np.float32(size / out))
        return np.minimum(index.astype(np.int64), size - 1)

    small = depth[nearest(h, out_h)][:, nearest(w, out_w)]
    sx, sy = out_w / w, out_h / h
    scaled = K.astype(np.float64).copy()
    scaled[0, 0], scaled[1, 1] = K[0, 0] * sx, K[1, 1] * sy
    scaled[0, 2], scaled[1, 2] = (K[0, 2] - 0.5) * sx + 0.5, (K[1, 2] - 0.5) * sy + 0.5
    return small, scaled


def covisibility(src: bo.Frame, dst: bo.Frame, *, stride: int, test: str, min_depth: float,
                 invalid_as_zero: bool, denominator: str, resize: Optional[int] = None,
                 tolerance: float = 0.10, threshold: float = 0.1, temperature: float = 0.1) -> float:
    """Share of src's pixels on the stride grid that land in dst, in front of it, and agree
    with dst's depth at the landing pixel (pixel centres at +0.5, as the library's K); both
    depth maps resized as MapAnything resizes them first when `resize` is given. The relative
    test's `tolerance`; the absolute test's `threshold` and `temperature` (MapAnything's)."""
    depth, K = src.depth().astype(np.float64), src.K
    target, Kd = dst.depth().astype(np.float64), dst.K
    if resize:
        depth, K = mapanything_resize(depth, K, resize)
        target, Kd = mapanything_resize(target, Kd, resize)
    h, w = depth.shape
    rows, cols = h // stride, w // stride
    v, u = np.mgrid[0:rows, 0:cols] * stride
    d = depth[v, u]
    valid = np.isfinite(d) & (d > 0)
    x = (u[valid] + 0.5 - K[0, 2]) / K[0, 0] * d[valid]
    y = (v[valid] + 0.5 - K[1, 2]) / K[1, 1] * d[valid]
    world = np.stack([x, y, d[valid]], axis=1) @ src.pose[:3, :3].T + src.pose[:3, 3]
    in_dst = (world - dst.pose[:3, 3]) @ dst.pose[:3, :3]  # Rᵀ(p − t), row-wise
    z = in_dst[:, 2]
    front = z > min_depth
    with np.errstate(divide="ignore", invalid="ignore"):
        px = Kd[0, 0] * in_dst[:, 0] / z + Kd[0, 2]
        py = Kd[1, 1] * in_dst[:, 1] / z + Kd[1, 2]
    dh, dw = target.shape
    inside = front & (px >= 0) & (px < dw) & (py >= 0) & (py < dh)
    D = np.full(z.shape, np.nan)
    D[inside] = target[py[inside].astype(int), px[inside].astype(int)]
    target_valid = np.isfinite(D) & (D > 0)
    if invalid_as_zero:
        D = np.where(target_valid, D, 0.0)
        usable = inside
    else:
        usable = inside & target_valid
    with np.errstate(divide="ignore", invalid="ignore"):
        if test == "relative":
            agree = np.abs(z - D) / D <= tolerance
        else:
            agree = np.abs(z - D) < threshold + math.log(2.0) * temperature + 0.005 * z
    covisible = int(np.count_nonzero(usable & agree))
    total = int(np.count_nonzero(valid)) if denominator == "valid" else rows * cols
    return 0.0 if total == 0 else min(covisible / total, 1.0)


MEASURES = {
    "reprojection": dict(stride=1, test="relative", min_depth=1e-9, invalid_as_zero=False, denominator="valid"),
    "superglue": dict(stride=10, test="relative", min_depth=1e-9, invalid_as_zero=False, denominator="all"),
    "mapanything": dict(stride=1, test="absolute", min_depth=0.04, invalid_as_zero=True, denominator="all"),
    "mapanything-224": dict(stride=1, test="absolute", min_depth=0.04, invalid_as_zero=True, denominator="all",
                            resize=224),
    "loftr": dict(stride=10, test="relative", tolerance=0.15, min_depth=1e-9, invalid_as_zero=False,
                  denominator="all"),
    "mapanything-mvs": dict(stride=1, test="absolute", threshold=0.5, temperature=0.5, min_depth=0.04,
                            invalid_as_zero=True, denominator="all", resize=224),
}


@pytest.mark.parametrize("place,frames", [
    ("7scenes-redkitchen", ["frame-000100", "frame-000101", "frame-000130", "frame-000420"]),
    ("tum-fr1-xyz", ["frame-000100", "frame-000102", "frame-000180", "frame-000300"]),
])
def test_each_measure_is_its_numpy_definition_on_real_frames(place: str, frames: list[str]) -> None:
    scene = bo.open_scene(DATA / place)
    for measure, definition in MEASURES.items():
        names, values, frustum = bo.overlap_matrix(scene, frames=frames, measure=measure, progress=False)
        assert names == frames
        seen = []
        for i, a in enumerate(frames):
            for j, b in enumerate(frames):
                if i == j:
                    assert values[i, j] == 1.0
                    continue
                want = covisibility(scene[a], scene[b], **definition)
                assert abs(values[i, j] - want) < 1e-4, f"{place} {measure} {a}→{b}: {values[i, j]} vs {want}"
                seen.append(want)
        # Neighbours overlap, far frames less: the pairs test more than zeros.
        assert max(seen) > 0.5 and min(seen) < max(seen) - 0.2, f"{place} {measure}: {seen}"
        # The measure on request leaves the frustum overlap as it is.
        _, nso, frustum_alone = bo.overlap_matrix(scene, frames=frames, progress=False)
        np.testing.assert_array_equal(frustum, frustum_alone)


def test_the_cli_writes_each_measure_as_the_package_computes_it(tmp_path: Path) -> None:
    scene_dir = tmp_path / "room"
    subprocess.run([str(BINARY), "synth", "--out", str(scene_dir), "--frames", "8", "--width", "96",
                    "--height", "72", "--supersampling", "1", "--seed", "5"], check=True, capture_output=True)
    out = tmp_path / "gt"
    subprocess.run([str(BINARY), "overlap", str(scene_dir), "--out", str(out), "--measure", "all"],
                   check=True, capture_output=True)
    scene = bo.open_scene(scene_dir)
    with open(out / "pairs.csv") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
        header = reader.fieldnames or []
    assert header[-12:] == ["reprojection_ab", "reprojection_ba", "superglue_ab", "superglue_ba",
                            "mapanything_ab", "mapanything_ba", "mapanything_224_ab", "mapanything_224_ba",
                            "loftr_ab", "loftr_ba", "mapanything_mvs_ab", "mapanything_mvs_ba"]
    for measure in MEASURES:
        names, values, _ = bo.overlap_matrix(scene, measure=measure, progress=False)
        column = measure.replace("-", "_")
        assert names == (out / f"{column}.names.txt").read_text().split()
        np.testing.assert_array_equal(values, np.load(out / f"{column}.npy"))
        index = {n: i for i, n in enumerate(names)}
        for row in rows:
            i, j = index[row["name_a"]], index[row["name_b"]]
            assert abs(values[i, j] - float(row[f"{column}_ab"])) < 1e-6
            assert abs(values[j, i] - float(row[f"{column}_ba"])) < 1e-6
    # NSO is what a job without the measures writes.
    plain = tmp_path / "plain"
    subprocess.run([str(BINARY), "overlap", str(scene_dir), "--out", str(plain)], check=True, capture_output=True)
    np.testing.assert_array_equal(np.load(out / "nso.npy"), np.load(plain / "nso.npy"))
    bad = subprocess.run([str(BINARY), "overlap", str(scene_dir), "--out", str(tmp_path / "x"), "--measure",
                          "covis"], capture_output=True, text=True)
    assert bad.returncode == 2 and "covis" in bad.stderr and "superglue" in bad.stderr, bad.stderr
    with pytest.raises(ValueError, match="unknown overlap measure"):
        bo.overlap_matrix(scene, measure="covis", progress=False)


def add_point(rec, seen: list, used: dict, xyz) -> None:
    """A 3D point at `xyz` observed by the images `seen` (each image's next 2D point)."""
    import pycolmap

    track = pycolmap.Track()
    for i in seen:
        track.add_element(i, used[i])
        used[i] += 1
    rec.add_point3D(xyz, track, np.array([1, 2, 3], dtype=np.uint8))


def test_sfm_is_the_shared_share_of_pycolmaps_own_tracks(tmp_path: Path) -> None:
    """D2-Net's overlap |P_i ∩ P_j| / |P_i| from a COLMAP model that pycolmap writes, against
    the 3D point ids of each image's 2D points as pycolmap lists them."""
    import pycolmap

    from test_formats import workspace

    rng = np.random.default_rng(7)
    rec = pycolmap.Reconstruction()
    rec.add_camera_with_trivial_rig(
        pycolmap.Camera(model="PINHOLE", width=64, height=48, params=[60.0, 61.0, 32.0, 24.0], camera_id=1))
    images, keypoints = [11, 12, 13, 14, 15], 130
    for k, image_id in enumerate(images):
        image = pycolmap.Image(name=f"im{k}.png", keypoints=rng.uniform(0, 40, size=(keypoints, 2)),
                               camera_id=1, image_id=image_id)
        rec.add_image_with_trivial_frame(
            image, pycolmap.Rigid3d(pycolmap.Rotation3d(np.array([0.0, 0.0, 0.0, 1.0])), [0.1 * k, 0.0, 0.0]))
    used = {i: 0 for i in images}
    for _ in range(120):
        # Later images see fewer points: the overlaps are asymmetric.
        seen = [i for n, i in enumerate(images) if rng.uniform() < 0.8 - 0.12 * n]
        if seen:
            add_point(rec, seen, used, rng.uniform(-1, 1, 3) + [0, 0, 4])
    ws = workspace(tmp_path / "ws", rec, binary=True)
    observed = {}
    for image in rec.images.values():
        observed[image.name] = {p.point3D_id for p in image.points2D if p.has_point3D()}
    scene = bo.open_scene(ws, format="colmap")
    names, sfm, _ = bo.overlap_matrix(scene, measure="sfm", progress=False)
    asymmetric = 0
    for i, a in enumerate(names):
        for j, b in enumerate(names):
            want = len(observed[a] & observed[b]) / len(observed[a])
            assert abs(sfm[i, j] - want) < 1e-6, f"{a}→{b}: {sfm[i, j]} vs {want}"
            asymmetric += int(abs(sfm[i, j] - sfm[j, i]) > 0.05)
    assert asymmetric > 4, sfm
    out = tmp_path / "gt"
    run = subprocess.run([str(BINARY), "overlap", str(ws), "--format", "colmap", "--out", str(out),
                          "--measure", "sfm"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    np.testing.assert_array_equal(np.load(out / "sfm.npy"), sfm)


def d2net_scale_ratio(rec) -> tuple[list[str], np.ndarray]:
    """D2-Net's `scale_ratio_matrix` (mihaidusmanu/d2-net megadepth_utils/preprocess_scene.py
    :145-152, :189-193, :222-228) from pycolmap's own reconstruction: each observed point's
    depth z in the image's camera (cam_from_world) over the camera's mean focal length
    (fx + fy)/2, then for each pair the smallest max(nd_i/nd_j, nd_j/nd_i) over the points
    both observe; NaN (D2-Net: −1) where they share none, points at z ≤ 0 left out."""
    images = sorted(rec.images.values(), key=lambda im: im.name)
    normalised = []
    for image in images:
        camera = rec.cameras[image.camera_id]
        focal = (camera.focal_length_x + camera.focal_length_y) / 2
        cam_from_world = image.cam_from_world().matrix()
        depths = {}
        for p in image.points2D:
            if p.has_point3D():
                z = cam_from_world[2, :3] @ rec.points3D[p.point3D_id].xyz + cam_from_world[2, 3]
                if z > 0:
                    depths[p.point3D_id] = z / focal
        normalised.append(depths)
    n = len(images)
    scale = np.full((n, n), np.nan)
    for i in range(n):
        for j in range(n):
            shared = normalised[i].keys() & normalised[j].keys()
            if shared:
                ratios = [normalised[i][p] / normalised[j][p] for p in shared]
                scale[i, j] = min(max(r, 1 / r) for r in ratios)
    return [im.name for im in images], scale


def test_sfm_scale_is_d2nets_scale_ratio_of_pycolmaps_own_model(tmp_path: Path) -> None:
    """`sfm-scale` from a COLMAP model that pycolmap writes (two cameras of other focal
    lengths, poses turned and moved in depth), against D2-Net's ratio computed here from the
    reconstruction's points, poses and cameras; the package's job and the CLI's files."""
    import pycolmap

    from test_formats import workspace

    rng = np.random.default_rng(11)
    rec = pycolmap.Reconstruction()
    rec.add_camera_with_trivial_rig(
        pycolmap.Camera(model="PINHOLE", width=64, height=48, params=[60.0, 61.0, 32.0, 24.0], camera_id=1))
    rec.add_camera_with_trivial_rig(
        pycolmap.Camera(model="PINHOLE", width=64, height=48, params=[95.0, 88.0, 32.0, 24.0], camera_id=2))
    images, keypoints = [21, 22, 23, 24, 25, 26], 150
    for k, image_id in enumerate(images):
        image = pycolmap.Image(name=f"im{k}.png", keypoints=rng.uniform(0, 40, size=(keypoints, 2)),
                               camera_id=1 + k % 2, image_id=image_id)
        angle = 0.08 * (k - 2)  # about y: (x, y, z, w)
        rotation = pycolmap.Rotation3d(np.array([0.0, math.sin(angle / 2), 0.0, math.cos(angle / 2)]))
        rec.add_image_with_trivial_frame(image, pycolmap.Rigid3d(rotation, [0.1 * k, -0.05 * k, 0.7 * k]))
    used = {i: 0 for i in images}
    for _ in range(130):
        seen = [i for i in images if rng.uniform() < 0.55]
        if images[0] in seen and images[-1] in seen:
            seen.remove(images[-1])  # the first and the last image share no point
        if seen:
            add_point(rec, seen, used, rng.uniform(-1, 1, 3) + [0, 0, 4])
    want_names, want = d2net_scale_ratio(rec)
    ws = workspace(tmp_path / "ws", rec, binary=True)
    scene = bo.open_scene(ws, format="colmap")
    names, scale, _ = bo.overlap_matrix(scene, measure="sfm-scale", progress=False)
    assert names == want_names
    assert scale.dtype == np.float32
    np.testing.assert_allclose(scale, want, rtol=0, atol=1e-6, equal_nan=True)
    off = ~np.eye(len(names), dtype=bool)
    assert np.isnan(scale[0, -1]) and np.isnan(scale[-1, 0]), "no shared point: NaN"
    assert np.count_nonzero(np.isnan(scale[off])) == 2, scale
    np.testing.assert_array_equal(scale, scale.T)
    assert np.all(scale[off & ~np.isnan(scale)] >= 1.0)
    assert np.count_nonzero(scale[off] > 1.05) >= 20, scale  # the depths and focal lengths differ
    out = tmp_path / "gt"
    run = subprocess.run([str(BINARY), "overlap", str(ws), "--format", "colmap", "--out", str(out),
                          "--measure", "sfm-scale"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert (out / "sfm_scale.names.txt").read_text().split() == names
    np.testing.assert_array_equal(np.load(out / "sfm_scale.npy"), scale)
    with open(out / "pairs.csv") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
        assert (reader.fieldnames or [])[-2:] == ["sfm_scale_ab", "sfm_scale_ba"]
    index = {n: i for i, n in enumerate(names)}
    for row in rows:
        i, j = index[row["name_a"]], index[row["name_b"]]
        assert row["sfm_scale_ab"] == row["sfm_scale_ba"], row
        if np.isnan(want[i, j]):
            assert row["sfm_scale_ab"] == "", row
        else:
            assert abs(float(row["sfm_scale_ab"]) - want[i, j]) < 1e-9, row
    # `all` on a scene with tracks includes it, beside sfm, with the same values.
    every = tmp_path / "all"
    run = subprocess.run([str(BINARY), "overlap", str(ws), "--format", "colmap", "--out", str(every),
                          "--measure", "all"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    np.testing.assert_array_equal(np.load(every / "sfm_scale.npy"), scale)
    assert (every / "sfm.npy").exists()


def test_sfm_on_a_scene_without_tracks_names_what_is_missing(tmp_path: Path) -> None:
    scene_dir = tmp_path / "room"
    subprocess.run([str(BINARY), "synth", "--out", str(scene_dir), "--frames", "3", "--width", "48",
                    "--height", "36", "--supersampling", "1"], check=True, capture_output=True)
    run = subprocess.run([str(BINARY), "overlap", str(scene_dir), "--out", str(tmp_path / "gt"), "--measure",
                          "sfm"], capture_output=True, text=True)
    assert run.returncode != 0 and "--measure sfm needs a sparse model's tracks" in run.stderr, run.stderr
    assert not (tmp_path / "gt" / "pairs.csv").exists()
    with pytest.raises(ValueError, match="sparse model's tracks"):
        bo.overlap_matrix(bo.open_scene(scene_dir), measure="sfm", progress=False)
    run = subprocess.run([str(BINARY), "overlap", str(scene_dir), "--out", str(tmp_path / "gt"), "--measure",
                          "sfm-scale"], capture_output=True, text=True)
    assert run.returncode != 0 and "--measure sfm-scale needs a sparse model's tracks" in run.stderr, run.stderr
    with pytest.raises(ValueError, match="sfm-scale needs a sparse model's tracks"):
        bo.overlap_matrix(bo.open_scene(scene_dir), measure="sfm-scale", progress=False)


def test_a_sparse_model_alone_gives_d2nets_matrices_from_pycolmaps_own_tracks(tmp_path: Path) -> None:
    """A COLMAP model that pycolmap writes with distorted cameras (SIMPLE_RADIAL, OPENCV) and no
    depth maps or images: `overlap --measure sfm --measure sfm-scale` and the package's
    `overlap_matrix` against D2-Net's matrices computed here from pycolmap's track lists, with
    NaN and with D2-Net's -1 conventions; what needs depth is refused by name."""
    import pycolmap

    rng = np.random.default_rng(5)
    rec = pycolmap.Reconstruction()
    rec.add_camera_with_trivial_rig(pycolmap.Camera(
        model="SIMPLE_RADIAL", width=64, height=48, params=[58.0, 32.0, 24.0, -0.15], camera_id=1))
    rec.add_camera_with_trivial_rig(pycolmap.Camera(
        model="OPENCV", width=64, height=48, params=[90.0, 84.0, 32.0, 24.0, 0.05, -0.01, 0.001, 0.0], camera_id=2))
    images, keypoints = [31, 32, 33, 34, 35], 140
    for k, image_id in enumerate(images):
        image = pycolmap.Image(name=f"v{k}.jpg", keypoints=rng.uniform(0, 40, size=(keypoints, 2)),
                               camera_id=1 + k % 2, image_id=image_id)
        rec.add_image_with_trivial_frame(image, pycolmap.Rigid3d(
            pycolmap.Rotation3d(np.array([0.0, 0.0, 0.0, 1.0])), [0.1 * k, 0.0, 0.4 * k]))
    used = {i: 0 for i in images}
    for _ in range(120):
        seen = [i for n, i in enumerate(images) if rng.uniform() < 0.75 - 0.1 * n]
        if images[0] in seen and images[-1] in seen:
            seen.remove(images[-1])  # the first and the last image share no point
        if seen:
            add_point(rec, seen, used, rng.uniform(-1, 1, 3) + [0, 0, 4])
    model = tmp_path / "model"
    (model / "sparse" / "0").mkdir(parents=True)
    rec.write(str(model / "sparse" / "0"))
    names, want_scale = d2net_scale_ratio(rec)
    by_name = {im.name: im for im in rec.images.values()}
    observed = [{p.point3D_id for p in by_name[n].points2D if p.has_point3D()} for n in names]
    n = len(names)
    shared = np.array([[len(observed[i] & observed[j]) for j in range(n)] for i in range(n)])
    want = shared / np.array([len(o) for o in observed], dtype=float)[:, None]

    scene = bo.open_scene(model)
    got_names, sfm, frustum = bo.overlap_matrix(scene, measure="sfm", progress=False)
    assert got_names == names and np.isnan(frustum).all()
    np.testing.assert_allclose(sfm, want, rtol=0, atol=1e-6)
    _, scale, _ = bo.overlap_matrix(scene, measure="sfm-scale", progress=False)
    np.testing.assert_allclose(scale, want_scale, rtol=0, atol=1e-6, equal_nan=True)
    assert np.isnan(scale[0, -1]) and np.count_nonzero(scale[~np.isnan(scale)] > 1.05) >= 10, scale
    with pytest.raises(ValueError, match="needs depth maps"):
        bo.overlap_matrix(scene, progress=False)

    out = tmp_path / "gt"
    run = subprocess.run([str(BINARY), "overlap", str(model), "--out", str(out), "--measure", "sfm",
                          "--measure", "sfm-scale"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    np.testing.assert_array_equal(np.load(out / "sfm.npy"), sfm)
    np.testing.assert_array_equal(np.load(out / "sfm_scale.npy"), scale)
    with open(out / "sfm_pairs.csv") as f:
        rows = list(csv.DictReader(f))
    index = {name: i for i, name in enumerate(names)}
    listed = {(index[r["name_a"]], index[r["name_b"]]): int(r["shared_points"]) for r in rows}
    assert listed == {(i, j): shared[i, j] for i in range(n) for j in range(i + 1, n) if shared[i, j]}

    # D2-Net's -1 (preprocess_scene.py:203-204, :220-221): the diagonal, no shared point's scale.
    d2 = tmp_path / "gt-d2net"
    run = subprocess.run([str(BINARY), "overlap", str(model), "--out", str(d2), "--measure", "all",
                          "--sfm-conventions", "d2net"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    want_d2 = want.copy()
    np.fill_diagonal(want_d2, -1)
    want_scale_d2 = np.where(np.isnan(want_scale), -1, want_scale)
    np.fill_diagonal(want_scale_d2, -1)
    np.testing.assert_allclose(np.load(d2 / "sfm.npy"), want_d2, rtol=0, atol=1e-6)
    np.testing.assert_allclose(np.load(d2 / "sfm_scale.npy"), want_scale_d2, rtol=0, atol=1e-6)
    # glue-factory's count (eth3d.py:135-147): the shared points, no diagonal (-1 here).
    want_count = shared.astype(np.float64)
    np.fill_diagonal(want_count, -1)
    np.testing.assert_array_equal(np.load(d2 / "sfm_count.npy"), want_count)
    _, count, _ = bo.overlap_matrix(scene, measure="sfm-count", progress=False)
    np.fill_diagonal(want_count, np.nan)
    np.testing.assert_array_equal(count, want_count)

    for extra, says in [([], "give --measure sfm"), (["--measure", "superglue"], "--measure superglue needs depth maps")]:
        run = subprocess.run([str(BINARY), "overlap", str(model), "--out", str(tmp_path / "no")] + extra,
                             capture_output=True, text=True)
        assert run.returncode == 1 and says in run.stderr, run.stderr
    assert not (tmp_path / "no" / "overlap.json").exists()
