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

import ctypes
import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from controller.cascade import RATE_TICK
from controller.state import ESTIMATE_LAYOUT, ESTIMATE_SIZE, Airframe, StateEstimate

MODELS_DIR = Path(__file__).resolve().parent.parent / "models"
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
            self._white = np.zeros(ESTIMATE_SIZE)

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
            self._rng.standard_normal(out=self._white)
            packed += self._white * self._sigma + self._bias
            if self.noise.attitude_sigma_rad > 0.0:
                q = self.estimate.quaternion_wxyz
                dq = np.empty(4)
                mujoco.mju_axisAngle2Quat(dq, _unit(self._rng.standard_normal(3)),
                                          abs(self._rng.normal(0.0, self.noise.attitude_sigma_rad)))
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

    def stepper(self, cascade, schedule: np.ndarray) -> "Stepper":
        """Physics steps under `cascade` on `self.data`, several per compiled call (see `Stepper`)."""
        return Stepper(self, cascade, schedule)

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


class Stepper:
    """Runs physics steps whose loop ticks need no Python (no reference sample, no
    detector, no callback) in one compiled call: per step `mj_step1`, the estimate
    as `Vehicle.read_estimate` makes it (noise drawn for the whole call beforehand,
    in the order the per-step reads draw it), `cascade.step(schedule[k])`, the motor
    write on rate ticks while armed, `mj_step2`. The same operations in the same
    order as stepping one at a time from Python, so the same results to the bit.
    MuJoCo and the cascade are reached by C address; an `mju_error` inside
    `mj_step` would abort the process instead of raising.
    """

    def __init__(self, vehicle: Vehicle, cascade, schedule: np.ndarray) -> None:
        model, data, noise = vehicle.model, vehicle.data, vehicle.noise
        self.vehicle = vehicle
        self.schedule = np.ascontiguousarray(schedule, dtype=np.int64)
        state, params, mixer, reference = cascade.kernel_addresses
        self._native = np.array([_MJ_STEP1, _MJ_STEP2, _MJU_MULQUAT, _MJU_AXISANGLE2QUAT, model._address,
                                 data._address, cascade.step_address, state, params, mixer,
                                 cascade.thrusts_n.shape[0], reference, vehicle.estimate.packed.ctypes.data,
                                 cascade.thrusts_n.ctypes.data, _CLOCK_GETTIME], dtype=np.int64)
        self._keep = (model, data, cascade)  # the addresses above stay valid while these live
        self._ctrl_index = np.ascontiguousarray(vehicle.actuator_ids, dtype=np.int64)
        self._ctrl_scale = np.ascontiguousarray(vehicle._ctrl_per_newton, dtype=np.float64)
        self._thrusts = cascade.thrusts_n
        # Seconds in physics (mj_step1 + mj_step2), estimate and control, accumulated
        # while `timed` (clock reads cost ~0.1 us a step, so benches only).
        self.timed = False
        self.phase_s = np.zeros(3)
        self._clock = np.zeros(2, dtype=np.int64)  # struct timespec
        if noise is None:
            self._white = np.zeros((len(self.schedule), 0))
            self._sigma = self._bias = np.zeros(ESTIMATE_SIZE)
            self._attitude_sigma = 0.0
        else:
            width = ESTIMATE_SIZE + (4 if noise.attitude_sigma_rad > 0.0 else 0)
            self._white = np.zeros((len(self.schedule), width))
            self._sigma, self._bias = vehicle._sigma, vehicle._bias
            self._attitude_sigma = noise.attitude_sigma_rad

    def run(self, n: int, k: int, armed: bool) -> None:
        """`n` steps from schedule index `k` (n <= len(schedule))."""
        v = self.vehicle
        white = self._white[:n]
        if white.shape[1]:
            v._rng.standard_normal(out=white)
        _run_steps(self._native, n, k, armed, self.schedule, v._sensordata, v._sensor_order, v.estimate.packed,
                   white, self._sigma, self._bias, self._attitude_sigma, v._ctrl, self._ctrl_index,
                   self._ctrl_scale, v._unit_gain, self._thrusts, self.timed, self.phase_s, self._clock)
        v.estimate.time_s = v.data.time


# Offsets into StateEstimate.packed, as literals: numba's cache keys on this file only.
_EST_QUATERNION = 6
if ESTIMATE_LAYOUT["quaternion_wxyz"][0] != _EST_QUATERNION or ESTIMATE_SIZE != 16:
    raise ImportError("sim.vehicle estimate offsets disagree with controller.state.ESTIMATE_LAYOUT")


def _c_address(name: str) -> int:
    return ctypes.cast(getattr(_LIBMUJOCO, name), ctypes.c_void_p).value


# The library the bindings already loaded (dlopen hands back the same one).
_LIBMUJOCO = ctypes.CDLL(str(Path(mujoco.__file__).parent / f"libmujoco.so.{mujoco.__version__}"))
_MJ_STEP1, _MJ_STEP2 = _c_address("mj_step1"), _c_address("mj_step2")
_MJU_MULQUAT, _MJU_AXISANGLE2QUAT = _c_address("mju_mulQuat"), _c_address("mju_axisAngle2Quat")
_CLOCK_GETTIME = ctypes.cast(ctypes.CDLL(None).clock_gettime, ctypes.c_void_p).value
_CLOCK_MONOTONIC = 1


@intrinsic
def _call_c(typingctx, address, args):
    """Call the C function at `address` (void return) with the tuple `args` (ints, floats)."""
    def codegen(context, builder, signature, llargs):
        values = [builder.extract_value(llargs[1], i) for i in range(len(signature.args[1]))]
        fnty = ir.FunctionType(ir.VoidType(), [value.type for value in values])
        builder.call(builder.inttoptr(llargs[0], fnty.as_pointer()), values)
        return context.get_dummy_value()
    return types.void(address, args), codegen


@intrinsic
def _fma(typingctx, a, b, c):
    def codegen(context, builder, signature, args):
        d = ir.DoubleType()
        return builder.call(builder.module.declare_intrinsic("llvm.fma", [d], ir.FunctionType(d, [d, d, d])), args)
    return types.float64(types.float64, types.float64, types.float64), codegen


@njit(cache=True)
def _norm(v):
    """`np.linalg.norm` of a short vector to the bit: its BLAS dot is a running fused multiply-add."""
    s = v[0] * v[0]
    for i in range(1, v.shape[0]):
        s = _fma(v[i], v[i], s)
    return math.sqrt(s)


@njit(cache=True)
def _now(clock_gettime, timespec):
    _call_c(clock_gettime, (_CLOCK_MONOTONIC, timespec.ctypes.data))
    return timespec[0] + 1e-9 * timespec[1]


@njit(cache=True)
def _run_steps(native, n, k, armed, schedule, sensordata, sensor_order, packed, white, sigma, bias,
               attitude_sigma, ctrl, ctrl_index, ctrl_scale, unit_gain, thrusts_n, timed, phase_s, timespec):
    step1, step2, mulquat, axisangle, model, data = native[0], native[1], native[2], native[3], native[4], native[5]
    control, state, params, mixer, n_rotors, reference, estimate, thrusts = (
        native[6], native[7], native[8], native[9], native[10], native[11], native[12], native[13])
    q = packed[_EST_QUATERNION:_EST_QUATERNION + 4]
    axis, dq, q_before = np.empty(3), np.empty(4), np.empty(4)
    clock = native[14]
    t0 = t1 = t2 = t3 = 0.0
    for i in range(n):
        ticks = schedule[k]
        if timed:
            t0 = _now(clock, timespec)
        _call_c(step1, (model, data))
        if timed:
            t1 = _now(clock, timespec)
        for j in range(packed.shape[0]):
            packed[j] = sensordata[sensor_order[j]]
        if white.shape[1]:
            w = white[i]
            for j in range(packed.shape[0]):
                packed[j] += w[j] * sigma[j] + bias[j]
            if attitude_sigma > 0.0:
                # after the estimate's own draws: the axis (3), then the angle (1)
                norm = _norm(w[16:19])
                if norm > 0.0:
                    for j in range(3):
                        axis[j] = w[16 + j] / norm
                else:
                    axis[0], axis[1], axis[2] = 1.0, 0.0, 0.0
                _call_c(axisangle, (dq.ctypes.data, axis.ctypes.data, abs(attitude_sigma * w[19])))
                q_before[:] = q
                _call_c(mulquat, (q.ctypes.data, q_before.ctypes.data, dq.ctypes.data))
                norm = _norm(q)
                for j in range(4):
                    q[j] /= norm
        if timed:
            t2 = _now(clock, timespec)
        if armed:
            _call_c(control, (state, params, mixer, n_rotors, ticks, estimate, reference, thrusts))
            if ticks & RATE_TICK:
                for r in range(thrusts_n.shape[0]):
                    ctrl[ctrl_index[r]] = thrusts_n[r] if unit_gain else thrusts_n[r] * ctrl_scale[r]
        if timed:
            t3 = _now(clock, timespec)
        _call_c(step2, (model, data))
        if timed:
            phase_s[0] += t1 - t0 + _now(clock, timespec) - t3
            phase_s[1] += t2 - t1
            phase_s[2] += t3 - t2
        k = k + 1 if k + 1 < schedule.shape[0] else 0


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
