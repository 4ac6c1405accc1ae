"""The tuning experiments on the real MuJoCo closed loop: step responses, path tracking, frequency sweeps.

Each flies the quadrotor of `models/scene_flat.xml` under the full cascade
(`sim.physics.flight.Flight`), hovering at 2 m. `controller/tuning.py` scores and
draws what these record. What each `landsite tune` subcommand computes from
them (compared gain sets, the feasibility check, the gain search and the
gains file it writes, the sweep's figures) is at the end of this file;
`sim/cli/tune.py` only parses and prints. The
integration tests measure through these same functions, so the numbers in
docs/controller.md, the CLI and the tests come from one code path.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from controller.gains import LOOPS, Gains, load_gains
from controller.trajectory import Circle, Figure8, Hold, Setpoint, Step
from controller.tuning import (FlightLimits, LoopFigures, PathDemand, StepMetrics, TrackingMetrics, check_feasibility,
                               Multisine, line_spectrum, loop_figures, path_demand, step_metrics, step_window_s,
                               sweep_frequencies_hz, tracking_metrics)

AXES = {
    "position": ("x", "y", "z", "yaw"),
    "velocity": ("x", "y", "z"),
    "attitude": ("roll", "pitch", "yaw"),
    "rate": ("roll", "pitch", "yaw"),
}
# Default step amplitude in the loop's unit: m (position; yaw deg), m/s, deg, deg/s.
DEFAULT_AMPLITUDE = {"position": 1.0, "velocity": 1.0, "attitude": 10.0, "rate": 90.0}
DEFAULT_YAW_AMPLITUDE_DEG = 30.0
HOVER_M = (0.0, 0.0, 2.0)
STEP_TIME_S = 0.2
_AXIS_INDEX = {"x": 0, "y": 1, "z": 2, "roll": 0, "pitch": 1, "yaw": 2}


class TuneError(ValueError):
    input_error = True


@dataclass(frozen=True)
class StepResult:
    loop: str
    axis: str
    unit: str
    t_s: np.ndarray
    setpoint: np.ndarray
    response: np.ndarray
    altitude_m: np.ndarray
    metrics: StepMetrics


@dataclass(frozen=True)
class TrackResult:
    path: str
    t_s: np.ndarray
    reference_m: np.ndarray
    flown_m: np.ndarray
    metrics: TrackingMetrics
    wall_time_s: float


def check_loop_axis(loop: str, axis: str) -> None:
    if loop not in LOOPS:
        raise TuneError(f"--loop must be one of {', '.join(LOOPS)}, got {loop!r}")
    if axis not in AXES[loop]:
        raise TuneError(f"--axis for loop {loop} must be one of {', '.join(AXES[loop])}, got {axis!r}")


def _flight(gains: Gains | None):
    from sim.physics.flight import Flight
    from sim.physics.vehicle import load_scene

    model, data = load_scene()
    return Flight.build(model, data, gains=gains)


def _hovering(gains: Gains | None):
    flight = _flight(gains)
    hover = np.array(HOVER_M)
    flight.vehicle.place(flight.data, hover)
    flight.arm()
    flight.set_reference(Hold(hover, 0.0))
    return flight, hover


def _euler(q) -> tuple[float, float, float]:
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def _quat_from_euler(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


def _vertical_priority_collective(flight) -> float:
    """Collective that meets the velocity loop's vertical thrust at the current tilt.

    With the attitude (or rate) setpoint injected, the altitude loops keep running: their thrust vector's
    vertical component is what the cascade meets first (vertical priority), so the collective is that
    component over the current body z's vertical share, within the collective limit. A fixed hover thrust
    would sink in the tilt; hover / cos(final tilt) from the first instant would climb.
    """
    w, x, y, z = flight.data.xquat[flight.vehicle.body_id]
    bz_z = max(0.05, 1.0 - 2.0 * (x * x + y * y))
    g = flight.cascade.gains.velocity
    limit = g.thrust_max_fraction * flight.vehicle.airframe.thrust_max_n
    return float(min(limit, max(0.0, flight.cascade.thrust_vector_n[2] / bz_z)))


def default_window_s(loop: str, axis: str, gains: Gains | None = None) -> float:
    """The step window sized to the loop: 8x the sum of 1/P of the loops the step passes through and the
    motor lag (controller.tuning.step_window_s), from the gains and the vehicle model."""
    from sim.physics.vehicle import Vehicle, load_scene

    gains = gains or load_gains()
    model, data = load_scene()
    tau_motor = Vehicle(model, data).airframe.motor_time_constant_s
    return step_window_s(loop, axis, gains.flat(), tau_motor)


def step_response(loop: str, axis: str, amplitude: float | None = None, gains: Gains | None = None,
                  window_s: float | None = None) -> StepResult:
    """Hover at 2 m, step one loop's setpoint on one axis, record the true response every physics step.

    Units: position m (yaw deg), velocity m/s, attitude deg, rate deg/s. Position and yaw steps go through
    the whole cascade (raw reference step, no feed-forward); lower loops get their setpoint injected with
    the loops above them bypassed, the altitude loops still holding height (vertical priority).
    `window_s` (after the step) defaults to `default_window_s`.
    """
    check_loop_axis(loop, axis)
    yaw_axis = axis == "yaw" and loop in ("position", "attitude")
    amp = float(amplitude) if amplitude is not None else (
        DEFAULT_YAW_AMPLITUDE_DEG if yaw_axis else DEFAULT_AMPLITUDE[loop])
    if not math.isfinite(amp) or amp == 0.0:
        raise TuneError(f"--amplitude must be a non-zero number, got {amplitude}")
    gains = gains or load_gains()
    flight, hover = _hovering(gains)
    window = window_s if window_s is not None else step_window_s(
        loop, axis, gains.flat(), flight.vehicle.airframe.motor_time_constant_s)
    if not (math.isfinite(window) and window > 0):
        raise TuneError(f"--window must be a positive number of seconds, got {window_s}")
    data, vehicle, cascade = flight.data, flight.vehicle, flight.cascade
    body = vehicle.body_id
    gyro = flight.model.sensor("gyro").adr[0]
    k_axis = _AXIS_INDEX[axis]

    if loop == "position" or yaw_axis:
        unit = "deg" if yaw_axis else "m"
        if yaw_axis:
            flight.set_reference(Step(hover, hover, STEP_TIME_S, 0.0, math.radians(amp)))
        else:
            after = hover.copy()
            after[k_axis] += amp
            flight.set_reference(Step(hover, after, STEP_TIME_S))
    elif loop == "velocity":
        unit = "m/s"
    else:
        unit = "deg" if loop == "attitude" else "deg/s"

    def measure() -> float:
        if loop == "position" and not yaw_axis:
            return float(data.xipos[body, k_axis])
        if yaw_axis or loop == "attitude":
            return math.degrees(_euler(data.xquat[body])[k_axis])
        if loop == "velocity":
            return float(data.qvel[vehicle.qvel_adr + k_axis])
        return math.degrees(float(data.sensordata[gyro + k_axis]))

    initial = measure()
    target = initial + amp
    n = int(round((STEP_TIME_S + window) / flight.model.opt.timestep))
    t, y, z = np.empty(n), np.empty(n), np.empty(n)
    angles = [0.0, 0.0, 0.0]
    angles[k_axis] = math.radians(amp)
    q_step = _quat_from_euler(*angles)
    for i in range(n):
        if flight.t >= STEP_TIME_S and not (loop == "position" or yaw_axis):
            if loop == "velocity":
                v = [0.0, 0.0, 0.0]
                v[k_axis] = amp
                cascade.velocity_override = tuple(v)
            elif loop == "attitude":
                cascade.attitude_override = (q_step, _vertical_priority_collective(flight))
            else:
                r = [0.0, 0.0, 0.0]
                r[k_axis] = math.radians(amp)
                cascade.rate_override = tuple(r)
                cascade.attitude_override = (tuple(data.xquat[body]), _vertical_priority_collective(flight))
        flight.step_physics()
        t[i] = flight.t
        y[i] = measure()
        z[i] = data.xipos[body, 2]
    setpoint = np.where(t >= STEP_TIME_S, target, initial)
    # A vertical step's own motion is not an altitude change: only leaving the band between the setpoints is.
    vertical = (loop, axis) == ("position", "z")
    z0 = float(z[t >= STEP_TIME_S][0])
    floor = min(z0, z0 + amp) if vertical else None
    ceiling = max(z0, z0 + amp) if vertical else None
    metrics = step_metrics(t, y, initial, target, STEP_TIME_S, altitude_m=z, altitude_floor_m=floor,
                           altitude_ceiling_m=ceiling)
    return StepResult(loop, axis, unit, t, setpoint, y, z, metrics)


# --- paths ----------------------------------------------------------------------
def make_path(path: str, speed_mps: float | None):
    """The test paths: figure8 (x = 5 sin wt, y = 2.5 sin 2wt, z = 2, w = 0.42 rad/s by default) or circle."""
    if speed_mps is not None and not (math.isfinite(speed_mps) and speed_mps > 0):
        raise TuneError(f"--speed must be a positive number, got {speed_mps}")
    if path == "figure8":
        briefed = Figure8()
        if speed_mps is None:
            return briefed
        # Peak speed of the figure-8 is at the centre: w * hypot(a_x, 2 a_y).
        return Figure8(omega_radps=speed_mps / math.hypot(briefed.amplitude_x_m, 2.0 * briefed.amplitude_y_m))
    if path == "circle":
        return Circle() if speed_mps is None else Circle(speed_mps=speed_mps)
    raise TuneError(f"--path must be figure8 or circle, got {path!r}")


def flight_limits(gains: Gains | None = None) -> FlightLimits:
    """The limits a path is checked against: the gains' speed and tilt limits and the airframe's thrust."""
    from sim.physics.vehicle import Vehicle, load_scene

    gains = gains or load_gains()
    model, data = load_scene()
    air = Vehicle(model, data).airframe
    p, v = gains.position, gains.velocity
    return FlightLimits(p.xy_vel_max_mps, p.z_vel_max_up_mps, p.z_vel_max_down_mps, v.tilt_max_deg,
                        v.thrust_max_fraction * air.thrust_max_n / air.mass_kg, air.gravity_mps2)


def reference_demand(reference, duration_s: float, start_s: float = 0.0, dt_s: float = 0.01,
                     gravity_mps2: float = 9.81) -> PathDemand:
    times = np.arange(start_s, start_s + duration_s + 0.5 * dt_s, dt_s)
    samples = [reference.sample(float(t)) for t in times]
    return path_demand(np.array([s.velocity_mps for s in samples]), np.array([s.acceleration_mps2 for s in samples]),
                       gravity_mps2)


def path_feasibility(reference, duration_s: float, gains: Gains | None = None):
    """(demand, findings) of a reference against `flight_limits(gains)`."""
    limits = flight_limits(gains)
    demand = reference_demand(reference, duration_s, gravity_mps2=limits.gravity_mps2)
    return demand, check_feasibility(demand, limits)


def track(path: str = "figure8", speed_mps: float | None = None, gains: Gains | None = None,
          periods: float = 1.0) -> TrackResult:
    """Fly one period (by default) of the path from its initial state; error of the true position."""
    reference = make_path(path, speed_mps)
    flight = _flight(gains)
    data, vehicle = flight.data, flight.vehicle
    sp0 = reference.sample(0.0)
    # Start on the path, moving with it: both paths start with a level attitude
    # (zero acceleration) for the figure-8; the circle's centripetal tilt is a transient.
    vehicle.place(data, sp0.position_m, sp0.yaw_rad, sp0.velocity_mps)
    flight.arm()
    flight.set_reference(reference)
    duration = periods * reference.period_s()
    body = vehicle.body_id
    t, ref, flown = [], [], []

    def record(f) -> None:
        t.append(f.t)
        ref.append(reference.sample(f.t).position_m)
        flown.append(data.xipos[body].copy())

    wall = time.perf_counter()
    flight.run_until(None, duration, record)
    wall = time.perf_counter() - wall
    t_a, ref_a, flown_a = np.array(t), np.array(ref), np.array(flown)
    return TrackResult(path, t_a, ref_a, flown_a, tracking_metrics(t_a, ref_a, flown_a), wall)


# --- frequency sweeps -----------------------------------------------------------
# Sweep band (Hz) and injected amplitudes per loop: the setpoint multisine's peak in the loop's unit
# (m, m/s, deg, deg/s) and the plant-input disturbance's peak as an acceleration (m/s^2 of force per mass,
# rad/s^2 of torque per inertia). Small enough to stay clear of tilt, rate and thrust limits (linear),
# the simulation has no noise to rise above.
SWEEP_BAND_HZ = {"position": (0.03, 5.0), "velocity": (0.1, 15.0), "attitude": (0.3, 40.0), "rate": (0.5, 80.0)}
SWEEP_SETPOINT_AMPLITUDE = {"position": 0.1, "velocity": 0.2, "attitude": 3.0, "rate": 30.0}
SWEEP_DISTURBANCE_ACCEL = {"position": 0.5, "velocity": 0.5, "attitude": 5.0, "rate": 5.0}
BREAK_POINT = {
    "position": "force along the axis at the body (rotor force + injected force); position, velocity, attitude and rate loops closed",
    "velocity": "force along the axis at the body (rotor force + injected force); velocity, attitude and rate loops closed, position bypassed",
    "attitude": "torque about the body axis (rotor torque + injected torque); attitude and rate loops closed, velocity loop holds altitude",
    "rate": "torque about the body axis (rotor torque + injected torque); rate loop closed, attitude loop bypassed",
}


@dataclass(frozen=True)
class SweepResult:
    loop: str
    axis: str
    unit: str
    frequencies_hz: np.ndarray
    closed_loop: np.ndarray  # T(j w): output / injected setpoint
    open_loop: np.ndarray  # L(j w) = -C/U at the plant input (see BREAK_POINT)
    figures: LoopFigures
    setpoint_amplitude: float
    disturbance_amplitude: float  # N or N m
    break_point: str
    sim_time_s: float
    wall_time_s: float


def sweep(loop: str, axis: str, gains: Gains | None = None, lines: int = 24, periods: int = 2,
          band_hz: tuple[float, float] | None = None) -> SweepResult:
    """Frequency response of one loop by multisine injection on the real simulation.

    Two runs, each one settling period plus `periods` measured periods of a Schroeder multisine whose
    lines are whole multiples of 1 / period (no leakage): (1) the loop's setpoint -> closed loop
    T = Y/R; (2) a disturbance at the plant input (force or torque through `xfrc_applied`) with the
    setpoint held -> C, what the rotors answer, and U = C + D, so the open loop broken there is
    L = -C/U (valid whatever the controller's structure: D on measurement, feed-forward, inner loops).
    """
    check_loop_axis(loop, axis)
    if loop == "position" and axis == "yaw":
        raise TuneError("--axis yaw: sweep the yaw loop as --loop attitude --axis yaw (the same loops)")
    if lines < 3 or periods < 1:
        raise TuneError(f"--lines must be >= 3 and --periods >= 1, got {lines} and {periods}")
    f_lo, f_hi = band_hz or SWEEP_BAND_HZ[loop]
    if not (0 < f_lo < f_hi):
        raise TuneError(f"--band must be 0 < F_MIN < F_MAX, got {f_lo} {f_hi}")
    gains = gains or load_gains()
    wall = time.perf_counter()
    period = 1.0 / f_lo
    freqs = sweep_frequencies_hz(f_lo, f_hi, lines, period)
    k = _AXIS_INDEX[axis]
    unit = {"position": "m", "velocity": "m/s", "attitude": "deg", "rate": "deg/s"}[loop]

    r_amp = SWEEP_SETPOINT_AMPLITUDE[loop]
    run = _inject(loop, k, gains, Multisine.build(freqs, r_amp, period), period, periods, setpoint=True)
    closed = line_spectrum(run.t_output_s, run.output, freqs) / line_spectrum(run.t_input_s, run.injected, freqs)

    air = _flight(gains).vehicle.airframe
    scale = air.mass_kg if loop in ("position", "velocity") else float(air.inertia_kgm2[k])
    d_amp = SWEEP_DISTURBANCE_ACCEL[loop] * scale
    run = _inject(loop, k, gains, Multisine.build(freqs, d_amp, period), period, periods, setpoint=False)
    hc = line_spectrum(run.t_input_s, run.rotor, freqs) / line_spectrum(run.t_input_s, run.injected, freqs)
    open_ = -hc / (1.0 + hc)
    figures = loop_figures(freqs, closed, open_)
    sim_time = 2 * (periods + 1) * period
    return SweepResult(loop, axis, unit, freqs, closed, open_, figures, r_amp, d_amp, BREAK_POINT[loop], sim_time,
                       time.perf_counter() - wall)


@dataclass(frozen=True)
class _Injection:
    t_input_s: np.ndarray  # when the injected value and the rotor answer act (the start of each physics step)
    injected: np.ndarray
    rotor: np.ndarray  # rotor force along the axis (N) or torque about it (N m)
    t_output_s: np.ndarray
    output: np.ndarray  # the loop's measured variable


class _MultisineReference:
    """Position reference: hover plus a multisine on one axis, no feed-forward (T is the feedback's own)."""

    def __init__(self, hover: np.ndarray, k: int, signal) -> None:
        self.hover, self.k, self.signal = hover, k, signal

    def sample(self, t_s: float) -> Setpoint:
        p = self.hover.copy()
        p[self.k] += self.signal(t_s)
        return Setpoint(p, np.zeros(3), np.zeros(3), 0.0, 0.0)


def _inject(loop: str, k: int, gains: Gains, signal: Multisine, period_s: float, periods: int,
            setpoint: bool) -> _Injection:
    """One injection run, the signal on the loop's setpoint (`setpoint`) or as a plant-input disturbance
    with the setpoint held; returns the measured periods after one settling period."""
    flight, hover = _hovering(gains)
    data, vehicle, cascade, model = flight.data, flight.vehicle, flight.cascade, flight.model
    body, dt = vehicle.body_id, model.opt.timestep
    gyro = model.sensor("gyro").adr[0]
    alloc = vehicle.airframe.allocation
    if setpoint and loop == "position":
        flight.set_reference(_MultisineReference(hover, k, signal))
    translational = loop in ("position", "velocity")
    n_settle = int(round(period_s / dt))
    n = n_settle + int(round(periods * period_s / dt))
    t_in, t_out = np.empty(n), np.empty(n)
    u, out, rotor = np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        t0 = flight.t
        s = float(signal(t0))
        if setpoint:
            if loop == "velocity":
                v = [0.0, 0.0, 0.0]
                v[k] = s
                cascade.velocity_override = tuple(v)
            elif loop == "attitude":
                a = [0.0, 0.0, 0.0]
                a[k] = math.radians(s)
                cascade.attitude_override = (_quat_from_euler(*a), _vertical_priority_collective(flight))
            elif loop == "rate":
                rr = [0.0, 0.0, 0.0]
                rr[k] = math.radians(s)
                cascade.rate_override = tuple(rr)
                cascade.attitude_override = (tuple(data.xquat[body]), _vertical_priority_collective(flight))
        else:
            if loop == "velocity":
                cascade.velocity_override = (0.0, 0.0, 0.0)
            elif loop == "rate":
                cascade.rate_override = (0.0, 0.0, 0.0)
                cascade.attitude_override = (tuple(data.xquat[body]), _vertical_priority_collective(flight))
            elif loop == "attitude":
                cascade.attitude_override = ((1.0, 0.0, 0.0, 0.0), _vertical_priority_collective(flight))
            if translational:
                data.xfrc_applied[body, :3] = 0.0
                data.xfrc_applied[body, k] = s
            else:
                data.xfrc_applied[body, 3:6] = data.xmat[body].reshape(3, 3)[:, k] * s  # body axis k, world frame
        flight.step_physics()
        # After mj_step2, actuator_force, xmat, xipos, xquat and sensordata belong to the step's start (t0),
        # qvel to its end: each signal keeps its own time, so the DFTs carry no artificial one-step delay.
        thrusts = data.actuator_force[vehicle.actuator_ids]
        if translational:
            rotor[i] = data.xmat[body].reshape(3, 3)[k, 2] * float(alloc[0] @ thrusts)
        else:
            rotor[i] = float(alloc[1 + k] @ thrusts)
        t_in[i], u[i] = t0, s
        if loop == "velocity":
            t_out[i], out[i] = flight.t, data.qvel[vehicle.qvel_adr + k]
        elif loop == "position":
            t_out[i], out[i] = t0, data.xipos[body, k]
        elif loop == "attitude":
            t_out[i], out[i] = t0, math.degrees(_euler(data.xquat[body])[k])
        else:
            t_out[i], out[i] = t0, math.degrees(float(data.sensordata[gyro + k]))
    m = slice(n_settle, n)
    return _Injection(t_in[m], u[m], rotor[m], t_out[m], out[m])


# --- gain search objectives -----------------------------------------------------
# The gains `tune auto` searches by default: those of the loop and axis asked for and of the loops the step
# passes through on that axis (x and y share the xy gains; yaw steps pass the attitude and rate yaw gains).
AUTO_KEYS: dict[tuple[str, str], tuple[str, ...]] = {
    ("position", "x"): ("controller.position.xy_p", "controller.velocity.xy_p", "controller.velocity.xy_i"),
    ("position", "y"): ("controller.position.xy_p", "controller.velocity.xy_p", "controller.velocity.xy_i"),
    ("position", "z"): ("controller.position.z_p", "controller.velocity.z_p", "controller.velocity.z_i"),
    ("position", "yaw"): ("controller.attitude.yaw_p", "controller.rate.yaw_p", "controller.rate.yaw_i"),
    ("velocity", "x"): ("controller.velocity.xy_p", "controller.velocity.xy_i", "controller.velocity.xy_d"),
    ("velocity", "y"): ("controller.velocity.xy_p", "controller.velocity.xy_i", "controller.velocity.xy_d"),
    ("velocity", "z"): ("controller.velocity.z_p", "controller.velocity.z_i", "controller.velocity.z_d"),
    ("attitude", "roll"): ("controller.attitude.roll_p", "controller.rate.roll_p", "controller.rate.roll_d"),
    ("attitude", "pitch"): ("controller.attitude.pitch_p", "controller.rate.pitch_p", "controller.rate.pitch_d"),
    ("attitude", "yaw"): ("controller.attitude.yaw_p", "controller.rate.yaw_p", "controller.rate.yaw_i"),
    ("rate", "roll"): ("controller.rate.roll_p", "controller.rate.roll_i", "controller.rate.roll_d"),
    ("rate", "pitch"): ("controller.rate.pitch_p", "controller.rate.pitch_i", "controller.rate.pitch_d"),
    ("rate", "yaw"): ("controller.rate.yaw_p", "controller.rate.yaw_i", "controller.rate.yaw_d"),
    ("track", "figure8"): ("controller.position.xy_p", "controller.velocity.xy_p", "controller.velocity.xy_i",
                           "controller.velocity.xy_d"),
}


def auto_keys(loop: str, axis: str) -> tuple[str, ...]:
    if loop != "track":
        check_loop_axis(loop, axis)
    return AUTO_KEYS[(loop, axis)]


def make_objective(loop: str, axis: str, gains_for, window_s: float | None = None, amplitude: float | None = None):
    """cost(values) -> (cost, metrics) on the real simulation, `gains_for(values) -> Gains` (may raise).

    Step loops: controller.tuning.step_cost over a window fixed for the whole search (so every evaluation
    is scored on the same time span); track: the figure-8 RMS error.
    """
    from controller.gains import GainsError
    from controller.tuning import step_cost

    def cost(values: dict[str, float]) -> tuple[float, dict]:
        try:
            gains = gains_for(values)
        except GainsError:
            return 1e9, {}
        if loop == "track":
            m = track("figure8", None, gains).metrics
            return m.rms_error_m, m.to_dict()
        res = step_response(loop, axis, amplitude, gains, window_s)
        return step_cost(res.metrics, float(res.setpoint[-1] - res.setpoint[0])), res.metrics.to_dict()

    return cost


# --------------------------------------------------------------------------
# What `landsite tune step|track|auto|sweep` asks for: the experiments above, scored, compared, plotted
# --------------------------------------------------------------------------


def check_window(window: float | None) -> None:
    if window is not None and not (math.isfinite(window) and window > 0):
        raise TuneError(f"--window must be a positive number of seconds, got {window}")


# A position step down must leave the feet this far above the ground under the 2 m hover.
STEP_GROUND_CLEARANCE_M = 0.5


def check_step(loop: str, axis: str, amplitude: float | None, gains: Gains, allow_infeasible: bool = False) -> None:
    """`tune step`, before flying: a step the limits cannot follow (a velocity beyond its limit, a tilt or
    body rate beyond the gains' limits, a position step into the ground) is a TuneError naming the limit,
    unless `allow_infeasible`; the response would only measure the saturation ("unsettled")."""
    check_loop_axis(loop, axis)
    if amplitude is None:
        return
    p, v, a = gains.position, gains.velocity, gains.attitude
    limit = key = None
    if loop == "velocity":
        if axis == "z":
            limit, key = ((p.z_vel_max_up_mps, "z_vel_max_up_mps") if amplitude > 0
                          else (p.z_vel_max_down_mps, "z_vel_max_down_mps"))
        else:
            limit, key = p.xy_vel_max_mps, "xy_vel_max_mps"
        key = f"controller.position.{key}"
    elif loop == "attitude" and axis in ("roll", "pitch"):
        limit, key = v.tilt_max_deg, "controller.velocity.tilt_max_deg"
    elif loop == "rate":
        limit = {"roll": a.roll_rate_max_dps, "pitch": a.pitch_rate_max_dps, "yaw": a.yaw_rate_max_dps}[axis]
        key = f"controller.attitude.{axis}_rate_max_dps"
    elif loop == "position" and axis == "z" and amplitude < 0:
        limit, key = HOVER_M[2] - STEP_GROUND_CLEARANCE_M, "the 2 m hover less 0.5 m above the ground"
    if limit is None or abs(amplitude) <= limit or allow_infeasible:
        return
    unit = {"velocity": "m/s", "attitude": "deg", "rate": "deg/s", "position": "m"}[loop]
    raise TuneError(f"--loop {loop} --axis {axis} --amplitude {amplitude:g}: a step of {abs(amplitude):g} {unit} "
                    f"exceeds the limit {limit:g} {unit} ({key}); the response would only show the saturation "
                    f"(--allow-infeasible steps anyway)")


def step_out(res: StepResult) -> dict:
    return {"loop": res.loop, "axis": res.axis, "unit": res.unit,
            "amplitude": float(res.setpoint[-1] - res.setpoint[0]), **res.metrics.to_dict()}


def tune_step(loop: str, axis: str, amplitude: float | None, gains: Gains, window: float | None,
              comparisons: list[tuple[str, Gains]] = (), plot: str | None = None) -> tuple[dict, list]:
    """`tune step`: the step response with `gains` and with each compared gain set over the same window;
    the `--json` object and the (label, StepResult) runs, base first."""
    from controller.tuning import StepTrace, plot_steps

    res = step_response(loop, axis, amplitude, gains, window)
    window = res.metrics.window_s  # every compared set is measured over the same span
    out = step_out(res)
    runs = [("base", res)] + [(label, step_response(loop, axis, amplitude, g, window)) for label, g in comparisons]
    if comparisons:
        out["compare"] = [{"label": label, **r.metrics.to_dict()} for label, r in runs[1:]]
    if plot:
        traces = [StepTrace(label, r.t_s, r.setpoint, r.response, r.altitude_m, r.metrics) for label, r in runs]
        plot_steps(plot, traces, f"{res.loop} {res.axis}", res.unit,
                   title=None if not comparisons else f"{res.loop} {res.axis} step, {len(runs)} gain sets")
        out["plot"] = plot
    return out, runs


def check_periods(periods: float) -> None:
    if not (math.isfinite(periods) and periods > 0):
        raise TuneError(f"--periods must be positive, got {periods}")


def check_track(path: str, speed_mps: float | None, periods: float, gains: Gains, allow_infeasible: bool):
    """`tune track`, before flying: the path's demand against the limits, and the findings (a TuneError
    when one is infeasible, unless `allow_infeasible`)."""
    check_periods(periods)
    reference = make_path(path, speed_mps)
    demand, findings = path_feasibility(reference, periods * reference.period_s(), gains)
    infeasible = [f for f in findings if not f.feasible]
    if infeasible and not allow_infeasible:
        raise TuneError(f"--path {path}" + (f" --speed {speed_mps:g}" if speed_mps else "") + ": cannot be "
                        "flown: " + "; ".join(f.message() for f in infeasible) + " (--allow-infeasible flies it anyway)")
    return demand, findings


def tune_track(path: str, speed_mps: float | None, periods: float, gains: Gains, demand, findings,
               plot: str | None = None) -> tuple[dict, TrackResult]:
    """`tune track`: fly the path (checked by `check_track`); the `--json` object and the flight."""
    from controller.tuning import plot_track

    res = track(path, speed_mps, gains, periods)
    m = res.metrics
    speed = float(np.max(np.linalg.norm(np.diff(res.reference_m, axis=0), axis=1)) / np.diff(res.t_s).mean())
    out = {"path": res.path, "rms_error_m": m.rms_error_m, "max_error_m": m.max_error_m, "duration_s": m.duration_s,
           "peak_speed_mps": speed, "realtime_factor": m.duration_s / res.wall_time_s,
           "demand": demand.to_dict(), "feasible": all(f.feasible for f in findings),
           "feasibility": [f.to_dict() for f in findings]}
    if plot:
        plot_track(plot, res.reference_m, res.flown_m, m, res.path)
        out["plot"] = plot
    return out, res


def _check_writable(path_text: str) -> None:
    from pathlib import Path

    path = Path(path_text)
    if path.is_dir():
        raise TuneError(f"--out {path}: is a folder; give the gains file to write")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise TuneError(f"--out {path}: cannot create its folder ({exc.strerror})") from None


@dataclass
class AutoTune:
    """What `tune auto` found and wrote: `out` is the `--json` object."""

    out: dict
    result: object          # controller.tuning's search result
    keys: tuple[str, ...]
    ignored: list           # the sensitivity entries of gains that did not act
    before: dict
    after: dict
    changed: dict


def check_auto(loop: str, axis: str | None, keys: list[str] | None, evaluations: int, window: float | None,
               gains_file: str | None, out_path: str, default_axis: str):
    """`tune auto`, before searching: the objective's axis, the gains to search and their specs; any
    problem is an input error now, not after minutes of search."""
    from controller.gains import GainsError, load_specs

    check_window(window)
    if loop == "track":
        if axis not in (None, "figure8"):
            raise TuneError(f"--axis {axis}: --loop track has no axis (it flies the figure-8)")
        axis = "figure8"
    else:
        axis = axis if axis is not None else default_axis
    keys = tuple(keys) if keys else auto_keys(loop, axis)
    specs = load_specs(gains_file)
    for k in keys:
        if k not in specs:
            raise GainsError(f"--keys: unknown gain {k} (known gains are listed in controller/gains.toml)")
    if len(set(keys)) != len(keys):
        raise TuneError(f"--keys: a gain is listed twice: {' '.join(keys)}")
    if evaluations < len(keys) + 2:
        raise TuneError(f"--evaluations must be at least {len(keys) + 2} for {len(keys)} gains (the start, one probe "
                        f"per gain, one search step), got {evaluations}")
    _check_writable(out_path)
    return axis, keys, specs


def tune_auto(loop: str, axis: str, keys: tuple[str, ...], specs, base: Gains, gains_for, evaluations: int,
              window: float | None, seed: int, out_path: str, plot: str | None = None,
              log=None) -> AutoTune:
    """`tune auto`: search `keys` from `base` (`gains_for(values)` gives the gains with those values), write
    the best to `out_path` (and the before/after plot); `log(count, cost, values)` per evaluation."""
    from controller.gains import write_gains
    from controller.tuning import search_gains

    start = {k: base.flat()[k] for k in keys}
    window = None if loop == "track" else (window or default_window_s(loop, axis, base))
    cost = make_objective(loop, axis, gains_for, window)
    count = [0]

    def logged(values):
        c, m = cost(values)
        count[0] += 1
        if log is not None:
            log(count[0], c, values)
        return c, m

    result = search_gains(logged, specs, keys, start, evaluations, seed=seed)
    ignored = [s for s in result.sensitivity if not s.active]
    before = dict(result.history[0].metrics)
    after = dict(result.history[result.best_index].metrics)
    tuned = gains_for(result.best)
    changed = {k: (result.start[k], result.best[k]) for k in keys if result.best[k] != result.start[k]}
    write_gains(out_path, tuned, specs,
                header=f"written by `landsite tune auto --loop {loop}"
                       + ("" if loop == "track" else f" --axis {axis}") + f"`: cost {result.start_cost:.4f} -> "
                       f"{result.best_cost:.4f} (evaluation {result.best_index + 1} of {result.evaluations}); "
                       f"changed: {', '.join(changed) or 'none'}")
    out = {"loop": loop, "axis": None if loop == "track" else axis, "keys": list(keys),
           "searched": list(result.searched), "ignored": [s.key for s in ignored],
           "sensitivity": [{"key": s.key, "start_value": s.start_value, "probe_value": s.probe_value,
                            "start_cost": s.start_cost, "probe_cost": s.probe_cost, "active": s.active}
                           for s in result.sensitivity],
           "evaluations": result.evaluations, "best_evaluation": result.best_index + 1, "restarts": result.restarts,
           "window_s": window, "cost_before": result.start_cost, "cost_after": result.best_cost,
           "gains_before": result.start, "gains_after": result.best, "changed": sorted(changed),
           "metrics_before": before, "metrics_after": after, "out": out_path,
           "history": [{"gains": e.gains, "cost": e.cost, "metrics": e.metrics, "phase": e.phase}
                       for e in result.history]}
    if plot:
        _plot_auto(plot, loop, axis, window, result, tuned, base)
        out["plot"] = plot
    return AutoTune(out, result, keys, ignored, before, after, changed)


def _plot_auto(plot: str, loop: str, axis: str, window, result, tuned: Gains, base: Gains) -> None:
    from controller.tuning import StepTrace, plot_search_steps, plot_search_track

    title = (f"tune auto {loop}" + ("" if loop == "track" else f" {axis}") +
             f": cost {result.start_cost:.4g} -> {result.best_cost:.4g} (eval {result.best_index + 1})")
    if loop == "track":
        a, b = track("figure8", None, base), track("figure8", None, tuned)
        plot_search_track(plot, a.reference_m, a.flown_m, b.flown_m, result.history, result.best_index, title)
        return
    a, b = step_response(loop, axis, None, base, window), step_response(loop, axis, None, tuned, window)
    plot_search_steps(plot, StepTrace("before", a.t_s, a.setpoint, a.response, a.altitude_m, a.metrics),
                      StepTrace("after", b.t_s, b.setpoint, b.response, b.altitude_m, b.metrics),
                      f"{a.loop} {a.axis}", a.unit, result.history, result.best_index, title)


def tune_sweep(loop: str, axis: str, gains: Gains, lines: int, periods: int, band: tuple[float, float] | None,
               plot: str | None = None) -> tuple[dict, SweepResult]:
    """`tune sweep`: the frequency responses; the `--json` object (gains in dB, unwrapped phases) and the sweep."""
    from controller.tuning import open_loop_phase_deg, plot_bode

    res = sweep(loop, axis, gains, lines, periods, band)
    fig = res.figures.to_dict()
    out = {"loop": res.loop, "axis": res.axis, "unit": res.unit, **fig,
           "open_loop_break_point": res.break_point, "setpoint_amplitude": res.setpoint_amplitude,
           "disturbance_amplitude": res.disturbance_amplitude, "sim_time_s": res.sim_time_s,
           "wall_time_s": res.wall_time_s,
           "frequencies_hz": res.frequencies_hz.tolist(),
           "closed_loop_gain_db": (20 * np.log10(np.abs(res.closed_loop))).tolist(),
           "closed_loop_phase_deg": np.degrees(np.unwrap(np.angle(res.closed_loop))).tolist(),
           "open_loop_gain_db": (20 * np.log10(np.abs(res.open_loop))).tolist(),
           "open_loop_phase_deg": open_loop_phase_deg(res.open_loop).tolist()}
    if plot:
        plot_bode(plot, res.frequencies_hz, res.closed_loop, res.open_loop, res.figures,
                  f"{res.loop} {res.axis}: open loop broken at the {res.break_point.split(';')[0]}")
        out["plot"] = plot
    return out, res
