"""The mission regression suite (`landsite regress`), as CI runs it: no video."""
from pathlib import Path

import pytest

from sim.cli.main import main
from sim.experiments.regression import DEFAULT_SUITE
from sim.world.scenario import load_scenario

pytestmark = pytest.mark.slow


def test_every_regression_scenario_passes(capsys):
    files = sorted(Path(DEFAULT_SUITE).glob("*.toml"))
    assert len(files) >= 10
    status = main(["regress"])
    out = capsys.readouterr().out
    print(out)
    assert status == 0, out
    assert f"{len(files)}/{len(files)} scenarios pass" in out
    counts = out.rsplit("perceived outcome = truth at ", 1)[1].split()[0]
    agree, sensed = map(int, counts.split("/"))
    # A scenario may declare one site perceived wrong (`perceived_equals_truth = false`: an injected lidar
    # fault leaves a clear site undecidable, so bad); every other sensed site agrees with its truth.
    declared = sum(not load_scenario(f).expect.perceived_equals_truth for f in files)
    assert sensed >= len(files) and sensed - declared <= agree <= sensed


def test_a_wrong_expectation_fails(tmp_path, capsys):
    wrong = tmp_path / "wrong.toml"
    text = (Path(DEFAULT_SUITE) / "high_probability_clear.toml").read_text()
    wrong.write_text(text.replace('landed_site = "sure"', 'landed_site = "doubtful"'))
    assert main(["regress", str(wrong)]) == 1
    assert "landed at sure, expected doubtful" in capsys.readouterr().out


def test_nothing_to_check_is_bad_input(tmp_path, capsys):
    assert main(["regress", str(tmp_path)]) == 2
    assert f"{tmp_path}: no scenario with an [expect] table" in capsys.readouterr().err
