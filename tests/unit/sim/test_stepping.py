"""The compiled loop's parts against the Python they stand in for, to the bit."""
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from controller.landing import Descent, DescentProfile
from controller.pursuit import py_hypot
from controller.trajectory import CornerPath, Hold, MinJerkPath, sample_table
from sim.mission.executive import Mission, plan_mission
from sim.physics.stepping import NormalPool, _contact_needs_python
from sim.world.build import build_world
from sim.world.scenario import load_scenario

SUITE = Path(__file__).resolve().parents[3] / "scenarios" / "regression"


def test_a_pool_hands_out_the_generators_own_sequence():
    pool = NormalPool(np.random.default_rng(7), size=64)
    taken = np.concatenate([pool.take(n).copy() for n in (16, 20, 3, 64, 1, 100, 20)])
    np.testing.assert_array_equal(taken, np.random.default_rng(7).standard_normal(len(taken)))


@pytest.mark.parametrize("reference", [
    Hold([1.0, -2.0, 3.5], 0.7),
    MinJerkPath([[0, 0, 1], [4, 1, 3], [4, 6, 3]], [0.0, 1.0, -0.5], start_time_s=2.0),
    CornerPath([[0, 0, 1], [10, 0, 5], [10, 12, 5], [-3, 12, 2]], 0.2, 2.5, start_time_s=1.0),
    Descent([3.0, 4.0], 6.0, 1.2, 5.0, DescentProfile(), yaw_rad=0.4),
    Descent([3.0, 4.0], 1.5, 1.2, 5.0, DescentProfile(), yaw_rad=0.4),  # starts inside the slow phase
], ids=["hold", "min_jerk", "corner", "descent", "short_descent"])
def test_tables_sample_as_their_references(reference):
    table = reference.table
    out = np.empty(11)
    for t in np.linspace(-1.0, 40.0, 2001):
        sample_table(table.kind, table.starts_s, table.durations_s, table.coeffs, table.params, t, out)
        sp = reference.sample(t)
        expected = np.concatenate([sp.position_m, sp.velocity_mps, sp.acceleration_mps2, [sp.yaw_rad, sp.yaw_rate_radps]])
        np.testing.assert_array_equal(out, expected, err_msg=f"t = {t}")


def test_hypot_is_pythons():
    rng = np.random.default_rng(3)
    values = rng.normal(size=(20000, 2)) * 10.0 ** rng.uniform(-9, 4, size=(20000, 2))
    assert all(py_hypot(x, y) == math.hypot(x, y) for x, y in values)
    assert py_hypot(0.0, 0.0) == 0.0 and py_hypot(-3.0, 4.0) == 5.0


def _mission(overrides=None):
    scenario = load_scenario(SUITE / "high_probability_clear.toml", overrides=overrides)
    world = build_world(scenario)
    mission = Mission(scenario, world, *plan_mission(scenario, world))
    return mission, world


def _contact_check(mission, world):
    d = world.data
    mujoco.mj_forward(world.model, d)
    assert d.ncon > 0
    watch = mission._tap.watch
    watch.learn_contacts(d)
    return _contact_needs_python(d.ncon, watch.geom_flags, watch.contacts)


def test_the_loop_hands_every_crash_contact_to_python_and_keeps_the_feet_on_the_ground():
    mission, world = _mission()
    d = world.data
    d.qpos[2] = world.base_ground_m[2] + world.rest_height_m - 0.001  # standing on the base pad: feet only
    assert not _contact_check(mission, world)
    d.qpos[2] = world.base_ground_m[2] + 0.03
    d.qpos[3:7] = [0.0, 1.0, 0.0, 0.0]  # on its back: the rotors touch the ground
    assert _contact_check(mission, world)
    mission, world = _mission({"structures": '[{name = "shed", shape = "box", xy = [-20, -40], size_m = [4, 4, 2]}]'})
    d = world.data
    d.qpos[:3] = [-20.0, -40.0, 2.0 + world.rest_height_m - 0.002]  # feet on a roof
    d.qpos[3:7] = [1.0, 0.0, 0.0, 0.0]
    assert _contact_check(mission, world)
