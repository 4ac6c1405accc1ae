"""The data crossing the controller boundary: airframe, state estimate, setpoint.

`sim/physics/vehicle.py` is the one place MuJoCo data becomes a `StateEstimate` and a
model becomes an `Airframe`; everything in `controller/` consumes these.
Quaternions are [w, x, y, z], body frame FLU (x forward, y left, z up),
world frame ENU-like with z up.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GRAVITY_MPS2 = 9.81

# name -> (offset, size) in StateEstimate.packed; the order of the sensors in
# models/quadrotor.xml, so reading them is one slice copy.
ESTIMATE_LAYOUT = {
    "body_rate_radps": (0, 3),
    "specific_force_mps2": (3, 3),
    "quaternion_wxyz": (6, 4),
    "position_m": (10, 3),
    "velocity_mps": (13, 3),
}
ESTIMATE_SIZE = 16


@dataclass(frozen=True)
class Airframe:
    """Rigid-body and rotor parameters, derived from the loaded model.

    `allocation` maps rotor thrusts (N) to [collective thrust N, roll, pitch,
    yaw torque N m] about the centre of mass in the body frame.
    """

    mass_kg: float
    inertia_kgm2: np.ndarray  # (3,) principal moments about body x, y, z
    allocation: np.ndarray  # (4, n_rotors)
    rotor_thrust_max_n: float
    motor_time_constant_s: float
    gravity_mps2: float = GRAVITY_MPS2

    def __post_init__(self) -> None:
        if self.allocation.shape[0] != 4:
            raise ValueError("allocation must have 4 rows: thrust, roll, pitch, yaw")
        rank = np.linalg.matrix_rank(self.allocation)
        if rank < 4:
            raise ValueError(f"allocation matrix has rank {rank}: the rotors cannot control all axes")

    @property
    def n_rotors(self) -> int:
        return self.allocation.shape[1]

    @property
    def mixer(self) -> np.ndarray:
        """(n_rotors, 4) pseudo-inverse of `allocation`: wrench -> rotor thrusts."""
        return np.linalg.pinv(self.allocation)

    @property
    def hover_thrust_n(self) -> float:
        return self.mass_kg * self.gravity_mps2

    @property
    def hover_thrusts_n(self) -> np.ndarray:
        """(n_rotors,) rotor thrusts that balance gravity with zero torque."""
        return self.mixer @ np.array([self.hover_thrust_n, 0.0, 0.0, 0.0])

    @property
    def thrust_max_n(self) -> float:
        return self.rotor_thrust_max_n * self.n_rotors


def tilt_rad(quaternion_wxyz) -> np.ndarray:
    """Angle between body z and world z, of one [w, x, y, z] quaternion or of each row of an (n, 4) array."""
    q = np.asarray(quaternion_wxyz, float)
    return tilt_from_cos(1.0 - 2.0 * (q[..., 1] ** 2 + q[..., 2] ** 2))


def tilt_from_cos(cos_tilt) -> np.ndarray:
    """The tilt (rad) whose cosine `tilt_rad` computed (a compiled loop keeps the smallest cosine)."""
    return np.arccos(np.clip(cos_tilt, -1.0, 1.0))


class StateEstimate:
    """What the autopilot believes; updated in place by the vehicle.

    The fields are views into one packed array (layout `ESTIMATE_LAYOUT`), so
    the compiled cascade takes the whole estimate as one argument.
    """

    def __init__(self) -> None:
        self.time_s = 0.0
        self.packed = np.zeros(ESTIMATE_SIZE)
        views = {name: self.packed[start:start + size] for name, (start, size) in ESTIMATE_LAYOUT.items()}
        self.position_m: np.ndarray = views["position_m"]
        self.velocity_mps: np.ndarray = views["velocity_mps"]  # world frame
        self.quaternion_wxyz: np.ndarray = views["quaternion_wxyz"]
        self.body_rate_radps: np.ndarray = views["body_rate_radps"]  # body frame
        self.specific_force_mps2: np.ndarray = views["specific_force_mps2"]  # body frame
        self.quaternion_wxyz[0] = 1.0

    def __repr__(self) -> str:
        fields = ", ".join(f"{name}={getattr(self, name)}" for name in ("time_s", *ESTIMATE_LAYOUT))
        return f"StateEstimate({fields})"

    @property
    def yaw_rad(self) -> float:
        w, x, y, z = self.quaternion_wxyz
        return float(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


@dataclass(frozen=True)
class Setpoint:
    """A reference sample: flat outputs of the quadrotor and their derivatives."""

    position_m: np.ndarray
    velocity_mps: np.ndarray
    acceleration_mps2: np.ndarray
    yaw_rad: float
    yaw_rate_radps: float = 0.0
