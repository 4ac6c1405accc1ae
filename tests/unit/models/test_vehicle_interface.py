"""sim.physics.vehicle.Vehicle: found by name in any model (MjSpec attach), airframe derived, sensors read."""
import mujoco
import numpy as np
import pytest

from sim.physics.vehicle import SCENE_FLAT_XML, VEHICLE_XML, SensorNoise, Vehicle, VehicleError


def _attached_world():
    world = mujoco.MjSpec()
    world.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    world.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[20, 20, 0.1])
    box = world.worldbody.add_body(name="crate", pos=[3, 0, 0.5])
    box.add_freejoint()
    box.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.3, 0.3, 0.3])
    world.add_actuator(name="other", target="crate", trntype=mujoco.mjtTrn.mjTRN_BODY)
    frame = world.worldbody.add_frame(pos=[5.0, -2.0, 1.0])
    frame.attach_body(mujoco.MjSpec.from_file(str(VEHICLE_XML)).body("quadrotor"), "", "")
    model = world.compile()
    return model, mujoco.MjData(model)


@pytest.mark.filterwarnings("ignore:Attaching a spec with an empty prefix")
def test_vehicle_found_in_an_attached_world_with_the_same_airframe():
    scene = mujoco.MjModel.from_xml_path(str(SCENE_FLAT_XML))
    ref = Vehicle(scene, mujoco.MjData(scene)).airframe
    model, data = _attached_world()
    vehicle = Vehicle(model, data)
    af = vehicle.airframe
    assert af.mass_kg == ref.mass_kg
    np.testing.assert_allclose(af.allocation, ref.allocation)
    np.testing.assert_allclose(af.inertia_kgm2, ref.inertia_kgm2)
    vehicle.place(data, [5.0, -2.0, 3.0], yaw_rad=0.5)
    est = vehicle.read_estimate(data)
    np.testing.assert_allclose(est.position_m, data.xipos[vehicle.body_id], atol=1e-12)
    assert est.yaw_rad == pytest.approx(0.5)
    np.testing.assert_allclose(data.ctrl[vehicle.actuator_ids], vehicle.airframe.hover_thrusts_n)


def test_allocation_matches_rotor_geometry():
    scene = mujoco.MjModel.from_xml_path(str(SCENE_FLAT_XML))
    af = Vehicle(scene, mujoco.MjData(scene)).airframe
    np.testing.assert_allclose(af.allocation @ af.mixer, np.eye(4), atol=1e-12)
    # rotor0 is front-right: its thrust lifts the right side (negative roll) and the nose (negative pitch).
    assert af.allocation[1, 0] < 0 and af.allocation[2, 0] < 0
    np.testing.assert_allclose(af.allocation[0], 1.0)


def test_missing_parts_are_named():
    spec = mujoco.MjSpec.from_file(str(VEHICLE_XML))
    spec.actuator("rotor2").name = "motor2"
    model = spec.compile()
    with pytest.raises(VehicleError, match="rotor2"):
        Vehicle(model, mujoco.MjData(model))


def test_noise_is_seeded_and_biased():
    scene = mujoco.MjModel.from_xml_path(str(SCENE_FLAT_XML))
    noise = SensorNoise(position_sigma_m=0.02, gyro_sigma_radps=0.01, attitude_sigma_rad=0.01, position_bias_sigma_m=0.1)
    reads = []
    for _ in range(2):
        data = mujoco.MjData(scene)
        v = Vehicle(scene, data, noise=noise, seed=3)
        v.place(data, [0, 0, 1])
        reads.append(np.array([v.read_estimate(data).position_m.copy() for _ in range(200)]))
    np.testing.assert_array_equal(reads[0], reads[1])
    assert 0.01 < reads[0][:, 0].std() < 0.03
    assert np.linalg.norm(reads[0].mean(axis=0) - [0, 0, 1]) > 0.005  # a constant bias was drawn
    q = v.read_estimate(data).quaternion_wxyz
    assert np.linalg.norm(q) == pytest.approx(1.0)
    with pytest.raises(VehicleError, match="gyro_sigma_radps"):
        SensorNoise(gyro_sigma_radps=float("nan"))


def test_sensors_found_when_not_adjacent(tmp_path):
    xml = VEHICLE_XML.read_text().replace(
        '<gyro name="gyro" site="imu"/>', '<gyro name="gyro" site="imu"/>\n    <velocimeter name="other" site="imu"/>')
    path = tmp_path / "quadrotor_extra_sensor.xml"
    path.write_text(xml)
    model = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(model)
    vehicle = Vehicle(model, data)
    vehicle.place(data, [1.0, 2.0, 3.0], yaw_rad=-0.3, velocity_mps=(0.5, 0.0, 0.0))
    est = vehicle.read_estimate(data)
    np.testing.assert_allclose(est.position_m, [1.0, 2.0, 3.0])
    np.testing.assert_allclose(est.velocity_mps, [0.5, 0.0, 0.0])
    assert est.yaw_rad == pytest.approx(-0.3)
    np.testing.assert_allclose(est.specific_force_mps2, [0.0, 0.0, 9.81], atol=1e-6)
