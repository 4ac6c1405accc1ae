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
from numba import carray, cfunc, njit, types

from controller.native import voidptr
from controller.state import Setpoint
from controller.trajectory import (DESCENT_FAST_DURATION_S, DESCENT_FLOOR_Z, DESCENT_HAS_FAST, DESCENT_SLOW_SPEED,
                                   DESCENT_SLOW_START_S, DESCENT_SLOW_START_Z, DESCENT_START_S, DESCENT_X,
                                   DESCENT_Y, DESCENT_YAW, TABLE_DESCENT, Quintic, ReferenceTable,
                                   TrajectoryError, min_jerk_duration_s)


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

    @property
    def table(self) -> ReferenceTable:
        params = np.zeros(10)
        params[DESCENT_X], params[DESCENT_Y], params[DESCENT_YAW] = self.xy_m[0], self.xy_m[1], self.yaw_rad
        params[DESCENT_START_S], params[DESCENT_SLOW_START_S] = self.start_time_s, self.slow_start_time_s
        params[DESCENT_SLOW_START_Z], params[DESCENT_SLOW_SPEED] = self._slow_start_z, self.profile.slow_speed_mps
        params[DESCENT_FLOOR_Z] = self._floor_z
        coeffs = np.zeros((1, 4, 6))
        if self._fast is not None:
            params[DESCENT_HAS_FAST], params[DESCENT_FAST_DURATION_S] = 1.0, self._fast.duration_s
            coeffs[0, 0] = self._fast.c
        return ReferenceTable(TABLE_DESCENT, np.zeros(1), np.zeros(1), coeffs, params)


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


# `TouchdownDetector.state`: the stage, since when each stage's condition has held (NaN: not
# holding), the time LANDED was declared (NaN before).
DETECTOR_STAGE, DETECTOR_SINCE_CONTACT, DETECTOR_SINCE_MAYBE, DETECTOR_SINCE_LANDED, DETECTOR_LANDED_TIME = range(5)
DETECTOR_STATE_SIZE = 5


class TouchdownDetector:
    """The stages over a small state array, so the compiled flight loop runs the same update."""

    def __init__(self, config: DetectorConfig = DetectorConfig()) -> None:
        self.config = config
        c = config
        self.config_array = np.array([c.vz_max_mps, c.vxy_max_mps, c.descent_command_mps,
                                      c.ground_contact_thrust_ratio, c.low_thrust_ratio, c.body_rate_max_radps,
                                      c.ground_contact_hold_s, c.maybe_landed_hold_s, c.landed_hold_s])
        self.state = np.zeros(DETECTOR_STATE_SIZE)
        self.reset()

    def reset(self) -> None:
        self.state[:] = np.nan
        self.state[DETECTOR_STAGE] = LandingStage.FLYING

    @property
    def stage(self) -> LandingStage:
        return LandingStage(int(self.state[DETECTOR_STAGE]))

    @property
    def landed_time_s(self) -> float | None:
        t = self.state[DETECTOR_LANDED_TIME]
        return None if math.isnan(t) else float(t)

    @property
    def landed(self) -> bool:
        return self.stage == LandingStage.LANDED

    def update(self, t_s: float, thrust_ratio: float, velocity_mps, velocity_setpoint_z_mps: float,
               body_rate_radps) -> LandingStage:
        """One detector tick; `thrust_ratio` is commanded collective / hover thrust."""
        vx, vy, vz = velocity_mps
        wx, wy, wz = body_rate_radps
        return LandingStage(detector_update(self.state, self.config_array, t_s, thrust_ratio, vx, vy, vz,
                                            velocity_setpoint_z_mps, wx, wy, wz))


@njit(cache=True)
def _held(state, since, condition, t_s, hold_s):
    if not condition:
        state[since] = np.nan
        return False
    if math.isnan(state[since]):
        state[since] = t_s
    return t_s - state[since] >= hold_s


@njit(cache=True)
def detector_update(state, config, t_s, thrust_ratio, vx, vy, vz, velocity_setpoint_z_mps, wx, wy, wz):
    """`TouchdownDetector.update` on its state array and `config_array`; returns the stage."""
    if state[DETECTOR_STAGE] == 3:  # LANDED
        return 3
    vz_max, vxy_max, descent_command, contact_thrust, low_thrust, rate_max = (
        config[0], config[1], config[2], config[3], config[4], config[5])
    contact = (velocity_setpoint_z_mps < -descent_command and abs(vz) < vz_max
               and math.hypot(vx, vy) < vxy_max and thrust_ratio < contact_thrust)
    if not contact:  # the in-flight case, every tick: no stage can hold
        state[DETECTOR_SINCE_CONTACT] = state[DETECTOR_SINCE_MAYBE] = state[DETECTOR_SINCE_LANDED] = np.nan
        state[DETECTOR_STAGE] = 0
        return 0
    maybe = thrust_ratio < low_thrust and math.sqrt(wx * wx + wy * wy + wz * wz) < rate_max
    held_contact = _held(state, DETECTOR_SINCE_CONTACT, True, t_s, config[6])
    held_maybe = _held(state, DETECTOR_SINCE_MAYBE, held_contact and maybe, t_s, config[7])
    held_landed = _held(state, DETECTOR_SINCE_LANDED, held_maybe, t_s, config[8])
    if held_landed:
        stage = 3
        state[DETECTOR_LANDED_TIME] = t_s
    elif held_maybe:
        stage = 2
    elif held_contact:
        stage = 1
    else:
        stage = 0
    state[DETECTOR_STAGE] = stage
    return stage


# `detector_update` for a compiled caller in another file (sim/physics/stepping.py), by address:
# void(state, config, t_s, thrust_ratio, vx, vy, vz, velocity_setpoint_z, wx, wy, wz).
@cfunc(types.void(types.intp, types.intp, *([types.float64] * 9)), cache=True)
def _detector_update_c(state, config, t_s, thrust_ratio, vx, vy, vz, velocity_setpoint_z_mps, wx, wy, wz):
    detector_update(carray(voidptr(state), DETECTOR_STATE_SIZE, np.float64), carray(voidptr(config), 9, np.float64),
                    t_s, thrust_ratio, vx, vy, vz, velocity_setpoint_z_mps, wx, wy, wz)


DETECTOR_UPDATE_ADDRESS = _detector_update_c.address
