"""The fuzzed readers end to end, through the real `landsite` command in a subprocess: a handful of
generated inputs per command (the in-process tests beside this file run the hundreds). For an input the
reader rejects: exit status 2, stderr exactly one line, `landsite: error: ` and the reader's own message
(file and key), no traceback, and the --out folder never made. For `landsite plan`, an accepted problem
plans: exit 0 and one JSON plan per line. docs/fuzzing.md."""
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from hypothesis import assume, given, settings

from fuzzing import REPO, to_toml
from scenario_docs import REPO_DOCS
from test_fuzz_campaign_spec import spec_texts
from test_fuzz_heightmap import SCENARIO as HM_SCENARIO
from test_fuzz_heightmap import heightmaps
from test_fuzz_problem import problem_texts
from test_fuzz_scenario import scenario_texts
from test_fuzz_set import overrides

# Each example is a process start (1-2 s): few, whatever the profile.
FEW = settings(max_examples=2)


def landsite(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sim.cli.main", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=300, env=dict(os.environ, MUJOCO_GL="egl", PYTHONPATH=str(REPO)))


def assert_rejected(done: subprocess.CompletedProcess, msg: str, out: Path) -> None:
    assert done.returncode == 2, (done.returncode, done.stderr[-3000:])
    assert done.stderr == f"landsite: error: {msg}\n", done.stderr[-3000:]
    assert not out.exists(), f"{out} was made"


@FEW
@given(problem_texts)
def test_landsite_plan_of_a_fuzzed_problem(data):
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "fuzzed.json"
        path.write_bytes(data)
        from planner.problem import LandingProblem

        msg = _message_of(lambda: LandingProblem.load(path))
        done = landsite("plan", str(path), "--json", "--time-limit", "5", cwd=Path(folder))
        if msg is None:
            assert done.returncode == 0, done.stderr[-3000:]
            plans = [json.loads(line) for line in done.stdout.splitlines()]
            assert len(plans) == 1 and plans[0]["problem"] == str(path)
            assert all(line.startswith("landsite: warning: ") for line in done.stderr.splitlines())
        else:
            assert_rejected(done, msg, Path(folder) / "never")


@FEW
@given(scenario_texts)
def test_landsite_run_of_a_fuzzed_scenario(data):
    # The reader's message names the file it read: the same path here and in the subprocess.
    with tempfile.TemporaryDirectory() as folder:
        msg = _rejected_in_place(data, Path(folder) / "fuzzed.toml")
        out = Path(folder) / "out"
        assert_rejected(landsite("run", str(Path(folder) / "fuzzed.toml"), "--out", str(out), cwd=Path(folder)),
                        msg, out)


@FEW
@given(overrides())
def test_landsite_run_with_fuzzed_set_options(case):
    base, items = case
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / base
        path.write_text(to_toml(REPO_DOCS[base]))
        msg = _message_of(lambda: _load_with_set(path, items))
        assume(msg is not None)
        out = Path(folder) / "out"
        args = [arg for item in items for arg in ("--set", item)]
        assert_rejected(landsite("run", str(path), *args, "--out", str(out), cwd=Path(folder)), msg, out)


@FEW
@given(spec_texts)
def test_landsite_campaign_of_a_fuzzed_spec(data):
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "spec.toml"
        path.write_bytes(data)
        from sim.experiments.campaign import load_spec

        cwd = os.getcwd()
        os.chdir(folder)
        try:
            msg = _message_of(lambda: load_spec(path))
        finally:
            os.chdir(cwd)
        assume(msg is not None)
        out = Path(folder) / "out"
        assert_rejected(landsite("campaign", str(path), "--out", str(out), cwd=Path(folder)), msg, out)


@FEW
@given(heightmaps)
def test_landsite_run_of_a_scenario_with_a_fuzzed_heightmap(case):
    suffix, data = case
    with tempfile.TemporaryDirectory() as folder:
        (Path(folder) / f"map{suffix}").write_bytes(data)
        path = Path(folder) / "hm.toml"
        path.write_text(to_toml({**HM_SCENARIO, "world": {**HM_SCENARIO["world"], "heightmap": f"map{suffix}"}}))
        from sim.world.scenario import load_scenario

        msg = _message_of(lambda: load_scenario(path))
        assume(msg is not None)
        out = Path(folder) / "out"
        assert_rejected(landsite("run", str(path), "--out", str(out), cwd=Path(folder)), msg, out)


def _load_with_set(path: Path, items: list[str]):
    from sim.world.scenario import load_scenario, parse_set_options

    return load_scenario(path, overrides=parse_set_options(items))


def _message_of(load) -> str | None:
    try:
        load()
    except Exception as exc:  # noqa: BLE001 - input errors only (the in-process tests hold that)
        assert getattr(exc, "input_error", False), exc
        return str(exc)
    return None


def _rejected_in_place(data: bytes, path: Path) -> str:
    """The in-process reader's message for `data` written at `path` (examples it accepts are skipped)."""
    from sim.world.scenario import load_scenario

    path.write_bytes(data)
    msg = _message_of(lambda: load_scenario(path))
    assume(msg is not None)
    return msg
