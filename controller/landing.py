"""Landing: a descent reference with a slow final phase, and PX4's staged touchdown detector.

Descent: a minimum-jerk quintic from rest at the start height down to
`slow_height_m` above touchdown, arriving there at `slow_speed_mps`, then a
constant slow descent that continues `press_depth_m` below the touchdown
height (so the vehicle is still asking to descend when its feet meet the
ground, which is what the detector looks for).

Detector stages (PX4 MulticopterLandDetector):
  FLYING -> GROUND_CONTACT: descent commanded, |vz| small, |vxy| small,
      thrust below hover, all held `ground_contact_hold_s`;
  -> MAYBE_LANDED: ground contact and thrust low (the flight loop spools the
      collective down after ground contact) and small body rates, held;
  -> LANDED: maybe-landed held `landed_hold_s`.
Any condition failing drops back to FLYING (the flight loop then restores
the thrust ceiling).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from controller.state import Setpoint
from controller.trajectory import Quintic, TrajectoryError, min_jerk_duration_s


@dataclass(frozen=True)
class DescentProfile:
    fast_speed_mps: float = 1.0
    slow_speed_mps: float = 0.3
    slow_height_m: float = 0.8
    press_depth_m: float = 1.0
    accel_mps2: float = 1.0

    def __post_init__(self) -> None:
        for name in ("fast_speed_mps", "slow_speed_mps", "slow_height_m", "press_depth_m", "accel_mps2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise TrajectoryError(f"landing profile {name} must be positive, got {value}")
        if self.slow_speed_mps > self.fast_speed_mps:
            raise TrajectoryError("landing profile slow_speed_mps must not exceed fast_speed_mps")


class Descent:
    """Vertical descent reference over (x, y) from `start_z_m` to below `touchdown_z_m`.

    Heights are of the vehicle's reference point (its centre of mass):
    `touchdown_z_m` is where that point is when the feet rest on the ground.
    """

    def __init__(self, xy_m, start_z_m: float, touchdown_z_m: float, start_time_s: float,
                 profile: DescentProfile = DescentProfile(), yaw_rad: float = 0.0) -> None:
        self.xy_m = np.asarray(xy_m, dtype=float)[:2]
        self.profile = profile
        self.yaw_rad = float(yaw_rad)
        self.start_time_s = float(start_time_s)
        self.touchdown_z_m = float(touchdown_z_m)
        slow_start_z = touchdown_z_m + profile.slow_height_m
        drop = start_z_m - slow_start_z
        if drop > 0.0:
            # Duration from the speed limit, the acceleration limit and a soft
            # arrival at the slow speed.
            duration = max(min_jerk_duration_s(drop, profile.fast_speed_mps, profile.accel_mps2), 0.5)
            self._fast = Quintic(start_z_m, 0.0, 0.0, slow_start_z, -profile.slow_speed_mps, 0.0, duration)
            self.slow_start_time_s = self.start_time_s + duration
            self._slow_start_z = slow_start_z
        else:
            self._fast = None
            self.slow_start_time_s = self.start_time_s
            self._slow_start_z = start_z_m
        self._floor_z = touchdown_z_m - profile.press_depth_m
        self.expected_contact_time_s = self.slow_start_time_s + (self._slow_start_z - touchdown_z_m) / profile.slow_speed_mps

    def in_slow_phase(self, t_s: float) -> bool:
        return t_s >= self.slow_start_time_s

    def sample(self, t_s: float) -> Setpoint:
        if self._fast is not None and t_s < self.slow_start_time_s:
            z, vz, az = self._fast.eval(t_s - self.start_time_s)
        else:
            z = self._slow_start_z - self.profile.slow_speed_mps * (t_s - self.slow_start_time_s)
            vz, az = -self.profile.slow_speed_mps, 0.0
            if z <= self._floor_z:
                z, vz = self._floor_z, 0.0
        return Setpoint(np.array([self.xy_m[0], self.xy_m[1], z]), np.array([0.0, 0.0, vz]),
                        np.array([0.0, 0.0, az]), self.yaw_rad, 0.0)


class LandingStage(IntEnum):
    FLYING = 0
    GROUND_CONTACT = 1
    MAYBE_LANDED = 2
    LANDED = 3


@dataclass(frozen=True)
class DetectorConfig:
    vz_max_mps: float = 0.25  # PX4 LNDMC_Z_VEL_MAX
    vxy_max_mps: float = 1.5  # PX4 LNDMC_XY_VEL_MAX
    descent_command_mps: float = 0.1  # descending at least this fast is "trying to land"
    ground_contact_thrust_ratio: float = 0.95  # collective / hover thrust
    low_thrust_ratio: float = 0.35
    body_rate_max_radps: float = math.radians(20.0)  # PX4 LNDMC_ROT_MAX
    ground_contact_hold_s: float = 0.2
    maybe_landed_hold_s: float = 0.15
    landed_hold_s: float = 0.3


class TouchdownDetector:
    def __init__(self, config: DetectorConfig = DetectorConfig()) -> None:
        self.config = config
        self.reset()

    def reset(self) -> None:
        self.stage = LandingStage.FLYING
        self._since = {LandingStage.GROUND_CONTACT: None, LandingStage.MAYBE_LANDED: None, LandingStage.LANDED: None}
        self.landed_time_s: float | None = None

    @property
    def landed(self) -> bool:
        return self.stage == LandingStage.LANDED

    def update(self, t_s: float, thrust_ratio: float, velocity_mps, velocity_setpoint_z_mps: float,
               body_rate_radps) -> LandingStage:
        """One detector tick; `thrust_ratio` is commanded collective / hover thrust."""
        if self.stage == LandingStage.LANDED:
            return self.stage
        c = self.config
        vx, vy, vz = velocity_mps
        contact = (velocity_setpoint_z_mps < -c.descent_command_mps and abs(vz) < c.vz_max_mps
                   and math.hypot(vx, vy) < c.vxy_max_mps and thrust_ratio < c.ground_contact_thrust_ratio)
        if not contact:  # the in-flight case, every tick: no stage can hold
            for stage in self._since:
                self._since[stage] = None
            self.stage = LandingStage.FLYING
            return self.stage
        wx, wy, wz = body_rate_radps
        maybe = thrust_ratio < c.low_thrust_ratio and math.sqrt(wx * wx + wy * wy + wz * wz) < c.body_rate_max_radps
        held_contact = self._held(LandingStage.GROUND_CONTACT, True, t_s, c.ground_contact_hold_s)
        held_maybe = self._held(LandingStage.MAYBE_LANDED, held_contact and maybe, t_s, c.maybe_landed_hold_s)
        held_landed = self._held(LandingStage.LANDED, held_maybe, t_s, c.landed_hold_s)
        if held_landed:
            self.stage = LandingStage.LANDED
            self.landed_time_s = t_s
        elif held_maybe:
            self.stage = LandingStage.MAYBE_LANDED
        elif held_contact:
            self.stage = LandingStage.GROUND_CONTACT
        else:
            self.stage = LandingStage.FLYING
        return self.stage

    def _held(self, stage: LandingStage, condition: bool, t_s: float, hold_s: float) -> bool:
        if not condition:
            self._since[stage] = None
            return False
        if self._since[stage] is None:
            self._since[stage] = t_s
        return t_s - self._since[stage] >= hold_s
