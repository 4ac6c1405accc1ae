"""A scenario's declared-bad site is never landed on: missions through worlds with bad sites of every kind
and size the scenario accepts, on flat ground and in hills with trees near the pad.

Each mission flies to the bad site first (its prior is the higher), sweeps it for real and must sense it
bad, then lands at the clear site. A value the world builder cannot make decisively bad is refused with
exit 2 and one line naming the key and the smallest value that works; that value is then flown too.

CI runs seed 0 on a few of them (a refused value, small and large rubble, a ramp just over the limit, a
crate; flat and hills). Every kind and size on both terrains, on several seeds, is a documented command
(docs/perception.md):

    LANDSITE_BAD_SITE_SEEDS=0-2 MUJOCO_GL=egl .venv/bin/python -m pytest -q tests/integration/test_declared_bad_sites.py
"""
import json
import os
import re

import pytest

from sim.cli.main import main
from tests.integration.declared_bad import TERRAINS, declared_bad_scenario

pytestmark = pytest.mark.slow

# Every kind the scenario accepts and sizes across its ranges (sim/world/scenario.py: rubble_m 0.02-1,
# slope_deg up to 60 and steeper than the assessor's 10 deg limit).
CONTENTS = ([("rough", f"rubble_m = {v}") for v in (0.02, 0.04, 0.06, 0.1, 0.3, 0.4, 1.0)]
            + [("slope", f"slope_deg = {v}") for v in (11.0, 15.0, 30.0, 60.0)]
            + [("blocked", f'obstacle = "{v}"') for v in ("parked_quadrotor", "crate", "rocks")])
CI_CASES = [(("rough", "rubble_m = 0.02"), "flat"), (("rough", "rubble_m = 0.06"), "hills"),
            (("rough", "rubble_m = 0.3"), "hills"), (("slope", "slope_deg = 11.0"), "flat"),
            (("blocked", 'obstacle = "crate"'), "hills")]


def _cases() -> list[tuple]:
    text = os.environ.get("LANDSITE_BAD_SITE_SEEDS")
    if text is None:
        return [(*contents, terrain, 0) for contents, terrain in CI_CASES]
    lo, _, hi = text.partition("-")
    return [(*contents, terrain, seed) for seed in range(int(lo), int(hi or lo) + 1)
            for contents in CONTENTS for terrain in TERRAINS]


def _fly(tmp_path, text: str, capsys):
    path = tmp_path / "s.toml"
    path.write_text(text)
    out = tmp_path / "run"
    status = main(["run", str(path), "--out", str(out), "--no-video"])
    captured = capsys.readouterr()
    return status, captured.err, out


@pytest.mark.parametrize("truth, key_line, terrain, seed", _cases())
def test_a_declared_bad_site_is_never_sensed_good(tmp_path, capsys, truth, key_line, terrain, seed):
    status, err, out = _fly(tmp_path, declared_bad_scenario(truth, key_line, terrain, seed), capsys)
    if status == 2:
        # Refused: one line naming the file and the key, with the smallest value that works; fly that one.
        assert len(err.strip().splitlines()) == 1, err
        key = key_line.split(" = ")[0]
        found = re.search(rf"sites\[0\]\.{key}: \S+ is not decisively bad .* the smallest that works is (\S+)", err)
        assert found, err
        status, err, out = _fly(tmp_path, declared_bad_scenario(truth, f"{key} = {found.group(1)}", terrain, seed), capsys)
    assert status == 0, err
    summary = json.loads((out / "summary.json").read_text())
    # The likelier site is flown to first: sensed there, or (a ramp so tall that the flight maps it within
    # the clearance of its hover point) found unreachable, which is bad as well.
    unreachable = summary["sense_reasons"]["bad"].startswith("unreachable")
    assert summary["visited"][0] == "bad" or (unreachable and "bad" not in summary["visited"]), summary["visited"]
    assert summary["sensed"]["bad"] == "bad", summary["sensed"]
    assert summary["landed_site"] != "bad"
