"""The closed loop compiled: physics steps under the cascade until Python is needed.

`Loop.run` steps in one compiled call, per physics step: `mj_step1`, the
estimate (sensors, plus noise drawn from a `NormalPool`), when the outer
loops are due the reference sample (a `controller.trajectory.ReferenceTable`),
the cascade's loops (by C address), at velocity ticks the touchdown detector
and the landing spool-down, the motor write on rate ticks while armed, the
wind at velocity ticks, `mj_step2`. After each velocity tick it does what
the caller's per-tick work would do (a `TickWatch`: a mission's monitors,
structure clearance, odometry, telemetry rows and the snapshots of ticks
with a lidar scan due) and tests the stop condition (`Reached`,
`LANDED`). It returns (`RunCode`) at the end time, when the stop condition
holds, after a tick that needs Python (the watch says so, or a callback has
no watch), before a control step whose reference has no table, or when a
pool or the row buffer needs Python to top it up.

The operations are `Flight`'s, in its order, so stepping here or one step
at a time gives the same results to the bit. MuJoCo, the cascade, the
reference sampler and the detector are reached by C address (numba's cache
keys on this file only, so nothing from another file is inlined here); an
`mju_error` inside `mj_step` would abort the process instead of raising.
"""
from __future__ import annotations

import ctypes
import math
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path

import mujoco
import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from controller.cascade import POSITION_TICK, RATE_TICK, VELOCITY_TICK
from controller.native import call_void, fma
from controller.landing import DETECTOR_STAGE, DETECTOR_UPDATE_ADDRESS, LandingStage
from controller.state import ESTIMATE_LAYOUT, ESTIMATE_SIZE
from controller.trajectory import SAMPLE_TABLE_ADDRESS


class RunCode(IntEnum):
    END = 0           # the end time came
    DONE = 1          # the stop condition holds (after the tick's watch work)
    AFTER_TICK = 2    # a velocity tick ran; its per-tick work needs Python
    BEFORE_STEP = 3   # the next step samples a reference that has no table: Python samples it
    REFILL = 4        # a pool runs low or the row buffer is full: top up and run again
    HOOK = 5          # the watch's hook asks for Python after its tick (`TickHook.wants_python`); the tick is done


# `Loop.ints`
(L_K, L_ARMED, L_LANDING, L_HAS_TABLE, L_TABLE_KIND, L_WATCH, L_CALLBACK, L_NOISE_WIDTH, L_STOP_KIND,
 L_PRESAMPLED, L_MAX_STEPS, L_UNIT_GAIN, L_TIMED, L_WIND, L_N_SEGMENTS, L_N_FAULTS) = range(16)
# `Loop.floats`
(F_T_END, F_HOVER_N, F_THRUST_MAX_N, F_SPOOL_STEP, F_ATTITUDE_SIGMA, F_WIND_DECAY, F_WIND_KICK,
 F_WIND_FORCE_SCALE, F_STOP_TIME, F_STOP_TOL, F_STOP_SPEED, F_STOP_X, F_STOP_Y, F_STOP_Z, F_STOP_HAS_TARGET,
 F_WIND_MEAN_X, F_WIND_MEAN_Y, F_EST_TIME, F_STOP_TOUCHDOWN_TOL, F_STOP_FUNNEL_H) = range(20)
STOP_NONE, STOP_REACHED, STOP_LANDED, STOP_HOOK, STOP_LANDED_OR_OFF = 0, 1, 2, 3, 4
# Rows of the injected-fault table (`sim.faults.inject.physics_table`): (code, start_s, end_s, p0, p1, p2).
FAULT_MOTOR, FAULT_DRIFT, FAULT_GUST = 1.0, 2.0, 3.0

# `TickWatch.params`: NaN or inf switches a check off.
(W_TIME_LIMIT, W_HALF_X, W_HALF_Y, W_COS_TILT, W_NEXT_PYTHON_T, W_CRUISE_FROM_Z, W_AIRBORNE, W_SCAN_NEXT,
 W_SCAN_PERIOD, W_SCAN_END) = range(10)
WATCH_PARAMS = 10
# `TickWatch.odometry`
O_DISTANCE, O_AIRBORNE_S, O_LAST_X, O_LAST_Y, O_LAST_Z, O_LAST_T, O_MIN_COS_TILT = range(7)
ODOMETRY_SIZE = 7
# `TickWatch.rows` columns: the telemetry of one tick (docs/recording.md) and its dt.
ROW_FIELDS = (("time_s", 1), ("dt_s", 1), ("position_m", 3), ("velocity_mps", 3), ("attitude_quat", 4),
              ("body_rates_radps", 3), ("setpoint_position_m", 3), ("setpoint_velocity_mps", 3),
              ("setpoint_yaw_rad", 1), ("motor_thrust_n", 4), ("estimate_position_m", 3), ("wind_mps", 3),
              # what the mission's fault monitors read (sim/faults/detect.py): the estimate, never the truth
              ("estimate_velocity_mps", 3), ("estimate_quat", 4), ("specific_force_mps2", 3))
ROW_SIZE = sum(n for _, n in ROW_FIELDS)
# `TickWatch.snapshots` columns: what a lidar scan due at a tick reads of that tick (sim/mission/executive.py).
SNAPSHOT_FIELDS = (("time_s", 1), ("estimate_time_s", 1), ("estimate_position_m", 3), ("estimate_quat", 4),
                   ("estimate_velocity_mps", 3), ("estimate_body_rates_radps", 3), ("position_m", 3),
                   ("quat", 4), ("twist", 6))
SNAPSHOT_SIZE = sum(n for _, n in SNAPSHOT_FIELDS)


def field_columns(fields) -> dict[str, int | slice]:
    """Where each of `fields` ((name, width), ...) lies in a row: its column, or its slice of columns."""
    columns, at = {}, 0
    for name, width in fields:
        columns[name] = at if width == 1 else slice(at, at + width)
        at += width
    return columns


ROW_COLUMNS, SNAPSHOT_COLUMNS = field_columns(ROW_FIELDS), field_columns(SNAPSHOT_FIELDS)
# Slack on the watch's tilt test, so a tick it passes is one Python's exact test passes.
_COS_TILT_SLACK = 1e-9


class NormalPool:
    """Standard normal draws of `rng`, drawn ahead in blocks: the compiled loop and Python take
    them in turn from one buffer, so each gets the values it would have drawn itself."""

    def __init__(self, rng: np.random.Generator, size: int = 1 << 14) -> None:
        self.rng = rng
        self.buffer = np.empty(size)
        self.cursor = np.full(1, size, dtype=np.int64)

    def reserve(self, n: int) -> None:
        """At least `n` draws from the cursor on."""
        at = int(self.cursor[0])
        left = self.buffer.size - at
        if left >= n:
            return
        size = max(self.buffer.size, 2 * n)
        fresh = np.empty(size)
        fresh[:left] = self.buffer[at:]
        fresh[left:] = self.rng.standard_normal(size - left)
        self.buffer = fresh
        self.cursor[0] = 0

    def take(self, n: int) -> np.ndarray:
        self.reserve(n)
        at = int(self.cursor[0])
        self.cursor[0] = at + n
        return self.buffer[at:at + n]


@dataclass(frozen=True)
class Reached:
    """A stop condition the compiled loop tests itself: time at least `time_s`, and (when given)
    the estimate within `tolerance_m` of `position_m` and slower than `speed_mps`."""

    time_s: float = -math.inf
    position_m: tuple[float, float, float] | None = None
    tolerance_m: float = math.inf
    speed_mps: float = math.inf

    def __call__(self, flight) -> bool:
        est = flight.estimate
        return (flight.t >= self.time_s
                and (self.position_m is None
                     or _norm(est.position_m - np.asarray(self.position_m)) < self.tolerance_m)
                and (self.speed_mps == math.inf or _norm(est.velocity_mps) < self.speed_mps))


class _Landed:
    """Stop condition: the touchdown detector says LANDED."""

    def __call__(self, flight) -> bool:
        return flight.landed


LANDED = _Landed()


@dataclass(frozen=True)
class DescentFunnel:
    """How far horizontally (m) a descent may be from its touchdown point before any ground contact:
    `far_offset_m` from `height_m` above rest height (the body's height standing on the ground) upwards,
    narrowing linearly to `touchdown_offset_m` at rest height. High up a gust may carry the vehicle off
    and the descent still bring it back; near the ground only what will touch down within
    `touchdown_offset_m` is let through. `touchdown_offset_m = far_offset_m` is a cylinder."""

    far_offset_m: float
    touchdown_offset_m: float
    height_m: float = 1.0

    def __post_init__(self) -> None:
        if not (0.0 <= self.touchdown_offset_m <= self.far_offset_m < math.inf and 0.0 < self.height_m < math.inf):
            raise ValueError(f"descent funnel needs 0 <= touchdown_offset_m <= far_offset_m and height_m > 0, got {self}")

    @classmethod
    def cylinder(cls, offset_m: float) -> "DescentFunnel":
        return cls(offset_m, offset_m)

    def bound_m(self, height_above_rest_m: float) -> float:
        return _funnel_bound(self.far_offset_m, self.touchdown_offset_m, height_above_rest_m, self.height_m)


@dataclass(frozen=True)
class LandedOrOff:
    """A stop condition the compiled loop tests itself: the detector says LANDED, or, before any ground
    contact (stage FLYING), the estimate is further horizontally from `xy_m` than `funnel` allows at its
    height above `rest_z_m` (the body's height at rest on the ground there)."""

    xy_m: tuple[float, float]
    funnel: DescentFunnel
    rest_z_m: float

    def off(self, flight) -> bool:
        est = flight.estimate.position_m
        return (flight.landing_stage == 0 and math.hypot(est[0] - self.xy_m[0], est[1] - self.xy_m[1])
                > self.funnel.bound_m(est[2] - self.rest_z_m))

    def __call__(self, flight) -> bool:
        return flight.landed or self.off(flight)


class TickWatch:
    """What a caller does at every velocity tick, as data for the compiled loop.

    `params` (W_*) say which ticks need Python (the caller's `on_control` then
    runs for that tick instead); on the others the loop keeps `odometry`
    (O_*) and appends a row (ROW_FIELDS) to `rows`. While scans are due
    (every W_SCAN_PERIOD from W_SCAN_NEXT until W_SCAN_END, as
    sim/mission/executive.py's sweep fires them) the loop appends a snapshot
    (SNAPSHOT_FIELDS) of each tick that has one due, for Python to scan
    later from: the world the lidar sees does not move while the vehicle
    sweeps. `refresh()` is called before the loop runs and after every
    Python tick; after each run `flush(rows)` takes the rows and
    `scan(snapshots)` the snapshots written since, before any Python tick.
    """

    def __init__(self, capacity: int = 1024, ngeom: int = 0) -> None:
        self.params = np.full(WATCH_PARAMS, np.nan)
        self.params[W_SCAN_END] = -math.inf
        self.odometry = np.zeros(ODOMETRY_SIZE)
        self.rows = np.zeros((capacity, ROW_SIZE))
        self.n_rows = np.zeros(1, dtype=np.int64)
        self.snapshots = np.zeros((capacity // 4, SNAPSHOT_SIZE))
        self.n_snapshots = np.zeros(1, dtype=np.int64)
        # Per geom: GEOM_BODY (a vehicle geom that must touch nothing), GEOM_VEHICLE, GEOM_STRUCTURE.
        # A contact between a body geom and a non-vehicle geom, or a vehicle geom and a
        # structure, needs Python; so does any contact while `contacts` (the address of
        # mjData.contact, its stride and the geom pair's offset) is unknown (0).
        self.geom_flags = np.zeros(ngeom, dtype=np.uint8)
        self.contacts = np.zeros(3, dtype=np.int64)
        # The address and descriptor of a compiled clearance step run at every tick the
        # watch covers (`sim.mission.clearance.StructureClearance`), or zeros.
        self.clearance = np.zeros(2, dtype=np.int64)
        # A compiled per-tick step after the watch's own work (see `TickHook`), or none.
        self.hook: TickHook | None = None

    def learn_contacts(self, data: mujoco.MjData) -> None:
        """Where `data` keeps its contacts (call with data.ncon > 0): MuJoCo allocates them at the
        start of its arena, one place for the life of the MjData; checked again at every call."""
        dist, geom = np.asarray(data.contact.dist), np.asarray(data.contact.geom)
        self.contacts[:] = (dist.ctypes.data, geom.strides[0], geom.ctypes.data - dist.ctypes.data)

    def refresh(self) -> None:
        raise NotImplementedError

    def flush(self, rows: np.ndarray) -> None:
        raise NotImplementedError

    def scan(self, snapshots: np.ndarray) -> None:
        raise NotImplementedError

    def take_rows(self) -> None:
        """Hand over what the loop wrote: the rows, then the snapshots."""
        n = int(self.n_rows[0])
        if n:
            self.flush(self.rows[:n])
            self.n_rows[0] = 0
        n = int(self.n_snapshots[0])
        if n:
            self.scan(self.snapshots[:n])
            self.n_snapshots[0] = 0


GEOM_BODY, GEOM_VEHICLE, GEOM_STRUCTURE = 1, 2, 4


class TickHook:
    """A compiled step the loop runs at every velocity tick after the watch's work, and in Python
    `tick(t_s)` the same code: `address` of a cfunc void(descriptor address, t_s), its
    `descriptor` (int64 addresses and sizes of its state), `done` a float64 array whose first
    entry it sets non-zero to stop the run (a stop condition: pass the hook as `predicate`).
    `python_flag`, when given, a float64 array whose first entry it sets non-zero when it needs
    Python after its tick: the loop then returns (`RunCode.HOOK`, the tick's work and stop test
    done) and the caller runs `on_python(flight)`."""

    address: int
    descriptor: np.ndarray
    done: np.ndarray
    python_flag: np.ndarray | None = None

    @property
    def wants_python(self) -> bool:
        return self.python_flag is not None and bool(self.python_flag[0])

    def on_python(self, flight) -> None:
        raise NotImplementedError

    def tick(self, t_s: float) -> None:
        raise NotImplementedError

    def __call__(self, flight) -> bool:
        return bool(self.done[0])


class Loop:
    """The compiled loop of one `Flight` (see the module docstring)."""

    def __init__(self, flight) -> None:
        model, data, vehicle, cascade = flight.model, flight.data, flight.vehicle, flight.cascade
        self.schedule = np.ascontiguousarray(flight._schedule, dtype=np.int64)
        state, params, mixer, reference = cascade.kernel_addresses
        self._native = np.array([_MJ_STEP1, _MJ_STEP2, _MJU_MULQUAT, _MJU_AXISANGLE2QUAT, model._address,
                                 data._address, cascade.step_address, state, params, mixer,
                                 cascade.thrusts_n.shape[0], reference, vehicle.estimate.packed.ctypes.data,
                                 cascade.thrusts_n.ctypes.data, _CLOCK_GETTIME, _time_address(data),
                                 _ncon_address(data), SAMPLE_TABLE_ADDRESS, DETECTOR_UPDATE_ADDRESS,
                                 _MJ_OBJECT_VELOCITY, vehicle.body_id], dtype=np.int64)
        self._keep = (model, data, cascade)  # the addresses above stay valid while these live
        self.ints = np.zeros(16, dtype=np.int64)
        self.floats = np.zeros(20)
        self.ints[L_ARMED] = 1
        self.ints[L_UNIT_GAIN] = vehicle._unit_gain
        af = vehicle.airframe
        self.floats[F_HOVER_N] = af.hover_thrust_n
        self.floats[F_THRUST_MAX_N] = af.thrust_max_n
        self.floats[F_SPOOL_STEP] = af.hover_thrust_n / af.thrust_max_n * flight.control_period_s / flight.spool_down_s
        self._ctrl_index = np.ascontiguousarray(vehicle.actuator_ids, dtype=np.int64)
        self._ctrl_scale = np.ascontiguousarray(vehicle._ctrl_per_newton, dtype=np.float64)
        noise = vehicle.noise
        self.noise_pool = vehicle.noise_pool
        if noise is None:
            self._sigma = self._bias = np.zeros(0)
        else:
            self.ints[L_NOISE_WIDTH] = vehicle.noise_width
            self._sigma, self._bias = vehicle._sigma, vehicle._bias
            self.floats[F_ATTITUDE_SIGMA] = noise.attitude_sigma_rad
        wind = flight.wind
        if wind is None:
            self.wind_pool = NormalPool(np.random.default_rng(0), 0)
            self._gust, self._wind_velocity = np.zeros(2), np.zeros(3)
        else:
            c = wind.config
            self.ints[L_WIND] = 2 if wind.gusty else 1
            self.wind_pool = wind.pool
            self._gust, self._wind_velocity = wind.gust, wind.velocity_mps
            self.floats[F_WIND_DECAY], self.floats[F_WIND_KICK] = wind.decay, wind.kick
            self.floats[F_WIND_FORCE_SCALE] = wind.force_scale
            self.floats[F_WIND_MEAN_X], self.floats[F_WIND_MEAN_Y] = c.mean_mps
        self._xfrc = data.xfrc_applied[vehicle.body_id]
        self.set_faults(np.zeros((0, 6)))
        self._qpos, self._qvel = data.qpos, data.qvel
        self._sensordata, self._ctrl = vehicle._sensordata, vehicle._ctrl
        self._sensor_order = vehicle._sensor_order
        self._packed = vehicle.estimate.packed
        self._thrusts = cascade.thrusts_n
        self._cascade_state = cascade._state
        self._reference = cascade._reference
        self._detector = flight.detector
        self._vehicle_xpos = data.xpos[vehicle.body_id]
        self._vehicle_xquat = data.xquat[vehicle.body_id]
        self._qvel_adr = vehicle.qvel_adr
        self._no_watch = TickWatch(capacity=0)
        self._no_hook = np.zeros(4, dtype=np.int64)
        self._twist = np.zeros(6)
        self.set_table(None)
        # Seconds in physics (mj_step1 + mj_step2), estimate, control and the watch, accumulated
        # while `timed` (clock reads cost ~0.1 us each, so benches only).
        self.phase_s = np.zeros(4)
        self._clock = np.zeros(2, dtype=np.int64)  # struct timespec

    @property
    def timed(self) -> bool:
        return bool(self.ints[L_TIMED])

    @timed.setter
    def timed(self, on: bool) -> None:
        self.ints[L_TIMED] = on

    def set_table(self, table) -> None:
        """The reference the loop samples itself (`ReferenceTable`), or None: Python samples it."""
        if table is None:
            self.ints[L_HAS_TABLE] = 0
            table_arrays = (np.zeros(1), np.zeros(1), np.zeros((1, 4, 6)), np.zeros(10))
        else:
            self.ints[L_HAS_TABLE], self.ints[L_TABLE_KIND] = 1, table.kind
            table_arrays = (table.starts_s, table.durations_s, table.coeffs, table.params)
        self._table = tuple(np.ascontiguousarray(a, dtype=np.float64) for a in table_arrays)
        self.ints[L_N_SEGMENTS] = self._table[0].shape[0]

    def set_faults(self, table: np.ndarray) -> None:
        """The faults the loop injects (`sim.faults.inject.physics_table`); none: the loop never looks."""
        self._faults = np.ascontiguousarray(table, dtype=np.float64).reshape(-1, 6)
        self.ints[L_N_FAULTS] = self._faults.shape[0]

    def set_stop(self, predicate) -> None:
        f, i = self.floats, self.ints
        if isinstance(predicate, Reached):
            i[L_STOP_KIND] = STOP_REACHED
            f[F_STOP_TIME], f[F_STOP_TOL], f[F_STOP_SPEED] = predicate.time_s, predicate.tolerance_m, predicate.speed_mps
            f[F_STOP_HAS_TARGET] = predicate.position_m is not None
            if predicate.position_m is not None:
                f[F_STOP_X], f[F_STOP_Y], f[F_STOP_Z] = predicate.position_m
        elif predicate is LANDED:
            i[L_STOP_KIND] = STOP_LANDED
        elif isinstance(predicate, LandedOrOff):
            i[L_STOP_KIND] = STOP_LANDED_OR_OFF
            f[F_STOP_X], f[F_STOP_Y] = predicate.xy_m
            funnel = predicate.funnel
            f[F_STOP_TOL], f[F_STOP_TOUCHDOWN_TOL] = funnel.far_offset_m, funnel.touchdown_offset_m
            f[F_STOP_Z], f[F_STOP_FUNNEL_H] = predicate.rest_z_m, funnel.height_m
        elif isinstance(predicate, TickHook):
            i[L_STOP_KIND] = STOP_HOOK
        else:
            i[L_STOP_KIND] = STOP_NONE

    def run(self, t_end_s: float, watch: TickWatch | None, callback: bool, max_steps: int = -1,
            presampled: bool = False) -> RunCode:
        """Step until `t_end_s` or a return (see the module docstring); `callback`: a Python
        callback or stop condition runs at every velocity tick the watch does not cover."""
        i = self.ints
        i[L_WATCH] = watch is not None
        i[L_CALLBACK] = callback
        i[L_MAX_STEPS] = max_steps
        i[L_PRESAMPLED] = presampled
        self.floats[F_T_END] = t_end_s
        w = watch if watch is not None else self._no_watch
        hook = self._no_hook if w.hook is None else np.array(
            [w.hook.address, w.hook.descriptor.ctypes.data, w.hook.done.ctypes.data,
             0 if w.hook.python_flag is None else w.hook.python_flag.ctypes.data], dtype=np.int64)
        d = self._detector
        starts, durations, coeffs, params = self._table
        return RunCode(_run(
            self._native, i, self.floats, self.schedule, self._sensordata, self._sensor_order, self._packed,
            self.noise_pool.buffer, self.noise_pool.cursor, self._sigma, self._bias, self._ctrl,
            self._ctrl_index, self._ctrl_scale, self._thrusts, self._cascade_state, self._reference, starts,
            durations, coeffs, params, d.state, d.config_array, self.wind_pool.buffer, self.wind_pool.cursor,
            self._gust, self._wind_velocity, self._xfrc, self._qpos, self._qvel, self._qvel_adr, w.params,
            w.odometry, w.rows, w.n_rows, w.snapshots, w.n_snapshots, w.geom_flags, w.contacts, w.clearance, hook,
            self._vehicle_xpos, self._vehicle_xquat, self._twist, self.phase_s, self._clock, self._faults))


# --- addresses ---------------------------------------------------------------------
def mujoco_address(name: str) -> int:
    """The C address of MuJoCo's function `name`."""
    return ctypes.cast(getattr(_LIBMUJOCO, name), ctypes.c_void_p).value


def _time_address(data: mujoco.MjData) -> int:
    """Address of `mjData.time`: the field before `energy` (mjdata.h), checked against the bindings."""
    address = data.energy.ctypes.data - 8
    if ctypes.c_double.from_address(address).value != data.time:
        raise RuntimeError("mjData layout: time is not where sim/physics/stepping.py expects it (a MuJoCo upgrade?)")
    return address


def _ncon_address(data: mujoco.MjData) -> int:
    """Address of `mjData.ncon`: the field after `timer[mjNTIMER]` (mjdata.h), checked against the bindings."""
    timer = np.asarray(data.timer.duration)
    address = timer.ctypes.data + timer.strides[0] * int(mujoco.mjtTimer.mjNTIMER)
    if ctypes.c_int.from_address(address).value != data.ncon:
        raise RuntimeError("mjData layout: ncon is not where sim/physics/stepping.py expects it (a MuJoCo upgrade?)")
    return address


# The library the bindings already loaded (dlopen hands back the same one).
_LIBMUJOCO = ctypes.CDLL(str(Path(mujoco.__file__).parent / f"libmujoco.so.{mujoco.__version__}"))
# MuJoCo times each stage of `mj_step` through `mjcb_time`, which the bindings point at a clock: some thirty
# clock reads a step, 8 % of a flight's step here. The timers feed nothing simulated and nothing reads them
# (`_ncon_address` needs only their layout), so a process that flies leaves the callback unset (the same
# states to the bit; set it again to profile MuJoCo's stages).
ctypes.c_void_p.in_dll(_LIBMUJOCO, "mjcb_time").value = None
_MJ_STEP1, _MJ_STEP2 = mujoco_address("mj_step1"), mujoco_address("mj_step2")
_MJU_MULQUAT, _MJU_AXISANGLE2QUAT = mujoco_address("mju_mulQuat"), mujoco_address("mju_axisAngle2Quat")
_MJ_OBJECT_VELOCITY = mujoco_address("mj_objectVelocity")
_CLOCK_GETTIME = ctypes.cast(ctypes.CDLL(None).clock_gettime, ctypes.c_void_p).value
_CLOCK_MONOTONIC = 1
# Offsets into StateEstimate.packed and the detector's stages and stage slot, as literals
# (numba's cache keys on this file only), checked here against where they are defined.
_EST_RATE, _EST_FORCE, _EST_QUATERNION, _EST_POSITION, _EST_VELOCITY, _ESTIMATE_SIZE = 0, 3, 6, 10, 13, 16
_GROUND_CONTACT, _LANDED, _DETECTOR_STAGE = 1, 3, 0
_DEFINED = (ESTIMATE_LAYOUT["body_rate_radps"][0], ESTIMATE_LAYOUT["specific_force_mps2"][0],
            ESTIMATE_LAYOUT["quaternion_wxyz"][0],
            ESTIMATE_LAYOUT["position_m"][0], ESTIMATE_LAYOUT["velocity_mps"][0], ESTIMATE_SIZE,
            LandingStage.GROUND_CONTACT, LandingStage.LANDED, DETECTOR_STAGE)
if _DEFINED != (_EST_RATE, _EST_FORCE, _EST_QUATERNION, _EST_POSITION, _EST_VELOCITY, _ESTIMATE_SIZE, _GROUND_CONTACT, _LANDED,
                _DETECTOR_STAGE):
    raise ImportError("sim.physics.stepping's literals disagree with controller.state / controller.landing")


# --- compiled helpers --------------------------------------------------------------
@intrinsic
def _load(typingctx, address, kind):
    """The float64 (kind 0.0) or int32 (kind 0) at `address`."""
    is_float = isinstance(kind, types.Float)
    result = types.float64 if is_float else types.int64

    def codegen(context, builder, signature, args):
        ty = ir.DoubleType() if is_float else ir.IntType(32)
        value = builder.load(builder.inttoptr(args[0], ty.as_pointer()))
        return value if is_float else builder.sext(value, ir.IntType(64))
    return result(address, kind), codegen


@njit(cache=True)
def _norm(v):
    """`np.linalg.norm` of a short vector to the bit: its BLAS dot is a running fused multiply-add."""
    s = v[0] * v[0]
    for i in range(1, v.shape[0]):
        s = fma(v[i], v[i], s)
    return math.sqrt(s)


@njit(cache=True)
def _funnel_bound(far_m, touchdown_m, height_m, funnel_height_m):
    """`LandedOrOff`'s horizontal bound `height_m` above rest height."""
    if touchdown_m == far_m:
        return far_m
    return touchdown_m + (far_m - touchdown_m) * min(1.0, max(0.0, height_m) / funnel_height_m)


@njit(cache=True)
def _norm3(x, y, z):
    return math.sqrt(fma(z, z, fma(y, y, x * x)))


@njit(cache=True)
def _now(clock_gettime, timespec):
    call_void(clock_gettime, (_CLOCK_MONOTONIC, timespec.ctypes.data))
    return timespec[0] + 1e-9 * timespec[1]


@njit(cache=True)
def _write_ctrl(ctrl, ctrl_index, ctrl_scale, unit_gain, thrusts_n):
    for r in range(thrusts_n.shape[0]):
        ctrl[ctrl_index[r]] = thrusts_n[r] if unit_gain else thrusts_n[r] * ctrl_scale[r]


@njit(cache=True)
def _drift_estimate(faults, t, packed):
    """Each active drift: the position estimate's error grown at its rate since its start."""
    for f in range(faults.shape[0]):
        if faults[f, 0] == FAULT_DRIFT and faults[f, 1] <= t < faults[f, 2]:
            for j in range(3):
                packed[_EST_POSITION + j] += faults[f, 3 + j] * (t - faults[f, 1])


@njit(cache=True)
def _degrade_motors(faults, t, ctrl, ctrl_index):
    """Each active degraded rotor gives its efficiency of the command the mixer wrote."""
    for f in range(faults.shape[0]):
        if faults[f, 0] == FAULT_MOTOR and faults[f, 1] <= t < faults[f, 2]:
            ctrl[ctrl_index[int(faults[f, 3])]] *= faults[f, 4]


@njit(cache=True)
def _add_gusts(faults, t, wind_velocity):
    for f in range(faults.shape[0]):
        if faults[f, 0] == FAULT_GUST and faults[f, 1] <= t < faults[f, 2]:
            wind_velocity[0] += faults[f, 3]
            wind_velocity[1] += faults[f, 4]


@njit(cache=True)
def _contact_needs_python(ncon, geom_flags, contacts):
    if contacts[0] == 0:
        return True
    base, stride, offset = contacts[0], contacts[1], contacts[2]
    for c in range(ncon):
        g1 = _load(base + c * stride + offset, 0)
        g2 = _load(base + c * stride + offset + 4, 0)
        f1, f2 = geom_flags[g1], geom_flags[g2]
        if ((f1 & GEOM_BODY and not f2 & GEOM_VEHICLE) or (f2 & GEOM_BODY and not f1 & GEOM_VEHICLE)
                or (f1 & GEOM_VEHICLE and f2 & GEOM_STRUCTURE) or (f2 & GEOM_VEHICLE and f1 & GEOM_STRUCTURE)):
            return True
    return False


@njit(cache=True)
def _needs_python(t, w, qpos, qvel, xpos, cos_tilt, packed, ncon, n_rows, capacity, scan_due, snapshots_full,
                  geom_flags, contacts):
    """Whether the caller's Python must do this tick (W_* of `TickWatch.params`)."""
    if t > w[W_TIME_LIMIT] or t >= w[W_NEXT_PYTHON_T] or n_rows >= capacity or (scan_due and snapshots_full):
        return True
    if ncon > 0 and _contact_needs_python(ncon, geom_flags, contacts):
        return True
    if cos_tilt < w[W_COS_TILT] + _COS_TILT_SLACK:
        return True
    if not (abs(xpos[0]) <= w[W_HALF_X] and abs(xpos[1]) <= w[W_HALF_Y]):
        return True
    if packed[_EST_POSITION + 2] >= w[W_CRUISE_FROM_Z]:
        return True
    for j in range(qpos.shape[0]):
        if not math.isfinite(qpos[j]):
            return True
    for j in range(qvel.shape[0]):
        if not math.isfinite(qvel[j]):
            return True
    return False


@njit(cache=True)
def _run(native, ints, floats, schedule, sensordata, sensor_order, packed, noise, noise_at, sigma, bias, ctrl,
         ctrl_index, ctrl_scale, thrusts_n, cascade_state, reference, starts, durations, coeffs, table_params,
         detector_state, detector_config, wind_noise, wind_at, gust, wind_velocity, xfrc, qpos, qvel, qvel_adr,
         watch, odometry, rows, n_rows, snapshots, n_snapshots, geom_flags, contacts, clearance, hook, xpos, xquat,
         twist, phase_s, timespec, faults):
    step1, step2, mulquat, axisangle, model, data = native[0], native[1], native[2], native[3], native[4], native[5]
    control, state, params, mixer, n_rotors, reference_adr, estimate, thrusts = (
        native[6], native[7], native[8], native[9], native[10], native[11], native[12], native[13])
    clock, time_adr, ncon_adr, sample_table, detector_update = native[14], native[15], native[16], native[17], native[18]
    object_velocity, body_id = native[19], native[20]
    k, armed, landing = ints[L_K], ints[L_ARMED] != 0, ints[L_LANDING] != 0
    has_table, table_kind, n_segments = ints[L_HAS_TABLE] != 0, ints[L_TABLE_KIND], ints[L_N_SEGMENTS]
    watch_on, callback, width = ints[L_WATCH] != 0, ints[L_CALLBACK] != 0, ints[L_NOISE_WIDTH]
    stop_kind, presampled, max_steps = ints[L_STOP_KIND], ints[L_PRESAMPLED] != 0, ints[L_MAX_STEPS]
    unit_gain, timed, wind_on, gusty = ints[L_UNIT_GAIN] != 0, ints[L_TIMED] != 0, ints[L_WIND] != 0, ints[L_WIND] == 2
    t_end, attitude_sigma = floats[F_T_END], floats[F_ATTITUDE_SIGMA]
    faulty = ints[L_N_FAULTS] > 0
    s = cascade_state[0]
    q = packed[_EST_QUATERNION:_EST_QUATERNION + 4]
    axis, dq, q_before = np.empty(3), np.empty(4), np.empty(4)
    period = schedule.shape[0]
    t0 = t1 = t2 = t3 = 0.0
    code = 0
    steps = 0
    while True:
        t = _load(time_adr, 0.0)
        if not t < t_end:
            code = 0
            break
        if steps == max_steps:
            code = 4
            break
        ticks = schedule[k]
        velocity_tick = (ticks & VELOCITY_TICK) != 0
        sample = armed and (ticks & (POSITION_TICK | VELOCITY_TICK)) != 0 and not (presampled and steps == 0)
        if sample and not has_table:
            code = 3
            break
        if noise_at[0] + width > noise.shape[0] or (velocity_tick and gusty and wind_at[0] + 2 > wind_noise.shape[0]):
            code = 4
            break
        if timed:
            t0 = _now(clock, timespec)
        call_void(step1, (model, data))
        if timed:
            t1 = _now(clock, timespec)
        for j in range(packed.shape[0]):
            packed[j] = sensordata[sensor_order[j]]
        floats[F_EST_TIME] = t
        if width:
            w = noise[noise_at[0]:noise_at[0] + width]
            noise_at[0] += width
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
                call_void(axisangle, (dq.ctypes.data, axis.ctypes.data, abs(attitude_sigma * w[19])))
                q_before[:] = q
                call_void(mulquat, (q.ctypes.data, q_before.ctypes.data, dq.ctypes.data))
                norm = _norm(q)
                for j in range(4):
                    q[j] /= norm
        if faulty:
            _drift_estimate(faults, t, packed)
        if timed:
            t2 = _now(clock, timespec)
        if armed:
            if sample:
                call_void(sample_table, (table_kind, n_segments, starts.ctypes.data, durations.ctypes.data,
                                       coeffs.ctypes.data, table_params.ctypes.data, t, reference_adr))
            call_void(control, (state, params, mixer, n_rotors, ticks, estimate, reference_adr, thrusts))
            if velocity_tick:
                # the touchdown detector runs at every velocity tick; only a landing acts on it
                call_void(detector_update, (detector_state.ctypes.data, detector_config.ctypes.data, t,
                                          s.collective_thrust_n / floats[F_HOVER_N],
                                          packed[_EST_VELOCITY], packed[_EST_VELOCITY + 1],
                                          packed[_EST_VELOCITY + 2], s.velocity_setpoint_mps[2],
                                          packed[_EST_RATE], packed[_EST_RATE + 1], packed[_EST_RATE + 2]))
                if landing:
                    stage = detector_state[_DETECTOR_STAGE]
                    s.ground_contact = stage >= _GROUND_CONTACT
                    if stage == _LANDED:
                        armed = False
                        thrusts_n[:] = 0.0
                        _write_ctrl(ctrl, ctrl_index, ctrl_scale, unit_gain, thrusts_n)
                        s.thrust_ceiling_fraction = 1.0
                        s.ground_contact = False
                    elif stage >= _GROUND_CONTACT:
                        # spool the collective down from hover to zero over the spool-down time
                        current = min(s.thrust_ceiling_fraction, s.collective_thrust_n / floats[F_THRUST_MAX_N])
                        s.thrust_ceiling_fraction = max(current - floats[F_SPOOL_STEP], 0.0)
                    else:
                        s.thrust_ceiling_fraction = 1.0
            if ticks & RATE_TICK and armed:
                _write_ctrl(ctrl, ctrl_index, ctrl_scale, unit_gain, thrusts_n)
                if faulty:
                    _degrade_motors(faults, t, ctrl, ctrl_index)
        if velocity_tick and wind_on:
            if gusty:
                decay, kick = floats[F_WIND_DECAY], floats[F_WIND_KICK]
                z0, z1 = wind_noise[wind_at[0]], wind_noise[wind_at[0] + 1]
                wind_at[0] += 2
                gust[0] = decay * gust[0] + kick * z0
                gust[1] = decay * gust[1] + kick * z1
            wind_velocity[0] = floats[F_WIND_MEAN_X] + gust[0]
            wind_velocity[1] = floats[F_WIND_MEAN_Y] + gust[1]
            if faulty:
                _add_gusts(faults, t, wind_velocity)
            rx = wind_velocity[0] - qvel[qvel_adr]
            ry = wind_velocity[1] - qvel[qvel_adr + 1]
            rz = wind_velocity[2] - qvel[qvel_adr + 2]
            scale = floats[F_WIND_FORCE_SCALE] * _norm3(rx, ry, rz)
            xfrc[0], xfrc[1], xfrc[2] = scale * rx, scale * ry, scale * rz
        if timed:
            t3 = _now(clock, timespec)
        call_void(step2, (model, data))
        if timed:
            t4 = _now(clock, timespec)
            phase_s[0] += t1 - t0 + t4 - t3
            phase_s[1] += t2 - t1
            phase_s[2] += t3 - t2
        k = k + 1 if k + 1 < period else 0
        steps += 1
        if not velocity_tick:
            continue
        # The tick is done: what the caller's on_control, then its stop condition, would do.
        t = _load(time_adr, 0.0)
        if callback:
            code = 2
            break
        if watch_on:
            if timed:
                t0 = _now(clock, timespec)
            cos_tilt = 1.0 - 2.0 * (xquat[1] * xquat[1] + xquat[2] * xquat[2])
            scan_next, scan_period = watch[W_SCAN_NEXT], watch[W_SCAN_PERIOD]
            scan_due = scan_next + scan_period <= t and scan_next < watch[W_SCAN_END]
            if _needs_python(t, watch, qpos, qvel, xpos, cos_tilt, packed, _load(ncon_adr, 0), n_rows[0],
                             rows.shape[0], scan_due, n_snapshots[0] >= snapshots.shape[0], geom_flags, contacts):
                code = 2
                break
            if scan_due:
                call_void(object_velocity, (model, data, np.int32(1), np.int32(body_id), twist.ctypes.data,
                                            np.int32(0)))  # mjOBJ_BODY, world frame
                snap = snapshots[n_snapshots[0]]
                n_snapshots[0] += 1
                snap[0], snap[1] = t, floats[F_EST_TIME]
                snap[2:5] = packed[_EST_POSITION:_EST_POSITION + 3]
                snap[5:9] = packed[_EST_QUATERNION:_EST_QUATERNION + 4]
                snap[9:12] = packed[_EST_VELOCITY:_EST_VELOCITY + 3]
                snap[12:15] = packed[_EST_RATE:_EST_RATE + 3]
                snap[15:18] = xpos
                snap[18:22] = xquat
                snap[22:28] = twist
                # the scans this tick fires, as the sweep counts them
                while scan_next + scan_period <= t and scan_next < watch[W_SCAN_END]:
                    scan_next += scan_period
                watch[W_SCAN_NEXT] = scan_next
            if clearance[0] != 0:
                call_void(clearance[0], (clearance[1],))
            dt = t - odometry[O_LAST_T]
            if watch[W_AIRBORNE] != 0.0:
                odometry[O_DISTANCE] += _norm3(xpos[0] - odometry[O_LAST_X], xpos[1] - odometry[O_LAST_Y],
                                               xpos[2] - odometry[O_LAST_Z])
                odometry[O_AIRBORNE_S] += dt
            odometry[O_LAST_X], odometry[O_LAST_Y], odometry[O_LAST_Z] = xpos[0], xpos[1], xpos[2]
            odometry[O_LAST_T] = t
            odometry[O_MIN_COS_TILT] = min(odometry[O_MIN_COS_TILT], cos_tilt)
            row = rows[n_rows[0]]
            n_rows[0] += 1
            row[0], row[1] = t, dt
            row[2:5] = xpos
            row[5:8] = qvel[qvel_adr:qvel_adr + 3]
            row[8:12] = xquat
            row[12:15] = qvel[qvel_adr + 3:qvel_adr + 6]
            row[15:18] = reference[0:3]
            row[18:21] = reference[3:6]
            row[21] = reference[9]
            row[22:26] = thrusts_n
            row[26:29] = packed[_EST_POSITION:_EST_POSITION + 3]
            row[29:32] = wind_velocity
            row[32:35] = packed[_EST_VELOCITY:_EST_VELOCITY + 3]
            row[35:39] = packed[_EST_QUATERNION:_EST_QUATERNION + 4]
            row[39:42] = packed[_EST_FORCE:_EST_FORCE + 3]
            if hook[0] != 0:
                call_void(hook[0], (hook[1], t))
            if timed:
                phase_s[3] += _now(clock, timespec) - t0
        if stop_kind == STOP_REACHED:
            if (t >= floats[F_STOP_TIME]
                    and (floats[F_STOP_HAS_TARGET] == 0.0
                         or _norm3(packed[_EST_POSITION] - floats[F_STOP_X], packed[_EST_POSITION + 1] - floats[F_STOP_Y],
                                   packed[_EST_POSITION + 2] - floats[F_STOP_Z]) < floats[F_STOP_TOL])
                    and (floats[F_STOP_SPEED] == math.inf
                         or _norm3(packed[_EST_VELOCITY], packed[_EST_VELOCITY + 1], packed[_EST_VELOCITY + 2])
                         < floats[F_STOP_SPEED])):
                code = 1
                break
        elif stop_kind == STOP_LANDED:
            if detector_state[_DETECTOR_STAGE] == _LANDED:
                code = 1
                break
        elif stop_kind == STOP_HOOK:
            if _load(hook[2], 0.0) != 0.0:
                code = 1
                break
        elif stop_kind == STOP_LANDED_OR_OFF:
            stage = detector_state[_DETECTOR_STAGE]
            if stage == _LANDED or (stage == 0 and math.hypot(packed[_EST_POSITION] - floats[F_STOP_X],
                                                              packed[_EST_POSITION + 1] - floats[F_STOP_Y])
                                    > _funnel_bound(floats[F_STOP_TOL], floats[F_STOP_TOUCHDOWN_TOL],
                                                    packed[_EST_POSITION + 2] - floats[F_STOP_Z],
                                                    floats[F_STOP_FUNNEL_H])):
                code = 1
                break
        if watch_on and hook[3] != 0 and _load(hook[3], 0.0) != 0.0:
            code = 5
            break
    ints[L_K], ints[L_ARMED] = k, armed
    return code
