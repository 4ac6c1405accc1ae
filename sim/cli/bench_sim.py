"""`landsite bench sim`: closed-loop simulation speed beside bare `mj_step` of the same model.

Measured in one run on `models/scene_flat.xml`: hovering (hold) and cruising
(a minimum-jerk square at cruise speed) with the full multi-rate cascade,
then the bare physics: one Python `mj_step` call per step (what the closed
loop does) and one batched `mj_step(nstep=N)` call. Each figure is the best
of `--repeat` interleaved rounds, since the machine may be shared.
"""
from __future__ import annotations

import json
import sys


def register(subparsers) -> None:
    parser = subparsers.add_parser("sim", help="closed-loop realtime factor vs bare mj_step", description=__doc__)
    parser.add_argument("--sim-time", type=float, default=10.0, help="simulated seconds per measurement (default %(default)s)")
    parser.add_argument("--repeat", type=int, default=10, help="rounds of measurements, the best of each is reported (default %(default)s)")
    parser.add_argument("--cruise-speed", type=float, default=5.0, help="cruise speed m/s (default %(default)s)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(handler=_run)


def _run(args) -> int:
    from sim.physics.bench import TARGET_REALTIME_FACTOR, bench_closed_loop

    out = bench_closed_loop(args.sim_time, args.repeat, args.cruise_speed,
                            progress=lambda line: print(line, file=sys.stderr))
    if args.json:
        print(json.dumps(out))
    else:
        dt = out["physics_dt_s"]
        closed = out["closed_loop_realtime_factor"]
        print(f"closed loop (full cascade): hover {out['hover_realtime_factor']:.0f}x, cruise "
              f"{out['cruise_realtime_factor']:.0f}x real time "
              f"({out['closed_loop_us_per_step']:.1f} us per {dt * 1e3:g} ms step)")
        print(f"bare mj_step, same model:   {out['bare_step_realtime_factor']:.0f}x per-step calls "
              f"({out['bare_step_us_per_step']:.1f} us/step), {out['bare_step_batched_realtime_factor']:.0f}x batched")
        print(f"closed loop / bare mj_step: {out['ratio_to_bare_step']:.2f}   (target >= {TARGET_REALTIME_FACTOR:.0f}x real time: "
              f"{'met' if closed >= TARGET_REALTIME_FACTOR else 'NOT met'})")
    return 0
