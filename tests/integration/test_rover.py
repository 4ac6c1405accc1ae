"""The rover's drives price land2goal: on the two rover scenarios they change the planner's first site."""
from pathlib import Path

import mujoco
import numpy as np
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


def _drive_alone(path, site, **overrides):
    """The rover alone in the scenario's world (the vehicle parked on its base), driven along its planned
    route to `site` as the mission drives it: (drive, centre's least distance to a structure)."""
    from controller.pursuit import PursuitConfig
    from sim.mission.rover import drive_length_m, plan_ground_routes
    from sim.physics.rover import ROVER_ACTUATORS, ROVER_PREFIX, Drive
    from sim.world.build import build_world
    from sim.world.geometry import build_prior_map

    sc = load_scenario(path, overrides=overrides)
    world = build_world(sc)
    world.reset()
    prior = build_prior_map(sc, world.geometry)
    route, planned = drive_length_m(plan_ground_routes(sc, prior).paths_xy[sc.site_names.index(site)], prior,
                                    sc.rover.stop_distance_m)
    m, d = world.model, world.data
    world.rover_parked(False)
    ctrl = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, ROVER_PREFIX + n) for n in ROVER_ACTUATORS]
    steps = 4  # the control period of the mission's loop
    drive = Drive(d, world.rover_body_id, ctrl, route, PursuitConfig(cruise_speed_mps=sc.rover.speed_mps),
                  d.time, steps * m.opt.timestep)
    least = np.inf
    while d.time < planned / sc.rover.speed_mps + sc.rover.timeout_margin_s and not drive.done[0]:
        for _ in range(steps):
            mujoco.mj_step(m, d)
        drive.tick(d.time)
        xy = d.xpos[world.rover_body_id][None, :2]
        least = min(least, min(float(s.footprint_distance_m(xy)[0]) for s in world.geometry.structures))
    return drive, least


@pytest.mark.parametrize("goal", ["[17.5, 0]", "[15, 0]"])
def test_the_rover_rounds_a_box_corner_at_the_default_clearance(goal):
    """Issue 26, item 2: stuck 5.6 m short at the box's east face before (the pursuit's progress jumped a
    vertex ahead while turning on the spot); the goal at [15, 0] is inside the box (the rover waits at the
    free point nearest it)."""
    drive, least = _drive_alone(SUITE / "rover_box_corner.toml", "a", **{"goal.xy": goal})
    assert drive.arrived
    assert drive.driven_m == pytest.approx(drive.length_m, rel=0.1)
    from sim.physics.rover import rover_radius_m
    assert least > rover_radius_m() + 0.1  # the body kept clear of the box
