"""The rover's drives price land2goal: on the two rover scenarios they change the planner's first site."""
from pathlib import Path

import pytest

from planner import solve
from sim.mission.routes import landing_problem, plan_routes
from sim.world.scenario import ScenarioError, load_scenario

SUITE = Path(__file__).resolve().parents[2] / "scenarios" / "regression"


def _first_site(path, **overrides):
    sc = load_scenario(path, overrides=overrides)
    problem = landing_problem(sc, plan_routes(sc))
    return sc.site_names[solve(problem).policy.site], problem


@pytest.mark.parametrize("name, rover_site, straight_site", [("rover_wall_detour", "road", "yard"),
                                                             ("rover_ravine", "meadow", "ledge")])
def test_the_rover_path_decides_the_ranking(name, rover_site, straight_site):
    path = SUITE / f"{name}.toml"
    site, problem = _first_site(path)
    assert site == rover_site
    near = problem.names.index(straight_site)
    # the drive around the obstacle is far longer than the straight line
    sc = load_scenario(path)
    straight = sc.planner.land2goal_factor * ((sc.sites[near].xy[0] - sc.goal_xy[0]) ** 2
                                              + (sc.sites[near].xy[1] - sc.goal_xy[1]) ** 2) ** 0.5
    assert problem.land2goal_cost[near] > 2.5 * straight
    assert _first_site(path, **{"rover.enabled": "false"})[0] == straight_site


def test_unreachable_site_is_an_input_error_or_its_penalty(tmp_path):
    text = (SUITE / "rover_wall_detour.toml").read_text().replace(
        "xy = [10, -5]\nsize_m = [0.4, 70, 3]", "xy = [10, 0]\nsize_m = [0.4, 99, 3]")  # 0.5 m gaps at the map edges
    closed = tmp_path / "closed.toml"
    closed.write_text(text)
    with pytest.raises(ScenarioError, match=r"sites\[0\]: the rover cannot drive from the goal to 'yard'"):
        _first_site(closed)
    _, problem = _first_site(closed, **{"rover.unreachable_penalty": "900"})
    assert problem.land2goal_cost[0] == 900.0
