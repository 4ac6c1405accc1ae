"""Issue 29 end to end with the physics: wrong prior maps flown by the mission (scan, map, brake, replan)."""
from pathlib import Path

import numpy as np
import pytest

from sim.mission.executive import run_scenario
from sim.world.scenario import load_scenario

pytestmark = pytest.mark.slow

SUITE = Path(__file__).resolve().parents[2] / "scenarios" / "regression"
WALL = SUITE / "unmapped_wall.toml"
SWITCH = SUITE / "unmapped_block_switch.toml"


def test_an_unmapped_wall_is_seen_braked_for_and_flown_around():
    summary = run_scenario(load_scenario(WALL))
    assert summary["outcome"] == "landed" and summary["landed_site"] == "site1"
    assert summary["replans"] >= 1
    assert 0.0 < summary["max_replan_time_s"] < 1.0
    (wall,) = summary["unmapped"]
    assert wall["name"] == "new_wall" and wall["first_seen_s"] is not None
    assert wall["min_clearance_m"] >= 0.3 and summary["min_clearance_m"] >= 0.3
    # the prior's route went through the wall: the flown leg is longer than the planned one
    (leg,) = summary["legs"]
    assert leg["flown_length_m"] > leg["planned_length_m"] + 3.0


def test_the_same_world_with_a_correct_prior_replans_nothing():
    summary = run_scenario(load_scenario(WALL, overrides={"structures.new_wall.in_prior": "true"}))
    assert summary["outcome"] == "landed"
    assert summary["replans"] == 0 and summary["policy_replans"] == 0 and summary["unmapped"] == []


def test_an_unmapped_block_switches_the_policy_to_the_other_site():
    sc = load_scenario(SWITCH)
    summary = run_scenario(sc)
    assert summary["plan"]["policy"]["fly_to"] == sc.site_names.index("site1")  # the prior's first choice
    assert summary["outcome"] == "landed" and summary["landed_site"] == "site2"
    assert summary["visited"] == ["site2"]
    assert summary["policy_replans"] >= 1
    assert all(u["min_clearance_m"] >= 0.3 for u in summary["unmapped"])
    given_up = [leg for leg in summary["legs"] if leg.get("given_up")]
    assert len(given_up) == 1 and given_up[0]["to"] == "site1"
    assert np.isfinite(summary["model_cost"])
