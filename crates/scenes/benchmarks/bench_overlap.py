"""SciPy side of `boxoverlap bench overlap`: full-resolution NSO of the same frame pairs with
scipy.spatial.cKDTree, timed the way issue 2 quoted it (both trees built per pair, both
directions queried for the nearest neighbour within the radius, `workers` threads).

Usage: python bench_overlap.py DIR PAIRS RADIUS WORKERS
DIR holds, per pair k and side s in {a, b}, `k-s-points.f32` and `k-s-normals.f32`
(row-major N×3 little-endian float32). Prints, per pair, one line:
`pair <k> <ms> <hits a→b> <hits b→a> <weighted a→b> <weighted b→a>` (cos01 weights).
"""
import sys
import time

import numpy as np
from scipy.spatial import cKDTree


def load(folder, k, side, what):
    return np.fromfile(f"{folder}/{k}-{side}-{what}.f32", dtype="<f4").reshape(-1, 3)


def directed(points, normals, tree, other_normals, radius, workers):
    dist, index = tree.query(points, k=1, distance_upper_bound=radius, workers=workers)
    hit = np.isfinite(dist)
    cos = np.einsum("ij,ij->i", normals[hit], other_normals[index[hit]]).astype(np.float64)
    weights = np.where(np.isfinite(cos), 0.5 * (np.clip(cos, -1.0, 1.0) + 1.0), 0.0)
    return int(hit.sum()), float(weights.sum())


def main():
    folder, pairs, radius, workers = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
    for k in range(pairs):
        a, na = load(folder, k, "a", "points"), load(folder, k, "a", "normals")
        b, nb = load(folder, k, "b", "points"), load(folder, k, "b", "normals")
        start = time.perf_counter()
        ta, tb = cKDTree(a), cKDTree(b)
        forward = directed(a, na, tb, nb, radius, workers)
        backward = directed(b, nb, ta, na, radius, workers)
        ms = 1e3 * (time.perf_counter() - start)
        print(f"pair {k} {ms:.3f} {forward[0]} {backward[0]} {forward[1]:.6f} {backward[1]:.6f}", flush=True)


if __name__ == "__main__":
    main()
