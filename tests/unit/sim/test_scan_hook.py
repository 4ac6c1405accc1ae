"""The in-flight scans inside the compiled loop (sim/inflight/scan_hook.py, perception/flight_kernel.py), ticked from Python on the indoor
furniture scenario's world: the vehicle placed, its estimate set to the truth."""
from pathlib import Path

import numpy as np
import pytest

from perception import flight_kernel as sh
from sim.mission.executive import Mission, plan_mission
from sim.world.build import build_world
from sim.world.scenario import load_scenario

INDOOR = Path(__file__).resolve().parents[3] / "scenarios" / "regression" / "unmapped_furniture_indoor.toml"


@pytest.fixture()
def mission():
    sc = load_scenario(INDOOR)
    world = build_world(sc)
    problem, plan, routes = plan_mission(sc, world)
    return Mission(sc, world, problem, plan, routes)


def place(mission, position_m):
    f = mission.flight
    f.vehicle.place(mission.world.data, position_m)
    est = f.vehicle.estimate
    est.position_m[:] = position_m
    est.quaternion_wxyz[:] = (1.0, 0.0, 0.0, 0.0)
    est.velocity_mps[:] = 0.0
    est.body_rate_radps[:] = 0.0


def test_a_scan_in_the_cruise_learns_the_furniture_and_asks_python(mission):
    mp, hook = mission.mapping, mission.mapping.hook
    here = np.array([-5.0, 1.5, 1.5])  # west of the shelf (x 0), under the 3 m ceiling
    place(mission, here)
    seen = []
    hook._on_python = lambda h: seen.append(mp.after_scan(h))
    hook.start(0.0, np.array([0.0, 10.0]), np.array([here, [5.0, 1.5, 1.5]]))
    hook.tick(0.0)
    assert hook.scans == 1 and hook.wants_python
    hook.on_python(mission.flight)
    assert not hook.wants_python and len(seen) == 1
    learned = mp.learned_cells_m()
    shelf = next(u for u in mp.unmapped if u.structure.name == "shelf")
    assert shelf.first_seen_s == 0.0
    # what it learned is the shelf or the walls (within a cell's half diagonal): no phantom under the ceiling
    within = 0.5 * np.sqrt(3) * mp.live.cell_m + 0.1
    near_shelf = shelf.structure.signed_distance_m(learned) <= within
    assert near_shelf.sum() >= 5
    near_walls = mp.prior_map.structure_distances_m(learned).min(axis=1) <= within
    assert np.all(near_shelf | near_walls)
    # the next scan is the scanners' period later, not at the next tick
    period = hook.state[sh.S_PERIOD_S]
    hook.tick(0.5 * period)
    assert hook.scans == 1
    hook.tick(period)
    assert hook.scans == 2


def test_below_the_cruise_floor_no_scan(mission):
    hook = mission.mapping.hook
    place(mission, np.array([-9.0, -3.0, 0.3]))  # over the base pad, climbing
    hook.start(0.0, np.array([0.0]), np.array([[-9.0, -3.0, 1.5]]))
    hook.tick(0.0)
    assert hook.scans == 0 and hook.state[sh.S_SKIPPED] == 1 and not hook.wants_python


def test_the_pools_run_out_and_are_drawn_again(mission):
    hook = mission.mapping.hook
    here = np.array([-5.0, -6.0, 1.5])
    place(mission, here)
    hook._on_python = lambda h: None
    hook.start(0.0, np.array([0.0]), np.array([here]))
    hook.state[sh.S_POOL_AT] = hook.state[sh.S_POOL_SCANS]
    first_draws = hook.pools_u[0][:4].copy()
    hook.tick(0.0)
    assert hook.scans == 0 and hook.wants_python  # no draws left: Python's turn
    hook.on_python(mission.flight)
    assert hook.scans == 1 and hook.state[sh.S_POOL_AT] == 1
    assert not np.array_equal(first_draws, hook.pools_u[0][:4])
