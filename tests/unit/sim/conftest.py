"""Scenario builders shared by the sim unit tests."""
from __future__ import annotations

import copy

import pytest

BASE = {
    "name": "unit",
    "seed": 3,
    "world": {"size_m": [120, 120], "terrain": "flat"},
    "base": {"xy": [-45, -45]},
    "goal": {"xy": [35, 35]},
    "planner": {"memory_slots": 0, "land2goal_factor": 3.0},
    "sites": [
        {"name": "site1", "xy": [25, 30], "p_good": 0.6, "sense_cost": 20.0, "land_cost": 40.0,
         "truth": "clear"},
        {"name": "site2", "xy": [40, 15], "p_good": 0.5, "sense_cost": 20.0, "land_cost": 40.0,
         "truth": "clear"},
    ],
}


@pytest.fixture
def raw():
    """A valid scenario as a TOML-shaped dict; tests mutate their own copy."""
    return copy.deepcopy(BASE)
