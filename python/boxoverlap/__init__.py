"""boxoverlap: how much two photos of the same place overlap, in both directions.

Ground truth from posed depth maps (normalized surface overlap, NSO, and the frustum
overlap baseline), scenes of every layout the ``boxoverlap`` CLI reads, and box-embedding
algebra with an exact top-k gallery index. NumPy in, NumPy out; the work runs in Rust with
the GIL released. The embedding network itself, as a PyTorch module that loads the CLI's
checkpoints, is :mod:`boxoverlap.torch` (imported on its own: it needs torch, this does not).
LoFTR / D2-Net MegaDepth scene-info files are written from the ground truth and read back by
:func:`write_scene_info` and :func:`read_scene_info`.

Conventions (the same as the CLI's):

- depth maps are H×W arrays in scene units (metres for RGB-D data); 0 or NaN is invalid;
- ``K`` is 3×3 with pixel (u, v) centred at (u + 0.5, v + 0.5) (COLMAP's convention; add
  0.5 to an OpenCV-style cx, cy, or use :func:`K_from_opencv`);
- poses are 4×4 ``world_from_camera`` matrices; their rotation is projected onto SO(3);
- a box is a pair of arrays (lower, upper) of its D-dimensional corners, or a 2×D array.

Example::

    import boxoverlap as bo
    scene = bo.open_scene("../shared/data/7scenes-redkitchen")
    a, b = scene[100], scene[110]
    print(bo.nso(a.depth(), a.K, a.pose, b.depth(), b.K, b.pose))
"""

from __future__ import annotations

from typing import List, Optional, Sequence, Tuple, Union

import numpy as np

from . import _boxoverlap
from ._boxoverlap import Frame, Gallery, Scene, __version__
from .scene_info import SceneInfo, read_scene_info, surface_scales, write_scene_info

__all__ = [
    "Frame",
    "Gallery",
    "K_from_opencv",
    "Scene",
    "SceneInfo",
    "__version__",
    "cloud",
    "frustum_overlap",
    "nbo",
    "normals",
    "nso",
    "open_scene",
    "overlap_matrix",
    "read_scene_info",
    "relation",
    "relation_margin",
    "relative_scale",
    "surface_scales",
    "write_scene_info",
]

Radius = Union[float, str]
BoxLike = Union[np.ndarray, Tuple[np.ndarray, np.ndarray]]


def _depth(depth: np.ndarray, name: str) -> np.ndarray:
    array = np.ascontiguousarray(depth, dtype=np.float32)
    if array.ndim != 2:
        raise ValueError(f"{name}: a depth map must be H×W, got shape {array.shape}")
    return array


def _matrix(m: np.ndarray, shape: Tuple[int, int], name: str) -> np.ndarray:
    array = np.ascontiguousarray(m, dtype=np.float64)
    if array.shape != shape:
        raise ValueError(f"{name} must be {shape[0]}×{shape[1]}, got shape {array.shape}")
    return array


def _box(b: BoxLike, name: str) -> Tuple[np.ndarray, np.ndarray]:
    if isinstance(b, tuple):
        lower, upper = b
    else:
        array = np.asarray(b)
        if array.ndim != 2 or array.shape[0] != 2:
            raise ValueError(f"{name}: a box is (lower, upper) or a 2×D array, got shape {array.shape}")
        lower, upper = array[0], array[1]
    lower = np.ascontiguousarray(lower, dtype=np.float32)
    upper = np.ascontiguousarray(upper, dtype=np.float32)
    if lower.ndim != 1 or lower.shape != upper.shape:
        raise ValueError(f"{name}: corners of shapes {lower.shape} and {upper.shape}; need two D-vectors")
    return lower, upper


def K_from_opencv(K: np.ndarray) -> np.ndarray:
    """K with pixel centres at integers (OpenCV, TUM, 7-Scenes) in this package's convention."""
    out = _matrix(K, (3, 3), "K").copy()
    out[0, 2] += 0.5
    out[1, 2] += 0.5
    return out


def nso(
    depth_a: np.ndarray,
    K_a: np.ndarray,
    pose_a: np.ndarray,
    depth_b: np.ndarray,
    K_b: np.ndarray,
    pose_b: np.ndarray,
    radius: Radius = 0.05,
    weighting: str = "cos01",
    points: Optional[int] = None,
    normal_support: Optional[Union[float, str]] = None,
    seed: int = 0,
) -> Tuple[float, float]:
    """Normalized surface overlap both ways: ``(NSO(a→b), NSO(b→a))``.

    NSO(a→b) is the share of a's measured points that have a point of b's cloud within
    ``radius``, each weighted by how well the two normals agree. Every valid pixel of the
    other frame is searched (exact), as ``boxoverlap overlap`` does by default.

    Args:
        depth_a, depth_b: H×W depth maps in scene units (0 or NaN: invalid).
        K_a, K_b: 3×3 intrinsics (pixel centres at +0.5).
        pose_a, pose_b: 4×4 world_from_camera.
        radius: a length in scene units (``0.05``: 5 cm; at most 1e4), or a share of each
            point's depth below 100% as a string (``"2.5%"``), for data without metric units.
        weighting: ``"cos01"`` = ½(cos + 1) (the released data), ``"cos"`` = max(0, cos)
            (the paper's text), or ``"none"``.
        points: measure this many points sampled per frame (the paper: 5,000; an unbiased
            estimate), or ``None`` for every valid pixel.
        normal_support: radius of the normals' plane fits (default 3 × ``radius``), in the
            same ranges as ``radius``: a length, a string such as ``"7.5%"``, or ``"3x3"``
            for the 3×3 neighbourhood.
        seed: seed of the point sample (with each frame's name, "a" and "b").
    """
    return _boxoverlap._nso(
        _depth(depth_a, "depth_a"),
        _matrix(K_a, (3, 3), "K_a"),
        _matrix(pose_a, (4, 4), "pose_a"),
        _depth(depth_b, "depth_b"),
        _matrix(K_b, (3, 3), "K_b"),
        _matrix(pose_b, (4, 4), "pose_b"),
        radius,
        weighting,
        points,
        normal_support,
        seed,
    )


def frustum_overlap(
    K_a: np.ndarray,
    pose_a: np.ndarray,
    size_a: Tuple[int, int],
    K_b: np.ndarray,
    pose_b: np.ndarray,
    size_b: Tuple[int, int],
    near: float = 0.0,
    far: float = _boxoverlap.DEFAULT_FRUSTUM_FAR,
) -> Tuple[float, float]:
    """The frustum-overlap baseline both ways: the share of a's viewing frustum (truncated
    to depths ``near``–``far``, 0 ≤ near < far ≤ 1e4) that lies inside b's, and back. Sizes
    are (width, height)."""
    return _boxoverlap._frustum_overlap(
        _matrix(K_a, (3, 3), "K_a"),
        _matrix(pose_a, (4, 4), "pose_a"),
        tuple(size_a),
        _matrix(K_b, (3, 3), "K_b"),
        _matrix(pose_b, (4, 4), "pose_b"),
        tuple(size_b),
        near,
        far,
    )


def cloud(
    depth: np.ndarray,
    K: np.ndarray,
    pose: np.ndarray,
    points: Optional[int] = None,
    seed: int = 0,
    normals: bool = True,
    normal_support: Optional[Union[float, str]] = None,
) -> Tuple[np.ndarray, Optional[np.ndarray], np.ndarray]:
    """A depth map's world-space cloud: ``(points N×3, normals N×3 or None, pixels N)``.

    ``pixels`` holds each point's row-major pixel index (v·W + u). Normals are unit, NaN
    where no plane is defined, fitted within ``normal_support`` (default 0.15).
    """
    return _boxoverlap._cloud(
        _depth(depth, "depth"),
        _matrix(K, (3, 3), "K"),
        _matrix(pose, (4, 4), "pose"),
        points,
        seed,
        normal_support,
        normals,
    )


def normals(
    depth: np.ndarray, K: np.ndarray, normal_support: Optional[Union[float, str]] = None
) -> np.ndarray:
    """Camera-space unit normals of a depth map, H×W×3, oriented towards the camera; NaN
    where a pixel is invalid or no plane is defined. ``normal_support`` as in :func:`nso`
    (default 0.15 in scene units)."""
    return _boxoverlap._normals(_depth(depth, "depth"), _matrix(K, (3, 3), "K"), normal_support)


def open_scene(
    path: str,
    format: str = "auto",
    depth_maps: str = "geometric",
    K: Optional[np.ndarray] = None,
    depth_scale: Optional[float] = None,
) -> Scene:
    """Opens a posed RGB-D scene: ``"folder"`` (7-Scenes-style frame files, the synthetic
    scenes), ``"seven-scenes"``, ``"tum"``, ``"colmap"`` (a dense workspace),
    ``"megadepth"``, ``"colmap-sparse"`` (a sparse model alone, without depth: the SfM
    measures only), or ``"auto"`` to tell from the files. ``depth_maps`` picks a COLMAP
    workspace's ``"geometric"`` or ``"photometric"`` depth maps (as the CLI's
    ``--depth-maps``). For a folder of frames, ``K`` (3×3, this package's convention: use
    :func:`K_from_opencv` on an OpenCV calibration) replaces ``camera-intrinsics.txt``,
    which then need not exist, and ``depth_scale`` is the depth PNGs' units per metre
    (default 1000, millimetres; 5000 for TUM-style files) — the CLI's ``--intrinsics`` and
    ``--depth-scale``. ``scene[i]`` or ``scene["frame-000010"]`` is a :class:`Frame` with
    ``K``, ``pose``, ``size`` and ``depth()``."""
    k = None if K is None else _matrix(K, (3, 3), "K")
    return _boxoverlap._open_scene(str(path), format, depth_maps, k, depth_scale)


def overlap_matrix(
    scene: Scene,
    frames: Optional[Sequence[str]] = None,
    radius: Optional[Radius] = None,
    weighting: str = "cos01",
    points: Optional[int] = _boxoverlap.DEFAULT_POINTS,
    target_points: Optional[int] = None,
    normal_support: Optional[Union[float, str]] = None,
    frustum_far: Optional[float] = None,
    memory: Optional[str] = None,
    seed: int = 0,
    progress: bool = True,
    measure: str = "nso",
) -> Tuple[List[str], np.ndarray, np.ndarray]:
    """The ground truth ``boxoverlap overlap`` computes, for every pair of ``frames`` (all
    frames by default): ``(names, nso, frustum)`` with ``nso[i, j]`` = NSO(i→j) and
    ``frustum[i, j]`` the frustum overlap, both n×n float32 with ones on the diagonal.
    ``measure`` puts another measure of the same job in NSO's place, as
    ``boxoverlap overlap --measure`` computes it: ``"reprojection"``, ``"superglue"``
    (SuperGlue's ScanNet score), ``"loftr"`` (LoFTR's, at 15 %), ``"mapanything"``,
    ``"mapanything-224"`` (after MapAnything's resize to 224), ``"mapanything-mvs"``,
    ``"frustum"``, and on scenes with a sparse model (COLMAP, MegaDepth) ``"sfm"`` (D2-Net's
    overlap), ``"sfm-scale"`` (D2-Net's scale ratio of the shared points: symmetric, ≥ 1, not
    an overlap; NaN where two frames share no point) or ``"sfm-count"`` (glue-factory's count
    of shared points; NaN on the diagonal) (docs/src/overlap-measures.md gives each definition and its
    source). On a sparse model alone (``open_scene(path, format="colmap-sparse")``, no depth
    maps) only ``"sfm"`` and ``"sfm-scale"`` can be computed, every pair at once from the
    tracks, and the frustum matrix is NaN.

    The same job as the CLI, value for value: exact pruning of pairs that cannot overlap,
    target frames built on demand within ``memory`` (e.g. ``"2G"``; default half of the
    memory available), all cores. ``radius`` defaults to 0.05 for metric scenes and
    ``"2.5%"`` for reconstructions (COLMAP, MegaDepth). ``points`` as in :func:`nso`
    (default 5,000 sampled per frame, as the CLI); ``target_points`` samples the searched
    frame too (biased low; the default ``None`` searches every pixel). ``frustum_far``
    defaults to 4 m, as the CLI's (with every other default, it comes from the library:
    ``DEFAULT_POINTS``, ``DEFAULT_FRUSTUM_FAR``)."""
    return _boxoverlap._overlap_matrix(
        scene,
        None if frames is None else list(frames),
        radius,
        weighting,
        points,
        target_points,
        normal_support,
        frustum_far,
        memory,
        seed,
        progress,
        measure,
    )


def nbo(x: BoxLike, y: BoxLike, rho: Optional[float] = None) -> float:
    """Normalized box overlap NBO(x→y) = vol(x ∧ y) / vol(x), with hard volumes, or with
    the softplus-smoothed sides of temperature ``rho`` the models are trained with."""
    xl, xu = _box(x, "x")
    yl, yu = _box(y, "y")
    return _boxoverlap._nbo(xl, xu, yl, yu, rho)


def relation(enclosure: float, concentration: float, high: float = 0.5, floor: float = 0.05) -> str:
    """How image r relates to query q, from enclosure NBO(q→r) and concentration
    NBO(r→q): ``"clone-like"`` (both ≥ high), ``"zoom-in"`` (r shows a part of q, enlarged),
    ``"zoom-out"``, ``"crop-out"`` (partial both ways) or ``"unrelated"`` (both < floor).
    Both overlaps must lie in [0, 1] (NaN is a ValueError, not a relation)."""
    return _boxoverlap._relation(float(enclosure), float(concentration), float(high), float(floor))


def relation_margin(enclosure: float, concentration: float, high: float = 0.5, floor: float = 0.05) -> float:
    """How far both overlaps may move (each by less than this) without changing
    :func:`relation`'s answer: the distance to the nearest threshold. ``eval`` calls a true
    relation *clear* at a margin of 0.05 or more."""
    return _boxoverlap._relation_margin(float(enclosure), float(concentration), float(high), float(floor))


def relative_scale(
    nbo_xy: float, nbo_yx: float, pixels_x: int, pixels_y: int, upsample: bool = False
) -> Tuple[float, float, float]:
    """The relative scale s = sqrt((N_y/N_x)·NBO(y→x)/NBO(x→y)) that makes x's view of the
    shared surface as large as y's, and the factors to resize x and y by: ``(s, fx, fy)``.
    Without ``upsample`` an enlargement of x is made a reduction of y instead. The overlaps
    must lie in (0, 1], the pixel counts be at least 1."""
    return _boxoverlap._relative_scale(float(nbo_xy), float(nbo_yx), int(pixels_x), int(pixels_y), upsample)
