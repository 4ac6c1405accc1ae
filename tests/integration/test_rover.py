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
        least = min([least] + [float(s.footprint_distance_m(xy)[0]) for s in world.geometry.structures])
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


EDGE_GOAL = """name = "edge_goal"
seed = 3
[world]
size_m = [60, 60]
[base]
xy = [-20, 0]
[goal]
xy = [30, 0]
[[sites]]
name = "a"
xy = [20, 5]
p_good = 0.9
sense_cost = 10.0
land_cost = 20.0
truth = "clear"
"""


def test_a_goal_on_the_map_edge_leaves_the_rover_room_on_the_map(tmp_path):
    """Issue 26, item 1: with the goal on the edge of a 60 m map the rover waited there, half off the
    height field, fell off the world and "drove" 6530 m in 37 s. It waits where it fits, fully on the map."""
    from sim.mission.rover import plan_ground_routes
    from sim.physics.rover import rover_radius_m
    from sim.world.build import build_world, rover_start_xy
    from sim.world.geometry import build_prior_map

    path = tmp_path / "edge_goal.toml"
    path.write_text(EDGE_GOAL)
    sc = load_scenario(path)
    world = build_world(sc)
    start = rover_start_xy(sc, world.geometry)
    half = np.asarray(sc.world.half_extent_m)
    room = rover_radius_m() + sc.rover.clearance_m
    assert np.all(np.abs(start) <= half - room)
    ground = plan_ground_routes(sc, build_prior_map(sc, world.geometry))
    assert np.all(np.abs(ground.paths_xy[0]) <= half - room + 1e-9)  # and drives on it
    drive, _ = _drive_alone(path, "a")
    assert drive.arrived and not drive.impossible
    assert drive.driven_m == pytest.approx(drive.length_m, rel=0.1)


def test_impossible_odometry_ends_the_drive(tmp_path):
    """A rover put over the map's edge falls off the world: its odometer runs past the wheels' top speed
    and the drive ends at once as impossible, not after the timeout as thousands of metres driven."""
    from controller.pursuit import PursuitConfig
    from sim.physics.rover import ROVER_ACTUATORS, ROVER_PREFIX, Drive
    from sim.world.build import build_world

    path = tmp_path / "edge_goal.toml"
    path.write_text(EDGE_GOAL)
    world = build_world(load_scenario(path))
    world.reset()
    m, d = world.model, world.data
    world.rover_parked(False)
    joint = m.body_jntadr[world.rover_body_id]
    d.qpos[m.jnt_qposadr[joint]:m.jnt_qposadr[joint] + 2] = [30.6, 0.0]  # past the edge at 30 m
    mujoco.mj_forward(m, d)
    ctrl = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, ROVER_PREFIX + n) for n in ROVER_ACTUATORS]
    drive = Drive(d, world.rover_body_id, ctrl, np.array([[30.6, 0.0], [20.0, 5.0]]), PursuitConfig(), d.time,
                  4 * m.opt.timestep)
    while d.time < 10.0 and not drive.done[0]:
        for _ in range(4):
            mujoco.mj_step(m, d)
        drive.tick(d.time)
    assert drive.impossible and not drive.arrived
    assert d.time < 2.0
    assert drive.driven_m > drive.top_speed_mps * d.time


def test_a_diverged_drive_ends_the_mission_as_an_error_not_a_cost():
    """The rover started 1 m under the terrain falls through the world: the mission ends `rover_error`
    with a message naming the impossible odometry, and no land2goal is charged for it."""
    from sim.cli.run import FAILED_OUTCOMES
    from sim.mission.executive import Mission, plan_mission
    from sim.world.build import build_world

    sc = load_scenario(SUITE / "rover_box_corner.toml")
    world = build_world(sc)
    m = world.model
    z = m.jnt_qposadr[m.body_jntadr[world.rover_body_id]] + 2
    m.qpos0[z] = world.data.qpos[z] = -1.0
    problem, plan, routes = plan_mission(sc, world)
    summary = Mission(sc, world, problem, plan, routes).run()
    assert summary["outcome"] == "rover_error" and summary["outcome"] in FAILED_OUTCOMES
    assert "impossible odometry" in summary["reason"]
    assert summary["land2goal"]["outcome"] == "error" and summary["land2goal"]["drive_time_s"] < 2.0
    assert "land2goal" not in [c["kind"] for c in summary["cost_items"]]


def test_a_site_priced_unreachable_is_landed_not_a_failed_mission():
    """Issue 26, item 3: the plan lands at yard knowing the rover cannot reach it (its penalty stood in for
    the drive). The run ended `rover_stuck`, exit 1; it is what the plan priced in: landed, the rover part
    `unreachable_priced`, the penalty charged."""
    from sim.cli.run import FAILED_OUTCOMES
    from sim.experiments.regression import check
    from sim.mission.executive import run_scenario

    sc = load_scenario(SUITE / "rover_unreachable_priced.toml")
    summary = run_scenario(sc)
    assert summary["outcome"] == "landed" and summary["outcome"] not in FAILED_OUTCOMES
    assert summary["landed_site"] == "yard"
    assert summary["land2goal"]["outcome"] == "unreachable_priced"
    assert "unreachable_priced" not in summary["reason"] and "priced with rover.unreachable_penalty" in summary["reason"]
    charged = [c for c in summary["cost_items"] if c["kind"] == "land2goal"]
    assert [c["cost"] for c in charged] == [sc.rover.unreachable_penalty]
    assert check(sc, summary) == []


def test_the_cost_shown_during_the_drive_includes_the_land2goal_so_far():
    """Issue 26, item 13: the HUD's cost bar (`Mission.cost_so_far`) left out land2goal during the drive
    (154.4 shown, 214.9 final in the demo). It grows with the drive and ends at the summary's cost."""
    from sim.mission.executive import Mission, plan_mission
    from sim.world.build import build_world

    sc = load_scenario(SUITE / "rover_box_corner.toml")
    world = build_world(sc)
    problem, plan, routes = plan_mission(sc, world)
    seen = []
    mission = Mission(sc, world, problem, plan, routes,
                      progress=lambda phase, t: seen.append((phase, mission.cost_so_far(), mission.costs.actual)))
    summary = mission.run()
    assert summary["land2goal"]["outcome"] == "arrived"
    drive = [(shown, charged) for phase, shown, charged in seen if phase == "drive"]
    assert len(drive) >= 5
    before = drive[0][1]  # charged before the drive: flight, sense, land
    assert all(charged == before for _, charged in drive)
    shown = [s for s, _ in drive]
    assert shown == sorted(shown) and shown[-1] > before + 0.6 * (summary["actual_cost"] - before)
    assert shown[-1] <= summary["actual_cost"] + 1e-9
