"""`landsite tune` as a controls engineer uses it (issue 12), on the real MuJoCo closed loop."""
import json
import math

import numpy as np
import pytest

from controller.gains import load_gains
from sim.cli.main import main
from sim.experiments.tuning import step_response, sweep

pytestmark = pytest.mark.slow


def test_auto_rate_yaw_searches_only_yaw_gains_and_returns_its_best(tmp_path, capsys):
    out, png = tmp_path / "yaw.toml", tmp_path / "auto.png"
    assert main(["tune", "auto", "--loop", "rate", "--axis", "yaw", "--evaluations", "30", "--out", str(out),
                 "--plot", str(png), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["keys"] == ["controller.rate.yaw_p", "controller.rate.yaw_i", "controller.rate.yaw_d"]
    assert len(report["history"]) == report["evaluations"] == 30
    costs = [h["cost"] for h in report["history"]]
    assert report["cost_after"] == min(costs) < report["cost_before"] == costs[0]
    assert report["best_evaluation"] == costs.index(min(costs)) + 1
    assert report["history"][report["best_evaluation"] - 1]["gains"] == report["gains_after"]
    default, tuned = load_gains().flat(), load_gains(out).flat()
    changed = {k for k in default if default[k] != tuned[k]}
    assert changed and changed <= set(report["keys"])
    assert png.stat().st_size > 20_000


def test_auto_with_gains_that_do_not_act_is_an_error_with_numbers(tmp_path, capsys):
    assert main(["tune", "auto", "--loop", "rate", "--axis", "yaw", "--keys", "controller.rate.roll_p",
                 "--evaluations", "3", "--out", str(tmp_path / "x.toml")]) == 2
    err = capsys.readouterr().err
    assert "no searched gain changes the cost" in err and "controller.rate.roll_p: cost" in err
    assert not (tmp_path / "x.toml").exists()


def test_unsettled_step_says_so(capsys):
    assert main(["tune", "step", "--loop", "rate", "--axis", "roll", "--window", "0.1", "--json"]) == 0
    o = json.loads(capsys.readouterr().out)
    assert o["settled"] is False and o["steady_state_error"] is None and o["settling_time_s"] is None
    assert o["window_s"] == pytest.approx(0.1, abs=0.003) and abs(o["final_error"]) > 1.0
    assert main(["tune", "step", "--loop", "rate", "--axis", "roll", "--window", "0.1"]) == 0
    text = capsys.readouterr().out
    assert "not settled" in text and "nan" not in text and "n/a s" not in text


def test_attitude_step_keeps_altitude():
    m = step_response("attitude", "roll", 45.0).metrics
    assert m.settled and m.overshoot_pct < 10
    assert abs(m.max_altitude_change_m) < 0.05  # a collective of hover / cos(45 deg) from the start climbs ~1 m
    assert m.max_altitude_loss_m == pytest.approx(max(0.0, -m.max_altitude_change_m))


def test_track_refuses_a_circle_that_needs_more_tilt_than_allowed(capsys):
    assert main(["tune", "track", "--path", "circle", "--speed", "5"]) == 2
    err = capsys.readouterr().err
    assert "controller.velocity.tilt_max_deg" in err and "40.3 deg exceeds the limit 35 deg" in err
    assert main(["tune", "track", "--path", "circle", "--speed", "5", "--allow-infeasible", "--json"]) == 0
    captured = capsys.readouterr()
    o = json.loads(captured.out)
    assert o["feasible"] is False and o["demand"]["tilt_deg"] == pytest.approx(40.3, abs=0.1)
    assert "warning" in captured.err


def test_step_overlays_gain_sets(tmp_path, capsys):
    png = tmp_path / "cmp.png"
    assert main(["tune", "step", "--loop", "position", "--axis", "x", "--window", "3",
                 "--compare-set", "controller.position.xy_p=1.0", "--compare-set",
                 "controller.position.xy_p=3.0,controller.velocity.xy_p=8", "--plot", str(png), "--json"]) == 0
    o = json.loads(capsys.readouterr().out)
    rises = [o["rise_time_s"]] + [c["rise_time_s"] for c in o["compare"]]
    assert rises[1] > rises[0] > rises[2] and all(c["window_s"] == o["window_s"] for c in o["compare"])
    assert png.stat().st_size > 20_000


def test_sweep_rate_yaw_crossover_is_the_p_gain(tmp_path, capsys):
    res = sweep("rate", "yaw", load_gains(), lines=16)
    # yaw rate loop: L ~ yaw_p / s below the motor lag, so |L| = 1 near yaw_p / (2 pi) = 1.9 Hz
    assert res.figures.crossover_hz == pytest.approx(12.0 / (2 * math.pi), rel=0.15)
    assert 45 < res.figures.phase_margin_deg < 90
    assert res.figures.bandwidth_hz > res.figures.crossover_hz
    assert np.all(np.diff(res.frequencies_hz) > 0)
    png = tmp_path / "bode.png"
    assert main(["tune", "sweep", "--loop", "position", "--axis", "z", "--band", "0.1", "3", "--lines", "10",
                 "--json", "--plot", str(png)]) == 0
    o = json.loads(capsys.readouterr().out)
    assert 0.1 < o["bandwidth_hz"] < 1.5 and png.stat().st_size > 20_000
