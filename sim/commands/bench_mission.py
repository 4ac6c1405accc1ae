"""`landsite bench mission`: simulated seconds per wall second of a whole mission.

Measured in the same run: the mission as `landsite run` flies it (recorder
writing events and telemetry, no video) against the issue's target of 20x
real time, with the bare physics of the same world (`mj_step` only, motors
at hover) as the ceiling; with `--video`, the same mission again rendering
and encoding the video, beside the run without.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

TARGET_REALTIME_FACTOR = 20.0
DEFAULT_SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "regression" / "paper_blocked_first.toml"


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "mission", help="realtime factor of a whole mission (target >= 20x without video)",
        description="Fly one scenario end to end and print simulated seconds per wall second, "
                    "beside the bare-physics ceiling of the same world and the 20x target; "
                    "with --video also the realtime factor with video rendering and encoding.")
    p.add_argument("--scenario", default=str(DEFAULT_SCENARIO), metavar="SCENARIO.toml",
                   help=f"scenario to fly (default {DEFAULT_SCENARIO.name})")
    p.add_argument("--video", action="store_true", help="also fly it with video on")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=bench)


def _fly(scenario, out: Path, video) -> tuple[dict, dict | None]:
    from sim.mission import Mission, plan_mission
    from sim.recorder import Recorder
    from sim.world import build_world

    world = build_world(scenario)
    problem, plan, routes = plan_mission(scenario, world)
    with Recorder(out, world.model, video=video, run_info={"scenario": scenario.name}) as rec:
        summary = Mission(scenario, world, problem, plan, routes, recorder=rec).run()
        stats = rec.stats().to_dict()
        rec.finish(summary)
    return summary, stats


def _bare_physics_realtime_factor(scenario, sim_s: float = 10.0) -> float:
    import time

    import mujoco

    from sim.vehicle import Vehicle
    from sim.world import build_world

    world = build_world(scenario)
    vehicle = Vehicle(world.model, world.data)
    vehicle.write_thrusts(world.data, vehicle.airframe.hover_thrusts_n)
    m, d = world.model, world.data
    steps = int(sim_s / m.opt.timestep)
    start = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(m, d)
    return steps * m.opt.timestep / (time.perf_counter() - start)


def bench(args: argparse.Namespace) -> int:
    import tempfile

    from sim.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    result: dict = {"scenario": scenario.name, "target_realtime_factor": TARGET_REALTIME_FACTOR}
    with tempfile.TemporaryDirectory(prefix="landsite_bench_") as tmp:
        summary, _ = _fly(scenario, Path(tmp) / "no_video", None)
        rtf = summary["sim_time_s"] / summary["wall_time_s"]
        result.update(outcome=summary["outcome"], sim_time_s=summary["sim_time_s"],
                      wall_time_s=summary["wall_time_s"], realtime_factor=rtf,
                      ratio_to_target=rtf / TARGET_REALTIME_FACTOR,
                      bare_physics_realtime_factor=_bare_physics_realtime_factor(scenario))
        if args.video:
            from sim.video import VideoConfig

            config = VideoConfig()
            vsummary, stats = _fly(scenario, Path(tmp) / "video", config)
            rtf_v = vsummary["sim_time_s"] / vsummary["wall_time_s"]
            result.update(realtime_factor_video=rtf_v, wall_time_video_s=vsummary["wall_time_s"],
                          video_vs_no_video=rtf_v / rtf, video_size_px=[config.width_px, config.height_px],
                          video_fps=config.fps, recorder=stats)
    if args.json:
        print(json.dumps(result))
    else:
        print(f"landsite bench mission: {scenario.name} ({result['outcome']}, "
              f"{result['sim_time_s']:.1f} s simulated)")
        print(f"  bare physics, same world      {result['bare_physics_realtime_factor']:8.1f} x real time")
        print(f"  mission, no video             {rtf:8.1f} x real time "
              f"({result['wall_time_s']:.2f} s wall; target {TARGET_REALTIME_FACTOR:.0f}x: "
              f"{result['ratio_to_target']:.2f} of target)")
        if args.video:
            print(f"  mission, video {config.width_px}x{config.height_px}@{config.fps}  "
                  f"{result['realtime_factor_video']:8.1f} x real time "
                  f"({result['wall_time_video_s']:.2f} s wall; {result['video_vs_no_video']:.3f} of no-video)")
    return 0 if summary["outcome"] not in ("crashed", "timeout", "aborted") else 1
