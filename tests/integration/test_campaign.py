"""Campaigns end to end: real missions on a process pool, a SIGKILL part way and a resume,
and the same campaign on a real `dask scheduler` with two `dask worker` processes on 127.0.0.1."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sim.experiments.campaign import load_spec, run_campaign
from sim.record.runfolder import RUNS_FILE, read_runs
from tests.integration.procs import alive, children

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]
# About 1 s of wall time per run: one short scenario, its own truth and one redraw, two planners.
SPEC = f"""
name = "tiny"
scenarios = ["{REPO}/scenarios/regression/high_probability_clear.toml"]
seeds = [1]
truth_draws = 1
algorithms = ["ppcp", "assumptive"]
[set]
"mission.cruise_speed_mps" = 8.0
"""
RUNS = 4


def _without_wall_times(lines):
    return {rid: {k: v for k, v in line.items() if k != "wall_time_s"} for rid, line in lines.items()}


@pytest.fixture(scope="module")
def spec_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("spec") / "tiny.toml"
    path.write_text(SPEC)
    return path


@pytest.fixture(scope="module")
def pool_folder(spec_file, tmp_path_factory):
    """The uninterrupted campaign on a 2-process pool: its folder."""
    out = tmp_path_factory.mktemp("pool")
    result = run_campaign(load_spec(spec_file), out, workers=2, runs_per_task=1, plots=True)
    assert result.report["finished"] == RUNS and result.report["failed"] == 0
    return out


@pytest.fixture(scope="module")
def pool_lines(pool_folder):
    """The uninterrupted campaign on a 2-process pool: the reference lines."""
    out = pool_folder
    assert all((out / name).stat().st_size > 0 for name in ("flown_vs_expected.png", "outcome_counts.png"))
    lines = read_runs(out / RUNS_FILE)
    assert len(lines) == RUNS
    # The redraws really change the world: some draw has a bad site, and every run is in one piece.
    assert any(v != "clear" for line in lines.values() for v in line["truth"].values())
    assert all(line["outcome"] == "landed" and line["error"] is None for line in lines.values())
    return lines


def test_report_reads_a_campaign_folder_and_its_page_lists_runs_in_spec_order(pool_folder, pool_lines, capsys):
    """`landsite report DIR` of a campaign prints its table (it said "not a run folder"); the HTML page's
    rows follow the spec's order, not the workers' finishing order, and its banner counts are plain text."""
    from sim.cli.main import main
    from sim.record.html import folder_page

    assert main(["report", str(pool_folder)]) == 0
    out = capsys.readouterr().out
    assert f"campaign {pool_folder.name}: {RUNS}/{RUNS} runs finished, 0 failed" in out
    assert "ppcp" in out and "assumptive" in out
    page, _ = folder_page(pool_folder)
    table = page[page.index("<table"):]
    positions = [table.index(f">{rid}<") for rid in sorted(pool_lines, key=_spec_order(pool_lines))]
    assert positions == sorted(positions)
    banner = page[page.index('class="banner"'):page.index("</div>")]
    assert f"{RUNS} landed" in banner and "<span" not in banner


def _spec_order(lines):
    return lambda rid: (lines[rid]["scenario"], lines[rid]["seed"], lines[rid]["truth_draw"], lines[rid]["algorithm"],
                        lines[rid]["memory_slots"])


def test_sigkill_part_way_then_resume_runs_each_run_once(spec_file, pool_lines, tmp_path):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "sim.cli.main", "campaign", str(spec_file), "--out", str(out), "--workers", "1",
           "--runs-per-task", "1", "--no-plots"]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    runs = out / RUNS_FILE
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if runs.exists() and runs.read_bytes().count(b"\n") >= 1:
                break
            time.sleep(0.05)
    finally:
        # The whole session we started: the campaign and its worker, no cleanup chance.
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    before = runs.read_bytes().count(b"\n")
    assert 1 <= before < RUNS, f"the kill came too late to test a resume ({before} runs)"

    result = run_campaign(load_spec(spec_file), out, workers=2, runs_per_task=1, plots=False, keep_runs=True)
    assert result.report["ran_now"] == RUNS - before
    kept = sorted((out / "runs").glob("*/summary.json"))
    assert len(kept) == RUNS - before
    for path in kept:  # --keep-runs: the run folder `landsite run` would write, its summary = the line
        summary = json.loads(path.read_text())
        line = pool_lines[path.parent.name.replace("__", "/")]
        assert (summary["outcome"], summary["actual_cost"]) == (line["outcome"], line["actual_cost"])
        assert (path.parent / "events.jsonl").stat().st_size > 0
    text = runs.read_text().splitlines()
    ids = [json.loads(t)["run_id"] for t in text]
    assert len(ids) == RUNS and len(set(ids)) == RUNS, ids
    assert _without_wall_times(read_runs(runs)) == _without_wall_times(pool_lines)

    # Once more: nothing is missing, nothing runs, nothing is appended.
    again = run_campaign(load_spec(spec_file), out, workers=1, plots=False)
    assert again.report["ran_now"] == 0 and runs.read_text().splitlines() == text


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="finds the workers through /proc (Linux)")
def test_sigkill_of_the_campaign_ends_its_pool_workers(spec_file, tmp_path):
    """The campaign process alone is SIGKILLed mid-run (not its session): its two pool workers, found by
    their parent pid before the kill, must be gone within a few seconds, not left orphaned."""
    out = tmp_path / "orphans"
    cmd = [sys.executable, "-m", "sim.cli.main", "campaign", str(spec_file), "--out", str(out), "--workers", "2",
           "--runs-per-task", "1", "--no-plots"]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    workers: dict[int, str] = {}
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            workers = {p: c for p, c in children(proc.pid).items() if "spawn_main" in c}
            # Both workers up and a first run finished: the others are in flight.
            if len(workers) == 2 and (out / RUNS_FILE).exists() and (out / RUNS_FILE).read_bytes().count(b"\n"):
                break
            time.sleep(0.05)
        assert proc.poll() is None and len(workers) == 2, "the campaign ended before it could be killed mid-run"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and any(alive(p) for p in workers):
            time.sleep(0.05)
        left = [p for p in workers if alive(p)]
        assert not left, f"pool workers {left} outlived their SIGKILLed campaign by 5 s"
    finally:
        for p in workers:  # never leave them behind, whatever the outcome
            if alive(p):
                os.kill(p, signal.SIGKILL)
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def test_dask_scheduler_and_two_workers_give_the_pool_s_runs(spec_file, pool_lines, tmp_path):
    dask = Path(sys.executable).with_name("dask")
    sched_file = tmp_path / "scheduler.json"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    procs = [subprocess.Popen([str(dask), "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", str(sched_file)], cwd=tmp_path, env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)]
    try:
        deadline = time.monotonic() + 60
        while not sched_file.exists() or not sched_file.read_text().strip():
            assert time.monotonic() < deadline and procs[0].poll() is None, "dask scheduler did not start"
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for i in range(2):
            procs.append(subprocess.Popen(
                [str(dask), "worker", address, "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1",
                 "--name", f"w{i}", "--local-directory", str(tmp_path / f"w{i}")],
                cwd=tmp_path, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                start_new_session=True))
        from distributed import Client

        with Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=90)
            assert len(client.scheduler_info()["workers"]) == 2
        out = tmp_path / "dask"
        result = run_campaign(load_spec(spec_file), out, dask=address, runs_per_task=1, plots=False)
        assert result.report["finished"] == RUNS and "2 workers" in result.report["executor"]
        assert _without_wall_times(read_runs(out / RUNS_FILE)) == _without_wall_times(pool_lines)
    finally:
        for p in reversed(procs):
            os.killpg(p.pid, signal.SIGTERM)
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


def test_regress_on_a_pool_writes_junit(tmp_path, capsys):
    import xml.etree.ElementTree as ET

    from sim.cli.main import main

    good = REPO / "scenarios" / "regression" / "high_probability_clear.toml"
    wrong = tmp_path / "wrong.toml"
    wrong.write_text(good.read_text().replace('name = "high_probability_clear"', 'name = "wrong_site"')
                     .replace('landed_site = "sure"', 'landed_site = "doubtful"'))
    junit = tmp_path / "ci" / "regress.xml"
    assert main(["regress", str(wrong), str(good), "-j", "2", "--junit", str(junit)]) == 1
    out = capsys.readouterr().out
    assert out.index("wrong_site") < out.index("high_probability_clear  ")  # the suite's order, not finish order
    suite = ET.parse(junit).getroot().find("testsuite")
    assert (suite.get("tests"), suite.get("failures")) == ("2", "1")
    cases = {c.get("name"): c for c in suite.findall("testcase")}
    assert set(cases) == {"wrong_site[seed 31]", "high_probability_clear[seed 31]"}
    assert "landed at sure, expected doubtful" in cases["wrong_site[seed 31]"].find("failure").get("message")
    assert cases["high_probability_clear[seed 31]"].find("failure") is None
