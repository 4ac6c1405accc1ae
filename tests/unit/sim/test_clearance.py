"""The compiled structure clearance against the world geometry's numpy distance field and MuJoCo."""
from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from sim.mission.clearance import EXACT_CLEARANCE_WITHIN_M, StructureClearance, structure_clearance_m
from sim.world.geometry import build_world_geometry
from sim.world.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[3]


@pytest.mark.parametrize("name", ["paper_indoor", "town_block", "trees_over_hills", "long_wall"])
def test_compiled_distance_field_is_the_world_geometrys_to_the_bit(name):
    geometry = build_world_geometry(load_scenario(ROOT / "scenarios" / "regression" / f"{name}.toml"))
    s = geometry.structures
    args = (np.array([x.center_xy_m for x in s], float).reshape(-1, 2),
            np.array([x.half_xy_m for x in s], float).reshape(-1, 2),
            np.cos([x.yaw_rad for x in s]), np.sin([x.yaw_rad for x in s]),
            np.array([x.center_m[2] for x in s], float), np.array([x.half_height_m for x in s], float),
            np.array([x.shape == "cylinder" for x in s], float),
            math.nan if geometry.ceiling_m is None else geometry.ceiling_m, geometry.ceiling_m is not None)
    rng = np.random.default_rng(7)
    # points near every structure (inside, on faces, over the top) and anywhere on the map
    near = np.concatenate([np.array(x.center_m) + rng.normal(0.0, 1.0 + max(x.half_xy_m), (300, 3)) for x in s])
    points = np.concatenate([near, rng.uniform(-60.0, 60.0, (2000, 3)) * [1.0, 1.0, 0.2]])
    expected = geometry.structure_clearance_m(points)
    got = np.array([structure_clearance_m(*p, *args) for p in points])
    assert np.array_equal(got, expected)
    assert (got < 0.0).any() and (got > 1.0).any()  # inside and far points were both tried


def test_clearance_is_geom_to_geom_near_a_structure():
    """A wall beside a long thin 'airframe' across it with a tip toward it: far off, the bounding-sphere
    distance; within EXACT_CLEARANCE_WITHIN_M, the nearest geom pair's mj_geomDistance (larger than the
    sphere's here); moving off keeps the minimum."""
    from sim.world.geometry import MapGeometry, Structure

    xml = """<mujoco><worldbody>
      <geom name="wall" type="box" pos="0 0 1" size="0.5 0.5 1"/>
      <body name="vehicle" pos="4 0 1"><freejoint/>
        <geom name="beam" type="box" size="0.05 0.4 0.05"/>
        <geom name="tip" type="sphere" size="0.05" pos="-0.3 0 0"/>
      </body>
    </worldbody></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    geometry = MapGeometry(terrain=None, structures=(Structure("wall", "box", (0.0, 0.0), (0.5, 0.5), 0.0, 0.0, 2.0),),
                           ceiling_m=None)
    ids = [model.geom("beam").id, model.geom("tip").id]
    clearance = StructureClearance(model, data, geometry, model.body("vehicle").id, ids, [model.geom("wall").id])
    radius = float(np.hypot(0.4, np.hypot(0.05, 0.05)))  # the beam's corners reach furthest
    assert clearance.params[0] == pytest.approx(radius)
    clearance.update()
    assert clearance.min_clearance_m == pytest.approx(4.0 - 0.5 - radius)
    wall = model.geom("wall").id
    for x in (3.0, 1.2, 1.0):
        data.qpos[0] = x
        mujoco.mj_forward(model, data)
        clearance.update()
    exact = min(mujoco.mj_geomDistance(model, data, g, wall, EXACT_CLEARANCE_WITHIN_M + 1.0, None) for g in ids)
    assert exact == pytest.approx(1.0 - 0.3 - 0.05 - 0.5) and exact > 1.0 - 0.5 - radius + 0.05  # the tip's
    assert clearance.min_clearance_m == exact
    data.qpos[0] = 3.0
    mujoco.mj_forward(model, data)
    clearance.update()
    assert clearance.min_clearance_m == exact
