"""Pure pursuit for the skid-steer rover: path, pose in, wheel speeds out (no MuJoCo).

Each tick the controller finds the path point `lookahead_m` ahead of the
rover's projection on the path and steers on the arc through it (curvature
2 sin(alpha) / lookahead, alpha = its bearing in the body frame). Near a corner the
lookahead shortens (`max_corner_cut_m`) so the chord to that point cuts the
corner no deeper than the clearance the path was planned with. Speed is
the cruise speed, ramped by the acceleration limit, slowed so the rover can
stop at the path's end, and slowed on tight arcs; a bearing beyond
`turn_in_place_deg` turns it on the spot first. The side speeds come from the
skid-steer kinematics with an effective track (the wheels scrub sideways in
a turn, so the yaw rate is lower than a differential drive's) and are scaled
together into the wheel speed limit, which keeps the arc.

The law is one compiled function (`pursuit_command`), so a compiled loop
(sim/physics/rover.py's drive tick) runs the very code `PurePursuit.command` runs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import carray, cfunc, njit, types

from controller.native import fma, voidptr


@dataclass(frozen=True)
class PursuitConfig:
    cruise_speed_mps: float = 1.5
    lookahead_m: float = 1.2
    max_accel_mps2: float = 1.0
    max_wheel_speed_radps: float = 20.0
    wheel_radius_m: float = 0.1
    # Side speed difference over yaw rate; measured on models/rover.xml (0.45 m track): 1.1-1.3 m.
    effective_track_m: float = 1.2
    turn_in_place_deg: float = 45.0
    turn_rate_radps: float = 1.2
    max_lateral_accel_mps2: float = 1.0
    arrive_tolerance_m: float = 0.15
    # The most the chord to the lookahead point may cut inside the path's corners (inf: never shortened).
    # The rover's planner keeps its clearance from every obstacle; a full lookahead cuts a 90 deg corner
    # by lookahead / (2 sqrt 2), 0.42 m, into it. Near a corner the lookahead shortens (not below
    # min_lookahead_m) until the chord cuts no more than this.
    max_corner_cut_m: float = math.inf
    min_lookahead_m: float = 0.3

    def __post_init__(self) -> None:
        for name in ("cruise_speed_mps", "lookahead_m", "max_accel_mps2", "max_wheel_speed_radps", "wheel_radius_m",
                     "effective_track_m", "turn_rate_radps", "max_lateral_accel_mps2", "arrive_tolerance_m",
                     "min_lookahead_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"PursuitConfig.{name} must be a positive number, got {value!r}")
        if not self.max_corner_cut_m >= 0:
            raise ValueError(f"PursuitConfig.max_corner_cut_m must be >= 0 (inf: no bound), got {self.max_corner_cut_m!r}")
        if self.min_lookahead_m > self.lookahead_m:
            raise ValueError(f"PursuitConfig.min_lookahead_m {self.min_lookahead_m} is above lookahead_m {self.lookahead_m}")


@dataclass(frozen=True)
class WheelCommand:
    left_radps: float
    right_radps: float
    speed_mps: float  # forward speed asked for
    yaw_rate_radps: float
    remaining_m: float  # along the path from the rover's projection to its end
    arrived: bool


class PurePursuit:
    """Follows one polyline (m, 2+) to its end; `command(xy, yaw, dt)` once per control tick."""

    def __init__(self, path_m, config: PursuitConfig = PursuitConfig()):
        p = np.asarray(path_m, float)
        if p.ndim != 2 or p.shape[0] < 2 or p.shape[1] < 2 or not np.all(np.isfinite(p)):
            raise ValueError(f"path must be a finite (m >= 2, 2+) polyline, got shape {p.shape}")
        keep = np.concatenate([[True], np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1) > 1e-6])
        self.path = p[keep, :2]
        if len(self.path) < 2:
            self.path = np.vstack([p[:1, :2], p[-1:, :2]])
        self.config = config
        seg = np.diff(self.path, axis=0)
        self._seg_len = np.linalg.norm(seg, axis=1)
        self._cum = np.concatenate([[0.0], np.cumsum(self._seg_len)])
        self.length_m = float(self._cum[-1])
        self._config_array = config_array(config)
        self._state = np.zeros(2)  # S_PROGRESS, S_SPEED

    def point_at(self, s_m: float) -> np.ndarray:
        out = np.empty(2)
        _point_at(self.path, self._cum, self._seg_len, self.length_m, s_m, out)
        return out

    @property
    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(path, cumulative length, segment lengths, config, state) for `pursuit_command`."""
        return self.path, self._cum, self._seg_len, self._config_array, self._state

    def command(self, xy, yaw_rad: float, dt_s: float) -> WheelCommand:
        out = np.empty(6)
        pursuit_command(self.path, self._cum, self._seg_len, self.length_m, self._config_array, self._state,
                        float(xy[0]), float(xy[1]), float(yaw_rad), float(dt_s), out)
        return WheelCommand(float(out[0]), float(out[1]), float(out[2]), float(out[3]), float(out[4]),
                            bool(out[5]))


# `PurePursuit` config as an array, and its state: progress along the path (only moves
# forward, so a path that doubles back is followed) and the speed asked for.
(C_CRUISE, C_LOOKAHEAD, C_ACCEL, C_WHEEL_MAX, C_WHEEL_RADIUS, C_TRACK, C_TURN_IN_PLACE, C_TURN_RATE, C_LATERAL,
 C_ARRIVE, C_MAX_CUT, C_MIN_LOOKAHEAD) = range(12)
CONFIG_SIZE = 12
S_PROGRESS, S_SPEED = 0, 1


def config_array(c: PursuitConfig) -> np.ndarray:
    return np.array([c.cruise_speed_mps, c.lookahead_m, c.max_accel_mps2, c.max_wheel_speed_radps, c.wheel_radius_m,
                     c.effective_track_m, math.radians(c.turn_in_place_deg), c.turn_rate_radps,
                     c.max_lateral_accel_mps2, c.arrive_tolerance_m, c.max_corner_cut_m, c.min_lookahead_m])


# numpy's 2-vector dot (BLAS: a running fused multiply-add) and norm, to the bit
@njit(cache=True)
def _dot2(ax, ay, bx, by):
    return fma(ay, by, ax * bx)


@njit(cache=True)
def _norm2(x, y):
    return math.sqrt(fma(y, y, x * x))


@njit(cache=True)
def _segment_at(cum, s):
    """searchsorted(cum, s, side="right") - 1"""
    i = 0
    while i < cum.shape[0] and cum[i] <= s:
        i += 1
    return i - 1


@njit(cache=True)
def _point_at(path, cum, seg_len, length, s_m, out):
    s = min(max(s_m, 0.0), length)
    i = min(max(_segment_at(cum, s), 0), seg_len.shape[0] - 1)
    u = (s - cum[i]) / seg_len[i] if seg_len[i] > 0 else 0.0
    out[0] = path[i, 0] + u * (path[i + 1, 0] - path[i, 0])
    out[1] = path[i, 1] + u * (path[i + 1, 1] - path[i, 1])


@njit(cache=True)
def _project(path, cum, seg_len, cfg, progress, x, y):
    """Arc length of the closest path point within a window ahead of the last progress.

    Only the path from the last progress on is searched: on the segment holding it, the projection is
    clamped to it, not to the segment's start. Clamped to the start, a rover a hair behind its progress
    (turning on the spot moves its centre by 1e-19 m) had no candidate on that segment and its progress
    jumped to the next vertex, metres ahead: the pursuit then aimed past a corner and cut it."""
    window = progress + 2.0 * cfg[C_LOOKAHEAD] + 1.0
    best_s, best_d = progress, math.inf
    i0 = max(_segment_at(cum, progress), 0)
    for i in range(i0, seg_len.shape[0]):
        if cum[i] > window:
            break
        ax, ay = path[i, 0], path[i, 1]
        dx, dy = path[i + 1, 0] - ax, path[i + 1, 1] - ay
        L2 = _dot2(dx, dy, dx, dy)
        u_min = min(max((progress - cum[i]) / seg_len[i], 0.0), 1.0) if seg_len[i] > 0 else 0.0
        u = u_min if L2 == 0 else min(max(_dot2(x - ax, y - ay, dx, dy) / L2, u_min), 1.0)
        dist = _norm2(ax + u * dx - x, ay + u * dy - y)
        s = max(cum[i] + u * seg_len[i], progress)  # u_min's point is the progress itself, not a rounding behind
        if dist < best_d:
            best_s, best_d = s, dist
    return best_s


@njit(cache=True)
def _chord_cut(path, cum, seg_len, length, s0, s1):
    """How far the path's vertices between arc lengths s0 and s1 lie from the chord joining its points there."""
    p = np.empty(2)
    q = np.empty(2)
    _point_at(path, cum, seg_len, length, s0, p)
    _point_at(path, cum, seg_len, length, s1, q)
    dx, dy = q[0] - p[0], q[1] - p[1]
    L2 = _dot2(dx, dy, dx, dy)
    worst = 0.0
    for i in range(max(_segment_at(cum, s0), 0) + 1, cum.shape[0]):
        if cum[i] >= s1:
            break
        u = 0.0 if L2 == 0 else min(max(_dot2(path[i, 0] - p[0], path[i, 1] - p[1], dx, dy) / L2, 0.0), 1.0)
        worst = max(worst, _norm2(p[0] + u * dx - path[i, 0], p[1] + u * dy - path[i, 1]))
    return worst


@njit(cache=True)
def _lookahead(path, cum, seg_len, length, cfg, progress):
    """The configured lookahead, shortened near a corner so the chord cuts it by at most C_MAX_CUT: the
    longest (bisected to 1 %) between C_MIN_LOOKAHEAD and C_LOOKAHEAD that does."""
    full = cfg[C_LOOKAHEAD]
    if not math.isfinite(cfg[C_MAX_CUT]) or _chord_cut(path, cum, seg_len, length, progress,
                                                       progress + full) <= cfg[C_MAX_CUT]:
        return full
    lo, hi = cfg[C_MIN_LOOKAHEAD], full
    if _chord_cut(path, cum, seg_len, length, progress, progress + lo) > cfg[C_MAX_CUT]:
        return lo
    while hi - lo > 0.01 * full:
        mid = 0.5 * (lo + hi)
        if _chord_cut(path, cum, seg_len, length, progress, progress + mid) <= cfg[C_MAX_CUT]:
            lo = mid
        else:
            hi = mid
    return lo


@njit(cache=True)
def py_hypot(x, y):
    """CPython 3.11's `math.hypot` of two finite numbers (its `vector_norm`), to the bit."""
    ax, ay = abs(x), abs(y)
    top = max(ax, ay)
    if top == 0.0:
        return top
    _, exponent = math.frexp(top)
    scale = math.ldexp(1.0, -exponent)
    csum, frac1, frac2 = 1.0, 0.0, 0.0
    for v in (ax, ay):
        v *= scale
        hi = v * v
        lo = fma(v, v, -hi)
        total = csum + hi
        frac2 += hi - (total - csum)
        csum = total
        frac1 += lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    hi = -h * h
    lo = fma(-h, h, -hi)
    total = csum + hi
    frac2 += hi - (total - csum)
    csum = total
    frac1 += lo
    x = csum - 1.0 + (frac1 + frac2)
    h += x / (2.0 * h)
    return h / scale


@njit(cache=True)
def _wheels(cfg, state, v, omega, remaining, out):
    half = 0.5 * cfg[C_TRACK] * omega
    left, right = (v - half) / cfg[C_WHEEL_RADIUS], (v + half) / cfg[C_WHEEL_RADIUS]
    peak = max(abs(left), abs(right))
    if peak > cfg[C_WHEEL_MAX]:
        scale = cfg[C_WHEEL_MAX] / peak  # both sides together: the same arc, slower
        left, right, v, omega = left * scale, right * scale, v * scale, omega * scale
        state[S_SPEED] = v
    out[0], out[1], out[2], out[3], out[4], out[5] = left, right, v, omega, remaining, 0.0


@njit(cache=True)
def pursuit_command(path, cum, seg_len, length, cfg, state, x, y, yaw, dt, out):
    """Wheel command into `out` (left, right rad/s, speed m/s, yaw rate rad/s, remaining m, arrived)."""
    progress = _project(path, cum, seg_len, cfg, state[S_PROGRESS], x, y)
    state[S_PROGRESS] = progress
    n = path.shape[0]
    ex, ey = path[n - 1, 0], path[n - 1, 1]
    to_end = _norm2(ex - x, ey - y)
    at_end = progress >= length - 1e-9
    remaining = max(length - progress, to_end if at_end else 0.0)
    # past the end: the end point lies behind the rover (it overshot the last bit)
    if to_end <= cfg[C_ARRIVE] or (at_end and _dot2(ex - x, ey - y, math.cos(yaw), math.sin(yaw)) <= 0.0):
        state[S_SPEED] = 0.0
        out[0], out[1], out[2], out[3], out[4], out[5] = 0.0, 0.0, 0.0, 0.0, 0.0, 1.0
        return
    target = np.empty(2)
    lookahead = _lookahead(path, cum, seg_len, length, cfg, progress)
    _point_at(path, cum, seg_len, length, progress + lookahead, target)
    if _norm2(target[0] - x, target[1] - y) < 0.5 * lookahead:
        target[0], target[1] = ex, ey  # near the end the lookahead point collapses onto it: aim at the end itself
    dx, dy = target[0] - x, target[1] - y
    alpha = _wrap(math.atan2(dy, dx) - yaw)
    distance = max(py_hypot(dx, dy), 1e-6)
    curvature = 2.0 * math.sin(alpha) / distance
    speed = state[S_SPEED]
    if abs(alpha) > cfg[C_TURN_IN_PLACE]:
        if speed > 0.0:  # brake along the arc first, then turn on the spot
            speed = max(speed - cfg[C_ACCEL] * dt, 0.0)
            state[S_SPEED] = speed
            _wheels(cfg, state, speed, speed * curvature, remaining, out)
            return
        _wheels(cfg, state, 0.0, math.copysign(cfg[C_TURN_RATE], alpha), remaining, out)
        return
    v_stop = math.sqrt(2.0 * cfg[C_ACCEL] * max(remaining, 0.0))
    v_turn = math.sqrt(cfg[C_LATERAL] / abs(curvature)) if curvature != 0 else math.inf
    v_goal = min(cfg[C_CRUISE], v_stop, v_turn)
    # slow starts from standstill, stops by the same limit
    speed = min(max(v_goal, speed - cfg[C_ACCEL] * dt), speed + cfg[C_ACCEL] * dt)
    state[S_SPEED] = speed
    _wheels(cfg, state, speed, speed * curvature, remaining, out)


@njit(cache=True)
def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


# `pursuit_command` for a compiled caller in another file (sim/physics/rover.py), by address: void(path,
# n_points, cum, seg_len, length, cfg, state, x, y, yaw, dt, out), arrays by address.
@cfunc(types.void(types.intp, types.intp, types.intp, types.intp, types.float64, types.intp, types.intp,
                  types.float64, types.float64, types.float64, types.float64, types.intp), cache=True)
def _pursuit_command_c(path, n_points, cum, seg_len, length, cfg, state, x, y, yaw, dt, out):
    pursuit_command(carray(voidptr(path), (n_points, 2), np.float64), carray(voidptr(cum), n_points, np.float64),
                    carray(voidptr(seg_len), n_points - 1, np.float64), length, carray(voidptr(cfg), CONFIG_SIZE, np.float64),
                    carray(voidptr(state), 2, np.float64), x, y, yaw, dt, carray(voidptr(out), 6, np.float64))


PURSUIT_COMMAND_ADDRESS = _pursuit_command_c.address
