"""The ground robot in MuJoCo: its model's facts and its drive, one tick of the compiled closed loop.

`models/rover.xml` holds the rover only (as `models/quadrotor.xml` the
vehicle); a mission world attaches it under `ROVER_PREFIX`
(`sim/world/build.py`, which also decides where it waits). `Drive` steers it
after touchdown: `controller.pursuit.PurePursuit` along a planned path over
the height field, the odometer and the stuck watch, as a
`sim.physics.stepping.TickHook` (the compiled loop runs `address`, Python
`tick`, the same code). Where it drives is planned in `sim/mission/rover.py`.
"""
from __future__ import annotations

import functools
import math

import mujoco
import numpy as np
from numba import carray, cfunc, njit, types

from controller.native import call_void, fma, voidptr
from controller.pursuit import (C_WHEEL_MAX, C_WHEEL_RADIUS, CONFIG_SIZE, PURSUIT_COMMAND_ADDRESS, PurePursuit,
                               PursuitConfig)
from sim.physics.stepping import TickHook
from sim.physics.vehicle import MODELS_DIR

ROVER_XML = MODELS_DIR / "rover.xml"
ROVER_BODY = "rover"
ROVER_ACTUATORS = ("left", "right")
# Names of the rover in a mission world (sim/world/build.py attaches it under this prefix).
ROVER_PREFIX = "rover/"
WHEEL_RADIUS_M = 0.1
# Progress below this over STUCK_WINDOW_S (and no turning on the spot) is a stuck rover.
STUCK_WINDOW_S = 5.0
STUCK_PROGRESS_M = 0.2
STUCK_TURN_RAD = 0.3
# Odometry beyond what the wheels can roll: the metres driven may not exceed the top speed times the time
# driven by more than this factor and these metres (terrain bumps, the settling at the start). More is not
# a drive but a simulation that diverged (a rover fallen off the world's edge "drives" 0.5 g t^2): the
# drive ends at once and the mission outcome says so, never a cost.
ODOMETRY_SPEED_FACTOR = 1.1
ODOMETRY_SLACK_M = 0.5
# The drive's track (time, position, attitude) is sampled this often, for the run folder (docs/recording.md).
TRACK_PERIOD_S = 0.05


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


def yaw_of(quat_wxyz: np.ndarray) -> float:
    w, x, y, z = quat_wxyz
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


# `Drive.state`: stop (the drive is over), arrived, metres driven, the last position, the last
# tick's time, the stuck window's ring (oldest entry, entries), the drive's start time,
# whether its odometry became impossible (ODOMETRY_SPEED_FACTOR), and the track's samples so far
# and the time the next is due.
(D_DONE, D_ARRIVED, D_DRIVEN, D_LAST_X, D_LAST_Y, D_LAST_Z, D_T_PREV, D_HEAD, D_COUNT, D_T0,
 D_IMPOSSIBLE, D_TRACK_N, D_TRACK_NEXT_T) = range(13)
STATE_SIZE = 13


class Drive(TickHook):
    """The rover's drive after touchdown, one tick per control tick (a `sim.physics.stepping.TickHook`:
    the compiled loop runs `address`, Python `tick`, the same code): pure pursuit along
    `route_xy`, the odometer, and the stuck watch (less than STUCK_PROGRESS_M and no turn of
    STUCK_TURN_RAD over STUCK_WINDOW_S), and the odometry check (`impossible`: more metres than the
    wheels' top speed allows, ODOMETRY_SPEED_FACTOR). `done` is set when it arrived, is stuck or its
    odometry is impossible. `track()` holds its pose every TRACK_PERIOD_S for up to `track_s` seconds."""

    def __init__(self, data: mujoco.MjData, body_id: int, ctrl_ids, route_xy: np.ndarray, config: PursuitConfig,
                 t0_s: float, tick_s: float, track_s: float = 0.0) -> None:
        self.pursuit = PurePursuit(route_xy, config)
        self.state = np.zeros(STATE_SIZE)
        self.done = self.state[D_DONE:D_DONE + 1]
        self._xpos, self._xquat, self._ctrl = data.xpos[body_id], data.xquat[body_id], data.ctrl
        self.state[D_LAST_X:D_LAST_Z + 1] = self._xpos
        self.state[D_T_PREV] = self.state[D_T0] = t0_s
        self.top_speed_mps = config.max_wheel_speed_radps * config.wheel_radius_m
        self.window = np.zeros((int(STUCK_WINDOW_S / tick_s) + 3, 4))  # (t, x, y, yaw) per tick
        self.window[0] = (t0_s, self._xpos[0], self._xpos[1], yaw_of(self._xquat))
        self.state[D_COUNT] = 1
        self._ctrl_ids = np.array(ctrl_ids, dtype=np.int64)
        path, cum, seg_len, cfg, pursuit_state = self.pursuit.arrays
        self._out = np.zeros(6)
        # (t, x, y, z, qw, qx, qy, qz) rows; the first at t0, where it waited
        self._track = np.zeros((int(math.ceil(track_s / TRACK_PERIOD_S)) + 2, 8))
        self._track[0] = (t0_s, *self._xpos, *self._xquat)
        self.state[D_TRACK_N], self.state[D_TRACK_NEXT_T] = 1, t0_s + TRACK_PERIOD_S
        self._arrays = (path, cum, seg_len, cfg, pursuit_state, self.state, self.window, self._xpos, self._xquat,
                        self._ctrl, self._ctrl_ids, self._out, self._track)
        # addresses are passed at run time: a constant would be frozen into the cached machine code
        self.descriptor = np.array([a.ctypes.data for a in self._arrays]
                                   + [len(path), len(self.window), len(self._ctrl), PURSUIT_COMMAND_ADDRESS,
                                      len(self._track)], dtype=np.int64)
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

    def track(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The drive's samples so far: time (k,), position (k, 3), attitude quaternion wxyz (k, 4)."""
        rows = self._track[:int(self.state[D_TRACK_N])].copy()
        return rows[:, 0], rows[:, 1:4], rows[:, 4:8]

    @property
    def impossible(self) -> bool:
        """The odometry ran beyond the top speed: the simulation diverged (ODOMETRY_SPEED_FACTOR)."""
        return bool(self.state[D_IMPOSSIBLE])


@njit(cache=True)
def _drive_tick(path, cum, seg_len, cfg, pursuit_state, state, window, xpos, xquat, ctrl, ctrl_ids, out, track,
                pursuit, t_s):
    x, y, z = xpos[0], xpos[1], xpos[2]
    k = int(state[D_TRACK_N])
    if k < track.shape[0] and t_s >= state[D_TRACK_NEXT_T] - 1e-9:
        track[k, 0], track[k, 1], track[k, 2], track[k, 3] = t_s, x, y, z
        track[k, 4], track[k, 5], track[k, 6], track[k, 7] = xquat[0], xquat[1], xquat[2], xquat[3]
        state[D_TRACK_N] = k + 1
        state[D_TRACK_NEXT_T] += TRACK_PERIOD_S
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
    top = cfg[C_WHEEL_MAX] * cfg[C_WHEEL_RADIUS]
    if state[D_DRIVEN] > ODOMETRY_SPEED_FACTOR * top * (t_s - state[D_T0]) + ODOMETRY_SLACK_M:
        state[D_IMPOSSIBLE] = 1.0
    state[D_DONE] = 1.0 if out[5] != 0.0 or stuck or state[D_IMPOSSIBLE] != 0.0 else 0.0


@cfunc(types.void(types.intp, types.float64), cache=True)
def _drive_tick_c(descriptor, t_s):
    """`_drive_tick` for the compiled loop (sim/physics/stepping.py), by address: void(descriptor, t_s)."""
    d = carray(voidptr(descriptor), 18, np.int64)
    n_points, n_window, n_ctrl, n_track = d[13], d[14], d[15], d[17]
    f = np.float64
    _drive_tick(carray(voidptr(d[0]), (n_points, 2), f), carray(voidptr(d[1]), n_points, f),
                carray(voidptr(d[2]), n_points - 1, f), carray(voidptr(d[3]), CONFIG_SIZE, f), carray(voidptr(d[4]), 2, f),
                carray(voidptr(d[5]), STATE_SIZE, f), carray(voidptr(d[6]), (n_window, 4), f), carray(voidptr(d[7]), 3, f),
                carray(voidptr(d[8]), 4, f), carray(voidptr(d[9]), n_ctrl, f), carray(voidptr(d[10]), 2, np.int64),
                carray(voidptr(d[11]), 6, f), carray(voidptr(d[12]), (n_track, 8), f), d[16], t_s)
