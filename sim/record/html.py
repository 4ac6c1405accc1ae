"""Self-contained HTML pages for run folders (`landsite report DIR --html`).

One page per run (`DIR/report.html`): outcome, the costs and which is which,
the video (linked relative, so the page stays small and plays beside its run),
the plots as data URIs, the policy tree with the branch taken, the cost items,
the legs, the per-site assessments and the event timeline. One page for a
folder of runs (a campaign's `runs.jsonl` with the run folders kept by
`--keep-runs`, or any folder whose sub-folders are runs, e.g. a regression
sweep): the table of runs, each linked to its own page, written alongside.

Nothing is fetched from the network: no external URL, no script, and a
Content-Security-Policy that forbids every request but the page's own video.
"""
from __future__ import annotations

import base64
import html
from pathlib import Path
from typing import Any

from sim.record.recorder import EVENTS_FILE, SUMMARY_FILE
from sim.record.runfolder import RUNS_FILE, RUNS_FOLDER, RunFolderError, is_run, read_events, read_runs, read_summary

REPORT_FILE = "report.html"
# Local media only; no scripts, no fetches, no frames, no forms.
CSP = ("default-src 'none'; img-src data:; media-src 'self'; style-src 'unsafe-inline'; "
       "script-src 'none'; connect-src 'none'; frame-src 'none'; form-action 'none'; base-uri 'none'")
OUTCOME_COLORS = {"landed": "#1b7f3b", "returned_to_base": "#b26b00", "crashed": "#b3261e",
                  "timeout": "#b3261e", "aborted": "#5f6368", "emergency_landed": "#b3261e",
                  "landing_aborted": "#b3261e"}
TIMELINE_KINDS = ("mission_start", "phase", "sense_start", "rescan", "site_assessed", "decision", "land_start",
                  "touchdown", "safety_stop", "fault_detected", "fault_response", "mission_end", "recorder_closed",
                  "replan")
STYLE = """
body{font:14px/1.4 system-ui,sans-serif;margin:0;background:#f4f5f7;color:#202124}
main{max-width:1100px;margin:auto;padding:16px}
h1{margin:0;font-size:22px} h2{font-size:17px;margin:22px 0 8px}
.banner{color:#fff;padding:14px 16px;border-radius:6px}
.banner small{display:block;opacity:.9}
section{background:#fff;border-radius:6px;padding:10px 14px;margin-top:12px}
table{border-collapse:collapse;width:100%} td,th{border-bottom:1px solid #ddd;padding:3px 6px;text-align:left;vertical-align:top}
th{background:#eef0f3} .num{text-align:right;font-variant-numeric:tabular-nums}
img{max-width:100%} .plots img{max-width:49%} video{max-width:100%}
ul.tree{list-style:none;padding-left:18px;margin:2px 0} .taken{font-weight:bold;color:#1a5fb4}
.good{color:#1b7f3b} .bad{color:#b3261e} .muted{color:#777}
"""


def _e(value: Any) -> str:
    return html.escape("" if value is None else str(value))


def _num(value: Any, spec: str = ".1f") -> str:
    return "n/a" if not isinstance(value, (int, float)) or isinstance(value, bool) else f"{value:{spec}}"


def _page(title: str, body: str) -> str:
    return (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
            f'<meta http-equiv="Content-Security-Policy" content="{CSP}">'
            f'<meta name="viewport" content="width=device-width,initial-scale=1">'
            f"<title>{_e(title)}</title><style>{STYLE}</style></head>\n<body><main>\n{body}\n</main></body></html>\n")


def _data_uri_png(path: Path) -> str:
    return "data:image/png;base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def _table(header: tuple[str, ...], rows: list[tuple], numeric: tuple[int, ...] = ()) -> str:
    head = "".join(f"<th>{_e(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f'<td class="num">{c}</td>' if i in numeric else f"<td>{c}</td>"
                                    for i, c in enumerate(row)) + "</tr>" for row in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


# ------------------------------------------------------------------ one run


def _policy_html(node: dict, names: list[str], sensed: dict[str, str], on_path: bool) -> str:
    """The tree as nested lists; the branch the mission took is bold (`taken`)."""
    def name(i: int) -> str:
        return names[i] if 0 <= i < len(names) else f"#{i}"

    cls = ' class="taken"' if on_path else ""
    if "fly_to" in node:
        site = name(node["fly_to"])
        seen = sensed.get(site) if on_path else None
        mark = f' <span class="{seen}">(sensed {seen})</span>' if seen else ""
        good = _policy_html(node["if_good"], names, sensed, on_path and seen == "good")
        bad = _policy_html(node["if_bad"], names, sensed, on_path and seen == "bad")
        return (f"<li><span{cls}>fly to {_e(site)} and sense</span>{mark}<ul class=\"tree\">"
                f"<li><span class=\"good\">good:</span><ul class=\"tree\">{good}</ul></li>"
                f"<li><span class=\"bad\">bad:</span><ul class=\"tree\">{bad}</ul></li></ul></li>")
    if "land" in node:
        return f"<li><span{cls}>land at {_e(name(node['land']))}</span></li>"
    return f"<li><span{cls}>return to base</span></li>"


def _event_text(event: dict) -> str:
    kind = event.get("kind")
    if kind == "phase":
        return f"{event.get('phase')}" + (f" &rarr; {_e(event['target_site'])}" if event.get("target_site") else "")
    if kind == "site_assessed":
        verdict = "landable" if event.get("landable") else "not landable"
        return f"{_e(event.get('site'))}: {verdict}" + (f" ({_e(event['reason'])})" if event.get("reason") else "")
    details = {k: v for k, v in event.items() if k not in ("t_s", "kind", "plan", "problem", "metrics", "site_ground_m")}
    return _e(", ".join(f"{k}={v}" for k, v in details.items() if len(str(v)) < 80))


def run_page(run_dir: Path) -> str:
    """The HTML of one run's page (relative links resolve inside `run_dir`)."""
    summary = read_summary(run_dir / SUMMARY_FILE)
    events = read_events(run_dir / EVENTS_FILE)
    if summary is None and not events:
        raise RunFolderError(f"{run_dir}: not a run folder (no {SUMMARY_FILE} or {EVENTS_FILE})")
    summary = summary or {}
    start = next((e for e in events if e.get("kind") == "mission_start"), {})
    names = start.get("sites") or list(summary.get("truth") or {})
    outcome = summary.get("outcome", "incomplete")
    scenario = summary.get("scenario", run_dir.name)
    parts = []
    where = f" at {summary['landed_site']}" if summary.get("landed_site") else ""
    parts.append(f'<div class="banner" style="background:{OUTCOME_COLORS.get(outcome, "#5f6368")}">'
                 f"<h1>{_e(scenario)}: {_e(outcome.replace('_', ' '))}{_e(where)}</h1>"
                 f"<small>seed {_e(summary.get('seed', '?'))} &middot; {_e(summary.get('reason', ''))}"
                 + (f" &middot; error: {_e(summary['error'])}" if summary.get("error") else "")
                 + (" &middot; INCOMPLETE: no summary.json" if not summary else "") + "</small></div>")

    visited = summary.get("visited") or []
    sensed, truth = summary.get("sensed") or {}, summary.get("truth") or {}
    facts = [("sites sensed", " &rarr; ".join(f'{_e(n)} <span class="{sensed.get(n, "")}">{_e(sensed.get(n, "?"))}'
                                               f'</span> (truth {_e(truth.get(n, "?"))})' for n in visited) or "none"),
             ("sim / wall time", f"{_num(summary.get('sim_time_s'))} s / {_num(summary.get('wall_time_s'))} s"),
             ("flight", f"{_num(summary.get('distance_m'))} m in {_num(summary.get('flight_time_s'))} s, "
                        f"max tilt {_num(summary.get('max_tilt_deg'))} deg"),
             ("touchdown error", f"{_num(summary.get('touchdown_error_m'), '.3f')} m"),
             ("closest approach to a structure", f"{_num(summary.get('min_clearance_m'), '.2f')} m")]
    parts.append("<section>" + _table(("", ""), [(k, v) for k, v in facts]) + "</section>")

    plan = summary.get("plan") or next((e.get("plan") for e in events if e.get("kind") == "plan"), None) or {}
    costs = [("expected_cost", summary.get("expected_cost"),
              "the planner's own estimate (PPCP: its value of the start state)"),
             ("evaluated_cost", summary.get("evaluated_cost", plan.get("evaluated_cost")),
              "the exact expected cost of the plan's tree over the priors (plan.evaluated_cost); "
              "differs from expected_cost only without clear preferences or convergence"),
             ("model_cost", summary.get("model_cost"), "the cost model applied to the branch actually taken"),
             ("actual_cost", summary.get("actual_cost"), "the same actions priced with what was flown and measured")]
    items = [(_e(i.get("kind")), _e(i.get("where")), _num(i.get("cost"))) for i in summary.get("cost_items") or []]
    parts.append("<section><h2>Costs</h2>" + _table(("key", "value", "what it is"),
                                                   [(k, _num(v), _e(d)) for k, v, d in costs], numeric=(1,))
                 + (f"<h2>Cost items ({_e(summary.get('cost_model', ''))})</h2>"
                    + _table(("kind", "where", "cost"), items, numeric=(2,)) if items else "") + "</section>")

    videos = sorted(run_dir.glob("*.mp4"))
    if videos:
        parts.append("<section><h2>Video</h2>" + "".join(
            f'<video controls preload="metadata" src="{_e(v.name)}"></video>'
            f'<p class="muted">{_e(v.name)}, {v.stat().st_size / 1e6:.1f} MB</p>' for v in videos) + "</section>")

    if plan.get("policy"):
        parts.append(f"<section><h2>Policy ({_e(plan.get('algorithm'))}, {_e(plan.get('memory_slots'))} memory "
                     f"slots, clear preferences {_e(plan.get('clear_preferences'))}, planned in "
                     f"{_num(1e3 * plan['planning_time_s'] if isinstance(plan.get('planning_time_s'), (int, float)) else None, '.2f')} ms)"
                     f"</h2><ul class=\"tree\">{_policy_html(plan['policy'], names, sensed, True)}</ul>"
                     f'<p class="muted">bold: the branch taken</p></section>')

    legs = summary.get("legs") or []
    if legs:
        parts.append("<section><h2>Legs</h2>" + _table(
            ("from", "to", "planned m", "straight m", "flown m", "planned s", "flown s"),
            [(_e(g.get("from")), _e(g.get("to")), _num(g.get("planned_length_m")), _num(g.get("straight_length_m")),
              _num(g.get("flown_length_m")), _num(g.get("planned_duration_s")), _num(g.get("flown_duration_s")))
             for g in legs], numeric=(2, 3, 4, 5, 6)) + "</section>")

    assessed = [e for e in events if e.get("kind") == "site_assessed"]
    if assessed:
        rows = []
        for e in assessed:
            m = e.get("metrics") or {}
            verdict = '<span class="good">landable</span>' if e.get("landable") else '<span class="bad">not landable</span>'
            rows.append((_e(e.get("site")) + (" (quick check)" if e.get("quick") else ""), verdict,
                         _e(e.get("reason")), _e(e.get("truth")), _num(m.get("coverage"), ".2f"),
                         _num(m.get("slope_deg")), _num(m.get("max_step_m"), ".3f"), _num(m.get("roughness_m"), ".3f"),
                         _e(e.get("sweeps"))))
        pngs = "".join(f'<img alt="{_e(p.stem)}" src="{_data_uri_png(p)}">'
                       for p in sorted(run_dir.glob("assessment_*.png")))
        parts.append("<section><h2>Site assessments</h2>" + _table(
            ("site", "verdict", "reason", "truth", "coverage", "slope deg", "step m", "rough m", "sweeps"), rows,
            numeric=(4, 5, 6, 7, 8)) + f'<div class="plots">{pngs}</div></section>')

    plots = [p for p in sorted(run_dir.glob("*.png")) if not p.name.startswith("assessment_")]
    if plots:
        parts.append('<section><h2>Plots</h2><div class="plots">' + "".join(
            f'<img alt="{_e(p.stem)}" src="{_data_uri_png(p)}">' for p in plots) + "</div></section>")

    timeline = [e for e in events if e.get("kind") in TIMELINE_KINDS]
    if timeline:
        parts.append(f"<section><h2>Timeline ({len(events)} events, milestones shown)</h2>" + _table(
            ("sim s", "event", ""), [(_num(e.get("t_s")), _e(e.get("kind")), _event_text(e)) for e in timeline],
            numeric=(0,)) + "</section>")
    return _page(f"{scenario}: {outcome}", "\n".join(parts))


# ------------------------------------------------------------------ many runs


def folder_page(folder: Path) -> tuple[str, list[Path]]:
    """The table page of a campaign or a folder of runs, and the run folders it links to."""
    runs_file = folder / RUNS_FILE
    rows, linked = [], []
    if runs_file.exists():
        # In the order the spec expands to, not the order the workers finished in.
        lines = sorted(read_runs(runs_file).values(), key=lambda r: (
            str(r.get("scenario")), _order(r.get("seed")), _order(r.get("truth_draw")), str(r.get("algorithm")),
            _order(r.get("memory_slots"))))
        outcomes = [line.get("outcome") or "error" for line in lines]
        title = f"campaign {folder.name}: {len(lines)} runs"
        for line in lines:
            run_dir = folder / RUNS_FOLDER / str(line["run_id"]).replace("/", "__")
            link = _e(line["run_id"])
            if is_run(run_dir):
                linked.append(run_dir)
                link = f'<a href="{_e(run_dir.relative_to(folder).as_posix())}/{REPORT_FILE}">{link}</a>'
            rows.append((link, _e(line.get("scenario")), _e(line.get("seed")), _e(line.get("truth_draw")),
                         _e(line.get("algorithm")), _e(line.get("memory_slots")), _outcome_cell(line.get("outcome")),
                         _num(line.get("expected_cost")), _num(line.get("actual_cost")), _num(line.get("sim_time_s")),
                         _e(line.get("error") or "")))
        header = ("run", "scenario", "seed", "truth draw", "algorithm", "memory", "outcome", "expected", "actual",
                  "sim s", "error")
        numeric = (7, 8, 9)
    else:
        run_dirs = sorted(p for p in folder.iterdir() if p.is_dir() and is_run(p))
        if not run_dirs:
            raise RunFolderError(f"{folder}: not a run folder, a campaign (runs.jsonl) or a folder of runs")
        title = f"{folder.name}: {len(run_dirs)} runs"
        outcomes = []
        for run_dir in run_dirs:
            s = read_summary(run_dir / SUMMARY_FILE) or {}
            outcomes.append(s.get("outcome", "incomplete"))
            linked.append(run_dir)
            rows.append((f'<a href="{_e(run_dir.name)}/{REPORT_FILE}">{_e(run_dir.name)}</a>', _e(s.get("scenario")),
                         _e(s.get("seed")), _outcome_cell(s.get("outcome", "incomplete")), _e(s.get("landed_site") or "-"),
                         _e(" > ".join(s.get("visited") or []) or "-"), _num(s.get("expected_cost")),
                         _num(s.get("actual_cost")), _num(s.get("sim_time_s"))))
        header = ("run", "scenario", "seed", "outcome", "landed", "visited", "expected", "actual", "sim s")
        numeric = (6, 7, 8)
    counts: dict[str, int] = {}
    for outcome in outcomes:
        counts[outcome] = counts.get(outcome, 0) + 1
    # Plain counts: the outcome colours are for the white table, not the blue banner.
    body = (f'<div class="banner" style="background:#1a5fb4"><h1>{_e(title)}</h1><small>'
            + " &middot; ".join(f"{v} {_e(k)}" for k, v in counts.items()) + "</small></div>"
            + "<section>" + _table(header, rows, numeric=numeric) + "</section>")
    return _page(title, body), linked


def _order(value: Any) -> tuple:
    """A sort key for a number that may be missing from an older or torn line."""
    return (0, value) if isinstance(value, (int, float)) else (1, str(value))


def _outcome_cell(outcome: str | None) -> str:
    color = OUTCOME_COLORS.get(outcome or "", "#5f6368")
    return f'<span style="color:{color};font-weight:bold">{_e(outcome)}</span>'


def write_html_report(folder: str | Path) -> list[Path]:
    """Write `report.html` for a run folder, or for a folder of runs and each run in it; the pages written."""
    folder = Path(folder)
    if not folder.is_dir():
        raise RunFolderError(f"{folder}: no such folder")
    written = []
    if is_run(folder):
        pages = [(folder, run_page(folder))]
    else:
        text, runs = folder_page(folder)
        pages = [(run, run_page(run)) for run in runs] + [(folder, text)]
    for where, text in pages:
        path = where / REPORT_FILE
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(path)
        written.append(path)
    return written


def page_summary(text: str) -> dict[str, Any]:
    """What a page holds, for tests and tools: its external URLs and its CSP."""
    import re

    return {"external_urls": re.findall(r"(?:https?|wss?|ftp)://[^\s\"'<>)]+", text),
            "csp": re.findall(r'http-equiv="Content-Security-Policy" content="([^"]*)"', text)}

