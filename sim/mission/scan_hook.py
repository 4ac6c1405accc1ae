"""The in-flight scans and map updates inside the compiled flight loop (issue 29; docs/mapping.md).

At 10 Hz in the cruise both flight scanners cast their rays and the rays go into the occupancy map. Done
in Python, every scan returned from the compiled loop (sim/physics/stepping.py) and cost about 1 ms, most
of it the return and the calls around the kernels: twice the bare physics of a simulated second of
cruise. Here one compiled tick hook (`ScanHook`, a `sim.physics.stepping.TickHook`) does it at the tick a
scan is due: the scanner's clock, the cruise-floor test, the true and estimated poses of the scan, the
vertical scanner turned towards where the path goes next, both scanners' rays
(`perception.raycast.flight_rays_c`), returns from the ceiling made into rays that clear short of it,
and the map update with its extrusion (`perception.occupancy.integrate_c`), all by C address. It hands
the tick to Python (`wants_python`) only when something needs it: a cell turned occupied or free (is it
a prior structure seen in part of a cell, or a change within the clearance of the leg?), a return near a
structure the prior lacks that has not been seen yet (its `first_seen_s`, checked exactly in Python), or
its random draws running low. With a correct prior map that is a few ticks per flight.

The scanners draw from their own generators (pools drawn ahead: a uniform and a standard normal per beam
and scan), so no scan changes a flight with a correct prior map.
"""
from __future__ import annotations

import math

import numpy as np
from numba import carray, cfunc, njit, types

from controller.native import call_void, voidptr
from perception.flight_scan import ScannerRays
from perception.occupancy import INTEGRATE_ADDRESS, OccupancyMap
from perception.raycast import FLIGHT_RAYS_ADDRESS, FLIGHT_RAYS_SIZE, FR_NORMAL, FR_UNIFORM, MOTION_SIZE
from sim.physics.stepping import F_EST_TIME, TickHook, mujoco_address

# `ScanHook.state`
(S_PYTHON, S_ON, S_NEXT_S, S_PERIOD_S, S_REFILL, S_CANDIDATE, S_CHANGES, S_SCANS, S_POOL_AT, S_POOL_SCANS,
 S_FLOOR_TOL_M, S_CEILING_M, S_CEILING_SLACK_M, S_LOOK_AHEAD_S, S_N_LOOK, S_LAST_T, S_SKIPPED, S_N_BOXES,
 S_N_FREED, S_TOTAL_CHANGES) = range(20)
STATE_SIZE = 20
# `ScanHook.params`: the grid (origin x, y; cell), each scanner's scan duration and beams.
P_OX, P_OY, P_CELL, P_PERIOD0, P_PERIOD1, P_N0, P_N1 = range(7)
PARAMS_SIZE = 7
# Scans drawn ahead in the pools (Python tops them up whenever it has the tick, and when they run out).
POOL_SCANS = 256
# Below this horizontal distance to where the reference is LOOK_AHEAD_S ahead, the scanner looks at its end.
LOOK_MIN_M = 0.5
# Estimate offsets in controller.state's packed estimate (checked in ScanHook against ESTIMATE_LAYOUT).
_EST_RATE, _EST_QUATERNION, _EST_POSITION, _EST_VELOCITY = 0, 6, 10, 13
_MJ_OBJECT_VELOCITY = mujoco_address("mj_objectVelocity")
_MJOBJ_BODY = 1
# The descriptor (int64) of `_scan_tick_c`.
(H_STATE, H_PARAMS, H_PACKED, H_LOOP_FLOATS, H_XPOS, H_XQUAT, H_TWIST, H_MODEL, H_DATA, H_BODY, H_MOTION0,
 H_MOTION1, H_MOUNT0, H_BASE_MOUNT1, H_MOUNT1, H_DESC0, H_DESC1, H_POOL_U0, H_POOL_U1, H_POOL_N0, H_POOL_N1,
 H_INT_DESC, H_INT_OUT, H_ORIGINS, H_ENDS, H_HIT, H_FLOOR, H_NY, H_NX, H_LOOK_T, H_LOOK_P, H_N_LOOK_CAP,
 H_BOXES, H_BOX_SEEN, H_N_RAYS, H_OBJECT_VELOCITY, H_FLIGHT_RAYS, H_INTEGRATE, H_CHANGED, H_N_CHANGED,
 H_EXPLAINED, H_N_CELLS, H_FREED) = range(43)
DESCRIPTOR_SIZE = 43
# Addresses (of MuJoCo's function and the kernels) are passed at run time in the descriptor: a constant
# would be frozen into the cached machine code, and be wrong in the next process.


@njit(cache=True)
def _look_yaw(state, look_t, look_p, quat, ex, ey, ez, t):
    """The vertical scanner's turn about the body's z axis towards where the reference is LOOK_AHEAD_S
    ahead (its end when that is under LOOK_MIN_M away); 0 when there is nowhere to look."""
    n = int(state[S_N_LOOK])
    if n == 0:
        return 0.0
    at = min(t + state[S_LOOK_AHEAD_S], look_t[n - 1])
    k = 0
    while k + 1 < n and look_t[k + 1] <= at:
        k += 1
    if k + 1 < n and look_t[k + 1] > look_t[k]:
        f = (at - look_t[k]) / (look_t[k + 1] - look_t[k])
        ax = look_p[k, 0] + f * (look_p[k + 1, 0] - look_p[k, 0]) - ex
        ay = look_p[k, 1] + f * (look_p[k + 1, 1] - look_p[k, 1]) - ey
        az = look_p[k, 2] + f * (look_p[k + 1, 2] - look_p[k, 2]) - ez
    else:
        ax, ay, az = look_p[k, 0] - ex, look_p[k, 1] - ey, look_p[k, 2] - ez
    if math.hypot(ax, ay) < LOOK_MIN_M:
        ax, ay, az = look_p[n - 1, 0] - ex, look_p[n - 1, 1] - ey, look_p[n - 1, 2] - ez
    if math.hypot(ax, ay) < 1e-9:
        return 0.0
    # into the body frame: R(q)^T a
    w, x, y, z = quat[0], quat[1], quat[2], quat[3]
    nq = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / nq, x / nq, y / nq, z / nq
    bx = (1 - 2 * (y * y + z * z)) * ax + 2 * (x * y + w * z) * ay + 2 * (x * z - w * y) * az
    by = 2 * (x * y - w * z) * ax + (1 - 2 * (x * x + z * z)) * ay + 2 * (y * z + w * x) * az
    if math.hypot(bx, by) < 1e-9:
        return 0.0
    return math.atan2(by, bx)


@njit(cache=True)
def _motion(motion, xpos, xquat, twist, packed, t, est_t, period):
    """`flight_rays`' motion of one scan from tick time `t`: the true pose and world twist (reference time
    `t`), the estimate (reference time `est_t`, body rates)."""
    for i in range(3):
        motion[i] = xpos[i]
        motion[7 + i] = twist[3 + i]
        motion[10 + i] = twist[i]
        motion[13 + i] = packed[_EST_POSITION + i]
        motion[20 + i] = packed[_EST_VELOCITY + i]
        motion[23 + i] = packed[_EST_RATE + i]
    for i in range(4):
        motion[3 + i] = xquat[i]
        motion[16 + i] = packed[_EST_QUATERNION + i]
    motion[26], motion[27] = 0.0, period
    motion[28], motion[29] = t - est_t, t + period - est_t


@njit(cache=True)
def _scan_tick(state, params, packed, loop_floats, xpos, xquat, twist, model, data, body, motion0, motion1,
               mount0, base_mount1, mount1, desc0, desc1, pool_u0, pool_u1, pool_n0, pool_n1, int_desc, int_out,
               origins, ends, hit, floor, look_t, look_p, boxes, box_seen, object_velocity, flight_rays, integrate,
               changed, explained, freed, t):
    if state[S_ON] == 0.0 or t < state[S_NEXT_S] - 1e-9:
        return
    if state[S_POOL_AT] >= state[S_POOL_SCANS]:
        state[S_REFILL] = 1.0  # Python tops the pools up and runs this tick again
        state[S_PYTHON] = 1.0
        return
    while state[S_NEXT_S] <= t + 1e-9:
        state[S_NEXT_S] += state[S_PERIOD_S]
    ex, ey, ez = packed[_EST_POSITION], packed[_EST_POSITION + 1], packed[_EST_POSITION + 2]
    # Only in the cruise: below the cruise floor (the climb off a pad, the descent onto a hover point) the
    # vertical scanner's blind wedge faces the way it goes and no path could be planned from there.
    cell = params[P_CELL]
    ix = int(np.rint((ex - params[P_OX]) / cell))
    iy = int(np.rint((ey - params[P_OY]) / cell))
    if not (0 <= ix < floor.shape[1] and 0 <= iy < floor.shape[0]) or ez < floor[iy, ix] - state[S_FLOOR_TOL_M]:
        state[S_SKIPPED] += 1.0
        return
    call_void(object_velocity, (model, data, np.int32(_MJOBJ_BODY), np.int32(body), twist.ctypes.data,
                                    np.int32(0)))
    est_t = loop_floats[F_EST_TIME]
    _motion(motion0, xpos, xquat, twist, packed, t, est_t, params[P_PERIOD0])
    _motion(motion1, xpos, xquat, twist, packed, t, est_t, params[P_PERIOD1])
    yaw = _look_yaw(state, look_t, look_p, packed[_EST_QUATERNION:_EST_QUATERNION + 4], ex, ey, ez, t)
    # the vertical scanner's mount turned by `yaw` about its own z: q_mount * (cos yaw/2, 0, 0, sin yaw/2)
    c, s = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    a0, a1, a2, a3 = base_mount1[3], base_mount1[4], base_mount1[5], base_mount1[6]
    mount1[0], mount1[1], mount1[2] = base_mount1[0], base_mount1[1], base_mount1[2]
    mount1[3], mount1[4], mount1[5], mount1[6] = a0 * c - a3 * s, a1 * c + a2 * s, a2 * c - a1 * s, a3 * c + a0 * s
    at = int(state[S_POOL_AT])
    n0, n1 = int(params[P_N0]), int(params[P_N1])
    desc0[FR_UNIFORM], desc0[FR_NORMAL] = pool_u0.ctypes.data + 8 * at * n0, pool_n0.ctypes.data + 8 * at * n0
    desc1[FR_UNIFORM], desc1[FR_NORMAL] = pool_u1.ctypes.data + 8 * at * n1, pool_n1.ctypes.data + 8 * at * n1
    state[S_POOL_AT] += 1.0
    call_void(flight_rays, (desc0.ctypes.data,))
    call_void(flight_rays, (desc1.ctypes.data,))
    # Returns from the ceiling are no obstacle (the planner's space ends under it): rays that clear the
    # space up to a cell short of it and mark nothing. Marked, the extrusion of new structures would fill
    # every column under them (phantom walls from floor to ceiling).
    ceiling = state[S_CEILING_M]
    n = origins.shape[0]
    if ceiling == ceiling:
        top = ceiling - state[S_CEILING_SLACK_M]
        for k in range(n):
            if hit[k] and ends[k, 2] >= top:
                dx, dy, dz = ends[k, 0] - origins[k, 0], ends[k, 1] - origins[k, 1], ends[k, 2] - origins[k, 2]
                length = math.sqrt(dx * dx + dy * dy + dz * dz)
                back = min(length, cell) / max(length, 1e-9)
                ends[k, 0] -= dx * back
                ends[k, 1] -= dy * back
                ends[k, 2] -= dz * back
                hit[k] = False
    call_void(integrate, (int_desc.ctypes.data,))
    state[S_SCANS] += 1.0
    state[S_LAST_T] = t
    changes = int(int_out[1])
    state[S_CHANGES] = changes
    state[S_TOTAL_CHANGES] += changes
    # Python is needed for a cell turned occupied that no prior structure (nor the ceiling) explains; cells
    # turned free are kept for it (the live index keeps them occupied until it is rebuilt at a replan).
    nf = int(state[S_N_FREED])
    for j in range(changes):
        v = changed[j]
        if v > 0:
            if explained[v - 1] == 0:
                state[S_PYTHON] = 1.0
        else:
            freed[nf] = -v - 1
            nf += 1
    state[S_N_FREED] = nf
    if 2 * nf > freed.shape[0]:
        state[S_PYTHON] = 1.0  # before the next scan could overflow it
    # A return inside the box around a structure the prior lacks and no scan has hit yet: Python checks it.
    nb = int(state[S_N_BOXES])
    for b in range(nb):
        if box_seen[b] != 0.0:
            continue
        for k in range(n):
            if (hit[k] and boxes[b, 0] <= ends[k, 0] <= boxes[b, 3] and boxes[b, 1] <= ends[k, 1] <= boxes[b, 4]
                    and boxes[b, 2] <= ends[k, 2] <= boxes[b, 5]):
                state[S_CANDIDATE] = 1.0
                state[S_PYTHON] = 1.0
                break


@cfunc(types.void(types.intp, types.float64), cache=True)
def _scan_tick_c(descriptor, t_s):
    """`_scan_tick` for the compiled loop (sim/physics/stepping.py), by address: void(descriptor, t_s)."""
    d = carray(voidptr(descriptor), DESCRIPTOR_SIZE, np.int64)
    f = np.float64
    n, ny, nx, nl = d[H_N_RAYS], d[H_NY], d[H_NX], d[H_N_LOOK_CAP]
    p = carray(voidptr(d[H_PARAMS]), PARAMS_SIZE, f)
    n0, n1 = int(p[P_N0]), int(p[P_N1])
    state = carray(voidptr(d[H_STATE]), STATE_SIZE, f)
    pool = int(state[S_POOL_SCANS])
    nb = max(int(state[S_N_BOXES]), 1)
    _scan_tick(state, p, carray(voidptr(d[H_PACKED]), 16, f), carray(voidptr(d[H_LOOP_FLOATS]), 20, f),
               carray(voidptr(d[H_XPOS]), 3, f), carray(voidptr(d[H_XQUAT]), 4, f), carray(voidptr(d[H_TWIST]), 6, f),
               d[H_MODEL], d[H_DATA], d[H_BODY], carray(voidptr(d[H_MOTION0]), MOTION_SIZE, f),
               carray(voidptr(d[H_MOTION1]), MOTION_SIZE, f), carray(voidptr(d[H_MOUNT0]), 7, f),
               carray(voidptr(d[H_BASE_MOUNT1]), 7, f), carray(voidptr(d[H_MOUNT1]), 7, f),
               carray(voidptr(d[H_DESC0]), FLIGHT_RAYS_SIZE, np.int64),
               carray(voidptr(d[H_DESC1]), FLIGHT_RAYS_SIZE, np.int64),
               carray(voidptr(d[H_POOL_U0]), pool * n0, f), carray(voidptr(d[H_POOL_U1]), pool * n1, f),
               carray(voidptr(d[H_POOL_N0]), pool * n0, f), carray(voidptr(d[H_POOL_N1]), pool * n1, f),
               carray(voidptr(d[H_INT_DESC]), 19, np.int64), carray(voidptr(d[H_INT_OUT]), 2, f),
               carray(voidptr(d[H_ORIGINS]), (n, 3), f), carray(voidptr(d[H_ENDS]), (n, 3), f),
               carray(voidptr(d[H_HIT]), n, np.bool_), carray(voidptr(d[H_FLOOR]), (ny, nx), f),
               carray(voidptr(d[H_LOOK_T]), nl, f), carray(voidptr(d[H_LOOK_P]), (nl, 3), f),
               carray(voidptr(d[H_BOXES]), (nb, 6), f), carray(voidptr(d[H_BOX_SEEN]), nb, f), d[H_OBJECT_VELOCITY],
               d[H_FLIGHT_RAYS], d[H_INTEGRATE], carray(voidptr(d[H_CHANGED]), d[H_N_CHANGED], np.int64),
               carray(voidptr(d[H_EXPLAINED]), d[H_N_CELLS], np.uint8), carray(voidptr(d[H_FREED]), d[H_N_CHANGED], np.int64),
               t_s)


class ScanHook(TickHook):
    """Both flight scanners and the occupancy map, one compiled step per control tick (see the module
    docstring). `on_python()` is called by whoever holds the tick when `wants_python`: it reads `changes()`,
    `candidate_ends_m()` and tops the pools up. `start(t0, look_t, look_p)` turns the scans on (the
    scanners' clock from `t0`, looking along the samples), `look(...)` changes where they look, `stop()`
    turns them off."""

    def __init__(self, scanners, omap: OccupancyMap, floor_m: np.ndarray, floor_tolerance_m: float,
                 ceiling_m: float | None, ceiling_slack_m: float, period_s: float, look_ahead_s: float,
                 flight, world, unmapped_boxes: np.ndarray, explained: np.ndarray, on_python) -> None:
        from controller.state import ESTIMATE_LAYOUT

        if (ESTIMATE_LAYOUT["body_rate_radps"][0], ESTIMATE_LAYOUT["quaternion_wxyz"][0],
                ESTIMATE_LAYOUT["position_m"][0], ESTIMATE_LAYOUT["velocity_mps"][0]) != (
                _EST_RATE, _EST_QUATERNION, _EST_POSITION, _EST_VELOCITY):
            raise ImportError("sim.mission.scan_hook's estimate offsets disagree with controller.state")
        h, v = scanners
        self.rngs = (h.rng, v.rng)
        self.n_beams = (h.config.beams, v.config.beams)
        n = sum(self.n_beams)
        self.origins, self.ends = np.zeros((n, 3)), np.zeros((n, 3))
        self.hit = np.zeros(n, dtype=np.bool_)
        self.state = np.zeros(STATE_SIZE)
        self.done = np.zeros(1)  # never a stop condition
        self.python_flag = self.state[S_PYTHON:S_PYTHON + 1]
        s = self.state
        s[S_PERIOD_S], s[S_NEXT_S] = period_s, math.inf
        s[S_FLOOR_TOL_M], s[S_CEILING_M] = floor_tolerance_m, math.nan if ceiling_m is None else ceiling_m
        s[S_CEILING_SLACK_M], s[S_LOOK_AHEAD_S] = ceiling_slack_m, look_ahead_s
        s[S_POOL_SCANS] = POOL_SCANS
        self.params = np.array([omap.origin_m[0], omap.origin_m[1], omap.cell_m, h.config.scan_period_s,
                                v.config.scan_period_s, *self.n_beams], dtype=np.float64)
        self.pools_u = [np.zeros(POOL_SCANS * k) for k in self.n_beams]
        self.pools_n = [np.zeros(POOL_SCANS * k) for k in self.n_beams]
        self.refill()
        self.scanner_arrays = [ScannerRays(lidar, world.data, self.origins[a:b], self.ends[a:b], self.hit[a:b])
                               for lidar, (a, b) in ((h, (0, self.n_beams[0])), (v, (self.n_beams[0], n)))]
        self.base_mount1 = self.scanner_arrays[1].mount.copy()
        budget = omap.ray_budget(n, max(h.config.max_range_m, v.config.max_range_m))
        self.touched = np.zeros(budget, np.int64)
        self.changed = np.zeros(budget + omap.shape[0] * n, np.int64)
        self.int_out = np.zeros(2)
        # twice a scan's worth: Python takes them when half full
        self.freed = np.zeros(2 * self.changed.size, np.int64)
        self.explained = np.ascontiguousarray(explained, dtype=np.uint8).reshape(-1)
        if self.explained.size != omap.logodds.size:
            raise ValueError("explained: one flag per cell of the map")
        self.int_desc = omap.flight_descriptor(self.origins, self.ends, self.hit, self.touched, self.changed,
                                               self.int_out)
        self.floor = np.ascontiguousarray(floor_m, dtype=np.float64)
        self.look_t, self.look_p = np.zeros(1), np.zeros((1, 3))
        self.twist = np.zeros(6)
        boxes = np.asarray(unmapped_boxes, float).reshape(-1, 6)
        s[S_N_BOXES] = len(boxes)
        self.boxes = np.ascontiguousarray(boxes if len(boxes) else np.zeros((1, 6)))
        self.box_seen = np.zeros(len(self.boxes))
        d = world.data
        self._keep = (flight, world)
        body = world.vehicle_body_id
        self._xpos, self._xquat = d.xpos[body], d.xquat[body]
        self._arrays_fixed = (self.state, self.params, flight.vehicle.estimate.packed, flight._loop.floats,
                              self._xpos, self._xquat, self.twist)
        self._on_python = on_python
        self.address = _scan_tick_c.address
        self._build_descriptor(world, body)

    def _build_descriptor(self, world, body: int) -> None:
        sa0, sa1 = self.scanner_arrays
        look_cap = len(self.look_t)
        fixed = [a.ctypes.data for a in self._arrays_fixed]
        self.descriptor = np.array(
            fixed + [world.model._address, world.data._address, body, sa0.motion.ctypes.data, sa1.motion.ctypes.data,
                     sa0.mount.ctypes.data, self.base_mount1.ctypes.data, sa1.mount.ctypes.data,
                     sa0.descriptor.ctypes.data, sa1.descriptor.ctypes.data, self.pools_u[0].ctypes.data,
                     self.pools_u[1].ctypes.data, self.pools_n[0].ctypes.data, self.pools_n[1].ctypes.data,
                     self.int_desc.ctypes.data, self.int_out.ctypes.data, self.origins.ctypes.data,
                     self.ends.ctypes.data, self.hit.ctypes.data, self.floor.ctypes.data, self.floor.shape[0],
                     self.floor.shape[1], self.look_t.ctypes.data, self.look_p.ctypes.data, look_cap,
                     self.boxes.ctypes.data, self.box_seen.ctypes.data, len(self.hit), _MJ_OBJECT_VELOCITY,
                     FLIGHT_RAYS_ADDRESS, INTEGRATE_ADDRESS, self.changed.ctypes.data, self.changed.size,
                     self.explained.ctypes.data, self.explained.size, self.freed.ctypes.data], dtype=np.int64)
        self._world_body = (world, body)

    # ------------------------------------------------------------ Python's side
    def refill(self) -> None:
        """The pools from the scanners' generators, drawn afresh (the used part is discarded)."""
        for k in range(2):
            rng = self.rngs[k]
            self.pools_u[k][:] = rng.random(self.pools_u[k].size)
            self.pools_n[k][:] = rng.standard_normal(self.pools_n[k].size)
        self.state[S_POOL_AT] = 0.0

    def start(self, t0_s: float, look_t_s: np.ndarray, look_m: np.ndarray) -> None:
        p = self.state[S_PERIOD_S]
        self.state[S_NEXT_S] = p * math.ceil(t0_s / p - 1e-9)
        self.state[S_ON] = 1.0
        self.look(look_t_s, look_m)

    def stop(self) -> None:
        self.state[S_ON] = 0.0
        self.state[S_NEXT_S] = math.inf

    def look(self, look_t_s: np.ndarray, look_m: np.ndarray) -> None:
        """Where the vertical scanner looks: the reference's samples (times, positions)."""
        t = np.ascontiguousarray(look_t_s, dtype=np.float64).reshape(-1)
        p = np.ascontiguousarray(look_m, dtype=np.float64).reshape(-1, 3)
        if len(t) > len(self.look_t):
            self.look_t, self.look_p = np.zeros(2 * len(t)), np.zeros((2 * len(t), 3))
            self._build_descriptor(*self._world_body)
        self.look_t[:len(t)], self.look_p[:len(t)] = t, p
        self.state[S_N_LOOK] = len(t)

    @property
    def wants_python(self) -> bool:
        return bool(self.state[S_PYTHON])

    @property
    def scans(self) -> int:
        return int(self.state[S_SCANS])

    @property
    def last_scan_s(self) -> float:
        return float(self.state[S_LAST_T])

    def tick(self, t_s: float) -> None:
        _scan_tick_c.ctypes(self.descriptor.ctypes.data, t_s)

    def newly_occupied(self) -> np.ndarray:
        """The flat cells the last scan turned occupied."""
        ch = self.changed[:int(self.state[S_CHANGES])]
        return np.unique(ch[ch > 0] - 1)

    def take_freed(self) -> np.ndarray:
        """The flat cells turned free since the last call."""
        n = int(self.state[S_N_FREED])
        self.state[S_N_FREED] = 0.0
        return self.freed[:n].copy()

    @property
    def total_changes(self) -> int:
        return int(self.state[S_TOTAL_CHANGES])

    def candidate_ends_m(self) -> np.ndarray:
        """The last scan's returns (k, 3)."""
        return self.ends[self.hit]

    def mark_seen(self, box: int) -> None:
        self.box_seen[box] = 1.0

    def on_python(self, flight) -> None:
        """The hook's tick, finished in Python: pools topped up (and the tick's scan run), then the mission's
        own handling of what the scan found (`on_python(self)`), which may raise to end the run."""
        s = self.state
        if s[S_REFILL]:
            s[S_REFILL] = 0.0
            s[S_PYTHON] = 0.0
            self.refill()
            self.tick(flight.t)
            if not s[S_PYTHON]:
                return
        try:
            self._on_python(self)
        finally:
            s[S_PYTHON] = s[S_CANDIDATE] = s[S_CHANGES] = 0.0
