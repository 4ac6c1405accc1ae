"""`landsite bench sim`: closed-loop simulation speed beside bare `mj_step` of the same model.

Measured in one run on `models/scene_flat.xml`: hovering (hold) and cruising
(a minimum-jerk square at cruise speed) with the full multi-rate cascade,
then the bare physics: one Python `mj_step` call per step (what the closed
loop does) and one batched `mj_step(nstep=N)` call. Each figure is the best
of `repeat` interleaved rounds, since the machine may be shared.
"""
from __future__ import annotations

import time
from typing import Callable

TARGET_REALTIME_FACTOR = 100.0  # the vehicle issue's target for the closed loop


class BenchError(ValueError):
    input_error = True


def bench_closed_loop(sim_time_s: float, repeat: int, cruise_speed_mps: float,
                      progress: Callable[[str], None] = lambda line: None) -> dict:
    """The realtime factors (`landsite bench sim --json`); `progress` gets a line per round."""
    import mujoco
    import numpy as np

    from controller.trajectory import Hold, Limits, MinJerkPath
    from sim.physics.flight import Flight
    from sim.physics.vehicle import load_scene

    if not (sim_time_s > 0 and repeat >= 1 and cruise_speed_mps > 0):
        raise BenchError("--sim-time and --cruise-speed must be positive, --repeat >= 1")
    model, data = load_scene()
    dt = model.opt.timestep
    n_steps = int(round(sim_time_s / dt))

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
            flight.set_reference(MinJerkPath(laps, [0.0] * len(laps), 0.0, Limits(cruise_speed_mps, 3.0)))
        t0 = time.perf_counter()
        flight.run_until(None, sim_time_s)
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

    progress(f"bench sim: {sim_time_s:g} s simulated per run, best of {repeat}")
    runs = {"hover": lambda: closed_loop("hover"), "cruise": lambda: closed_loop("cruise"),
            "bare": bare_loop, "bare_batched": bare_batched}
    walls = {name: float("inf") for name in runs}
    # Rounds interleave the four measurements, so a burst of load from other
    # processes hits them alike and the ratio stays fair.
    for round_ in range(repeat):
        this_round = {name: fn() for name, fn in runs.items()}
        for name, wall in this_round.items():
            walls[name] = min(walls[name], wall)
        progress(f"  round {round_ + 1}: " + ", ".join(f"{n} {w * 1e3:.1f} ms" for n, w in this_round.items()))
    rtf = {k: sim_time_s / v for k, v in walls.items()}
    closed = min(rtf["hover"], rtf["cruise"])
    return {
        "closed_loop_realtime_factor": closed,
        "hover_realtime_factor": rtf["hover"],
        "cruise_realtime_factor": rtf["cruise"],
        "bare_step_realtime_factor": rtf["bare"],
        "bare_step_batched_realtime_factor": rtf["bare_batched"],
        "ratio_to_bare_step": closed / rtf["bare"],
        "closed_loop_us_per_step": walls["cruise"] / n_steps * 1e6,
        "bare_step_us_per_step": walls["bare"] / n_steps * 1e6,
        "physics_dt_s": dt,
        "sim_time_s": sim_time_s,
        "target_realtime_factor": TARGET_REALTIME_FACTOR,
    }
