"""The MuJoCo quadrotor as the controller sees it: sensors in, rotor thrusts out.

`Vehicle` finds the vehicle by name (root body `quadrotor`, actuators
`rotor0..3`, sensors `gyro`, `accelerometer`, `orientation`, `position`,
`velocity`) in any model that contains it: `models/scene_flat.xml` or a
mission world composed with MjSpec. It derives the `Airframe` (mass,
inertia, allocation matrix from rotor sites and gears, thrust limit, motor
lag) from the compiled model, so no airframe number is typed twice. This is
the one place MuJoCo data becomes a controller `StateEstimate`.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from controller.state import ESTIMATE_LAYOUT, ESTIMATE_SIZE, Airframe, StateEstimate
from sim.physics.stepping import NormalPool

MODELS_DIR = Path(__file__).resolve().parents[2] / "models"
VEHICLE_XML = MODELS_DIR / "quadrotor.xml"
SCENE_FLAT_XML = MODELS_DIR / "scene_flat.xml"

ROOT_BODY = "quadrotor"
VEHICLE_GEOMGROUP = 3  # every vehicle geom (models/quadrotor.xml): the lidar masks it, a renderer must turn it on
ROTORS = ("rotor0", "rotor1", "rotor2", "rotor3")
FEET = ("foot0", "foot1", "foot2", "foot3")
SENSORS = ("gyro", "accelerometer", "orientation", "position", "velocity")
# StateEstimate field -> the sensor that measures it
ESTIMATE_SENSORS = {
    "position_m": "position",
    "velocity_mps": "velocity",
    "quaternion_wxyz": "orientation",
    "body_rate_radps": "gyro",
    "specific_force_mps2": "accelerometer",
}


class VehicleError(ValueError):
    """The model lacks a part of the vehicle, or a vehicle setting is invalid."""

    input_error = True


@dataclass(frozen=True)
class SensorNoise:
    """White noise (sigma per sample) and constant biases (sigma of the seeded draw), SI units."""

    position_sigma_m: float = 0.0
    velocity_sigma_mps: float = 0.0
    attitude_sigma_rad: float = 0.0
    gyro_sigma_radps: float = 0.0
    accel_sigma_mps2: float = 0.0
    position_bias_sigma_m: float = 0.0
    gyro_bias_sigma_radps: float = 0.0

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not (math.isfinite(value) and value >= 0.0):
                raise VehicleError(f"sensor noise {name} must be finite and >= 0, got {value}")

    @property
    def is_zero(self) -> bool:
        return all(v == 0.0 for v in vars(self).values())


class Vehicle:
    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, *, noise: SensorNoise | None = None,
                 seed: int = 0) -> None:
        self.model = model
        self.data = data
        self.body_id = self._id(mujoco.mjtObj.mjOBJ_BODY, ROOT_BODY)
        jnt = model.body_jntadr[self.body_id]
        if jnt < 0 or model.jnt_type[jnt] != mujoco.mjtJoint.mjJNT_FREE:
            raise VehicleError(f"body {ROOT_BODY!r} must have a freejoint")
        self.qpos_adr = int(model.jnt_qposadr[jnt])
        self.qvel_adr = int(model.jnt_dofadr[jnt])
        self.actuator_ids = np.array([self._id(mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in ROTORS])
        self.foot_geom_ids = np.array([self._id(mujoco.mjtObj.mjOBJ_GEOM, n) for n in FEET])
        self.airframe = self._derive_airframe()
        self._ctrl_slice = _contiguous(self.actuator_ids)
        self._act_adr = np.array([model.actuator_actadr[i] for i in self.actuator_ids])
        gains = model.actuator_gainprm[self.actuator_ids, 0]
        self._ctrl_per_newton = 1.0 / gains
        self._unit_gain = bool(np.all(gains == 1.0))

        # sensordata indices in the order of StateEstimate.packed: one slice copy
        # when they are adjacent in that order (as in quadrotor.xml, also after
        # MjSpec attach), one `np.take` otherwise; no allocation either way.
        ids = {n: self._id(mujoco.mjtObj.mjOBJ_SENSOR, n) for n in SENSORS}
        dims = [int(model.sensor_dim[i]) for i in ids.values()]
        if dims != [3, 3, 4, 3, 3]:
            raise VehicleError(f"vehicle sensors {SENSORS} must have dims 3, 3, 4, 3, 3, got {dims}")
        order = []
        for field, (_, size) in sorted(ESTIMATE_LAYOUT.items(), key=lambda item: item[1][0]):
            adr = int(model.sensor_adr[ids[ESTIMATE_SENSORS[field]]])
            order.extend(range(adr, adr + size))
        self._sensor_order = np.array(order, dtype=np.intp)
        self._sensor_slice = _contiguous(self._sensor_order)
        self.estimate = StateEstimate()
        # The bindings build a new array object on every `data.sensordata` / `data.ctrl`
        # access (about a microsecond); these views of the same memory are built once.
        self._sensordata = data.sensordata
        self._ctrl = data.ctrl
        self.noise = noise if noise is not None and not noise.is_zero else None
        self._rng = np.random.default_rng(seed)
        # Draws per estimate: white noise for every entry, then an axis (3) and an angle (1) of attitude noise.
        self.noise_width = 0
        if self.noise is not None:
            n = self.noise
            self._sigma = np.zeros(ESTIMATE_SIZE)
            self._bias = np.zeros(ESTIMATE_SIZE)
            for field, sigma in (("position_m", n.position_sigma_m), ("velocity_mps", n.velocity_sigma_mps),
                                 ("body_rate_radps", n.gyro_sigma_radps), ("specific_force_mps2", n.accel_sigma_mps2)):
                start, size = ESTIMATE_LAYOUT[field]
                self._sigma[start:start + size] = sigma
            for field, sigma in (("position_m", n.position_bias_sigma_m), ("body_rate_radps", n.gyro_bias_sigma_radps)):
                start, size = ESTIMATE_LAYOUT[field]
                self._bias[start:start + size] = self._rng.normal(0.0, sigma, size)
            self.noise_width = ESTIMATE_SIZE + (4 if n.attitude_sigma_rad > 0.0 else 0)
        # the draws after the biases, shared with the compiled loop
        self.noise_pool = NormalPool(self._rng)

    # --- model introspection -------------------------------------------
    def _id(self, obj: mujoco.mjtObj, name: str) -> int:
        i = mujoco.mj_name2id(self.model, obj, name)
        if i < 0:
            kind = obj.name.removeprefix("mjOBJ_").lower()
            raise VehicleError(f"model has no {kind} named {name!r} (is models/quadrotor.xml in it?)")
        return i

    def _derive_airframe(self) -> Airframe:
        m, b = self.model, self.body_id
        if m.body_subtreemass[b] != m.body_mass[b]:
            raise VehicleError(f"body {ROOT_BODY!r} must be a single rigid body (it has child bodies with mass)")
        com = m.body_ipos[b]
        rot_inertial = np.zeros(9)
        mujoco.mju_quat2Mat(rot_inertial, m.body_iquat[b])
        rot_inertial = rot_inertial.reshape(3, 3)
        inertia_body = rot_inertial @ np.diag(m.body_inertia[b]) @ rot_inertial.T
        allocation = np.zeros((4, len(ROTORS)))
        thrust_max = []
        taus = []
        for col, a in enumerate(self.actuator_ids):
            name = ROTORS[col]
            if m.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_SITE:
                raise VehicleError(f"actuator {name!r} must act on a site")
            site = m.actuator_trnid[a, 0]
            if m.site_bodyid[site] != b:
                raise VehicleError(f"actuator {name!r} site must belong to body {ROOT_BODY!r}")
            rot = np.zeros(9)
            mujoco.mju_quat2Mat(rot, m.site_quat[site])
            rot = rot.reshape(3, 3)
            gain = m.actuator_gainprm[a, 0]
            gear = m.actuator_gear[a]
            force = gain * rot @ gear[:3]
            torque = gain * rot @ gear[3:] + np.cross(m.site_pos[site] - com, force)
            if np.hypot(force[0], force[1]) > 1e-6 * abs(force[2]):
                raise VehicleError(f"actuator {name!r} must thrust along body z")
            allocation[:, col] = (force[2], torque[0], torque[1], torque[2])
            if not m.actuator_ctrllimited[a]:
                raise VehicleError(f"actuator {name!r} needs a ctrlrange (its maximum thrust)")
            thrust_max.append(gain * m.actuator_ctrlrange[a, 1])
            taus.append(m.actuator_dynprm[a, 0] if m.actuator_dyntype[a] == mujoco.mjtDyn.mjDYN_FILTER else 0.0)
        if max(thrust_max) - min(thrust_max) > 1e-9:
            raise VehicleError("rotors must share one maximum thrust")
        return Airframe(
            mass_kg=float(m.body_mass[b]),
            inertia_kgm2=np.diag(inertia_body).copy(),
            allocation=allocation,
            rotor_thrust_max_n=float(thrust_max[0]),
            motor_time_constant_s=float(max(taus)),
            gravity_mps2=float(-m.opt.gravity[2]),
        )

    @property
    def foot_positions_body_m(self) -> np.ndarray:
        """(4, 3) foot sphere centres relative to the centre of mass, body frame."""
        return self.model.geom_pos[self.foot_geom_ids] - self.model.body_ipos[self.body_id]

    @property
    def foot_radius_m(self) -> float:
        return float(self.model.geom_size[self.foot_geom_ids[0], 0])

    @property
    def rest_height_m(self) -> float:
        """Height of the centre of mass above flat ground when standing on the feet."""
        return float(-(self.foot_positions_body_m[:, 2].min() - self.foot_radius_m))

    # --- state in, commands out ----------------------------------------
    def read_estimate(self, data: mujoco.MjData) -> StateEstimate:
        """Refresh `self.estimate` in place from the sensors (plus noise and bias if configured)."""
        packed = self.estimate.packed
        sensordata = self._sensordata if data is self.data else data.sensordata
        if self._sensor_slice is not None:
            packed[:] = sensordata[self._sensor_slice]
        else:
            np.take(sensordata, self._sensor_order, out=packed)
        if self.noise is not None:
            draws = self.noise_pool.take(self.noise_width)
            packed += draws[:ESTIMATE_SIZE] * self._sigma + self._bias
            if self.noise.attitude_sigma_rad > 0.0:
                q = self.estimate.quaternion_wxyz
                dq = np.empty(4)
                mujoco.mju_axisAngle2Quat(dq, _unit(draws[ESTIMATE_SIZE:ESTIMATE_SIZE + 3]),
                                          abs(self.noise.attitude_sigma_rad * draws[ESTIMATE_SIZE + 3]))
                mujoco.mju_mulQuat(q, q.copy(), dq)
                q /= np.linalg.norm(q)
        self.estimate.time_s = data.time
        return self.estimate

    def write_thrusts(self, data: mujoco.MjData, thrusts_n) -> None:
        ctrl = self._ctrl if data is self.data else data.ctrl
        if self._ctrl_slice is not None:
            ctrl[self._ctrl_slice] = thrusts_n
        else:
            ctrl[self.actuator_ids] = thrusts_n
        if not self._unit_gain:
            ctrl[self.actuator_ids] *= self._ctrl_per_newton

    def place(self, data: mujoco.MjData, position_m, yaw_rad: float = 0.0, velocity_mps=(0.0, 0.0, 0.0),
              motors_hover: bool = True) -> None:
        """Put the vehicle at a pose (level, heading `yaw_rad`), with motors at hover or idle."""
        a = self.qpos_adr
        data.qpos[a:a + 3] = position_m
        data.qpos[a + 3:a + 7] = (math.cos(yaw_rad / 2), 0.0, 0.0, math.sin(yaw_rad / 2))
        v = self.qvel_adr
        data.qvel[v:v + 3] = velocity_mps
        data.qvel[v + 3:v + 6] = 0.0
        thrusts = self.airframe.hover_thrusts_n if motors_hover else np.zeros(len(ROTORS))
        self.write_thrusts(data, thrusts)
        data.act[self._act_adr] = data.ctrl[self.actuator_ids]
        mujoco.mj_forward(self.model, data)

    def position_true_m(self, data: mujoco.MjData) -> np.ndarray:
        """Ground-truth position of the centre of mass (for scoring, never for control)."""
        return data.xipos[self.body_id]


@functools.lru_cache(maxsize=1)
def vehicle_airframe() -> Airframe:
    """The airframe of models/quadrotor.xml, as a `Vehicle` in any world built around it derives it
    (for checks before a world exists, e.g. the wind against the vehicle's authority)."""
    model = mujoco.MjModel.from_xml_path(str(VEHICLE_XML))
    return Vehicle(model, mujoco.MjData(model)).airframe


def load_scene(path: Path | str = SCENE_FLAT_XML) -> tuple[mujoco.MjModel, mujoco.MjData]:
    model = mujoco.MjModel.from_xml_path(str(path))
    return model, mujoco.MjData(model)


def _contiguous(ids: np.ndarray) -> slice | None:
    if np.all(np.diff(ids) == 1):
        return slice(int(ids[0]), int(ids[-1]) + 1)
    return None


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v)
    return v / n if n > 0 else np.array([1.0, 0.0, 0.0])
