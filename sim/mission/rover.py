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
from numba import carray, cfunc, njit, types

from controller.native import call_void, fma, voidptr
from controller.pursuit import PURSUIT_COMMAND_ADDRESS, PurePursuit, PursuitConfig
from planner.ground import GroundGrid, drive_paths, ground_index, steep_cells, surface_length_m, truncate_path
from planner.paths import PathError, SpaceIndex
from sim.world.scenario import Scenario, ScenarioError
from sim.physics.stepping import TickHook
from sim.world.geometry import PriorMap
from sim.physics.vehicle import MODELS_DIR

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


# `Drive.state`: stop (the drive is over), arrived, metres driven, the last position, the last
# tick's time, and the stuck window's ring (oldest entry, entries).
(D_DONE, D_ARRIVED, D_DRIVEN, D_LAST_X, D_LAST_Y, D_LAST_Z, D_T_PREV, D_HEAD, D_COUNT) = range(9)


class Drive(TickHook):
    """The rover's drive after touchdown, one tick per control tick (a `sim.physics.stepping.TickHook`:
    the compiled loop runs `address`, Python `tick`, the same code): pure pursuit along
    `route_xy`, the odometer, and the stuck watch (less than STUCK_PROGRESS_M and no turn of
    STUCK_TURN_RAD over STUCK_WINDOW_S). `done` is set when it arrived or is stuck."""

    def __init__(self, data: mujoco.MjData, body_id: int, ctrl_ids, route_xy: np.ndarray, config: PursuitConfig,
                 t0_s: float, tick_s: float) -> None:
        self.pursuit = PurePursuit(route_xy, config)
        self.state = np.zeros(9)
        self.done = self.state[D_DONE:D_DONE + 1]
        self._xpos, self._xquat, self._ctrl = data.xpos[body_id], data.xquat[body_id], data.ctrl
        self.state[D_LAST_X:D_LAST_Z + 1] = self._xpos
        self.state[D_T_PREV] = t0_s
        self.window = np.zeros((int(STUCK_WINDOW_S / tick_s) + 3, 4))  # (t, x, y, yaw) per tick
        self.window[0] = (t0_s, self._xpos[0], self._xpos[1], yaw_of(self._xquat))
        self.state[D_COUNT] = 1
        self._ctrl_ids = np.array(ctrl_ids, dtype=np.int64)
        path, cum, seg_len, cfg, pursuit_state = self.pursuit.arrays
        self._out = np.zeros(6)
        self._arrays = (path, cum, seg_len, cfg, pursuit_state, self.state, self.window, self._xpos, self._xquat,
                        self._ctrl, self._ctrl_ids, self._out)
        # addresses are passed at run time: a constant would be frozen into the cached machine code
        self.descriptor = np.array([a.ctypes.data for a in self._arrays]
                                   + [len(path), len(self.window), len(self._ctrl), PURSUIT_COMMAND_ADDRESS],
                                   dtype=np.int64)
        self.address = _drive_tick_c.address
        self.length_m = self.pursuit.length_m

    def tick(self, t_s: float) -> None:
        _drive_tick_c.ctypes(self.descriptor.ctypes.data, t_s)

    @property
    def driven_m(self) -> float:
        return float(self.state[D_DRIVEN])

    @property
    def arrived(self) -> bool:
        return bool(self.state[D_ARRIVED])


@njit(cache=True)
def _drive_tick(path, cum, seg_len, cfg, pursuit_state, state, window, xpos, xquat, ctrl, ctrl_ids, out, pursuit, t_s):
    x, y, z = xpos[0], xpos[1], xpos[2]
    dx, dy, dz = x - state[D_LAST_X], y - state[D_LAST_Y], z - state[D_LAST_Z]
    state[D_DRIVEN] += math.sqrt(fma(dz, dz, fma(dy, dy, dx * dx)))  # np.linalg.norm to the bit
    state[D_LAST_X], state[D_LAST_Y], state[D_LAST_Z] = x, y, z
    w, qx, qy, qz = xquat[0], xquat[1], xquat[2], xquat[3]
    yaw = math.atan2(2.0 * (w * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    call_void(pursuit, (path.ctypes.data, path.shape[0], cum.ctypes.data, seg_len.ctypes.data, cum[cum.shape[0] - 1],
                        cfg.ctypes.data, pursuit_state.ctypes.data, x, y, yaw, t_s - state[D_T_PREV], out.ctypes.data))
    state[D_T_PREV] = t_s
    ctrl[ctrl_ids[0]], ctrl[ctrl_ids[1]] = out[0], out[1]
    state[D_ARRIVED] = out[5]
    n = window.shape[0]
    head, count = int(state[D_HEAD]), int(state[D_COUNT])
    if count == n:  # cannot happen at the sized capacity; keep the newest
        head, count = (head + 1) % n, count - 1
    tail = (head + count) % n
    window[tail, 0], window[tail, 1], window[tail, 2], window[tail, 3] = t_s, x, y, yaw
    count += 1
    while window[head, 0] < t_s - STUCK_WINDOW_S:
        head, count = (head + 1) % n, count - 1
    state[D_HEAD], state[D_COUNT] = head, count
    last = (head + count - 1) % n
    ta, xa, ya, yawa = window[head, 0], window[head, 1], window[head, 2], window[head, 3]
    tb, xb, yb, yawb = window[last, 0], window[last, 1], window[last, 2], window[last, 3]
    ex, ey = xb - xa, yb - ya
    stuck = (tb - ta >= STUCK_WINDOW_S - 1e-6 and math.sqrt(fma(ey, ey, ex * ex)) < STUCK_PROGRESS_M
             and abs((yawb - yawa + math.pi) % (2 * math.pi) - math.pi) < STUCK_TURN_RAD)
    state[D_DONE] = 1.0 if out[5] != 0.0 or stuck else 0.0


@cfunc(types.void(types.intp, types.float64), cache=True)
def _drive_tick_c(descriptor, t_s):
    """`_drive_tick` for the compiled loop (sim/stepping.py), by address: void(descriptor, t_s)."""
    d = carray(voidptr(descriptor), 16, np.int64)
    n_points, n_window, n_ctrl = d[12], d[13], d[14]
    f = np.float64
    _drive_tick(carray(voidptr(d[0]), (n_points, 2), f), carray(voidptr(d[1]), n_points, f),
                carray(voidptr(d[2]), n_points - 1, f), carray(voidptr(d[3]), 10, f), carray(voidptr(d[4]), 2, f),
                carray(voidptr(d[5]), 9, f), carray(voidptr(d[6]), (n_window, 4), f), carray(voidptr(d[7]), 3, f),
                carray(voidptr(d[8]), 4, f), carray(voidptr(d[9]), n_ctrl, f), carray(voidptr(d[10]), 2, np.int64),
                carray(voidptr(d[11]), 6, f), d[15], t_s)
