"""Pure pursuit on a kinematic skid-steer model (no MuJoCo): it arrives, keeps to the path, keeps the limits."""
import math

import numpy as np
import pytest

from controller.pursuit import PurePursuit, PursuitConfig


def _drive(path, start_xy, yaw, config=PursuitConfig(), dt=0.02, t_max=120.0, track_scale=1.0):
    """Integrate the rover's kinematics: v = mean side speed, yaw rate = difference / effective track
    (times `track_scale`: a real rover's scrub differs from the controller's model)."""
    ctl = PurePursuit(path, config)
    xy, t, trace, cmds = np.array(start_xy, float), 0.0, [], []
    while t < t_max:
        cmd = ctl.command(xy, yaw, dt)
        cmds.append(cmd)
        if cmd.arrived:
            break
        v = 0.5 * (cmd.left_radps + cmd.right_radps) * config.wheel_radius_m
        omega = (cmd.right_radps - cmd.left_radps) * config.wheel_radius_m / (config.effective_track_m * track_scale)
        xy = xy + dt * v * np.array([math.cos(yaw), math.sin(yaw)])
        yaw += dt * omega
        trace.append(xy.copy())
        t += dt
    return ctl, np.array(trace), cmds, t


def _cross_track(path, points):
    path = np.asarray(path, float)
    best = np.full(len(points), np.inf)
    for a, b in zip(path[:-1], path[1:]):
        d = b - a
        u = np.clip((points - a) @ d / (d @ d), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(a + u[:, None] * d - points, axis=1))
    return best


@pytest.mark.parametrize("track_scale", [0.8, 1.0, 1.3])
def test_follows_an_l_shaped_path_to_its_end(track_scale):
    path = [[0, 0], [20, 0], [20, 15]]
    ctl, trace, cmds, t = _drive(path, [0, 0], 0.0, track_scale=track_scale)
    assert cmds[-1].arrived
    assert np.linalg.norm(trace[-1] - [20, 15]) <= ctl.config.arrive_tolerance_m + 0.05
    # corners are cut by about the lookahead, straights are held
    assert _cross_track(path, trace).max() < 0.6 * ctl.config.lookahead_m
    driven = float(np.sum(np.linalg.norm(np.diff(trace, axis=0), axis=1)))
    assert driven == pytest.approx(35.0, rel=0.05)
    assert t < 35.0 / ctl.config.cruise_speed_mps + 8.0


def test_wheel_speed_and_acceleration_limits_hold():
    config = PursuitConfig(cruise_speed_mps=5.0, max_wheel_speed_radps=12.0)
    path = [[0, 0], [10, 0], [10, 10], [0, 10]]
    _, _, cmds, _ = _drive(path, [0, 0], 0.0, config=config)
    wheels = np.array([[c.left_radps, c.right_radps] for c in cmds])
    assert np.abs(wheels).max() <= 12.0 + 1e-9
    speeds = np.array([c.speed_mps for c in cmds])
    # speeding up keeps the acceleration limit (slowing down may be quicker: the wheel limit on an arc)
    assert np.all(np.diff(speeds) <= config.max_accel_mps2 * 0.02 + 1e-9)


def test_facing_away_it_turns_on_the_spot_first():
    ctl = PurePursuit([[0, 0], [10, 0]])
    cmd = ctl.command([0, 0], math.pi, 0.02)
    assert cmd.speed_mps == 0.0 and cmd.left_radps == -cmd.right_radps != 0.0
    _, trace, cmds, _ = _drive([[0, 0], [10, 0]], [0, 0], math.pi)
    assert cmds[-1].arrived and np.abs(trace[:, 1]).max() < 0.5


def test_stops_at_the_end_without_overshoot():
    _, trace, cmds, _ = _drive([[0, 0], [6, 0]], [0, 0], 0.0)
    assert trace[:, 0].max() <= 6.0 + 1e-6
    assert cmds[-1].arrived and cmds[-2].speed_mps < 0.6


def test_bad_input_is_rejected():
    with pytest.raises(ValueError, match="path"):
        PurePursuit([[0, 0]])
    with pytest.raises(ValueError, match="lookahead_m"):
        PursuitConfig(lookahead_m=0.0)


def test_progress_holds_when_the_rover_is_a_hair_behind_it():
    """Turning on the spot moves the rover's centre by rounding noise, here 1e-19 m behind the path's
    start: its progress must stay there, not jump to the next vertex 2.1 m ahead (which aimed the
    pursuit past the corner of a box the rover then drove into; issue 26, item 2)."""
    path = [[17.5, 0.0], [16.782, 1.973], [12.849, 2.339]]
    ctl = PurePursuit(path)
    first = ctl.command([17.5, 1e-19], math.pi, 0.008)
    again = ctl.command([17.5, -1e-19], math.pi, 0.008)
    assert again.remaining_m == pytest.approx(first.remaining_m, abs=1e-9)
    assert ctl.arrays[4][0] < 1e-9  # S_PROGRESS


def _inside_cut(trace, corner_xy, offset_m):
    """How far the trace reaches into the quadrant inside a left turn at `corner_xy` (east, then north),
    past a boundary `offset_m` from the path: an obstacle corner the planner kept `offset_m` away."""
    dx = np.maximum(trace[:, 0] - (corner_xy[0] - offset_m), 0.0)
    dy = np.maximum(corner_xy[1] + offset_m - trace[:, 1], 0.0)
    return offset_m - float(np.hypot(dx, dy).min())


@pytest.mark.parametrize("track_scale", [0.8, 1.0, 1.3])
def test_corner_cut_is_bounded_by_max_corner_cut(track_scale):
    """The planner keeps `rover.clearance_m` from obstacles; the pursuit, given it as max_corner_cut_m,
    shortens its lookahead at a corner so it cuts no deeper (issue 26, item 2). Unbounded, the full
    lookahead cuts a 90 deg corner by up to 0.14 m on this model."""
    path, corner = [[0, 0], [20, 0], [20, 15]], (20.0, 0.0)
    bound = 0.05
    ctl, trace, cmds, _ = _drive(path, [0, 0], 0.0, config=PursuitConfig(max_corner_cut_m=bound),
                                 track_scale=track_scale)
    assert cmds[-1].arrived
    assert _inside_cut(trace, corner, 0.6) <= bound
    _, free, _, _ = _drive(path, [0, 0], 0.0, track_scale=track_scale)
    assert _inside_cut(free, corner, 0.6) > _inside_cut(trace, corner, 0.6)


def test_bounded_pursuit_config_is_checked():
    with pytest.raises(ValueError, match="max_corner_cut_m"):
        PursuitConfig(max_corner_cut_m=-0.1)
    with pytest.raises(ValueError, match="min_lookahead_m"):
        PursuitConfig(min_lookahead_m=2.0)
