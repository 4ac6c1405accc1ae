"""The rover model in the Menagerie manner: names, random controls without warnings, keyframe, driving."""
from pathlib import Path

import mujoco
import numpy as np
import pytest

MODELS = Path(__file__).resolve().parents[3] / "models"
ROVER_XML, SCENE_XML = MODELS / "rover.xml", MODELS / "scene_rover.xml"
WHEEL_RADIUS_M = 0.1


def _warnings(data):
    return {mujoco.mjtWarning(i).name: int(w.number) for i, w in enumerate(data.warning) if w.number}


def _scene():
    model = mujoco.MjModel.from_xml_path(str(SCENE_XML))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    return model, data


def _run(model, data, seconds):
    for _ in range(int(round(seconds / model.opt.timestep))):
        mujoco.mj_step(model, data)


@pytest.mark.parametrize("path", [ROVER_XML, SCENE_XML])
def test_random_controls_raise_no_warning(path):
    model = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    rng = np.random.default_rng(0)
    lo, hi = model.actuator_ctrlrange.T
    for k in range(int(4.0 / model.opt.timestep)):
        if k % 50 == 0:  # a new command every 0.1 s, as a controller would send
            data.ctrl[:] = rng.uniform(lo, hi)
        mujoco.mj_step(model, data)
        assert not _warnings(data), _warnings(data)
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))
    assert np.all(np.abs(data.actuator_force) <= model.actuator_forcerange[:, 1] + 1e-9)


def test_names_and_groups():
    model = mujoco.MjModel.from_xml_path(str(ROVER_XML))
    body = model.body("rover").id
    assert model.jnt_type[model.body_jntadr[body]] == mujoco.mjtJoint.mjJNT_FREE
    assert [model.actuator(i).name for i in range(model.nu)] == ["left", "right"]
    assert model.body("rover").subtreemass[0] == pytest.approx(15.0)
    assert np.all(model.geom_group == 3)
    for name in ("wheel_fl", "wheel_rl", "wheel_fr", "wheel_rr", "chassis"):
        assert model.geom(name).contype[0]


def test_home_keyframe_rests_on_the_wheels():
    model, data = _scene()
    start = data.qpos[:3].copy()
    _run(model, data, 1.0)
    assert np.linalg.norm(data.qpos[:3] - start) < 2e-3
    touching = {model.geom(g).name for c in data.contact[:data.ncon] for g in (c.geom1, c.geom2)} - {"ground"}
    assert touching == {"wheel_fl", "wheel_rl", "wheel_fr", "wheel_rr"}
    assert not _warnings(data)


def test_drives_at_the_commanded_wheel_speed_and_climbs_the_ramp():
    model, data = _scene()
    data.ctrl[:] = 8.0  # 0.8 m/s
    _run(model, data, 2.5)
    assert data.qvel[0] == pytest.approx(8.0 * WHEEL_RADIUS_M, rel=0.05)
    _run(model, data, 5.0)  # onto the 15 deg ramp from x = 3 m
    assert data.qpos[2] > 0.5 and data.qvel[0] > 0.6


def test_opposite_sides_turn_it_in_place():
    model, data = _scene()
    data.ctrl[:] = [-10.0, 10.0]
    _run(model, data, 2.0)
    assert np.linalg.norm(data.qpos[:2]) < 0.05
    assert data.qvel[5] > 1.0  # yaw rate, rad/s (the wheels scrub: less than 2 m/s over the 0.45 m track)
