"""`landsite export DIR --rerun [FILE.rrd]`: a run folder as a Rerun recording (work in sim/record/rerun_export.py)."""
from __future__ import annotations

import argparse
import sys


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "export", help="convert a run folder for other tools (--rerun: a Rerun .rrd recording)",
        description="Rebuild a Rerun recording of the run in DIR from its canonical logs (telemetry.npz, "
                    "events.jsonl, summary.json, map.npz, sweeps/): vehicle, trajectory, lidar points, sites "
                    "with elevation maps and assessments, terrain and structures, time series and events on "
                    "the `sim` timeline (docs/recording.md). Exit 2 if DIR is not a run folder.")
    p.add_argument("dir", metavar="DIR", help="run output folder (finished or interrupted)")
    p.add_argument("--rerun", nargs="?", const="", default=None, metavar="FILE.rrd",
                   help="write a Rerun recording to FILE.rrd (default DIR/run.rrd); open it with `rerun FILE.rrd`")
    p.set_defaults(handler=export)


def export(args: argparse.Namespace) -> int:
    from sim.record.rerun_export import ExportError, export_rerun

    if args.rerun is None:
        raise ExportError("export: give a format, e.g. --rerun [FILE.rrd]")
    result = export_rerun(args.dir, args.rerun or None)
    rows = sum(result["entities"].values())
    print(f"wrote {result['path']}: {len(result['entities'])} entities, {rows} rows", file=sys.stderr)
    return 0
