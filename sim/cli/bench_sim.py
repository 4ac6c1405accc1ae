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
import time

TARGET_REALTIME_FACTOR = 100.0  # the vehicle issue's target for the closed loop

def register(subparsers) -> None:
    parser = subparsers.add_parser("sim", help="closed-loop realtime factor vs bare mj_step", description=__doc__)
    parser.add_argument("--sim-time", type=float, default=10.0, help="simulated seconds per measurement (default %(default)s)")
    parser.add_argument("--repeat", type=int, default=10, help="rounds of measurements, the best of each is reported (default %(default)s)")
    parser.add_argument("--cruise-speed", type=float, default=5.0, help="cruise speed m/s (default %(default)s)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(handler=_run)


class BenchError(ValueError):
    input_error = True


def _run(args) -> int:
    import mujoco
    import numpy as np

    from controller.trajectory import Hold, Limits, MinJerkPath
    from sim.physics.flight import Flight
    from sim.physics.vehicle import load_scene

    if not (args.sim_time > 0 and args.repeat >= 1 and args.cruise_speed > 0):
        raise BenchError("--sim-time and --cruise-speed must be positive, --repeat >= 1")
    model, data = load_scene()
    dt = model.opt.timestep
    n_steps = int(round(args.sim_time / dt))

    def closed_loop(kind: str) -> float:
        mujoco.mj_resetData(model, data)
        flight = Flight.build(model, data)
        start = np.array([0.0, 0.0, 5.0])
        flight.vehicle.place(data, start)
        flight.arm()
        if kind == "hover":
            flight.set_reference(Hold(start, 0.0))
        else:
            side = 30.0
            corners = [start + [side, 0, 0], start + [side, side, 0], start + [0, side, 0], start]
            laps = [start] + corners * 20
            flight.set_reference(MinJerkPath(laps, [0.0] * len(laps), 0.0, Limits(args.cruise_speed, 3.0)))
        t0 = time.perf_counter()
        flight.run_until(None, args.sim_time)
        wall = time.perf_counter() - t0
        if not np.all(np.isfinite(data.qpos)) or data.xipos[flight.vehicle.body_id, 2] < 1.0:
            raise RuntimeError(f"bench {kind} flight failed (vehicle at {data.xipos[flight.vehicle.body_id]})")
        return wall

    def bare_loop() -> float:
        mujoco.mj_resetDataKeyframe(model, data, model.key("hover").id)
        step = mujoco.mj_step
        t0 = time.perf_counter()
        for _ in range(n_steps):
            step(model, data)
        return time.perf_counter() - t0

    def bare_batched() -> float:
        mujoco.mj_resetDataKeyframe(model, data, model.key("hover").id)
        t0 = time.perf_counter()
        mujoco.mj_step(model, data, nstep=n_steps)
        return time.perf_counter() - t0

    print(f"bench sim: {args.sim_time:g} s simulated per run, best of {args.repeat}", file=sys.stderr)
    runs = {"hover": lambda: closed_loop("hover"), "cruise": lambda: closed_loop("cruise"),
            "bare": bare_loop, "bare_batched": bare_batched}
    walls = {name: float("inf") for name in runs}
    # Rounds interleave the four measurements, so a burst of load from other
    # processes hits them alike and the ratio stays fair.
    for round_ in range(args.repeat):
        this_round = {name: fn() for name, fn in runs.items()}
        for name, wall in this_round.items():
            walls[name] = min(walls[name], wall)
        print(f"  round {round_ + 1}: " + ", ".join(f"{n} {w * 1e3:.1f} ms" for n, w in this_round.items()),
              file=sys.stderr)
    rtf = {k: args.sim_time / v for k, v in walls.items()}
    closed = min(rtf["hover"], rtf["cruise"])
    out = {
        "closed_loop_realtime_factor": closed,
        "hover_realtime_factor": rtf["hover"],
        "cruise_realtime_factor": rtf["cruise"],
        "bare_step_realtime_factor": rtf["bare"],
        "bare_step_batched_realtime_factor": rtf["bare_batched"],
        "ratio_to_bare_step": closed / rtf["bare"],
        "closed_loop_us_per_step": walls["cruise"] / n_steps * 1e6,
        "bare_step_us_per_step": walls["bare"] / n_steps * 1e6,
        "physics_dt_s": dt,
        "sim_time_s": args.sim_time,
        "target_realtime_factor": TARGET_REALTIME_FACTOR,
    }
    if args.json:
        print(json.dumps(out))
    else:
        print(f"closed loop (full cascade): hover {rtf['hover']:.0f}x, cruise {rtf['cruise']:.0f}x real time "
              f"({out['closed_loop_us_per_step']:.1f} us per {dt * 1e3:g} ms step)")
        print(f"bare mj_step, same model:   {rtf['bare']:.0f}x per-step calls ({out['bare_step_us_per_step']:.1f} us/step), "
              f"{rtf['bare_batched']:.0f}x batched")
        print(f"closed loop / bare mj_step: {out['ratio_to_bare_step']:.2f}   (target >= {TARGET_REALTIME_FACTOR:.0f}x real time: "
              f"{'met' if closed >= TARGET_REALTIME_FACTOR else 'NOT met'})")
    return 0
