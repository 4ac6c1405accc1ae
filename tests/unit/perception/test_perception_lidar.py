import math

import mujoco
import numpy as np
import pytest

from perception import Lidar, LidarConfig, Pose, PoseError, SweepPlan, constant_twist_pose_fn, kinematic_sweep
from perception.pose import quat_from_yaw
from tests.unit.perception.worlds import plane_world

EXACT = dict(range_noise_m=0.0, dropout_prob=0.0, grazing_dropout_prob=0.0)


def _hover(z_m: float, yaw_rad: float = 0.0):
    pose = Pose(np.array([0.0, 0.0, z_m]), quat_from_yaw(yaw_rad))
    return lambda t_s: pose


def test_noise_free_points_lie_on_the_ground_and_the_vehicle_is_masked():
    model, data, _ = plane_world(ground_z=1.5)
    lidar = Lidar(model, LidarConfig(**EXACT), site="vehicle/lidar")
    body_z = data.xpos[lidar.body_id, 2]
    scan = lidar.scan(data, 0.0, _hover(body_z))  # true motion from data: the vehicle at rest
    assert scan.ranges_m.shape == (1081,)
    # The vehicle sits in the beams' way (legs and feet beside the sensor): group 3 is masked,
    # so every return is on the ground.
    np.testing.assert_allclose(scan.points_m[:, 2], 1.5, atol=1e-9)
    # Straight down from the site (0.1 m below the body).
    assert np.nanmin(scan.ranges_m) == pytest.approx(body_z - 0.1 - 1.5, abs=1e-6)
    # Beams of the upper 90 deg wedge and those reaching the ground beyond 30 m give no return.
    assert 0 < scan.returns < 1081


def test_nothing_beyond_max_range_or_below_min_range():
    model, data, _ = plane_world()
    assert Lidar(model, LidarConfig(**EXACT, max_range_m=4.0), site="vehicle/lidar").scan(data, 0.0, _hover(6.0)).returns == 0
    near = Lidar(model, LidarConfig(**EXACT, min_range_m=5.95), site="vehicle/lidar").scan(data, 0.0, _hover(6.0))
    assert np.nanmin(near.ranges_m) >= 5.95


def test_range_noise_is_seeded_and_has_the_configured_sigma():
    model, data, _ = plane_world()
    cfg = LidarConfig(range_noise_m=0.03, dropout_prob=0.0, grazing_dropout_prob=0.0, seed=7)
    a = Lidar(model, cfg, site="vehicle/lidar").scan(data, 0.0, _hover(5.0))
    b = Lidar(model, cfg, site="vehicle/lidar").scan(data, 0.0, _hover(5.0))
    np.testing.assert_array_equal(a.points_m, b.points_m)
    exact = Lidar(model, LidarConfig(**EXACT), site="vehicle/lidar").scan(data, 0.0, _hover(5.0))
    err = a.ranges_m - exact.ranges_m
    assert np.nanstd(err) == pytest.approx(0.03, rel=0.15)


def test_dropouts_grow_at_grazing_incidence():
    model, data, _ = plane_world()
    cfg = LidarConfig(range_noise_m=0.0, dropout_prob=0.01, grazing_dropout_prob=0.5, max_incidence_deg=89.0)
    lidar = Lidar(model, cfg, site="vehicle/lidar")
    hits = np.zeros(1081)
    for k in range(20):
        hits += np.isfinite(lidar.scan(data, 0.025 * k, _hover(3.0)).ranges_m)
    angle = np.abs(np.degrees(cfg.beam_angles_rad()))  # incidence on level ground = beam angle from nadir
    steep, grazing = hits[angle < 20].mean() / 20, hits[(angle > 70) & (angle < 80)].mean() / 20
    assert steep > 0.95 and grazing < 0.8


def test_beam_timing_follows_the_turning_vehicle():
    """A vertical fan yawing at 720 deg/s: each beam's azimuth is the yaw at its own firing time."""
    model, data, _ = plane_world(with_vehicle=False)  # sensor on the yaw axis: the origin stays put
    lidar = Lidar(model, LidarConfig(**EXACT))
    rate = 4.0 * math.pi

    def truth(t_s):
        return Pose(np.array([0.0, 0.0, 5.0]), quat_from_yaw(rate * t_s))

    scan = lidar.scan(data, 0.0, truth, truth)
    hit = np.isfinite(scan.ranges_m)
    forward = lidar.config.beam_angles_rad()[hit] > 0.05
    azimuth = np.arctan2(scan.points_m[forward, 1], scan.points_m[forward, 0])
    expected = rate * scan.beam_time_s[hit][forward]
    np.testing.assert_allclose(azimuth, expected, atol=1e-9)
    assert np.ptp(expected) > math.radians(3)  # the fan turned that much while the beams fired


def test_pose_error_of_the_estimate_is_carried_into_the_points():
    model, data, _ = plane_world()
    lidar = Lidar(model, LidarConfig(**EXACT), site="vehicle/lidar")
    truth = _hover(5.0)
    biased = lambda t: Pose(np.array([0.2, -0.1, 5.05]), quat_from_yaw(0.0))  # noqa: E731
    exact = lidar.scan(data, 0.0, truth, truth)
    shifted = lidar.scan(data, 0.0, biased, truth)
    np.testing.assert_allclose(shifted.points_m - exact.points_m, np.tile([0.2, -0.1, 0.05], (exact.returns, 1)),
                               atol=1e-9)


def test_flying_vehicle_motion_is_read_from_data():
    """Without true_pose_fn the scan extrapolates the vehicle's twist from MjData."""
    model, data, _ = plane_world()
    lidar = Lidar(model, LidarConfig(**EXACT), site="vehicle/lidar")
    data.qvel[5] = 2.0  # yaw rate, rad/s (free joint angular velocity, local = world here)
    data.qvel[0] = 0.5  # forward speed
    mujoco.mj_forward(model, data)
    q0 = data.xquat[lidar.body_id].copy()
    p0 = data.xpos[lidar.body_id].copy()
    truth = constant_twist_pose_fn(Pose(p0, q0), np.array([0.5, 0, 0]), np.array([0, 0, 2.0]), data.time)
    from_data = lidar.scan(data, data.time, truth)
    explicit = lidar.scan(data, data.time, truth, truth)
    hit = np.isfinite(from_data.ranges_m) & np.isfinite(explicit.ranges_m)
    np.testing.assert_allclose(from_data.ranges_m[hit], explicit.ranges_m[hit], atol=1e-9)


def test_horizontal_mode_ranges_to_surrounding_walls():
    def walls(spec, rng):
        for x, y, sx, sy in ((3, 0, 0.05, 5), (-3, 0, 0.05, 5), (0, 3, 5, 0.05), (0, -3, 5, 0.05)):
            spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[sx, sy, 3], pos=[x, y, 2])

    model, data, _ = plane_world(build=walls, with_vehicle=False)
    lidar = Lidar(model, LidarConfig(mode="horizontal", **EXACT))
    scan = lidar.scan(data, 0.0, _hover(1.0))
    ahead = scan.ranges_m[540]  # centre beam along +x
    assert ahead == pytest.approx(2.95, abs=1e-6)
    np.testing.assert_allclose(np.abs(scan.points_m[:, :2]).max(axis=1), 2.95, atol=1e-6)


def test_kinematic_sweep_covers_the_site_and_reports_its_bias():
    model, data, _ = plane_world()
    lidar = Lidar(model, LidarConfig(), site="vehicle/lidar")
    sweep = kinematic_sweep(lidar, data, SweepPlan((0.0, 0.0, 6.0)), np.random.default_rng(0),
                            PoseError(position_bias_m=0.05))
    assert len(sweep.scans) == 80  # 180 deg at 90 deg/s, 25 ms per scan
    points = np.concatenate([s.points_m for s in sweep.scans])
    near = np.hypot(points[:, 0], points[:, 1]) < 1.0
    assert near.sum() > 2000
    assert np.median(points[near, 2]) == pytest.approx(sweep.position_bias_m[2], abs=0.01)


def test_a_sweep_back_turns_the_other_way_over_the_same_span_with_the_hover_s_bias():
    model, data, _ = plane_world()
    lidar = Lidar(model, LidarConfig(), site="vehicle/lidar")
    plan = SweepPlan((0.0, 0.0, 6.0), yaw_start_rad=0.3)
    first = kinematic_sweep(lidar, data, plan, np.random.default_rng(0), PoseError(position_bias_m=0.05))
    back = plan.back()
    assert (back.yaw_start_rad, back.yaw_end_rad, back.yaw_direction) == pytest.approx((0.3 + math.pi, 0.3, -1.0))
    again = kinematic_sweep(lidar, data, back, np.random.default_rng(1), PoseError(position_bias_m=0.05),
                            t_start_s=plan.duration_s, held_bias=first)
    assert np.array_equal(again.position_bias_m, first.position_bias_m)
    assert np.array_equal(again.attitude_bias_rotvec, first.attitude_bias_rotvec)
    # Its first scan looks where the first sweep's last one did.
    turn = abs(_scan_yaw(again.scans[0]) - _scan_yaw(first.scans[-1]))
    assert math.degrees(min(turn, math.pi - turn)) < 5.0


def _scan_yaw(scan) -> float:
    ground = scan.points_m - scan.points_m.mean(axis=0)
    direction = np.linalg.svd(ground[:, :2], full_matrices=False)[2][0]
    return math.atan2(direction[1], direction[0]) % math.pi


def test_missing_site_is_an_input_error():
    model, _, _ = plane_world()
    with pytest.raises(ValueError, match="site"):
        Lidar(model, site="no_such_site")


def test_points_on_a_height_field_terrain_tile():
    """The mission's terrain is height-field tiles: returns lie on the field's surface."""
    n, size, z_top = 65, 8.0, 2.0
    x = np.linspace(-size, size, n)
    gx, gy = np.meshgrid(x, x)
    field = 0.5 + 0.5 * np.sin(gx / 2.0) * np.cos(gy / 3.0)  # in [0, 1], scaled by z_top

    def terrain(spec, rng):
        spec.add_hfield(name="tile", size=[size, size, z_top, 0.5], nrow=n, ncol=n, userdata=field.ravel())
        spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname="tile", pos=[0, 0, -10.0])

    model, data, _ = plane_world(ground_z=-20.0, build=terrain, with_vehicle=False)
    lidar = Lidar(model, LidarConfig(**EXACT))
    scan = lidar.scan(data, 0.0, _hover(0.0))
    p = scan.points_m
    assert scan.returns > 300
    inside = (np.abs(p[:, 0]) < size - 0.5) & (np.abs(p[:, 1]) < size - 0.5)
    # MuJoCo's height field is piecewise linear between samples: compare with bilinear interpolation.
    from scipy.interpolate import RegularGridInterpolator

    surface = RegularGridInterpolator((x, x), field.T)
    expected = -10.0 + z_top * surface(p[inside, :2])
    np.testing.assert_allclose(p[inside, 2], expected, atol=0.02)


@pytest.mark.parametrize("body_rates", [True, False])
def test_scan_ends_compiled_are_the_python_poses_to_the_bit(body_rates):
    """`Lidar.scan` evaluates a constant twist compiled at the scan's ends; the same numbers as calling it."""
    from perception.lidar import _scan_ends

    rng = np.random.default_rng(int(body_rates))
    for k in range(200):
        q = rng.normal(size=4)
        w = rng.normal(0.0, 2.0, 3) * (1e-14 if k % 10 == 0 else 1.0)  # and the small-angle branch
        twist = constant_twist_pose_fn(Pose(rng.normal(0.0, 50.0, 3), q / np.linalg.norm(q)),
                                       rng.normal(0.0, 3.0, 3), w, rng.uniform(0.0, 100.0), body_rates=body_rates)
        t0 = twist.t_ref_s + rng.uniform(-0.1, 0.1)
        ends = _scan_ends(twist, t0, t0 + 0.025, np.zeros((2, 7)))
        python = _scan_ends(lambda t: twist(t), t0, t0 + 0.025, np.zeros((2, 7)))
        assert np.array_equal(ends.view(np.int64), python.view(np.int64))
