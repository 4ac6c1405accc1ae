"""A run folder as the recorder writes it, from a scripted flight over the demo's terrain."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sim.record.recorder import Recorder
from sim.world.geometry import build_world_geometry
from sim.world.scenario import load_scenario

DEMO = Path(__file__).resolve().parents[3] / "scenarios" / "demo.toml"


@pytest.fixture(scope="session")
def demo_scenario():
    """The demo scenario and its world geometry."""
    scenario = load_scenario(DEMO)
    return scenario, build_world_geometry(scenario)


def scripted_flight(rec: Recorder, scenario, terrain, until_s: float = 40.0) -> None:
    """Base -> site1 (hover, sweep) -> site2 (land), with plausible telemetry."""
    base, s1, s2 = np.array(scenario.base_xy), np.array(scenario.sites[0].xy), np.array(scenario.sites[1].xy)
    legs = [("takeoff", 0, 4, base, base), ("cruise", 4, 20, base, s1), ("sense", 20, 26, s1, s1),
            ("cruise", 26, 30, s1, s2), ("sense", 30, 35, s2, s2), ("land", 35, 40, s2, s2)]
    rec.event(0.0, "mission_start", sites=[s.name for s in scenario.sites])
    last_phase = None
    for t in np.arange(0.0, until_s, 0.02):
        phase, t0, t1, a, b = next(leg for leg in legs if leg[1] <= t < leg[2])
        if phase != last_phase:
            rec.event(t, "phase", phase=phase, target_site=None)
            last_phase = phase
        s = (t - t0) / (t1 - t0)
        xy = a + s * (b - a)
        ground = terrain.height_at(xy)
        z = ground + {"takeoff": 8 * s, "land": 8 * (1 - s)}.get(phase, 8.0)
        yaw = np.pi * s if phase == "sense" else 0.0
        rec.telemetry(t, position_m=[*xy, z], velocity_mps=[*(b - a) / (t1 - t0), 0.0],
                      attitude_quat=[np.cos(yaw / 2), 0.02, 0.0, np.sin(yaw / 2)],
                      body_rates_radps=[0.0, 0.0, 0.3], setpoint_position_m=[*xy, z],
                      setpoint_velocity_mps=[0.0, 0.0, 0.0], setpoint_yaw_rad=yaw,
                      motor_thrust_n=np.full(4, 3.7) + 0.1 * np.sin(t), phase=phase)
        if t == 26.0:
            rec.event(t, "site_assessed", site="site1", landable=False, reason="step 0.4 m")


SUMMARY = {
    "outcome": "landed", "landed_site": "site2", "visited": ["site1", "site2"],
    "sensed": {"site1": "bad", "site2": "good"}, "truth": {"site1": "blocked", "site2": "clear"},
    "expected_cost": 250.0, "actual_cost": 262.5, "sim_time_s": 40.0, "touchdown_error_m": 0.08,
    "max_tilt_deg": 12.0,
    "plan": {"algorithm": "ppcp", "memory_slots": 0, "expected_cost": 250.0, "converged": True,
             "planning_time_s": 0.001,
             "policy": {"fly_to": 0, "if_good": {"land": 0},
                        "if_bad": {"fly_to": 1, "if_good": {"land": 1},
                                   "if_bad": {"fly_to": 2, "if_good": {"land": 2},
                                              "if_bad": {"return_to_base": True}}}}},
}


@pytest.fixture
def fly_script():
    return scripted_flight


@pytest.fixture
def finished_run(tmp_path, demo_scenario):
    scenario, geometry = demo_scenario
    with Recorder(tmp_path, run_info={"scenario": "demo", "seed": 7}) as rec:
        scripted_flight(rec, scenario, geometry.terrain)
        rec.finish(SUMMARY)
    return tmp_path
