"""The `landsite` command line.

Each subcommand lives in its own module under `sim/cli/` exposing
`register(subparsers)`; `bench` targets live in `sim/cli/bench_<name>.py`
exposing `register(bench_subparsers)`. Every handler returns an exit status.

Bad input is any exception carrying `input_error = True` (each package
defines its own error class with that attribute, so no package depends on
another for it): it is printed on one line and the exit status is 2. One
carrying `run_failure = True` (a run folder that cannot be written) is
printed on one line with exit status 1.
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

COMMANDS = ("plan", "run", "regress", "report", "export", "tune", "campaign", "sites")
BENCH_TARGETS = ("planner", "sim", "perception", "mission", "paths", "sites", "campaign")

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="landsite",
        description="Quadrotor landing-site selection testbed (PPCP planner, MuJoCo vehicle, lidar).",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"sim.cli.{name}").register(sub)
    bench = sub.add_parser("bench", help="measured benchmarks (planner, sim, perception, mission)")
    bench_sub = bench.add_subparsers(dest="target", required=True, metavar="TARGET")
    for name in BENCH_TARGETS:
        importlib.import_module(f"sim.cli.bench_{name}").register(bench_sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.handler(args) or EXIT_OK)
    except BrokenPipeError:
        # The reader went away (`landsite plan ... | head`): not an error of ours.
        # Point stdout at devnull so the interpreter's final flush stays quiet.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    except Exception as exc:  # noqa: BLE001 - only input errors are turned into exit 2
        if getattr(exc, "input_error", False):
            print(f"landsite: error: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        if getattr(exc, "run_failure", False):  # e.g. a full disk: the run failed, on one line
            print(f"landsite: error: {exc}", file=sys.stderr)
            return EXIT_FAILED
        raise
    except KeyboardInterrupt:
        print("landsite: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
