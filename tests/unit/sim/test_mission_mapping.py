"""The mission's in-flight mapping state (sim/inflight/mapping.py) on the indoor furniture scenario's world."""
from pathlib import Path

import numpy as np
import pytest

from planner.policy import FlyTo, Land, ReturnToBase
from planner.replan import belief_problem
from sim.inflight.mapping import FlightMapping, belief_rollout_cost
from sim.mission.executive import plan_mission
from sim.mission.routes import trajectory_clearance_m
from sim.world.build import build_world
from sim.world.scenario import load_scenario

INDOOR = Path(__file__).resolve().parents[3] / "scenarios" / "regression" / "unmapped_furniture_indoor.toml"


@pytest.fixture(scope="module")
def mapping():
    sc = load_scenario(INDOOR)
    world = build_world(sc)
    problem, plan, routes = plan_mission(sc, world)
    return FlightMapping(sc, world, routes, bounding_radius_m=0.3, keep_m=trajectory_clearance_m(sc)), problem


def test_cells_of_mapped_structures_are_no_change_but_furniture_is(mapping):
    mp, _ = mapping

    def cells_at(points):
        return np.ravel_multi_index(mp.omap.cell_index(np.asarray(points, float)).T, mp.live.space.occupied.shape)
    wall = cells_at([[-12.0, 0.0, 1.5]])  # wall_west, on the prior map
    shelf = cells_at([[0.0, 1.5, 1.5]])  # not on it
    assert mp._unexplained(wall).size == 0
    assert mp._unexplained(shelf).size == 1


def test_below_the_cruise_floor_nothing_is_planned(mapping):
    mp, _ = mapping
    assert mp.below_floor(np.array([-9.0, -3.0, 0.2]))
    assert not mp.below_floor(np.array([-9.0, -3.0, 1.6]))
    assert mp.below_floor(np.array([500.0, 0.0, 1.6]))  # off the grid


def test_belief_rollout_prices_the_branch_taken(mapping):
    _, problem = mapping
    belief = belief_problem(problem, {}, np.array([7.0]))
    policy = FlyTo(0, Land(0), ReturnToBase())
    good = belief_rollout_cost(belief, policy, [True])
    bad = belief_rollout_cost(belief, policy, [False])
    assert good == pytest.approx(7.0 + problem.sense_cost[0] + problem.land_cost[0] + problem.land2goal_cost[0])
    assert bad == pytest.approx(7.0 + problem.sense_cost[0] + problem.return2base_cost[0])


def test_the_unseen_stretch_of_a_path_is_what_no_ray_crossed(mapping):
    mp, _ = mapping
    path = np.array([[-9.0, -3.0, 1.5], [-3.0, -3.0, 1.5]])
    saved = mp.omap.seen.copy()
    try:
        mp.omap.seen[:] = 0
        assert mp.unseen_m(path) == pytest.approx(6.0)
        xs = np.arange(-9.0, -5.99, 0.05)
        first_half = np.column_stack([xs, np.full(len(xs), -3.0), np.full(len(xs), 1.5)])
        cells = np.ravel_multi_index(mp.omap.cell_index(first_half).T, mp.live.space.occupied.shape)
        mp.omap.seen[cells] = 1
        # the cells holding x <= -6 seen: the rest unseen, to within half a cell where the halves meet
        assert mp.unseen_m(path) == pytest.approx(3.0, abs=0.5 * mp.omap.cell_m + 1e-9)
        mp.omap.seen[:] = 1
        assert mp.unseen_m(path) == 0.0
        assert mp.unseen_premium_m(np.array([[-9.0, -3.0, 1.5], [500.0, -3.0, 1.5]])) > 0.0  # off the grid: unseen
    finally:
        mp.omap.seen[:] = saved
