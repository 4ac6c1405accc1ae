"""The ground robot: its routes from the goal to every site, and its drive after touchdown.

Planning (priors only): the prior map (`sim/terrain.py`) on a 2D grid of
`rover.path_cell_m` cells, blocked where a structure stands or the terrain
is steeper than `rover.max_slope_deg` (`planner.ground`), the rover's centre
kept its radius (from models/rover.xml) plus `rover.clearance_m` from every
blocked cell; one search from the goal to every site. The rover stops
`rover.stop_distance_m` short of the vehicle, so a drive is that path less
the stop distance, measured over the terrain. land2goal = factor x that
length (or its duration at `rover.speed_mps` with `cost_model = "time"`).

Driving (the real world): after touchdown the path is planned again to the
measured touchdown point and `controller.pursuit.PurePursuit` steers the
rover body in MuJoCo along it over the height field.
"""
from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass

import mujoco
import numpy as np

from planner.ground import GroundGrid, drive_paths, ground_index, steep_cells, surface_length_m, truncate_path
from planner.paths import PathError, SpaceIndex
from sim.scenario import Scenario, ScenarioError
from sim.terrain import PriorMap
from sim.vehicle import MODELS_DIR

ROVER_XML = MODELS_DIR / "rover.xml"
ROVER_BODY = "rover"
ROVER_ACTUATORS = ("left", "right")
# Names of the rover in a mission world (sim/world.py attaches it under this prefix).
ROVER_PREFIX = "rover/"
WHEEL_RADIUS_M = 0.1
# Progress below this over STUCK_WINDOW_S (and no turning on the spot) is a stuck rover.
STUCK_WINDOW_S = 5.0
STUCK_PROGRESS_M = 0.2
STUCK_TURN_RAD = 0.3
# A goal at a building's door or on a wall: the rover waits at the nearest free point, at most this far.
MAX_START_OFFSET_M = 10.0
# Kept beyond the inflation when picking that point (the grid's clearance is approximate there).
START_MARGIN_M = 0.1
# The rover waits this much further from every landing area than its pad radius, so its
# drive can keep clear of the contents of every pad near it (they may spill past the pad).
START_PAD_MARGIN_M = 1.0


@functools.cache
def rover_radius_m() -> float:
    """Horizontal reach of the rover from its centre (wheel and chassis corners), from models/rover.xml."""
    model = mujoco.MjModel.from_xml_path(str(ROVER_XML))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, ROVER_BODY)
    centre = data.xpos[body]
    reach = 0.0
    for g in range(model.ngeom):
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
            corners = np.array([[sx, sy, 0.0] for sx in (-1, 1) for sy in (-1, 1)]) * model.geom_size[g]
            pts = data.geom_xpos[g] + corners @ data.geom_xmat[g].reshape(3, 3).T
            reach = max(reach, float(np.linalg.norm(pts[:, :2] - centre[:2], axis=1).max()))
        else:
            reach = max(reach, float(np.linalg.norm(data.geom_xpos[g][:2] - centre[:2]) + model.geom_size[g][0]))
    return reach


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

    def reachable(self, i: int) -> bool:
        return self.paths_xy[i] is not None


def ground_grid(prior: PriorMap, cell_m: float, max_slope_deg: float) -> GroundGrid:
    """The prior map as the rover sees it: structures (cells within half a cell of a footprint, so a thin
    wall closes its cells) and terrain too steep to climb."""
    X, Y, heights = prior.terrain.resampled(cell_m)
    blocked = steep_cells(heights, cell_m, max_slope_deg)
    xy = np.stack([X, Y], axis=-1)
    for s in prior.structures:
        blocked |= s.footprint_distance_m(xy) <= 0.5 * cell_m
    return GroundGrid(blocked, heights, (float(X[0, 0]), float(Y[0, 0])), float(cell_m))


def drive_length_m(path_xy: np.ndarray, prior: PriorMap, stop_distance_m: float) -> tuple[np.ndarray, float]:
    """The part of a path the rover drives (it stops `stop_distance_m` before the end) and its length over
    the terrain."""
    flat = float(np.sum(np.linalg.norm(np.diff(path_xy[:, :2], axis=0), axis=1)))
    driven = truncate_path(path_xy[:, :2], max(flat - stop_distance_m, 0.0))
    return driven, surface_length_m(driven, prior.terrain.heights_at)


def plan_ground_routes(scenario: Scenario, prior: PriorMap) -> GroundRoutes | None:
    """The rover's drives to every site, or None with the rover off. A site it cannot reach is an input
    error unless `rover.unreachable_penalty` is given."""
    rc = scenario.rover
    if not rc.enabled:
        return None
    t0 = time.perf_counter()
    grid = ground_grid(prior, rc.path_cell_m, rc.max_slope_deg)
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
            drive[i] = drive_length_m(path, prior, rc.stop_distance_m)[1]
        elif rc.unreachable_penalty is None and scenario.sites[i].land2goal_cost is None:
            raise ScenarioError(f"{scenario.source}: sites[{i}]: the rover cannot drive from the goal to "
                                f"{scenario.sites[i].name!r} ({found.reasons[i]}); give rover.unreachable_penalty "
                                f"or the site's land2goal_cost, or set rover.enabled = false")
    return GroundRoutes(grid, index, inflation, start, tuple(None if p is None else p[:, :2] for p in found.paths_m),
                        drive, found.reasons, time.perf_counter() - t0)


def start_xy(scenario: Scenario, grid: GroundGrid, inflation_m: float) -> np.ndarray:
    """The goal where the rover fits there, else the nearest grid cell where it does (a goal at a door).
    It waits off every landing area: a site's contents are not on the prior map, and it must not start
    inside them."""
    from scipy import ndimage

    grid = blocked_pads(grid, [s.xy for s in scenario.sites], scenario.world.pad_radius_m + START_PAD_MARGIN_M)
    goal = np.asarray(scenario.goal_xy, float)
    clearance = (ndimage.distance_transform_edt(~grid.blocked) - 0.5) * grid.cell_m if grid.blocked.any() \
        else np.full(grid.blocked.shape, np.inf)
    ij = np.round((goal - grid.origin_xy_m) / grid.cell_m).astype(int)[::-1]
    ij = np.clip(ij, 0, np.array(grid.blocked.shape) - 1)
    fits = clearance >= inflation_m + START_MARGIN_M
    if fits[tuple(ij)]:
        return goal
    iy, ix = np.nonzero(fits)
    if len(iy) == 0:
        raise ScenarioError(f"{scenario.source}: goal.xy: the rover fits nowhere on the map")
    xy = np.column_stack([ix, iy]) * grid.cell_m + grid.origin_xy_m
    k = int(np.argmin(np.linalg.norm(xy - goal, axis=1)))
    if np.linalg.norm(xy[k] - goal) > MAX_START_OFFSET_M:
        raise ScenarioError(f"{scenario.source}: goal.xy: the rover (radius {rover_radius_m():.2f} m + "
                            f"rover.clearance_m) has no room within {MAX_START_OFFSET_M:g} m of the goal")
    return xy[k]


def rover_start_xy(scenario: Scenario, prior: PriorMap) -> np.ndarray:
    """Where the world places the rover (`start_xy` on the scenario's own grid)."""
    rc = scenario.rover
    return start_xy(scenario, ground_grid(prior, rc.path_cell_m, rc.max_slope_deg), rover_radius_m() + rc.clearance_m)


def blocked_pads(grid: GroundGrid, centres_xy, radius_m: float) -> GroundGrid:
    """The grid with these landing pads blocked (sites the vehicle sensed bad)."""
    ny, nx = grid.blocked.shape
    X, Y = np.meshgrid(grid.origin_xy_m[0] + grid.cell_m * np.arange(nx), grid.origin_xy_m[1] + grid.cell_m * np.arange(ny))
    blocked = grid.blocked.copy()
    for c in centres_xy:
        blocked |= np.hypot(X - c[0], Y - c[1]) <= radius_m
    return GroundGrid(blocked, grid.heights_m, grid.origin_xy_m, grid.cell_m)


def drive_cost(scenario: Scenario, length_m: float, duration_s: float | None = None) -> float:
    """land2goal of a drive in the scenario's cost model (planned: duration at the rover's speed)."""
    p = scenario.planner
    if p.cost_model == "time":
        return p.land2goal_factor * (length_m / scenario.rover.speed_mps if duration_s is None else duration_s)
    return p.land2goal_factor * length_m


def yaw_of(quat_wxyz: np.ndarray) -> float:
    w, x, y, z = quat_wxyz
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
