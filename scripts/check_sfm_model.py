#!/usr/bin/env python3
"""Checks `boxoverlap overlap MODEL --measure sfm --measure sfm-scale --out OUT` on any COLMAP
model against D2-Net's matrices computed in NumPy from pycolmap's own reading of the model (the
reference of tests/python/test_measures.py), and prints D2-Net's pair selection.

    boxoverlap overlap MODEL --measure sfm --measure sfm-scale --out OUT
    .venv/bin/python scripts/check_sfm_model.py MODEL OUT [--min-overlap 0.5] [--max-scale 1.5]

MODEL is the folder holding cameras/images/points3D (.bin or .txt). Exits 1 when a value
differs by more than 1e-6 or the undefined (NaN) cells differ.
"""
import argparse
import sys
from pathlib import Path

import numpy as np
import pycolmap

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests" / "python"))
from test_measures import d2net_scale_ratio  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("model", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--min-overlap", type=float, default=0.5, help="D2-Net's min_overlap_ratio")
    parser.add_argument("--max-scale", type=float, default=1.5, help="D2-Net's max_scale_ratio")
    args = parser.parse_args()
    rec = pycolmap.Reconstruction(str(args.model))
    names, want_scale = d2net_scale_ratio(rec)
    by_name = {image.name: image for image in rec.images.values()}
    observed = [{p.point3D_id for p in by_name[n].points2D if p.has_point3D()} for n in names]
    n = len(names)
    with np.errstate(invalid="ignore", divide="ignore"):
        want = np.array([[len(observed[i] & observed[j]) / len(observed[i]) for j in range(n)] for i in range(n)])
    if (args.out / "sfm.names.txt").read_text().split() != names:
        print("the frames differ from the model's images", file=sys.stderr)
        return 1
    got, got_scale = np.load(args.out / "sfm.npy"), np.load(args.out / "sfm_scale.npy")
    models = sorted({camera.model.name for camera in rec.cameras.values()})
    print(f"{args.model}: {n} images, {len(rec.points3D)} points, cameras {', '.join(models)}")
    ok = True
    for what, a, b in [("sfm", got, want), ("sfm-scale", got_scale, want_scale)]:
        same_nan = bool((np.isnan(a) == np.isnan(b)).all())
        error = float(np.nanmax(np.abs(a - b))) if (~np.isnan(b)).any() else 0.0
        print(f"{what}: max |boxoverlap − NumPy| {error:.2g}, undefined cells agree: {same_nan}")
        ok &= same_nan and error <= 1e-6
    off = ~np.eye(n, dtype=bool)
    print(f"pairs sharing a point: {int(((want > 0) & off).sum()) // 2} of {n * (n - 1) // 2}; "
          f"mean overlap {np.nanmean(want[off]):.3f}")
    # D2-Net's lib/dataset.py:71-82: directed pairs with min ≤ overlap ≤ 1 and scale ≤ max.
    with np.errstate(invalid="ignore"):
        chosen = (want >= args.min_overlap) & (want <= 1) & (want_scale <= args.max_scale) & off
    print(f"D2-Net's selection (overlap ≥ {args.min_overlap}, scale ratio ≤ {args.max_scale}): "
          f"{int(chosen.sum())} directed pairs")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
