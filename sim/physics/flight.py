"""The closed loop: MuJoCo physics stepped under the multi-rate cascade.

One `step_physics()` is `mj_step1` (kinematics and sensors of the current
state), the sensor read, whichever controller loops are due at this step,
the motor write and `mj_step2`. So the controller sees the state of the step
it acts on, as a flight controller sampling its IMU at the start of a cycle.

Mission-facing API (see docs/controller.md):
  flight.t, flight.set_reference(ref), flight.step_physics(),
  flight.run_until(predicate, max_time_s, on_control=None) -> bool,
  flight.fly_to(...), flight.hover(...), flight.land(...) -> bool,
  flight.descend(..., funnel=...) -> LandResult (land with a guard against drifting off the point),
  and for the recorder: flight.estimate, flight.setpoint,
  flight.motor_thrusts_n, flight.landing_stage (detector stage, always
  running), flight.final_descent, flight.landed, flight.landed_time_s,
  flight.armed, flight.wind_mps.
`on_control(flight)` and `predicate(flight)` are called at every
velocity-loop tick (100 Hz with the default gains), unless they come in a
form the compiled loop (`sim/physics/stepping.py`) runs itself: an `on_control`
with a `watch` is called only for the ticks its watch hands to Python, and
`Reached`, `LANDED` and a `TickHook` are tested inside the loop.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from typing import Callable

import mujoco
import numpy as np

from controller.cascade import ATTITUDE_TICK, POSITION_TICK, RATE_TICK, VELOCITY_TICK, Cascade
from controller.gains import Gains, load_gains
from controller.landing import Descent, DescentProfile, DetectorConfig, LandingStage, TouchdownDetector
from controller.state import Setpoint, StateEstimate
from controller.trajectory import Hold, Limits, MinJerkPath, unwrap_yaw
from sim.physics.stepping import (F_EST_TIME, FAULT_GUST, DescentFunnel, L_ARMED, L_HAS_TABLE, L_K, L_LANDING, LANDED, LandedOrOff, Loop, NormalPool,
                                  Reached, RunCode, TickHook, TickWatch)
from sim.physics.vehicle import SensorNoise, Vehicle, VehicleError

AIR_DENSITY_KGPM3 = 1.225
# `fly_to` has arrived when also this slow: the next manoeuvre starts from near rest.
ARRIVED_SPEED_MPS = 0.5
# `land` flies over the touchdown point first when further than this from it.
LAND_OFFSET_MAX_M = 0.3
# A new path starts at the current setpoint when the vehicle is within this of it
# (no setpoint jump), else at the estimate.
PATH_START_TOLERANCE_M = 0.5
# Slack beyond the descent profile's expected contact time before `land` gives up.
LAND_TIMEOUT_MARGIN_S = 10.0
# Physics steps of noise drawn ahead per call into the compiled loop.
RESERVE_STEPS = 1000

Callback = Callable[["Flight"], object]


class LandResult(IntEnum):
    LANDED = 0
    TIMEOUT = 1     # no touchdown within the time allowed
    OFF_POINT = 2   # `descend(funnel=...)`: left the descent funnel before touching down


@dataclass(frozen=True)
class WindConfig:
    """Mean wind plus Ornstein-Uhlenbeck gusts (per horizontal axis), as drag on the airframe.

    Force = 1/2 rho CdA |v_rel| v_rel with v_rel = wind - vehicle velocity.
    CdA 0.05 m^2: a 0.3 m x 0.15 m frontal area of frame, battery and lidar at Cd ~ 1.1.
    """

    mean_mps: tuple[float, float] = (0.0, 0.0)
    gust_mps: float = 0.0
    gust_time_constant_s: float = 2.0
    drag_area_m2: float = 0.05
    seed: int = 0

    def __post_init__(self) -> None:
        values = [*self.mean_mps, self.gust_mps, self.gust_time_constant_s, self.drag_area_m2]
        if len(self.mean_mps) != 2 or not all(math.isfinite(v) for v in values):
            raise VehicleError(f"wind mean_mps must be two finite numbers, got {self.mean_mps}")
        if self.gust_mps < 0 or self.gust_time_constant_s <= 0 or self.drag_area_m2 < 0:
            raise VehicleError("wind gust_mps and drag_area_m2 must be >= 0, gust_time_constant_s > 0")


# The gust counted on top of the mean wind when checking the vehicle's authority: each axis's
# Ornstein-Uhlenbeck gust has standard deviation gust_mps, so 2 sigma along the mean wind is
# exceeded about 2 % of the time (a few times in a mission of minutes, at 2 s gust time constant).
AUTHORITY_GUST_SIGMAS = 2.0
# Within the limits, but near them when holding position takes more than this share of the
# horizontal force the limits allow: too little is left for braking, gust rejection and routes.
AUTHORITY_WARN_FRACTION = 0.7


@dataclass(frozen=True)
class WindAuthority:
    """What holding position (and flying upwind at `cruise_speed_mps`) in a wind takes, against what the
    vehicle has: its drag model (`WindConfig`: 1/2 rho CdA |v| v), weight, the cascade's tilt limit and
    collective thrust limit (vertical priority: the horizontal gets what these leave at hover thrust)."""

    mean_mps: float            # |mean wind|
    design_airspeed_mps: float  # |mean| + AUTHORITY_GUST_SIGMAS x gust_mps
    drag_n: float              # drag at the design airspeed, vehicle at rest
    weight_n: float
    hold_tilt_deg: float       # tilt of the thrust vector that balances drag and weight
    hold_thrust_n: float       # collective thrust it takes
    tilt_max_deg: float        # controller.velocity.tilt_max_deg
    thrust_max_n: float        # rotors' total x controller.velocity.thrust_max_fraction
    horizontal_max_n: float    # most horizontal force at hover thrust: min(W tan(tilt max), sqrt(T^2 - W^2))
    thrust_tilt_max_deg: float  # the tilt the thrust limit alone allows: acos(W / T)
    max_airspeed_mps: float    # the airspeed whose drag is horizontal_max_n
    cruise_airspeed_mps: float  # design airspeed + cruise speed (flying straight upwind)
    cruise_drag_n: float

    @property
    def within(self) -> bool:
        return self.drag_n <= self.horizontal_max_n

    @property
    def used_fraction(self) -> float:
        """Share of the horizontal force the limits allow that holding position takes."""
        return self.drag_n / self.horizontal_max_n if self.horizontal_max_n > 0 else math.inf

    @property
    def near_limit(self) -> bool:
        return self.used_fraction > AUTHORITY_WARN_FRACTION

    @property
    def cruise_within(self) -> bool:
        return self.cruise_drag_n <= self.horizontal_max_n


def wind_authority(airframe, tilt_max_deg: float, thrust_max_fraction: float, wind: WindConfig,
                   cruise_speed_mps: float = 0.0) -> WindAuthority:
    """The wind check's numbers for `airframe` (a `controller.state.Airframe`) under the cascade's limits."""
    scale = 0.5 * AIR_DENSITY_KGPM3 * wind.drag_area_m2
    mean = math.hypot(*wind.mean_mps)
    design = mean + AUTHORITY_GUST_SIGMAS * wind.gust_mps
    drag = scale * design * design
    weight = airframe.mass_kg * airframe.gravity_mps2
    thrust_max = airframe.thrust_max_n * thrust_max_fraction
    thrust_room = math.sqrt(max(thrust_max * thrust_max - weight * weight, 0.0))
    horizontal_max = min(weight * math.tan(math.radians(tilt_max_deg)), thrust_room)
    cruise = design + cruise_speed_mps
    return WindAuthority(
        mean_mps=mean, design_airspeed_mps=design, drag_n=drag, weight_n=weight,
        hold_tilt_deg=math.degrees(math.atan2(drag, weight)), hold_thrust_n=math.hypot(drag, weight),
        tilt_max_deg=tilt_max_deg, thrust_max_n=thrust_max, horizontal_max_n=horizontal_max,
        thrust_tilt_max_deg=math.degrees(math.acos(min(weight / thrust_max, 1.0))),
        max_airspeed_mps=math.sqrt(horizontal_max / scale) if scale > 0 else math.inf,
        cruise_airspeed_mps=cruise, cruise_drag_n=scale * cruise * cruise)


class Wind:
    def __init__(self, config: WindConfig, dt_s: float) -> None:
        """Gusts updated every `dt_s` (the velocity-loop period)."""
        self.config = config
        rng = np.random.default_rng(config.seed)
        self.gust = rng.normal(0.0, config.gust_mps, 2) if config.gust_mps > 0 else np.zeros(2)
        self.velocity_mps = np.array([*config.mean_mps, 0.0])
        self.pool = NormalPool(rng)
        # The update's constants, computed once as the per-tick formulas would compute them.
        self.decay = math.exp(-dt_s / config.gust_time_constant_s)
        self.kick = config.gust_mps * math.sqrt(1 - self.decay * self.decay)
        self.force_scale = 0.5 * AIR_DENSITY_KGPM3 * config.drag_area_m2
        self.gusty = config.gust_mps > 0.0


class Flight:
    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, vehicle: Vehicle, cascade: Cascade, *,
                 wind: WindConfig | None = None, detector: DetectorConfig = DetectorConfig(),
                 descent: DescentProfile = DescentProfile(), spool_down_s: float = 0.3,
                 faults: np.ndarray | None = None) -> None:
        """`faults`: the rows of `sim.faults.inject.physics_table` the loop injects (None: a healthy vehicle)."""
        if abs(cascade.physics_dt_s - model.opt.timestep) > 1e-12:
            raise VehicleError(f"cascade built for dt {cascade.physics_dt_s} s, model timestep is {model.opt.timestep} s")
        self.model, self.data, self.vehicle, self.cascade = model, data, vehicle, cascade
        div = cascade.divisors
        self._control_period_s = div.velocity * model.opt.timestep
        faults = np.zeros((0, 6)) if faults is None else np.asarray(faults, float)
        # A gust burst blows through the wind model's drag, so a still-air run with one gets the model too.
        bursts = bool((faults[:, 0] == FAULT_GUST).any())
        if bursts and wind is None:
            wind = WindConfig()
        self.wind = (Wind(wind, self._control_period_s)
                     if wind is not None and (wind.gust_mps > 0 or any(wind.mean_mps) or bursts) else None)
        self.detector = TouchdownDetector(detector)
        self.descent_profile = descent
        self.spool_down_s = spool_down_s
        # Which loops tick at each physics step, over one period of all loops.
        period = math.lcm(div.position, div.velocity, div.attitude, div.rate)
        self._schedule = [(k % div.position == 0) * POSITION_TICK | (k % div.velocity == 0) * VELOCITY_TICK
                          | (k % div.attitude == 0) * ATTITUDE_TICK | (k % div.rate == 0) * RATE_TICK
                          for k in range(period)]
        self._loop = Loop(self)
        self._loop.set_faults(faults)
        # False: every tick's per-tick work in Python even when it comes with a `TickWatch`
        # (the reference the compiled ticks are checked against).
        self.compiled_ticks = True
        mujoco.mj_forward(model, data)  # sensors of the current state (no state change)
        self.estimate: StateEstimate = vehicle.read_estimate(data)
        self.set_reference(Hold(self.estimate.position_m.copy(), self.estimate.yaw_rad))
        cascade.set_setpoint(self.reference.sample(data.time))
        cascade.reset(self.estimate)

    @classmethod
    def build(cls, model: mujoco.MjModel, data: mujoco.MjData, *, gains: Gains | None = None,
              noise: SensorNoise | None = None, wind: WindConfig | None = None, seed: int = 0, **kwargs) -> "Flight":
        """Vehicle + cascade + flight for a model containing the quadrotor."""
        vehicle = Vehicle(model, data, noise=noise, seed=seed)
        cascade = Cascade(gains or load_gains(), vehicle.airframe, model.opt.timestep)
        return cls(model, data, vehicle, cascade, wind=wind, **kwargs)

    # --- state for callers --------------------------------------------------
    @property
    def t(self) -> float:
        return self.data.time

    @property
    def armed(self) -> bool:
        """Motors under control (False from the step the detector says LANDED in a `land()`)."""
        return bool(self._loop.ints[L_ARMED])

    @property
    def setpoint(self) -> Setpoint:
        """The reference sample the outer loops last took (a copy)."""
        r = self.cascade._reference
        return Setpoint(r[0:3].copy(), r[3:6].copy(), r[6:9].copy(), float(r[9]), float(r[10]))

    @property
    def landing_stage(self) -> LandingStage:
        """The touchdown detector's stage (it runs at every velocity tick while armed)."""
        return self.detector.stage

    @property
    def motor_thrusts_n(self) -> np.ndarray:
        """Rotor thrust commands (N) last sent to the motors (a copy)."""
        return self.cascade.thrusts_n.copy()

    @property
    def landed(self) -> bool:
        return self.landing_stage == LandingStage.LANDED

    @property
    def final_descent(self) -> bool:
        """True in the slow final phase of a `land()` descent (for phase bands and the HUD)."""
        return self._landing and isinstance(self.reference, Descent) and self.reference.in_slow_phase(self.t)

    @property
    def landed_time_s(self) -> float | None:
        """Sim time at which the detector declared LANDED (None before)."""
        return self.detector.landed_time_s

    @property
    def wind_mps(self) -> np.ndarray:
        return self.wind.velocity_mps if self.wind is not None else np.zeros(3)

    @property
    def control_period_s(self) -> float:
        """Period of `on_control` / `predicate` calls (the velocity loop)."""
        return self._control_period_s

    @property
    def descending(self) -> bool:
        """In a `land()` / `descend()` (from its start until it returns)."""
        return self._landing

    @property
    def _landing(self) -> bool:
        return bool(self._loop.ints[L_LANDING])

    @_landing.setter
    def _landing(self, on: bool) -> None:
        self._loop.ints[L_LANDING] = on

    def set_reference(self, reference) -> None:
        """Any object with `sample(t_s) -> Setpoint` (see controller.trajectory); one with a
        `table` is followed inside the compiled loop."""
        self.reference = reference
        self._loop.set_table(getattr(reference, "table", None))

    def arm(self) -> None:
        """Motors on (again, after a landing or `vehicle.place`), integrators cleared, holding the current position."""
        self._loop.ints[L_ARMED] = 1
        self.estimate = self.vehicle.read_estimate(self.data)
        self.detector.reset()
        self.cascade.thrust_ceiling_fraction = 1.0
        self.cascade.reset(self.estimate)
        self.set_reference(Hold(self.estimate.position_m.copy(), self.estimate.yaw_rad))

    # --- the loop ---------------------------------------------------------
    def step_physics(self) -> bool:
        """One physics step; returns True when the velocity loop (and callbacks) ticked."""
        loop = self._loop
        ticks = self._schedule[loop.ints[L_K]]
        loop.set_stop(None)
        self._reserve_draws(1)
        loop.run(math.inf, None, callback=False, max_steps=1, presampled=self._presample(ticks))
        self.estimate.time_s = float(loop.floats[F_EST_TIME])
        return bool(ticks & VELOCITY_TICK)

    def time_phases(self, on: bool = True) -> None:
        """Accumulate `phase_times_s` from now on (clock reads in the loop: for benches)."""
        self._loop.timed = on

    @property
    def phase_times_s(self) -> dict[str, float]:
        """Wall seconds spent in physics (mj_step1 + mj_step2), the estimate, control
        (reference, cascade, mixer, detector, wind, motor write) and a `TickWatch`'s
        per-tick work while `time_phases` was on."""
        physics, estimate, control, watch = self._loop.phase_s
        return {"physics": float(physics), "estimate": float(estimate), "control": float(control),
                "watch": float(watch)}

    def run_until(self, predicate: Callback | None, max_time_s: float, on_control: Callback | None = None) -> bool:
        """Step until `predicate(flight)` is true (returns True) or `max_time_s` passes (False).

        `on_control` with a `watch` (a `TickWatch`) is called only for the ticks its watch
        hands to Python; a stop condition that is `Reached`, `LANDED` or the watch's
        `TickHook` is tested in the compiled loop. Any other callback or predicate runs at
        every velocity tick.
        """
        dt = self.model.opt.timestep
        t_end = self.data.time + max_time_s - 0.5 * dt
        watch: TickWatch | None = getattr(on_control, "watch", None) if self.compiled_ticks else None
        compiled_stop = (predicate is None or isinstance(predicate, (Reached, TickHook, LandedOrOff))
                         or predicate is LANDED)
        callback = not compiled_stop or (on_control is not None and watch is None)
        loop = self._loop
        loop.set_stop(predicate if compiled_stop else None)
        if watch is not None:
            watch.refresh()
        presampled = False
        while True:
            self._reserve_draws(RESERVE_STEPS)
            code = loop.run(t_end, watch, callback, presampled=presampled)
            presampled = False
            self.estimate.time_s = float(loop.floats[F_EST_TIME])
            if watch is not None:
                watch.take_rows()
                if watch.hook is not None and watch.hook.wants_python:
                    watch.hook.on_python(self)  # may end the run by raising
                if code == RunCode.HOOK:
                    watch.refresh()
                    continue
            if code == RunCode.END:
                return False
            if code == RunCode.DONE:
                return True
            if code == RunCode.BEFORE_STEP:
                presampled = self._presample(self._schedule[loop.ints[L_K]])
                continue
            if code == RunCode.AFTER_TICK:
                if on_control is not None:
                    on_control(self)
                if predicate is not None and predicate(self):
                    return True
                if watch is not None:
                    watch.refresh()

    def _presample(self, ticks: int) -> bool:
        """Sample a reference without a table for a step whose outer loops tick; True if sampled."""
        if self.armed and ticks & (POSITION_TICK | VELOCITY_TICK) and not self._loop.ints[L_HAS_TABLE]:
            self.cascade.set_setpoint(self.reference.sample(self.data.time))
            return True
        return False

    def _reserve_draws(self, steps: int) -> None:
        """Noise draws for `steps` physics steps ahead (the loop returns for more)."""
        self.vehicle.noise_pool.reserve(steps * self.vehicle.noise_width)
        if self.wind is not None and self.wind.gusty:
            self.wind.pool.reserve(2 * (steps // len(self._schedule) + 1) * len(self._schedule))

    # --- manoeuvres -----------------------------------------------------------
    def fly_to(self, waypoints_m, yaw_rad: float | None = None, cruise_speed_mps: float = 3.0,
               accel_mps2: float = 2.0, on_control: Callback | None = None, tolerance_m: float = 0.25,
               timeout_margin_s: float = 10.0) -> bool:
        """Minimum-jerk flight through `waypoints_m` ((n, 3) or (3,)), turning to `yaw_rad`.

        Returns True once the path is done and the vehicle is within
        `tolerance_m` of the last waypoint and slower than `ARRIVED_SPEED_MPS`.
        """
        wps = np.atleast_2d(np.asarray(waypoints_m, dtype=float))
        start = self._path_start()
        yaw0 = self.setpoint.yaw_rad
        yaw1 = yaw0 if yaw_rad is None else unwrap_yaw(yaw0, yaw_rad)
        path = MinJerkPath(np.vstack([start, wps]), [yaw0] + [yaw1] * len(wps), self.t,
                           Limits(cruise_speed_mps, accel_mps2))
        self.set_reference(path)
        goal = wps[-1]

        arrived = Reached(path.end_time_s, tuple(goal), tolerance_m, ARRIVED_SPEED_MPS)
        return self.run_until(arrived, path.end_time_s - self.t + timeout_margin_s, on_control)

    def hover(self, position_m, duration_s: float, yaw_rad: float | None = None, yaw_to_rad: float | None = None,
              on_control: Callback | None = None) -> bool:
        """Hold `position_m` for `duration_s`; with `yaw_to_rad`, yaw from `yaw_rad` to it
        (unwrapped, so +pi is a half turn left) along a minimum-jerk profile over the duration."""
        yaw0 = self.setpoint.yaw_rad if yaw_rad is None else float(yaw_rad)
        p = _finite_point("hover position_m", position_m)
        if not (math.isfinite(duration_s) and duration_s > 0):
            raise VehicleError(f"hover duration_s must be positive, got {duration_s}")
        if yaw_to_rad is None:
            self.set_reference(Hold(p, yaw0))
        else:
            self.set_reference(MinJerkPath([p, p], [yaw0, float(yaw_to_rad)], self.t, durations_s=[duration_s]))
        self.run_until(None, duration_s, on_control)
        return True

    def land(self, touchdown_xyz, on_control: Callback | None = None, max_time_s: float | None = None,
             yaw_rad: float | None = None) -> bool:
        """Descend onto ground point `touchdown_xyz` (the ground height under the vehicle).

        Flies above the point first if more than `LAND_OFFSET_MAX_M` off, descends along the
        profile (slow final phase), spools down on ground contact, and
        disarms (motors idle) when the detector says LANDED. True if landed.
        """
        return self.descend(touchdown_xyz, on_control, max_time_s, yaw_rad) == LandResult.LANDED

    def descend(self, touchdown_xyz, on_control: Callback | None = None, max_time_s: float | None = None,
                yaw_rad: float | None = None, funnel: DescentFunnel | None = None) -> "LandResult":
        """`land`, and with `funnel` a guard: the descent stops (`OFF_POINT`, the vehicle left holding
        where it is) once the estimate leaves the funnel around the point before any ground contact,
        instead of carrying on to a touchdown off it."""
        target = _finite_point("land touchdown_xyz", touchdown_xyz)
        here = self.estimate.position_m
        yaw = self.setpoint.yaw_rad if yaw_rad is None else float(yaw_rad)
        if np.hypot(*(here[:2] - target[:2])) > LAND_OFFSET_MAX_M:
            if not self.fly_to([target[0], target[1], here[2]], yaw, on_control=on_control, tolerance_m=0.2):
                return LandResult.TIMEOUT
        descent = Descent(target[:2], float(self.estimate.position_m[2]), float(target[2]) + self.vehicle.rest_height_m,
                          self.t, self.descent_profile, yaw)
        self.set_reference(descent)
        self.detector.reset()
        self._landing = True
        budget = max_time_s if max_time_s is not None else descent.expected_contact_time_s - self.t + LAND_TIMEOUT_MARGIN_S
        stop = LANDED if funnel is None else LandedOrOff((float(target[0]), float(target[1])), funnel,
                                                         float(target[2]) + self.vehicle.rest_height_m)
        try:
            if not self.run_until(stop, budget, on_control):
                return LandResult.TIMEOUT
            if self.landed:
                return LandResult.LANDED
            # Off the point, still airborne: hold here (the caller climbs back or gives up).
            here = self.estimate.position_m.copy()
            self.set_reference(Hold(here, yaw))
            return LandResult.OFF_POINT
        finally:
            self._landing = False
            self.cascade.ground_contact = False
            self.cascade.thrust_ceiling_fraction = 1.0

    # --- internals ------------------------------------------------------------
    def _path_start(self) -> np.ndarray:
        """Start new paths from the current setpoint when the vehicle is on it (no jump)."""
        sp = self.setpoint.position_m
        if np.linalg.norm(sp - self.estimate.position_m) < PATH_START_TOLERANCE_M:
            return sp.copy()
        return self.estimate.position_m.copy()


def _finite_point(what: str, values) -> np.ndarray:
    p = np.asarray(values, dtype=float)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise VehicleError(f"{what} must be three finite numbers, got {values!r}")
    return p
