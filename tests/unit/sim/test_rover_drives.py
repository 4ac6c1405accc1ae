"""The rover's drives priced again on the ground as the flight mapped it (issue 29: land2goal after a learned wall)."""
import math

import numpy as np
import pytest

from sim.mission.rover import drives_on, plan_ground_routes
from sim.world.geometry import build_prior_map, build_world_geometry, ground_grid
from sim.world.scenario import load_scenario

# A wall the prior lacks between the goal and A; B's drive runs west of it.
WORLD = """
name = "drives_on_learned_ground"
seed = 3
[world]
size_m = [100, 80]
terrain = "flat"
[base]
xy = [-40, 0]
[goal]
xy = [-5, 0]
[[structures]]
name = "new_wall"
shape = "box"
xy = [5, -12.5]
size_m = [2, 55, 10]
in_prior = false
[[sites]]
name = "A"
xy = [20, 0]
p_good = 0.9
sense_cost = 10.0
land_cost = 20.0
truth = "clear"
[[sites]]
name = "B"
xy = [-15, 25]
p_good = 0.8
sense_cost = 10.0
land_cost = 20.0
truth = "clear"
"""


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    path = tmp_path_factory.mktemp("drives") / "drives.toml"
    path.write_text(WORLD)
    sc = load_scenario(path)
    geometry = build_world_geometry(sc)
    return sc, geometry, build_prior_map(sc, geometry)


def test_drives_on_the_learned_ground_are_those_of_a_fresh_search_there(world):
    sc, geometry, prior = world
    ground = plan_ground_routes(sc, prior)
    # the wall as the flight would have learned it at best: the world's own ground grid
    learned = ground_grid(geometry, sc.rover.path_cell_m, sc.rover.max_slope_deg)
    fresh = plan_ground_routes(sc, geometry)
    drives = drives_on(sc, ground, learned, prior, [0, 1])
    assert drives[0] == pytest.approx(fresh.drive_m[0], abs=1e-9)
    assert drives[1] == pytest.approx(fresh.drive_m[1], abs=1e-9)
    # A's straight drive crosses the wall: round its north end, about 2 x hypot(12.5, 15) - 1 m
    assert ground.drive_m[0] < 25.0 and drives[0] > ground.drive_m[0] + 10.0
    assert drives[1] == ground.drive_m[1]  # B's planned path is nowhere near the wall: kept


def test_drives_on_the_prior_grid_are_the_planned_ones(world):
    sc, _, prior = world
    ground = plan_ground_routes(sc, prior)
    assert drives_on(sc, ground, ground.grid, prior, [0, 1]) == {0: ground.drive_m[0], 1: ground.drive_m[1]}


def test_a_site_the_learned_ground_closes_off_has_no_drive(world):
    sc, geometry, prior = world
    ground = plan_ground_routes(sc, prior)
    grid = ground_grid(geometry, sc.rover.path_cell_m, sc.rover.max_slope_deg)
    blocked = grid.blocked.copy()
    xs = grid.origin_xy_m[0] + grid.cell_m * np.arange(blocked.shape[1])
    ys = grid.origin_xy_m[1] + grid.cell_m * np.arange(blocked.shape[0])
    X, Y = np.meshgrid(xs, ys)
    ring = np.abs(np.hypot(X - 20.0, Y) - 6.0) < 0.6  # a learned ring round A
    closed = type(grid)(blocked | ring, grid.heights_m, grid.origin_xy_m, grid.cell_m)
    drives = drives_on(sc, ground, closed, prior, [0, 1])
    assert math.isinf(drives[0]) and math.isfinite(drives[1])
