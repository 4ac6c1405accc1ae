import math

import numpy as np
import pytest

from controller.trajectory import min_jerk_duration_s
from sim.scenario import (ScenarioError, build_terrain, flight_leg, hover_point, landing_problem, load_scenario,
                          parse_scenario, parse_set_options)

SCENARIO_TOML = """
name = "blocked_first"
seed = 7
[world]
size_m = [120, 100]
terrain = "hills"
relief_m = 3.0
[base]
xy = [-45, -40]
[goal]
xy = [35, 30]
[planner]
memory_slots = 1
cost_model = "time"
[[sites]]
name = "a"
xy = [25, 30]
p_good = 0.6
sense_cost = 20.0
land_cost = 40.0
truth = "blocked"
obstacle = "parked_quadrotor"
[[sites]]
name = "b"
xy = [40, 10]
p_good = 0.5
sense_cost = 20.0
land_cost = 40.0
truth = "slope"
slope_deg = 20.0
[wind]
mean_mps = [2.0, -1.0]
gust_mps = 0.5
[mission]
cruise_speed_mps = 8.0
[expect]
outcome = "landed"
landed_site = "b"
visited = ["a", "b"]
"""


def write(tmp_path, text, name="s.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_loads_every_section(tmp_path):
    sc = load_scenario(write(tmp_path, SCENARIO_TOML))
    assert sc.name == "blocked_first" and sc.seed == 7
    assert sc.world.size_m == (120.0, 100.0) and sc.world.terrain == "hills"
    assert sc.planner.memory_slots == 1 and sc.planner.cost_model == "time"
    assert [s.name for s in sc.sites] == ["a", "b"]
    assert sc.sites[0].obstacle == "parked_quadrotor" and sc.sites[1].slope_deg == 20.0
    assert sc.wind.mean_mps == (2.0, -1.0) and sc.wind.gust_mps == 0.5
    assert sc.mission.cruise_speed_mps == 8.0
    assert sc.expect.visited == ("a", "b") and sc.expect.landed_site == "b"


def test_scenario_is_frozen(raw):
    sc = parse_scenario(raw)
    with pytest.raises(AttributeError):
        sc.seed = 4


@pytest.mark.parametrize("mutate, key", [
    (lambda r: r.update(colour="red"), "colour"),
    (lambda r: r["world"].update(size=[1, 2]), "world.size"),
    (lambda r: r["sites"][1].update(prob=0.3), "sites[1].prob"),
    (lambda r: r["planner"].update(memory_slots="one"), "planner.memory_slots"),
    (lambda r: r["sites"][0].update(p_good=1.2), "sites[0].p_good"),
    (lambda r: r["sites"][0].update(p_good=-0.1), "sites[0].p_good"),
    (lambda r: r["sites"][0].update(p_good=float("nan")), "sites[0].p_good"),
    (lambda r: r["sites"][0].update(xy=[70, 0]), "sites[0].xy"),
    (lambda r: r["sites"][0].update(xy=[0, 0, 0]), "sites[0].xy"),
    (lambda r: r["base"].update(xy=[-61, 0]), "base.xy"),
    (lambda r: r["sites"][0].update(truth="muddy"), "sites[0].truth"),
    (lambda r: r["sites"][0].update(truth="blocked"), "sites[0].obstacle"),
    (lambda r: r["sites"][0].update(truth="blocked", obstacle="tree"), "sites[0].obstacle"),
    (lambda r: r["sites"][0].update(slope_deg=10.0), "sites[0].slope_deg"),
    (lambda r: r["sites"][0].update(truth="rough"), "sites[0].rubble_m"),
    (lambda r: r["sites"][1].update(name="site1"), "sites[1].name"),
    (lambda r: r["sites"][1].update(xy=[27, 31]), "sites[1].xy"),
    (lambda r: r["world"].update(terrain="heightmap"), "world.heightmap"),
    (lambda r: r.update(mission={"cruise_speed_mps": 0.0}), "mission.cruise_speed_mps"),
    (lambda r: r.update(expect={"outcome": "landed", "landed_site": "nowhere"}), "expect.landed_site"),
    (lambda r: r.update(expect={"outcome": "flew_away"}), "expect.outcome"),
    (lambda r: r.update(wind={"mean_mps": [1.0]}), "wind.mean_mps"),
    (lambda r: r.pop("base"), "base"),
])
def test_bad_input_names_file_and_key(raw, mutate, key):
    mutate(raw)
    with pytest.raises(ScenarioError) as err:
        parse_scenario(raw, source="some/file.toml")
    assert err.value.input_error is True
    assert str(err.value).startswith(f"some/file.toml: {key}"), str(err.value)


def test_bad_toml_names_file(tmp_path):
    path = write(tmp_path, "name = \n")
    with pytest.raises(ScenarioError, match=str(path)):
        load_scenario(path)


def test_unreadable_files_name_the_file(raw, tmp_path):
    with pytest.raises(ScenarioError, match=f"{tmp_path}: cannot read scenario file"):
        load_scenario(tmp_path)  # a folder
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\xff\xfe name = 1")
    with pytest.raises(ScenarioError, match=f"{binary}: not UTF-8"):
        load_scenario(binary)
    (tmp_path / "map.npy").write_text("not a numpy file")
    raw["world"].update(terrain="heightmap", heightmap="map.npy")
    sc = parse_scenario(raw, source="s.toml", base_dir=tmp_path)
    with pytest.raises(ScenarioError, match="s.toml: world.heightmap: cannot read"):
        build_terrain(sc)


def test_set_overrides_apply_before_validation(tmp_path):
    path = write(tmp_path, SCENARIO_TOML)
    sc = load_scenario(path, overrides=parse_set_options(
        ["planner.memory_slots=0", "sites.b.slope_deg=25.0", "mission.cruise_height_m=12.5"]), seed=11)
    assert sc.planner.memory_slots == 0 and sc.sites[1].slope_deg == 25.0
    assert sc.mission.cruise_height_m == 12.5 and sc.seed == 11
    with pytest.raises(ScenarioError, match="no site named 'zz'"):
        load_scenario(path, overrides={"sites.zz.p_good": "0.3"})
    with pytest.raises(ScenarioError, match="mission.cruise_height_m"):
        load_scenario(path, overrides={"mission.cruise_height_m": "'high'"})
    with pytest.raises(ScenarioError, match="KEY=VALUE"):
        parse_set_options(["memory_slots"])
    with pytest.raises(ScenarioError, match="--set base.xy.x: base.xy is not a table"):
        load_scenario(path, overrides={"base.xy.x": "1"})


def test_flat_pads_on_hills(raw):
    raw["world"].update(terrain="hills", relief_m=6.0)
    sc = parse_scenario(raw)
    terrain = build_terrain(sc)
    assert terrain.heights_m.max() - terrain.heights_m.min() > 3.0
    for xy in [sc.base_xy] + [s.xy for s in sc.sites]:
        centre = terrain.height_at(xy)
        r = sc.world.pad_radius_m - 1.5 * sc.world.resolution_m  # bilinear support inside the pad
        ring = [terrain.height_at((xy[0] + r * math.cos(a), xy[1] + r * math.sin(a)))
                for a in np.linspace(0, 2 * np.pi, 12)]
        assert np.allclose(ring, centre, atol=1e-9)


def test_hills_are_seeded(raw):
    raw["world"]["terrain"] = "hills"
    a = build_terrain(parse_scenario(raw)).heights_m
    b = build_terrain(parse_scenario(raw)).heights_m
    raw["seed"] = 4
    c = build_terrain(parse_scenario(raw)).heights_m
    assert np.array_equal(a, b) and not np.allclose(a, c)


def test_heightmap_file(raw, tmp_path):
    grid = np.zeros((20, 30))
    grid[:, 15:] = 1.0  # east half high
    np.save(tmp_path / "map.npy", grid)
    raw["world"].update(terrain="heightmap", heightmap="map.npy", relief_m=2.0, pad_blend_m=1.0)
    sc = parse_scenario(raw, source=str(tmp_path / "s.toml"), base_dir=tmp_path)
    terrain = build_terrain(sc)
    assert terrain.height_at((-20.0, 0.0)) == pytest.approx(0.0, abs=1e-9)
    assert terrain.height_at((20.0, 0.0)) == pytest.approx(2.0, abs=1e-9)


def test_leg_clears_terrain_at_cruise_height(raw):
    raw["world"].update(terrain="hills", relief_m=8.0)
    sc = parse_scenario(raw)
    terrain = build_terrain(sc)
    a = hover_point(sc, terrain, sc.base_xy)
    b = hover_point(sc, terrain, sc.sites[0].xy)
    leg = flight_leg(sc, terrain, a, b)
    assert np.allclose(leg.waypoints_m[0], a) and np.allclose(leg.waypoints_m[-1], b)
    cruise_z = leg.waypoints_m[1:-1, 2]
    highest = max(terrain.height_at(a[:2] + s * (b[:2] - a[:2])) for s in np.linspace(0, 1, 200))
    assert np.all(cruise_z >= highest + sc.mission.cruise_height_m - 1e-9)
    assert leg.length_m >= math.dist(a, b)
    assert leg.duration_s == pytest.approx(sum(
        min_jerk_duration_s(float(np.linalg.norm(q - p)), v, sc.mission.max_accel_mps2)
        for p, q, v in zip(leg.waypoints_m[:-1], leg.waypoints_m[1:],
                           [sc.mission.climb_speed_mps, sc.mission.cruise_speed_mps, sc.mission.climb_speed_mps])))


def test_min_jerk_segment_respects_limits():
    t = min_jerk_duration_s(40.0, 8.0, 3.0)
    assert 1.875 * 40.0 / t <= 8.0 + 1e-9 and 5.7735 * 40.0 / t ** 2 <= 3.0 + 1e-3
    assert min_jerk_duration_s(0.0, 8.0, 3.0) == 0.0


def test_landing_problem_from_priors_and_geometry(raw):
    raw["planner"]["return2base_penalty"] = 50.0
    sc = parse_scenario(raw)
    terrain = build_terrain(sc)
    problem = landing_problem(sc, terrain)
    assert problem.names == ("site1", "site2")
    assert np.allclose(problem.p_good, [0.6, 0.5]) and np.allclose(problem.sense_cost, [20.0, 20.0])
    for i, s in enumerate(sc.sites):
        assert problem.land2goal_cost[i] == pytest.approx(3.0 * math.dist(s.xy, sc.goal_xy))
    base = np.array([*sc.base_xy, 0.0])
    hovers = [hover_point(sc, terrain, s.xy) for s in sc.sites]
    assert problem.fly_cost[0, 1] == pytest.approx(flight_leg(sc, terrain, base, hovers[0]).length_m)
    assert problem.fly_cost[1, 2] == pytest.approx(flight_leg(sc, terrain, hovers[0], hovers[1]).length_m)
    climb = sc.mission.cruise_height_m - sc.mission.scan_height_m  # flat: up to cruise, across, down
    assert problem.fly_cost[1, 2] == pytest.approx(math.dist(hovers[0], hovers[1]) + 2 * climb)
    assert np.allclose(problem.return2base_cost, problem.fly_cost[1:, 0] + 50.0)
    # the truth never reaches the planner
    raw["sites"][0].update(truth="blocked", obstacle="crate")
    other = landing_problem(parse_scenario(raw))
    assert np.array_equal(other.fly_cost, problem.fly_cost) and np.array_equal(other.p_good, problem.p_good)


def test_time_cost_model_prices_flight_time(raw):
    raw["planner"]["cost_model"] = "time"
    sc = parse_scenario(raw)
    terrain = build_terrain(sc)
    problem = landing_problem(sc, terrain)
    hovers = [hover_point(sc, terrain, s.xy) for s in sc.sites]
    leg = flight_leg(sc, terrain, hovers[0], hovers[1])
    assert problem.fly_cost[1, 2] == pytest.approx(leg.duration_s)
    assert leg.duration_s > leg.length_m / sc.mission.cruise_speed_mps


def test_controller_lidar_estimator_overrides(raw):
    raw["controller"] = {"position": {"xy_p": 1.2}, "velocity.xy_i": 0.5}
    raw["lidar"] = {"max_range_m": 20.0, "range_noise_m": 0.02}
    raw["assess"] = {"max_slope_deg": 12.0}
    raw["estimator"] = {"position_sigma_m": 0.02}
    sc = parse_scenario(raw, source="f.toml")
    assert dict(sc.controller_overrides) == {"controller.position.xy_p": 1.2, "controller.velocity.xy_i": 0.5}
    assert dict(sc.lidar_overrides) == {"max_range_m": 20.0, "range_noise_m": 0.02}
    assert dict(sc.assess_overrides) == {"max_slope_deg": 12.0}
    assert dict(sc.estimator_noise) == {"position_sigma_m": 0.02}


@pytest.mark.parametrize("section, table, key", [
    ("controller", {"position": {"xy_gain": 1.0}}, "xy_gain"),
    ("controller", {"position": {"xy_p": 99.0}}, "xy_p"),
    ("lidar", {"beam_count": 100}, "beam_count"),
    ("lidar", {"max_range_m": -1.0}, "max_range_m"),
    ("assess", {"max_slope_deg": "steep"}, "max_slope_deg"),
    ("estimator", {"position_noise": 0.1}, "position_noise"),
    ("estimator", {"position_sigma_m": -0.1}, "position_sigma_m"),
])
def test_bad_overrides_name_file_and_key(raw, section, table, key):
    raw[section] = table
    with pytest.raises(ValueError) as err:
        parse_scenario(raw, source="some/file.toml")
    assert getattr(err.value, "input_error", False)
    assert "some/file.toml" in str(err.value) and key in str(err.value)


def test_every_scenario_key_is_documented():
    import dataclasses
    from pathlib import Path

    from sim import scenario as s

    doc = (Path(__file__).resolve().parents[3] / "docs" / "scenarios.md").read_text()
    keys = {"name", "description", "seed", "base.xy", "goal.xy"}
    for cls in (s.WorldConfig, s.PlannerConfig, s.SiteConfig, s.WindConfig, s.MissionConfig, s.ExpectConfig):
        keys |= {f.name for f in dataclasses.fields(cls)}
    sections = ["[world]", "[base]", "[planner]", "[[sites]]", "[wind]", "[mission]", "[controller]", "[lidar]",
                "[assess]", "[estimator]", "[expect]"]
    missing = [k for k in sorted(keys) if f"`{k}`" not in doc] + [t for t in sections if f"### `{t}`" not in doc]
    assert not missing, missing
