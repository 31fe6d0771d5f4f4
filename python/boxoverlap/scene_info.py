"""LoFTR / D2-Net MegaDepth scene-info files, written from boxoverlap's ground truth and read back.

D2-Net's ``megadepth_utils/preprocess_scene.py`` defines the keys: ``image_paths`` and
``depth_paths`` (relative to the data root, ``None`` for unusable images), ``intrinsics``
(3×3 K), ``poses`` (4×4 camera_from_world, COLMAP's world→camera), ``overlap_matrix``
(``[i, j]`` = the share of image i's 3D points that image j sees, −1 where not computed and
on the diagonal) and ``scale_ratio_matrix`` (symmetric, ≥ 1, −1 where undefined). LoFTR's
index files add ``pair_infos``, a list of ``((i, j), overlap_score, central_matches)`` with
``central_matches`` = ``[x_i, y_i, x_j, y_j]`` in pixels; LoFTR loads them with
``np.load(path, allow_pickle=True)`` and then deletes ``pair_infos`` from the result, which
works only on a dict: its files are pickled dicts, not zip archives, and so are the ones
written here (D2-Net's reader takes either). Both are pickles, and a pickle may name any
function to call while it loads: :func:`read_scene_info` unpickles only NumPy arrays, dtypes
and scalars (:data:`SAFE_GLOBALS`) unless told to trust the file.
"""

from __future__ import annotations

import codecs
import os
import pickle
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from . import _boxoverlap
from ._boxoverlap import Scene

#: Depth agreement, as a share of the depth, for a central match (the default relative
#: NSO radius; ``geometry::CENTRAL_MATCH_TOLERANCE``).
CENTRAL_MATCH_TOLERANCE = _boxoverlap.CENTRAL_MATCH_TOLERANCE

PairInfo = Tuple[Tuple[int, int], float, np.ndarray]
Overlap = Union[str, os.PathLike, Tuple[Sequence[str], np.ndarray], Tuple[Sequence[str], np.ndarray, np.ndarray]]


@dataclass
class SceneInfo:
    """The contents of a scene-info file. Entries are ``None`` where the file has none
    (images D2-Net skipped; ``pair_infos`` in D2-Net's own files; the matrices in LoFTR's)."""

    image_paths: List[Optional[str]]
    depth_paths: List[Optional[str]]
    intrinsics: List[Optional[np.ndarray]]
    #: camera_from_world 4×4, as in the file.
    poses: List[Optional[np.ndarray]]
    pair_infos: Optional[List[PairInfo]]
    overlap_matrix: Optional[np.ndarray]
    scale_ratio_matrix: Optional[np.ndarray]

    def __len__(self) -> int:
        return len(self.image_paths)

    def world_from_camera(self, i: int) -> np.ndarray:
        """Image i's pose in boxoverlap's convention (the inverse of ``poses[i]``)."""
        pose = self.poses[i]
        if pose is None:
            raise ValueError(f"image {i} has no pose")
        return np.linalg.inv(pose)


def _read_overlap(overlap: Overlap) -> Tuple[List[str], np.ndarray]:
    """(names, NSO matrix) from an ``overlap`` output folder (dense or sparse, read as the CLI
    reads it) or ``overlap_matrix``'s result."""
    if isinstance(overlap, (str, os.PathLike)):
        names, nso = _boxoverlap._read_overlap_matrix(str(overlap))
        where = str(overlap)
    else:
        names, nso = list(overlap[0]), np.asarray(overlap[1])
        where = "overlap"
    if nso.shape != (len(names), len(names)):
        raise ValueError(f"{where}: the matrix is {nso.shape} for {len(names)} names")
    return names, nso.astype(np.float64)


def _object_array(values: Sequence[Any]) -> np.ndarray:
    """A 1-D object array (NumPy would stack equal-shaped matrices into one 3-D array)."""
    out = np.empty(len(values), dtype=object)
    for i, v in enumerate(values):
        out[i] = v
    return out


def write_scene_info(
    path: Union[str, os.PathLike],
    scene: Scene,
    overlap: Overlap,
    root: Optional[Union[str, os.PathLike]] = None,
    min_overlap: float = 0.1,
    max_overlap: float = 1.0,
    scale_radius: Optional[Union[float, str]] = None,
    scale_points: Optional[int] = _boxoverlap.DEFAULT_POINTS,
    central_matches: bool = True,
) -> SceneInfo:
    """Writes a LoFTR / D2-Net scene-info file for the frames of ``overlap`` (an ``overlap``
    output folder, or ``(names, nso, ...)`` from :func:`overlap_matrix`), in its order.

    - ``image_paths`` / ``depth_paths``: the frames' files relative to ``root`` (default the
      scene's folder; LoFTR joins them to its ``root_dir``);
    - ``intrinsics``: K of the depth image (pixel centres at +0.5, COLMAP's as D2-Net's);
    - ``poses``: camera_from_world, the inverse of boxoverlap's world_from_camera;
    - ``overlap_matrix[i, j]`` = NSO(i→j), the share of i's surface that j sees — D2-Net's
      direction (its share of i's 3D points seen in j) —, −1 on the diagonal and where not
      computed;
    - ``scale_ratio_matrix[i, j]`` = ``[j, i]`` = max(s, 1/s) for the geometric relative
      scale s of i to j (:func:`surface_scales`, the median magnification over the shared
      surface; D2-Net took the smallest ratio over shared SfM points), for every pair with
      NSO > 0 both ways, −1 elsewhere;
    - ``pair_infos``: each pair i < j once, scored min(NSO(i→j), NSO(j→i)) (both images see
      at least that share of each other), kept when ``min_overlap ≤ score ≤ max_overlap``,
      with its central match: ``[x_i, y_i, x_j, y_j]``, the valid pixel of i nearest its centre
      whose point lands on j's surface (j's depth within :data:`CENTRAL_MATCH_TOLERANCE`) and
      where it lands, pixel centres at +0.5 (NaN where none, or skipped with
      ``central_matches=False``).

    Written atomically (a temporary file renamed over ``path``). Returns what it wrote."""
    names, nso = _read_overlap(overlap)
    if not 0.0 <= min_overlap <= max_overlap <= 1.0:
        raise ValueError(f"need 0 ≤ min_overlap ≤ max_overlap ≤ 1, got {min_overlap}, {max_overlap}")
    try:  # checked before any work, also where no pair shares a point
        surface_scales(scene, [], radius=scale_radius, points=scale_points, target_points=scale_points)
    except ValueError as e:
        raise ValueError(f"scale_radius / scale_points: {e}") from None
    frames = [scene[name] for name in names]
    root = Path(scene.root if root is None else root)
    n = len(frames)
    poses = [np.linalg.inv(f.pose) for f in frames]

    overlap_matrix = np.where(np.isfinite(nso), nso, -1.0)
    np.fill_diagonal(overlap_matrix, -1.0)
    both = np.minimum(overlap_matrix, overlap_matrix.T)
    upper = np.triu(np.ones((n, n), dtype=bool), k=1)

    scale_ratio_matrix = np.full((n, n), -1.0)
    shared = np.argwhere(upper & (both > 0))
    if len(shared):
        scales = surface_scales(scene, [(names[i], names[j]) for i, j in shared], radius=scale_radius,
                                points=scale_points, target_points=scale_points)
        ratio = np.where(np.isfinite(scales), np.maximum(scales, 1.0 / scales), -1.0)
        scale_ratio_matrix[shared[:, 0], shared[:, 1]] = ratio
        scale_ratio_matrix[shared[:, 1], shared[:, 0]] = ratio

    listed = np.argwhere(upper & (both >= min_overlap) & (both <= max_overlap))
    # The central match of each listed pair (geometry::central_match), in parallel; listed row
    # by row, so each first frame's depth is read once.
    centres = (_boxoverlap._central_matches(scene, [(names[i], names[j]) for i, j in listed])
               if central_matches and len(listed) else np.full((len(listed), 4), np.nan))
    pair_infos: List[PairInfo] = [(np.array([int(i), int(j)]), float(both[i, j]), centres[k].copy())
                                  for k, (i, j) in enumerate(listed)]

    info = {
        "image_paths": _object_array([os.path.relpath(f.image, root) for f in frames]),
        "depth_paths": _object_array([os.path.relpath(f.depth_path, root) for f in frames]),
        "intrinsics": _object_array([f.K for f in frames]),
        "poses": _object_array(poses),
        "overlap_matrix": overlap_matrix,
        "scale_ratio_matrix": scale_ratio_matrix,
        "pair_infos": pair_infos,
    }
    # Atomically (a temporary file renamed over the path), as every boxoverlap output.
    _boxoverlap._write_bytes_atomic(str(path), pickle.dumps(info, protocol=4))
    return _scene_info(info, str(path))


def _scene_info(raw: Dict[str, Any], where: str) -> SceneInfo:
    """Checks and converts the loaded keys."""
    missing = [k for k in ("image_paths", "depth_paths", "intrinsics", "poses") if k not in raw]
    if missing:
        raise ValueError(f"{where}: not a scene-info file: no {', '.join(missing)}")
    n = len(raw["image_paths"])

    def entries(key: str, shape: Optional[Tuple[int, int]]) -> list:
        values = list(raw[key])
        if len(values) != n:
            raise ValueError(f"{where}: {key} has {len(values)} entries for {n} images")
        out = []
        for i, v in enumerate(values):
            if v is None:
                out.append(None)
            elif shape is None:
                out.append(str(v))
            else:
                array = np.asarray(v, dtype=np.float64)
                if array.size != shape[0] * shape[1] or not np.all(np.isfinite(array)):
                    raise ValueError(f"{where}: {key}[{i}] is not a finite {shape[0]}×{shape[1]} matrix")
                out.append(array.reshape(shape))
        return out

    matrices = {}
    for key in ("overlap_matrix", "scale_ratio_matrix"):
        m = raw.get(key)
        if m is not None:
            m = np.asarray(m, dtype=np.float64)
            if m.shape != (n, n):
                raise ValueError(f"{where}: {key} is {m.shape} for {n} images")
        matrices[key] = m
    pair_infos = None
    if raw.get("pair_infos") is not None:
        pair_infos = []
        for k, entry in enumerate(raw["pair_infos"]):
            try:
                (i, j), score, centre = entry
                i, j, score = int(i), int(j), float(score)
            except (TypeError, ValueError):
                raise ValueError(f"{where}: pair_infos[{k}] is not ((i, j), overlap_score, central_matches)") from None
            if not (0 <= i < n and 0 <= j < n):
                raise ValueError(f"{where}: pair_infos[{k}] names image {max(i, j)} of {n}")
            pair_infos.append(((i, j), score, np.asarray(centre, dtype=np.float64)))
    return SceneInfo(
        image_paths=entries("image_paths", None),
        depth_paths=entries("depth_paths", None),
        intrinsics=entries("intrinsics", (3, 3)),
        poses=entries("poses", (4, 4)),
        pair_infos=pair_infos,
        overlap_matrix=matrices["overlap_matrix"],
        scale_ratio_matrix=matrices["scale_ratio_matrix"],
    )


def _numpy_globals() -> Dict[str, Any]:
    core = np._core if hasattr(np, "_core") else np.core
    found: Dict[str, Any] = {"numpy.ndarray": np.ndarray, "numpy.dtype": np.dtype,
                             # Protocol 2 pickles bytes as _codecs.encode(text, "latin1").
                             "_codecs.encode": codecs.encode}
    # Files written under NumPy 1 name numpy.core, under NumPy 2 numpy._core.
    for package in ("numpy.core", "numpy._core"):
        found[f"{package}.multiarray._reconstruct"] = core.multiarray._reconstruct
        found[f"{package}.multiarray.scalar"] = core.multiarray.scalar
        found[f"{package}.numeric._frombuffer"] = core.numeric._frombuffer  # protocol 5's arrays
    return found


#: The globals a scene-info pickle may name: what pickling NumPy arrays, dtypes and scalars
#: writes. Dicts, lists, tuples, strings, numbers and None need none.
SAFE_GLOBALS: Dict[str, Any] = _numpy_globals()


class _SceneInfoUnpickler(pickle.Unpickler):
    """An unpickler that looks up only :data:`SAFE_GLOBALS`, so that loading calls no other
    function."""

    def __init__(self, file: Any, where: str) -> None:
        super().__init__(file)
        self.where = where

    def find_class(self, module: str, name: str) -> Any:
        found = SAFE_GLOBALS.get(f"{module}.{name}")
        if found is None:
            raise ValueError(
                f"{self.where}: refused to unpickle {module}.{name}: a scene-info file holds only arrays, "
                "strings and numbers; read_scene_info(..., trust_pickle=True) unpickles it in full, which "
                "runs any code inside the file: only for files you trust"
            )
        return found


def _unpickle(file: Any, where: str) -> Any:
    try:
        return _SceneInfoUnpickler(file, where).load()
    except ValueError:
        raise
    except Exception as e:  # what a truncated or foreign file raises varies
        raise ValueError(f"{where}: not a pickle of a scene-info file ({type(e).__name__}: {e})") from e


_NPY_HEADERS = {(1, 0): np.lib.format.read_array_header_1_0, (2, 0): np.lib.format.read_array_header_2_0}


def _npy(file: Any, where: str) -> np.ndarray:
    """An ``.npy`` array: plain dtypes as NumPy reads them without pickles, object arrays
    (pickled after the header) through :class:`_SceneInfoUnpickler`."""
    version = np.lib.format.read_magic(file)
    if version not in _NPY_HEADERS:
        raise ValueError(f"{where}: .npy format version {version[0]}.{version[1]} is not read here")
    _, _, dtype = _NPY_HEADERS[version](file)
    if not dtype.hasobject:
        file.seek(0)
        return np.lib.format.read_array(file, allow_pickle=False)
    array = _unpickle(file, where)
    if not isinstance(array, np.ndarray):
        raise ValueError(f"{where}: holds a {type(array).__name__} where an object array was declared")
    return array


def _load_safely(path: Path) -> Any:
    """What ``np.load(path, allow_pickle=True)`` returns (a dict from a pickle, a dict of an
    ``.npz`` archive's arrays, an ``.npy`` array), unpickling only :data:`SAFE_GLOBALS`."""
    with open(path, "rb") as f:
        magic = f.read(6)
        f.seek(0)
        if magic.startswith((b"PK\x03\x04", b"PK\x05\x06")):
            with zipfile.ZipFile(f) as archive:
                raw = {}
                for member in archive.namelist():
                    with archive.open(member) as m:
                        raw[member.removesuffix(".npy")] = _npy(m, f"{path}: {member}")
                return raw
        if magic == np.lib.format.MAGIC_PREFIX:
            return _npy(f, str(path))
        return _unpickle(f, str(path))


def read_scene_info(path: Union[str, os.PathLike], trust_pickle: bool = False) -> SceneInfo:
    """Reads a scene-info file as LoFTR does (``np.load(path, allow_pickle=True)``): LoFTR's
    pickled dicts and D2-Net's ``np.savez`` archives alike. Refuses, naming the file and the
    key, missing keys, lists of unequal length, malformed K or poses and pair indices out of
    range.

    The files are pickles, which may call any function while they load: unpickled here are
    only NumPy arrays, dtypes and scalars (:data:`SAFE_GLOBALS`; a pickle naming anything
    else is refused with a ValueError naming it). ``trust_pickle=True`` unpickles in full
    with ``np.load(path, allow_pickle=True)``, which runs any code inside the file: only for
    files you trust."""
    path = Path(path)
    if trust_pickle:
        loaded = np.load(path, allow_pickle=True)
        if isinstance(loaded, np.lib.npyio.NpzFile):
            with loaded:
                loaded = {k: loaded[k] for k in loaded.files}
    else:
        loaded = _load_safely(path)
    if not isinstance(loaded, dict):
        raise ValueError(f"{path}: not a scene-info file (a {type(loaded).__name__}, not a dict of arrays)")
    return _scene_info(loaded, str(path))


def surface_scales(
    scene: Scene,
    pairs: Sequence[Tuple[str, str]],
    radius: Optional[Union[float, str]] = None,
    points: Optional[int] = _boxoverlap.DEFAULT_POINTS,
    target_points: Optional[int] = _boxoverlap.DEFAULT_POINTS,
    seed: int = 0,
) -> np.ndarray:
    """The geometric relative scale of each pair ``(x, y)`` of frame names: the median
    magnification from x's image to y's over x's points that have a point of y's surface
    within ``radius`` and lie inside y's image (> 1 when the shared surface appears larger in
    y; NaN where none is shared) — the ground truth of ``boxoverlap eval --scale``, which
    samples ``points`` of x and ``target_points`` of y as here. ``radius`` defaults as in
    :func:`overlap_matrix`."""
    return _boxoverlap._surface_scales(scene, [(str(x), str(y)) for x, y in pairs], radius, points,
                                       target_points, seed)
