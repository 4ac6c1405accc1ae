"""The generated perception suite: >= 200 real MuJoCo sites, labels from the generating geometry.

Fails if fewer than 98 % of the sites are decided right, if any site with an
obstacle of 15 cm or more or a slope of 15 deg or more is called landable,
or if any landable verdict puts the vehicle on an unsafe touchdown point.
"""
import json

import pytest

from sim.commands.bench_perception import CATEGORIES, MIN_CORRECT_FRACTION, run_suite


@pytest.mark.slow
def test_generated_suite_confusion_matrix():
    result = run_suite(count=220, seed=0)
    s = result.summary()
    assert s["cases"] == 220
    assert {c.case.category for c in result.results} == {name for name, _ in CATEGORIES}
    c = s["confusion"]
    assert c["truth_landable"]["predicted_landable"] + c["truth_unlandable"]["predicted_unlandable"] == s["correct"]
    # Both classes are well represented, so the matrix means something.
    assert s["correct"] - c["truth_unlandable"]["predicted_unlandable"] >= 50
    assert c["truth_unlandable"]["predicted_unlandable"] >= 80
    assert s["correct_fraction"] >= MIN_CORRECT_FRACTION, s["errors"]
    assert s["critical_false_landable"] == 0, s["errors"]
    assert s["unsafe_touchdowns"] == 0, s["errors"]
    # Noise and pose error really vary over the suite.
    noise = [r.case.range_noise_m for r in result.results]
    assert max(noise) > 0.028 and min(noise) < 0.002
    assert max(r.case.pose_error["position_bias_m"] for r in result.results) > 0.045


def test_bench_perception_json_has_the_contract_keys(capsys):
    from sim.cli import main

    status = main(["bench", "perception", "--cases", "9", "--json"])
    s = json.loads(capsys.readouterr().out)
    for key in ("cases", "correct", "false_landable", "false_unlandable", "seconds_per_site"):
        assert key in s
    assert s["cases"] == 9 and s["seconds_per_site"] > 0
    assert s["lidar_rays_per_s"] > 0 and s["bare_multiray_rays_per_s"] > s["lidar_rays_per_s"]
    assert status == (0 if s["correct"] / s["cases"] >= MIN_CORRECT_FRACTION and s["critical_false_landable"] == 0 else 1)
