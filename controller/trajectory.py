"""Smooth references for the cascade: every reference has `sample(t_s) -> Setpoint`.

- `MinJerkPath`: rest-to-rest minimum-jerk segments through waypoints, each
  segment's duration set by speed, acceleration and yaw-rate limits.
- `Quintic`: one axis, boundary position/velocity/acceleration at both ends
  (minimum jerk for given boundary conditions); the building block.
- `Hold`, `Step` (raw step, for step-response tuning), `Figure8`, `Circle`.
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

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
        T = duration_s
        self.duration_s = T
        h = x1 - x0
        self.c = np.array([
            x0,
            v0,
            a0 / 2.0,
            (20 * h - (8 * v1 + 12 * v0) * T - (3 * a0 - a1) * T * T) / (2 * T**3),
            (-30 * h + (14 * v1 + 16 * v0) * T + (3 * a0 - 2 * a1) * T * T) / (2 * T**4),
            (12 * h - 6 * (v1 + v0) * T + (a1 - a0) * T * T) / (2 * T**5),
        ])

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
        i = min(max(bisect.bisect_right(self._starts, t_s) - 1, 0), len(self._durations) - 1)
        tau = min(max(t_s - self._starts[i], 0.0), self._durations[i])
        out = np.empty((3, 4))
        _eval_quintics(self._coeffs[i], tau, out)
        return Setpoint(out[0, :3], out[1, :3], out[2, :3], float(out[0, 3]), float(out[1, 3]))


class Hold:
    """Hold a position and heading (the same sample at every time)."""

    def __init__(self, position_m, yaw_rad: float = 0.0) -> None:
        self.position_m = np.array(position_m, dtype=float)
        self.yaw_rad = float(yaw_rad)
        self._sample = Setpoint(self.position_m, np.zeros(3), np.zeros(3), self.yaw_rad, 0.0)

    def sample(self, t_s: float) -> Setpoint:
        return self._sample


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
