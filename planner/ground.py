"""Ground paths for the rover: a 2D traversability grid from the prior map, shortest paths from the goal.

The rover drives on the terrain, so its free space is a single layer of the
flight planner's grid (`planner.paths`, nz = 1): a cell is blocked where a
structure stands or where the terrain is too steep to climb, and the rover's
centre keeps its radius plus a clearance from every blocked cell (the same
exact clearance to the union of cell squares, lattice A*, line-of-sight
refinement). Pure numpy; the caller rasterises the structures.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.paths import FlightSpace, PathConfig, SourcePaths, SpaceIndex, plan_from

# The one layer of the grid sits at z = 0; the "sky" is far above it, so the
# ceiling plane of the 3D planner never comes near.
_LAYER_TOP_M = 1.0e3


@dataclass(frozen=True)
class GroundGrid:
    """Blocked cells (ny, nx), cell centres at origin_xy_m + index * cell_m, heights of the terrain there."""

    blocked: np.ndarray
    heights_m: np.ndarray
    origin_xy_m: tuple[float, float]
    cell_m: float


def steep_cells(heights_m: np.ndarray, cell_m: float, max_slope_deg: float) -> np.ndarray:
    """Cells from which the terrain rises or falls to any of the 8 neighbours steeper than the limit: a
    step between two cells shows as a steep rise, so one test covers slopes and steps."""
    z = np.asarray(heights_m, float)
    limit = math.tan(math.radians(max_slope_deg))
    steep = np.zeros(z.shape, bool)
    padded = np.pad(z, 1, mode="edge")
    ny, nx = z.shape
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dx == dy == 0:
                continue
            neighbour = padded[1 + dy:1 + dy + ny, 1 + dx:1 + dx + nx]
            steep |= np.abs(neighbour - z) > limit * cell_m * math.hypot(dx, dy)
    return steep


def ground_space(grid: GroundGrid, inflation_m: float) -> FlightSpace:
    return FlightSpace(occupied=grid.blocked[None].copy(), origin_m=(*grid.origin_xy_m, 0.0), cell_m=grid.cell_m,
                       floor_m=np.zeros(grid.blocked.shape), top_m=_LAYER_TOP_M, inflation_m=float(inflation_m))


def ground_index(grid: GroundGrid, inflation_m: float, search_cell_m: float | None = None) -> SpaceIndex:
    """The grid's clearance transform and search lattice (coarse lattice: two cells), reusable across drives."""
    config = PathConfig(search_cell_m=search_cell_m or 2.0 * grid.cell_m)
    return SpaceIndex(ground_space(grid, inflation_m), config)


def drive_paths(index: SpaceIndex, source_xy, targets_xy, names=None) -> SourcePaths:
    """Paths (x, y, 0) from `source_xy` to each target (k, 2) on a `ground_index`; see `planner.paths.plan_from`."""
    source = np.array([*np.asarray(source_xy, float)[:2], 0.0])
    targets = np.column_stack([np.asarray(targets_xy, float).reshape(-1, 2), np.zeros(len(targets_xy))])
    return plan_from(index, source, targets, names=names)


def surface_length_m(path_xy: np.ndarray, height_fn, step_m: float = 0.25) -> float:
    """Length of a polyline (m, 2+) draped over the terrain (`height_fn` (k, 2) -> (k,)), sampled every step_m:
    what the rover's wheels roll, longer than the map distance on hills."""
    p = np.asarray(path_xy, float)[:, :2]
    if len(p) < 2:
        return 0.0
    pieces = [p[:1]]
    for a, b in zip(p[:-1], p[1:]):
        n = max(1, int(math.ceil(np.linalg.norm(b - a) / step_m)))
        pieces.append(a + np.linspace(0.0, 1.0, n + 1)[1:, None] * (b - a))
    xy = np.vstack(pieces)
    xyz = np.column_stack([xy, height_fn(xy)])
    return float(np.sum(np.linalg.norm(np.diff(xyz, axis=0), axis=1)))


def truncate_path(path_xy: np.ndarray, length_m: float) -> np.ndarray:
    """The first `length_m` of a polyline (map distance): where the rover stops short of the vehicle."""
    p = np.asarray(path_xy, float)
    out = [p[0]]
    left = length_m
    for a, b in zip(p[:-1], p[1:]):
        d = float(np.linalg.norm(b[:2] - a[:2]))
        if d >= left:
            out.append(a + (left / d if d > 0 else 0.0) * (b - a))
            return np.array(out)
        out.append(b)
        left -= d
    return np.array(out)
