"""`landsite tune step|track|auto`: real MuJoCo step responses, path tracking and gain search.

The experiment functions (`step_response`, `track`) are also what the
integration tests measure, so the numbers in docs/controller.md, the CLI and
the tests come from one code path.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # numpy and MuJoCo load inside the handlers, so `landsite --help` stays fast
    import numpy as np

LOOPS = ("rate", "attitude", "velocity", "position")
AXES = {
    "position": ("x", "y", "z", "yaw"),
    "velocity": ("x", "y", "z"),
    "attitude": ("roll", "pitch", "yaw"),
    "rate": ("roll", "pitch", "yaw"),
}
# Default amplitude (in the loop's unit) and measured window per loop.
DEFAULT_AMPLITUDE = {"position": 1.0, "velocity": 1.0, "attitude": 10.0, "rate": 90.0}
DEFAULT_YAW_AMPLITUDE_DEG = 30.0
WINDOW_S = {"position": 6.0, "velocity": 3.0, "attitude": 1.0, "rate": 0.3}
YAW_WINDOW_S = 4.0
HOVER_M = (0.0, 0.0, 2.0)
STEP_TIME_S = 0.2
# Objectives of `tune auto` and the gains each searches by default.
AUTO_KEYS = {
    "position": ("controller.position.xy_p", "controller.velocity.xy_p", "controller.velocity.xy_i"),
    "velocity": ("controller.velocity.xy_p", "controller.velocity.xy_i", "controller.velocity.xy_d"),
    "attitude": ("controller.attitude.roll_p", "controller.rate.roll_p", "controller.rate.roll_d"),
    "rate": ("controller.rate.roll_p", "controller.rate.roll_i", "controller.rate.roll_d"),
    "track": ("controller.position.xy_p", "controller.velocity.xy_p", "controller.velocity.xy_i",
              "controller.velocity.xy_d"),
}


class TuneError(ValueError):
    input_error = True


@dataclass
class StepResult:
    loop: str
    axis: str
    unit: str
    t_s: np.ndarray
    setpoint: np.ndarray
    response: np.ndarray
    altitude_m: np.ndarray
    metrics: object  # controller.tuning.StepMetrics


@dataclass
class TrackResult:
    path: str
    t_s: np.ndarray
    reference_m: np.ndarray
    flown_m: np.ndarray
    metrics: object  # controller.tuning.TrackingMetrics
    wall_time_s: float


def _flight(gains):
    from sim.flight import Flight
    from sim.vehicle import load_scene

    model, data = load_scene()
    flight = Flight.build(model, data, gains=gains)
    return flight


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


def step_response(loop: str, axis: str, amplitude: float | None = None, gains=None,
                  window_s: float | None = None) -> StepResult:
    """Hover at 2 m, step one loop's setpoint on one axis, record the true response every physics step.

    Units: position m (yaw deg), velocity m/s, attitude deg, rate deg/s.
    position/yaw steps go through the whole cascade (raw reference step, no
    feed-forward); lower loops get their setpoint injected with the loops
    above them bypassed.
    """
    import numpy as np

    from controller.trajectory import Hold, Step
    from controller.tuning import step_metrics

    if loop not in LOOPS:
        raise TuneError(f"--loop must be one of {', '.join(LOOPS)}, got {loop!r}")
    if axis not in AXES[loop]:
        raise TuneError(f"--axis for loop {loop} must be one of {', '.join(AXES[loop])}, got {axis!r}")
    yaw_axis = axis == "yaw" and loop in ("position", "attitude")
    amp = float(amplitude) if amplitude is not None else (
        DEFAULT_YAW_AMPLITUDE_DEG if yaw_axis else DEFAULT_AMPLITUDE[loop])
    if not math.isfinite(amp) or amp == 0.0:
        raise TuneError(f"--amplitude must be a non-zero number, got {amplitude}")
    window = window_s if window_s is not None else (YAW_WINDOW_S if yaw_axis else WINDOW_S[loop])

    flight = _flight(gains)
    data, vehicle, cascade = flight.data, flight.vehicle, flight.cascade
    hover = np.array(HOVER_M)
    vehicle.place(data, hover)
    flight.arm()
    flight.set_reference(Hold(hover, 0.0))
    body = vehicle.body_id
    gyro = flight.model.sensor("gyro").adr[0]
    k_axis = {"x": 0, "y": 1, "z": 2, "roll": 0, "pitch": 1, "yaw": 2}[axis]
    hover_thrust = vehicle.airframe.hover_thrust_n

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
    t = np.empty(n)
    y = np.empty(n)
    z = np.empty(n)
    for i in range(n):
        stepped = flight.t >= STEP_TIME_S
        if stepped and not (loop == "position" or yaw_axis):
            if loop == "velocity":
                v = [0.0, 0.0, 0.0]
                v[k_axis] = amp
                cascade.velocity_override = tuple(v)
            elif loop == "attitude":
                angles = [0.0, 0.0, 0.0]
                angles[k_axis] = math.radians(amp)
                tilt = math.cos(angles[0]) * math.cos(angles[1])
                cascade.attitude_override = (_quat_from_euler(*angles), hover_thrust / tilt)
            else:
                r = [0.0, 0.0, 0.0]
                r[k_axis] = math.radians(amp)
                cascade.rate_override = tuple(r)
                cascade.attitude_override = (tuple(data.xquat[body]), hover_thrust)
        flight.step_physics()
        t[i] = flight.t
        y[i] = measure()
        z[i] = data.xipos[body, 2]
    setpoint = np.where(t >= STEP_TIME_S, target, initial)
    # A vertical step's own motion is not altitude loss: only going below the lower setpoint is.
    floor = min(initial, target) if (loop, axis) == ("position", "z") else None
    metrics = step_metrics(t, y, initial, target, STEP_TIME_S, altitude_m=z, altitude_floor_m=floor)
    return StepResult(loop, axis, unit, t, setpoint, y, z, metrics)


def make_path(path: str, speed_mps: float | None):
    """The test paths: figure8 (x = 5 sin wt, y = 2.5 sin 2wt, z = 2, w = 0.42 rad/s by default) or circle."""
    from controller.trajectory import Circle, Figure8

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


def track(path: str = "figure8", speed_mps: float | None = None, gains=None, periods: float = 1.0) -> TrackResult:
    """Fly one period (by default) of the path from its initial state; error of the true position."""
    import time

    import numpy as np

    from controller.tuning import tracking_metrics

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


# --- command line -------------------------------------------------------------
def register(subparsers) -> None:
    parser = subparsers.add_parser("tune", help="controller step responses, path tracking and gain search",
                                   description=__doc__)
    sub = parser.add_subparsers(dest="tune_command", required=True, metavar="{step,track,auto}")

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--set", action="append", default=[], metavar="controller.LOOP.GAIN=VALUE",
                       help="override a gain (repeatable)")
        p.add_argument("--gains", metavar="TOML", help="gains file (default: controller/gains.toml)")
        p.add_argument("--json", action="store_true", help="print one JSON object")
        p.add_argument("--plot", metavar="PNG", help="write a plot")

    step = sub.add_parser("step", help="step response of one loop on one axis",
                          description="Hover at 2 m in models/scene_flat.xml, step one loop's setpoint, print rise "
                                      "time (10-90%), overshoot, 2% settling, steady-state error, altitude loss.")
    step.add_argument("--loop", choices=LOOPS, default="position", help="loop to step (default: position)")
    step.add_argument("--axis", default=None, help="x|y|z|yaw (position), x|y|z (velocity), roll|pitch|yaw (attitude, rate)")
    step.add_argument("--amplitude", type=float, default=None,
                      help="step size: m (position; yaw in deg), m/s (velocity), deg (attitude), deg/s (rate)")
    common(step)
    step.set_defaults(handler=_cmd_step)

    trk = sub.add_parser("track", help="RMS and max tracking error on a figure-8 or circle",
                         description="Fly one period of the path from its initial state: figure8 is x = 5 sin wt, "
                                     "y = 2.5 sin 2wt, z = 2 m, w = 0.42 rad/s (2.97 m/s peak).")
    trk.add_argument("--path", choices=("figure8", "circle"), default="figure8")
    trk.add_argument("--speed", type=float, default=None, help="peak speed m/s (default: figure-8 w = 0.42 rad/s, circle 2 m/s)")
    trk.add_argument("--periods", type=float, default=1.0, help="periods of the path to fly")
    common(trk)
    trk.set_defaults(handler=_cmd_track)

    auto = sub.add_parser("auto", help="search gains (scipy Nelder-Mead on the real simulation) and write a gains TOML")
    auto.add_argument("--loop", choices=(*LOOPS, "track"), default="position",
                      help="objective: a step response of this loop, or 'track' (figure-8 RMS)")
    auto.add_argument("--axis", default=None, help="axis of the step objective (default x or roll)")
    auto.add_argument("--keys", nargs="+", default=None, help="gains to search (default depends on --loop)")
    auto.add_argument("--evaluations", type=int, default=30, help="simulation budget")
    auto.add_argument("--out", default="tuned_gains.toml", help="gains TOML to write")
    common(auto)
    auto.set_defaults(handler=_cmd_auto)


def _gains(args, extra: dict | None = None):
    from controller.gains import load_gains, parse_assignments

    overrides = parse_assignments(args.set)
    overrides.update(extra or {})
    return load_gains(args.gains, overrides)


def _default_axis(loop: str, axis: str | None) -> str:
    return axis if axis is not None else AXES[loop][0]


def _cmd_step(args) -> int:
    from controller.tuning import plot_step

    gains = _gains(args)
    axis = _default_axis(args.loop, args.axis)
    res = step_response(args.loop, axis, args.amplitude, gains)
    out = {"loop": res.loop, "axis": res.axis, "unit": res.unit, "amplitude": float(res.setpoint[-1] - res.setpoint[0]),
           **res.metrics.to_dict()}
    if args.plot:
        plot_step(args.plot, res.t_s, res.setpoint, res.response, f"{res.loop} {res.axis}", res.unit, res.metrics,
                  res.altitude_m)
        out["plot"] = args.plot
    _print(out, args.json, _step_text(out))
    return 0


def _step_text(o: dict) -> str:
    def f(v, fmt):
        return "n/a" if v is None else format(v, fmt)
    return (f"{o['loop']} step, axis {o['axis']}, {o['amplitude']:g} {o['unit']}:\n"
            f"  rise time (10-90%)   {f(o['rise_time_s'], '.3f')} s\n"
            f"  overshoot            {f(o['overshoot_pct'], '.2f')} %\n"
            f"  settling time (2%)   {f(o['settling_time_s'], '.3f')} s\n"
            f"  steady-state error   {f(o['steady_state_error'], '.4g')} {o['unit']}\n"
            f"  max altitude loss    {f(o['max_altitude_loss_m'], '.4f')} m")


def _cmd_track(args) -> int:
    import numpy as np

    from controller.tuning import plot_track

    if not (math.isfinite(args.periods) and args.periods > 0):
        raise TuneError(f"--periods must be positive, got {args.periods}")
    res = track(args.path, args.speed, _gains(args), args.periods)
    m = res.metrics
    speed = float(np.max(np.linalg.norm(np.diff(res.reference_m, axis=0), axis=1)) / np.diff(res.t_s).mean())
    out = {"path": res.path, "rms_error_m": m.rms_error_m, "max_error_m": m.max_error_m, "duration_s": m.duration_s,
           "peak_speed_mps": speed, "realtime_factor": m.duration_s / res.wall_time_s}
    if args.plot:
        plot_track(args.plot, res.reference_m, res.flown_m, m, res.path)
        out["plot"] = args.plot
    _print(out, args.json, f"{res.path}: RMS error {m.rms_error_m:.4f} m, max {m.max_error_m:.4f} m over "
                           f"{m.duration_s:.1f} s (peak speed {speed:.2f} m/s, {out['realtime_factor']:.0f}x real time)")
    return 0


def _objective(loop: str, axis: str | None, base_overrides: dict, args):
    """Cost of a gain set: step -> 2% settling + overshoot penalty; track -> figure-8 RMS."""
    from controller.gains import GainsError

    def cost(values: dict[str, float]) -> tuple[float, dict]:
        try:
            gains = _gains(args, {**base_overrides, **values})
        except GainsError:
            return 1e9, {}
        if loop == "track":
            m = track("figure8", None, gains).metrics
            return m.rms_error_m, m.to_dict()
        m = step_response(loop, _default_axis(loop, axis), None, gains).metrics
        settling = m.settling_time_s if math.isfinite(m.settling_time_s) else 2.0 * WINDOW_S[loop]
        rise = m.rise_time_s if math.isfinite(m.rise_time_s) else WINDOW_S[loop]
        # Settling dominates; overshoot beyond 5 % and slow rise are penalised.
        return settling + 0.1 * rise + 0.2 * max(0.0, m.overshoot_pct - 5.0), m.to_dict()

    return cost


def _check_writable(path_text: str) -> None:
    from pathlib import Path

    path = Path(path_text)
    if path.is_dir():
        raise TuneError(f"--out {path}: is a folder; give the gains file to write")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise TuneError(f"--out {path}: cannot create its folder ({exc.strerror})") from None


def _cmd_auto(args) -> int:
    from controller.gains import GainsError, load_specs, parse_assignments, write_gains
    from controller.tuning import search_gains

    if args.evaluations < 2:
        raise TuneError("--evaluations must be at least 2")
    _check_writable(args.out)  # now, not after minutes of search
    specs = load_specs(args.gains)
    keys = tuple(args.keys) if args.keys else AUTO_KEYS[args.loop]
    for k in keys:
        if k not in specs:
            raise GainsError(f"unknown gain {k}")
    base = _gains(args)
    start = {k: base.flat()[k] for k in keys}
    cost = _objective(args.loop, args.axis, parse_assignments(args.set), args)
    details: dict = {}

    def scalar(values):
        c, m = cost(values)
        details[tuple(sorted(values.items()))] = m
        print(f"  eval {len(details):3d}: cost {c:.4f}  " + " ".join(f"{k.split('controller.')[1]}={v:.3g}"
                                                                      for k, v in values.items()), file=sys.stderr)
        return c

    result = search_gains(scalar, specs, keys, start, args.evaluations)
    before = details.get(tuple(sorted(result.start.items())), {})
    after = details.get(tuple(sorted(result.best.items())), before)
    tuned = _gains(args, result.best)
    write_gains(args.out, tuned, specs,
                header=f"written by `landsite tune auto --loop {args.loop}`: cost {result.start_cost:.4f} -> "
                       f"{result.best_cost:.4f} in {result.evaluations} simulations")
    out = {"loop": args.loop, "keys": list(keys), "evaluations": result.evaluations, "cost_before": result.start_cost,
           "cost_after": result.best_cost, "gains_before": result.start, "gains_after": result.best,
           "metrics_before": before, "metrics_after": after, "out": args.out}
    text = [f"tune auto ({args.loop}): cost {result.start_cost:.4f} -> {result.best_cost:.4f} "
            f"in {result.evaluations} simulations; wrote {args.out}"]
    for k in keys:
        text.append(f"  {k:34s} {result.start[k]:8.4g} -> {result.best[k]:8.4g}")
    for name in after:
        text.append(f"  {name:34s} {_fmt(before.get(name))} -> {_fmt(after.get(name))}")
    _print(out, args.json, "\n".join(text))
    return 0


def _fmt(v) -> str:
    return "     n/a" if v is None else f"{v:8.4g}"


def _print(obj: dict, as_json: bool, text: str) -> None:
    print(json.dumps(obj) if as_json else text)
