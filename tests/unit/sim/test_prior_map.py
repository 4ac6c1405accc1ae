"""Wrong prior maps (issue 29, CONTRACTS.md section 11): `in_prior`, `in_world`, `mission.max_altitude_m`."""
import math

import numpy as np
import pytest

from sim.mission.routes import plan_routes, trajectory_clearance_m
from sim.world.geometry import build_prior_map, build_world_geometry, flight_space, prior_map_is_world
from sim.world.scenario import ScenarioError, parse_scenario

WALL = {"name": "wall", "shape": "box", "xy": [0, 0], "size_m": [0.4, 100, 20]}
SHED = {"name": "shed", "shape": "box", "xy": [-20, 20], "size_m": [6, 6, 4]}
MAST = {"name": "mast", "shape": "cylinder", "xy": [10, -30], "radius_m": 0.5, "height_m": 15}


def _line(raw):
    raw["base"]["xy"] = [-30, 0]
    raw["sites"][0]["xy"] = [30, 0]
    raw["sites"][1]["xy"] = [30, 40]
    return raw


def test_defaults_keep_every_structure_on_both_maps(raw):
    raw["structures"] = [WALL, SHED]
    sc = parse_scenario(raw)
    assert all(s.in_prior and s.in_world for s in sc.structures)
    assert sc.mission.max_altitude_m is None
    assert prior_map_is_world(sc)
    world = build_world_geometry(sc)
    # an exact prior is the world geometry itself, so routes plan exactly as before
    assert build_prior_map(sc, world) is world
    assert [s.name for s in build_prior_map(sc).structures] == ["wall", "shed"]


def test_in_prior_and_in_world_split_the_maps(raw):
    raw["structures"] = [{**WALL, "in_prior": False}, {**SHED, "in_world": False}, MAST]
    sc = parse_scenario(raw)
    world = build_world_geometry(sc)
    prior = build_prior_map(sc, world)
    assert not prior_map_is_world(sc)
    assert [s.name for s in world.structures] == ["wall", "mast"]
    assert [s.name for s in prior.structures] == ["shed", "mast"]
    assert prior.terrain is world.terrain and prior.ceiling_m == world.ceiling_m
    # the same structure is the same solid on both maps
    assert world.structures[1] == prior.structures[1]
    # built without the world geometry, the prior map is the same
    alone = build_prior_map(sc)
    assert alone.structures == prior.structures
    assert np.array_equal(alone.terrain.heights_m, prior.terrain.heights_m)


def test_routes_are_planned_on_the_prior_map(raw):
    _line(raw)
    raw["structures"] = [{**WALL, "size_m": [0.4, 100, 40]}]
    known = plan_routes(parse_scenario(raw)).route(0, 1)
    raw["structures"][0]["in_prior"] = False
    unknown = plan_routes(parse_scenario(raw)).route(0, 1)
    straight = unknown.straight_length_m
    # the planner does not know the wall: it plans straight through where it stands
    assert unknown.length_m == pytest.approx(straight, rel=0.02)
    assert known.length_m > 1.3 * straight
    # a torn-down wall still on the prior map is still gone around
    raw["structures"][0].update(in_prior=True, in_world=False)
    stale = plan_routes(parse_scenario(raw)).route(0, 1)
    assert stale.length_m == pytest.approx(known.length_m, rel=1e-9)


def test_max_altitude_makes_a_tall_wall_gone_around(raw):
    _line(raw)
    raw["structures"] = [WALL]  # 20 m tall, 100 m long: cheaper to go over than around its end
    free = plan_routes(parse_scenario(raw)).route(0, 1)
    assert free.waypoints_m[:, 2].max() > 20.0
    around = 2 * math.hypot(30.0, 50.0)
    assert free.length_m < around
    raw["mission"] = {"max_altitude_m": 15.0}
    sc = parse_scenario(raw)
    capped = plan_routes(sc).route(0, 1)
    assert capped.length_m > around
    traj = capped.trajectory
    samples = np.array([traj.sample(t).position_m for t in np.linspace(traj.start_time_s, traj.end_time_s, 3000)])
    assert samples[:, 2].max() <= 15.0 + 1e-6
    world = build_world_geometry(sc)
    assert world.structure_clearance_m(samples).min() >= trajectory_clearance_m(sc) - 0.02


def test_max_altitude_caps_the_flight_space_top(raw):
    raw["structures"] = [MAST]
    geometry = build_world_geometry(parse_scenario(raw))
    open_top = flight_space(geometry, 1.0, 8.0, 1.0)
    capped = flight_space(geometry, 1.0, 8.0, 1.0, max_altitude_m=12.0)
    assert open_top.top_m > 15.0 and capped.top_m == 12.0
    raw["world"]["ceiling_m"] = 14.0
    indoor = build_world_geometry(parse_scenario(raw))
    assert flight_space(indoor, 0.5, 2.0, 0.8).top_m == pytest.approx(13.2)
    assert flight_space(indoor, 0.5, 2.0, 0.8, max_altitude_m=10.0).top_m == 10.0


def test_a_max_altitude_under_the_hover_points_is_refused(raw):
    raw["mission"] = {"max_altitude_m": 4.0, "scan_height_m": 5.0, "cruise_height_m": 3.0}
    with pytest.raises(ScenarioError, match=r"^in.toml: mission.max_altitude_m: hover points reach 5.00 m"):
        plan_routes(parse_scenario(raw, source="in.toml"))
    raw["mission"] = {"max_altitude_m": 6.0, "scan_height_m": 5.0, "cruise_height_m": 8.0}
    with pytest.raises(ScenarioError, match=r"^in.toml: mission.max_altitude_m: the cruise floor reaches 8.00 m"):
        plan_routes(parse_scenario(raw, source="in.toml"))


@pytest.mark.parametrize("mutate, message", [
    (lambda r: r.update(structures=[{**SHED, "in_prior": "no"}]), r"structures\[0\].in_prior: expected true or false"),
    (lambda r: r.update(structures=[{**SHED, "in_world": 0}]), r"structures\[0\].in_world: expected true or false"),
    (lambda r: r.update(structures=[{**SHED, "in_world": False, "in_prior": False}]),
     r"structures\[0\].in_world: false together with in_prior = false"),
    # the rules on structures hold for the ones missing from either map
    (lambda r: r.update(structures=[{**SHED, "xy": [25, 30], "in_prior": False}]),
     r"structures\[0\]: structure 'shed' covers the landing area of site 'site1'"),
    (lambda r: r.update(structures=[{**SHED, "xy": [58, 0], "in_world": False}]),
     r"structures\[0\]: structure 'shed' reaches off the map"),
    (lambda r: r.update(mission={"max_altitude_m": "high"}), r"mission.max_altitude_m"),
    (lambda r: r.update(mission={"max_altitude_m": 0.5}), r"mission.max_altitude_m"),
    (lambda r: r.update(mission={"max_altitude_m": float("nan")}), r"mission.max_altitude_m"),
])
def test_bad_values_name_file_and_key(raw, mutate, message):
    mutate(raw)
    with pytest.raises(ScenarioError, match=f"^some/file.toml: {message}") as err:
        parse_scenario(raw, source="some/file.toml")
    assert err.value.input_error is True


def test_flight_lidar_keys(raw, tmp_path):
    from perception.config import PerceptionError
    from sim.world.scenario import flight_lidar_config, load_scenario

    sc = parse_scenario(raw)
    assert sc.flight_lidar_overrides == ()
    default = flight_lidar_config(sc)
    assert default.rate_hz == 5.0 and default.horizontal.mode == "horizontal" and default.vertical.mode == "vertical"
    assert (default.horizontal.seed, default.vertical.seed) == (sc.seed + 1, sc.seed + 2)
    raw["flight_lidar"] = {"rate_hz": 20.0, "horizontal": {"max_range_m": 15.0}, "vertical": {"beams": 541}}
    cfg = flight_lidar_config(parse_scenario(raw))
    assert cfg.rate_hz == 20.0 and cfg.horizontal.max_range_m == 15.0 and cfg.vertical.beams == 541
    raw["flight_lidar"]["vertical"]["max_range_m"] = -1.0
    with pytest.raises(PerceptionError, match=r"^f.toml \[flight_lidar.vertical\]: max_range_m") as err:
        parse_scenario(raw, source="f.toml")
    assert err.value.input_error is True
    # from a file, with --set, and through the command line: one line, exit 2
    path = tmp_path / "s.toml"
    path.write_text(SCENARIO_WITH_FLIGHT_LIDAR)
    sc = load_scenario(path, overrides={"flight_lidar.horizontal.max_range_m": "12.0"})
    assert flight_lidar_config(sc).horizontal.max_range_m == 12.0
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "sim.cli.main", "run", str(path), "--out", str(tmp_path / "run"),
                           "--set", "flight_lidar.vertical.rate=3"], capture_output=True, text=True)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "flight_lidar" in lines[0] and "rate" in lines[0], proc.stderr


SCENARIO_WITH_FLIGHT_LIDAR = """
name = "fl"
[world]
size_m = [120, 120]
[base]
xy = [-45, -45]
[goal]
xy = [35, 35]
[[sites]]
name = "site1"
xy = [25, 30]
p_good = 0.6
sense_cost = 20.0
land_cost = 40.0
truth = "clear"
[flight_lidar]
rate_hz = 5.0
[flight_lidar.vertical]
max_range_m = 20.0
"""
