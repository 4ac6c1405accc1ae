import math

import numpy as np
import pytest

from planner.paths import PathError, plan_all_pairs
from sim.mission.routes import FLOOR_MARGIN_M, PATH_MARGIN_M, hover_point, landing_problem, plan_routes, trajectory_clearance_m, vehicle_radius_m
from sim.world.geometry import flight_space
from sim.world.scenario import ScenarioError, parse_scenario


def test_vehicle_radius_is_the_propeller_tips():
    # rotor arms 0.225 m from the centre, 10 inch propellers
    assert vehicle_radius_m() == pytest.approx(0.225 + 0.127, abs=0.01)


def test_open_field_routes_climb_cruise_descend(raw):
    sc = parse_scenario(raw)
    routes = plan_routes(sc)
    a, b = routes.points_m[1], routes.points_m[2]
    route = routes.route(1, 2)
    climb = sc.mission.cruise_height_m + FLOOR_MARGIN_M - sc.mission.scan_height_m
    polyline = math.dist(a, b) + 2 * climb
    assert route.straight_length_m == pytest.approx(polyline)
    assert np.allclose(route.waypoints_m[0], a) and np.allclose(route.waypoints_m[-1], b)
    assert len(route.waypoints_m) == 4  # up, across, down: nothing in the way
    assert route.waypoints_m[1:-1, 2].min() >= sc.mission.cruise_height_m - 1e-9
    # corners are rounded: a little shorter than the polyline at most, never much longer
    assert polyline * 0.97 <= route.length_m <= polyline * 1.01
    assert routes.route(2, 1).length_m == pytest.approx(route.length_m, rel=1e-6)


def test_fly_costs_are_the_routes(raw):
    raw["planner"]["return2base_penalty"] = 50.0
    sc = parse_scenario(raw)
    routes = plan_routes(sc)
    problem = landing_problem(sc, routes)
    assert problem.names == ("site1", "site2")
    for a in range(3):
        for b in range(3):
            expected = 0.0 if a == b else routes.route(a, b).length_m
            assert problem.fly_cost[a, b] == pytest.approx(expected)
    assert np.allclose(problem.return2base_cost, problem.fly_cost[1:, 0] + 50.0)
    # open flat ground: the rover drives straight, stopping rover.stop_distance_m short of the vehicle
    for i, s in enumerate(sc.sites):
        drive = math.dist(s.xy, sc.goal_xy) - sc.rover.stop_distance_m
        assert problem.land2goal_cost[i] == pytest.approx(3.0 * drive, rel=1e-3)
    # with the rover off, the seed paper's factor x distance
    off = landing_problem(parse_scenario(raw | {"rover": {"enabled": False}}))
    for i, s in enumerate(sc.sites):
        assert off.land2goal_cost[i] == pytest.approx(3.0 * math.dist(s.xy, sc.goal_xy))
    # the truth never reaches the planner
    raw["sites"][0].update(truth="blocked", obstacle="crate")
    other = landing_problem(parse_scenario(raw))
    assert np.array_equal(other.fly_cost, problem.fly_cost) and np.array_equal(other.p_good, problem.p_good)


def test_time_cost_model_prices_trajectory_duration(raw):
    raw["planner"]["cost_model"] = "time"
    sc = parse_scenario(raw)
    routes = plan_routes(sc)
    problem = landing_problem(sc, routes)
    route = routes.route(1, 2)
    assert problem.fly_cost[1, 2] == pytest.approx(route.duration_s)
    assert route.duration_s > route.length_m / sc.mission.cruise_speed_mps


def test_a_wall_between_is_gone_around_or_over_and_kept_clear_of(raw):
    # a 60 m wall, 30 m tall (cheaper to go round its end than over it)
    raw["structures"] = [{"name": "wall", "shape": "box", "xy": [0, 0], "size_m": [0.4, 60, 30], "yaw_deg": 0}]
    raw["base"]["xy"] = [-30, 0]
    raw["sites"][0]["xy"] = [30, 0]
    raw["sites"][1]["xy"] = [30, 40]
    sc = parse_scenario(raw)
    routes = plan_routes(sc)
    route = routes.route(0, 1)
    straight = math.dist(routes.points_m[0], routes.points_m[1])
    around = 2 * math.hypot(30.0, 30.0)  # to the wall's end and back, at least
    assert route.length_m > around > straight
    samples = np.array([route.trajectory.sample(t).position_m
                        for t in np.linspace(route.trajectory.start_time_s, route.trajectory.end_time_s, 2000)])
    assert routes.prior_map.structure_clearance_m(samples).min() >= trajectory_clearance_m(sc) - 0.02
    # a low wall is overflown instead
    raw["structures"][0]["size_m"] = [0.4, 60, 3]
    low = plan_routes(parse_scenario(raw)).route(0, 1)
    assert low.length_m < around
    pts = low.waypoints_m
    assert pts[:, 2].max() >= 3.0 + trajectory_clearance_m(sc) - 0.05


def test_routes_are_deterministic(raw):
    raw["structures"] = [{"name": "tower", "shape": "cylinder", "xy": [0, -5], "radius_m": 3, "height_m": 40}]
    sc = parse_scenario(raw)
    a, b = plan_routes(sc), plan_routes(sc)
    for key in a.routes:
        assert np.array_equal(a.route(*key).waypoints_m, b.route(*key).waypoints_m)


def test_indoor_heights_are_checked(raw):
    raw["world"]["ceiling_m"] = 4.0
    raw["mission"] = {"cruise_height_m": 2.0, "scan_height_m": 3.5}
    with pytest.raises(ScenarioError, match="mission.scan_height_m: hover points reach 3.50 m, above"):
        plan_routes(parse_scenario(raw, source="in.toml"))
    raw["mission"] = {"cruise_height_m": 3.5, "scan_height_m": 2.0}
    with pytest.raises(ScenarioError, match="mission.cruise_height_m: the cruise floor reaches 3.50 m"):
        plan_routes(parse_scenario(raw, source="in.toml"))


def test_an_enclosed_site_has_no_route(raw):
    raw["world"]["size_m"] = [50, 50]
    raw["base"]["xy"] = [-18, -18]
    raw["goal"]["xy"] = [12, 12]
    raw["sites"][0]["xy"] = x, y = [10, 10]
    raw["sites"][1]["xy"] = [15, -15]
    raw["world"]["ceiling_m"] = 4.0
    raw["mission"] = {"cruise_height_m": 2.0, "scan_height_m": 2.0}
    raw["structures"] = [
        {"name": f"w{i}", "shape": "box", "xy": [x + dx, y + dy], "size_m": [sx, sy, 4]}
        for i, (dx, dy, sx, sy) in enumerate([(-5, 0, 0.4, 10.4), (5, 0, 0.4, 10.4), (0, -5, 10.4, 0.4),
                                              (0, 5, 10.4, 0.4)])]
    with pytest.raises(ScenarioError, match="in.toml: structures: .*site1"):
        plan_routes(parse_scenario(raw, source="in.toml"))


def test_hover_point(raw):
    sc = parse_scenario(raw)
    routes = plan_routes(sc)
    assert np.allclose(routes.points_m[1], hover_point(sc, routes.prior_map.terrain, sc.sites[0].xy))


def test_a_doorway_too_narrow_for_coarse_cells_is_found_on_finer_ones(raw):
    raw["world"].update(size_m=[50, 50], ceiling_m=4.0, path_cell_m=1.0)
    raw["base"]["xy"], raw["goal"]["xy"] = [-15, -10], [12, 12]
    raw["sites"][0]["xy"], raw["sites"][1]["xy"] = [15, -10], [15, 10]
    raw["mission"] = {"cruise_height_m": 2.0, "scan_height_m": 2.0, "clearance_m": 0.6}
    # a wall across the map at x = 0 with a 3 m doorway at y = -1.5..1.5
    raw["structures"] = [{"name": "south", "shape": "box", "xy": [0, -13.25], "size_m": [0.3, 23.5, 4]},
                         {"name": "north", "shape": "box", "xy": [0, 13.25], "size_m": [0.3, 23.5, 4]}]
    sc = parse_scenario(raw)
    routes = plan_routes(sc)
    coarse = flight_space(routes.prior_map, 1.0, 2.0, trajectory_clearance_m(sc) + PATH_MARGIN_M)
    with pytest.raises(PathError, match="no free path"):  # the doorway is closed on 1 m cells
        plan_all_pairs(coarse, np.column_stack([routes.points_m[:, :2], np.full(3, 2.0 + FLOOR_MARGIN_M)]))
    route = routes.route(0, 1)
    crossing = route.waypoints_m[np.argmin(np.abs(route.waypoints_m[:, 0]))]
    assert abs(crossing[1]) < 1.5 - trajectory_clearance_m(sc) + 0.05
    samples = np.array([route.trajectory.sample(t).position_m
                        for t in np.linspace(route.trajectory.start_time_s, route.trajectory.end_time_s, 3000)])
    assert routes.prior_map.structure_clearance_m(samples).min() >= trajectory_clearance_m(sc) - 0.02
