"""The assessor's touchdown allowance covers the mission's measured touchdown error.

`Footprint.margin_m` (perception.landable.TOUCHDOWN_ALLOWANCE_M) is how far the
vehicle may come down from the point the assessor chose and still stand clear;
the perception suite's indeterminate band is that same shift (scoring C). It
is sized from the regression missions' `touchdown_error_m` (docs/perception.md,
"The touchdown allowance"), so a mission that misses its point by more fails
here, whatever else it does.
"""
import json
from pathlib import Path

import mujoco
import pytest

from perception.landable import TOUCHDOWN_ALLOWANCE_M
from sim.cli.main import main
from sim.experiments.regression import DEFAULT_SUITE
from sim.world.contents import vehicle_footprint
from sim.experiments.perception_suite import MODEL_PATH

pytestmark = pytest.mark.slow


def test_every_regression_touchdown_is_within_the_allowance(capsys):
    files = sorted(Path(DEFAULT_SUITE).glob("*.toml"))
    assert main(["regress", "--json", "-j", "2", *map(str, files)]) in (0, 1)
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines() if line.startswith("{")]
    assert len(rows) == len(files)
    landed = [r for r in rows if r["outcome"] == "landed"]
    assert len(landed) >= 10
    too_far = {r["scenario"]: r["touchdown_error_m"] for r in landed if r["touchdown_error_m"] > TOUCHDOWN_ALLOWANCE_M}
    assert not too_far, f"touchdown error over the {TOUCHDOWN_ALLOWANCE_M} m allowance: {too_far}"
    # The gusty mission is the one the allowance is sized on: it must really need most of it.
    assert max(r["touchdown_error_m"] for r in landed) > 0.5 * TOUCHDOWN_ALLOWANCE_M


def test_the_assessor_and_the_suite_read_the_same_allowance():
    footprint = vehicle_footprint(mujoco.MjModel.from_xml_path(str(MODEL_PATH)))
    assert footprint.margin_m == TOUCHDOWN_ALLOWANCE_M
