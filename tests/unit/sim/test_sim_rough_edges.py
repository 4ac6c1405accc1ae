"""The rough edges a new user found (issue 14): each fixed, each checked here."""
from __future__ import annotations

import glob
import json
import os
from pathlib import Path

import numpy as np
import pytest

from sim.cli.main import main
from sim.world.scenario import ScenarioError, load_scenario

ROOT = Path(__file__).resolve().parents[3]
DEMO = ROOT / "scenarios" / "demo.toml"
SHORT = ROOT / "scenarios" / "regression" / "high_probability_clear.toml"


def _unwritable_folder(tmp_path: Path) -> Path:
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    if _refuses(folder):
        return folder
    # Root writes through permissions; procfs refuses new files even to root.
    proc = Path("/proc")
    assert _refuses(proc), "no folder here refuses writes, not even /proc"
    return proc


def _refuses(folder: Path) -> bool:
    try:
        (folder / "landsite-probe").write_bytes(b"")
    except OSError:
        return True
    (folder / "landsite-probe").unlink()
    return False


def test_unwritable_output_folder_is_one_line_exit_2_before_the_world(tmp_path, capsys):
    import time

    folder = _unwritable_folder(tmp_path)
    t0 = time.monotonic()
    assert main(["run", str(SHORT), "--out", str(folder)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot be written" in err[0] and str(folder) in err[0]
    assert time.monotonic() - t0 < 5.0  # failed at once, not after building the world and planning


def test_set_errors_name_the_option_not_the_file():
    for overrides, start in (({"mission.sweep_deg": "1000"}, "--set mission.sweep_deg=1000: "),
                             ({"sites.site1.p_good": "2"}, "--set sites.site1.p_good=2: "),
                             ({"lidar.max_range_m": "-1"}, "--set lidar.max_range_m=-1: "),
                             ({"controller.position.xy_p": "100"}, "--set controller.position.xy_p=100: ")):
        with pytest.raises(Exception) as info:
            load_scenario(DEMO, overrides=overrides)
        assert getattr(info.value, "input_error", False) and str(info.value).startswith(start), str(info.value)
    with pytest.raises(ScenarioError, match=r"demo\.toml: sites\[0\]\.p_good"):  # the file's own fault stays so
        _bad_file(DEMO)


def _bad_file(path: Path):
    import tomllib

    from sim.world.scenario import parse_scenario

    raw = tomllib.loads(path.read_text())
    raw["sites"][0]["p_good"] = 2.0
    return parse_scenario(raw, source=str(path))


def test_memory_slots_above_the_sites_are_capped_everywhere(tmp_path, capsys):
    scenario = load_scenario(SHORT, overrides={"planner.memory_slots": "4"})  # 2 sites: not an error
    assert scenario.planner.memory_slots == 4
    problem = tmp_path / "p.json"
    problem.write_text(json.dumps({"base": {"xy": [0, 0]}, "goal": {"xy": [100, 0]}, "land2goal_factor": 1.0,
                                   "sites": [{"name": "a", "xy": [90, 5], "p_good": 0.5, "sense_cost": 1,
                                              "land_cost": 1}]}))
    assert main(["plan", str(problem), "--memory", "9", "--json"]) == 0
    out = capsys.readouterr()
    assert json.loads(out.out)["memory_slots"] == 1 and "--memory 9 capped at 1" in out.err


def test_a_shallow_slope_site_names_max_slope_deg():
    with pytest.raises(ScenarioError, match=r"slope_deg=8: 8 deg .*assess\.max_slope_deg 10"):
        load_scenario(DEMO, overrides={"sites.site3.slope_deg": "8"})
    load_scenario(DEMO, overrides={"sites.site3.slope_deg": "8", "assess.max_slope_deg": "6"})


def test_limit_messages_never_print_equal_numbers():
    from perception.assess import _reason

    text = _reason("max_step_m", 0.04002, 0.04)
    value, limit = text.split(" m > ")
    assert value.split()[-1] != limit.split()[0] and "max_foot_step_m" in text


def test_coverage_predicted_at_load_time():
    from sim.mission.coverage import predict_coverage
    from sim.mission.run import preflight_warnings

    assert predict_coverage(load_scenario(DEMO)).decidable and preflight_warnings(load_scenario(DEMO)) == []
    for key, value in (("mission.sweep_deg", "30"), ("mission.sweep_time_s", "0.5"), ("mission.scan_height_m", "25")):
        prediction = predict_coverage(load_scenario(DEMO, overrides={key: value}))
        assert not prediction.decidable, (key, prediction)
        text = prediction.warning(load_scenario(DEMO, overrides={key: value}))
        assert f"{key} {value}" in text and f"coverage {prediction.coverage:.2f} < assess.min_coverage 0.70" in text


def test_demo_and_regression_scenarios_hold_clear_preferences():
    from planner import solve
    from sim.mission.routes import landing_problem, plan_routes
    from sim.mission.run import plan_warnings
    from sim.world.geometry import build_prior_map

    for path in [DEMO, *sorted(glob.glob(str(ROOT / "scenarios" / "regression" / "*.toml")))]:
        scenario = load_scenario(path)
        problem = landing_problem(scenario, plan_routes(scenario, build_prior_map(scenario)))
        assert problem.clear_preferences, path
    # Without the demo's penalty they fail, and `run` says so with both costs.
    scenario = load_scenario(DEMO, overrides={"planner.return2base_penalty": "0"})
    problem = landing_problem(scenario, plan_routes(scenario, build_prior_map(scenario)))
    warnings = plan_warnings(scenario, problem, solve(problem))
    assert len(warnings) == 1 and "clear preferences do not hold" in warnings[0] and "evaluated_cost" in warnings[0]


def test_hud_shows_whole_site_names():
    from sim.record.video import HudState, SiteHud, draw_hud

    def frame(name: str) -> np.ndarray:
        image = np.full((360, 640, 3), 90, np.uint8)
        draw_hud(image, HudState(phase="cruise", target_site=None, sites=(SiteHud(name, 0.5),), expected_cost=10.0,
                                 accumulated_cost=1.0), 1.0, "chase", None)
        return image

    assert not np.array_equal(frame("eastslope"), frame("eastslopX"))  # the 9th letter is drawn


def test_interrupted_run_counts_what_was_flown():
    from sim.mission.executive import run_scenario

    def interrupt(phase: str, t_s: float) -> None:
        if t_s >= 8.0:
            raise KeyboardInterrupt

    summary = run_scenario(load_scenario(SHORT), progress=interrupt)
    assert summary["outcome"] == "aborted" and summary["distance_m"] > 5.0
    unfinished = [i for i in summary["cost_items"] if i["where"].endswith("(unfinished)")]
    assert len(unfinished) == 1 and summary["actual_cost"] == pytest.approx(unfinished[0]["cost"])
    assert unfinished[0]["cost"] == pytest.approx(summary["distance_m"], rel=0.05)


def test_limit_messages_name_the_allowance_that_makes_a_value_fail():
    from perception.assess import _reason

    assert _reason("slope_deg", 9.8, 10.0, allowance=0.6) \
        == "slope 9.800 deg + 0.600 deg attitude allowance > 10.000 deg (max_slope_deg)"
    assert _reason("slope_deg", 12.0, 10.0, allowance=0.6) == "slope 12.000 deg > 10.000 deg (max_slope_deg)"
