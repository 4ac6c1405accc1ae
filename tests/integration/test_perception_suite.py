"""The generated perception suite: >= 200 real MuJoCo sites, labels from the generating geometry.

No drawn site is dropped. Sites whose bare-airframe label flips when the
assessor's footprint margin is added (the margin band, found from the
geometry alone) stay in the suite and are scored apart. Fails if fewer than
98 % of the clear-cut sites are decided right, if any site at all (band
included) with an obstacle of 15 cm or more or a slope of 15 deg or more is
called landable when it is not, or if any landable verdict puts the vehicle
on an unsafe touchdown point.
"""
import dataclasses
import json

import mujoco
import pytest

from perception import AssessConfig
from sim.commands.bench_perception import (CATEGORIES, CRITICAL_OBSTACLE_M, CRITICAL_SLOPE_DEG, MIN_CORRECT_FRACTION,
                                           MODEL_PATH, generate_suite, run_suite)
from sim.obstacles import ground_truth_label, vehicle_footprint


@pytest.mark.slow
def test_generated_suite_confusion_matrix():
    result = run_suite(count=220, seed=0)
    s = result.summary()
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
    assert k["correct_fraction"] >= MIN_CORRECT_FRACTION, s["errors"]
    # The critical rule holds over ALL sites, margin band included, checked here case by case.
    for c in result.results:
        critical = c.case.obstacle_m >= CRITICAL_OBSTACLE_M or c.case.slope_deg >= CRITICAL_SLOPE_DEG
        assert not (critical and c.false_landable), (c.case.name, c.case.params, c.reason)
    assert s["critical_false_landable"] == 0, s["errors"]
    assert s["unsafe_touchdowns"] == 0, s["errors"]
    assert s["passed"]
    ceiling = [e["correct_fraction"] for e in s["exact_geometry_ceiling"]]
    assert ceiling == sorted(ceiling, reverse=True) and ceiling[0] <= 1.0
    bins = s["by_truth_limit_usage"]
    assert sum(b["cases"] for b in bins) == s["cases"] and sum(b["wrong"] for b in bins) == len(s["errors"])
    # Noise and pose error really vary over the suite.
    noise = [r.case.range_noise_m for r in result.results]
    assert max(noise) > 0.028 and min(noise) < 0.002
    assert max(r.case.pose_error["position_bias_m"] for r in result.results) > 0.045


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
        # The positional slack of a landable site says the same: it is in the band iff it cannot keep the margin.
        assert (site.position_slack_m is not None) == truth.landable
        if truth.landable:
            assert site.margin_band == (site.position_slack_m < footprint.margin_m)
        flips += site.margin_band
    assert flips >= 1


def test_bench_perception_json_has_the_contract_keys(capsys):
    from sim.cli import main

    status = main(["bench", "perception", "--cases", "9", "--json"])
    s = json.loads(capsys.readouterr().out)
    for key in ("cases", "correct", "false_landable", "false_unlandable", "seconds_per_site"):
        assert key in s
    assert s["cases"] == 9 and s["seconds_per_site"] > 0
    assert s["clear_cut"]["cases"] + s["margin_band"]["cases"] == 9
    assert s["lidar_rays_per_s"] > 0 and s["bare_multiray_rays_per_s"] > s["lidar_rays_per_s"]
    passed = s["clear_cut"]["correct_fraction"] >= MIN_CORRECT_FRACTION and s["critical_false_landable"] == 0
    assert s["passed"] == passed and status == (0 if passed else 1)


def test_bench_perception_prints_its_tables(capsys):
    from sim.cli import main

    status = main(["bench", "perception", "--cases", "9"])
    out = capsys.readouterr().out
    assert status in (0, 1)
    for heading in ("clear-cut (judged", "all sites, band included", "margin band:", "truth limit usage", "category",
                    "M rays/s"):
        assert heading in out
