"""The fault kinds a scenario may inject (`[[faults]]`, CONTRACTS.md section 12): one frozen dataclass each.

This is the room's template (as RotorPy keeps one per folder of several kinds): every kind is a `Fault`
with `kind`, `start_s` (sim time) and `end_s` (None: to the end of the run), plus its own parameters,
each declared once in `PARAMETERS` with its range and default so the scenario reader
(`sim.world.scenario._fault`) checks them all alike and docs/faults.md can list them. A new kind adds
a dataclass here, its row in `PARAMETERS`, its injection in `sim.faults.inject` and, if it can be
noticed, a detector in `sim.faults.detect`.

Where each is injected (never told to the mission): the lidar's beams (`lidar_dropout`, `lidar_bias`),
one rotor's thrust in the compiled flight loop (`motor_degraded`), the position estimate the controller
and the lidar use (`estimate_drift`), the wind model's air velocity (`gust_burst`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Fault:
    kind = ""
    start_s: float
    end_s: float | None = None  # None: to the end of the run

    def active(self, t_s: float) -> bool:
        return self.start_s <= t_s and (self.end_s is None or t_s < self.end_s)

    @property
    def end_or_inf_s(self) -> float:
        return math.inf if self.end_s is None else self.end_s


@dataclass(frozen=True)
class LidarDropout(Fault):
    """This share of the beams of every scan returns nothing (1: a dead lidar)."""

    kind = "lidar_dropout"
    fraction: float = 1.0


@dataclass(frozen=True)
class LidarBias(Fault):
    """Every range reads `bias_m` long (negative: short)."""

    kind = "lidar_bias"
    bias_m: float = 0.0


@dataclass(frozen=True)
class MotorDegraded(Fault):
    """Rotor `motor` gives `efficiency` times the thrust commanded (models/quadrotor.xml's rotor0..3)."""

    kind = "motor_degraded"
    motor: int = 0
    efficiency: float = 1.0


@dataclass(frozen=True)
class EstimateDrift(Fault):
    """The position estimate's error grows by `drift_mps` (world x, y, z) every second from `start_s`;
    at `end_s` the estimate is right again (a position fix regained)."""

    kind = "estimate_drift"
    drift_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class GustBurst(Fault):
    """`speed_mps` (world x, y) of wind on top of the `[wind]` model while active."""

    kind = "gust_burst"
    speed_mps: tuple[float, float] = (0.0, 0.0)


KINDS: dict[str, type[Fault]] = {c.kind: c for c in (LidarDropout, LidarBias, MotorDegraded, EstimateDrift, GustBurst)}


@dataclass(frozen=True)
class Parameter:
    """One kind-specific key: `shape` "number", "integer" or a vector length; `lo`/`hi` bound each
    entry; `default` None: required."""

    name: str
    shape: str | int
    lo: float
    hi: float
    default: object = None
    meaning: str = ""


PARAMETERS: dict[str, tuple[Parameter, ...]] = {
    "lidar_dropout": (Parameter("fraction", "number", 0.0, 1.0, 1.0, "share of the beams that return nothing"),),
    "lidar_bias": (Parameter("bias_m", "number", -10.0, 10.0, None, "added to every range, m"),),
    "motor_degraded": (Parameter("motor", "integer", 0, 3, None, "rotor0..3 of models/quadrotor.xml"),
                       Parameter("efficiency", "number", 0.0, 1.0, None, "thrust given / thrust commanded")),
    "estimate_drift": (Parameter("drift_mps", 3, -5.0, 5.0, None, "[x, y, z] growth of the position error, m/s"),),
    "gust_burst": (Parameter("speed_mps", 2, -30.0, 30.0, None, "[x, y] of extra wind, m/s"),),
}
