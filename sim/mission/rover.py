"""The ground robot's routes: its drives from the goal to every site, planned on the prior map, and their cost.

Planning (priors only): the prior map on a 2D grid of `rover.path_cell_m`
cells (`sim.world.geometry.ground_grid`), blocked where a structure stands or
the terrain is steeper than `rover.max_slope_deg` (`planner.ground`), the
rover's centre kept its radius (from models/rover.xml) plus
`rover.clearance_m` from every blocked cell; one search from where the rover
waits (`sim.world.build.start_xy`: the goal, or the free point nearest it) to
every site. The rover stops `rover.stop_distance_m` short of the vehicle, so
a drive is that path less the stop distance, measured over the terrain.
land2goal = factor x that length (or its duration at `rover.speed_mps` with
`cost_model = "time"`).

Driving (the real world): after touchdown the mission plans the path again to
the measured touchdown point and `sim.physics.rover.Drive` steers the rover
body in MuJoCo along it over the height field.
"""
from __future__ import annotations

import hashlib
import time
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np

from planner.ground import GroundGrid, drive_paths, ground_index, surface_length_m, truncate_path
from planner.paths import PathError, SpaceIndex
from planner.replan import polyline_samples
from sim.physics.rover import rover_radius_m
from sim.world.build import start_xy
from sim.world.geometry import MapGeometry, ground_grid
from sim.world.scenario import Scenario, ScenarioError


# Drive indexes a GroundRoutes keeps (least recently used dropped): the sites a campaign instance's runs land at.
MAX_DRIVE_INDEXES = 8


@dataclass(frozen=True, eq=False)
class GroundRoutes:
    """Planned drives from the goal to each site (index i = scenario.sites[i])."""

    grid: GroundGrid
    index: SpaceIndex
    inflation_m: float
    start_xy: np.ndarray  # where the rover waits: the goal, or the free point nearest it
    paths_xy: tuple[np.ndarray | None, ...]  # the path from the goal to the site's centre, or None
    drive_m: np.ndarray  # over the terrain, up to the stop point; inf where there is no path
    reasons: tuple[str, ...]
    planning_time_s: float
    # The drives' indexes of other grids (`index_for`), by their content: the routes serve every run of a
    # campaign instance, whose drives close the same pads again whenever they land at the same site.
    _indexes: OrderedDict = field(default_factory=OrderedDict, repr=False)

    def reachable(self, i: int) -> bool:
        return self.paths_xy[i] is not None

    def index_for(self, grid: GroundGrid) -> SpaceIndex:
        """`ground_index(grid, inflation_m)`, made once per distinct grid (a pure function of its blocked cells,
        origin and cell size: the search index and the caches it fills are the same whoever asks)."""
        if grid is self.grid:
            return self.index
        blocked = np.ascontiguousarray(grid.blocked, bool)
        key = (blocked.shape, hashlib.blake2b(np.packbits(blocked).tobytes(), digest_size=16).digest(),
               tuple(map(float, grid.origin_xy_m)), float(grid.cell_m))
        index = self._indexes.get(key)
        if index is None:
            index = ground_index(grid, self.inflation_m)
            self._indexes[key] = index
            while len(self._indexes) > MAX_DRIVE_INDEXES:
                self._indexes.popitem(last=False)
        else:
            self._indexes.move_to_end(key)
        return index


def drive_length_m(path_xy: np.ndarray, prior_map: MapGeometry, stop_distance_m: float) -> tuple[np.ndarray, float]:
    """The part of a path the rover drives (it stops `stop_distance_m` before the end) and its length over
    the terrain."""
    flat = float(np.sum(np.linalg.norm(np.diff(path_xy[:, :2], axis=0), axis=1)))
    driven = truncate_path(path_xy[:, :2], max(flat - stop_distance_m, 0.0))
    return driven, surface_length_m(driven, prior_map.terrain.heights_at)


def plan_ground_routes(scenario: Scenario, prior_map: MapGeometry) -> GroundRoutes | None:
    """The rover's drives to every site, or None with the rover off. A site it cannot reach is an input
    error unless `rover.unreachable_penalty` is given."""
    rc = scenario.rover
    if not rc.enabled:
        return None
    t0 = time.perf_counter()
    grid = ground_grid(prior_map, rc.path_cell_m, rc.max_slope_deg)
    inflation = rover_radius_m() + rc.clearance_m
    index = ground_index(grid, inflation)
    start = start_xy(scenario, grid, inflation)
    names = ("goal",) + scenario.site_names
    try:
        found = drive_paths(index, start, [s.xy for s in scenario.sites], names)
    except PathError as exc:
        raise ScenarioError(f"{scenario.source}: goal.xy: the rover cannot start there: {exc}") from None
    drive = np.full(len(scenario.sites), np.inf)
    for i, path in enumerate(found.paths_m):
        if path is not None:
            drive[i] = drive_length_m(path, prior_map, rc.stop_distance_m)[1]
        elif rc.unreachable_penalty is None and scenario.sites[i].land2goal_cost is None:
            raise ScenarioError(f"{scenario.source}: sites[{i}]: the rover cannot drive from the goal to "
                                f"{scenario.sites[i].name!r} ({found.reasons[i]}); give rover.unreachable_penalty "
                                f"or the site's land2goal_cost, or set rover.enabled = false")
    return GroundRoutes(grid, index, inflation, start, tuple(None if p is None else p[:, :2] for p in found.paths_m),
                        drive, found.reasons, time.perf_counter() - t0)


def drive_cost(scenario: Scenario, length_m: float, duration_s: float | None = None) -> float:
    """land2goal of a drive in the scenario's cost model (planned: duration at the rover's speed)."""
    p = scenario.planner
    if p.cost_model == "time":
        return p.land2goal_factor * (length_m / scenario.rover.speed_mps if duration_s is None else duration_s)
    return p.land2goal_factor * length_m


def drives_on(scenario: Scenario, ground: GroundRoutes, grid: GroundGrid, prior_map: MapGeometry,
              sites: list[int]) -> dict[int, float]:
    """The rover's drives from where it waits to these sites on `grid` (the prior's ground with what the
    flight learned stands on it), over the terrain up to the stop point; inf where it has no path. A site
    whose planned path keeps the inflation (and a cell's diagonal) from every cell `grid` newly blocks keeps
    its planned drive: blocking cells never shortens a path, so it is still the shortest. The others are
    searched again, in one search from where the rover waits.

    Each site's pad (`world.pad_radius_m`, and the rover's inflation round it) stays as the prior has it:
    what stands there is the site's contents, for its assessment to judge (a declared ramp the flight mapped
    on the way is a slope to sense, not a wall that closes the site to the rover)."""
    if grid is ground.grid:
        return {i: float(ground.drive_m[i]) for i in sites}
    blocked = grid.blocked.copy()
    ny, nx = blocked.shape
    xs = grid.origin_xy_m[0] + grid.cell_m * np.arange(nx)
    ys = grid.origin_xy_m[1] + grid.cell_m * np.arange(ny)
    pad_m = scenario.world.pad_radius_m + ground.inflation_m + grid.cell_m
    for i in sites:
        cx, cy = scenario.sites[i].xy
        cols = slice(int(np.searchsorted(xs, cx - pad_m)), int(np.searchsorted(xs, cx + pad_m)))
        rows = slice(int(np.searchsorted(ys, cy - pad_m)), int(np.searchsorted(ys, cy + pad_m)))
        X, Y = np.meshgrid(xs[cols], ys[rows])
        pad = np.hypot(X - cx, Y - cy) <= pad_m
        blocked[rows, cols][pad] = ground.grid.blocked[rows, cols][pad]
    if not np.array_equal(blocked, grid.blocked):
        grid = GroundGrid(blocked, grid.heights_m, grid.origin_xy_m, grid.cell_m)
    new = np.argwhere(grid.blocked & ~ground.grid.blocked)
    if not len(new):
        return {i: float(ground.drive_m[i]) for i in sites}
    new_xy = np.asarray(grid.origin_xy_m, float) + grid.cell_m * new[:, ::-1]
    reach = ground.inflation_m + grid.cell_m * np.sqrt(2.0)
    out, redo = {}, []
    for i in sites:
        path = ground.paths_xy[i]
        if path is None:  # no path on the prior ground: none on a more blocked one
            out[i] = float(ground.drive_m[i])
            continue
        samples = polyline_samples(np.asarray(path, float)[:, :2], 0.5 * grid.cell_m)
        if _min_gap(samples, new_xy) > reach:
            out[i] = float(ground.drive_m[i])
        else:
            redo.append(i)
    if redo:
        found = drive_paths(ground.index_for(grid), ground.start_xy, [scenario.sites[i].xy for i in redo],
                            ("goal",) + tuple(scenario.sites[i].name for i in redo))
        for i, path in zip(redo, found.paths_m):
            out[i] = np.inf if path is None else drive_length_m(path, prior_map, scenario.rover.stop_distance_m)[1]
    return out


def _min_gap(a: np.ndarray, b: np.ndarray) -> float:
    from scipy.spatial import cKDTree

    return float(cKDTree(b).query(a)[0].min())
