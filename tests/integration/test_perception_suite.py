"""The generated perception suite: >= 200 real MuJoCo sites, labels from the generating geometry.

No drawn site is dropped. Sites that a 2 cm shift of the footprint or a
limit usage within 10 % of 1 decides are indeterminate (found from the
geometry alone) and stay in the suite; either verdict is accepted there.
Fails if fewer than 98 % of the decided sites are right, if any site at all
with an obstacle of 15 cm or more or a slope of 15 deg or more is called
landable when it is not, or if any landable verdict, landed on for real in
MuJoCo, is an unsafe touchdown. CI runs seed 0; the held-out seeds are
`landsite bench perception --seeds 5-9` (docs/perception.md).
"""
import dataclasses
import json

import mujoco
import numpy as np
import pytest

from perception import AssessConfig
from sim.experiments.perception_suite import (CATEGORIES, CRITICAL_OBSTACLE_M, CRITICAL_SLOPE_DEG, INDETERMINATE_SHIFT_M,
                                              INDETERMINATE_USAGE, MIN_CORRECT_FRACTION, MODEL_PATH, SuiteCase, build_world,
                                              generate_suite, land_vehicle, run_suite)
from sim.world.contents import ground_truth_label, vehicle_footprint


@pytest.fixture(scope="module")
def seed0():
    result = run_suite(count=220, seed=0)
    return result, result.summary()


@pytest.mark.slow
def test_generated_suite_confusion_matrix(seed0):
    result, s = seed0
    k, band = s["clear_cut"], s["margin_band"]
    assert s["cases"] == len(result.results) == 220
    assert {c.case.category for c in result.results} == {name for name, _ in CATEGORIES}
    # Nothing is left out of the headline: clear-cut and band sites make up every case.
    assert k["cases"] + band["cases"] == s["cases"] and band["cases"] >= 1
    assert band["cases"] == sum(c.margin_band for c in result.results)
    assert band["landed"] + band["cautious_unlandable"] + band["correct_unlandable"] + band["false_landable"] \
        == band["cases"]
    for scores in (s, k):
        c = scores["confusion"]
        assert c["truth_landable"]["predicted_landable"] + c["truth_unlandable"]["predicted_unlandable"] \
            == scores["correct"]
        assert c["truth_unlandable"]["predicted_landable"] == scores["false_landable"]
        assert c["truth_landable"]["predicted_unlandable"] == scores["false_unlandable"]
    assert s["false_landable"] == k["false_landable"] + band["false_landable"]
    # Both classes are well represented, so the matrix means something.
    assert k["confusion"]["truth_landable"]["predicted_landable"] >= 50
    assert k["confusion"]["truth_unlandable"]["predicted_unlandable"] >= 80
    # The critical rule holds over ALL sites, margin band included, checked here case by case.
    for c in result.results:
        critical = c.case.obstacle_m >= CRITICAL_OBSTACLE_M or c.case.slope_deg >= CRITICAL_SLOPE_DEG
        assert not (critical and c.false_landable), (c.case.name, c.case.params, c.reason)
    assert s["critical_false_landable"] == 0, s["errors"]
    # The judged figures: decided sites, and every landable verdict landed on for real.
    d, ind = s["decided"], s["indeterminate"]
    assert d["cases"] + ind["cases"] == s["cases"] and ind["cases"] == sum(c.indeterminate for c in result.results)
    # (The 98 % target on the decided sites: test_the_decided_sites_reach_the_target, below.)
    landable_verdicts = [c for c in result.results if c.predicted_landable]
    assert len(s["touchdowns"]) == len(landable_verdicts) >= 50
    assert all(c.touchdown is not None for c in landable_verdicts)
    assert s["unsafe_touchdowns"] == 0, [t for t in s["touchdowns"] if not t["safe"]]
    assert s["seconds_per_site"] < 0.2
    assert s["passed"] == (not s["missed"])
    assert all(m.startswith("decided sites") for m in s["missed"]), s["missed"]  # safety and speed hold
    ceiling = [e["correct_fraction"] for e in s["exact_geometry_ceiling"]]
    assert ceiling == sorted(ceiling, reverse=True) and ceiling[0] <= 1.0
    bins = s["by_truth_limit_usage"]
    assert sum(b["cases"] for b in bins) == s["cases"] and sum(b["wrong"] for b in bins) == len(s["errors"])
    # Noise and pose error really vary over the suite.
    noise = [r.case.range_noise_m for r in result.results]
    assert max(noise) > 0.028 and min(noise) < 0.002
    assert max(r.case.pose_error["position_bias_m"] for r in result.results) > 0.045


@pytest.mark.slow
def test_the_decided_sites_reach_the_target(seed0):
    _, s = seed0
    assert s["decided"]["correct_fraction"] >= MIN_CORRECT_FRACTION, s["errors"]
    assert s["passed"] and s["missed"] == []


def test_every_draw_is_kept_and_the_band_comes_from_the_geometry():
    vehicle_xml = MODEL_PATH.read_text()
    footprint = vehicle_footprint(mujoco.MjModel.from_xml_string(vehicle_xml))
    config = AssessConfig()
    sites = generate_suite(220, 0, vehicle_xml, footprint, config)
    assert len(sites) == 220
    bare = dataclasses.replace(footprint, margin_m=0.0)
    flips = 0
    for site in sites:
        c = site.case
        truth = ground_truth_label(site.features, c.center_xy, c.ground_z, bare, config)
        with_margin = ground_truth_label(site.features, c.center_xy, c.ground_z, footprint, config)
        assert site.truth.landable == truth.landable
        assert site.margin_band == (truth.landable != with_margin.landable)
        # The positional slack of a landable site: the margin it keeps with its touchdown that much inside the
        # circle, so a site in the band (it cannot keep the margin anywhere in the circle) has less.
        assert (site.position_slack_m is not None) == truth.landable
        if truth.landable:
            slack = site.position_slack_m
            assert not site.margin_band or slack < footprint.margin_m
            inside = dataclasses.replace(config, shift_radius_m=config.shift_radius_m - slack)
            assert ground_truth_label(site.features, c.center_xy, c.ground_z,
                                      dataclasses.replace(bare, margin_m=slack), inside).landable
        # Indeterminate from the geometry alone (scoring C): a shift by the assessor's touchdown allowance
        # (the footprint's margin, the same setting) flips the label, or a limit is within 10 %; the previous
        # band is the same with a 2 cm shift.
        near_limit = abs(truth.limit_usage - 1.0) < INDETERMINATE_USAGE
        for shift_m, indeterminate in ((footprint.margin_m, site.indeterminate),
                                       (INDETERMINATE_SHIFT_M, site.indeterminate_2cm)):
            if truth.landable:
                assert indeterminate == (site.position_slack_m < shift_m or near_limit)
            else:
                wider = dataclasses.replace(config, shift_radius_m=config.shift_radius_m + shift_m)
                shifted = ground_truth_label(site.features, c.center_xy, c.ground_z, bare, wider).landable
                assert indeterminate == (shifted or near_limit)
        assert site.allowance_m == footprint.margin_m
        assert site.indeterminate_2cm <= site.indeterminate  # the allowance's band holds the 2 cm band
        flips += site.margin_band
    assert flips >= 1
    assert 1 <= sum(s.indeterminate for s in sites) < 0.2 * len(sites)
    assert sum(s.indeterminate for s in sites) > sum(s.indeterminate_2cm for s in sites)


def _case(category: str, params: dict) -> SuiteCase:
    return SuiteCase(name="t", category=category, center_xy=(1.0, -2.0), ground_z=0.5, params=params,
                     sensor_offset_xy=(0.0, 0.0), altitude_m=5.0, yaw_start_rad=0.0,
                     yaw_rate_radps=np.pi / 2, range_noise_m=0.0, pose_error={}, seed=3)


@pytest.mark.parametrize("category, params, safe, reason", [
    ("flat", {}, True, ""),
    ("crate", {"height_m": 0.3, "size_m": (0.3, 0.3), "offset_xy": (0.0, 0.0)}, False, "body contact"),
    ("slope", {"slope_deg": 25.0, "direction_rad": 0.0}, False, ""),
])
def test_the_touchdown_check_lands_the_real_vehicle(category, params, safe, reason):
    """Flat ground is a safe landing; a crate under the belly or a 25 deg ramp is not."""
    spec, _ = build_world(_case(category, params), MODEL_PATH.read_text())
    model = spec.compile()
    ground = 0.5 + (0.01 + 1.2 * np.tan(np.radians(25.0)) if category == "slope" else 0.0)
    touchdown = land_vehicle(model, (1.0, -2.0, ground), 0.3)
    assert touchdown.safe == safe, touchdown
    assert reason in touchdown.reason
    if safe:
        assert touchdown.settled_tilt_deg < 1.0 and touchdown.error_m < 0.05


def test_bench_perception_json_has_the_contract_keys(capsys):
    from sim.cli.main import main

    status = main(["bench", "perception", "--cases", "9", "--json"])
    s = json.loads(capsys.readouterr().out)
    for key in ("cases", "correct", "false_landable", "false_unlandable", "seconds_per_site"):
        assert key in s
    assert s["cases"] == 9 and s["seconds_per_site"] > 0
    assert s["clear_cut"]["cases"] + s["margin_band"]["cases"] == 9
    assert s["decided"]["cases"] + s["indeterminate"]["cases"] == 9
    assert s["band_2cm"]["decided"]["cases"] + s["band_2cm"]["indeterminate"]["cases"] == 9
    assert s["indeterminate_shift_m"] == vehicle_footprint(mujoco.MjModel.from_xml_path(str(MODEL_PATH))).margin_m
    for key in ("cases", "correct", "correct_fraction"):
        assert key in s["decided"]
    assert "critical_false_landable" in s and "unsafe_touchdowns" in s
    assert s["lidar_rays_per_s"] > 0 and s["bare_multiray_rays_per_s"] > s["lidar_rays_per_s"]
    passed = (s["decided"]["correct_fraction"] >= MIN_CORRECT_FRACTION and s["critical_false_landable"] == 0
              and s["unsafe_touchdowns"] == 0 and s["seconds_per_site"] < 0.2)
    assert s["passed"] == passed and status == (0 if passed else 1)


def test_bench_perception_runs_a_range_of_seeds(capsys):
    from sim.cli.main import main

    status = main(["bench", "perception", "--cases", "9", "--seeds", "1-2", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert list(out["per_seed"]) == ["1", "2"]
    assert out["total"]["cases"] == 18 and out["total"]["seeds"] == [1, 2]
    assert out["total"]["decided"]["cases"] == sum(s["decided"]["cases"] for s in out["per_seed"].values())
    assert status == (0 if all(s["passed"] for s in out["per_seed"].values()) else 1)


@pytest.mark.parametrize("argv", [["--seeds", "9-5"], ["--seeds", "a-b"], ["--seed", "1", "--seeds", "1-2"],
                                  ["--cases", "0"]])
def test_bench_perception_bad_input_is_one_line_and_exit_2(argv, capsys):
    from sim.cli.main import main

    assert main(["bench", "perception", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("landsite: error: --")


def test_bench_perception_prints_its_tables(capsys):
    from sim.cli.main import main

    status = main(["bench", "perception", "--cases", "9"])
    out = capsys.readouterr().out
    assert status in (0, 1)
    for heading in ("decided (judged", "indeterminate (either verdict", "previous band (2 cm shift)",
                    "physical touchdowns", "clear-cut",
                    "all sites", "margin band:", "truth limit usage", "category", "M rays/s"):
        assert heading in out
