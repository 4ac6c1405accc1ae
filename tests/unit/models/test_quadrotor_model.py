"""The vehicle model in the Menagerie manner: names, physics sanity, random controls, hover keyframe."""
import mujoco
import numpy as np
import pytest

from sim.physics.vehicle import FEET, ROTORS, SCENE_FLAT_XML, SENSORS, VEHICLE_XML, Vehicle


@pytest.fixture(scope="module")
def scene():
    model = mujoco.MjModel.from_xml_path(str(SCENE_FLAT_XML))
    return model


def _warnings(data):
    return {mujoco.mjtWarning(i).name: int(w.number) for i, w in enumerate(data.warning) if w.number}


@pytest.mark.parametrize("path", [VEHICLE_XML, SCENE_FLAT_XML])
def test_random_controls_raise_no_warning(path):
    model = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("hover").id)
    rng = np.random.default_rng(0)
    lo, hi = model.actuator_ctrlrange.T
    for _ in range(int(3.0 / model.opt.timestep)):
        data.ctrl[:] = rng.uniform(lo, hi)
        mujoco.mj_step(model, data)
        assert not _warnings(data), _warnings(data)
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))
    assert np.all(data.act >= lo - 1e-9) and np.all(data.act <= hi + 1e-9)


def test_hover_keyframe_holds_with_hover_thrust(scene):
    data = mujoco.MjData(scene)
    key = scene.key("hover")
    mujoco.mj_resetDataKeyframe(scene, data, key.id)
    mass = scene.body("quadrotor").mass[0]
    np.testing.assert_allclose(key.ctrl, mass * 9.81 / 4)
    start = data.qpos[:3].copy()
    for _ in range(int(2.0 / scene.opt.timestep)):
        mujoco.mj_step(scene, data)
    assert np.linalg.norm(data.qpos[:3] - start) < 1e-6
    assert not _warnings(data)


def test_names_groups_and_feet(scene):
    body = scene.body("quadrotor").id
    assert scene.jnt_type[scene.body_jntadr[body]] == mujoco.mjtJoint.mjJNT_FREE
    for name in (*ROTORS, "lidar"):
        assert scene.site(name).bodyid[0] == body
    for name in ROTORS:
        assert scene.actuator(name).trntype[0] == mujoco.mjtTrn.mjTRN_SITE
    assert [scene.sensor(n).type[0] for n in SENSORS] == [
        mujoco.mjtSensor.mjSENS_GYRO, mujoco.mjtSensor.mjSENS_ACCELEROMETER, mujoco.mjtSensor.mjSENS_FRAMEQUAT,
        mujoco.mjtSensor.mjSENS_FRAMEPOS, mujoco.mjtSensor.mjSENS_FRAMELINVEL]
    vehicle_geoms = np.nonzero(scene.geom_bodyid == body)[0]
    assert len(vehicle_geoms) > 4 and np.all(scene.geom_group[vehicle_geoms] == 3)
    for foot in FEET:
        g = scene.geom(foot)
        assert g.contype[0] and g.conaffinity[0]


def test_airframe_is_in_the_briefed_envelope(scene):
    data = mujoco.MjData(scene)
    af = Vehicle(scene, data).airframe
    assert 1.3 <= af.mass_kg <= 1.6
    assert 2.0 <= af.thrust_max_n / af.hover_thrust_n <= 4.0
    assert 0.02 <= af.motor_time_constant_s <= 0.04
    assert scene.opt.timestep <= 0.002


def test_same_spin_rotors_are_on_the_diagonals(scene):
    pos = np.array([scene.site(n).pos for n in ROTORS])
    yaw_gear = np.array([scene.actuator(n).gear[5] for n in ROTORS])
    for i in range(4):
        diagonal = int(np.argmin([np.dot(pos[i, :2], pos[j, :2]) for j in range(4)]))
        assert np.sign(yaw_gear[i]) == np.sign(yaw_gear[diagonal])
        assert np.dot(pos[i, :2], pos[diagonal, :2]) < 0
    assert yaw_gear.sum() == pytest.approx(0.0)


def test_resting_on_feet_touches_with_feet_only(scene):
    data = mujoco.MjData(scene)
    vehicle = Vehicle(scene, data)
    vehicle.place(data, [0, 0, vehicle.rest_height_m + 0.05], motors_hover=False)
    for _ in range(1000):
        mujoco.mj_step(scene, data)
    feet = set(vehicle.foot_geom_ids.tolist())
    touching = {g for c in data.contact[:data.ncon] for g in (c.geom1, c.geom2)} - {scene.geom("ground").id}
    assert touching == feet
    assert data.xipos[vehicle.body_id, 2] == pytest.approx(vehicle.rest_height_m, abs=3e-3)
