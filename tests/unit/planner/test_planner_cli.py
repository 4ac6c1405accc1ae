import json

import pytest

from sim.cli.main import main

PROBLEM = {
    "base": {"xy": [0, 0]}, "goal": {"xy": [1000, 1000]}, "land2goal_factor": 5.0,
    "sites": [{"name": "a", "xy": [990, 1012], "p_good": 0.3, "sense_cost": 25.0, "land_cost": 80.0},
              {"name": "b", "xy": [1030, 980], "p_good": 0.7, "sense_cost": 40.0, "land_cost": 120.0},
              {"name": "c", "xy": [960, 1040], "p_good": 0.5, "sense_cost": 15.0, "land_cost": 60.0}],
}


def _write(tmp_path, name, obj):
    path = tmp_path / name
    path.write_text(obj if isinstance(obj, str) else json.dumps(obj))
    return str(path)


def test_plan_json_one_object_per_file(tmp_path, capsys):
    first = _write(tmp_path, "a.json", PROBLEM)
    second = _write(tmp_path, "b.json", {**PROBLEM, "sites": PROBLEM["sites"][:2]})
    assert main(["plan", first, second, "--json", "--memory", "1"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 2
    plans = [json.loads(line) for line in lines]
    assert [p["problem"] for p in plans] == [first, second]
    for plan in plans:
        assert plan["algorithm"] == "ppcp" and plan["memory_slots"] == 1 and plan["converged"]
        assert plan["expected_cost"] == pytest.approx(plan["evaluated_cost"])
        assert "fly_to" in plan["policy"] and plan["clear_preferences"] is True


def test_plan_text_exact_assumptive_and_plot(tmp_path, capsys):
    path = _write(tmp_path, "a.json", PROBLEM)
    out_png = tmp_path / "tree.png"
    assert main(["plan", path, "--plot", str(out_png)]) == 0
    text = capsys.readouterr().out
    assert "ppcp, 0 memory slots, expected cost" in text and "good: land at" in text
    assert out_png.read_bytes()[:4] == b"\x89PNG"
    costs = {}
    for algorithm in ("ppcp", "exact", "assumptive"):
        assert main(["plan", path, "--json", "--algorithm", algorithm]) == 0
        costs[algorithm] = json.loads(capsys.readouterr().out)["expected_cost"]
    assert costs["exact"] == pytest.approx(costs["ppcp"])
    assert costs["assumptive"] >= costs["ppcp"]


def test_plan_time_limit_reports_not_converged(tmp_path, capsys):
    from planner.problem import random_problem

    path = _write(tmp_path, "big.json", random_problem(15, 1004).to_dict())
    assert main(["plan", path, "--json", "--time-limit", "0.000001"]) == 0
    plan = json.loads(capsys.readouterr().out)
    assert plan["converged"] is False and plan["expected_cost"] == pytest.approx(plan["evaluated_cost"])


@pytest.mark.parametrize("text, key", [
    ('{"sites": [{"name": "s", "p_good": 1.5, "sense_cost": 1, "land_cost": 1, "land2goal_cost": 1}],'
     ' "fly_cost": [[0, 1], [1, 0]]}', "sites[0].p_good"),
    ('{"sites": [{"name": "s", "p_good": 0.5, "sense_cost": NaN, "land_cost": 1, "land2goal_cost": 1}],'
     ' "fly_cost": [[0, 1], [1, 0]]}', "sites[0].sense_cost"),
    ('{"sites": [{"name": "s", "p_good": 0.5, "sense_cost": 1, "land_cost": 1, "land2goal_cost": 1}],'
     ' "fly_cost": [[0, 1, 2], [1, 0, 3]]}', "fly_cost"),
    ('{"sites": [{"name": "s", "p_good": 0.5, "sense_cost": 1, "land_cost": 1, "land2goal_cost": 1, "colour": 1}],'
     ' "fly_cost": [[0, 1], [1, 0]]}', "sites[0].colour"),
    ('{"sites": [{"name": "s", "p_good": 0.5, "sense_cost": 1, "land_cost": 1}], "fly_cost": [[0, 1], [1, 0]]}',
     "sites[0].land2goal_cost"),
    ('[1, 2]', "top level"),
])
def test_malformed_problem_exits_2_naming_file_and_key(tmp_path, capsys, text, key):
    good = _write(tmp_path, "good.json", PROBLEM)
    bad = _write(tmp_path, "bad.json", text)
    assert main(["plan", good, bad]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""  # every file is validated before any planning
    assert f"bad.json: {key}" in captured.err and len(captured.err.strip().splitlines()) == 1


def test_clear_preference_warning(tmp_path, capsys):
    obj = {"sites": [{"name": "s", "p_good": 0.5, "sense_cost": 1, "land_cost": 50, "land2goal_cost": 0,
                      "return2base_cost": 1}], "fly_cost": [[0, 10], [10, 0]]}
    assert main(["plan", _write(tmp_path, "p.json", obj), "--json"]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out)["clear_preferences"] is False
    assert "warning" in captured.err and "clear preferences do not hold" in captured.err


def test_bench_planner_quick(capsys):
    status = main(["bench", "planner", "--quick", "--json", "--fig8-scenarios", "2", "--fig8-truths", "5"])
    result = json.loads(capsys.readouterr().out)
    assert status == (0 if result["fig7_all_rows_faster_than_paper"] else 1)
    rows = {(r["sites"], r["memory_slots"]): r for r in result["fig7"]}
    assert set(rows) >= {(5, 0), (10, 0), (15, 0), (5, 1), (10, 1), (15, 1), (20, 0)}
    assert rows[(10, 0)]["paper_mean_ms"] == 32.0 and rows[(10, 0)]["speedup_vs_paper"] > 0
    assert result["fig8"]["runs"] == 10
    assert result["fig8"]["ppcp_expected"] >= result["fig8"]["exact_optimum"] - 1e-6
    assert result["fig9"]["one_slot"]["expected_cost"] < result["fig9"]["memoryless"]["expected_cost"]
    assert all(r["ppcp_equal"] == r["samples"] for r in result["exact_timings"])
