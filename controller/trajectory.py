"""Smooth references for the cascade: every reference has `sample(t_s) -> Setpoint`.

- `MinJerkPath`: rest-to-rest minimum-jerk segments through waypoints, each
  segment's duration set by speed, acceleration and yaw-rate limits.
- `CornerPath`: through waypoints without stopping at the corners (speed
  falls with the turn angle), within speed, climb, acceleration and yaw-rate
  limits, optionally re-solved until it keeps a clearance from obstacles.
- `Quintic`: one axis, boundary position/velocity/acceleration at both ends
  (minimum jerk for given boundary conditions); the building block.
- `Hold`, `Step` (raw step, for step-response tuning), `Figure8`, `Circle`.

`MinJerkPath`, `CornerPath` and `Hold` (and `controller.landing.Descent`)
also give a `ReferenceTable`: the same reference as arrays, which the
compiled flight loop samples with `sample_table`, the very arithmetic of
their `sample`, so the loop need not call back into Python to follow them.
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

import numpy as np
from numba import carray, cfunc, njit, types

from controller.native import voidptr
from controller.state import Setpoint

# Peak speed and acceleration of a rest-to-rest minimum-jerk move of length L
# over T: v_max = 15/8 L/T, a_max = 10 / sqrt(3) L/T^2.
MIN_JERK_PEAK_SPEED = 15.0 / 8.0
MIN_JERK_PEAK_ACCEL = 10.0 / math.sqrt(3.0)


def min_jerk_duration_s(length_m: float, speed_mps: float, accel_mps2: float) -> float:
    """Shortest duration of a rest-to-rest minimum-jerk move of `length_m` within both limits."""
    return max(MIN_JERK_PEAK_SPEED * length_m / speed_mps, math.sqrt(MIN_JERK_PEAK_ACCEL * length_m / accel_mps2))


# Floor on a segment's duration: a zero-length segment still gets a well-posed quintic.
MIN_SEGMENT_DURATION_S = 0.1


class TrajectoryError(ValueError):
    input_error = True


class Quintic:
    """x(t) on [0, T] with x, x', x'' given at both ends (the minimum-jerk polynomial)."""

    def __init__(self, x0: float, v0: float, a0: float, x1: float, v1: float, a1: float, duration_s: float) -> None:
        if not duration_s > 0.0:
            raise TrajectoryError(f"segment duration must be positive, got {duration_s}")
        self.duration_s = duration_s
        self.c = _quintic_coeffs(*([float(v)] for v in (x0, v0, a0, x1, v1, a1)), duration_s)[0]

    def eval(self, t: float) -> tuple[float, float, float]:
        """(x, x', x'') at time t, clamped to [0, T]."""
        out = np.empty((3, 1))
        _eval_quintics(self.c[None, :], min(max(t, 0.0), self.duration_s), out)
        return float(out[0, 0]), float(out[1, 0]), float(out[2, 0])


@njit(cache=True)
def _eval_quintics(coeffs: np.ndarray, t: float, out: np.ndarray) -> None:
    """Rows of `out` = value, first and second derivative of each quintic (rows of `coeffs`) at t."""
    for j in range(coeffs.shape[0]):
        c0, c1, c2, c3, c4, c5 = coeffs[j, 0], coeffs[j, 1], coeffs[j, 2], coeffs[j, 3], coeffs[j, 4], coeffs[j, 5]
        out[0, j] = c0 + t * (c1 + t * (c2 + t * (c3 + t * (c4 + t * c5))))
        out[1, j] = c1 + t * (2 * c2 + t * (3 * c3 + t * (4 * c4 + t * 5 * c5)))
        out[2, j] = 2 * c2 + t * (6 * c3 + t * (12 * c4 + t * 20 * c5))


@dataclass(frozen=True)
class Limits:
    speed_mps: float = 3.0
    accel_mps2: float = 2.0
    yaw_rate_radps: float = math.radians(45.0)

    def __post_init__(self) -> None:
        for name in ("speed_mps", "accel_mps2", "yaw_rate_radps"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise TrajectoryError(f"trajectory limit {name} must be positive and finite, got {value}")


class MinJerkPath:
    """Rest-to-rest minimum-jerk segments through waypoints, starting at `start_time_s`.

    `yaws_rad` gives the heading at each waypoint (unwrapped: 0 -> pi turns
    left by pi); with `durations_s` the segment durations are fixed instead
    of derived from `limits` (used for timed yaw sweeps).
    """

    def __init__(self, waypoints_m, yaws_rad, start_time_s: float = 0.0, limits: Limits = Limits(),
                 durations_s=None) -> None:
        pts = np.asarray(waypoints_m, dtype=float)
        yaws = np.asarray(yaws_rad, dtype=float).reshape(-1)
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 1:
            raise TrajectoryError(f"waypoints must be (n, 3), got shape {pts.shape}")
        if len(yaws) != len(pts):
            raise TrajectoryError(f"need one yaw per waypoint: {len(yaws)} yaws for {len(pts)} waypoints")
        if not (np.all(np.isfinite(pts)) and np.all(np.isfinite(yaws))):
            raise TrajectoryError("waypoints and yaws must be finite")
        if len(pts) == 1:
            pts, yaws = np.vstack([pts, pts]), np.concatenate([yaws, yaws])
        n_seg = len(pts) - 1
        if durations_s is None:
            durations = []
            for i in range(n_seg):
                length = float(np.linalg.norm(pts[i + 1] - pts[i]))
                turn = abs(float(yaws[i + 1] - yaws[i]))
                durations.append(max(
                    min_jerk_duration_s(length, limits.speed_mps, limits.accel_mps2),
                    MIN_JERK_PEAK_SPEED * turn / limits.yaw_rate_radps,
                    MIN_SEGMENT_DURATION_S,
                ))
        else:
            durations = [float(d) for d in np.broadcast_to(np.asarray(durations_s, dtype=float), (n_seg,))]
        self.start_time_s = float(start_time_s)
        self._starts = [self.start_time_s]
        for d in durations:
            self._starts.append(self._starts[-1] + d)
        self.end_time_s = self._starts[-1]
        self.waypoints_m = pts
        self._durations = durations
        # (segment, axis x/y/z/yaw, coefficient)
        self._coeffs = np.array([
            [Quintic(pts[i, k], 0, 0, pts[i + 1, k], 0, 0, durations[i]).c for k in range(3)]
            + [Quintic(yaws[i], 0, 0, yaws[i + 1], 0, 0, durations[i]).c]
            for i in range(n_seg)
        ])

    def sample(self, t_s: float) -> Setpoint:
        return _sample_segments(self._starts, self._durations, self._coeffs, t_s)

    @property
    def table(self) -> "ReferenceTable":
        return ReferenceTable.segments(self._starts, self._durations, self._coeffs)


def _sample_segments(starts_s: list[float], durations_s: list[float], coeffs: np.ndarray, t_s: float) -> Setpoint:
    """Setpoint at `t_s` of quintic segments (x, y, z, yaw coefficients per segment), held at both ends."""
    i = min(max(bisect.bisect_right(starts_s, t_s) - 1, 0), len(durations_s) - 1)
    tau = min(max(t_s - starts_s[i], 0.0), durations_s[i])
    out = np.empty((3, 4))
    _eval_quintics(coeffs[i], tau, out)
    return Setpoint(out[0, :3], out[1, :3], out[2, :3], float(out[0, 3]), float(out[1, 3]))


# `ReferenceTable.kind`: quintic segments (x, y, z, yaw), or a landing descent (controller.landing).
TABLE_SEGMENTS, TABLE_DESCENT = 0, 1
# `ReferenceTable.params` of a descent: x, y, yaw, start time, slow-phase start time and height,
# slow speed, floor height, whether it has a fast quintic, that quintic's duration.
(DESCENT_X, DESCENT_Y, DESCENT_YAW, DESCENT_START_S, DESCENT_SLOW_START_S, DESCENT_SLOW_START_Z,
 DESCENT_SLOW_SPEED, DESCENT_FLOOR_Z, DESCENT_HAS_FAST, DESCENT_FAST_DURATION_S) = range(10)


@dataclass(frozen=True)
class ReferenceTable:
    """A reference as arrays for `sample_table`: segment start times and durations (s), quintic
    coefficients (segment, axis x/y/z/yaw, power), and for a descent its `params` (see DESCENT_*)."""

    kind: int
    starts_s: np.ndarray
    durations_s: np.ndarray
    coeffs: np.ndarray
    params: np.ndarray

    @classmethod
    def segments(cls, starts_s, durations_s, coeffs) -> "ReferenceTable":
        # A start time past the last segment (MinJerkPath keeps its end there) changes no lookup.
        durations = np.array(durations_s, float)
        return cls(TABLE_SEGMENTS, np.array(starts_s[:len(durations)], float), durations,
                   np.ascontiguousarray(coeffs, float), np.zeros(10))


@njit(cache=True)
def sample_table(kind, starts_s, durations_s, coeffs, params, t_s, out):
    """Setpoint at `t_s` into `out` (position 3, velocity 3, acceleration 3, yaw, yaw rate: the
    cascade's reference layout), as `sample` of the reference the table came from gives it."""
    values = np.empty((3, 4))
    if kind == TABLE_SEGMENTS:
        # bisect_right(starts, t) - 1, clamped to the segments
        n = starts_s.shape[0]
        i = 0
        while i < n and starts_s[i] <= t_s:
            i += 1
        i = min(max(i - 1, 0), n - 1)
        tau = min(max(t_s - starts_s[i], 0.0), durations_s[i])
        _eval_quintics(coeffs[i], tau, values)
        for a in range(3):
            out[a] = values[0, a]
            out[3 + a] = values[1, a]
            out[6 + a] = values[2, a]
        out[9] = values[0, 3]
        out[10] = values[1, 3]
        return
    p = params
    if p[DESCENT_HAS_FAST] != 0.0 and t_s < p[DESCENT_SLOW_START_S]:
        tau = min(max(t_s - p[DESCENT_START_S], 0.0), p[DESCENT_FAST_DURATION_S])
        _eval_quintics(coeffs[0], tau, values)
        z, vz, az = values[0, 0], values[1, 0], values[2, 0]
    else:
        z = p[DESCENT_SLOW_START_Z] - p[DESCENT_SLOW_SPEED] * (t_s - p[DESCENT_SLOW_START_S])
        vz, az = -p[DESCENT_SLOW_SPEED], 0.0
        if z <= p[DESCENT_FLOOR_Z]:
            z, vz = p[DESCENT_FLOOR_Z], 0.0
    out[0], out[1], out[2] = p[DESCENT_X], p[DESCENT_Y], z
    out[3], out[4], out[5] = 0.0, 0.0, vz
    out[6], out[7], out[8] = 0.0, 0.0, az
    out[9] = p[DESCENT_YAW]
    out[10] = 0.0


@njit(cache=True)
def sample_table_positions(kind, starts_s, durations_s, coeffs, params, times_s):
    """Positions (n, 3) at each of `times_s`, each as `sample_table` gives it (the mission samples a leg's whole
    reference at once: a Python loop of `sample` calls cost 1-2 ms a leg)."""
    out = np.empty(11)
    positions = np.empty((times_s.shape[0], 3))
    for k in range(times_s.shape[0]):
        sample_table(kind, starts_s, durations_s, coeffs, params, times_s[k], out)
        positions[k, 0], positions[k, 1], positions[k, 2] = out[0], out[1], out[2]
    return positions


def table_positions(table: "ReferenceTable", times_s: np.ndarray) -> np.ndarray:
    return sample_table_positions(table.kind, table.starts_s, table.durations_s, table.coeffs, table.params,
                                  np.ascontiguousarray(times_s, dtype=np.float64))


class Hold:
    """Hold a position and heading (the same sample at every time)."""

    def __init__(self, position_m, yaw_rad: float = 0.0) -> None:
        self.position_m = np.array(position_m, dtype=float)
        self.yaw_rad = float(yaw_rad)
        self._sample = Setpoint(self.position_m, np.zeros(3), np.zeros(3), self.yaw_rad, 0.0)

    def sample(self, t_s: float) -> Setpoint:
        return self._sample

    @property
    def table(self) -> "ReferenceTable":
        # One constant segment of zero duration: c0 + 0 * (...) is c0 to the bit.
        coeffs = np.zeros((1, 4, 6))
        coeffs[0, :3, 0] = self.position_m
        coeffs[0, 3, 0] = self.yaw_rad
        return ReferenceTable.segments([0.0], [0.0], coeffs)


@dataclass(frozen=True)
class Step:
    """A raw setpoint step at `step_time_s` (no feed-forward): what step-response metrics want."""

    before_m: np.ndarray
    after_m: np.ndarray
    step_time_s: float
    yaw_before_rad: float = 0.0
    yaw_after_rad: float = 0.0

    def sample(self, t_s: float) -> Setpoint:
        after = t_s >= self.step_time_s
        p = self.after_m if after else self.before_m
        yaw = self.yaw_after_rad if after else self.yaw_before_rad
        return Setpoint(np.asarray(p, dtype=float), np.zeros(3), np.zeros(3), yaw, 0.0)


@dataclass(frozen=True)
class Figure8:
    """x = cx + a_x sin(w t'), y = cy + a_y sin(2 w t'), z = height, t' = t - start."""

    center_xy_m: tuple[float, float] = (0.0, 0.0)
    height_m: float = 2.0
    amplitude_x_m: float = 5.0
    amplitude_y_m: float = 2.5
    omega_radps: float = 0.42
    start_time_s: float = 0.0
    yaw_rad: float = 0.0

    def sample(self, t_s: float) -> Setpoint:
        w, tau = self.omega_radps, t_s - self.start_time_s
        ax, ay = self.amplitude_x_m, self.amplitude_y_m
        s1, c1, s2, c2 = math.sin(w * tau), math.cos(w * tau), math.sin(2 * w * tau), math.cos(2 * w * tau)
        return Setpoint(
            np.array([self.center_xy_m[0] + ax * s1, self.center_xy_m[1] + ay * s2, self.height_m]),
            np.array([ax * w * c1, 2 * ay * w * c2, 0.0]),
            np.array([-ax * w * w * s1, -4 * ay * w * w * s2, 0.0]),
            self.yaw_rad,
            0.0,
        )

    def period_s(self) -> float:
        return 2.0 * math.pi / self.omega_radps


@dataclass(frozen=True)
class Circle:
    """Horizontal circle of `radius_m` at `speed_mps`, starting at angle 0 (east of centre)."""

    center_xy_m: tuple[float, float] = (0.0, 0.0)
    height_m: float = 2.0
    radius_m: float = 3.0
    speed_mps: float = 2.0
    start_time_s: float = 0.0
    yaw_rad: float = 0.0

    def sample(self, t_s: float) -> Setpoint:
        r, w = self.radius_m, self.speed_mps / self.radius_m
        th = w * (t_s - self.start_time_s)
        c, s = math.cos(th), math.sin(th)
        return Setpoint(
            np.array([self.center_xy_m[0] + r * c, self.center_xy_m[1] + r * s, self.height_m]),
            np.array([-r * w * s, r * w * c, 0.0]),
            np.array([-r * w * w * c, -r * w * w * s, 0.0]),
            self.yaw_rad,
            0.0,
        )

    def period_s(self) -> float:
        return 2.0 * math.pi * self.radius_m / self.speed_mps


def unwrap_yaw(yaw_from_rad: float, yaw_to_rad: float) -> float:
    """`yaw_to_rad` shifted by multiples of 2 pi to be within pi of `yaw_from_rad`."""
    return yaw_from_rad + (yaw_to_rad - yaw_from_rad + math.pi) % (2.0 * math.pi) - math.pi


# --------------------------------------------------------------------------
# CornerPath: flying through corners instead of stopping at each.

@dataclass(frozen=True)
class PathLimits:
    speed_mps: float = 6.0  # along the path
    climb_speed_mps: float = 2.5  # |vertical velocity|
    accel_mps2: float = 3.0  # |acceleration|, all axes together
    yaw_rate_radps: float = math.radians(45.0)

    def __post_init__(self) -> None:
        for name in ("speed_mps", "climb_speed_mps", "accel_mps2", "yaw_rate_radps"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise TrajectoryError(f"path limit {name} must be positive and finite, got {value}")


# Consecutive waypoints closer than this are one waypoint.
DUPLICATE_WAYPOINT_M = 1e-3
# A quintic from velocity 0 to w (zero acceleration at both ends, no net
# displacement) over T strays at most 0.1975 w T from its line and
# accelerates at most 3.94 w / T. A corner's turn (the velocity's component
# across each leg, v sin(theta/2)) is therefore confined to a "shoulder"
# segment of length l on each side of the corner: it swings out by about
# 0.1975 l sin(theta/2), independent of speed, and at speed v needs about
# 3.94 v^2 sin(theta/2) / l of acceleration.
SHOULDER_BULGE = 0.1975
SHOULDER_ACCEL = 3.94
# How far a corner may swing out of the polyline; it sets the shoulder length.
CORNER_DEVIATION_M = 0.25
# A shoulder (or the run-up from rest) takes at most this share of its leg,
# so a cruise segment is left between them and a short leg (or a waypoint
# inserted for clearance) shortens the shoulder, which slows the corner.
SHOULDER_MAX_LEG_FRACTION = 0.4
# Share of the acceleration limit the plan uses for speed changes and turns;
# the limit repair below catches what the estimates miss.
PLANNING_ACCEL_SHARE = 0.6
# Limit check: samples per segment, uniform in time (a quintic's speed and
# acceleration between them exceed the sampled maximum by well under 0.5 %).
LIMIT_SAMPLES_PER_SEGMENT = 48
# Re-solves that slow down only the offending segments before one exact,
# global time stretch guarantees the limits; each slows by the excess plus this.
LIMIT_REPAIR_ITERATIONS = 12
LIMIT_REPAIR_MARGIN = 0.01
# Clearance check: samples at most this far apart along the trajectory.
CLEARANCE_SAMPLE_SPACING_M = 0.1
# Rounds of waypoint insertion before a corner cut is an error, and how close
# to a leg's ends an inserted waypoint may go (fraction of the leg).
CLEARANCE_ROUNDS = 8
INSERT_END_FRACTION = 0.1
# Composite Gauss-Legendre quadrature of the speed for length_m.
_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(8)
LENGTH_SUBINTERVALS_PER_SEGMENT = 4
# Where the duration rule looks for a segment's speed peak (fractions of it).
_PEAK_GRID = np.linspace(0.0, 1.0, 33)


def _quintic_coeffs(x0, v0, a0, x1, v1, a1, duration_s) -> np.ndarray:
    """`Quintic`'s coefficients for arrays of boundary values (..., axis) and durations (...,): (..., axis, 6)."""
    x0, v0, a0, x1, v1, a1 = np.broadcast_arrays(x0, v0, a0, x1, v1, a1)
    T = np.asarray(duration_s)[..., None]
    h = x1 - x0
    return np.stack([
        x0,
        v0,
        a0 / 2.0,
        (20 * h - (8 * v1 + 12 * v0) * T - (3 * a0 - a1) * T * T) / (2 * T**3),
        (-30 * h + (14 * v1 + 16 * v0) * T + (3 * a0 - 2 * a1) * T * T) / (2 * T**4),
        (12 * h - 6 * (v1 + v0) * T + (a1 - a0) * T * T) / (2 * T**5),
    ], axis=-1)


def _eval_segments(coeffs: np.ndarray, seg: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, velocity, acceleration (..., 3) of segments `seg` at local times `tau` (broadcast together:
    (k,) and (k,) for scattered samples, (n_seg, 1) and (n_seg, m) for m samples of every segment)."""
    c = coeffs[seg]
    powers = tau[..., None] ** np.arange(6)
    pos = np.einsum("...aj,...j->...a", c, powers)
    vel = np.einsum("...aj,...j->...a", c[..., 1:] * np.arange(1, 6), powers[..., :5])
    acc = np.einsum("...aj,...j->...a", c[..., 2:] * np.array([2.0, 6.0, 12.0, 20.0]), powers[..., :4])
    return pos, vel, acc


def _time_stretched(coeffs: np.ndarray, durations_s: np.ndarray, factor: float) -> tuple[np.ndarray, np.ndarray]:
    """The same path flown `factor` times slower: x(t) -> x(t / factor), shape unchanged."""
    return coeffs / factor ** np.arange(6), durations_s * factor


def _shifted_coeffs(c: np.ndarray, t0_s: np.ndarray) -> np.ndarray:
    """Coefficients (len(t0), 6) of p(t0 + tau) in tau, for one polynomial p with coefficients c (6,)."""
    j, k = np.meshgrid(np.arange(6), np.arange(6), indexing="ij")
    binom = np.array([[math.comb(a, b) for b in range(6)] for a in range(6)], dtype=float)
    # out[s, k] = sum over j >= k of c_j C(j, k) t0_s^(j - k)
    terms = np.where(j >= k, binom * c[:, None], 0.0)[None] * t0_s[:, None, None] ** np.clip(j - k, 0, None)[None]
    return terms.sum(axis=1)


class CornerPath:
    """Minimum-jerk (quintic) segments through waypoints with a non-zero speed at each interior corner.

    The first and last waypoints are flown at rest. Each interior corner is
    passed along the bisector of its legs at a speed that falls with the turn
    angle; the turn itself happens on a short "shoulder" segment each side of
    the corner (so it swings out of the polyline by about CORNER_DEVIATION_M
    or less), and between shoulders a leg is flown straight. Every knot has
    zero acceleration, so acceleration is continuous. Segment durations
    follow from lengths and knot speeds; segments that exceed `limits` are
    slowed and the whole re-solved until the limits hold at the check
    samples (between samples within 0.5 %). Yaw is one minimum-jerk profile
    from `yaw_start_rad` to `yaw_end_rad` (unwrapped by the caller) over the
    whole flight, stretched in time if it would exceed the yaw rate.

    With `clearance_fn(points (k, 3)) -> (k,)` the trajectory is sampled
    every CLEARANCE_SAMPLE_SPACING_M of arc; where it comes closer than
    `min_clearance_m` to an obstacle a waypoint is inserted on the polyline
    next to the violation and the path re-solved (the polyline itself must
    keep `min_clearance_m`: a path pulled toward it converges to it).
    """

    def __init__(self, waypoints_m, yaw_start_rad: float, yaw_end_rad: float, start_time_s: float = 0.0,
                 limits: PathLimits = PathLimits(), clearance_fn=None, min_clearance_m: float = 0.0) -> None:
        solved = _solve_corners(waypoints_m, limits, clearance_fn, min_clearance_m,
                                also_finite=(yaw_start_rad, yaw_end_rad, start_time_s))
        self._finish(solved, yaw_start_rad, yaw_end_rad, start_time_s, limits)

    @classmethod
    def of_shape(cls, shape: "CornerShape", yaw_start_rad: float, yaw_end_rad: float, start_time_s: float = 0.0,
                 limits: PathLimits = PathLimits()) -> "CornerPath":
        """The CornerPath `shape` was solved for (with `limits`, the shape's own): no second solve."""
        if not (math.isfinite(yaw_start_rad) and math.isfinite(yaw_end_rad) and math.isfinite(start_time_s)):
            raise TrajectoryError("waypoints, yaws and start time must be finite")
        path = cls.__new__(cls)
        path._finish(shape._solved, yaw_start_rad, yaw_end_rad, start_time_s, limits)
        return path

    def _finish(self, solved: "_Solved", yaw_start_rad: float, yaw_end_rad: float, start_time_s: float,
                limits: PathLimits) -> None:
        pts, knots, coeffs, durations = solved.waypoints_m, solved.knots, solved.coeffs, solved.durations
        self.min_clearance_found_m = solved.min_clearance_found_m
        # One yaw profile over the whole flight; a turn too fast for the yaw
        # rate stretches the flight (exactly: same path, slower).
        needed_s = MIN_JERK_PEAK_SPEED * abs(yaw_end_rad - yaw_start_rad) / limits.yaw_rate_radps
        if needed_s > durations.sum():
            coeffs, durations = _time_stretched(coeffs, durations, needed_s / durations.sum())
        starts = np.concatenate([[0.0], np.cumsum(durations)[:-1]])
        yaw_c = Quintic(yaw_start_rad, 0.0, 0.0, yaw_end_rad, 0.0, 0.0, float(durations.sum())).c
        self._coeffs = np.ascontiguousarray(np.concatenate([coeffs, _shifted_coeffs(yaw_c, starts)[:, None]], axis=1))
        self._durations = list(durations)
        self.start_time_s = float(start_time_s)
        self._starts = list(self.start_time_s + starts)
        self.duration_s = float(durations.sum())
        self.end_time_s = self.start_time_s + self.duration_s
        self.waypoints_m = pts
        # When each waypoint is passed (the trajectory also has shoulder knots between them).
        self.waypoint_times_s = np.append(self.start_time_s + starts, self.end_time_s)[knots.is_waypoint]
        self.length_m = _arc_length_m(coeffs, durations)

    def sample(self, t_s: float) -> Setpoint:
        return _sample_segments(self._starts, self._durations, self._coeffs, t_s)

    @property
    def table(self) -> "ReferenceTable":
        return ReferenceTable.segments(self._starts, self._durations, self._coeffs)


@dataclass(frozen=True)
class CornerShape:
    """What a CornerPath from rest to rest with a constant yaw would be, without the trajectory itself: its
    waypoints (with those the clearance check inserted), length and duration. Pricing a route needs only
    these; the trajectory (`CornerPath(shape.waypoints_m, yaw, yaw, limits=...)`, the same fit) is built
    for the legs actually flown."""

    waypoints_m: np.ndarray
    length_m: float
    duration_s: float
    min_clearance_found_m: float | None
    _solved: "_Solved" = field(repr=False, compare=False)


@dataclass(frozen=True)
class _Solved:
    """The solve of a CornerPath before its yaw profile and timing are laid on."""

    waypoints_m: np.ndarray
    knots: "_Knots"
    coeffs: np.ndarray
    durations: np.ndarray
    min_clearance_found_m: float | None


def corner_shape(waypoints_m, limits: PathLimits = PathLimits(), clearance_fn=None,
                 min_clearance_m: float = 0.0) -> CornerShape:
    """The CornerShape of `CornerPath(waypoints_m, y, y, limits=limits, clearance_fn=..., min_clearance_m=...)`
    for any yaw y: the same solve, so the same numbers bit for bit (a constant yaw never stretches it)."""
    solved = _solve_corners(waypoints_m, limits, clearance_fn, min_clearance_m)
    return CornerShape(solved.waypoints_m, _arc_length_m(solved.coeffs, solved.durations),
                       float(solved.durations.sum()), solved.min_clearance_found_m, solved)


def _solve_corners(waypoints_m, limits: PathLimits, clearance_fn, min_clearance_m: float,
                   also_finite: tuple[float, ...] = ()) -> _Solved:
    """A CornerPath's waypoints (after any clearance insertions), knots, coefficients, durations and the least
    clearance found (None without `clearance_fn`)."""
    pts = np.asarray(waypoints_m, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 2:
        raise TrajectoryError(f"waypoints must be (n >= 2, 3), got shape {pts.shape}")
    if not (np.all(np.isfinite(pts)) and all(math.isfinite(v) for v in also_finite)):
        raise TrajectoryError("waypoints, yaws and start time must be finite")
    if not (math.isfinite(min_clearance_m) and min_clearance_m >= 0.0):
        raise TrajectoryError(f"min_clearance_m must be finite and >= 0, got {min_clearance_m}")
    keep = np.concatenate([[True], np.linalg.norm(np.diff(pts, axis=0), axis=1) >= DUPLICATE_WAYPOINT_M])
    pts = pts[keep]
    if len(pts) < 2:
        raise TrajectoryError("waypoints collapse to a single point (all within 1 mm of each other)")

    found: float | None = None
    for round_ in range(CLEARANCE_ROUNDS + 1):
        knots = _Knots(pts, limits)
        coeffs, durations, peak_speed = _fit(knots, limits)
        if clearance_fn is None:
            break
        seg, tau = _arc_samples(durations, peak_speed)
        positions = _eval_segments(coeffs, seg, tau)[0]
        clearance = np.asarray(clearance_fn(positions), dtype=float).reshape(-1)
        if clearance.shape != (len(positions),):
            raise TrajectoryError(f"clearance_fn returned {clearance.shape} for {len(positions)} points")
        worst = int(np.argmin(clearance))
        found = float(clearance[worst])
        if found >= min_clearance_m:
            break
        leg = knots.leg[seg]
        if round_ == CLEARANCE_ROUNDS:
            x, y, z = positions[worst]
            raise TrajectoryError(
                f"trajectory cuts the clearance at ({x:.2f}, {y:.2f}, {z:.2f}) m between waypoints "
                f"{leg[worst]} and {leg[worst] + 1}: {found:.3f} m < min_clearance_m "
                f"{min_clearance_m:.3f} m after {CLEARANCE_ROUNDS} rounds of waypoint insertion")
        pts = _insert_waypoints(pts, leg, positions, clearance, min_clearance_m)
    return _Solved(pts, knots, coeffs, durations, found)


class _Knots:
    """Where the segments of a CornerPath join: the waypoints plus a shoulder knot each side of every
    corner (and a run-up knot after the start and before the end), with their velocity directions
    and speed caps, and the leg (waypoint i to i + 1) each segment lies on."""

    def __init__(self, pts: np.ndarray, lim: PathLimits) -> None:
        delta = np.diff(pts, axis=0)
        lengths = np.linalg.norm(delta, axis=1)
        dirs = delta / lengths[:, None]
        with np.errstate(divide="ignore"):
            leg_cap = np.minimum(lim.speed_mps, lim.climb_speed_mps / np.abs(dirs[:, 2]))
        accel = PLANNING_ACCEL_SHARE * lim.accel_mps2
        n = len(pts)
        wp_dir = np.zeros((n, 3))
        wp_cap = np.zeros(n)
        shoulder = np.zeros(n)
        # From rest: a run-up long enough to reach the leg's cruise speed.
        shoulder[0] = min(leg_cap[0] ** 2 / (2 * accel), SHOULDER_MAX_LEG_FRACTION * lengths[0])
        shoulder[-1] = min(leg_cap[-1] ** 2 / (2 * accel), SHOULDER_MAX_LEG_FRACTION * lengths[-1])
        for j in range(1, n - 1):
            bisector = dirs[j - 1] + dirs[j]
            norm = float(np.linalg.norm(bisector))
            if norm < 1e-6:  # a reversal: stop there, straight in and out
                continue
            wp_dir[j] = bisector / norm
            sin_half = float(np.linalg.norm(dirs[j] - dirs[j - 1])) / 2.0  # sin(theta / 2), exact for small turns
            cap = min(leg_cap[j - 1], leg_cap[j])
            if abs(wp_dir[j, 2]) > 0.0:
                cap = min(cap, lim.climb_speed_mps / abs(wp_dir[j, 2]))
            if sin_half > 1e-6:  # a visible turn (not a waypoint inserted on a straight leg)
                shoulder[j] = min(CORNER_DEVIATION_M / (SHOULDER_BULGE * sin_half),
                                  SHOULDER_MAX_LEG_FRACTION * min(lengths[j - 1], lengths[j]))
                cap = min(cap, math.sqrt(accel * shoulder[j] / (SHOULDER_ACCEL * sin_half)))
            wp_cap[j] = cap
        position, direction, speed_cap, leg, is_waypoint = [pts[0]], [wp_dir[0]], [0.0], [], [True]
        for i in range(n - 1):
            # Shoulder knots shorter than a duplicate waypoint are left out (collinear waypoints have none).
            for offset, present in ((shoulder[i], shoulder[i] >= DUPLICATE_WAYPOINT_M),
                                    (lengths[i] - shoulder[i + 1], shoulder[i + 1] >= DUPLICATE_WAYPOINT_M)):
                if present:
                    position.append(pts[i] + offset * dirs[i])
                    direction.append(dirs[i])
                    speed_cap.append(leg_cap[i])
                    leg.append(i)
                    is_waypoint.append(False)
            position.append(pts[i + 1])
            direction.append(wp_dir[i + 1])
            speed_cap.append(wp_cap[i + 1])
            leg.append(i)
            is_waypoint.append(True)
        self.position = np.array(position)
        self.direction = np.array(direction)
        self.speed_cap = np.array(speed_cap)
        self.leg = np.array(leg)  # per segment
        self.is_waypoint = np.array(is_waypoint)
        seg = np.diff(self.position, axis=0)
        self.length = np.linalg.norm(seg, axis=1)
        self.chord = seg / self.length[:, None]
        self.cruise_cap = leg_cap[self.leg]


def _fit(knots: _Knots, lim: PathLimits) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(coefficients (seg, 3, 6), durations (seg,), peak speed per segment) within the limits."""
    accel = PLANNING_ACCEL_SHARE * lim.accel_mps2
    # Repair: a segment too fast or accelerating too hard is slowed as a whole
    # (time scale `slow`, the speeds at its ends too).
    slow = np.ones(len(knots.length))
    for _ in range(LIMIT_REPAIR_ITERATIONS):
        coeffs, durations = _solve_segments(knots, accel, slow)
        excess, peak_speed = _limit_excess(coeffs, durations, lim)
        if excess.max() <= 1.0:
            return coeffs, durations, peak_speed
        slow = np.where(excess > 1.0, slow / (excess * (1.0 + LIMIT_REPAIR_MARGIN)), slow)
    # Local repair did not settle: one uniform stretch by the worst excess meets every limit exactly.
    coeffs, durations = _time_stretched(coeffs, durations, float(excess.max()))
    return coeffs, durations, peak_speed / excess.max()


def _solve_segments(knots: _Knots, accel_mps2: float, slow: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Quintic coefficients (seg, 3, 6) and durations (seg,) for segment time scales `slow`.

    A segment slowed by s flies its speeds x s and plans its accelerations x s^2.
    """
    lengths = knots.length
    seg_accel = accel_mps2 * slow**2
    speed = knots.speed_cap * np.minimum(np.append(1.0, slow), np.append(slow, 1.0))
    # Reachable speeds: v_next^2 <= v^2 + 2 a L forward and backward.
    for i in range(len(lengths)):
        speed[i + 1] = min(speed[i + 1], math.sqrt(speed[i] ** 2 + 2.0 * seg_accel[i] * lengths[i]))
    for i in range(len(lengths) - 1, -1, -1):
        speed[i] = min(speed[i], math.sqrt(speed[i + 1] ** 2 + 2.0 * seg_accel[i] * lengths[i]))
    vel = knots.direction * speed[:, None]
    u0 = np.einsum("ij,ij->i", vel[:-1], knots.chord)
    u1 = np.einsum("ij,ij->i", vel[1:], knots.chord)
    # The segment's top speed: its cap, or the peak of accelerating from one end and braking to the other.
    top = np.minimum(knots.cruise_cap * slow, np.sqrt((speed[:-1] ** 2 + speed[1:] ** 2) / 2.0 + seg_accel * lengths))
    top = np.maximum.reduce([top, u0, u1])
    durations = lengths / _mean_speed_peaking_at(u0, u1, top)
    # Zero acceleration at every knot: continuous across corners, and each
    # segment independent of its neighbours' durations, so slowing one slows
    # only it (jerk-optimal knot accelerations couple the segments, and the
    # repair then diverged next to short segments).
    coeffs = _quintic_coeffs(knots.position[:-1], vel[:-1], 0.0, knots.position[1:], vel[1:], 0.0, durations)
    return coeffs, durations


def _mean_speed_peaking_at(u0: np.ndarray, u1: np.ndarray, top: np.ndarray) -> np.ndarray:
    """Largest mean speed of a straight quintic from speed u0 to u1 (zero end accelerations) that stays <= top.

    Its speed over the fraction s of its duration is u0 + (u1 - u0)(3 s^2 - 2 s^3) + 30 b s^2 (1 - s)^2
    with mean (u0 + u1) / 2 + b; the largest b keeping it <= top is the smallest over s of
    (top - u1) / (30 s^2 (1 - s)^2) + (u1 - u0)(1 + 2 s) / (30 s^2) (the same, mirrored, for s < 1/2,
    where that form is well defined at s = 0). Rest to rest this is top / (15/8); equal ends at top, top.
    """
    s = _PEAK_GRID[:, None]
    late = s >= 0.5
    near, far = np.where(late, u1, u0), np.where(late, u0, u1)  # the end whose form is regular here
    r = np.where(late, s, 1.0 - s)  # distance from the far end
    g = 30.0 * r**2 * (1.0 - r) ** 2
    slack = top - near
    with np.errstate(divide="ignore", invalid="ignore"):
        free = np.where(slack > 1e-12 * top, np.where(g > 0.0, slack / g, np.inf), 0.0)
        shape = (near - far) * (1.0 + 2.0 * r) / (30.0 * r**2)
    bump = (free + shape).min(axis=0)
    return (u0 + u1) / 2.0 + bump


def _limit_excess(coeffs: np.ndarray, durations: np.ndarray, lim: PathLimits) -> tuple[np.ndarray, np.ndarray]:
    """Per segment: how many times too fast it is for the limits (<= 1: within), and its peak speed."""
    u = np.linspace(0.0, 1.0, LIMIT_SAMPLES_PER_SEGMENT)
    _, vel, acc = _eval_segments(coeffs, np.arange(len(durations))[:, None], durations[:, None] * u)
    speed = np.linalg.norm(vel, axis=-1).max(axis=1)
    climb = np.abs(vel[..., 2]).max(axis=1)
    accel = np.linalg.norm(acc, axis=-1).max(axis=1)
    # Slowing a segment by s scales its speeds by s and its accelerations by s^2.
    excess = np.maximum.reduce([speed / lim.speed_mps, climb / lim.climb_speed_mps, np.sqrt(accel / lim.accel_mps2)])
    return excess, speed


def _arc_samples(durations: np.ndarray, peak_speed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(segment, local time) of samples uniform in time, at most CLEARANCE_SAMPLE_SPACING_M of arc apart."""
    counts = np.maximum(np.ceil(peak_speed * durations / CLEARANCE_SAMPLE_SPACING_M).astype(int), 1) + 1
    seg = np.repeat(np.arange(len(durations)), counts)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    tau = (np.arange(len(seg)) - first[seg]) / (counts[seg] - 1) * durations[seg]
    return seg, tau


def _insert_waypoints(pts: np.ndarray, leg: np.ndarray, positions: np.ndarray, clearance: np.ndarray,
                      min_clearance_m: float) -> np.ndarray:
    """`pts` with, on every leg the trajectory cuts, the polyline point nearest its worst sample there."""
    violating = clearance < min_clearance_m
    new = []
    for i in np.unique(leg[violating]):
        on_leg = np.flatnonzero(violating & (leg == i))
        worst = positions[on_leg[np.argmin(clearance[on_leg])]]
        a, d = pts[i], pts[i + 1] - pts[i]
        frac = float(np.clip(np.dot(worst - a, d) / np.dot(d, d), INSERT_END_FRACTION, 1.0 - INSERT_END_FRACTION))
        new.append((i, a + frac * d))
    out = list(pts)
    for i, p in reversed(new):
        out.insert(i + 1, p)
    return np.array(out)


def _arc_length_m(coeffs: np.ndarray, durations: np.ndarray) -> float:
    """Length of the trajectory: composite Gauss-Legendre quadrature of its speed."""
    k = LENGTH_SUBINTERVALS_PER_SEGMENT
    # Nodes of every subinterval, as fractions of a segment.
    frac = ((np.arange(k)[:, None] + (_GL_NODES[None, :] + 1.0) / 2.0) / k).reshape(-1)
    vel = _eval_segments(coeffs, np.arange(len(durations))[:, None], durations[:, None] * frac)[1]
    weights = np.tile(_GL_WEIGHTS, k) / (2.0 * k)
    return float((np.linalg.norm(vel, axis=-1) @ weights * durations).sum())


# `sample_table` for a compiled caller in another file (sim/physics/stepping.py), by address:
# void(kind, n_segments, starts, durations, coeffs, params, t_s, out), arrays by address.
@cfunc(types.void(types.intp, types.intp, types.intp, types.intp, types.intp, types.intp, types.float64,
                  types.intp), cache=True)
def _sample_table_c(kind, n_segments, starts, durations, coeffs, params, t_s, out):
    sample_table(kind, carray(voidptr(starts), n_segments, np.float64),
                 carray(voidptr(durations), n_segments, np.float64),
                 carray(voidptr(coeffs), (n_segments, 4, 6), np.float64), carray(voidptr(params), 10, np.float64),
                 t_s, carray(voidptr(out), 11, np.float64))


SAMPLE_TABLE_ADDRESS = _sample_table_c.address
