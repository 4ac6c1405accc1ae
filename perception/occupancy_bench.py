"""The occupancy map measured: the dense grid's time per scan, and the same rays for OctoMap.

`python -m perception.occupancy_bench --out rays.npz [--cell 1.0]` flies the
two in-flight scanners (perception/flight_scan.py, the lidar's noise model) for
30 s over a 160 x 160 m world of hills and boxes, integrates every scan into
the dense map, prints its timings and writes the rays (one origin per scan,
the mid-scan one, as OctoMap's `insertPointCloud` takes) and the cells it
found occupied. `benchmarks/octomap_compare.py`, run in an environment that
has `pyoctomap`, inserts the same rays into an OcTree and compares
(docs/mapping.md). The dense map runs here with the terrain band off, so both
maps apply the same rule to every return.
"""
from __future__ import annotations

import argparse
import json
import statistics
import time

import mujoco
import numpy as np

from perception.flight_scan import FlightLidarConfig, FlightScanner
from perception.lidar import LidarConfig, constant_twist_pose_fn
from perception.occupancy import OccupancyConfig, OccupancyMap
from perception.occupancy import warm_up as warm_occupancy
from perception.pose import Pose, quat_from_yaw

HALF_M = 80.0
RELIEF_M = 4.0
HEIGHT_M = 30.0


def _hills(xy: np.ndarray) -> np.ndarray:
    return 0.5 * RELIEF_M * (1.0 + np.sin(xy[:, 0] / 11.0) * np.cos(xy[:, 1] / 13.0))


def bench_world(seed: int = 0, boxes: int = 25) -> tuple[mujoco.MjModel, mujoco.MjData]:
    rng = np.random.default_rng(seed)
    spec = mujoco.MjSpec()
    n = 161
    g = np.linspace(-HALF_M, HALF_M, n)
    X, Y = np.meshgrid(g, g)
    z = _hills(np.column_stack([X.ravel(), Y.ravel()]))
    spec.add_hfield(name="ground", size=[HALF_M, HALF_M, RELIEF_M, 1.0], nrow=n, ncol=n,
                    userdata=(z / RELIEF_M).tolist())
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname="ground")
    for _ in range(boxes):
        cx, cy = rng.uniform(-70.0, 70.0, 2)
        if abs(cx) < 6.0:  # keep the flight line (x = 0) open
            cx += 12.0
        half = [rng.uniform(1.0, 8.0), rng.uniform(1.0, 8.0), rng.uniform(2.0, 10.0)]
        body = spec.worldbody.add_body(pos=[cx, cy, half[2]], quat=quat_from_yaw(rng.uniform(0, np.pi)).tolist())
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=half)
    spec.worldbody.add_body(name="vehicle", mocap=True).add_site(name="lidar")
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


def flight_rays(seconds_s: float = 30.0, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(origin (3,), ends (n, 3), hit (n,)) per scan time: both scanners, flying along x = 0 at 8 m."""
    model, data = bench_world(seed)
    cfg = FlightLidarConfig(horizontal=LidarConfig(mode="horizontal", seed=seed),
                            vertical=LidarConfig(mode="vertical", seed=seed + 1))
    scanner = FlightScanner(model, cfg)
    velocity = np.array([0.0, 5.0, 0.0])
    start = np.array([0.0, -75.0, 10.0])
    out = []
    for t in scanner.scan_times_s(0.0, seconds_s):
        pose = Pose(start + velocity * t, quat_from_yaw(0.4))
        motion = constant_twist_pose_fn(pose, velocity, np.array([0.0, 0.0, 0.2]), float(t), body_rates=False)
        data.mocap_pos[0], data.mocap_quat[0] = pose.position_m, pose.quat_wxyz
        mujoco.mj_forward(model, data)
        scan = scanner.scan(data, float(t), motion, velocity, true_pose_fn=motion)
        origin = np.mean([s.scan.origin_m for s in scan.scans], axis=0)
        out.append((origin, scan.ends_m, scan.hit))
    return out


def dense_map(cell_m: float) -> OccupancyMap:
    """The bench world's grid, cells aligned to multiples of `cell_m` (as OctoMap's keys are)."""
    n = int(round(2 * HALF_M / cell_m))
    nz = int(round(HEIGHT_M / cell_m))
    origin = (-HALF_M + 0.5 * cell_m, -HALF_M + 0.5 * cell_m, 0.5 * cell_m)
    # OctoMap's threshold both ways (no hysteresis), to compare like with like
    return OccupancyMap(origin, cell_m, (nz, n, n), np.full((n, n), -1e9), config=OccupancyConfig(free_prob=0.5,
                                                                                   extrude_above_ground_m=None))


def time_dense(rays, cell_m: float) -> tuple[OccupancyMap, list[float]]:
    omap = dense_map(cell_m)
    times = []
    for origin, ends, hit in rays:
        t0 = time.perf_counter()
        omap.integrate(origin[None], ends, hit)
        times.append(time.perf_counter() - t0)
    return omap, times


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="npz file for the rays and the dense map's occupied cells")
    parser.add_argument("--cell", type=float, default=1.0, help="cell size in m (default 1.0)")
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)
    warm_occupancy()
    rays = flight_rays(args.seconds)
    runs = [time_dense(rays, args.cell) for _ in range(args.repeat)]
    omap = runs[0][0]
    totals = [sum(t) for _, t in runs]
    per_scan = statistics.median(t for _, ts in runs for t in ts)
    n_rays = sum(len(h) for _, _, h in rays)
    occ = np.flatnonzero(omap.occupied().ravel())
    np.savez_compressed(args.out, origins=np.array([o for o, _, _ in rays]),
                        ends=np.concatenate([e for _, e, _ in rays]), hit=np.concatenate([h for _, _, h in rays]),
                        counts=np.array([len(h) for _, _, h in rays]), cell_m=args.cell, max_range_m=30.0,
                        occupied_centres=omap.cell_centres_m(occ))
    print(json.dumps({"scans": len(rays), "rays": n_rays, "cell_m": args.cell, "cells": int(omap.logodds.size),
                      "dense_total_s": statistics.median(totals), "dense_per_scan_median_s": per_scan,
                      "dense_rays_per_s": n_rays / statistics.median(totals), "dense_occupied": int(len(occ)),
                      "dense_memory_mb": (omap.logodds.nbytes + omap.state.nbytes + omap.seen.nbytes + omap._flags.nbytes) / 1e6}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
