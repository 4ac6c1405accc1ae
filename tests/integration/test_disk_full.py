"""A run folder on a full disk (issue 26 item 7): one line on stderr, exit 1, no temporary or half-written
file left, what was completely written before kept whole.

The disk is a real one that fills up: a 1 MiB tmpfs mounted for the test (the sandbox runs as root), so
writes fail with ENOSPC as on a full disk. Where mounting is not permitted, the same run goes under an
RLIMIT_FSIZE of 256 KiB (`resource.setrlimit` in the child, SIGXFSZ ignored), where a write beyond it fails
with EFBIG instead (per file, not per disk): the route taken is in the test's user_properties, and the test
is never skipped.
"""
import functools
import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]
# Three sites, three sweeps of about 0.8 MB each: the second does not fit in 1 MiB.
SCENARIO = REPO / "scenarios" / "regression" / "crate_then_clear_three_sites.toml"
LIMIT_BYTES = 1 << 20
# RLIMIT_FSIZE limits each file, not the disk: small enough that the first sweep (0.8 MB) fails.
FILE_LIMIT_BYTES = 256 << 10


def _mount_tmpfs(folder: Path) -> bool:
    folder.mkdir(parents=True, exist_ok=True)
    if shutil.which("mount") is None:
        return False
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={LIMIT_BYTES}", "tmpfs", str(folder)],
                          capture_output=True)
    return done.returncode == 0


def _limit_file_size(limit_bytes: int = FILE_LIMIT_BYTES) -> None:
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # write() then fails with EFBIG instead of killing us
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))


@pytest.fixture
def full_disk(request, tmp_path):
    """(folder on the small disk, "tmpfs" or "rlimit": how it fills up, recorded in the test's report)."""
    disk = tmp_path / "disk"
    if _mount_tmpfs(disk):
        request.node.user_properties.append(("full_disk", "tmpfs, ENOSPC"))
        try:
            yield disk, "tmpfs"
        finally:
            subprocess.run(["umount", str(disk)], check=True)
    else:
        request.node.user_properties.append(("full_disk", "RLIMIT_FSIZE, EFBIG (tmpfs mount not permitted)"))
        yield disk, "rlimit"


def test_full_disk_is_one_line_exit_1_and_nothing_half_written(full_disk):
    disk, how = full_disk
    out = disk / "run"
    env = dict(os.environ, MUJOCO_GL="egl")
    proc = subprocess.run([sys.executable, "-m", "sim.cli.main", "run", str(SCENARIO), "--out", str(out)],
                          cwd=REPO, env=env, capture_output=True, text=True, timeout=600,
                          preexec_fn=_limit_file_size if how == "rlimit" else None)
    err = proc.stderr.strip().splitlines()
    assert proc.returncode == 1, proc.stderr[-3000:]
    assert len(err) == 1, proc.stderr[-3000:]
    why = "No space left on device" if how == "tmpfs" else "File too large"
    assert err[0].startswith("landsite: error: ") and f"cannot write ({why})" in err[0], err[0]
    assert str(out) in err[0]

    files = sorted(p for p in out.rglob("*") if p.is_file())
    assert not [p for p in files if ".tmp" in p.name], files
    names = {p.relative_to(out).as_posix() for p in files}
    assert "events.jsonl" in names and "map.npz" in names, names
    if how == "tmpfs":  # the first sweep fitted, the second did not
        assert "sweeps/sweep_000_s1.npz" in names and "sweeps/sweep_001_s2.npz" not in names, names
    # Every file there is whole: the event log ends on a complete line, every .npz opens, every PNG ends.
    text = (out / "events.jsonl").read_text()
    assert text.endswith("\n") and all(json.loads(line)["kind"] for line in text.splitlines())
    for p in files:
        if p.suffix == ".npz":
            with zipfile.ZipFile(p) as z:
                assert z.testzip() is None, p
            with np.load(p) as arrays:
                for key in arrays.files:
                    arrays[key]
        elif p.suffix == ".png":
            assert p.read_bytes().endswith(b"IEND\xaeB`\x82"), p
        elif p.suffix == ".json":
            json.loads(p.read_text())
    summary = out / "summary.json"
    if summary.exists():  # small enough to fit after the failure: it says how the run ended
        s = json.loads(summary.read_text())
        assert s["outcome"] == "aborted" and why in s["error"]


def _campaign(spec: Path, out: Path, *options: str, preexec_fn=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sim.cli.main", "campaign", str(spec), "--out", str(out),
                           "--workers", "1", "--no-plots", *options], cwd=REPO, env=dict(os.environ, MUJOCO_GL="egl"),
                          capture_output=True, text=True, timeout=600, preexec_fn=preexec_fn)


def _runs_lines(out: Path) -> list[dict]:
    """runs.jsonl parsed line by line: only whole lines (a torn or unparsable one fails the test)."""
    text = (out / "runs.jsonl").read_text()
    assert text == "" or text.endswith("\n"), "runs.jsonl ends in a torn line"
    return [json.loads(t) for t in text.splitlines()]


def _assert_resumed(out: Path, before: list[dict], runs: int) -> None:
    lines = _runs_lines(out)
    ids = [line["run_id"] for line in lines]
    assert len(ids) == runs and len(set(ids)) == runs, ids
    assert lines[:len(before)] == before and all(line["error"] is None for line in lines)


def test_campaign_on_a_full_disk_is_one_line_exit_1_and_runs_jsonl_stays_whole(full_disk, tmp_path):
    """The disk is full when the campaign appends its first run line (on the rlimit route: a 256-byte file
    size limit, room for the pool's semaphores, not for a run line): runs.jsonl keeps only whole lines (none
    here), no temporary file is left, one line on stderr, exit 1. With room again, the same command runs
    every run, each once."""
    disk, how = full_disk
    spec = tmp_path / "spec.toml"
    spec.write_text(f'scenarios = ["{REPO}/scenarios/regression/high_probability_clear.toml"]\nseeds = [1, 2]\n')
    out = disk / "campaign"
    out.mkdir(parents=True)
    if how == "tmpfs":  # fill the disk to the last byte
        try:
            with open(disk / "filler", "wb", buffering=0) as f:
                while True:
                    f.write(b"\0" * 256)
        except OSError:
            pass
    env = dict(os.environ, MUJOCO_GL="egl")
    proc = subprocess.run([sys.executable, "-m", "sim.cli.main", "campaign", str(spec), "--out", str(out),
                           "--workers", "1"], cwd=REPO, env=env, capture_output=True, text=True, timeout=600,
                          preexec_fn=functools.partial(_limit_file_size, 256) if how == "rlimit" else None)
    err = [line for line in proc.stderr.strip().splitlines() if line.startswith("landsite")]
    assert proc.returncode == 1, proc.stderr[-3000:]
    assert len(err) == 1 and "runs.jsonl: cannot write" in err[0], proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr
    assert not [p for p in out.rglob("*") if ".tmp" in p.name]
    before = _runs_lines(out)

    if how == "tmpfs":
        (disk / "filler").unlink()
    again = _campaign(spec, out)  # the rlimit route: the same command without the limit
    assert again.returncode == 0, again.stderr[-3000:]
    _assert_resumed(out, before, runs=2)


def test_campaign_keeping_run_folders_on_a_full_disk_stops_with_one_line_and_resumes(full_disk, tmp_path):
    """--keep-runs on the small disk: a run's folder (its telemetry and sweeps, written in the pool worker)
    does not fit. The run is not stored as a failed run (it would never be flown again): the campaign stops,
    one line naming the file that did not fit, exit 1, runs.jsonl whole. With room again (the tmpfs grown, or
    the file size limit lifted) the same command flies what is missing, each run once, and every kept
    folder holds a whole run."""
    disk, how = full_disk
    spec = tmp_path / "spec.toml"
    spec.write_text(f'scenarios = ["{REPO}/scenarios/regression/high_probability_clear.toml"]\nseeds = [1, 2]\n')
    out = disk / "campaign"
    proc = _campaign(spec, out, "--keep-runs", preexec_fn=_limit_file_size if how == "rlimit" else None)
    err = [line for line in proc.stderr.strip().splitlines() if line.startswith("landsite")]
    assert proc.returncode == 1, proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr and len(err) == 1, proc.stderr[-3000:]
    why = "No space left on device" if how == "tmpfs" else "File too large"
    assert err[0].startswith(f"landsite: error: {out / 'runs'}/") and f"cannot write ({why})" in err[0], err[0]
    assert "the campaign stopped" in err[0] and str(out / "runs.jsonl") in err[0], err[0]
    before = _runs_lines(out)
    assert len(before) < 2 and all(line["error"] is None for line in before), before

    if how == "tmpfs":
        subprocess.run(["mount", "-o", f"remount,size={64 << 20}", str(disk)], check=True)
    again = _campaign(spec, out, "--keep-runs")
    assert again.returncode == 0, again.stderr[-3000:]
    _assert_resumed(out, before, runs=2)
    for line in _runs_lines(out):
        summary = json.loads((out / "runs" / line["run_id"].replace("/", "__") / "summary.json").read_text())
        assert (summary["outcome"], summary["actual_cost"]) == (line["outcome"], line["actual_cost"])


def test_campaign_whose_runs_jsonl_cannot_be_synced_is_one_line_exit_1(tmp_path):
    """fsync of runs.jsonl fails when the campaign closes it (a real failure, not an injected one: the kernel
    refuses to sync /dev/null, EINVAL, as a failing disk or a network filesystem refuses with EIO or ENOSPC).
    One line naming the file, exit 1, no traceback; with a real file again the same command goes on."""
    spec = tmp_path / "spec.toml"
    spec.write_text(f'scenarios = ["{REPO}/scenarios/regression/high_probability_clear.toml"]\nseeds = [1]\n')
    out = tmp_path / "campaign"
    out.mkdir()
    (out / "runs.jsonl").symlink_to(os.devnull)
    proc = _campaign(spec, out)
    err = [line for line in proc.stderr.strip().splitlines() if line.startswith("landsite")]
    assert proc.returncode == 1, proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr and len(err) == 1, proc.stderr[-3000:]
    assert err[0].startswith(f"landsite: error: {out / 'runs.jsonl'}: cannot be synced to disk (Invalid argument)")

    (out / "runs.jsonl").unlink()
    again = _campaign(spec, out)
    assert again.returncode == 0, again.stderr[-3000:]
    _assert_resumed(out, [], runs=1)
