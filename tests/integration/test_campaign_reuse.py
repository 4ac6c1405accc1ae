"""Reuse within an instance changes no result: a small campaign flown with each worker reusing what the
runs of one instance share (`sim/campaign/reuse.py`) and flown building everything per run give the
same runs.jsonl lines, wall times aside. The spec mixes generated instances (every bad kind of content,
the rover) with a wrong prior map (replanning on the reused routes' flight space and paths)."""
from pathlib import Path

import pytest

from sim.experiments.campaign import expand_runs, instance_chunks, instance_key, load_spec, run_campaign, run_one
from sim.campaign.reuse import WORKER_CACHE
from sim.record.runfolder import RUNS_FILE, read_runs

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]
SPEC = f"""
name = "reuse"
scenarios = ["{REPO}/scenarios/regression/unmapped_wall.toml"]
truth_draws = 2
algorithms = ["ppcp", "assumptive"]
[generate]
count = 2
sites = 6
seed = 3
scale = 0.25
[set]
"mission.cruise_speed_mps" = 8.0
"""


def _without_wall_times(lines):
    return {rid: {k: v for k, v in line.items() if k != "wall_time_s"} for rid, line in lines.items()}


@pytest.fixture(scope="module")
def spec(tmp_path_factory):
    path = tmp_path_factory.mktemp("spec") / "reuse.toml"
    path.write_text(SPEC)
    return load_spec(path)


def test_a_campaign_with_reuse_writes_the_lines_of_one_without(spec, tmp_path):
    lines = {}
    for reuse in (False, True):
        out = tmp_path / f"reuse_{reuse}"
        result = run_campaign(spec, out, workers=1, runs_per_task=6, plots=False, reuse=reuse)
        assert result.report["failed"] == 0
        lines[reuse] = _without_wall_times(read_runs(out / RUNS_FILE))
    assert len(lines[True]) == len(expand_runs(spec)) == 18
    # The draws change the worlds (or reuse would be trivially right): some run sensed a site bad.
    assert any("bad" in line["sensed"].values() for line in lines[True].values())
    assert lines[True] == lines[False]


def test_runs_reach_a_worker_grouped_by_instance_and_each_instance_is_prepared_once(spec):
    runs = expand_runs(spec)
    chunks = instance_chunks(runs, 4)
    assert all(len({instance_key(r) for r in c}) == 1 for c in chunks)
    assert [r for c in chunks for r in c] == runs
    first = [r for r in runs if r.truth_draw < 2]  # draws 0 and 1 of every instance, in this process
    before = WORKER_CACHE.built
    for run in first:
        assert run_one(run)["error"] is None
    assert WORKER_CACHE.built - before == len({instance_key(r) for r in runs}) == 3
