import math

import numpy as np
import pytest

from controller.trajectory import Circle, Figure8, Limits, MinJerkPath, Quintic, TrajectoryError, unwrap_yaw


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
