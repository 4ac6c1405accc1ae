"""Kinematic lidar sweeps: the sensor pose is set directly, nothing flies.

For tests and benchmarks. A mission sweeps by yawing the flying vehicle and
calling `Lidar.scan` every scan period; this module reproduces that motion
(hover at a point, constant yaw rate) without the flight loop, and gives the
state estimate a seeded error so the points carry it as in flight.
"""
from __future__ import annotations

import math
import dataclasses
from dataclasses import dataclass

import mujoco
import numpy as np

from perception.config import PerceptionError, require_range
from perception.lidar import Lidar, Scan
from perception.pose import Pose, quat_from_rotvec, quat_from_yaw, quat_multiply


@dataclass(frozen=True)
class PoseError:
    """State-estimate error: a bias held for the whole sweep plus per-scan jitter.

    Each component is drawn per sweep (bias) or per scan (jitter) from a zero
    mean Gaussian with the given standard deviation.
    """

    position_bias_m: float = 0.0
    attitude_bias_rad: float = 0.0
    position_jitter_m: float = 0.0
    attitude_jitter_rad: float = 0.0

    def __post_init__(self) -> None:
        for key in ("position_bias_m", "attitude_bias_rad", "position_jitter_m", "attitude_jitter_rad"):
            require_range(key, getattr(self, key), 0.0)


@dataclass(frozen=True)
class SweepPlan:
    """Hover at `position_m` and yaw from `yaw_start_rad` through `yaw_span_rad`, anticlockwise
    (`yaw_direction` 1) or clockwise (-1)."""

    position_m: tuple[float, float, float]
    yaw_start_rad: float = 0.0
    yaw_span_rad: float = math.pi
    yaw_rate_radps: float = math.radians(90.0)
    yaw_direction: float = 1.0

    def __post_init__(self) -> None:
        require_range("yaw_rate_radps", self.yaw_rate_radps, 0.0, lo_open=True)
        require_range("yaw_span_rad", self.yaw_span_rad, 0.0, lo_open=True)
        if self.yaw_direction not in (1.0, -1.0):
            raise PerceptionError(f"yaw_direction: must be 1 or -1, got {self.yaw_direction}")

    @property
    def duration_s(self) -> float:
        return self.yaw_span_rad / self.yaw_rate_radps

    @property
    def yaw_end_rad(self) -> float:
        return self.yaw_start_rad + self.yaw_direction * self.yaw_span_rad

    def back(self) -> "SweepPlan":
        """The sweep back over the same span, as a mission re-scans an undecidable site."""
        return dataclasses.replace(self, yaw_start_rad=self.yaw_end_rad, yaw_direction=-self.yaw_direction)


@dataclass(frozen=True)
class Sweep:
    """The scans of one sweep and the estimate's bias held during it (the truth, for tests)."""

    scans: list[Scan]
    position_bias_m: np.ndarray
    attitude_bias_rotvec: np.ndarray


def kinematic_sweep(lidar: Lidar, data: mujoco.MjData, plan: SweepPlan, rng: np.random.Generator,
                    error: PoseError = PoseError(), t_start_s: float = 0.0, held_bias: Sweep | None = None) -> Sweep:
    """All scans of one sweep; `data` must hold the world's geom poses (after mj_forward). With
    `held_bias` the estimate keeps that sweep's biases (the same hover) instead of drawing new ones."""
    if not isinstance(rng, np.random.Generator):
        raise PerceptionError("rng: must be a numpy.random.Generator")
    position = np.asarray(plan.position_m, float)
    period = lidar.config.scan_period_s

    def truth(t_s: float) -> Pose:
        return Pose(position, quat_from_yaw(plan.yaw_start_rad
                                            + plan.yaw_direction * plan.yaw_rate_radps * (t_s - t_start_s)))

    if held_bias is None:
        bias_position = rng.normal(0.0, error.position_bias_m, 3)
        bias_rotation = rng.normal(0.0, error.attitude_bias_rad, 3)
    else:
        bias_position, bias_rotation = held_bias.position_bias_m, held_bias.attitude_bias_rotvec
    scans = []
    for k in range(max(1, math.ceil(plan.duration_s / period))):
        offset = bias_position + rng.normal(0.0, error.position_jitter_m, 3)
        rotation = quat_from_rotvec(bias_rotation + rng.normal(0.0, error.attitude_jitter_rad, 3))

        def estimate(t_s: float, offset=offset, rotation=rotation) -> Pose:
            true = truth(t_s)
            return Pose(true.position_m + offset, quat_multiply(rotation, true.quat_wxyz))

        scans.append(lidar.scan(data, t_start_s + k * period, estimate, truth))
    return Sweep(scans, bias_position, bias_rotation)
