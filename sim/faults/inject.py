"""Putting the scenario's faults into the simulation, where a real fault would act.

- The lidar (`LidarFaults`, installed as `perception.lidar.Lidar.beam_fault`): beams lost, ranges off,
  edited in the scan's true returns before the range noise, so the point cloud, its coverage and the
  assessment carry them as a faulty scanner's would.
- The compiled flight loop (`physics_table`, read by `sim.physics.stepping._run`): a rotor's actuator
  command scaled by its efficiency after the mixer (the cascade keeps commanding what it thinks it gets),
  the position estimate's error grown at the drift rate (the controller flies it, the lidar places its
  points with it), and extra air velocity in the wind model's drag.

A run without faults never enters these paths: its loop is the same to the bit as before they existed.
"""
from __future__ import annotations

import numpy as np

from sim.faults.kinds import EstimateDrift, Fault, GustBurst, LidarBias, LidarDropout, MotorDegraded
from sim.physics.stepping import FAULT_DRIFT, FAULT_GUST, FAULT_MOTOR

# `physics_table` rows: (code, start_s, end_s, p0, p1, p2).
TABLE_WIDTH = 6


def physics_table(faults: tuple[Fault, ...]) -> np.ndarray:
    """The faults the flight loop injects, one row each (end inf: to the end of the run)."""
    rows = []
    for f in faults:
        if isinstance(f, MotorDegraded):
            rows.append((FAULT_MOTOR, f.start_s, f.end_or_inf_s, float(f.motor), f.efficiency, 0.0))
        elif isinstance(f, EstimateDrift):
            rows.append((FAULT_DRIFT, f.start_s, f.end_or_inf_s, *f.drift_mps))
        elif isinstance(f, GustBurst):
            rows.append((FAULT_GUST, f.start_s, f.end_or_inf_s, *f.speed_mps, 0.0))
    return np.array(rows, dtype=np.float64).reshape(-1, TABLE_WIDTH)


def has_gusts(faults: tuple[Fault, ...]) -> bool:
    return any(isinstance(f, GustBurst) for f in faults)


class LidarFaults:
    """`Lidar.beam_fault` for the scenario's lidar faults: at a scan starting at t, each active
    `lidar_dropout` loses that share of the beams (drawn from its own generator, so the lidar's own
    draws are those of a healthy scanner), each active `lidar_bias` adds its bias to every range; a
    range pushed outside [min_range_m, max_range_m] is no return, as the scanner reports it."""

    def __init__(self, faults: tuple[Fault, ...], min_range_m: float, max_range_m: float, seed: int) -> None:
        self.dropouts = tuple(f for f in faults if isinstance(f, LidarDropout))
        self.biases = tuple(f for f in faults if isinstance(f, LidarBias))
        self.min_range_m, self.max_range_m = min_range_m, max_range_m
        self.rng = np.random.default_rng([seed, 27])

    @classmethod
    def of(cls, faults: tuple[Fault, ...], lidar_config, seed: int) -> "LidarFaults | None":
        if not any(isinstance(f, (LidarDropout, LidarBias)) for f in faults):
            return None
        return cls(faults, lidar_config.min_range_m, lidar_config.max_range_m, seed)

    def __call__(self, t_start_s: float, hit: np.ndarray, distance_m: np.ndarray) -> None:
        for f in self.dropouts:
            if f.active(t_start_s):
                hit &= self.rng.random(hit.shape[0]) >= f.fraction
        bias = sum(f.bias_m for f in self.biases if f.active(t_start_s))
        if bias:
            distance_m[hit] += bias
            hit &= (distance_m >= self.min_range_m) & (distance_m <= self.max_range_m)
