"""Whole missions in MuJoCo: output files, exit statuses, safety monitors, determinism."""
import json
from pathlib import Path

import mujoco
import numpy as np
import pytest

from perception.landable import TOUCHDOWN_ALLOWANCE_M
from planner import solve
from sim.cli.main import main
from sim.mission.executive import DESCENT_FUNNEL_HEIGHT_M, Mission, MissionEnded, plan_mission, run_scenario
from sim.mission.routes import landing_problem
from sim.world.build import build_world
from sim.world.scenario import load_scenario

pytestmark = pytest.mark.slow

SUITE = Path(__file__).resolve().parents[2] / "scenarios" / "regression"
PAPER = SUITE / "paper_blocked_first.toml"
SHORT = SUITE / "high_probability_clear.toml"

SUMMARY_KEYS = {"scenario", "seed", "outcome", "landed_site", "visited", "sensed", "expected_cost",
                "actual_cost", "sim_time_s", "wall_time_s", "touchdown_error_m", "max_tilt_deg", "plan",
                "min_clearance_m", "legs"}
TELEMETRY_KEYS = {"time_s", "position_m", "velocity_mps", "attitude_quat", "body_rates_radps",
                  "setpoint_position_m", "setpoint_velocity_mps", "setpoint_yaw_rad", "motor_thrust_n", "phase"}


def test_run_writes_the_contract_files(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", str(PAPER), "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert SUMMARY_KEYS <= set(summary)
    assert summary["outcome"] == "landed" and summary["landed_site"] == "site2"
    assert summary["visited"] == ["site1", "site2"]
    assert summary["sensed"] == {"site1": "bad", "site2": "good"}
    assert summary["plan"]["policy"]["fly_to"] == 0
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    kinds = [e["kind"] for e in events]
    assert kinds[0] == "mission_start" and kinds[-1] == "mission_end"
    assert kinds.count("site_assessed") == 2 and kinds.count("touchdown") == 1
    assert all(b["t_s"] >= a["t_s"] for a, b in zip(events, events[1:]))
    tel = np.load(out / "telemetry.npz")
    assert TELEMETRY_KEYS <= set(tel.files)
    n = len(tel["time_s"])
    assert tel["position_m"].shape == (n, 3) and tel["motor_thrust_n"].shape == (n, 4)
    assert tel["time_s"][-1] == pytest.approx(summary["sim_time_s"], abs=0.05)
    landed_xy = tel["position_m"][-1, :2]
    assert np.linalg.norm(landed_xy - [36, 14]) < 0.5
    assert summary["min_clearance_m"] is None  # an open field
    assert [(leg["from"], leg["to"]) for leg in summary["legs"]] == [("base", "site1"), ("site1", "site2")]
    plan_event = next(e for e in events if e["kind"] == "plan")
    for leg, (a, b) in zip(summary["legs"], [(0, 1), (1, 2)]):
        assert plan_event["problem"]["fly_cost"][a][b] == pytest.approx(leg["planned_cost"])
        assert leg["flown_length_m"] == pytest.approx(leg["planned_length_m"], rel=0.1)
    assert "site2" in capsys.readouterr().out


def test_bad_scenario_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(PAPER.read_text().replace("[mission]", "[mission]\ncruise_altitude = 3.0"))
    assert main(["run", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "mission.cruise_altitude" in err
    assert main(["run", str(PAPER), "--set", "sites.site1.p_good=1.5"]) == 2


def test_an_output_folder_that_cannot_be_made_exits_2_before_the_world_is_built(tmp_path, capsys, monkeypatch):
    in_the_way = tmp_path / "file"
    in_the_way.write_text("not a folder")

    def no_world(scenario):
        raise AssertionError("the world was built before the output folder was checked")

    monkeypatch.setattr("sim.world.build.build_world", no_world)
    assert main(["run", str(PAPER), "--out", str(in_the_way / "run")]) == 2
    assert f"output folder {in_the_way / 'run'}: cannot be created" in capsys.readouterr().err


def test_tilt_limit_ends_the_run_as_crashed(tmp_path):
    out = tmp_path / "tilt"
    assert main(["run", str(SHORT), "--out", str(out), "--set", "mission.tilt_limit_deg=3"]) == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] == "crashed" and "tilt" in summary["reason"]


def test_time_limit_ends_the_run_as_timeout(tmp_path):
    out = tmp_path / "slow"
    assert main(["run", str(SHORT), "--out", str(out), "--set", "mission.time_limit_s=8"]) == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] == "timeout" and summary["sim_time_s"] < 9.0


def test_body_contact_is_a_crash():
    scenario = load_scenario(SHORT)
    world = build_world(scenario)
    problem, plan, routes = plan_mission(scenario, world)
    mission = Mission(scenario, world, problem, plan, routes)
    # Lay the vehicle on its back on the pad: the rotors touch the ground.
    d = world.data
    d.qpos[2] = world.base_ground_m[2] + 0.03
    d.qpos[3:7] = [0.0, 1.0, 0.0, 0.0]
    mujoco.mj_forward(world.model, d)
    with pytest.raises(MissionEnded) as end:
        mission._monitor(0.0)
    assert end.value.outcome == "crashed" and "body contact" in end.value.reason


def test_touching_a_structure_with_the_feet_is_a_crash_and_clearance_is_geom_to_geom():
    scenario = load_scenario(SHORT, overrides={
        "structures": '[{name = "shed", shape = "box", xy = [-20, -40], size_m = [4, 4, 2]}]'})
    world = build_world(scenario)
    problem, plan, routes = plan_mission(scenario, world)
    mission = Mission(scenario, world, problem, plan, routes)
    d = world.data
    # Hover 0.5 m beside the shed's west wall (x = -22), level: clearance measured, no contact.
    d.qpos[:3] = [-22.5, -40.0, 1.0]
    d.qpos[3:7] = [1.0, 0.0, 0.0, 0.0]
    mujoco.mj_forward(world.model, d)
    mission._monitor(0.0)
    prop_reach_x = 0.1591 + 0.127  # at yaw 0 the propeller discs sit on the diagonals
    assert mission.min_clearance_m == pytest.approx(0.5 - prop_reach_x, abs=0.01)
    # Stand it on the roof: only the feet touch, and that is a crash too.
    d.qpos[:3] = [-20.0, -40.0, 2.0 + world.rest_height_m - 0.002]
    mujoco.mj_forward(world.model, d)
    with pytest.raises(MissionEnded) as end:
        mission._monitor(0.0)
    assert end.value.outcome == "crashed" and "structure_shed" in end.value.reason


def test_same_scenario_twice_same_summary():
    scenario = load_scenario(SUITE / "windy_crate.toml")
    a, b = run_scenario(scenario), run_scenario(scenario)
    for s in (a, b):  # wall-clock measurements are the only allowed difference
        s.pop("wall_time_s")
        s.pop("route_planning_time_s")
        for key in [k for k in s["plan"] if k.startswith("planning_") and k.endswith("time_s")]:
            s["plan"].pop(key)
    assert a == b
    assert a["outcome"] == "landed" and a["sim_time_s"] > 30.0


def _fly(path, compiled: bool, out: Path, scans_from_snapshots: bool = True):
    from sim.record.recorder import Recorder

    scenario = load_scenario(path)
    world = build_world(scenario)
    problem, plan, routes = plan_mission(scenario, world)
    with Recorder(out, world.model) as rec:
        mission = Mission(scenario, world, problem, plan, routes, recorder=rec)
        mission.flight.compiled_ticks = compiled
        mission._scan_from_snapshots = scans_from_snapshots
        summary = mission.run()
        rec.finish(summary)
    for key in ("wall_time_s", "route_planning_time_s"):
        summary.pop(key)
    for key in [k for k in summary["plan"] if k.startswith("planning_") and k.endswith("time_s")]:
        summary["plan"].pop(key)
    sweeps = {path.name: dict(np.load(path)) for path in sorted((out / "sweeps").glob("*.npz"))}
    return summary, dict(np.load(out / "telemetry.npz")), sweeps


def test_scans_at_their_ticks_or_from_snapshots_are_the_same(tmp_path):
    """A world where something besides the vehicle and the rover could move scans at the tick itself
    (a Python tick); with the same world the mission is the same to the bit either way."""
    path = SUITE / "paper_blocked_first.toml"
    snapshot, snapshot_telemetry, snapshot_sweeps = _fly(path, True, tmp_path / "snapshots")
    at_tick, at_tick_telemetry, at_tick_sweeps = _fly(path, True, tmp_path / "ticks", scans_from_snapshots=False)
    assert snapshot == at_tick
    for sweep, arrays in at_tick_sweeps.items():
        for key, values in arrays.items():
            np.testing.assert_array_equal(snapshot_sweeps[sweep][key], values, err_msg=f"{sweep} {key}")


@pytest.mark.parametrize("name", ["paper_blocked_first", "windy_crate", "paper_indoor"])
def test_compiled_ticks_fly_the_mission_python_ticks_fly(name, tmp_path):
    """Estimator noise, the rover's drive (paper_blocked_first), gusts (windy_crate), walls and a
    ceiling near the flight (paper_indoor: the structure clearance): every tick's work in Python, or
    only the ticks that need it (the lidar scanning later from the loop's snapshots), gives the same
    mission to the bit: summary, telemetry and every lidar return."""
    compiled, compiled_telemetry, compiled_sweeps = _fly(SUITE / f"{name}.toml", True, tmp_path / "compiled")
    python, python_telemetry, python_sweeps = _fly(SUITE / f"{name}.toml", False, tmp_path / "python")
    assert compiled == python
    assert compiled["outcome"] == "landed" and compiled["land2goal"]["outcome"] == "arrived"
    if name == "paper_indoor":
        assert compiled["min_clearance_m"] < 1.0  # measured geom to geom
    assert compiled_telemetry.keys() == python_telemetry.keys()
    for key, values in python_telemetry.items():
        np.testing.assert_array_equal(compiled_telemetry[key], values, err_msg=key)
    assert len(python_sweeps) >= 2 and compiled_sweeps.keys() == python_sweeps.keys()
    for sweep, arrays in python_sweeps.items():
        assert arrays["points_m"].shape[0] > 1000
        for key, values in arrays.items():
            np.testing.assert_array_equal(compiled_sweeps[sweep][key], values, err_msg=f"{sweep} {key}")


def test_memory_slot_changes_the_route():
    scenario = load_scenario(SUITE / "memory_slot_route.toml")
    problem = landing_problem(scenario)
    with_memory = solve(problem, memory_slots=1)
    memoryless = solve(problem, memory_slots=0)
    assert with_memory.expected_cost < memoryless.expected_cost - 1.0
    assert memoryless.policy.if_good.__class__.__name__ == "Land"
    assert with_memory.policy.if_good.__class__.__name__ == "FlyTo"


def test_undecidable_site_is_bad_after_one_rescan(tmp_path):
    # A lidar that cannot reach the ground from the scan height sees nothing.
    out = tmp_path / "blind"
    assert main(["run", str(SHORT), "--out", str(out), "--set", "lidar.max_range_m=2.0"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] == "returned_to_base"
    assert summary["sensed"] == {"sure": "bad", "doubtful": "bad"}
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    assert [e["site"] for e in events if e["kind"] == "rescan"] == ["sure", "doubtful"]
    assessed = [e for e in events if e["kind"] == "site_assessed"]
    assert all(e["undecidable"] and e["sweeps"] == 2 and "undecidable after 1 re-scan" in e["reason"]
               for e in assessed)


def test_bench_mission_reports_the_split_and_both_bare_physics_figures(capsys):
    assert main(["bench", "mission", str(SHORT), "--repeat", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["ratio_to_bare_physics"] == pytest.approx(out["realtime_factor"] / out["bare_physics_realtime_factor"])
    assert out["ratio_to_bare_physics_mission_phases"] == pytest.approx(
        out["realtime_factor"] / out["bare_physics_mission_phases_realtime_factor"])
    phases = out["phase_wall_s"]
    assert set(phases) == {"physics", "estimate", "control", "monitors", "lidar", "assessment", "recording", "other"}
    assert sum(phases.values()) == pytest.approx(out["timed_wall_time_s"])
    assert phases["physics"] > 0 and phases["lidar"] > 0 and phases["monitors"] > 0
    if out["rover"]["drive_time_s"]:
        assert out["bare_physics_rover_driving_realtime_factor"] > 0


def _events(folder: Path, kind: str) -> list[dict]:
    lines = [json.loads(t) for t in (folder / "events.jsonl").read_text().splitlines()]
    return [e for e in lines if e["kind"] == kind]


def test_a_descent_blown_off_its_point_climbs_back_and_lands_on_it(tmp_path, capsys):
    """gusty_reapproach: a gust carries the first descent out of its funnel 0.25 m above the lawn, where
    the funnel has narrowed towards the touchdown allowance; the second lands within the allowance."""
    out = tmp_path / "run"
    assert main(["run", str(SUITE / "gusty_reapproach.toml"), "--out", str(out), "--no-plots"]) == 0
    off = _events(out, "descent_off_point")
    assert len(off) == 1 and off[0]["climb_back"] and off[0]["error_m"] > off[0]["bound_m"]
    assert TOUCHDOWN_ALLOWANCE_M < off[0]["bound_m"] < 0.2 and off[0]["height_m"] < DESCENT_FUNNEL_HEIGHT_M
    (touchdown,) = _events(out, "touchdown")
    assert touchdown["t_s"] > off[0]["t_s"] and touchdown["error_m"] < TOUCHDOWN_ALLOWANCE_M
    assert json.loads((out / "summary.json").read_text())["outcome"] == "landed"


def test_descents_that_keep_drifting_end_landing_aborted(tmp_path, capsys):
    """gale_landing_aborted: three descents onto the base pad leave the descent funnel; the mission says so
    (exit 1) instead of touching down 0.9 m off the pad as it did without the guard."""
    out = tmp_path / "run"
    assert main(["run", str(SUITE / "gale_landing_aborted.toml"), "--out", str(out), "--no-plots"]) == 1
    off = _events(out, "descent_off_point")
    assert [e["attempt"] for e in off] == [1, 2, 3] and [e["climb_back"] for e in off] == [True, True, False]
    assert not _events(out, "touchdown")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] == "landing_aborted" and "3 descents left the descent funnel" in summary["reason"]
