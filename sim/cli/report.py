"""`landsite report DIR [--html]`: a readable summary of a run's output folder (work in sim/record/report.py, html.py)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

EXIT_OK, EXIT_FAILED = 0, 1


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "report", help="print a readable summary of a run's output folder, or of a campaign's",
        description="Summarise DIR (written by `landsite run --out DIR`): outcome, sites sensed, cost "
                    "against the plan's expectation, flight figures, a timeline of the mission's "
                    "events and the files; for a campaign folder (runs.jsonl) its table per algorithm, "
                    "as `landsite campaign` prints it. Exit 1 if the run did not finish (no summary or "
                    "outcome aborted), 2 if DIR is neither.")
    p.add_argument("dir", metavar="DIR", help="run output folder or campaign folder")
    p.add_argument("--all-events", action="store_true", help="list every event, not only the milestones")
    p.add_argument("--html", action="store_true",
                   help="write DIR/report.html, a self-contained page (video linked, plots inline, policy tree, "
                        "costs, assessments, timeline); for a campaign or a folder of runs, a table page linking "
                        "a page written in each run folder")
    p.set_defaults(handler=report)


def report(args: argparse.Namespace) -> int:
    if args.html:
        from sim.record.html import write_html_report

        pages = write_html_report(args.dir)
        print(f"wrote {pages[-1]}" + (f" and {len(pages) - 1} run pages" if len(pages) > 1 else ""), file=sys.stderr)
        return EXIT_OK
    from sim.record.runfolder import RUNS_FILE

    if (Path(args.dir) / RUNS_FILE).is_file():
        from sim.experiments.campaign import report_campaign_folder

        print(report_campaign_folder(Path(args.dir)))
        return EXIT_OK
    from sim.record.report import format_report

    text, finished = format_report(Path(args.dir), all_events=args.all_events)
    print(text)
    if not finished:
        print(f"landsite report: {args.dir}: the run did not finish", file=sys.stderr)
    return EXIT_OK if finished else EXIT_FAILED
