"""`landsite tune step|track|auto|sweep`: real MuJoCo step responses, path tracking, gain search, frequency response.

Thin: the experiments live in `sim/tuning.py` (closed-loop MuJoCo runs), the
metrics, checks, search and plots in `controller/tuning.py`; this module
parses, prints and writes.
"""
from __future__ import annotations

import argparse
import json
import math
import sys

# Re-exported: the experiment functions and names scripts and tests import from here.
from sim.experiments.tuning import AXES, LOOPS, TuneError, step_response, track  # noqa: F401

DEFAULT_AXIS = {"position": "x", "velocity": "x", "attitude": "roll", "rate": "roll"}


def register(subparsers) -> None:
    parser = subparsers.add_parser("tune", help="controller step responses, path tracking, gain search, Bode sweeps",
                                   description=__doc__)
    sub = parser.add_subparsers(dest="tune_command", required=True, metavar="{step,track,auto,sweep}")
    fmt = argparse.ArgumentDefaultsHelpFormatter

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--set", action="append", default=[], metavar="controller.LOOP.GAIN=VALUE",
                       help="override a gain (repeatable)")
        p.add_argument("--gains", metavar="TOML", default=None, help="gains file (default: controller/gains.toml)")
        p.add_argument("--json", action="store_true", help="print one JSON object")
        p.add_argument("--plot", metavar="PNG", default=None, help="write a plot")

    step = sub.add_parser("step", help="step response of one loop on one axis", formatter_class=fmt,
                          description="Hover at 2 m in models/scene_flat.xml, step one loop's setpoint, print rise "
                                      "time (10-90%%), overshoot, 2%% settling, steady-state error (only if settled) "
                                      "and the altitude change. --compare / --compare-set overlay other gain sets.")
    step.add_argument("--loop", choices=LOOPS, default="position", help="loop to step")
    step.add_argument("--axis", default=None,
                      help="x|y|z|yaw (position), x|y|z (velocity), roll|pitch|yaw (attitude, rate); default x or roll")
    step.add_argument("--amplitude", type=float, default=None,
                      help="step size: m (position; yaw in deg, default 30), m/s (velocity, default 1), "
                           "deg (attitude, default 10), deg/s (rate, default 90)")
    step.add_argument("--window", type=float, default=None, metavar="S",
                      help="seconds measured after the step (default: 8x the loop's time constants, see docs)")
    step.add_argument("--compare", nargs="+", default=[], metavar="FILE.toml",
                      help="gains files to overlay on the same step (each on top of --gains/--set)")
    step.add_argument("--compare-set", action="append", default=[], metavar="KEY=V[,KEY=V...]",
                      help="a gain set to overlay, as comma-separated overrides on top of --gains/--set (repeatable)")
    common(step)
    step.set_defaults(handler=_cmd_step)

    trk = sub.add_parser("track", help="RMS and max tracking error on a figure-8 or circle", formatter_class=fmt,
                         description="Check the path's speed, acceleration and tilt against the gains' and vehicle's "
                                     "limits, then fly it from its initial state: figure8 is x = 5 sin wt, "
                                     "y = 2.5 sin 2wt, z = 2 m, w = 0.42 rad/s (2.97 m/s peak); circle r = 3 m.")
    trk.add_argument("--path", choices=("figure8", "circle"), default="figure8", help="path to fly")
    trk.add_argument("--speed", type=float, default=None,
                     help="peak speed m/s (default: figure-8 w = 0.42 rad/s, circle 2 m/s)")
    trk.add_argument("--periods", type=float, default=1.0, help="periods of the path to fly")
    trk.add_argument("--allow-infeasible", action="store_true",
                     help="fly a path that exceeds a limit anyway (warns instead of exit 2)")
    common(trk)
    trk.set_defaults(handler=_cmd_track)

    auto = sub.add_parser(
        "auto", formatter_class=fmt,
        help="search the gains of one loop and axis on the real simulation and write a gains TOML",
        description="Search the gains of the loop and axis asked for (--keys overrides) to minimise a step cost "
                    "(2%% settling + 0.1 rise + 0.2 per %% overshoot above 5%%; unsettled: 2x window + window x "
                    "final error / step) or, with --loop track, the figure-8 RMS. Each gain is probed once; one "
                    "that does not change the cost is left out with a warning (an error if none acts). Then "
                    "bounded Nelder-Mead within the ranges of controller/gains.toml, and Sobol-sampled restarts "
                    "while budget remains. Reports and writes the best evaluation.")
    auto.add_argument("--loop", choices=(*LOOPS, "track"), default="position",
                      help="objective: a step response of this loop, or 'track' (figure-8 RMS)")
    auto.add_argument("--axis", default=None, help="axis of the step objective (default x or roll; not with track)")
    auto.add_argument("--keys", nargs="+", default=None, metavar="KEY",
                      help="gains to search (default: the loop and axis's own, see docs/controller.md)")
    auto.add_argument("--evaluations", type=int, default=30, help="simulation budget, probes included")
    auto.add_argument("--window", type=float, default=None, metavar="S",
                      help="step window, fixed for the whole search (default: sized to the starting gains)")
    auto.add_argument("--seed", type=int, default=0, help="seed of the Sobol restarts")
    auto.add_argument("--out", default="tuned_gains.toml", help="gains TOML to write")
    common(auto)
    auto.set_defaults(handler=_cmd_auto)

    swp = sub.add_parser(
        "sweep", formatter_class=fmt,
        help="closed- and open-loop frequency response of one loop (multisine injection): bandwidth, margins",
        description="Inject a Schroeder multisine (1) on the loop's setpoint -> closed loop T, bandwidth (-3 dB); "
                    "(2) as a force/torque disturbance at the body with the setpoint held -> open loop "
                    "L = -C/(C+D) broken at the plant input, crossover, phase and gain margins. Real MuJoCo "
                    "closed loop, one settling period plus --periods measured periods of 1/F_MIN each.")
    swp.add_argument("--loop", choices=LOOPS, default="rate", help="loop to sweep")
    swp.add_argument("--axis", default=None, help="x|y|z (position, velocity), roll|pitch|yaw (attitude, rate)")
    swp.add_argument("--lines", type=int, default=24, help="number of log-spaced frequency lines (about)")
    swp.add_argument("--periods", type=int, default=2, help="measured periods of the multisine")
    swp.add_argument("--band", type=float, nargs=2, default=None, metavar=("F_MIN", "F_MAX"),
                     help="frequency band in Hz (default per loop: position 0.03-5, velocity 0.1-15, "
                          "attitude 0.3-40, rate 0.5-80)")
    common(swp)
    swp.set_defaults(handler=_cmd_sweep)


def _gains(args, extra: dict | None = None, gains_file: str | None = None):
    from controller.gains import load_gains, parse_assignments

    overrides = parse_assignments(args.set)
    overrides.update(extra or {})
    return load_gains(gains_file or args.gains, overrides)


def _axis(loop: str, axis: str | None) -> str:
    return axis if axis is not None else DEFAULT_AXIS[loop]


def _check_window(window: float | None) -> None:
    if window is not None and not (math.isfinite(window) and window > 0):
        raise TuneError(f"--window must be a positive number of seconds, got {window}")


# --- step -----------------------------------------------------------------------
def _step_out(res) -> dict:
    return {"loop": res.loop, "axis": res.axis, "unit": res.unit,
            "amplitude": float(res.setpoint[-1] - res.setpoint[0]), **res.metrics.to_dict()}


def _compare_sets(args) -> list[tuple[str, dict, str | None]]:
    """(label, overrides, gains file) for each --compare file and --compare-set group."""
    from controller.gains import parse_assignments

    sets = [(path, {}, path) for path in args.compare]
    for group in args.compare_set:
        items = [item for item in group.split(",") if item.strip()]
        if not items:
            raise TuneError(f"--compare-set expects KEY=VALUE[,KEY=VALUE...], got {group!r}")
        sets.append((group, parse_assignments(items), None))
    return sets


def _cmd_step(args) -> int:
    from controller.tuning import StepTrace, plot_steps

    _check_window(args.window)
    axis = _axis(args.loop, args.axis)
    gains = _gains(args)
    comparisons = [(label, _gains(args, extra, path)) for label, extra, path in _compare_sets(args)]
    res = step_response(args.loop, axis, args.amplitude, gains, args.window)
    window = res.metrics.window_s  # every compared set is measured over the same span
    out = _step_out(res)
    runs = [("base", res)] + [(label, step_response(args.loop, axis, args.amplitude, g, window))
                              for label, g in comparisons]
    if comparisons:
        out["compare"] = [{"label": label, **r.metrics.to_dict()} for label, r in runs[1:]]
    if args.plot:
        traces = [StepTrace(label, r.t_s, r.setpoint, r.response, r.altitude_m, r.metrics) for label, r in runs]
        plot_steps(args.plot, traces, f"{res.loop} {res.axis}", res.unit,
                   title=None if not comparisons else f"{res.loop} {res.axis} step, {len(runs)} gain sets")
        out["plot"] = args.plot
    text = [_step_text(out)]
    for label, r in runs[1:]:
        text.append(f"  vs {label}: " + _step_line(r.metrics, r.unit))
    _print(out, args.json, "\n".join(text))
    return 0


def _step_line(m, unit: str) -> str:
    from controller.tuning import describe_step

    return describe_step(m, unit)


def _step_text(o: dict) -> str:
    def f(v, fmt):
        return "n/a" if v is None else format(v, fmt)

    if o["settled"]:
        settle = (f"  settling time (2%)   {f(o['settling_time_s'], '.3f')} s\n"
                  f"  steady-state error   {f(o['steady_state_error'], '.4g')} {o['unit']}\n")
    else:
        settle = (f"  settling time (2%)   not settled in the {o['window_s']:.3g} s window "
                  f"(final error {o['final_error']:+.4g} {o['unit']}; try --window)\n"
                  f"  steady-state error   none (not settled)\n")
    rise = f"{o['rise_time_s']:.3f} s" if o["rise_time_s"] is not None else "never reaches 90 %"
    return (f"{o['loop']} step, axis {o['axis']}, {o['amplitude']:g} {o['unit']}, window {o['window_s']:.3g} s:\n"
            f"  rise time (10-90%)   {rise}\n"
            f"  overshoot            {f(o['overshoot_pct'], '.2f')} %\n"
            + settle +
            f"  altitude change      {o['max_altitude_change_m']:+.4f} m (max loss {o['max_altitude_loss_m']:.4f} m, "
            f"max rise {o['max_altitude_rise_m']:.4f} m)")


# --- track ----------------------------------------------------------------------
def _cmd_track(args) -> int:
    import numpy as np

    from controller.tuning import plot_track
    from sim.experiments.tuning import make_path, path_feasibility

    if not (math.isfinite(args.periods) and args.periods > 0):
        raise TuneError(f"--periods must be positive, got {args.periods}")
    gains = _gains(args)
    reference = make_path(args.path, args.speed)
    demand, findings = path_feasibility(reference, args.periods * reference.period_s(), gains)
    infeasible = [f for f in findings if not f.feasible]
    if infeasible and not args.allow_infeasible:
        raise TuneError(f"--path {args.path}" + (f" --speed {args.speed:g}" if args.speed else "") + ": cannot be "
                        "flown: " + "; ".join(f.message() for f in infeasible) + " (--allow-infeasible flies it anyway)")
    for f in findings:
        print(f"landsite: warning: --path {args.path}: {f.message()}", file=sys.stderr)
    res = track(args.path, args.speed, gains, args.periods)
    m = res.metrics
    speed = float(np.max(np.linalg.norm(np.diff(res.reference_m, axis=0), axis=1)) / np.diff(res.t_s).mean())
    out = {"path": res.path, "rms_error_m": m.rms_error_m, "max_error_m": m.max_error_m, "duration_s": m.duration_s,
           "peak_speed_mps": speed, "realtime_factor": m.duration_s / res.wall_time_s,
           "demand": demand.to_dict(), "feasible": not infeasible, "feasibility": [f.to_dict() for f in findings]}
    if args.plot:
        plot_track(args.plot, res.reference_m, res.flown_m, m, res.path)
        out["plot"] = args.plot
    _print(out, args.json, f"{res.path}: RMS error {m.rms_error_m:.4f} m, max {m.max_error_m:.4f} m over "
                           f"{m.duration_s:.1f} s (peak speed {speed:.2f} m/s, tilt {demand.tilt_deg:.1f} deg asked, "
                           f"{out['realtime_factor']:.0f}x real time)")
    return 0


# --- auto -----------------------------------------------------------------------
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
    from sim.experiments.tuning import auto_keys, default_window_s, make_objective

    _check_window(args.window)
    if args.loop == "track":
        if args.axis not in (None, "figure8"):
            raise TuneError(f"--axis {args.axis}: --loop track has no axis (it flies the figure-8)")
        axis = "figure8"
    else:
        axis = _axis(args.loop, args.axis)
    keys = tuple(args.keys) if args.keys else auto_keys(args.loop, axis)
    specs = load_specs(args.gains)
    for k in keys:
        if k not in specs:
            raise GainsError(f"--keys: unknown gain {k} (known gains are listed in controller/gains.toml)")
    if len(set(keys)) != len(keys):
        raise TuneError(f"--keys: a gain is listed twice: {' '.join(keys)}")
    if args.evaluations < len(keys) + 2:
        raise TuneError(f"--evaluations must be at least {len(keys) + 2} for {len(keys)} gains (the start, one probe "
                        f"per gain, one search step), got {args.evaluations}")
    _check_writable(args.out)  # now, not after minutes of search
    base = _gains(args)
    start = {k: base.flat()[k] for k in keys}
    window = None if args.loop == "track" else (args.window or default_window_s(args.loop, axis, base))
    base_overrides = parse_assignments(args.set)
    cost = make_objective(args.loop, axis, lambda values: _gains(args, {**base_overrides, **values}), window)
    count = [0]

    def logged(values):
        c, m = cost(values)
        count[0] += 1
        print(f"  eval {count[0]:3d}: cost {c:.4f}  " + " ".join(f"{k.split('controller.')[1]}={v:.4g}"
                                                                 for k, v in values.items()), file=sys.stderr)
        return c, m

    result = search_gains(logged, specs, keys, start, args.evaluations, seed=args.seed)
    ignored = [s for s in result.sensitivity if not s.active]
    what = args.loop if args.loop == "track" else f"{args.loop} {axis}"
    for s in ignored:
        print(f"landsite: warning: {s.message()}: {s.key} does not act on the {what} objective; left out of the "
              f"search", file=sys.stderr)
    before = dict(result.history[0].metrics)
    after = dict(result.history[result.best_index].metrics)
    tuned = _gains(args, result.best)
    changed = {k: (result.start[k], result.best[k]) for k in keys if result.best[k] != result.start[k]}
    write_gains(args.out, tuned, specs,
                header=f"written by `landsite tune auto --loop {args.loop}"
                       + ("" if args.loop == "track" else f" --axis {axis}") + f"`: cost {result.start_cost:.4f} -> "
                       f"{result.best_cost:.4f} (evaluation {result.best_index + 1} of {result.evaluations}); "
                       f"changed: {', '.join(changed) or 'none'}")
    out = {"loop": args.loop, "axis": None if args.loop == "track" else axis, "keys": list(keys),
           "searched": list(result.searched), "ignored": [s.key for s in ignored],
           "sensitivity": [{"key": s.key, "start_value": s.start_value, "probe_value": s.probe_value,
                            "start_cost": s.start_cost, "probe_cost": s.probe_cost, "active": s.active}
                           for s in result.sensitivity],
           "evaluations": result.evaluations, "best_evaluation": result.best_index + 1, "restarts": result.restarts,
           "window_s": window, "cost_before": result.start_cost, "cost_after": result.best_cost,
           "gains_before": result.start, "gains_after": result.best, "changed": sorted(changed),
           "metrics_before": before, "metrics_after": after, "out": args.out,
           "history": [{"gains": e.gains, "cost": e.cost, "metrics": e.metrics, "phase": e.phase}
                       for e in result.history]}
    if args.plot:
        _plot_auto(args, axis, window, result, tuned, base)
        out["plot"] = args.plot
    text = [f"tune auto ({what}): cost {result.start_cost:.4f} -> {result.best_cost:.4f}, best at evaluation "
            f"{result.best_index + 1} of {result.evaluations} ({result.restarts} restarts); wrote {args.out}"]
    if not changed:
        text.append("  no evaluation beat the starting gains: they are kept")
    for k in keys:
        note = "" if k in result.searched else "   (no effect: not searched)"
        text.append(f"  {k:34s} {result.start[k]:8.4g} -> {result.best[k]:8.4g}{note}")
    for name in after:
        if isinstance(after.get(name), bool) or isinstance(before.get(name), bool):
            text.append(f"  {name:34s} {str(before.get(name)):>8s} -> {str(after.get(name)):>8s}")
        else:
            text.append(f"  {name:34s} {_fmt(before.get(name))} -> {_fmt(after.get(name))}")
    _print(out, args.json, "\n".join(text))
    return 0


def _plot_auto(args, axis, window, result, tuned, base) -> None:
    from controller.tuning import StepTrace, plot_search_steps, plot_search_track

    title = (f"tune auto {args.loop}" + ("" if args.loop == "track" else f" {axis}") +
             f": cost {result.start_cost:.4g} -> {result.best_cost:.4g} (eval {result.best_index + 1})")
    if args.loop == "track":
        a, b = track("figure8", None, base), track("figure8", None, tuned)
        plot_search_track(args.plot, a.reference_m, a.flown_m, b.flown_m, result.history, result.best_index, title)
        return
    a, b = step_response(args.loop, axis, None, base, window), step_response(args.loop, axis, None, tuned, window)
    plot_search_steps(args.plot, StepTrace("before", a.t_s, a.setpoint, a.response, a.altitude_m, a.metrics),
                      StepTrace("after", b.t_s, b.setpoint, b.response, b.altitude_m, b.metrics),
                      f"{a.loop} {a.axis}", a.unit, result.history, result.best_index, title)


# --- sweep ----------------------------------------------------------------------
def _cmd_sweep(args) -> int:
    from controller.tuning import plot_bode
    from sim.experiments.tuning import sweep

    axis = _axis(args.loop, args.axis)
    res = sweep(args.loop, axis, _gains(args), args.lines, args.periods, tuple(args.band) if args.band else None)
    fig = res.figures.to_dict()
    out = {"loop": res.loop, "axis": res.axis, "unit": res.unit, **fig,
           "open_loop_break_point": res.break_point, "setpoint_amplitude": res.setpoint_amplitude,
           "disturbance_amplitude": res.disturbance_amplitude, "sim_time_s": res.sim_time_s,
           "wall_time_s": res.wall_time_s,
           "frequencies_hz": res.frequencies_hz.tolist(),
           "closed_loop_gain_db": (20 * _log10_abs(res.closed_loop)).tolist(),
           "closed_loop_phase_deg": _phase_deg(res.closed_loop),
           "open_loop_gain_db": (20 * _log10_abs(res.open_loop)).tolist(),
           "open_loop_phase_deg": _open_phase(res.open_loop)}
    if args.plot:
        plot_bode(args.plot, res.frequencies_hz, res.closed_loop, res.open_loop, res.figures,
                  f"{res.loop} {res.axis}: open loop broken at the {res.break_point.split(';')[0]}")
        out["plot"] = args.plot

    def f(v, unit, fmt=".3g"):
        return "not within the sweep" if v is None else f"{v:{fmt}} {unit}"

    f_lo, f_hi = res.frequencies_hz[0], res.frequencies_hz[-1]
    text = (f"{res.loop} {res.axis} sweep, {len(res.frequencies_hz)} lines {f_lo:.3g}-{f_hi:.3g} Hz "
            f"({res.sim_time_s:.0f} s simulated in {res.wall_time_s:.1f} s):\n"
            f"  closed-loop bandwidth (-3 dB)   {f(fig['bandwidth_hz'], 'Hz')}\n"
            f"  closed-loop peak                {fig['peak_gain_db']:+.2f} dB\n"
            f"  open-loop crossover             {f(fig['crossover_hz'], 'Hz')}\n"
            f"  phase margin                    {f(fig['phase_margin_deg'], 'deg', '.1f')}\n"
            f"  gain margin                     {f(fig['gain_margin_db'], 'dB', '.1f')}"
            + ("" if fig["phase_crossover_hz"] is None else f" at {fig['phase_crossover_hz']:.3g} Hz") + "\n"
            f"  open loop broken at: {res.break_point}")
    _print(out, args.json, text)
    return 0


def _log10_abs(z):
    import numpy as np

    return np.log10(np.abs(z))


def _phase_deg(z) -> list[float]:
    import numpy as np

    return np.degrees(np.unwrap(np.angle(z))).tolist()


def _open_phase(z) -> list[float]:
    from controller.tuning import open_loop_phase_deg

    return open_loop_phase_deg(z).tolist()


def _fmt(v) -> str:
    return "     n/a" if v is None else f"{v:8.4g}"


def _print(obj: dict, as_json: bool, text: str) -> None:
    print(json.dumps(obj) if as_json else text)
