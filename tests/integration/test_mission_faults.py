"""Missions with an injected fault (scenarios/regression/fault_*.toml, docs/faults.md), flown through
`landsite run`: what the mission noticed, when, what it did, and where the vehicle ended up. The
regression suite checks each scenario's [expect]; these check the rest: the summary's `faults`, the event
log, the exit status, the response in the world."""
import json
import math
from pathlib import Path

import numpy as np
import pytest

from sim.cli.main import main

pytestmark = pytest.mark.slow
SUITE = Path(__file__).resolve().parents[2] / "scenarios" / "regression"


def _fly(tmp_path, name, extra=""):
    path = SUITE / f"{name}.toml"
    if extra:
        path = tmp_path / f"{name}.toml"
        path.write_text((SUITE / f"{name}.toml").read_text() + extra)
    out = tmp_path / name
    code = main(["run", str(path), "--out", str(out), "--no-video", "--no-plots"])
    summary = json.loads((out / "summary.json").read_text())
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    return code, summary, events


def _one_fault(summary):
    assert len(summary["faults"]) == 1
    return summary["faults"][0]


def _events(events, kind, **match):
    return [e for e in events if e["kind"] == kind and all(e.get(k) == v for k, v in match.items())]


def test_a_rotor_without_thrust_to_go_on_comes_down_where_it_was(tmp_path, capsys):
    code, summary, events = _fly(tmp_path, "fault_motor_emergency")
    assert code == 1 and "emergency_landed" in capsys.readouterr().out
    f = _one_fault(summary)
    assert f["kind"] == "motor_degraded" and 0.5 < f["detected_s"] - f["start_s"] < 3.0
    assert "rotor2" in f["evidence"] and f["response"].startswith("controlled descent where it was")
    assert summary["outcome"] == "emergency_landed" and summary["landed_site"] is None
    assert summary["max_tilt_deg"] < 60.0  # controlled: not the safety monitor's crash
    (response,) = _events(events, "fault_response", action="descend")
    # down under where it stopped: braking from the 8 m/s cruise takes about 10 m
    assert math.dist(response["position_m"][:2], summary["touchdown_m"][:2]) < 15.0
    assert summary["touchdown_m"][2] == pytest.approx(0.0, abs=0.05)  # on the ground, feet down
    assert f"[{summary['touchdown_m'][0]:.1f}, {summary['touchdown_m'][1]:.1f}]" in summary["reason"]


def test_a_rotor_with_thrust_left_returns_to_base_and_an_undetected_fault_is_reported_so(tmp_path):
    late = '\n[[faults]]\nkind = "lidar_dropout"\nstart_s = 200.0\n'  # after the mission: never noticed
    code, summary, events = _fly(tmp_path, "fault_motor_return", late)
    assert code == 0 and summary["outcome"] == "returned_to_base" and summary["visited"] == []
    motor, lidar = summary["faults"]
    assert motor["detected_s"] - motor["start_s"] < 3.0 and motor["response"].startswith("returned to base")
    (detected,) = _events(events, "fault_detected")
    assert detected["motor"] == 2 and detected["efficiency"] == pytest.approx(0.7, abs=0.05)  # injected: 0.7
    assert lidar == {"kind": "lidar_dropout", "start_s": 200.0, "end_s": None, "detected_s": None,
                     "response": "not detected: the mission ended (returned_to_base) before it began"}
    assert math.dist(summary["touchdown_m"][:2], (-30.0, -30.0)) < 0.2
    assert summary["model_cost"] is None  # the policy's branch was left: no model cost to compare with


def test_a_rotor_too_weak_to_hover_crashes_and_the_summary_says_what_was_tried(tmp_path):
    """Efficiency 0.3: thrust-to-weight 0.7, no descent can be controlled; the entry says it was noticed,
    what was tried and how it ended (never a silent crash)."""
    path = tmp_path / "weak.toml"
    path.write_text((SUITE / "fault_motor_emergency.toml").read_text().replace("efficiency = 0.45", "efficiency = 0.3"))
    code = main(["run", str(path), "--out", str(tmp_path / "weak"), "--no-video", "--no-plots"])
    summary = json.loads((tmp_path / "weak" / "summary.json").read_text())
    f = _one_fault(summary)
    assert code == 1 and summary["outcome"] == "crashed" and f["detected_s"] - f["start_s"] < 1.5
    assert f["response"].startswith("controlled descent where it was") and "; then crashed: tilt" in f["response"]


def test_a_drifting_position_estimate_is_told_from_the_velocity_and_ends_the_flight(tmp_path):
    code, summary, events = _fly(tmp_path, "fault_estimate_drift")
    f = _one_fault(summary)
    assert code == 1 and summary["outcome"] == "emergency_landed"
    assert f["kind"] == "estimate_drift" and f["detected_s"] - f["start_s"] < 2.0
    (detected,) = _events(events, "fault_detected")
    assert detected["drift_mps"][0] > 0.15 and abs(detected["drift_mps"][1]) < 0.1  # along x, as injected


@pytest.mark.parametrize("name, words", [("fault_lidar_dropout", "beams aimed within 45 deg"),
                                         ("fault_lidar_bias", "off the prior map's terrain")])
def test_a_site_the_lidar_cannot_sense_is_undecidable_so_bad(tmp_path, name, words):
    code, summary, events = _fly(tmp_path, name)
    f = _one_fault(summary)
    assert code == 0 and summary["landed_site"] == "near"
    assert summary["sensed"] == {"far": "bad", "near": "good"}
    assert "lidar fault" in summary["sense_reasons"]["far"] and words in summary["sense_reasons"]["far"]
    assert _events(events, "rescan", site="far")  # swept back once more, as any undecidable site
    (start,) = _events(events, "sense_start", site="far")
    (assessed,) = _events(events, "site_assessed", site="far")
    assert start["t_s"] <= f["detected_s"] <= assessed["t_s"]  # noticed over the site, from its scans
    assert assessed["undecidable"] and f["response"] == f"could not sense far ({f['response'].split('(')[1]}"
    assert _events(events, "site_assessed", site="near")[0]["landable"]  # the lidar was back by then


def test_a_gust_burst_in_a_descent_is_held_out(tmp_path):
    code, summary, events = _fly(tmp_path, "fault_gust_burst")
    f = _one_fault(summary)
    assert code == 0 and summary["landed_site"] == "far" and summary["touchdown_error_m"] < 0.06
    assert 0.0 < f["detected_s"] - f["start_s"] < 2.0 and "held" in f["response"]
    (hold,) = _events(events, "fault_response", action="hold")
    (touchdown,) = _events(events, "touchdown")
    assert hold["height_m"] > 1.0 and touchdown["t_s"] > 33.0  # stopped up high; landed after the burst ended
    assert not _events(events, "descent_off_point")  # no funnel exits: it stopped before being blown off


def test_healthy_runs_keep_their_monitors_quiet(tmp_path):
    """The regression scenarios in the strongest winds, without faults: no monitor fires, and their
    margins to the thresholds are what docs/faults.md says."""
    for name in ("windy_crate", "gusty_reapproach"):
        code, summary, events = _fly(tmp_path, name)
        assert summary["faults"] == [] and not _events(events, "fault_detected")
        (margins,) = _events(events, "fault_monitors")
        assert max(v for k, v in margins.items() if k not in ("t_s", "kind")) < 1.0, margins


WALL = '\n[[structures]]\nname = "wall"\nshape = "box"\nxy = [-18, -20]\nsize_m = [24, 0.5, 40]\nyaw_deg = 128.5\n'
WALL_ENDS = np.array([[-25.47, -10.61], [-10.53, -29.39]])  # its centre line's ends (24 m at 128.5 deg)


def _crosses(a, b, c, d) -> bool:
    """Segments ab and cd cross (2-D)."""
    side = lambda p, q, r: np.sign((q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]))
    return side(a, b, c) != side(a, b, d) and side(c, d, a) != side(c, d, b)


def test_a_return_from_mid_leg_goes_around_the_structures_between(tmp_path):
    # A 40 m wall across the way from the base to "far": the route out goes round its south end, and the
    # rotor fails well past it, so the straight line home runs through the wall.
    text = (SUITE / "fault_motor_return.toml").read_text().replace("start_s = 10.0", "start_s = 14.0")
    path = tmp_path / "wall.toml"
    path.write_text(text + WALL)
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--no-video", "--no-plots"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    assert summary["outcome"] == "returned_to_base", summary["reason"]
    assert _one_fault(summary)["response"].startswith("returned to base from cruise far")
    (response,) = _events(events, "fault_response", action="return")
    assert _crosses(np.array(response["position_m"][:2]), np.array([-30.0, -30.0]), *WALL_ENDS)
    assert summary["min_clearance_m"] >= 0.3
    assert summary["legs"][-1]["from"] == "here" and summary["legs"][-1]["to"] == "base"
