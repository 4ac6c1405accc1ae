"""Campaign spec, run expansion, truth redraws, the paper generator, runs.jsonl and the statistics
(no missions flown here: tests/integration/test_campaign.py flies them)."""
import json
import math
from pathlib import Path

import numpy as np
import pytest

from sim.cli.main import main
from sim.experiments.campaign import (CampaignError, RunsWriter, build_scenario, expand_runs, load_spec, mean_ci95,
                                      summarize)
from sim.record.runfolder import read_runs
from sim.campaign.generate import GenerateConfig, paper_instance, redraw_truths, truth_seed
from sim.world.scenario import parse_scenario

REPO = Path(__file__).resolve().parents[3]
HPC = REPO / "scenarios" / "regression" / "high_probability_clear.toml"


def _spec(tmp_path, text: str) -> Path:
    path = tmp_path / "spec.toml"
    path.write_text(text)
    return path


def test_runs_are_the_product_with_stable_ids(tmp_path):
    spec = load_spec(_spec(tmp_path, f'scenarios = ["{HPC}", "{HPC.parent}/all_bad*.toml"]\n'
                                     'seeds = {from = 3, count = 2}\ntruth_draws = 1\n'
                                     'algorithms = ["ppcp", "assumptive"]\nmemory_slots = [0, 1]\n'
                                     '[set]\n"mission.cruise_speed_mps" = 7.0\n'))
    runs = expand_runs(spec)
    assert len(runs) == 2 * 2 * 2 * 2 * 2
    assert len({r.run_id for r in runs}) == len(runs)
    assert runs[0].run_id == "high_probability_clear/seed3/truth0/ppcp/m0"
    r = runs[3]  # order: scenario, seed, truth draw, memory slots, algorithm
    assert (r.truth_draw, r.memory_slots, r.algorithm) == (0, 1, "assumptive")
    sc = build_scenario(r)
    assert (sc.seed, sc.planner.algorithm, sc.planner.memory_slots) == (3, "assumptive", 1)
    assert sc.mission.cruise_speed_mps == 7.0


@pytest.mark.parametrize("text, key", [
    ('scenarios = ["{hpc}"]\nseed = [1]\n', "seed: unknown key"),
    ('scenarios = ["{hpc}"]\nalgorithms = ["ppcp", "greedy"]\n', "algorithms[1]"),
    ('scenarios = ["nowhere/*.toml"]\n', "scenarios[0]"),
    ('scenarios = ["{hpc}"]\nseeds = {{from = 0, count = 0}}\n', "seeds.count"),
    # A value from [set] is named as the spec's key, not as the scenario's (whose own value is fine).
    ('scenarios = ["{hpc}"]\n[set]\n"mission.cruise_speed_mps" = 99.0\n', "set.mission.cruise_speed_mps: 99"),
    ('scenarios = ["{hpc}"]\n[set.sites.sure]\np_good = 2.0\n', "set.sites.sure.p_good: 2.0 is above"),
    ('scenarios = ["{hpc}"]\nmemory_slots = [5]\n', "memory_slots"),
    ('[generate]\ncount = 2\nsites = 10\nscale = 0.03\n', "generate.sites"),
    ('[generate]\ncolour = "red"\n', "generate.colour: unknown key"),
])
def test_bad_spec_names_file_and_key_and_exits_2(tmp_path, capsys, text, key):
    path = _spec(tmp_path, text.format(hpc=HPC))
    with pytest.raises(CampaignError, match=r"spec\.toml.*" + key.replace("[", r"\[").replace("]", r"\]")):
        load_spec(path)
    assert main(["campaign", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "spec.toml" in err[0]
    assert not (tmp_path / "out").exists()


def test_unwritable_out_is_an_input_error(tmp_path, capsys):
    path = _spec(tmp_path, f'scenarios = ["{HPC}"]\n')
    (tmp_path / "file").write_text("in the way")
    assert main(["campaign", str(path), "--out", str(tmp_path / "file" / "out")]) == 2
    assert "file/out" in capsys.readouterr().err


def test_truth_redraw_follows_p_good_and_the_seed():
    raw = {"sites": [{"name": f"s{i}", "p_good": p, "truth": "blocked", "obstacle": "crate"}
                     for i, p in enumerate((0.0, 1.0, 0.3))]}
    draws = [redraw_truths(raw, truth_seed("x", 1, d)) for d in range(1, 400)]
    assert raw["sites"][0]["truth"] == "blocked"  # the input is not touched
    assert all(d["sites"][0]["truth"] != "clear" for d in draws)
    assert all(d["sites"][1] == {"name": "s1", "p_good": 1.0, "truth": "clear"} for d in draws)
    good = np.mean([d["sites"][2]["truth"] == "clear" for d in draws])
    assert abs(good - 0.3) < 4 * math.sqrt(0.3 * 0.7 / len(draws))
    kinds = {d["sites"][0]["truth"] for d in draws}
    assert kinds == {"blocked", "slope", "rough"}
    for d in draws:
        s = d["sites"][0]
        assert set(s) - {"name", "p_good", "truth"} == {"blocked": {"obstacle"}, "slope": {"slope_deg"},
                                                        "rough": {"rubble_m"}}[s["truth"]]
    assert redraw_truths(raw, truth_seed("x", 1, 5)) == draws[4]
    assert redraw_truths(raw, truth_seed("y", 1, 5)) != draws[4] or redraw_truths(raw, truth_seed("y", 1, 6)) != draws[5]


def test_paper_instances_are_valid_scaled_worlds():
    cfg = GenerateConfig(count=3, sites=10, seed=4, scale=0.25)
    for i in range(3):
        raw = paper_instance(cfg, i)
        assert raw == paper_instance(cfg, i)
        sc = parse_scenario(raw, source="gen")  # flat, on the map, landing areas apart
        xy = np.array([s.xy for s in sc.sites])
        assert np.all(np.abs(xy - np.array(cfg.goal_xy)) <= 12.5 + 1e-9)
        assert math.dist(sc.base_xy, sc.goal_xy) == pytest.approx(1000 * math.sqrt(2) * 0.25)
        for s in sc.sites:
            assert 2.5 <= s.sense_cost <= 25.0 and 12.5 <= s.land_cost <= 37.5 and 0 <= s.p_good <= 1
    assert paper_instance(cfg, 0) != paper_instance(cfg, 1)


def test_torn_last_line_is_dropped_and_appends_are_whole_lines(tmp_path):
    path = tmp_path / "runs.jsonl"
    w = RunsWriter(path)
    w.append({"run_id": "a", "x": 1})
    w.close()
    with open(path, "ab") as f:
        f.write(b'{"run_id": "b", "x"')  # a kill in the middle of someone else's write
    assert list(read_runs(path)) == ["a"]
    assert path.read_text() == '{"run_id": "a", "x": 1}\n'
    w = RunsWriter(path)
    w.append({"run_id": "b", "x": 2})
    w.close()
    assert [json.loads(t)["run_id"] for t in path.read_text().splitlines()] == ["a", "b"]


def _line(alg, seed, cost, outcome="landed", expected=100.0, error=None):
    return {"run_id": f"s/{seed}/{alg}", "scenario": "s", "seed": seed, "truth_draw": 0, "algorithm": alg,
            "memory_slots": 0, "outcome": None if error else outcome, "expected_cost": None if error else expected,
            "actual_cost": None if error else cost, "sim_time_s": 10.0, "wall_time_s": 1.0, "error": error}


def test_summary_counts_costs_and_pairs_against_ppcp():
    lines = [_line("ppcp", s, 100.0 + s) for s in range(5)]
    lines += [_line("assumptive", s, 110.0 + 2 * s) for s in range(4)]
    lines += [_line("assumptive", 4, 50.0, outcome="crashed"), _line("ppcp", 9, None, error="ValueError: x")]
    r = summarize(lines, planned=12)
    assert (r["runs"], r["finished"], r["failed"]) == (12, 11, 1)
    a, p = r["by_algorithm"]["assumptive"], r["by_algorithm"]["ppcp"]
    assert (a["landed"], a["crashed"], a["cost_runs"]) == (4, 1, 4)
    assert p["failed"] == 1 and p["mean_actual_cost"] == pytest.approx(102.0)
    lo, hi = p["ci95_actual_cost"]
    assert lo < 102.0 < hi and hi - 102.0 == pytest.approx(2.776 * math.sqrt(2.5) / math.sqrt(5), rel=1e-3)
    pair = r["paired"]["assumptive"]
    # Differences 10 + s for s = 0..3; the crashed run has no pair.
    assert pair["pairs"] == 4 and pair["mean_difference"] == pytest.approx(11.5)
    assert pair["ci95"][0] < 11.5 < pair["ci95"][1]
    assert mean_ci95([3.0]) == (3.0, None)


def test_a_scenario_failing_at_world_level_stops_the_campaign_before_anything_is_written(tmp_path, capsys):
    """The rover cannot drive from the goal to a site: the scenario loads, its routes do not. The campaign
    must say so in one line naming the spec and the scenario file (exit 2) and write nothing, not fly
    and record a run error per run."""
    suite = REPO / "scenarios" / "regression"
    text = (suite / "rover_wall_detour.toml").read_text().replace(
        "xy = [10, -5]\nsize_m = [0.4, 70, 3]", "xy = [10, 0]\nsize_m = [0.4, 99, 3]")  # 0.5 m gaps at the map edges
    closed = tmp_path / "closed.toml"
    closed.write_text(text)
    path = _spec(tmp_path, f'scenarios = ["{HPC}", "{closed}"]\nseeds = [1, 2]\n')
    load_spec(path)  # the scenario itself loads: only its world fails
    out = tmp_path / "out"
    assert main(["campaign", str(path), "--out", str(out), "--workers", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "spec.toml" in err[0] and "closed.toml" in err[0] and "the rover cannot drive from the goal to 'yard'" in err[0]
    assert not out.exists()


def test_each_distinct_world_is_built_once(tmp_path):
    """Seeds, truth draws, algorithms and slots share one world on flat terrain; on hills each seed is its own."""
    from sim.experiments.campaign import check_worlds

    spec = load_spec(_spec(tmp_path, f'scenarios = ["{HPC}"]\nseeds = [1, 2, 3]\ntruth_draws = 2\n'
                                     'algorithms = ["ppcp", "assumptive"]\n'))
    assert len(expand_runs(spec)) == 18 and check_worlds(expand_runs(spec)) == 1
    spec = load_spec(_spec(tmp_path, f'scenarios = ["{HPC}"]\nseeds = [1, 2, 3]\n[set]\n"world.terrain" = "hills"\n'))
    assert check_worlds(expand_runs(spec)) == 3
