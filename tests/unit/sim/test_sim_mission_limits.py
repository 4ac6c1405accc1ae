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


def windy(mean, gust, controller=None):
    r = raw(controller=controller)
    r["wind"] = {"mean_mps": list(mean), "gust_mps": gust}
    return r


def test_wind_beyond_the_vehicle_s_authority_is_an_input_error_with_the_numbers():
    """Issue 26's case: mean [12, -6] m/s, 4 m/s gusts: 21.4 m/s (mean + 2 gust sigmas) needs 43.7 deg of
    tilt to hold position against a 35 deg limit (the run had it pinned there, then crashed)."""
    with pytest.raises(ScenarioError) as err:
        parse_scenario(windy((12, -6), 4.0), source="w.toml")
    msg = str(err.value)
    assert msg.startswith("w.toml: wind.gust_mps: beyond the vehicle's authority")
    for number in ("13.4 m/s", "21.4 m/s", "43.7 deg", "35 deg (controller.velocity.tilt_max_deg)",
                   "thrust-to-weight 2.20", "at most 18.3 m/s"):
        assert number in msg, (number, msg)
    # The mean alone beyond it names the mean.
    with pytest.raises(ScenarioError, match=r"w\.toml: wind\.mean_mps: beyond"):
        parse_scenario(windy((14, 13), 0.0), source="w.toml")  # 19.1 m/s
    # The vehicle's limits with the scenario's own overrides: a 45 deg tilt limit holds 21.4 m/s.
    parse_scenario(windy((12, -6), 4.0, controller={"velocity": {"tilt_max_deg": 45.0}}))


def test_wind_near_the_authority_warns_with_the_numbers_and_light_wind_is_silent():
    from sim.mission.run import wind_warnings

    near = wind_warnings(parse_scenario(windy((12, -6), 2.0), source="w.toml"))
    assert any("w.toml: wind: near the vehicle's authority (90 %" in line and "32.3 deg" in line for line in near), near
    assert any("mission.cruise_speed_mps 6 meets 23.4 m/s" in line for line in near), near
    assert wind_warnings(parse_scenario(windy((4, 0), 1.5))) == []
    assert wind_warnings(parse_scenario(raw())) == []


def test_landsite_run_refuses_the_wind_in_one_line_exit_2(tmp_path, capsys):
    from sim.cli.main import main

    path = tmp_path / "gale.toml"
    path.write_text('name = "gale"\n[base]\nxy = [0, 0]\n[goal]\nxy = [10, 10]\n'
                    '[[sites]]\nname = "a"\nxy = [20, 20]\np_good = 0.5\nsense_cost = 1.0\nland_cost = 1.0\n'
                    'truth = "clear"\n[wind]\nmean_mps = [12, -6]\ngust_mps = 4.0\n')
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "gale.toml: wind.gust_mps: beyond the vehicle's authority" in err[0], err
    assert not out.exists()
