"""A run folder as readable text (`landsite report DIR`): outcome, sites, costs, flight figures, timeline, files.

Works on finished runs and on interrupted ones (then the events and the
telemetry say how far it got). Reads through `sim.record.runfolder`, as the
HTML pages and the Rerun export do. Formats: docs/recording.md.
"""
from __future__ import annotations

from pathlib import Path

from sim.record.recorder import EVENTS_FILE, SUMMARY_FILE, TELEMETRY_FILE
from sim.record.runfolder import RunFolderError, load_telemetry, read_events, read_summary

TIMELINE_KINDS = ("mission_start", "phase", "sense_start", "site_assessed", "decision", "touchdown",
                  "fault_detected", "fault_response", "mission_end", "recorder_closed")
MAX_TIMELINE_LINES = 60


def _fmt(value, spec: str = ".2f", unit: str = "") -> str:
    return "n/a" if value is None else f"{value:{spec}}{unit}"


def _event_line(event: dict) -> str:
    t = event.get("t_s")
    kind = event.get("kind", "?")
    details = {k: v for k, v in event.items() if k not in ("t_s", "kind", "plan", "problem")}
    if kind == "phase":
        text = f"{details.get('phase')}" + (f" -> {details['target_site']}" if details.get("target_site") else "")
    elif kind == "site_assessed":
        verdict = "landable" if details.get("landable") or details.get("outcome") == "good" else "not landable"
        text = f"{details.get('site')}: {verdict}" + (f" ({details['reason']})" if details.get("reason") else "")
    else:
        text = ", ".join(f"{k}={v}" for k, v in details.items() if not isinstance(v, (dict, list)) or len(str(v)) < 60)
    return f"  {_fmt(t, '7.1f')} s  {kind:<15s} {text}"


def _replan_lines(summary: dict, events: list[dict]) -> list[str]:
    """The replans of a wrong prior map (issue 29) and the structures the prior lacked."""
    lines = []
    names = next((e["sites"] for e in events if e.get("kind") == "mission_start" and "sites" in e), [])
    if summary.get("replans") or summary.get("policy_replans"):
        lines.append(f"  replans    {summary['replans']} of the leg, {summary['policy_replans']} of the policy, "
                     f"longest {1e3 * (summary.get('max_replan_time_s') or 0.0):.1f} ms")
    for e in events:
        if e.get("kind") != "replan":
            continue
        new = e.get("new_length_m")
        text = (f"  replan     {_fmt(e.get('t_s'), '.1f', ' s')} {e.get('scope')}, to {e.get('target_site')}: "
                f"{_fmt(e.get('old_length_m'), '.1f', ' m')} left -> "
                + (f"{new:.1f} m" if new is not None else "no path") + f" in {1e3 * e.get('planning_time_s', 0.0):.1f} ms")
        if e.get("policy"):
            text += f"; new policy {_policy_text(e['policy'], names)}"
        if e.get("reason"):
            text += f" ({e['reason']})"
        lines.append(text)
    for u in summary.get("unmapped") or []:
        seen = "never seen" if u.get("first_seen_s") is None else f"first seen at {u['first_seen_s']:.1f} s"
        lines.append(f"  unmapped   {u['name']}: {seen}, closest approach {_fmt(u.get('min_clearance_m'), '.2f', ' m')}")
    return lines


def _policy_text(node: dict, names: list[str]) -> str:
    """One line: `site1? land site1 : (site2? ...)` — sense, then good branch : bad branch."""
    def name(i: int) -> str:
        return names[i] if 0 <= i < len(names) else f"#{i}"

    if "fly_to" in node:
        return (f"{name(node['fly_to'])}? {_policy_text(node['if_good'], names)} : "
                f"({_policy_text(node['if_bad'], names)})")
    if "land" in node:
        return f"land {name(node['land'])}"
    return "return to base"


def _video_line(path: Path) -> str:
    import av

    try:
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            packets = [p for p in container.demux(stream) if p.size]
            duration_s = float(max((p.pts or 0) for p in packets) * stream.time_base) if packets else 0.0
            return (f"{path.name}: {stream.codec_context.width}x{stream.codec_context.height} "
                    f"{stream.codec_context.name}, {len(packets)} frames, {duration_s:.1f} s, "
                    f"{path.stat().st_size / 1e6:.1f} MB")
    except (av.error.FFmpegError, IndexError) as exc:
        return f"{path.name}: unreadable ({exc})"


def format_report(out_dir: Path, all_events: bool = False) -> tuple[str, bool]:
    """The report text, and whether the run finished."""
    import numpy as np

    from sim.record.plots import tilt_deg

    if not out_dir.is_dir():
        raise RunFolderError(f"{out_dir}: no such folder")
    summary = read_summary(out_dir / SUMMARY_FILE)
    events = read_events(out_dir / EVENTS_FILE)
    if summary is None and not events and not (out_dir / TELEMETRY_FILE).exists():
        raise RunFolderError(f"{out_dir}: not a run folder (no {SUMMARY_FILE}, {EVENTS_FILE} or {TELEMETRY_FILE})")
    telemetry = load_telemetry(out_dir)

    lines = [f"run {out_dir}"]
    finished = summary is not None and summary.get("outcome") != "aborted"
    if summary is None:
        lines.append("  INCOMPLETE: no summary.json (the run was killed or is still going)")
        summary = {}
    scenario = summary.get("scenario") or next((e.get("scenario") for e in events if "scenario" in e), "?")
    lines.append(f"  scenario   {scenario} (seed {summary.get('seed', '?')})")
    if summary:
        outcome = summary.get("outcome", "?")
        landed = summary.get("landed_site")
        lines.append(f"  outcome    {outcome}" + (f" at {landed}" if landed else "")
                     + (f"  ({summary['reason']})" if summary.get("reason") else "")
                     + (f"  error: {summary['error']}" if summary.get("error") else ""))
        sensed = summary.get("sensed") or {}
        truth = summary.get("truth") or {}
        visited = summary.get("visited") or []
        if visited:
            lines.append("  visited    " + " -> ".join(
                f"{name} ({sensed.get(name, '?')}" + (f", truth {truth[name]}" if name in truth else "") + ")"
                for name in visited))
        expected, actual = summary.get("expected_cost"), summary.get("actual_cost")
        if expected is not None or actual is not None:
            delta = f" ({100.0 * (actual - expected) / expected:+.1f} %)" if expected and actual is not None else ""
            lines.append(f"  cost       {_fmt(actual, '.1f')} spent vs {_fmt(expected, '.1f')} expected{delta}")
        sim_s, wall_s = summary.get("sim_time_s"), summary.get("wall_time_s")
        speed = f"  ({sim_s / wall_s:.2f}x real time)" if sim_s and wall_s else ""
        lines.append(f"  time       sim {_fmt(sim_s, '.1f', ' s')}, wall {_fmt(wall_s, '.1f', ' s')}{speed}")
        lines.append(f"  touchdown  error {_fmt(summary.get('touchdown_error_m'), '.3f', ' m')}, "
                     f"max tilt {_fmt(summary.get('max_tilt_deg'), '.1f', ' deg')}")
        for leg in summary.get("legs") or []:
            lines.append(f"  leg        {leg['from']} -> {leg['to']}: planned {leg['planned_length_m']:.1f} m "
                         f"(straight {leg['straight_length_m']:.1f} m), flown {leg['flown_length_m']:.1f} m")
        for f in summary.get("faults") or []:  # injected faults (docs/faults.md)
            when = "never detected" if f.get("detected_s") is None else \
                f"detected {f['detected_s'] - f['start_s']:.1f} s after"
            lines.append(f"  fault      {f['kind']} from {f['start_s']:.1f} s, {when}: {f.get('response', '')}")
        if summary.get("min_clearance_m") is not None:
            lines.append(f"  clearance  closest approach to a structure {summary['min_clearance_m']:.2f} m")
        lines.extend(_replan_lines(summary, events))
        plan = summary.get("plan") or {}
        if plan:
            lines.append(f"  plan       {plan.get('algorithm', '?')}, {plan.get('memory_slots', '?')} memory slots, "
                         f"expected cost {_fmt(plan.get('expected_cost'), '.1f')}, "
                         f"planned in {_fmt(plan.get('planning_time_s'), '.4f', ' s')}")
            if plan.get("policy"):
                names = next((e["sites"] for e in events if e.get("kind") == "mission_start" and "sites" in e),
                             list(summary.get("truth") or {}))
                lines.append(f"  policy     {_policy_text(plan['policy'], names)}")

    if telemetry is not None and len(telemetry.get("time_s", ())):
        t = telemetry["time_s"]
        parts = [f"{len(t)} samples over {t[-1] - t[0]:.1f} s"]
        if "position_m" in telemetry:
            parts.append(f"altitude {telemetry['position_m'][:, 2].min():.1f}..{telemetry['position_m'][:, 2].max():.1f} m")
        if "velocity_mps" in telemetry:
            parts.append(f"max speed {np.linalg.norm(telemetry['velocity_mps'], axis=1).max():.1f} m/s")
        if "attitude_quat" in telemetry:
            parts.append(f"max tilt {tilt_deg(telemetry['attitude_quat']).max():.1f} deg")
        lines.append("  telemetry  " + ", ".join(parts))

    shown = events if all_events else [e for e in events if e.get("kind") in TIMELINE_KINDS]
    if shown:
        lines.append(f"timeline ({len(events)} events" + ("" if all_events else ", milestones shown") + ")")
        lines += [_event_line(e) for e in shown[:MAX_TIMELINE_LINES]]
        if len(shown) > MAX_TIMELINE_LINES:
            lines.append(f"  ... {len(shown) - MAX_TIMELINE_LINES} more (see {EVENTS_FILE})")

    lines.append("files")
    for path in sorted(out_dir.iterdir()):
        if path.suffix == ".mp4":
            lines.append("  " + _video_line(path))
        elif path.is_file() and not path.name.endswith(".tmp"):
            lines.append(f"  {path.name}: {path.stat().st_size / 1e3:.1f} kB")
    return "\n".join(lines), finished
