"""`landsite tune step|track|auto|sweep`: real MuJoCo step responses, path tracking, gain search, frequency response.

Thin: the experiments live in `sim/experiments/tuning.py` (closed-loop MuJoCo runs), the metrics, checks,
search and plots in `controller/tuning.py`; this module parses and prints.
"""
from __future__ import annotations

import argparse
import json
import sys

from controller.gains import LOOPS
from sim.cli.argtypes import DefaultsFormatter, non_negative_int

DEFAULT_AXIS = {"position": "x", "velocity": "x", "attitude": "roll", "rate": "roll"}


def register(subparsers) -> None:
    parser = subparsers.add_parser("tune", help="controller step responses, path tracking, gain search, Bode sweeps",
                                   description=__doc__)
    sub = parser.add_subparsers(dest="tune_command", required=True, metavar="{step,track,auto,sweep}")
    fmt = DefaultsFormatter

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--set", action="append", default=[], metavar="controller.LOOP.GAIN=VALUE",
                       help="override a gain (repeatable)")
        p.add_argument("--gains", metavar="TOML", default=None, help="gains file (default: controller/gains.toml)")
        p.add_argument("--json", action="store_true", help="print one JSON object")
        p.add_argument("--plot", metavar="PNG", default=None, help="write a plot")

    step = sub.add_parser("step", help="step response of one loop on one axis", formatter_class=fmt,
                          description="Hover at 2 m in models/scene_flat.xml, step one loop's setpoint, print rise "
                                      "time (10-90%), overshoot, 2% settling, steady-state error (only if settled) "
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
    step.add_argument("--allow-infeasible", action="store_true",
                      help="step beyond a velocity, tilt or rate limit anyway (the response shows the saturation)")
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
                    "(2% settling + 0.1 rise + 0.2 per % overshoot above 5%; unsettled: 2x window + window x "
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
    auto.add_argument("--seed", type=non_negative_int, default=0, help="seed of the Sobol restarts")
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


# --- step -----------------------------------------------------------------------
def _compare_sets(args) -> list[tuple[str, dict, str | None]]:
    """(label, overrides, gains file) for each --compare file and --compare-set group."""
    from controller.gains import parse_assignments
    from sim.experiments.tuning import TuneError

    sets = [(path, {}, path) for path in args.compare]
    for group in args.compare_set:
        items = [item for item in group.split(",") if item.strip()]
        if not items:
            raise TuneError(f"--compare-set expects KEY=VALUE[,KEY=VALUE...], got {group!r}")
        sets.append((group, parse_assignments(items), None))
    return sets


def _cmd_step(args) -> int:
    from sim.experiments.tuning import check_step, check_window, tune_step

    check_window(args.window)
    axis = _axis(args.loop, args.axis)
    gains = _gains(args)
    check_step(args.loop, axis, args.amplitude, gains, args.allow_infeasible)
    comparisons = [(label, _gains(args, extra, path)) for label, extra, path in _compare_sets(args)]
    out, runs = tune_step(args.loop, axis, args.amplitude, gains, args.window, comparisons, args.plot)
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
    from sim.experiments.tuning import check_periods, check_track, tune_track

    check_periods(args.periods)
    gains = _gains(args)
    demand, findings = check_track(args.path, args.speed, args.periods, gains, args.allow_infeasible)
    for f in findings:
        print(f"landsite: warning: --path {args.path}: {f.message()}", file=sys.stderr)
    out, res = tune_track(args.path, args.speed, args.periods, gains, demand, findings, args.plot)
    m = res.metrics
    _print(out, args.json, f"{res.path}: RMS error {m.rms_error_m:.4f} m, max {m.max_error_m:.4f} m over "
                           f"{m.duration_s:.1f} s (peak speed {out['peak_speed_mps']:.2f} m/s, tilt "
                           f"{demand.tilt_deg:.1f} deg asked, {out['realtime_factor']:.0f}x real time)")
    return 0


# --- auto -----------------------------------------------------------------------
def _cmd_auto(args) -> int:
    from controller.gains import parse_assignments
    from sim.experiments.tuning import check_auto, tune_auto

    axis, keys, specs = check_auto(args.loop, args.axis, args.keys, args.evaluations, args.window, args.gains,
                                   args.out, DEFAULT_AXIS.get(args.loop, ""))
    base = _gains(args)
    base_overrides = parse_assignments(args.set)

    def log(count: int, cost: float, values: dict) -> None:
        print(f"  eval {count:3d}: cost {cost:.4f}  " + " ".join(f"{k.split('controller.')[1]}={v:.4g}"
                                                               for k, v in values.items()), file=sys.stderr)

    found = tune_auto(args.loop, axis, keys, specs, base, lambda values: _gains(args, {**base_overrides, **values}),
                      args.evaluations, args.window, args.seed, args.out, args.plot, log)
    result, before, after, changed = found.result, found.before, found.after, found.changed
    what = args.loop if args.loop == "track" else f"{args.loop} {axis}"
    for s in found.ignored:
        print(f"landsite: warning: {s.message()}: {s.key} does not act on the {what} objective; left out of the "
              f"search", file=sys.stderr)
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
    _print(found.out, args.json, "\n".join(text))
    return 0


# --- sweep ----------------------------------------------------------------------
def _cmd_sweep(args) -> int:
    from sim.experiments.tuning import tune_sweep

    axis = _axis(args.loop, args.axis)
    out, res = tune_sweep(args.loop, axis, _gains(args), args.lines, args.periods,
                          tuple(args.band) if args.band else None, args.plot)
    fig = res.figures.to_dict()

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


def _fmt(v) -> str:
    return "     n/a" if v is None else f"{v:8.4g}"


def _print(obj: dict, as_json: bool, text: str) -> None:
    print(json.dumps(obj) if as_json else text)
