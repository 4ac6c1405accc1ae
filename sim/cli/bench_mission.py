"""`landsite bench mission`: simulated seconds per wall second of a whole mission (work in sim/mission/bench.py).

Several scenarios (arguments, `--scenario`, `--suite`) are benched one after
another; each scenario's figures are printed as it is done.
"""
from __future__ import annotations

import argparse
import json
import sys

from sim.cli.argtypes import positive_int


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "mission", help="realtime factor of whole missions beside bare physics (target >= 20x without video)",
        description="Fly scenarios end to end and print simulated seconds per wall second, "
                    "beside the bare physics of the same world and the 20x target, with where the "
                    "wall time goes (physics, estimate, control, monitors, lidar, assessment, recording); "
                    "with --video also the realtime factor with video rendering and encoding.")
    p.add_argument("scenarios", nargs="*", metavar="SCENARIO.toml",
                   help="scenarios to fly (default: paper_blocked_first.toml)")
    p.add_argument("--scenario", action="append", default=[], metavar="SCENARIO.toml",
                   help="one more scenario (repeatable)")
    p.add_argument("--suite", action="store_true", help="every scenario of the regression suite")
    p.add_argument("--repeat", type=positive_int, default=3,
                   help="interleaved rounds (mission, timed mission, bare physics); the best of each (default %(default)s)")
    p.add_argument("--video", action="store_true", help="also fly it with video on")
    p.add_argument("--video-size", default=None, metavar="WxH",
                   help="video frame size with --video (default 640x360; e.g. 1280x720)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=bench)


def bench(args: argparse.Namespace) -> int:
    from sim.mission.bench import DEFAULT_SCENARIO, FAILED_OUTCOMES, bench_missions, combine
    from sim.world.scenario import load_scenario

    if args.video_size is not None and not args.video:
        print("landsite bench mission: error: --video-size sets up the video, which is off: add --video",
              file=sys.stderr)
        return 2
    paths = [*args.scenarios, *args.scenario]
    if args.suite:
        paths += sorted(str(p) for p in (DEFAULT_SCENARIO.parent).glob("*.toml"))
    scenarios = [load_scenario(p) for p in (paths or [str(DEFAULT_SCENARIO)])]
    results, failed = [], False
    for one, summary in bench_missions(scenarios, args.repeat, args.video, args.video_size):
        failed |= summary["outcome"] in FAILED_OUTCOMES
        results.append(one)
        if not args.json:
            _print_one(one, args.video)
    out = combine(results)
    if args.json:
        print(json.dumps(out))
    elif len(results) > 1:
        worst = min(results, key=lambda r: r["ratio_to_bare_physics"])
        phased = min(results, key=lambda r: r["ratio_to_bare_physics_mission_phases"])
        print(f"worst ratio to bare physics: {worst['ratio_to_bare_physics']:.2f} ({worst['scenario']}); "
              f"by mission phase: {phased['ratio_to_bare_physics_mission_phases']:.2f} ({phased['scenario']})")
    return 1 if failed else 0


def _print_one(r: dict, video: bool) -> None:
    from sim.mission.bench import TARGET_REALTIME_FACTOR

    print(f"landsite bench mission: {r['scenario']} ({r['outcome']}, {r['sim_time_s']:.1f} s simulated)")
    rover = r.get("rover") or {}
    if rover.get("outcome") not in (None, "disabled"):
        print(f"  rover on: drove {rover['driven_m']:.1f} m in {rover['drive_time_s']:.1f} s of it ({rover['outcome']})")
    else:
        print("  rover off")
    print(f"  bare physics, same world      {r['bare_physics_realtime_factor']:8.1f} x real time (rover parked)")
    if r["bare_physics_rover_driving_realtime_factor"]:
        print(f"  bare physics, rover on ground {r['bare_physics_rover_driving_realtime_factor']:8.1f} x real time; "
              f"weighted by the mission's flight and drive time {r['bare_physics_mission_phases_realtime_factor']:.1f}x")
    print(f"  mission, no video             {r['realtime_factor']:8.1f} x real time "
          f"({r['wall_time_s']:.2f} s wall; {r['ratio_to_bare_physics']:.2f} of bare physics, "
          f"{r['ratio_to_bare_physics_mission_phases']:.2f} of it by mission phase; "
          f"target {TARGET_REALTIME_FACTOR:.0f}x: {r['ratio_to_target']:.2f} of target)")
    split = ", ".join(f"{k} {100 * v:.0f}%" for k, v in r["phase_fraction"].items())
    print(f"  wall time ({r['timed_wall_time_s']:.2f} s timed run): {split}")
    if video:
        print(f"  mission, video {r['video_size_px'][0]}x{r['video_size_px'][1]}@{r['video_fps']}  "
              f"{r['realtime_factor_video']:8.1f} x real time "
              f"({r['wall_time_video_s']:.2f} s wall; {r['video_vs_no_video']:.3f} of no-video)")
