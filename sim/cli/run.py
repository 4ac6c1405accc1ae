"""`landsite run SCENARIO.toml`: fly one mission and write its output folder."""
from __future__ import annotations

import argparse
import sys
import time

EXIT_OK, EXIT_FAILED, EXIT_INTERRUPTED = 0, 1, 130
FAILED_OUTCOMES = ("crashed", "timeout", "rover_timeout", "rover_stuck")  # "aborted" (interrupted) exits 130 before this
# Loading cached kernels takes well under this; more means numba compiled them in this run.
KERNEL_COMPILE_S = 2.0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "run", help="fly one scenario: plan, fly, sense, land; writes summary/events/telemetry (and video)",
        description="Build the scenario's world, plan with the priors, fly the policy and write "
                    "DIR/summary.json, DIR/events.jsonl, DIR/telemetry.npz (and DIR/video.mp4 with --video). "
                    "Exit 1 when the vehicle crashed or timed out, 2 on bad input.")
    p.add_argument("scenario", metavar="SCENARIO.toml", help="scenario file (docs/scenarios.md)")
    p.add_argument("--out", metavar="DIR", help="output folder (default runs/<scenario name>)")
    video = p.add_mutually_exclusive_group()
    video.add_argument("--video", dest="video", action="store_true", help="render and encode DIR/video.mp4")
    video.add_argument("--no-video", dest="video", action="store_false", help="no video (default)")
    p.set_defaults(video=False)
    p.add_argument("--video-size", metavar="WxH", help="video resolution (default 640x360, e.g. 1280x720)")
    p.add_argument("--fps", type=int, metavar="N", help="video frames per simulated second (default 30)")
    p.add_argument("--no-plots", dest="plots", action="store_false",
                   help="skip the PNG plots (top view, time series, site assessments)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario key before validation, e.g. planner.memory_slots=1, "
                        "sites.site1.truth=clear, controller.position.xy_p=1.2 (repeatable)")
    p.add_argument("--seed", type=int, help="replace the scenario's seed")
    p.set_defaults(handler=run)


def preflight_warnings(scenario) -> list[str]:
    """Settings that will make the run pointless, found before the world is built."""
    from sim.mission.coverage import predict_coverage

    prediction = predict_coverage(scenario)
    return [] if prediction.decidable else [prediction.warning(scenario)]


def plan_warnings(scenario, problem, plan) -> list[str]:
    """What the plan's numbers do not promise: PPCP without clear preferences, capped memory."""
    lines = []
    violations = problem.clear_preference_violations()
    if violations:
        j, i = violations[0]
        evaluated = plan.evaluated_cost if plan.evaluated_cost is not None else float("nan")
        lines.append(
            f"{scenario.source}: clear preferences do not hold ({len(violations)} pair(s), e.g. returning to base "
            f"from {problem.names[j]} costs {problem.return2base_cost[j]:.1f}, less than landing at "
            f"{problem.names[i]} instead): PPCP's estimate (expected_cost {plan.expected_cost:.1f}) may differ "
            f"from its tree's exact cost (evaluated_cost {evaluated:.1f}) and its optimality guarantee is void; "
            f"raise planner.return2base_penalty (docs/scenarios.md)")
    if plan.algorithm == "ppcp" and scenario.planner.memory_slots > plan.memory_slots:
        lines.append(f"{scenario.source}: planner.memory_slots {scenario.planner.memory_slots} capped at "
                     f"{plan.memory_slots}, the number of sites")
    return lines


def progress_printer(stream=None):
    """A one-line progress callback when `stream` (default stderr) is a terminal, else None."""
    stream = stream or sys.stderr
    if not stream.isatty():
        return None

    wall_start_s = time.monotonic()

    def show(phase: str, t_s: float) -> None:
        wall_s = time.monotonic() - wall_start_s
        stream.write(f"\r  {phase:<11s} sim {t_s:7.1f} s   wall {wall_s:6.1f} s   {t_s / max(wall_s, 1e-9):5.1f}x real time ")
        stream.flush()

    return show


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from sim.mission.executive import Mission, plan_mission
    from sim.record.rerun_export import world_map_arrays
    from sim.record.recorder import MAP_FILE, Recorder, make_output_folder
    from sim.world.scenario import load_scenario, parse_set_options
    from sim.mission.warmup import warm_up_controller, warm_up_lidar, warm_up_mission, warm_up_perception, warm_up_planner
    from sim.world.build import build_world

    scenario = load_scenario(args.scenario, overrides=parse_set_options(args.set), seed=args.seed)
    # Before the world is built: a folder that cannot be made should fail in a second, not after it.
    out = make_output_folder(args.out if args.out else Path("runs") / scenario.name)
    for line in preflight_warnings(scenario):
        print(f"landsite: warning: {line}", file=sys.stderr)
    world = build_world(scenario)
    # Compiling (first run of a checkout) or loading the numba kernels is not planning: timed apart.
    kernel_load_s = (warm_up_planner(scenario.planner.algorithm) + warm_up_controller() + warm_up_lidar()
                     + warm_up_perception() + warm_up_mission())
    problem, plan, routes = plan_mission(scenario, world)
    for line in plan_warnings(scenario, problem, plan):
        print(f"landsite: warning: {line}", file=sys.stderr)
    video = None
    if args.video:
        from sim.record.video import VideoConfig

        video = VideoConfig.from_options(args.video_size, args.fps)
    progress = progress_printer()
    with Recorder(out, world.model, video=video,
                  run_info={"scenario": scenario.name, "seed": scenario.seed, "source": scenario.source,
                            "kernel_load_s": kernel_load_s}) as rec:
        rec.save_arrays(MAP_FILE, **world_map_arrays(scenario, world))  # for `landsite export --rerun`
        mission = Mission(scenario, world, problem, plan, routes, recorder=rec, progress=progress)
        summary = mission.run()
        rec.finish(summary)
    if progress is not None:
        sys.stderr.write("\n")
    if summary["outcome"] == "aborted":
        print(f"landsite: interrupted; partial run in {out}", file=sys.stderr)
        return EXIT_INTERRUPTED
    if args.plots:
        from sim.record.plots import plot_run

        plot_run(out, scenario, world.geometry, summary, assessments=mission.assessments)
    print(f"{scenario.name}: {summary['outcome']}"
          + (f" at {summary['landed_site']}" if summary["landed_site"] else "")
          + f"; visited {' -> '.join(summary['visited']) or 'none'}; cost {summary['actual_cost']:.1f} "
            f"(planner's estimate {summary['expected_cost']:.1f}); planned in {1e3 * plan.planning_time_s:.1f} ms"
          + (f" (+ {kernel_load_s:.1f} s compiling its kernels)" if kernel_load_s >= KERNEL_COMPILE_S else "")
          + f"; sim {summary['sim_time_s']:.1f} s in {summary['wall_time_s']:.1f} s wall; output in {out}")
    return EXIT_FAILED if summary["outcome"] in FAILED_OUTCOMES else EXIT_OK
