"""Scenario route speeds against the controller's limits (issue 12)."""
import pytest

from controller.gains import load_gains
from sim.world.scenario import MissionConfig, ScenarioError, parse_scenario


def raw(mission=None, controller=None):
    r = {"name": "t", "base": {"xy": [0, 0]}, "goal": {"xy": [10, 10]},
         "sites": [{"name": "a", "xy": [20, 20], "p_good": 0.5, "sense_cost": 1.0, "land_cost": 1.0, "truth": "clear"}]}
    if mission:
        r["mission"] = mission
    if controller:
        r["controller"] = controller
    return r


def test_defaults_are_within_the_default_gains():
    g = load_gains().position
    d = MissionConfig()
    assert d.cruise_speed_mps <= g.xy_vel_max_mps and d.climb_speed_mps <= min(g.z_vel_max_up_mps, g.z_vel_max_down_mps)
    parse_scenario(raw())


@pytest.mark.parametrize("mission, controller, keys", [
    ({"cruise_speed_mps": 12.0}, None, ("mission.cruise_speed_mps", "controller.position.xy_vel_max_mps")),
    ({"climb_speed_mps": 2.5}, None, ("mission.climb_speed_mps", "controller.position.z_vel_max_down_mps")),
    ({"cruise_speed_mps": 6.0}, {"position": {"xy_vel_max_mps": 5.0}},
     ("mission.cruise_speed_mps", "controller.position.xy_vel_max_mps")),
    ({"max_accel_mps2": 8.0}, None, ("mission.max_accel_mps2", "controller.velocity.tilt_max_deg")),
])
def test_speeds_above_the_controller_limits_name_both_keys(mission, controller, keys):
    with pytest.raises(ScenarioError) as err:
        parse_scenario(raw(mission, controller))
    assert all(k in str(err.value) for k in keys)


def test_controller_overrides_raise_the_limit():
    parse_scenario(raw({"cruise_speed_mps": 12.0}, {"position": {"xy_vel_max_mps": 14.0}}))
