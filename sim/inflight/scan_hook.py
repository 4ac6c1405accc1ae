"""The in-flight scans and map updates inside the compiled flight loop (issue 29; docs/mapping.md).

At 5 Hz in the cruise both flight scanners cast their rays and the rays go into the occupancy map. Done in
Python, every scan returned from the compiled loop (sim/physics/stepping.py) and cost about 1 ms, most of
it the return and the calls around the kernels. `ScanHook` (a `sim.physics.stepping.TickHook`) runs
`perception.flight_kernel`'s compiled step at every control tick instead, and takes the tick in Python only
when a scan found something that needs it (`on_python`): a cell no prior structure explains turned
occupied (a change within the clearance of the leg?), a first return near a structure the prior lacks
(`first_seen_s`), the draws running low. With a correct prior map that is no tick at all.

The scanners draw from their own generators (pools drawn ahead: a uniform and a standard normal per beam
and scan), so no scan changes a flight with a correct prior map.
"""
from __future__ import annotations

import math

import numpy as np

from perception import flight_kernel as fk
from perception.flight_kernel import (POOL_SCANS, S_ASK, S_CANDIDATE, S_CAP_ACCEL, S_CAP_CLEAR_M, S_CAP_HIT,
                                      S_CAP_ON, S_CAP_RADIUS_M, S_CAP_RANGE_M, S_CAP_ROOM, S_CAP_SPEED,
                                      S_CAP_SUSPEND_S, S_CAP_VMAX, S_CEILING_M,
                                      S_CEILING_SLACK_M, S_CHANGES, S_FLOOR_TOL_M, S_LAST_T, S_LOOK_AHEAD_S, S_N_BOXES,
                                      S_N_FREED, S_N_LOOK, S_NEXT_S, S_ON, S_PERIOD_S, S_POOL_AT, S_POOL_SCANS,
                                      S_PYTHON, S_REFILL, S_SCANS, S_TOTAL_CHANGES, STATE_SIZE)
from perception.flight_scan import ScannerRays
from perception.occupancy import INTEGRATE_ADDRESS, OccupancyMap
from perception.raycast import FLIGHT_RAYS_ADDRESS
from sim.physics.stepping import F_EST_TIME, TickHook, mujoco_address

_MJ_OBJECT_VELOCITY = mujoco_address("mj_objectVelocity")


class ScanHook(TickHook):
    """Both flight scanners and the occupancy map, one compiled step per control tick (see the module
    docstring). `on_python()` is called by whoever holds the tick when `wants_python`: it tops the pools
    up, then the mission's handler reads `newly_occupied()`, `take_freed()`, `candidate_ends_m()`.
    `start(t0, look_t, look_p)` turns the scans on (the scanners' clock from `t0`, looking along the
    samples), `look(...)` changes where they look, `stop()` turns them off."""

    def __init__(self, scanners, omap: OccupancyMap, floor_m: np.ndarray, floor_tolerance_m: float,
                 ceiling_m: float | None, ceiling_slack_m: float, period_s: float, look_ahead_s: float,
                 flight, world, unmapped_boxes: np.ndarray, explained: np.ndarray, on_python,
                 trusted: np.ndarray | None = None, cap=None) -> None:
        from controller.state import ESTIMATE_LAYOUT

        if (ESTIMATE_LAYOUT["body_rate_radps"][0], ESTIMATE_LAYOUT["quaternion_wxyz"][0],
                ESTIMATE_LAYOUT["position_m"][0], ESTIMATE_LAYOUT["velocity_mps"][0]) != (
                fk.EST_RATE, fk.EST_QUATERNION, fk.EST_POSITION, fk.EST_VELOCITY):
            raise ImportError("perception.flight_kernel's estimate offsets disagree with controller.state")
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
        nz, ny, nx = omap.shape
        self.params = np.array([omap.origin_m[0], omap.origin_m[1], omap.cell_m, h.config.scan_period_s,
                                v.config.scan_period_s, *self.n_beams, omap.origin_m[2], nx, ny, nz],
                               dtype=np.float64)
        # The speed cap along the path as seen free (`cap`: clearance, tube radius, deceleration, range):
        # off until `trust_prior(False)`.
        if cap is not None:
            s[S_CAP_CLEAR_M], s[S_CAP_RADIUS_M], s[S_CAP_ACCEL], s[S_CAP_RANGE_M] = cap
        else:
            s[S_CAP_ACCEL], s[S_CAP_RANGE_M] = 1.0, 0.0
        s[S_CAP_SUSPEND_S] = -math.inf
        self.occ, self.seen = omap.state, omap.seen
        self.trusted = (np.zeros(omap.logodds.size, np.uint8) if trusted is None
                        else np.ascontiguousarray(trusted, dtype=np.uint8).reshape(-1))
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
        self._est_time = flight._loop.floats[F_EST_TIME:F_EST_TIME + 1]  # the estimate's time, as the loop keeps it
        self._arrays_fixed = (self.state, self.params, flight.vehicle.estimate.packed, self._est_time,
                              self._xpos, self._xquat, self.twist)
        self._on_python = on_python
        self.address = fk.SCAN_TICK_ADDRESS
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
                     self.explained.ctypes.data, self.explained.size, self.freed.ctypes.data,
                     self.occ.ctypes.data, self.seen.ctypes.data, self.trusted.ctypes.data], dtype=np.int64)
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
        self.state[S_ASK] = 0.0

    def ask_after_next_scan(self) -> None:
        """Hand the tick to Python after the next scan (the first in the cruise), whatever it finds."""
        self.state[S_ASK] = 1.0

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
        fk.scan_tick(self.descriptor, t_s)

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

    # ------------------------------------------------------------ the speed cap
    def trust_prior(self, trusted: bool) -> None:
        """False: the flight found the prior map wrong, so from now on only space the flight's rays saw free
        counts as free for the speed cap (`flight_kernel.cap_check`)."""
        self.state[S_CAP_ON] = 0.0 if trusted else 1.0

    @property
    def cap_on(self) -> bool:
        return bool(self.state[S_CAP_ON])

    @property
    def cap_hit(self) -> bool:
        """The last scan found the reference too fast for the range seen free along it."""
        return bool(self.state[S_CAP_HIT])

    def cap_reading(self) -> tuple[float, float, float]:
        """(reference speed over the next period, the speed that fits, the range seen free) of the last check."""
        s = self.state
        return float(s[S_CAP_VMAX]), float(s[S_CAP_SPEED]), float(s[S_CAP_ROOM])

    def suspend_cap(self, until_s: float) -> None:
        """No cap until `until_s` (the path ahead runs where no scanner looks from where the vehicle is)."""
        self.state[S_CAP_SUSPEND_S] = until_s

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
            s[S_PYTHON] = s[S_CANDIDATE] = s[S_CHANGES] = s[S_CAP_HIT] = 0.0
