import math

import numpy as np
import pytest

from controller.trajectory import (
    Circle, CornerPath, Figure8, Limits, MinJerkPath, PathLimits, Quintic, TrajectoryError, table_positions,
    unwrap_yaw,
)


def numeric_derivative(f, t, h=1e-5):
    return (f(t + h) - f(t - h)) / (2 * h)


def test_quintic_meets_boundary_conditions():
    q = Quintic(1.0, 0.5, -0.2, 4.0, -0.3, 0.1, 2.5)
    assert q.eval(0.0) == pytest.approx((1.0, 0.5, -0.2))
    assert q.eval(2.5) == pytest.approx((4.0, -0.3, 0.1))
    t = 1.1
    assert q.eval(t)[1] == pytest.approx(numeric_derivative(lambda s: q.eval(s)[0], t), rel=1e-6)
    assert q.eval(t)[2] == pytest.approx(numeric_derivative(lambda s: q.eval(s)[1], t), rel=1e-6)


def test_min_jerk_path_respects_limits_and_passes_waypoints():
    limits = Limits(speed_mps=3.0, accel_mps2=2.0, yaw_rate_radps=math.radians(45))
    wps = [[0, 0, 1], [20, 0, 5], [20, 1, 5], [0, 0, 1]]
    path = MinJerkPath(wps, [0.0, 1.0, 1.0, -2.0], 10.0, limits)
    t = np.linspace(path.start_time_s, path.end_time_s, 20001)
    samples = [path.sample(s) for s in t]
    speed = np.array([np.linalg.norm(s.velocity_mps) for s in samples])
    accel = np.array([np.linalg.norm(s.acceleration_mps2) for s in samples])
    yaw_rate = np.array([abs(s.yaw_rate_radps) for s in samples])
    assert speed.max() <= 3.0 + 1e-6 and accel.max() <= 2.0 + 1e-6 and yaw_rate.max() <= limits.yaw_rate_radps + 1e-6
    assert speed.max() > 2.9  # the long leg reaches cruise speed
    np.testing.assert_allclose(path.sample(path.end_time_s).position_m, wps[-1], atol=1e-9)
    np.testing.assert_allclose(path.sample(0.0).position_m, wps[0])  # before start: holds the first point
    assert path.sample(path.end_time_s + 5).yaw_rad == pytest.approx(-2.0)


def test_timed_yaw_sweep():
    p = [1.0, 2.0, 3.0]
    sweep = MinJerkPath([p, p], [0.0, math.pi], 0.0, durations_s=[6.0])
    assert sweep.end_time_s == 6.0
    assert sweep.sample(3.0).yaw_rad == pytest.approx(math.pi / 2)
    assert sweep.sample(6.0).yaw_rad == pytest.approx(math.pi)
    np.testing.assert_allclose(sweep.sample(3.0).velocity_mps, 0.0)


@pytest.mark.parametrize("ref", [Figure8(), Circle(radius_m=3.0, speed_mps=2.0)])
def test_analytic_paths_have_consistent_derivatives(ref):
    for t in (0.3, 2.0, 7.7):
        v_num = numeric_derivative(lambda s: ref.sample(s).position_m, t)
        a_num = numeric_derivative(lambda s: ref.sample(s).velocity_mps, t)
        np.testing.assert_allclose(ref.sample(t).velocity_mps, v_num, atol=1e-6)
        np.testing.assert_allclose(ref.sample(t).acceleration_mps2, a_num, atol=1e-6)


def test_figure8_is_the_briefed_path():
    f8 = Figure8()
    t = 3.0
    p = f8.sample(t).position_m
    np.testing.assert_allclose(p, [5 * math.sin(0.42 * t), 2.5 * math.sin(0.84 * t), 2.0])
    assert np.linalg.norm(f8.sample(0).velocity_mps) == pytest.approx(2.97, abs=0.01)


def test_bad_inputs():
    with pytest.raises(TrajectoryError, match="one yaw per waypoint"):
        MinJerkPath([[0, 0, 0], [1, 0, 0]], [0.0])
    with pytest.raises(TrajectoryError, match="finite"):
        MinJerkPath([[0, 0, 0], [np.nan, 0, 0]], [0.0, 0.0])
    with pytest.raises(TrajectoryError, match="speed_mps"):
        Limits(speed_mps=0.0)


def test_unwrap_yaw():
    assert unwrap_yaw(3.0, -3.0) == pytest.approx(-3.0 + 2 * math.pi)
    assert unwrap_yaw(0.0, 0.5) == pytest.approx(0.5)


# ---------------------------------------------------------------- CornerPath

LIMITS = PathLimits(speed_mps=6.0, climb_speed_mps=2.5, accel_mps2=3.0, yaw_rate_radps=math.radians(45))
# Limits hold at the path's own check samples; between them within this.
LIMIT_TOLERANCE = 1.005
ZIGZAG = [[0, 0, 2], [20, 0, 2], [20, 15, 5], [40, 15, 5], [45, 30, 2], [10, 40, 8], [0, 10, 4], [-10, 20, 4],
          [-15, 0, 3], [0, -5, 2]]


def dense_samples(path, n=40001):
    t = np.linspace(path.start_time_s, path.end_time_s, n)
    samples = [path.sample(s) for s in t]
    return (t, np.array([s.position_m for s in samples]), np.array([s.velocity_mps for s in samples]),
            np.array([s.acceleration_mps2 for s in samples]), np.array([s.yaw_rate_radps for s in samples]))


def speed_at(path, t_s):
    return float(np.linalg.norm(path.sample(t_s).velocity_mps))


def polyline_length(points):
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())


def test_corner_path_starts_and_ends_at_rest_on_the_end_waypoints():
    path = CornerPath(ZIGZAG, 0.0, 1.0, start_time_s=5.0, limits=LIMITS)
    assert path.start_time_s == 5.0 and path.end_time_s == pytest.approx(5.0 + path.duration_s)
    for t, wp in ((path.start_time_s, ZIGZAG[0]), (path.end_time_s, ZIGZAG[-1])):
        s = path.sample(t)
        np.testing.assert_allclose(s.position_m, wp, atol=1e-9)
        np.testing.assert_allclose(s.velocity_mps, 0.0, atol=1e-9)
        np.testing.assert_allclose(s.acceleration_mps2, 0.0, atol=1e-9)
    # Before the start and after the end: holds.
    np.testing.assert_allclose(path.sample(0.0).position_m, ZIGZAG[0], atol=1e-9)
    np.testing.assert_allclose(path.sample(path.end_time_s + 3).position_m, ZIGZAG[-1], atol=1e-9)
    assert path.sample(path.end_time_s + 3).yaw_rad == pytest.approx(1.0)


def test_corner_path_passes_through_every_waypoint_and_does_not_stop_there():
    path = CornerPath(ZIGZAG, 0.0, 0.0, limits=LIMITS)
    np.testing.assert_allclose(path.waypoints_m, ZIGZAG)
    assert len(path.waypoint_times_s) == len(ZIGZAG)
    for t, wp in zip(path.waypoint_times_s, ZIGZAG):
        np.testing.assert_allclose(path.sample(t).position_m, wp, atol=1e-9)
    assert all(speed_at(path, t) > 0.3 for t in path.waypoint_times_s[1:-1])


@pytest.mark.parametrize("waypoints", [
    ZIGZAG,
    [[0, 0, 0], [0, 0, 30], [60, 0, 30], [60, 5, 0]],  # climb, cruise, dive: the climb limit binds
    [[0, 0, 2], [0.5, 0, 2], [0.5, 0.4, 2.2], [3, 0.4, 2]],  # short legs: acceleration binds
    [[0, 0, 2], [100, 0, 2]],
])
def test_corner_path_stays_within_the_limits(waypoints):
    path = CornerPath(waypoints, 0.0, 2.0, limits=LIMITS)
    _, _, vel, acc, yaw_rate = dense_samples(path)
    assert np.linalg.norm(vel, axis=1).max() <= LIMITS.speed_mps * LIMIT_TOLERANCE
    assert np.abs(vel[:, 2]).max() <= LIMITS.climb_speed_mps * LIMIT_TOLERANCE
    assert np.linalg.norm(acc, axis=1).max() <= LIMITS.accel_mps2 * LIMIT_TOLERANCE
    assert np.abs(yaw_rate).max() <= LIMITS.yaw_rate_radps * LIMIT_TOLERANCE


def test_corner_path_reaches_cruise_speed_on_a_long_leg():
    path = CornerPath([[0, 0, 2], [100, 0, 2]], 0.0, 0.0, limits=LIMITS)
    _, _, vel, _, _ = dense_samples(path)
    assert np.linalg.norm(vel, axis=1).max() > 0.99 * LIMITS.speed_mps


def test_a_long_yaw_turn_stretches_the_whole_flight():
    quick = CornerPath([[0, 0, 2], [10, 0, 2]], 0.0, 0.0, limits=LIMITS)
    turning = CornerPath([[0, 0, 2], [10, 0, 2]], 0.0, 3 * math.pi, limits=LIMITS)
    assert turning.duration_s > quick.duration_s
    assert turning.duration_s == pytest.approx(15 / 8 * 3 * math.pi / LIMITS.yaw_rate_radps)
    _, pos, _, _, yaw_rate = dense_samples(turning)
    assert np.abs(yaw_rate).max() <= LIMITS.yaw_rate_radps * LIMIT_TOLERANCE
    assert turning.sample(turning.end_time_s).yaw_rad == pytest.approx(3 * math.pi)
    assert turning.length_m == pytest.approx(quick.length_m, rel=1e-9)  # the same path, slower


def test_corner_path_velocity_and_acceleration_are_continuous_across_corners():
    path = CornerPath(ZIGZAG, 0.0, 1.0, limits=LIMITS)
    eps = 1e-6
    for t in path.waypoint_times_s[1:-1]:
        before, after = path.sample(t - eps), path.sample(t + eps)
        np.testing.assert_allclose(before.velocity_mps, after.velocity_mps, atol=1e-4)
        np.testing.assert_allclose(before.acceleration_mps2, after.acceleration_mps2, atol=1e-3)
    # ...and everywhere (the shoulder knots between waypoints too): no jumps between close samples.
    t, _, vel, acc, _ = dense_samples(path, 200001)
    dt = t[1] - t[0]
    assert np.abs(np.diff(vel, axis=0)).max() <= LIMITS.accel_mps2 * dt * 1.01
    assert np.abs(np.diff(acc, axis=0)).max() < 1e-2


def bend(turn_deg, leg_m=40.0):
    th = math.radians(turn_deg)
    return [[-leg_m, 0, 2], [0, 0, 2], [leg_m * math.cos(th), leg_m * math.sin(th), 2]]


def test_a_shallow_bend_keeps_its_speed_and_a_square_corner_is_slow():
    shallow = CornerPath(bend(10), 0.0, 0.0, limits=LIMITS)
    square = CornerPath(bend(90), 0.0, 0.0, limits=LIMITS)
    assert speed_at(shallow, shallow.waypoint_times_s[1]) > 0.8 * LIMITS.speed_mps
    assert speed_at(square, square.waypoint_times_s[1]) < 0.25 * LIMITS.speed_mps
    # A climb straight into a horizontal cruise: nearly a stop, yet not one.
    climb = CornerPath([[0, 0, 0], [0, 0, 20], [40, 0, 20]], 0.0, 0.0, limits=LIMITS)
    assert 0.0 < speed_at(climb, climb.waypoint_times_s[1]) < 0.25 * LIMITS.speed_mps
    # Corner speed falls with the turn angle.
    speeds = [speed_at(p, p.waypoint_times_s[1]) for p in (CornerPath(bend(a), 0.0, 0.0, limits=LIMITS)
                                                           for a in (10, 30, 60, 90, 150))]
    assert speeds == sorted(speeds, reverse=True)
    # And flying through is quicker than stopping at the corner.
    stop = MinJerkPath(bend(10), [0.0] * 3, limits=Limits(LIMITS.speed_mps, LIMITS.accel_mps2))
    assert shallow.duration_s < 0.8 * (stop.end_time_s - stop.start_time_s)


def test_a_reversal_stops_at_the_waypoint():
    path = CornerPath([[0, 0, 2], [10, 0, 2], [0, 0, 2]], 0.0, 0.0, limits=LIMITS)
    assert speed_at(path, path.waypoint_times_s[1]) == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("waypoints", [ZIGZAG, bend(90), [[0, 0, 0], [0, 0, 20], [40, 0, 20]]])
def test_corner_path_length_is_its_arc_length(waypoints):
    path = CornerPath(waypoints, 0.0, 0.0, limits=LIMITS)
    _, pos, _, _, _ = dense_samples(path, 200001)
    numeric = float(np.linalg.norm(np.diff(pos, axis=0), axis=1).sum())
    assert path.length_m == pytest.approx(numeric, rel=1e-4)
    assert path.length_m >= polyline_length(waypoints)
    assert path.length_m > polyline_length(waypoints) + 1e-3  # the corners are rounded, not the polyline


def box_clearance(lo, hi):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)

    def clearance(points):
        q = np.maximum(lo - points, points - hi)
        return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)
    return clearance


# A box just outside a square left turn, before the corner: the polyline keeps
# 0.3 m from it, the turn swings out toward it.
CORNER = [[-20, 0, 2], [0, 0, 2], [0, 20, 2]]
BOX = box_clearance([-3.0, -3.0, 0.0], [-0.3, -0.3, 4.0])


def test_a_corner_cut_is_fixed_by_inserting_waypoints():
    first = CornerPath(CORNER, 0.0, 0.0, limits=LIMITS, clearance_fn=BOX)
    assert first.min_clearance_found_m < 0.25  # the plain solve cuts toward the box
    assert len(first.waypoints_m) == len(CORNER)
    path = CornerPath(CORNER, 0.0, 0.0, limits=LIMITS, clearance_fn=BOX, min_clearance_m=0.28)
    assert path.min_clearance_found_m >= 0.28
    assert len(path.waypoints_m) > len(CORNER)
    for wp in CORNER:  # the given waypoints are kept, in order
        assert np.min(np.linalg.norm(path.waypoints_m - wp, axis=1)) == 0.0
    _, pos, vel, acc, _ = dense_samples(path)
    assert BOX(pos).min() >= 0.28 - 1e-3  # also between the check samples
    assert np.linalg.norm(vel, axis=1).max() <= LIMITS.speed_mps * LIMIT_TOLERANCE
    assert np.linalg.norm(acc, axis=1).max() <= LIMITS.accel_mps2 * LIMIT_TOLERANCE


def test_clearance_is_reported_only_with_a_clearance_fn():
    assert CornerPath(CORNER, 0.0, 0.0).min_clearance_found_m is None
    far = CornerPath(CORNER, 0.0, 0.0, clearance_fn=box_clearance([50, 50, 0], [60, 60, 5]), min_clearance_m=1.0)
    assert far.min_clearance_found_m > 40.0
    assert len(far.waypoints_m) == len(CORNER)


def test_a_polyline_that_itself_lacks_clearance_raises_naming_the_place():
    with pytest.raises(TrajectoryError, match=r"cuts the clearance at \(.*\) m between waypoints .*0\.500 m"):
        CornerPath(CORNER, 0.0, 0.0, clearance_fn=BOX, min_clearance_m=0.5)


@pytest.mark.parametrize("waypoints, message", [
    ([[0, 0, 0]], "n >= 2"),
    ([[0, 0], [1, 1]], "n >= 2"),
    ([[0, 0, 0], [np.inf, 0, 0]], "finite"),
    ([[1, 2, 3], [1, 2, 3.0005], [1, 2, 3]], "single point"),
])
def test_corner_path_bad_waypoints(waypoints, message):
    with pytest.raises(TrajectoryError, match=message):
        CornerPath(waypoints, 0.0, 0.0)


def test_corner_path_bad_arguments():
    wps = [[0, 0, 0], [1, 0, 0]]
    with pytest.raises(TrajectoryError, match="finite"):
        CornerPath(wps, 0.0, np.nan)
    with pytest.raises(TrajectoryError, match="min_clearance_m"):
        CornerPath(wps, 0.0, 0.0, min_clearance_m=-1.0)
    with pytest.raises(TrajectoryError, match="clearance_fn returned"):
        CornerPath(wps, 0.0, 0.0, clearance_fn=lambda p: np.ones(3))
    for name in ("speed_mps", "climb_speed_mps", "accel_mps2", "yaw_rate_radps"):
        with pytest.raises(TrajectoryError, match=name):
            PathLimits(**{name: 0.0})
        with pytest.raises(TrajectoryError, match=name):
            PathLimits(**{name: math.inf})
    assert TrajectoryError.input_error


def test_near_duplicate_waypoints_are_dropped():
    path = CornerPath([[0, 0, 2], [0, 0, 2.0005], [10, 0, 2], [10, 0.0002, 2], [10, 10, 2]], 0.0, 0.0)
    np.testing.assert_allclose(path.waypoints_m, [[0, 0, 2], [10, 0, 2], [10, 10, 2]])


def test_table_positions_are_the_samples():
    # the whole reference at once, as `sample` gives each point (before, inside and past its segments)
    for path in (CornerPath(ZIGZAG, 0.0, 1.0, start_time_s=5.0, limits=LIMITS),
                 MinJerkPath([[0.0, 0.0, 2.0], [4.0, 1.0, 3.0], [6.0, -2.0, 3.0]], [0.0, 0.5, 1.0], 2.0)):
        times = np.append(np.arange(path.start_time_s - 1.0, path.end_time_s + 1.0, 0.1), path.end_time_s)
        want = np.array([path.sample(float(t)).position_m for t in times])
        assert np.array_equal(table_positions(path.table, times), want)
