"""Replanning on a changing map (planner/replan.py)."""
import dataclasses
import math

import numpy as np
import pytest

from planner.exact import solve_exact
from planner.paths import FlightSpace, SpaceIndex, clearance_m, plan_all_pairs, plan_from
from planner.policy import FlyTo, Land, expected_cost, policy_to_dict
from planner.ppcp import solve_ppcp
from planner.problem import LandingProblem, random_problem
from planner.replan import (BRAKE_DISTANCE_FACTOR, LiveSpace, VehicleState, belief_problem, brake_to_rest,
                            braking_distance_m, fresh_replan_leg, map_change_near, polyline_samples, remap_policy,
                            replan_fly_costs, replan_leg, replan_policy, safe_speed_mps)

DEV_SEEDS = (0, 1, 2)
HELD_OUT_SEEDS = (11, 23)


def open_space(nx=70, ny=50, nz=13, inflation=1.0):
    occupied = np.zeros((nz, ny, nx), bool)
    occupied[0] = True  # the ground layer
    return FlightSpace(occupied, (0.0, 0.0, 0.0), 1.0, np.full((ny, nx), 3.0), nz - 1 - inflation, inflation)


def wall_cells(space, x, y0, y1, z1=None):
    nz, ny, nx = space.occupied.shape
    z1 = nz if z1 is None else z1
    return np.array([(z * ny + y) * nx + x for z in range(1, z1) for y in range(y0, y1)], np.int64)


def with_cells(space, cells):
    occ = space.occupied.copy()
    occ.reshape(-1)[cells] = True
    return dataclasses.replace(space, occupied=occ)


def test_the_speed_cap_fits_braking_in_the_seen_range():
    # 6 m/s at 3 m/s^2 needs 0.75 v^2 / a = 9 m with the smoothstep brake
    assert braking_distance_m(6.0, 3.0) == pytest.approx(9.0)
    for free, clear, accel, latency in ((30.0, 1.5, 3.0, 0.0), (10.0, 1.5, 3.0, 0.2), (4.0, 1.0, 2.0, 0.35)):
        v = safe_speed_mps(free, clear, accel, latency)
        assert braking_distance_m(v, accel, latency) == pytest.approx(free - clear)
    assert safe_speed_mps(1.0, 1.5, 3.0) == 0.0
    # the path's end seen free: the room is the path left (it stops there), not less the clearance
    assert safe_speed_mps(1.0, 1.5, 3.0, path_left_m=1.0) == pytest.approx(2.0)
    assert safe_speed_mps(5.0, 1.5, 3.0, path_left_m=8.0) == safe_speed_mps(5.0, 1.5, 3.0)
    # a 10 m lidar does not allow full speed; a 30 m one does
    assert safe_speed_mps(10.0, 1.6, 3.0, 0.1) < 6.0 < safe_speed_mps(30.0, 1.6, 3.0, 0.1)


@pytest.mark.parametrize("seed", DEV_SEEDS + HELD_OUT_SEEDS)
def test_the_brake_is_continuous_and_within_the_limit(seed):
    rng = np.random.default_rng(seed)
    state = VehicleState(rng.uniform(0, 50, 3), rng.normal(0, 3, 3), rng.normal(0, 1, 3))
    brake = brake_to_rest(state, 3.0)
    p, v, a = brake.sample(0.0)
    assert np.allclose(p, state.position_m) and np.allclose(v, state.velocity_mps) and np.allclose(a, state.accel_mps2)
    p, v, a = brake.sample(brake.duration_s)
    assert np.allclose(p, brake.stop_m) and np.allclose(v, 0.0, atol=1e-9) and np.allclose(a, 0.0, atol=1e-9)
    t = np.linspace(0.0, brake.duration_s, 400)[1:]
    acc = np.array([brake.sample(x)[2] for x in t])
    assert np.linalg.norm(acc, axis=1).max() <= max(3.0, np.linalg.norm(state.accel_mps2)) * 1.01
    assert np.allclose(brake.positions_m(t[:5]), [brake.sample(x)[0] for x in t[:5]])
    # from steady flight the stop is 0.75 v^2 / a along the velocity
    steady = brake_to_rest(VehicleState(np.zeros(3), np.array([6.0, 0.0, 0.0]), np.zeros(3)), 3.0)
    assert steady.stop_m == pytest.approx([BRAKE_DISTANCE_FACTOR * 36.0 / 3.0, 0.0, 0.0])


@pytest.mark.parametrize("rebuilt", [False, True])
@pytest.mark.parametrize("seed", DEV_SEEDS + HELD_OUT_SEEDS)
def test_the_live_index_matches_a_fresh_one(seed, rebuilt):
    # repaired by the brushfire, or (`rebuilt`) with the transform built afresh and the caches kept but near
    # the new cells; a repair after a rebuild needs the distances the rebuild no longer makes (made then)
    rng = np.random.default_rng(seed)
    space = open_space()
    space.occupied[:8, 10:20, 30:34] = True  # a building
    before = space.occupied.copy()
    live = LiveSpace(space)
    plan_all_pairs(live.index, [[5.0, 5.0, 4.0], [65.0, 45.0, 4.0], [60.0, 5.0, 6.0]])  # warm caches
    for k in range(3):
        x, y = int(rng.integers(10, 60)), int(rng.integers(5, 35))
        cells = wall_cells(space, x, y, y + int(rng.integers(3, 12)), int(rng.integers(4, 13)))
        new = np.setdiff1d(cells, np.flatnonzero(live.space.occupied.reshape(-1)))
        add = live.add_occupied_rebuilt if rebuilt and k != 1 else live.add_occupied
        assert add(cells) == len(new)
    fresh = SpaceIndex(live.space)
    pts = rng.uniform([0, 0, 0], [69, 49, 12], (5000, 3))
    assert np.array_equal(clearance_m(live.index, pts), clearance_m(fresh, pts))
    # the search on the repaired lattice (stale caches reset) finds what a fresh one does
    a, b = np.array([5.0, 25.0, 4.0]), np.array([66.0, 25.0, 4.0])
    # The walls are drawn at x 10-59 m and the building stands at y 10-20 m: 5 m or more from both ends.
    assert min(clearance_m(fresh, [a, b])) >= space.inflation_m
    got, want = plan_from(live.index, a, b[None]), plan_from(fresh, a, b[None])
    assert got.lengths_m[0] == pytest.approx(want.lengths_m[0], rel=1e-9)
    path = got.paths_m[0]
    assert clearance_m(fresh, polyline_samples(path, 0.05)).min() >= space.inflation_m - 0.01
    # the space given to it was not touched
    assert np.array_equal(space.occupied, before)


@pytest.mark.parametrize("seed", DEV_SEEDS + HELD_OUT_SEEDS)
def test_a_rebuild_after_freed_cells_searches_as_a_fresh_index(seed):
    # the lattices' caches are kept through the rebuild but near the freed (and the new) cells: every pair
    # finds what a fresh index finds, the way through a torn-down wall included
    rng = np.random.default_rng(seed)
    space = open_space()
    live = LiveSpace(space)
    pts = [[5.0, 25.0, 4.0], [66.0, 25.0, 4.0], [35.0, 5.0, 6.0], [35.0, 45.0, 3.0]]
    wall = wall_cells(space, 35, 8, 42)
    live.add_occupied_rebuilt(wall)
    round_wall = plan_all_pairs(live.index, pts).lengths_m[0, 1]  # caches warmed round the wall
    y = int(rng.integers(12, 34))
    live.note_freed(wall_cells(space, 35, y, y + 5))
    x = int(rng.integers(12, 28))
    live.add_occupied_rebuilt(wall_cells(space, x, 20, 30, 9))
    got, want = plan_all_pairs(live.index, pts), plan_all_pairs(SpaceIndex(live.space), pts)
    assert np.array_equal(got.lengths_m, want.lengths_m)
    live.note_freed(wall_cells(space, x, 20, 30, 9))
    live.rebuild()
    got, want = plan_all_pairs(live.index, pts), plan_all_pairs(SpaceIndex(live.space), pts)
    assert np.array_equal(got.lengths_m, want.lengths_m)
    assert got.lengths_m[0, 1] < round_wall - 3.0  # through the gap, not round the wall's end


def test_the_live_space_owns_its_occupancy():
    space = open_space()
    before = space.occupied.copy()
    live = LiveSpace(space)
    live.add_occupied(wall_cells(space, 30, 10, 40))
    assert np.array_equal(space.occupied, before)
    assert live.space.occupied.reshape(-1)[wall_cells(space, 30, 10, 40)].all()
    # freed cells stay occupied until the rebuild
    live.note_freed(wall_cells(space, 30, 10, 20))
    assert live.space.occupied.reshape(-1)[wall_cells(space, 30, 10, 20)].all()
    live.rebuild()
    assert not live.space.occupied.reshape(-1)[wall_cells(space, 30, 10, 20)].any()
    assert live.space.occupied.reshape(-1)[wall_cells(space, 30, 20, 40)].all()


def test_a_wall_across_the_leg_is_flown_around_from_the_current_state():
    space = open_space()
    live = LiveSpace(space)
    start, goal = np.array([5.0, 25.0, 5.0]), np.array([65.0, 25.0, 5.0])
    assert plan_from(live.index, start, goal[None]).lengths_m[0] == pytest.approx(60.0)
    cells = wall_cells(space, 35, 12, 38)  # up to the top: around, not over
    live.add_occupied(cells)
    state = VehicleState(np.array([15.0, 25.0, 5.0]), np.array([6.0, 0.0, 0.0]), np.array([0.5, 0.0, 0.0]))
    result = replan_leg(live, state, goal, 3.0)
    assert result.ok, result.reason
    assert np.allclose(result.path_m[0], result.brake.stop_m) and np.allclose(result.path_m[-1], goal)
    updated = with_cells(space, cells)
    samples = np.vstack([result.brake.positions_m(np.linspace(0, result.brake.duration_s, 50)),
                         polyline_samples(result.path_m, 0.05)])
    assert clearance_m(updated, samples).min() >= space.inflation_m - 0.01
    # around the wall's end: longer than straight, and what a fresh index finds
    assert result.length_m > 50.0 + 2.0
    fresh = fresh_replan_leg(updated, state, goal, 3.0)
    assert result.length_m == pytest.approx(fresh.length_m, rel=1e-9)
    assert result.planning_time_s > 0.0


def test_no_way_through_or_no_room_to_stop_is_a_hover_with_a_reason():
    space = open_space()
    live = LiveSpace(space)
    goal = np.array([65.0, 25.0, 5.0])
    # a closed ring of walls around the goal
    ring = np.concatenate([wall_cells(space, 58, 15, 36), wall_cells(space, 69, 15, 36)]
                          + [np.array([(z * 50 + y) * 70 + x for z in range(1, 13) for x in range(58, 70)])
                             for y in (15, 35)])
    live.add_occupied(ring)
    state = VehicleState(np.array([15.0, 25.0, 5.0]), np.array([3.0, 0.0, 0.0]), np.zeros(3))
    result = replan_leg(live, state, goal, 3.0)
    assert not result.ok and result.path_m is None and math.isinf(result.length_m) and result.reason
    # a wall inside the stopping distance: the brake itself is refused
    live2 = LiveSpace(space)
    live2.add_occupied(wall_cells(space, 19, 10, 40))
    fast = VehicleState(np.array([15.0, 25.0, 5.0]), np.array([6.0, 0.0, 0.0]), np.zeros(3))
    result = replan_leg(live2, fast, goal, 3.0)
    assert not result.ok and "brake" in result.reason


@pytest.mark.parametrize("seed", DEV_SEEDS + HELD_OUT_SEEDS)
def test_change_detection_is_the_cube_distance(seed):
    rng = np.random.default_rng(seed)
    samples = polyline_samples(np.array([[0.0, 0.0, 5.0], [30.0, 0.0, 5.0], [30.0, 20.0, 5.0]]), 0.1)
    cells = rng.uniform([-5, -5, 0], [35, 25, 10], (40, 3)).round()
    got = map_change_near(samples, cells, 1.0, 1.5, 0.1)
    q = np.abs(samples[:, None, :] - cells[None]) - 0.5
    cube = np.linalg.norm(np.maximum(q, 0.0), axis=2).min(axis=1)
    within = cube < 1.5 + 0.05
    assert got.threatened == bool(within.any())
    if within.any():
        assert got.first_sample == int(np.argmax(within))
    far = map_change_near(samples, np.array([[15.0, 10.0, 5.0]]), 1.0, 1.5, 0.1)
    assert not far.threatened and far.first_sample == -1
    near = map_change_near(samples, np.array([[15.0, 1.5, 5.0]]), 1.0, 1.5, 0.1)
    assert near.threatened and near.min_distance_m == pytest.approx(1.0, abs=1e-9)
    # the first sample within 1.5 m (+ half the spacing) of the cube [14.5, 15.5] x [1, 2]: x > 13.32
    assert samples[near.first_sample, 0] == pytest.approx(13.4)


def test_the_belief_problem_keeps_sensed_outcomes_and_starts_where_the_vehicle_is():
    problem = random_problem(6, 3, quicksense_cost=5.0)
    start = np.linspace(100.0, 600.0, 6)
    belief = belief_problem(problem, {1: False, 4: True}, start)
    assert belief.sites == (0, 2, 3, 4, 5)
    sub = belief.problem
    assert sub.p_good[3] == 1.0 and sub.sense_cost[3] == 5.0  # remembered good: a certain site, quick-sensed
    assert np.allclose(sub.fly_cost[0, 1:], start[[0, 2, 3, 4, 5]])
    assert np.allclose(sub.return2base_cost, problem.return2base_cost[[0, 2, 3, 4, 5]])
    # nothing sensed and the start at the base: the same problem, the same optimum
    same = belief_problem(problem, {}, problem.fly_cost[0, 1:])
    assert solve_ppcp(same.problem).expected_cost == pytest.approx(solve_ppcp(problem).expected_cost)
    # the belief's optimum is the exact one on it, and the policy maps back to the original sites
    plan = solve_ppcp(sub)
    assert plan.expected_cost == pytest.approx(solve_exact(sub).expected_cost, rel=1e-6)
    policy = remap_policy(plan.policy, belief.sites)

    def sites_of(node):
        if isinstance(node, FlyTo):
            return {node.site} | sites_of(node.if_good) | sites_of(node.if_bad)
        return {node.site} if isinstance(node, Land) else set()

    assert sites_of(policy) <= {0, 2, 3, 4, 5} and 1 not in sites_of(policy)
    with pytest.raises(ValueError, match="every site is sensed bad"):
        belief_problem(problem, {i: False for i in range(6)}, start)


def _two_site_world():
    """Base at the west, site A close to the north-east behind where a wall will rise, site B further south-east."""
    space = open_space(nx=90, ny=60)
    points = np.array([[5.0, 30.0, 5.0], [45.0, 32.0, 5.0], [70.0, 10.0, 5.0]])
    problem = LandingProblem.from_matrix(p_good=[0.9, 0.9], sense_cost=[10.0, 10.0], land_cost=[20.0, 20.0],
                                         land2goal_cost=[10.0, 10.0], fly_cost=np.zeros((3, 3)),
                                         return2base_cost=[500.0, 500.0], names=["A", "B"])
    return space, points, problem


def test_a_policy_replan_follows_the_changed_map():
    space, points, problem = _two_site_world()
    live = LiveSpace(space)
    paths = plan_all_pairs(live.index, points)
    fly = paths.lengths_m
    problem = dataclasses.replace(problem, fly_cost=fly, return2base_cost=fly[1:, 0] + 400.0)
    first = solve_ppcp(problem).policy
    assert isinstance(first, FlyTo) and first.site == 0  # A is nearer
    # A is walled in on three sides (open to the east, far round): B becomes the better first choice
    box = np.concatenate([wall_cells(space, 38, 20, 45), wall_cells(space, 52, 20, 45)]
                         + [np.array([(z * 60 + y) * 90 + x for z in range(1, 13) for x in range(38, 53)])
                            for y in (20, 44)])
    box = box[(box % 90 != 52) | ((box // 90) % 60 < 28) | ((box // 90) % 60 > 36)]  # a door to the east
    live.add_occupied(box)
    position = np.array([15.0, 30.0, 5.0])
    result = replan_policy(problem, {}, live, position, points, paths, live.cell_centres_m(box))
    assert isinstance(result.policy, FlyTo) and result.policy.site == 1
    assert result.paths.stats["pairs_searched"] >= 1
    # the fly costs are the updated map's shortest paths
    fresh = plan_all_pairs(SpaceIndex(live.space), points)
    assert np.allclose(result.paths.lengths_m, fresh.lengths_m, rtol=0.02)
    assert result.belief.problem.fly_cost[0, 1] == pytest.approx(
        plan_from(SpaceIndex(live.space), position, points[1:2]).lengths_m[0], rel=1e-9)
    assert result.expected_cost == pytest.approx(expected_cost(result.belief.problem,
                                                               remap_policy(result.policy, (0, 1))), rel=1e-9)
    assert result.paths_s > 0 and result.ppcp_s > 0


def test_untouched_paths_are_kept_and_touched_ones_searched_again():
    space, points, _ = _two_site_world()
    live = LiveSpace(space)
    paths = plan_all_pairs(live.index, points)
    far = wall_cells(space, 80, 50, 58, 6)  # nowhere near a path
    live.add_occupied(far)
    kept, n = replan_fly_costs(live, points, paths, live.cell_centres_m(far))
    assert n == 0 and np.array_equal(kept.lengths_m, paths.lengths_m)
    across = wall_cells(space, 25, 15, 45)
    live.add_occupied(across)
    moved, n = replan_fly_costs(live, points, paths, live.cell_centres_m(across))
    assert n == 2  # base-A and base-B cross it, A-B does not
    assert moved.lengths_m[0, 1] > paths.lengths_m[0, 1] and moved.lengths_m[1, 2] == paths.lengths_m[1, 2]
    for a, b in ((0, 1), (0, 2)):
        assert np.allclose(moved.path(a, b)[[0, -1]], points[[a, b]])
        assert clearance_m(SpaceIndex(live.space), polyline_samples(moved.path(a, b), 0.05)).min() >= 0.99


def test_the_belief_prices_the_way_home_on_the_updated_map():
    problem = random_problem(4, 5)
    fly = np.array(problem.fly_cost, float)
    fly[2, 0] += 100.0  # the way home from site 1 got longer
    belief = belief_problem(problem, {0: False}, np.full(4, 50.0), fly)
    assert belief.sites == (1, 2, 3)
    assert belief.problem.return2base_cost[0] == pytest.approx(problem.return2base_cost[1] + 100.0)
    assert np.allclose(belief.problem.return2base_cost[1:], problem.return2base_cost[2:])


def test_a_torn_down_wall_shortens_the_fly_costs_at_the_policy_replan():
    space, points, problem = _two_site_world()
    cells = wall_cells(space, 25, 15, 45)
    walled = with_cells(space, cells)  # on the prior map, between the base and both sites
    live = LiveSpace(walled)
    paths = plan_all_pairs(live.index, points)
    problem = dataclasses.replace(problem, fly_cost=paths.lengths_m, return2base_cost=paths.lengths_m[1:, 0] + 400.0)
    live.note_freed(cells)  # the map saw it gone
    result = replan_policy(problem, {}, live, points[0] + [3.0, 0.0, 0.0], points, paths, np.zeros((0, 3)))
    assert live.pending_free.size == 0 and not live.space.occupied.reshape(-1)[cells].any()
    straight = np.linalg.norm(points[1] - points[0])
    assert paths.lengths_m[0, 1] > straight + 1.0
    assert result.paths.lengths_m[0, 1] == pytest.approx(straight, rel=1e-6)
    assert result.belief.problem.return2base_cost[0] < problem.return2base_cost[0] - 1.0


def test_a_bounded_policy_replan_gives_the_exact_replans_policy():
    # the walled-in A of `test_a_policy_replan_follows_the_changed_map`: the paths from the vehicle are
    # exact, and they decide it (B first); the blocked pairs between the locations stay unsure
    space, points, problem = _two_site_world()
    live = LiveSpace(space)
    paths = plan_all_pairs(live.index, points)
    fly = paths.lengths_m
    problem = dataclasses.replace(problem, fly_cost=fly, return2base_cost=fly[1:, 0] + 400.0)
    box = np.concatenate([wall_cells(space, 38, 20, 45), wall_cells(space, 52, 20, 45)]
                         + [np.array([(z * 60 + y) * 90 + x for z in range(1, 13) for x in range(38, 53)])
                            for y in (20, 44)])
    box = box[(box % 90 != 52) | ((box // 90) % 60 < 28) | ((box // 90) % 60 > 36)]
    live.add_occupied(box)
    position = np.array([15.0, 30.0, 5.0])
    exact = replan_policy(problem, {}, live, position, points, paths, live.cell_centres_m(box))
    bounded = replan_policy(problem, {}, live, position, points, paths, live.cell_centres_m(box), bounded=True)
    assert policy_to_dict(bounded.policy) == policy_to_dict(exact.policy)
    assert isinstance(bounded.policy, FlyTo) and bounded.policy.site == 1
    assert bounded.unsure and bounded.paths.stats["pairs_searched"] == 0
    for a, b in bounded.unsure:  # priced at their old length, a lower bound of the exact one
        assert bounded.paths.lengths_m[a, b] == paths.lengths_m[a, b] <= exact.paths.lengths_m[a, b] + 1e-9


def test_a_bounded_policy_replan_keeps_a_blocked_pair_unsure_when_no_bound_changes_the_policy(monkeypatch):
    # a wall across base-A and base-B: the way home only matters when both sites are bad (p_good 0.9 each), so
    # every corner of the bounds gives the same policy; the pairs stay unsure at their old length, and a
    # later replan takes them up again
    space, points, problem = _two_site_world()
    live = LiveSpace(space)
    paths = plan_all_pairs(live.index, points)
    problem = dataclasses.replace(problem, fly_cost=paths.lengths_m, return2base_cost=paths.lengths_m[1:, 0] + 400.0)
    across = wall_cells(space, 25, 15, 45)
    live.add_occupied(across)
    position = np.array([30.0, 30.0, 5.0])  # past the wall
    exact = replan_policy(problem, {}, live, position, points, paths, live.cell_centres_m(across))
    bounded = replan_policy(problem, {}, live, position, points, paths, live.cell_centres_m(across), bounded=True)
    assert policy_to_dict(bounded.policy) == policy_to_dict(exact.policy)
    assert bounded.unsure == {(0, 1), (0, 2)} and bounded.paths.stats["pairs_searched"] == 0
    assert np.array_equal(bounded.paths.lengths_m, paths.lengths_m)  # priced at the lower bound
    again = replan_policy(problem, {}, live, position, points, bounded.paths, np.zeros((0, 3)),
                          unsure=bounded.unsure)
    assert again.paths.stats["pairs_searched"] == 2 and np.array_equal(again.paths.lengths_m, exact.paths.lengths_m)
    # a pair with a site sensed bad is never searched: nothing flies it again
    sensed_bad = replan_policy(problem, {0: False}, live, position, points, paths, live.cell_centres_m(across))
    assert sensed_bad.paths.stats["pairs_searched"] == 1 and (0, 1) in sensed_bad.unsure
    # more blocked pairs than it bounds: searched, as without bounds
    monkeypatch.setattr("planner.replan.MAX_BOUNDED_PAIRS", 1)
    searched = replan_policy(problem, {}, live, position, points, paths, live.cell_centres_m(across), bounded=True)
    assert not searched.unsure and np.array_equal(searched.paths.lengths_m, exact.paths.lengths_m)


def test_a_path_premium_chooses_the_policy_and_leaves_the_paths_alone():
    # The mission's premium is the stretch of a path not seen free (sim/inflight/mapping.py); here: metres
    # within 8 m of A, x 5. A is nearer (first choice without it); with it B is.
    space, points, problem = _two_site_world()
    live = LiveSpace(space)
    paths = plan_all_pairs(live.index, points)
    fly = paths.lengths_m
    problem = dataclasses.replace(problem, fly_cost=fly, return2base_cost=fly[1:, 0] + 400.0)
    position = np.array([15.0, 30.0, 5.0])

    def near_a_m(poly):
        pts = polyline_samples(np.asarray(poly, float), 0.05)
        inside = np.linalg.norm(0.5 * (pts[1:] + pts[:-1]) - points[1], axis=1) < 8.0
        return 5.0 * float(np.linalg.norm(np.diff(pts, axis=0), axis=1)[inside].sum())

    plain = replan_policy(problem, {}, live, position, points, paths, np.zeros((0, 3)))
    priced = replan_policy(problem, {}, live, position, points, paths, np.zeros((0, 3)), path_premium_m=near_a_m)
    assert isinstance(plain.policy, FlyTo) and plain.policy.site == 0
    assert isinstance(priced.policy, FlyTo) and priced.policy.site == 1
    assert np.array_equal(priced.paths.lengths_m, plain.paths.lengths_m)  # the paths are the shortest still
    # the problem returned (what the model cost prices on) is without the premium
    assert np.array_equal(priced.belief.problem.fly_cost, plain.belief.problem.fly_cost)
    assert near_a_m(plain.start_paths_m[0]) == pytest.approx(40.0, abs=0.5)
    # PPCP's value is with it: B first, A's premium only on B's bad branch (the path B -> A ends at A) and,
    # A bad too, on the way home from A (it starts there)
    b_first = expected_cost(plain.belief.problem, priced.policy)
    premium = 0.1 * near_a_m(paths.path(1, 2)) + 0.01 * near_a_m(paths.path(0, 1))
    assert priced.expected_cost == pytest.approx(b_first + premium, rel=1e-9)
