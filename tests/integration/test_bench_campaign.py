"""`landsite bench campaign --spec SPEC --workers 1`: the keys against the bare physics (no timing is
asserted: the figures depend on the machine's load; docs/campaigns.md gives measured ones)."""
from pathlib import Path

import pytest

from sim.experiments.bench import bench_campaign

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]


def test_bench_of_a_spec_on_one_worker_reports_its_ratio_to_the_bare_physics_of_its_worlds(tmp_path):
    spec = tmp_path / "one.toml"
    spec.write_text(f'name = "one"\nscenarios = ["{REPO}/scenarios/regression/high_probability_clear.toml"]\n'
                    'seeds = [1]\nalgorithms = ["ppcp"]\n')
    result = bench_campaign(spec, workers=1, dask=None, runs_per_task=1)
    assert list(result["executors"]) == ["pool_1"]  # one worker asked: the pool is run once
    row = result["executors"]["pool_1"]
    assert result["runs"] == row["runs"] == 1 and row["failed"] == 0 and result["same_runs_on_every_executor"]
    assert row["sim_time_s"] > 0 and result["bare_physics_realtime_factor"] > 0
    assert result["sim_seconds_per_wall_second"] == row["sim_seconds_per_wall_second"] == pytest.approx(
        row["sim_time_s"] / row["wall_time_s"])
    assert result["ratio_to_bare_physics"] == pytest.approx(
        row["sim_seconds_per_wall_second"] / result["bare_physics_realtime_factor"])
    assert result["target_ratio_to_bare_physics"] == 0.6
