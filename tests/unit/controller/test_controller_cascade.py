import math

import numpy as np
import pytest

from controller.cascade import Cascade, _attitude_error, _attitude_from_thrust
from controller.gains import load_gains
from controller.state import Setpoint, StateEstimate


def hover_estimate(position=(0, 0, 2), quat=(1, 0, 0, 0)):
    e = StateEstimate()
    e.position_m[:] = position
    e.quaternion_wxyz[:] = quat
    e.specific_force_mps2[:] = (0, 0, 9.81)
    return e


def setpoint(position=(0, 0, 2), velocity=(0, 0, 0), acceleration=(0, 0, 0), yaw=0.0):
    return Setpoint(np.array(position, float), np.array(velocity, float), np.array(acceleration, float), yaw)


def run_all(cascade, est, sp):
    cascade.update_position(est, sp)
    cascade.update_velocity(est, sp)
    cascade.update_attitude(est)
    return np.array(cascade.update_rate(est))


def test_hover_at_setpoint_commands_hover_thrust(airframe):
    c = Cascade(load_gains(), airframe, 0.002)
    f = run_all(c, hover_estimate(), setpoint())
    np.testing.assert_allclose(f, 1.5 * 9.81 / 4, rtol=1e-9)


def test_position_error_tilts_toward_target_and_feeds_forward_acceleration(airframe):
    c = Cascade(load_gains(), airframe, 0.002)
    c.update_position(hover_estimate(), setpoint(position=(1, 0, 2)))
    c.update_velocity(hover_estimate(), setpoint(position=(1, 0, 2)))
    fx, fy, fz = c.thrust_vector_n
    assert fx > 0 and fy == pytest.approx(0) and fz == pytest.approx(1.5 * 9.81)
    c2 = Cascade(load_gains(), airframe, 0.002)
    c2.update_velocity(hover_estimate(), setpoint(acceleration=(2.0, 0, 0)))
    assert c2.acceleration_setpoint_mps2[0] == pytest.approx(2.0 + 0.2 * 2.0)  # ff + D on (a_ref - a_meas)


def test_tilt_limit_and_vertical_priority(airframe):
    gains = load_gains()
    c = Cascade(gains, airframe, 0.002)
    c.update_velocity(hover_estimate(), setpoint(acceleration=(50.0, 0, 0)))
    fx, fy, fz = c.thrust_vector_n
    assert math.degrees(math.atan2(math.hypot(fx, fy), fz)) == pytest.approx(gains.velocity.tilt_max_deg)
    c.update_velocity(hover_estimate(), setpoint(acceleration=(20.0, 0, 30.0)))
    fx, fy, fz = c.thrust_vector_n
    fmax = airframe.thrust_max_n * gains.velocity.thrust_max_fraction
    assert fz == pytest.approx(fmax) and fx == pytest.approx(0.0, abs=1e-6)  # vertical first, nothing left


def test_attitude_error_identity_and_signs():
    assert _attitude_error(1, 0, 0, 0, 1, 0, 0, 0, 0.4) == pytest.approx((0, 0, 0))
    roll = 0.1
    target = (math.cos(roll / 2), math.sin(roll / 2), 0, 0)
    ex, ey, ez = _attitude_error(1, 0, 0, 0, *target, 0.4)
    assert ex == pytest.approx(2 * math.sin(roll / 2), rel=1e-9) and ey == pytest.approx(0) and ez == pytest.approx(0)
    yaw = 0.5
    ex, ey, ez = _attitude_error(1, 0, 0, 0, math.cos(yaw / 2), 0, 0, math.sin(yaw / 2), 0.4)
    assert ez == pytest.approx(2 * math.sin(0.4 * yaw / 2), rel=1e-9)  # yaw weighted; the gain divides it back


def test_attitude_from_thrust_keeps_heading_and_axis():
    q = _attitude_from_thrust(1.0, 0.5, 10.0, 0.7)
    w, x, y, z = q
    body_z = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
    np.testing.assert_allclose(body_z, np.array([1.0, 0.5, 10.0]) / np.linalg.norm([1.0, 0.5, 10.0]))
    # PX4's construction: body y is perpendicular to the heading direction (cos yaw, sin yaw, 0).
    body_y = np.array([2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)])
    assert body_y @ [math.cos(0.7), math.sin(0.7), 0.0] == pytest.approx(0.0, abs=1e-12)
    body_x = np.array([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)])
    assert body_x @ [math.cos(0.7), math.sin(0.7), 0.0] > 0.99


def test_rate_integrator_is_bounded(airframe):
    gains = load_gains()
    c = Cascade(gains, airframe, 0.002)
    # 1 rad/s of roll-rate error leaves the mixer unsaturated, so only the clamp stops the
    # integrator (at 5 rad/s^2 per s it would pass 30 rad/s^2 after 6 s; this runs 10 s).
    c.rate_override = (1.0, 0.0, 0.0)
    est = hover_estimate()
    for _ in range(5000):
        c.update_rate(est)
    assert abs(c.rate_integral_radps2[0]) <= gains.rate.integral_max_radps2 + 1e-12
    assert abs(c.rate_integral_radps2[0]) == pytest.approx(gains.rate.integral_max_radps2)
