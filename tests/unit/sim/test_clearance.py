"""The compiled structure clearance against the prior map's numpy distance field and MuJoCo."""
from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from sim.clearance import EXACT_CLEARANCE_WITHIN_M, StructureClearance, structure_clearance_m
from sim.scenario import load_scenario
from sim.terrain import build_prior_map

ROOT = Path(__file__).resolve().parents[3]


@pytest.mark.parametrize("name", ["paper_indoor", "town_block", "trees_over_hills", "long_wall"])
def test_compiled_distance_field_is_the_prior_maps_to_the_bit(name):
    prior = build_prior_map(load_scenario(ROOT / "scenarios" / "regression" / f"{name}.toml"))
    s = prior.structures
    args = (np.array([x.center_xy_m for x in s], float).reshape(-1, 2),
            np.array([x.half_xy_m for x in s], float).reshape(-1, 2),
            np.cos([x.yaw_rad for x in s]), np.sin([x.yaw_rad for x in s]),
            np.array([x.center_m[2] for x in s], float), np.array([x.half_height_m for x in s], float),
            np.array([x.shape == "cylinder" for x in s], float),
            math.nan if prior.ceiling_m is None else prior.ceiling_m, prior.ceiling_m is not None)
    rng = np.random.default_rng(7)
    # points near every structure (inside, on faces, over the top) and anywhere on the map
    near = np.concatenate([np.array(x.center_m) + rng.normal(0.0, 1.0 + max(x.half_xy_m), (300, 3)) for x in s])
    points = np.concatenate([near, rng.uniform(-60.0, 60.0, (2000, 3)) * [1.0, 1.0, 0.2]])
    expected = prior.structure_clearance_m(points)
    got = np.array([structure_clearance_m(*p, *args) for p in points])
    assert np.array_equal(got, expected)
    assert (got < 0.0).any() and (got > 1.0).any()  # inside and far points were both tried


def test_clearance_is_geom_to_geom_near_a_structure():
    """A box beside a sphere 'airframe': the minimum is mj_geomDistance's, and far away the sphere's."""
    from sim.terrain import PriorMap, Structure

    xml = """<mujoco><worldbody>
      <geom name="wall" type="box" pos="0 0 1" size="0.5 0.5 1"/>
      <body name="vehicle" pos="3 0 1"><freejoint/><geom name="hull" type="sphere" size="0.2"/></body>
    </worldbody></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    prior = PriorMap(terrain=None, structures=(Structure("wall", "box", (0.0, 0.0), (0.5, 0.5), 0.0, 0.0, 2.0),),
                     ceiling_m=None)
    body = model.body("vehicle").id
    clearance = StructureClearance(model, data, prior, body, [model.geom("hull").id], [model.geom("wall").id])
    clearance.update()
    assert clearance.min_clearance_m == pytest.approx(3.0 - 0.5 - 0.2)  # bounding sphere, beyond the band
    for x in (2.0, 1.0, 0.9):
        data.qpos[0] = x
        mujoco.mj_forward(model, data)
        clearance.update()
    exact = mujoco.mj_geomDistance(model, data, model.geom("hull").id, model.geom("wall").id,
                                   EXACT_CLEARANCE_WITHIN_M + 1.0, None)
    assert clearance.min_clearance_m == exact == pytest.approx(0.9 - 0.5 - 0.2)
    data.qpos[0] = 3.0  # moving away leaves the minimum
    mujoco.mj_forward(model, data)
    clearance.update()
    assert clearance.min_clearance_m == exact
