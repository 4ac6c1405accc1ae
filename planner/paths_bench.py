"""`landsite bench paths`: all-pairs flight paths, timed on a city block and checked against exact lengths.

The world is built here in numpy (no MuJoCo): a flat 160 x 160 m map, 20 m of
air over a one-cell ground layer at 1 m cells, 60 seeded boxes of random size,
height and yaw, the tallest reaching the ceiling so that they must be gone
around. Sites sit at cruise height in free space, drawn by a seeded generator.

Timings are the median of `repeat` calls of `plan_all_pairs` on the
FlightSpace: cold (feature transform and lattice caches built inside the call)
and warm (a SpaceIndex reused, its lazily filled node/edge caches already
warm). The baseline, in the same run: scipy's csgraph Dijkstra on the
26-connected 1 m voxel graph of the same free space from the same 16 points,
including the distance transform and the graph build.

Exact lengths, from geometry: the shortest path around a convex obstacle is a
side of the convex hull of the obstacle and the two endpoints (tangent lines
and arcs), so `_around_length` takes it from scipy's ConvexHull of the
inflated (rounded) rectangle, sampled finely enough that the polygon's error
is far below the 2 % target.
"""
from __future__ import annotations

import statistics
import time
from dataclasses import dataclass

import numpy as np
from scipy import ndimage, sparse
from scipy.sparse import csgraph
from scipy.spatial import ConvexHull

from planner.paths import FlightSpace, PathConfig, SpaceIndex, clearance_m, plan_all_pairs, warm_up

TARGET_15_SITES_S = 0.5
TARGET_REL_ERROR = 0.02


@dataclass(frozen=True)
class BenchConfig:
    site_counts: tuple[int, ...] = (5, 10, 15)  # sites besides the base
    repeat: int = 5
    seed: int = 0
    buildings: int = 60
    size_m: float = 160.0
    height_m: float = 20.0
    cell_m: float = 1.0
    cruise_m: float = 3.0  # floor above the flat terrain
    inflation_m: float = 1.0
    paths: PathConfig = PathConfig()


def city_world(cfg: BenchConfig) -> FlightSpace:
    """Flat ground (one occupied layer under z = 0) and `cfg.buildings` yawed boxes, some up to the ceiling."""
    rng = np.random.default_rng(cfg.seed)
    n_xy = int(round(cfg.size_m / cfg.cell_m))
    n_z = int(round(cfg.height_m / cfg.cell_m)) + 1
    origin = (0.5 * cfg.cell_m, 0.5 * cfg.cell_m, -0.5 * cfg.cell_m)
    zc = origin[2] + cfg.cell_m * np.arange(n_z)
    yc = origin[1] + cfg.cell_m * np.arange(n_xy)
    xc = origin[0] + cfg.cell_m * np.arange(n_xy)
    occupied = np.zeros((n_z, n_xy, n_xy), dtype=bool)
    occupied[0] = True
    for _ in range(cfg.buildings):
        cx, cy = rng.uniform(0.0, cfg.size_m, size=2)
        width, depth = rng.uniform(4.0, 22.0, size=2)
        height = rng.choice([rng.uniform(3.0, 12.0), rng.uniform(12.0, 2.0 * cfg.height_m)])
        yaw = rng.uniform(0.0, np.pi)
        c, s = np.cos(yaw), np.sin(yaw)
        u = (xc[None, :] - cx) * c + (yc[:, None] - cy) * s
        v = -(xc[None, :] - cx) * s + (yc[:, None] - cy) * c
        footprint = (np.abs(u) < width / 2) & (np.abs(v) < depth / 2)
        occupied |= footprint[None, :, :] & (zc[:, None, None] < height)[:, :, :]
    return FlightSpace(occupied=occupied, origin_m=origin, cell_m=cfg.cell_m,
                       floor_m=np.full((n_xy, n_xy), cfg.cruise_m), top_m=cfg.height_m - cfg.inflation_m,
                       inflation_m=cfg.inflation_m)


def city_sites(space: FlightSpace, n: int, seed: int, margin_m: float = 1.0) -> np.ndarray:
    """n points at cruise height, each at least inflation + margin from every obstacle."""
    rng = np.random.default_rng(seed + 1)
    ny, nx = space.floor_m.shape
    lo = np.array(space.origin_m[:2]) + 5.0
    hi = np.array(space.origin_m[:2]) + space.cell_m * np.array([nx - 1, ny - 1]) - 5.0
    index = SpaceIndex(space)
    sites = []
    while len(sites) < n:
        xy = rng.uniform(lo, hi)
        iy, ix = (np.round((xy - space.origin_m[:2]) / space.cell_m).astype(int))[::-1]
        p = np.array([xy[0], xy[1], space.floor_m[iy, ix]])
        if clearance_m(index, p[None])[0] >= space.inflation_m + margin_m:
            sites.append(p)
    return np.array(sites)


def csgraph_baseline(space: FlightSpace, sources_m: np.ndarray) -> tuple[float, np.ndarray]:
    """scipy's Dijkstra on the 26-connected voxel graph of the free cell centres, from each source's
    nearest free cell: (seconds including distance transform and graph build, distances (m) between sources)."""
    t0 = time.perf_counter()
    occupied = space.occupied
    nz, ny, nx = occupied.shape
    # A cell centre is free when the nearest occupied cube is at least the inflation away; the cube is
    # at least half a cell nearer than its centre, which is what the transform measures.
    dist = ndimage.distance_transform_edt(~occupied) * space.cell_m - 0.5 * space.cell_m
    z = space.origin_m[2] + space.cell_m * np.arange(nz)
    free = (dist >= space.inflation_m) & (z[:, None, None] >= space.floor_m[None]) & (z[:, None, None] <= space.top_m)
    ids = np.full(occupied.shape, -1, np.int64)
    ids[free] = np.arange(int(free.sum()))
    rows, cols, weights = [], [], []
    for dz, dy, dx in [(dz, dy, dx) for dz in (-1, 0, 1) for dy in (-1, 0, 1) for dx in (-1, 0, 1)
                       if (dz, dy, dx) > (0, 0, 0)]:
        a = ids[max(0, -dz):nz - max(0, dz), max(0, -dy):ny - max(0, dy), max(0, -dx):nx - max(0, dx)]
        b = ids[max(0, dz):nz - max(0, -dz) or None, max(0, dy):ny - max(0, -dy) or None,
                max(0, dx):nx - max(0, -dx) or None]
        both = (a >= 0) & (b >= 0)
        rows.append(a[both])
        cols.append(b[both])
        weights.append(np.full(int(both.sum()), space.cell_m * np.sqrt(dz * dz + dy * dy + dx * dx)))
    n = int(free.sum())
    graph = sparse.csr_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))
    sources = []
    for p in sources_m:
        cell = (p - np.array(space.origin_m)) / space.cell_m
        near = [(float(np.sum((np.array([x, y, z]) - cell) ** 2)), ids[z, y, x])
                for z in range(int(cell[2]) - 1, int(cell[2]) + 3) for y in range(int(cell[1]) - 1, int(cell[1]) + 3)
                for x in range(int(cell[0]) - 1, int(cell[0]) + 3) if ids[z, y, x] >= 0]
        sources.append(min(near)[1])
    dist_m = csgraph.dijkstra(graph, directed=False, indices=sources)
    elapsed = time.perf_counter() - t0
    return elapsed, dist_m[:, sources]


# ----------------------------------------------------------------------------------------------- exact cases

def _around_length(a: np.ndarray, b: np.ndarray, rect: tuple[float, float, float, float], radius: float,
                   side: str = "shorter", samples: int = 20000) -> float:
    """Shortest 2D path from a to b around the rectangle (x0, x1, y0, y1) inflated by `radius` (rounded
    corners): a side of the convex hull of the inflated rectangle and the two points. side "upper" takes
    the side passing above the rectangle (larger second coordinate), "shorter" the shorter one."""
    x0, x1, y0, y1 = rect
    theta = np.linspace(0.0, 2.0 * np.pi, samples, endpoint=False)
    corners = [np.c_[cx + radius * np.cos(theta), cy + radius * np.sin(theta)]
               for cx, cy in ((x0, y0), (x1, y0), (x1, y1), (x0, y1))]
    pts = np.vstack(corners + [np.array([a, b], dtype=float)])
    hull = list(ConvexHull(pts).vertices)
    ia, ib = hull.index(len(pts) - 2), hull.index(len(pts) - 1)
    ring = pts[hull]
    seg = np.linalg.norm(np.roll(ring, -1, axis=0) - ring, axis=1)
    i, j = sorted((ia, ib))
    first, second = seg[i:j].sum(), seg[j:].sum() + seg[:i].sum()
    if side == "shorter":
        return float(min(first, second))
    # ConvexHull lists 2D vertices counter-clockwise: from the smaller-x point the upper side runs backwards.
    first_ring = ring[i:j + 1]
    first_is_upper = first_ring[:, 1].mean() > ring[:, 1].mean()
    return float(first if first_is_upper else second)


@dataclass(frozen=True)
class ExactCase:
    name: str
    space: FlightSpace
    a_m: np.ndarray
    b_m: np.ndarray
    exact_m: float
    note: str


def _box_space(size_xyz_m: tuple[int, int, int], box_cells: tuple[slice, slice, slice], floor_m: float,
               inflation_m: float) -> FlightSpace:
    """1 m cells with cell i spanning [i, i + 1] m on every axis (so box faces sit on cell faces), a
    ground layer under z = 0 and one box given as [z, y, x] cell slices; sky limit at the grid top."""
    nx, ny, nz = size_xyz_m
    occupied = np.zeros((nz + 1, ny, nx), dtype=bool)
    occupied[0] = True
    zs, ys, xs = box_cells
    occupied[slice(zs.start + 1, zs.stop + 1), ys, xs] = True
    return FlightSpace(occupied=occupied, origin_m=(0.5, 0.5, -0.5), cell_m=1.0, floor_m=np.full((ny, nx), floor_m),
                       top_m=nz - inflation_m, inflation_m=inflation_m)


def exact_cases(inflation_m: float = 1.0) -> list[ExactCase]:
    r = inflation_m
    cases = []
    # (a) A 1 m thick wall up to the ceiling, x in [40, 41], y in [0, 45]: around its end, in the plane z = 6.
    space = _box_space((80, 70, 16), (slice(0, 16), slice(0, 45), slice(40, 41)), 3.0, r)
    a, b = np.array([25.0, 20.0, 6.0]), np.array([58.0, 30.0, 6.0])
    cases.append(ExactCase("wall_around_end", space, a, b, _around_length(a[:2], b[:2], (40, 41, -1e3, 45), r),
                           "tall wall: tangents and a half-capsule arc around its end"))
    # (b) A low wide box, x in [30, 40], y in [15, 45], 3 m tall: over it (plane y = 30) beats around it.
    space = _box_space((70, 60, 16), (slice(0, 3), slice(15, 45), slice(30, 40)), 2.0, r)
    a, b = np.array([12.0, 30.0, 2.0]), np.array([58.0, 30.0, 2.0])
    over = _around_length(a[[0, 2]], b[[0, 2]], (30, 40, -1e3, 3), r, side="upper")
    around = _around_length(a[:2], b[:2], (30, 40, 15, 45), r)
    cases.append(ExactCase("low_box_over", space, a, b, min(over, around),
                           f"over {over:.3f} m vs around {around:.3f} m"))
    # (b') A narrow box 12 m tall, x in [30, 38], y in [26, 34]: around it (plane z = 2) beats over it.
    space = _box_space((70, 60, 16), (slice(0, 12), slice(26, 34), slice(30, 38)), 2.0, r)
    over = _around_length(a[[0, 2]], b[[0, 2]], (30, 38, -1e3, 12), r, side="upper")
    around = _around_length(a[:2], b[:2], (30, 38, 26, 34), r)
    cases.append(ExactCase("tall_box_around", space, a, b, min(over, around),
                           f"over {over:.3f} m vs around {around:.3f} m"))
    # (c) No obstacle: the straight line.
    space = _box_space((60, 60, 16), (slice(0, 0), slice(0, 0), slice(0, 0)), 2.0, r)
    a, b = np.array([5.0, 7.0, 3.0]), np.array([52.0, 41.0, 11.0])
    cases.append(ExactCase("open_straight", space, a, b, float(np.linalg.norm(b - a)), "Euclidean"))
    return cases


# ----------------------------------------------------------------------------------------------------- runner

def run_bench(cfg: BenchConfig = BenchConfig(), progress=lambda message: None) -> dict:
    t0 = time.perf_counter()
    warm_up()
    compile_s = time.perf_counter() - t0
    progress(f"kernels loaded in {compile_s:.2f} s")
    space = city_world(cfg)
    n_max = max(cfg.site_counts)
    points = city_sites(space, n_max + 1, cfg.seed)  # the base first
    index = SpaceIndex(space, cfg.paths)
    cold, warm, details = {}, {}, {}
    for n in cfg.site_counts:
        pts = points[:n + 1]
        cold_runs, warm_runs = [], []
        for _ in range(cfg.repeat):
            result = plan_all_pairs(space, pts, config=cfg.paths)
            cold_runs.append(result.stats["total_s"])
            warm_runs.append(plan_all_pairs(index, pts).stats["total_s"])
        cold[str(n)] = statistics.median(cold_runs)
        warm[str(n)] = statistics.median(warm_runs)
        st = result.stats
        details[str(n)] = {key: st[key] for key in ("index_build_s", "check_s", "search_s", "refine_s", "pairs",
                                                     "pairs_in_sight", "nodes_expanded")}
        details[str(n)]["fine_fallback_pairs"] = len(st["fine_fallback_pairs"])
        progress(f"{n} sites: cold {cold[str(n)] * 1e3:.0f} ms, warm {warm[str(n)] * 1e3:.0f} ms")
    full = plan_all_pairs(space, points, config=cfg.paths)
    upper = np.triu_indices(len(points), 1)
    grid_len, taut_len = full.stats["grid_lengths_m"][upper], full.lengths_m[upper]
    searched = grid_len > taut_len + 1e-9  # pairs that went through the lattice
    base_runs = [csgraph_baseline(space, points) for _ in range(max(1, cfg.repeat // 2))]
    baseline_s = statistics.median(run[0] for run in base_runs)
    voxel_len = base_runs[0][1][upper]
    # Short pairs compare mostly how each snaps its ends to the voxel centres.
    far = voxel_len >= 20.0
    progress(f"csgraph baseline {baseline_s:.2f} s")

    cases = []
    for case in exact_cases(cfg.inflation_m):
        ps = plan_all_pairs(case.space, [case.a_m, case.b_m], names=["a", "b"], config=cfg.paths)
        path = ps.path(0, 1)
        dense = np.concatenate([path[i] + np.linspace(0.0, 1.0, 400)[:, None] * (path[i + 1] - path[i])
                                for i in range(len(path) - 1)])
        planned, grid = float(ps.lengths_m[0, 1]), float(ps.stats["grid_lengths_m"][0, 1])
        cases.append({"name": case.name, "exact_m": case.exact_m, "planned_m": planned,
                      "rel_error": planned / case.exact_m - 1.0, "grid_biased_m": grid,
                      "grid_rel_error": grid / case.exact_m - 1.0 if grid > 0 else 0.0,
                      "min_clearance_m": float(clearance_m(case.space, dense).min()),
                      "vertices": len(path), "note": case.note})
    fifteen = cold.get("15")
    targets = {
        "all_pairs_15_sites_under_0.5_s": fifteen is not None and fifteen < TARGET_15_SITES_S,
        "exact_within_2_percent": all(abs(c["rel_error"]) <= TARGET_REL_ERROR for c in cases),
    }
    return {
        "all_pairs_s": cold,
        "all_pairs_warm_s": warm,
        "cache_note": "cold: SpaceIndex (feature transform + lattice caches) built inside each call; "
                      "warm: one SpaceIndex reused across calls",
        "stage_s": details,
        "kernel_load_s": compile_s,
        "baseline_csgraph_s": baseline_s,
        "baseline_sources": len(points),
        "speedup_vs_csgraph": baseline_s / cold[str(n_max)],
        "length_vs_voxel_dijkstra": {
            "pairs": int(far.sum()),
            "mean_ratio": float(np.mean(taut_len[far] / voxel_len[far])),
            "max_ratio": float(np.max(taut_len[far] / voxel_len[far])),
        },
        "grid_biased_vs_taut": {
            "pairs_searched": int(searched.sum()),
            "mean_ratio": float(np.mean(grid_len[searched] / taut_len[searched])) if searched.any() else 1.0,
        },
        "exact_cases": cases,
        "world": {"size_m": cfg.size_m, "height_m": cfg.height_m, "cell_m": cfg.cell_m, "buildings": cfg.buildings,
                  "cells": int(space.occupied.size), "seed": cfg.seed, "inflation_m": cfg.inflation_m,
                  "search_cell_m": cfg.paths.search_cell_m},
        "repeat": cfg.repeat,
        "targets": {"all_pairs_15_sites_s": TARGET_15_SITES_S, "rel_error": TARGET_REL_ERROR, **targets},
        "targets_met": all(targets.values()),
    }


def format_report(res: dict) -> str:
    w = res["world"]
    lines = [f"bench paths: {w['size_m']:g} x {w['size_m']:g} x {w['height_m']:g} m, {w['cell_m']:g} m cells "
             f"({w['cells']} cells), {w['buildings']} buildings, inflation {w['inflation_m']:g} m, "
             f"search lattice {w['search_cell_m']:g} m; median of {res['repeat']}",
             f"numba kernels compiled or loaded from cache in {res['kernel_load_s']:.2f} s, not in the timings",
             "", "sites  pairs  cold (ms)  warm (ms)   build  search  refine (ms, cold)  fine fallbacks"]
    for n, cold in res["all_pairs_s"].items():
        d = res["stage_s"][n]
        lines.append(f"{n:>5}  {d['pairs']:>5}  {cold * 1e3:9.0f}  {res['all_pairs_warm_s'][n] * 1e3:9.0f}   "
                     f"{d['index_build_s'] * 1e3:5.0f}  {d['search_s'] * 1e3:6.0f}  {d['refine_s'] * 1e3:6.0f}"
                     f"{'':13}{d['fine_fallback_pairs']:>3}")
    lines.append(f"({res['cache_note']})")
    n_max = list(res["all_pairs_s"])[-1]
    lines += [f"csgraph Dijkstra baseline, 1 m voxel graph, {res['baseline_sources']} sources "
              f"(incl. transform + graph build): {res['baseline_csgraph_s']:.2f} s; "
              f"speedup at {n_max} sites: {res['speedup_vs_csgraph']:.1f}x",
              f"path length / voxel-Dijkstra length over {res['length_vs_voxel_dijkstra']['pairs']} pairs >= 20 m "
              f"apart: mean {res['length_vs_voxel_dijkstra']['mean_ratio']:.3f}, "
              f"max {res['length_vs_voxel_dijkstra']['max_ratio']:.3f}",
              f"grid-biased / taut over {res['grid_biased_vs_taut']['pairs_searched']} searched pairs: "
              f"mean {res['grid_biased_vs_taut']['mean_ratio']:.3f}",
              "", "exact case          exact (m)  planned (m)  rel error  grid-biased (m)  rel error  min clear (m)"]
    for c in res["exact_cases"]:
        lines.append(f"{c['name']:<18} {c['exact_m']:10.3f} {c['planned_m']:12.3f} {c['rel_error']:+10.2%} "
                     f"{c['grid_biased_m']:16.3f} {c['grid_rel_error']:+10.2%} {c['min_clearance_m']:14.3f}"
                     f"   {c['note']}")
    t = res["targets"]
    lines += ["", f"targets: 15 sites < {t['all_pairs_15_sites_s']:g} s: "
                  f"{'met' if t['all_pairs_15_sites_under_0.5_s'] else 'NOT met'}; "
                  f"exact cases within {t['rel_error']:.0%}: {'met' if t['exact_within_2_percent'] else 'NOT met'}"]
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------- replanning bench

TARGET_REPLAN_MEDIAN_S = 0.005
TARGET_REPLAN_MAX_S = 0.050
TARGET_POLICY_REPLAN_S = 0.100


@dataclass(frozen=True)
class ReplanBenchConfig:
    trials: int = 30
    seed: int = 0
    sites: int = 15
    speed_mps: float = 6.0
    accel_mps2: float = 3.0
    ahead_m: tuple[float, float] = (12.0, 25.0)  # where the new wall stands ahead of the vehicle
    wall_half_width_m: float = 10.0
    city: BenchConfig = BenchConfig()


def _wall_cells(space: FlightSpace, centre_xy: np.ndarray, along: np.ndarray, half_width_m: float,
                thickness_m: float = 1.0) -> np.ndarray:
    """Flat indices of the cells of a wall up to the grid's top, across the unit horizontal direction `along`."""
    nz, ny, nx = space.occupied.shape
    ox, oy, _ = space.origin_m
    across = np.array([-along[1], along[0]])
    r = half_width_m + thickness_m
    lo = np.floor((centre_xy - r - np.array([ox, oy])) / space.cell_m).astype(int)
    hi = np.ceil((centre_xy + r - np.array([ox, oy])) / space.cell_m).astype(int)
    xs = np.arange(max(lo[0], 0), min(hi[0], nx - 1) + 1)
    ys = np.arange(max(lo[1], 0), min(hi[1], ny - 1) + 1)
    X, Y = np.meshgrid(ox + space.cell_m * xs, oy + space.cell_m * ys)
    d = np.stack([X - centre_xy[0], Y - centre_xy[1]], axis=-1)
    mask = (np.abs(d @ along) <= 0.5 * thickness_m) & (np.abs(d @ across) <= half_width_m)
    iy, ix = np.nonzero(mask)
    iy, ix = ys[iy], xs[ix]
    cells = ((np.arange(1, nz)[:, None] * ny + iy[None]) * nx + ix[None]).ravel()
    return cells[~space.occupied.reshape(-1)[cells]]


def _landing_problem(paths, n: int, seed: int):
    from planner.problem import LandingProblem

    rng = np.random.default_rng(seed + 7)
    goal = paths.points_m[-1, :2] + 10.0
    lengths = paths.lengths_m
    return LandingProblem.from_matrix(
        p_good=rng.uniform(0.2, 0.8, n), sense_cost=np.full(n, 20.0), land_cost=rng.uniform(30.0, 80.0, n),
        land2goal_cost=3.0 * np.linalg.norm(paths.points_m[1:, :2] - goal, axis=1), fly_cost=lengths,
        return2base_cost=lengths[1:, 0] + 1000.0)


def run_replan_bench(cfg: ReplanBenchConfig = ReplanBenchConfig(), progress=lambda message: None) -> dict:
    """Leg replans after a wall appears ahead of the vehicle on a leg of the bench city, incremental (the live
    index repaired, warm caches) against fresh (index built for the updated map), and policy replans."""
    import dataclasses

    from planner import warm_up as warm_planner
    from planner.replan import LiveSpace, VehicleState, fresh_replan_leg, replan_leg, replan_policy
    from planner.replan import warm_up as warm_replan

    t0 = time.perf_counter()
    warm_up()
    warm_replan()
    warm_planner()
    progress(f"kernels loaded in {time.perf_counter() - t0:.2f} s")
    space = city_world(cfg.city)
    points = city_sites(space, cfg.sites + 1, cfg.city.seed)
    base_paths = plan_all_pairs(space, points, config=cfg.city.paths)
    problem = _landing_problem(base_paths, cfg.sites, cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    pairs = [(a, b) for a in range(len(points)) for b in range(a + 1, len(points))
             if base_paths.lengths_m[a, b] > 2 * cfg.ahead_m[1] + 10.0]
    inc, fresh, updates, searches, policy, agree = [], [], [], [], [], []
    inc_cpu, policy_cpu = [], []
    failed = 0
    trial = 0
    attempts = 0
    while trial < cfg.trials and attempts < 20 * cfg.trials:
        attempts += 1
        a, b = pairs[rng.integers(len(pairs))]
        poly = base_paths.path(a, b)
        seg = np.linalg.norm(np.diff(poly, axis=0), axis=1)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        s = rng.uniform(10.0, cum[-1] - cfg.ahead_m[1] - 10.0)
        i = min(int(np.searchsorted(cum, s, side="right")) - 1, len(seg) - 1)
        direction = (poly[i + 1] - poly[i]) / seg[i]
        pos = poly[i] + (s - cum[i]) * direction
        ahead = rng.uniform(*cfg.ahead_m)
        j = min(int(np.searchsorted(cum, s + ahead, side="right")) - 1, len(seg) - 1)
        wall_at = poly[j] + (s + ahead - cum[j]) * (poly[j + 1] - poly[j]) / seg[j]
        along = (poly[j + 1] - poly[j])[:2]
        along = along / np.linalg.norm(along)
        cells = _wall_cells(space, wall_at[:2], along, cfg.wall_half_width_m)
        if cells.size == 0:
            continue
        state = VehicleState(pos, direction * cfg.speed_mps, np.zeros(3))
        goal = points[b]
        updated = dataclasses.replace(space, occupied=space.occupied.copy())
        updated.occupied.reshape(-1)[cells] = True
        # the wall must leave the goal, the vehicle's stop and the other sites in free space
        if clearance_m(updated, points).min() < space.inflation_m + 0.5 or \
                clearance_m(updated, pos[None] + np.linspace(0, 1, 20)[:, None] * (direction * 10.0)).min() < \
                space.inflation_m + 0.5:
            continue
        live = LiveSpace(space, cfg.city.paths)
        warm_paths = plan_all_pairs(live.index, points)  # the caches a mission has warmed on its routes
        c1, t1 = time.thread_time(), time.perf_counter()
        live.add_occupied(cells)
        t2 = time.perf_counter()
        result = replan_leg(live, state, goal, cfg.accel_mps2)
        c3, t3 = time.thread_time(), time.perf_counter()
        base = fresh_replan_leg(updated, state, goal, cfg.accel_mps2, cfg.city.paths)
        if not (result.ok and base.ok):
            failed += 1
            continue
        inc.append(t3 - t1)
        inc_cpu.append(c3 - c1)
        updates.append(t2 - t1)
        searches.append(t3 - t2)
        fresh.append(base.planning_time_s)
        agree.append(result.length_m / base.length_m - 1.0)
        sensed = {int(k): False for k in rng.choice(cfg.sites, 2, replace=False) if k + 1 not in (a, b)}
        wall_m = live.cell_centres_m(cells)
        c4 = time.thread_time()
        pr = replan_policy(problem, sensed, live, result.brake.stop_m, points, warm_paths, wall_m)
        policy_cpu.append(time.thread_time() - c4)
        policy.append(pr.paths_s + pr.ppcp_s)
        trial += 1
        progress(f"trial {trial}: replan {inc[-1] * 1e3:.1f} ms (index {updates[-1] * 1e3:.1f}, search "
                 f"{searches[-1] * 1e3:.1f}), fresh {fresh[-1] * 1e3:.0f} ms, policy {policy[-1] * 1e3:.1f} ms")
    median, worst = statistics.median(inc), max(inc)
    policy_s = statistics.median(policy)
    targets = {"median_under_5_ms": median < TARGET_REPLAN_MEDIAN_S, "max_under_50_ms": worst < TARGET_REPLAN_MAX_S,
               "policy_replan_15_sites_under_100_ms": policy_s < TARGET_POLICY_REPLAN_S}
    return {
        "replan": {
            "median_s": median, "max_s": worst, "fresh_median_s": statistics.median(fresh),
            "policy_replan_s": policy_s, "policy_replan_max_s": max(policy),
            "index_update_median_s": statistics.median(updates), "search_median_s": statistics.median(searches),
            "cpu_median_s": statistics.median(inc_cpu), "cpu_max_s": max(inc_cpu),
            "policy_replan_cpu_s": statistics.median(policy_cpu),
            "load_average_1min": _load_average(),
            "trials": len(inc), "failed": failed,
            "length_vs_fresh_max_rel": float(np.max(np.abs(agree))),
            "sites": cfg.sites,
            "note": "median_s/max_s: index repair for the new wall + brake + search + refinement on the live "
                    "index (warm caches); fresh: SpaceIndex built for the updated map, same search; "
                    "policy_replan_s: fly costs of the pairs the wall comes near, paths from the vehicle to "
                    "every open site, PPCP from the belief",
        },
        "world": {"size_m": cfg.city.size_m, "height_m": cfg.city.height_m, "cell_m": cfg.city.cell_m,
                  "buildings": cfg.city.buildings, "inflation_m": cfg.city.inflation_m,
                  "wall_half_width_m": cfg.wall_half_width_m, "ahead_m": list(cfg.ahead_m),
                  "speed_mps": cfg.speed_mps},
        "targets": {"median_s": TARGET_REPLAN_MEDIAN_S, "max_s": TARGET_REPLAN_MAX_S,
                    "policy_replan_s": TARGET_POLICY_REPLAN_S, **targets},
        "targets_met": all(targets.values()),
    }


def _load_average() -> float | None:
    import os

    try:
        return os.getloadavg()[0]
    except OSError:
        return None


def format_replan_report(res: dict) -> str:
    r, w, t = res["replan"], res["world"], res["targets"]
    return "\n".join([
        f"bench paths --replan: {w['size_m']:g} x {w['size_m']:g} x {w['height_m']:g} m city, {w['cell_m']:g} m cells, "
        f"{w['buildings']} buildings; a {2 * w['wall_half_width_m']:g} m wall appears {w['ahead_m'][0]:g}-"
        f"{w['ahead_m'][1]:g} m ahead of the vehicle at {w['speed_mps']:g} m/s; {r['trials']} trials",
        f"leg replan (live index): median {r['median_s'] * 1e3:.2f} ms, max {r['max_s'] * 1e3:.2f} ms "
        f"(index repair {r['index_update_median_s'] * 1e3:.2f} ms, search {r['search_median_s'] * 1e3:.2f} ms median)",
        f"CPU time (what a busy machine does not inflate): leg median {r['cpu_median_s'] * 1e3:.2f} ms, max "
        f"{r['cpu_max_s'] * 1e3:.2f} ms; policy median {r['policy_replan_cpu_s'] * 1e3:.1f} ms; load average "
        f"{r['load_average_1min']}",
        f"fresh index + search: median {r['fresh_median_s'] * 1e3:.1f} ms; lengths agree within "
        f"{r['length_vs_fresh_max_rel']:.2%}",
        f"policy replan at {r['sites']} sites (paths + PPCP): median {r['policy_replan_s'] * 1e3:.1f} ms, "
        f"max {r['policy_replan_max_s'] * 1e3:.1f} ms",
        f"targets: median < {t['median_s'] * 1e3:g} ms {'met' if t['median_under_5_ms'] else 'NOT met'}; "
        f"max < {t['max_s'] * 1e3:g} ms {'met' if t['max_under_50_ms'] else 'NOT met'}; policy < "
        f"{t['policy_replan_s'] * 1e3:g} ms {'met' if t['policy_replan_15_sites_under_100_ms'] else 'NOT met'}",
    ])
