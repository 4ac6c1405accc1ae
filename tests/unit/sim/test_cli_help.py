"""The `landsite` command line as a newcomer meets it (issue 26, items 6, 8, 11, 12): help pages that say
what they mean and print without loading the simulator, and usage errors that name the option."""
from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sim.cli.main import build_parser, main

REPO = Path(__file__).resolve().parents[3]
DEMO = REPO / "scenarios" / "demo.toml"


def _pages(parser: argparse.ArgumentParser, name: str = "landsite"):
    yield name, parser.format_help()
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub_name, sub in action.choices.items():
                yield from _pages(sub, f"{name} {sub_name}")


def test_every_help_page_prints_percent_signs_once_and_no_default_none():
    pages = dict(_pages(build_parser()))
    assert len(pages) > 20 and "landsite tune step" in pages and "landsite bench mission" in pages
    for name, text in pages.items():
        assert "%%" not in text, name
        assert "(default: None)" not in text and "(default: [])" not in text, name
    assert "rise time (10-90%)" in " ".join(pages["landsite tune step"].split())
    assert "(default: position)" in pages["landsite tune step"]  # a default not stated in the help is added


def test_help_loads_no_numerics_or_simulator():
    """Every subcommand's parser is built with only argparse and light modules: `--help` does not wait
    for numpy, numba, scipy or MuJoCo (2.2-2.9 s before)."""
    code = ("import sys; from sim.cli.main import build_parser; build_parser(); "
            "print(sorted(m for m in ('numpy', 'numba', 'scipy', 'mujoco', 'matplotlib') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO)
    assert out.stdout.strip() == "[]", out.stdout


def test_help_states_the_real_defaults():
    from sim.experiments.bench import DEFAULT_SCENARIO as CAMPAIGN_DEFAULT
    from sim.experiments.regression import DEFAULT_SUITE
    from sim.mission.bench import DEFAULT_SCENARIO as MISSION_DEFAULT

    pages = dict(_pages(build_parser()))
    flat = {k: " ".join(v.split()) for k, v in pages.items()}
    assert f"(default: {DEFAULT_SUITE.relative_to(REPO)})" in flat["landsite regress"]
    assert f"(default: {CAMPAIGN_DEFAULT.name}," in flat["landsite bench campaign"]
    assert f"(default: {MISSION_DEFAULT.name})" in flat["landsite bench mission"]


@pytest.mark.parametrize("option, expected", [
    ("planer.memory_slots=1", "--set planer.memory_slots=1: planer: unknown key"),
    ("controller.position.xyp=1", "--set controller.position.xyp=1: [controller]: unknown gain controller.position.xyp"),
    ("mission.sweep_deg=1000", "--set mission.sweep_deg=1000: 1000.0 is above the maximum 360.0"),
])
def test_a_bad_set_option_is_blamed_on_the_option(option, expected, tmp_path, capsys):
    assert main(["run", str(DEMO), "--out", str(tmp_path / "run"), "--set", option]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"landsite: error: {expected}"), err
    assert str(DEMO) not in err and "demo.toml" not in err
    assert not (tmp_path / "run").exists()


def test_the_file_s_own_error_stays_the_file_s(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(DEMO.read_text().replace("[base]", "[bsae]", 1))
    assert main(["run", str(bad), "--out", str(tmp_path / "run"), "--set", "planner.memory_slots=1"]) == 2
    assert capsys.readouterr().err.startswith(f"landsite: error: {bad}: ")


@pytest.mark.parametrize("argv", [["run", str(DEMO), "--seed", "-3"], ["regress", "--seed", "-3"],
                                  ["tune", "auto", "--seed", "-1"]])
def test_a_negative_seed_is_a_usage_error_naming_seed(argv, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    assert "argument --seed: must be >= 0" in capsys.readouterr().err


@pytest.mark.parametrize("flag", [["--video-size", "320x240"], ["--fps", "10"]])
def test_video_options_without_video_are_refused(flag, tmp_path, capsys):
    assert main(["run", str(DEMO), "--out", str(tmp_path / "run"), *flag]) == 2
    assert f"{flag[0]} sets up the video, which is off: add --video" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("loop, axis, amplitude, limit", [
    ("velocity", "z", "50", "controller.position.z_vel_max_up_mps"),
    ("velocity", "x", "-30", "controller.position.xy_vel_max_mps"),
    ("attitude", "roll", "60", "controller.velocity.tilt_max_deg"),
    ("rate", "yaw", "500", "controller.attitude.yaw_rate_max_dps"),
    ("position", "z", "-3", "the 2 m hover"),
])
def test_tune_step_beyond_a_limit_is_refused_before_flying(loop, axis, amplitude, limit, capsys):
    assert main(["tune", "step", "--loop", loop, "--axis", axis, "--amplitude", amplitude]) == 2
    err = capsys.readouterr().err
    assert limit in err and "--allow-infeasible" in err, err


def test_a_goal_on_a_steep_hillside_names_the_slope(tmp_path):
    """A 26.6 deg hillside round the goal: the cause is the slope above rover.max_slope_deg, not a lack
    of room (which is what it said)."""
    from sim.world.build import rover_start_xy
    from sim.world.geometry import build_world_geometry
    from sim.world.scenario import ScenarioError, load_scenario

    x = np.linspace(0.0, 1.0, 121)
    np.save(tmp_path / "hillside.npy", np.tile(x, (121, 1)))   # rises 60 m over 120 m to the east: 26.6 deg
    text = DEMO.read_text()
    world = text[text.index("[world]"):].split("\n\n")[0]
    scenario_text = text.replace(world, '[world]\nsize_m = [120, 120]\nterrain = "heightmap"\n'
                                        'heightmap = "hillside.npy"\nrelief_m = 60.0')
    path = tmp_path / "hillside.toml"
    path.write_text(scenario_text)
    scenario = load_scenario(path)
    with pytest.raises(ScenarioError, match=r"goal\.xy: the ground within 10 m of the goal is too steep for the "
                                            r"rover to wait on \(26\.\d deg at the goal, rover\.max_slope_deg 20\)"):
        rover_start_xy(scenario, build_world_geometry(scenario))
