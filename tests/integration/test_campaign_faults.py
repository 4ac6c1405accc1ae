"""Campaigns that survive (issue 27): real processes killed for real, on 127.0.0.1, no mocks.

- a Dask worker SIGKILLed mid-run: its run goes to the other worker, every run is stored exactly once;
- the Dask scheduler SIGKILLed: `landsite campaign` exits 1 with one line, and the same command resumes
  once a scheduler listens on the same address again;
- two `landsite campaign` processes on one --out: the second refuses with one line, nothing is run or
  written twice, and the lock left by a SIGKILLed holder does not block the next campaign;
- `--dask local`: the LocalCluster's workers end with a SIGKILLed campaign, as the pool's do.

The full-disk cases are in test_disk_full.py (they need the small filesystem fixture).
"""
import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sim.experiments.campaign import LOCK_FILE
from sim.record.runfolder import RUNS_FILE
from tests.integration.procs import alive, children

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]
DASK = Path(sys.executable).with_name("dask")
# Six runs of about 1-3 s of wall time each: enough that a kill after the first lands mid-campaign.
SPEC = f"""
name = "faults"
scenarios = ["{REPO}/scenarios/regression/high_probability_clear.toml"]
seeds = [1, 2, 3]
algorithms = ["ppcp", "assumptive"]
[set]
"mission.cruise_speed_mps" = 8.0
"""
RUNS = 6


@pytest.fixture
def spec_file(tmp_path):
    path = tmp_path / "faults.toml"
    path.write_text(SPEC)
    return path


def _campaign_cmd(spec_file: Path, out: Path, *options: str) -> list[str]:
    return [sys.executable, "-m", "sim.cli.main", "campaign", str(spec_file), "--out", str(out),
            "--runs-per-task", "1", "--no-plots", *options]


def _start(cmd: list[str], **kw) -> subprocess.Popen:
    # Its own session, so a test can kill the whole tree it started and nothing else.
    return subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, env=dict(os.environ, MUJOCO_GL="egl", PYTHONPATH=str(REPO)),
                            **kw)


def _lines(out: Path) -> list[dict]:
    """runs.jsonl, every line parsed (a torn or unparsable line fails the test)."""
    path = out / RUNS_FILE
    if not path.exists():
        return []
    text = path.read_text()
    assert text == "" or text.endswith("\n"), "runs.jsonl ends in a torn line"
    return [json.loads(t) for t in text.splitlines()]


def _count_lines(out: Path) -> int:
    path = out / RUNS_FILE
    return path.read_bytes().count(b"\n") if path.exists() else 0


def _wait_for(condition, timeout_s: float, what: str, proc: subprocess.Popen | None = None) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"{what}: the process ended first (exit {proc.returncode}): "
                                 f"{proc.stderr.read()[-3000:] if proc.stderr else ''}")
        assert time.monotonic() < deadline, f"{what}: not within {timeout_s} s"
        time.sleep(0.05)


def _error_lines(stderr: str) -> list[str]:
    """The stderr lines that are not progress lines (`faults [###...] k/6 runs, ...`)."""
    return [line for line in stderr.splitlines() if line.strip() and not line.startswith("faults [")]


def _assert_every_run_once(out: Path, runs: int = RUNS) -> list[dict]:
    lines = _lines(out)
    ids = [line["run_id"] for line in lines]
    assert len(ids) == runs and len(set(ids)) == runs, ids
    assert all(line["error"] is None and line["outcome"] == "landed" for line in lines), lines
    return lines


def _kill_session(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Cluster:
    """A real `dask scheduler` on 127.0.0.1:port and `dask worker` processes, each in its own session."""

    def __init__(self, folder: Path, port: int):
        self.folder, self.port = folder, port
        self.address = f"tcp://127.0.0.1:{port}"
        self.scheduler: subprocess.Popen | None = None
        self.workers: list[subprocess.Popen] = []

    def _popen(self, args: list[str]) -> subprocess.Popen:
        return subprocess.Popen([str(DASK), *args], cwd=self.folder, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, start_new_session=True,
                                env=dict(os.environ, MUJOCO_GL="egl", PYTHONPATH=str(REPO)))

    def start_scheduler(self) -> None:
        self.scheduler = self._popen(["scheduler", "--host", "127.0.0.1", "--port", str(self.port),
                                      "--no-dashboard"])

    def add_worker(self, name: str) -> None:
        # No nanny: a SIGKILLed worker stays dead, so its runs must go to another worker.
        self.workers.append(self._popen([
            "worker", self.address, "--nthreads", "1", "--no-nanny", "--no-dashboard", "--host", "127.0.0.1",
            "--name", name, "--local-directory", str(self.folder / name)]))

    def wait_for_workers(self, n: int) -> None:
        from distributed import Client

        deadline = time.monotonic() + 90
        while True:  # the scheduler may still be binding its port
            try:
                with Client(self.address, timeout=5) as client:
                    client.wait_for_workers(n, timeout=90)
                    return
            except OSError:
                assert time.monotonic() < deadline, "the dask scheduler did not start"
                time.sleep(0.5)

    def stop(self) -> None:
        for p in [*self.workers, self.scheduler]:
            if p is not None:
                _kill_session(p)


@pytest.fixture
def cluster(tmp_path):
    c = Cluster(tmp_path, _free_port())
    try:
        yield c
    finally:
        c.stop()


def test_a_dask_worker_sigkilled_mid_run_has_its_run_retried_on_another_and_each_run_stored_once(
        spec_file, cluster, tmp_path):
    from distributed import Client

    cluster.start_scheduler()
    cluster.add_worker("w0")
    cluster.add_worker("w1")
    cluster.wait_for_workers(2)
    out = tmp_path / "out"
    proc = _start(_campaign_cmd(spec_file, out, "--dask", cluster.address))
    try:
        with Client(cluster.address, timeout=20) as client:
            pids = client.run(os.getpid)  # worker address -> its process
            _wait_for(lambda: _count_lines(out) >= 1, 180, "a first run stored", proc)
            victim, running = None, ()
            while victim is None:  # a worker in the middle of a run
                assert proc.poll() is None, "the campaign ended before a worker could be killed"
                busy = {a: keys for a, keys in client.processing().items() if keys}
                if busy:
                    victim, running = next(iter(busy.items()))
                else:
                    time.sleep(0.02)
            os.kill(pids[victim], signal.SIGKILL)
            stored_at_kill = _count_lines(out)
            stdout, stderr = proc.communicate(timeout=300)
            assert len(client.scheduler_info()["workers"]) == 1, "the killed worker is still there"
    finally:
        _kill_session(proc)
    assert proc.returncode == 0, stderr[-3000:]
    assert stored_at_kill < RUNS and running, "the kill did not land mid-campaign, on a running task"
    assert _error_lines(stderr) == [], stderr[-3000:]
    _assert_every_run_once(out)


def test_the_dask_scheduler_sigkilled_is_one_line_exit_1_and_the_same_command_resumes(spec_file, cluster, tmp_path):
    cluster.start_scheduler()
    cluster.add_worker("w0")
    cluster.wait_for_workers(1)
    out = tmp_path / "out"
    cmd = _campaign_cmd(spec_file, out, "--dask", cluster.address)
    proc = _start(cmd)
    try:
        _wait_for(lambda: _count_lines(out) >= 1, 180, "a first run stored", proc)
        os.kill(cluster.scheduler.pid, signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        _kill_session(proc)
    errors = _error_lines(stderr)
    assert proc.returncode == 1, stderr[-3000:]
    assert len(errors) == 1 and "Traceback" not in stderr, stderr[-3000:]
    assert errors[0].startswith("landsite: error: lost the Dask scheduler " + cluster.address), errors[0]
    assert str(out / RUNS_FILE) in errors[0] and "run the same command again" in errors[0]
    before = _lines(out)  # whole lines only
    assert 1 <= len(before) < RUNS, len(before)

    cluster.stop()  # the old worker too: the resume runs on a fresh cluster at the same address
    cluster.workers.clear()
    cluster.start_scheduler()
    cluster.add_worker("w1")
    cluster.wait_for_workers(1)
    again = subprocess.run(cmd + ["--json"], cwd=REPO, capture_output=True, text=True, timeout=300,
                           env=dict(os.environ, MUJOCO_GL="egl"))
    assert again.returncode == 0, again.stderr[-3000:]
    assert json.loads(again.stdout)["ran_now"] == RUNS - len(before)
    lines = _assert_every_run_once(out)
    assert lines[:len(before)] == before  # the stored lines untouched, the rest appended


def test_a_second_campaign_on_the_same_folder_refuses_and_a_killed_holder_leaves_no_stale_lock(tmp_path):
    # Twelve runs: the first campaign must still be running when the second has started up and refused.
    spec_file = tmp_path / "twelve.toml"
    spec_file.write_text(SPEC.replace("seeds = [1, 2, 3]", "seeds = [1, 2, 3, 4, 5, 6]"))
    runs = 2 * RUNS
    out = tmp_path / "out"
    cmd = _campaign_cmd(spec_file, out, "--workers", "1")
    first = _start(cmd)
    try:
        lock = out / LOCK_FILE
        _wait_for(lambda: lock.exists() and lock.read_text().strip() == str(first.pid), 120, "the lock taken",
                  first)
        started = time.monotonic()
        second = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120,
                                env=dict(os.environ, MUJOCO_GL="egl"))
        refused_in_s = time.monotonic() - started
        assert second.returncode == 1, second.stderr[-3000:]
        errors = _error_lines(second.stderr)
        assert len(errors) == 1 and "Traceback" not in second.stderr, second.stderr[-3000:]
        assert errors[0] == (f"landsite: error: {out}: another landsite campaign (pid {first.pid}) is running in "
                             f"this folder; nothing was run or written (wait for it to end, or give another --out)")
        assert refused_in_s < 60, "the second campaign should refuse before doing any work"
        assert first.poll() is None, "the first campaign ended before the second was tried"
        # The holder SIGKILLed mid-run: the kernel drops its flock, the lock file stays with its pid.
        _wait_for(lambda: _count_lines(out) >= 1, 180, "a run stored", first)
    finally:
        _kill_session(first)
    before = _lines(out)
    assert len(before) < runs, "the first campaign finished before it was killed"
    assert (out / LOCK_FILE).read_text().strip() == str(first.pid)
    third = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600,
                           env=dict(os.environ, MUJOCO_GL="egl"))
    assert third.returncode == 0, third.stderr[-3000:]
    lines = _assert_every_run_once(out, runs)
    assert lines[:len(before)] == before


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="finds the workers through /proc (Linux)")
def test_sigkill_of_the_campaign_ends_its_local_dask_workers(spec_file, tmp_path):
    """`--dask local`: the LocalCluster's two worker processes are the campaign's children (its nannies and
    scheduler live in the campaign). The campaign alone is SIGKILLed mid-run: the workers must be gone within
    a few seconds, not left waiting for a scheduler that is gone."""
    out = tmp_path / "out"
    proc = _start(_campaign_cmd(spec_file, out, "--dask", "local", "--workers", "2"))
    workers: dict[int, str] = {}
    try:
        def up() -> bool:
            workers.clear()
            workers.update({p: c for p, c in children(proc.pid).items() if "spawn_main" in c})
            return len(workers) == 2 and _count_lines(out) >= 1

        _wait_for(up, 180, "two local workers and a first run", proc)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 8.0
        while time.monotonic() < deadline and any(alive(p) for p in workers):
            time.sleep(0.05)
        left = [p for p in workers if alive(p)]
        assert not left, f"LocalCluster workers {left} outlived their SIGKILLed campaign by 8 s"
    finally:
        for p in workers:  # never leave them behind, whatever the outcome
            if alive(p):
                os.kill(p, signal.SIGKILL)
        _kill_session(proc)
