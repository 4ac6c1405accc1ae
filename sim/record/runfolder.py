"""Reading run folders: the one reader `landsite report`, its HTML pages and `landsite export` share.

A run folder is what `sim.record.recorder.Recorder` writes (docs/recording.md):
`summary.json` (absent while the run goes or after a kill), `events.jsonl`
(a killed run may end mid-line: a torn last line is dropped, anything torn
before it is corruption), `telemetry.npz`, `map.npz`, `sweeps/*.npz`. A
campaign's folder holds `runs.jsonl`, one line per finished run, and with
`--keep-runs` the run folders under `runs/` (docs/campaigns.md).

Every problem with a folder or one of its files is a `RunFolderError` naming
the file: an input error (the CLI prints it on one line and exits 2).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from sim.record.recorder import EVENTS_FILE, SUMMARY_FILE, TELEMETRY_FILE

RUNS_FILE = "runs.jsonl"   # a campaign's finished runs, one JSON line each (CONTRACTS.md section 7)
RUNS_FOLDER = "runs"       # a campaign's kept run folders (`--keep-runs`)


class RunFolderError(ValueError):
    """The folder is not a run folder (or a folder of runs), or one of its files is malformed."""

    input_error = True


def read_text(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except OSError as exc:
        raise RunFolderError(f"{path}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise RunFolderError(f"{path}: not UTF-8 text (byte {exc.start})") from None


def read_events(path: Path) -> list[dict]:
    """The events of `events.jsonl` in order ([] without the file)."""
    events = []
    if not path.exists():
        return events
    lines = read_text(path).splitlines()
    for number, line in enumerate(lines, 1):
        try:
            events.append(json.loads(line))
        except json.JSONDecodeError as exc:
            # A killed run may end mid-line; anything before the last line is corruption.
            if number == len(lines):
                break
            raise RunFolderError(f"{path}: line {number}: not JSON ({exc.msg})") from None
    return events


def read_summary(path: Path) -> dict | None:
    """`summary.json` as a dict, or None without the file (a run still going, or killed)."""
    if not path.exists():
        return None
    try:
        summary = json.loads(read_text(path))
    except json.JSONDecodeError as exc:
        raise RunFolderError(f"{path}: not JSON ({exc.msg} at line {exc.lineno})") from None
    if not isinstance(summary, dict):
        raise RunFolderError(f"{path}: expected a JSON object")
    return summary


def load_npz(path: Path) -> dict[str, np.ndarray] | None:
    """Every array of an `.npz` file, or None without the file."""
    if not path.exists():
        return None
    try:
        with np.load(path) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise RunFolderError(f"{path}: unreadable ({exc})") from None


def load_telemetry(out_dir: Path) -> dict[str, np.ndarray] | None:
    """`telemetry.npz` of a run folder by column, or None without it."""
    return load_npz(Path(out_dir) / TELEMETRY_FILE)


def is_run(path: Path) -> bool:
    """Whether `path` is a run folder (finished, interrupted or still going)."""
    return (path / SUMMARY_FILE).exists() or (path / EVENTS_FILE).exists()


def read_runs(path: Path, cut_torn: bool = True) -> dict[str, dict]:
    """A campaign's finished runs (`runs.jsonl`) by run_id; a torn last line (a kill mid-write) is ignored
    and, with `cut_torn`, cut off the file, so the campaign's next append starts on a fresh line (only the
    campaign holding the folder's lock may cut: another one's last line may be a write in progress)."""
    if not path.exists():
        return {}
    data = path.read_bytes()
    keep = data if data.endswith(b"\n") or not data else data[: data.rfind(b"\n") + 1]
    if cut_torn and len(keep) != len(data):
        with open(path, "r+b") as f:
            f.truncate(len(keep))
    lines: dict[str, dict] = {}
    for n, text in enumerate(keep.decode("utf-8", errors="replace").splitlines(), 1):
        if not text.strip():
            continue
        try:
            obj = json.loads(text)
        except json.JSONDecodeError:
            raise RunFolderError(f"{path}: line {n}: not JSON (not written by landsite campaign?)") from None
        if not isinstance(obj, dict) or "run_id" not in obj:
            raise RunFolderError(f"{path}: line {n}: no run_id")
        lines.setdefault(obj["run_id"], obj)
    return lines
