"""Pure pursuit for the skid-steer rover: path, pose in, wheel speeds out (no MuJoCo).

Each tick the controller finds the path point `lookahead_m` ahead of the
rover's projection on the path and steers on the arc through it (curvature
2 sin(alpha) / lookahead, alpha = its bearing in the body frame). Speed is
the cruise speed, ramped by the acceleration limit, slowed so the rover can
stop at the path's end, and slowed on tight arcs; a bearing beyond
`turn_in_place_deg` turns it on the spot first. The side speeds come from the
skid-steer kinematics with an effective track (the wheels scrub sideways in
a turn, so the yaw rate is lower than a differential drive's) and are scaled
together into the wheel speed limit, which keeps the arc.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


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

    def __post_init__(self) -> None:
        for name in ("cruise_speed_mps", "lookahead_m", "max_accel_mps2", "max_wheel_speed_radps", "wheel_radius_m",
                     "effective_track_m", "turn_rate_radps", "max_lateral_accel_mps2", "arrive_tolerance_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"PursuitConfig.{name} must be a positive number, got {value!r}")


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
        self._s = 0.0  # progress along the path: only moves forward, so a path that doubles back is followed
        self._speed = 0.0

    def point_at(self, s_m: float) -> np.ndarray:
        s = min(max(s_m, 0.0), self.length_m)
        i = int(np.clip(np.searchsorted(self._cum, s, side="right") - 1, 0, len(self._seg_len) - 1))
        u = (s - self._cum[i]) / self._seg_len[i] if self._seg_len[i] > 0 else 0.0
        return self.path[i] + u * (self.path[i + 1] - self.path[i])

    def _project(self, xy: np.ndarray) -> float:
        """Arc length of the closest path point within a window ahead of the last progress."""
        window = self._s + 2.0 * self.config.lookahead_m + 1.0
        best_s, best_d = self._s, math.inf
        i0 = int(max(np.searchsorted(self._cum, self._s, side="right") - 1, 0))
        for i in range(i0, len(self._seg_len)):
            if self._cum[i] > window:
                break
            a, d = self.path[i], self.path[i + 1] - self.path[i]
            L2 = float(d @ d)
            u = 0.0 if L2 == 0 else float(np.clip((xy - a) @ d / L2, 0.0, 1.0))
            dist = float(np.linalg.norm(a + u * d - xy))
            s = self._cum[i] + u * self._seg_len[i]
            if dist < best_d and s >= self._s:
                best_s, best_d = s, dist
        return best_s

    def command(self, xy, yaw_rad: float, dt_s: float) -> WheelCommand:
        c = self.config
        xy = np.asarray(xy, float)[:2]
        self._s = self._project(xy)
        end = self.path[-1]
        to_end = float(np.linalg.norm(end - xy))
        remaining = max(self.length_m - self._s, to_end if self._s >= self.length_m - 1e-9 else 0.0)
        if to_end <= c.arrive_tolerance_m or (self._s >= self.length_m - 1e-9 and self._behind(end, xy, yaw_rad)):
            self._speed = 0.0
            return WheelCommand(0.0, 0.0, 0.0, 0.0, 0.0, True)
        target = self.point_at(self._s + c.lookahead_m)
        if np.linalg.norm(target - xy) < 0.5 * c.lookahead_m:
            target = end  # near the end the lookahead point collapses onto it: aim at the end itself
        dx, dy = target - xy
        alpha = _wrap(math.atan2(dy, dx) - yaw_rad)
        distance = max(math.hypot(dx, dy), 1e-6)
        curvature = 2.0 * math.sin(alpha) / distance
        if abs(alpha) > math.radians(c.turn_in_place_deg):
            if self._speed > 0.0:  # brake along the arc first, then turn on the spot
                self._speed = max(self._speed - c.max_accel_mps2 * dt_s, 0.0)
                return self._wheels(self._speed, self._speed * curvature, remaining)
            return self._wheels(0.0, math.copysign(c.turn_rate_radps, alpha), remaining)
        v_stop = math.sqrt(2.0 * c.max_accel_mps2 * max(remaining, 0.0))
        v_turn = math.sqrt(c.max_lateral_accel_mps2 / abs(curvature)) if curvature != 0 else math.inf
        v_goal = min(c.cruise_speed_mps, v_stop, v_turn)
        # slow starts from standstill, stops by the same limit
        self._speed = float(np.clip(v_goal, self._speed - c.max_accel_mps2 * dt_s, self._speed + c.max_accel_mps2 * dt_s))
        return self._wheels(self._speed, self._speed * curvature, remaining)

    def _behind(self, end: np.ndarray, xy: np.ndarray, yaw_rad: float) -> bool:
        """Past the end: the end point lies behind the rover (it overshot the last bit)."""
        d = end - xy
        return float(d @ [math.cos(yaw_rad), math.sin(yaw_rad)]) <= 0.0

    def _wheels(self, v: float, omega: float, remaining: float) -> WheelCommand:
        c = self.config
        half = 0.5 * c.effective_track_m * omega
        left, right = (v - half) / c.wheel_radius_m, (v + half) / c.wheel_radius_m
        peak = max(abs(left), abs(right))
        if peak > c.max_wheel_speed_radps:
            scale = c.max_wheel_speed_radps / peak  # both sides together: the same arc, slower
            left, right, v, omega = left * scale, right * scale, v * scale, omega * scale
            self._speed = v
        return WheelCommand(left, right, v, omega, remaining, False)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi
