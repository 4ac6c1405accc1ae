"""`landsite run SCENARIO.toml`: fly one mission and write its output folder (work in sim/mission/run.py)."""
from __future__ import annotations

import argparse
import sys
import time

from sim.cli.argtypes import non_negative_int

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130
FAILED_OUTCOMES = ("crashed", "timeout", "landing_aborted", "emergency_landed", "rover_timeout", "rover_stuck",
                   "rover_error")  # "aborted" (interrupted) exits 130 before this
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
    p.add_argument("--seed", type=non_negative_int, help="replace the scenario's seed")
    p.set_defaults(handler=run)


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

    from sim.mission.run import fly_to_folder, plot_flown
    from sim.record.recorder import make_output_folder
    from sim.world.scenario import load_scenario, parse_set_options

    if not args.video and (args.video_size is not None or args.fps is not None):
        given = "--video-size" if args.video_size is not None else "--fps"
        print(f"landsite run: error: {given} sets up the video, which is off: add --video", file=sys.stderr)
        return EXIT_BAD_INPUT
    scenario = load_scenario(args.scenario, overrides=parse_set_options(args.set), seed=args.seed)
    # Before the world is built: a folder that cannot be made should fail in a second, not after it.
    out = make_output_folder(args.out if args.out else Path("runs") / scenario.name)
    flown = fly_to_folder(scenario, out, video=args.video, video_size=args.video_size, fps=args.fps,
                          warn=lambda line: print(f"landsite: warning: {line}", file=sys.stderr),
                          progress=progress_printer)
    summary, plan, kernel_load_s = flown.summary, flown.plan, flown.kernel_load_s
    if flown.progress_shown:
        sys.stderr.write("\n")
    if summary["outcome"] == "aborted":
        print(f"landsite: interrupted; partial run in {out}", file=sys.stderr)
        return EXIT_INTERRUPTED
    if args.plots:
        plot_flown(out, flown)
    print(f"{scenario.name}: {summary['outcome']}"
          + (f" at {summary['landed_site']}" if summary["landed_site"] else "")
          + f"; visited {' -> '.join(summary['visited']) or 'none'}; cost {summary['actual_cost']:.1f} "
            f"(planner's estimate {summary['expected_cost']:.1f}); planned in {1e3 * plan.planning_time_s:.1f} ms"
          + (f" (+ {kernel_load_s:.1f} s compiling its kernels)" if kernel_load_s >= KERNEL_COMPILE_S else "")
          + f"; sim {summary['sim_time_s']:.1f} s in {summary['wall_time_s']:.1f} s wall; output in {out}")
    return EXIT_FAILED if summary["outcome"] in FAILED_OUTCOMES else EXIT_OK
