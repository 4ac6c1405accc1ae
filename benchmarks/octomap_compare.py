"""OctoMap on the rays of `python -m perception.occupancy_bench --out rays.npz`, against the dense map.

Run in a throw-away environment that has `pyoctomap` and numpy (OctoMap is not a
dependency of landsite; docs/mapping.md says why):

    python3 -m venv /tmp/octo && /tmp/octo/bin/pip install pyoctomap numpy
    /tmp/octo/bin/python benchmarks/octomap_compare.py rays.npz

Each scan goes in with `insertPointCloud(points, origin, maxrange)`, OctoMap's
own batch update (each voxel once per scan, hits over misses), the beams
without a return given just past the maximum range so that they only clear.
Prints one JSON object: OctoMap's time per scan and in total, and how its
occupied voxels compare with the dense map's cells (same resolution, same
alignment to multiples of the cell size).
"""
from __future__ import annotations

import json
import statistics
import sys
import time

import numpy as np
import pyoctomap


def main(path: str, repeat: int = 3) -> int:
    z = np.load(path)
    cell, max_range = float(z["cell_m"]), float(z["max_range_m"])
    counts = z["counts"]
    splits = np.cumsum(counts)[:-1]
    ends, hits = np.split(z["ends"], splits), np.split(z["hit"], splits)
    origins = z["origins"]
    clouds = []
    for o, e, h in zip(origins, ends, hits):
        pts = e.copy()
        d = pts[~h] - o
        # no return: past the range, so insertPointCloud clears to max_range and marks nothing
        pts[~h] = o + d * ((max_range + 0.01) / np.linalg.norm(d, axis=1))[:, None]
        clouds.append((np.ascontiguousarray(pts, dtype=np.float64), np.asarray(o, dtype=np.float64)))
    totals, per_scan, tree = [], [], None
    for _ in range(repeat):
        tree = pyoctomap.OcTree(cell)
        times = []
        for pts, o in clouds:
            t0 = time.perf_counter()
            tree.insertPointCloud(pts, o, max_range)
            times.append(time.perf_counter() - t0)
        totals.append(sum(times))
        per_scan.extend(times)
    occ = []
    for leaf in tree.begin_leafs():
        if tree.isNodeOccupied(leaf):
            size = leaf.getSize()
            c = np.array(leaf.getCoordinate())
            # a pruned leaf stands for every cell it covers
            k = int(round(size / cell))
            offs = (np.arange(k) - (k - 1) / 2.0) * cell
            occ.extend(c + np.array([dx, dy, dz]) for dx in offs for dy in offs for dz in offs)
    occ = np.array(occ).reshape(-1, 3)
    key = lambda p: set(map(tuple, np.floor(p / cell).astype(np.int64)))
    octo, dense = key(occ), key(z["occupied_centres"])
    n_rays = int(counts.sum())
    print(json.dumps({"scans": len(clouds), "rays": n_rays, "cell_m": cell,
                      "octomap_total_s": statistics.median(totals),
                      "octomap_per_scan_median_s": statistics.median(per_scan),
                      "octomap_rays_per_s": n_rays / statistics.median(totals),
                      "octomap_memory_mb": tree.memoryUsage() / 1e6,
                      "octomap_occupied": len(octo), "dense_occupied": len(dense),
                      "both": len(octo & dense), "octomap_only": len(octo - dense), "dense_only": len(dense - octo)}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1]))
