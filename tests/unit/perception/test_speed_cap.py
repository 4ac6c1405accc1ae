"""The speed cap along the path as seen free (perception/flight_kernel.py's `cap_check`, issue 29): the
vehicle never flies into space it has not seen free within its stopping distance."""
import math

import numpy as np
import pytest

from perception import flight_kernel as fk
from perception.occupancy import OccupancyConfig, OccupancyMap
from planner.replan import BRAKE_DISTANCE_FACTOR, braking_distance_m, safe_speed_mps

CLEARANCE_M = 1.0
RADIUS_M = 0.95
ACCEL = 3.0
PERIOD_S = 0.2
RANGE_M = 30.0


def straight_map(seen_to_x: float):
    """A 1 m grid; the cells along y = 10, z = 5 seen free from x = 5 to `seen_to_x` (a beam without return
    and one ray to the side, so the tube is seen too)."""
    nz, ny, nx = 10, 20, 80
    omap = OccupancyMap((0.0, 0.0, 0.0), 1.0, (nz, ny, nx), np.full((ny, nx), -100.0),
                        config=OccupancyConfig(extrude_above_ground_m=None))
    origin = np.array([5.0, 10.0, 5.0])
    ends = np.array([[seen_to_x, 10.0, 5.0]])
    omap.integrate(origin[None], ends, np.array([False]))
    return omap


def check(omap, speed_mps, length_m=50.0, trusted=None, on=True, t_s=0.0):
    """`cap_check` at `t_s` on a reference along +x from x = 5 at `speed_mps` for `length_m`; returns the state."""
    nz, ny, nx = omap.shape
    state = np.zeros(fk.STATE_SIZE)
    state[fk.S_CAP_ON] = 1.0 if on else 0.0
    state[fk.S_PERIOD_S] = PERIOD_S
    state[fk.S_CAP_CLEAR_M], state[fk.S_CAP_RADIUS_M] = CLEARANCE_M, RADIUS_M
    state[fk.S_CAP_ACCEL], state[fk.S_CAP_RANGE_M] = ACCEL, RANGE_M
    state[fk.S_CAP_SUSPEND_S] = -math.inf
    params = np.zeros(fk.PARAMS_SIZE)
    params[fk.P_OX], params[fk.P_OY], params[fk.P_OZ], params[fk.P_CELL] = *omap.origin_m[:2], omap.origin_m[2], omap.cell_m
    params[fk.P_NX], params[fk.P_NY], params[fk.P_NZ] = nx, ny, nz
    times = np.arange(0.0, length_m / speed_mps + 1e-9, 0.1)
    look_p = np.column_stack([5.0 + speed_mps * times, np.full_like(times, 10.0), np.full_like(times, 5.0)])
    state[fk.S_N_LOOK] = len(times)
    trusted = np.zeros(omap.logodds.size, np.uint8) if trusted is None else trusted
    fk.cap_check(state, params, times, look_p, omap.state, omap.seen, trusted, t_s)
    return state


def test_the_braking_model_is_the_planners():
    # perception may not import the planner: the kernel keeps its own copy of the brake's factor
    assert fk.BRAKE_DISTANCE_FACTOR == BRAKE_DISTANCE_FACTOR


def test_too_fast_for_the_range_seen_free_is_caught():
    # 15 m seen free ahead; at 8 m/s braking (3 m/s^2, a scan period of latency) needs 17.6 m + the clearance
    omap = straight_map(20.0)
    assert braking_distance_m(8.0, ACCEL, PERIOD_S) + CLEARANCE_M > 15.0
    s = check(omap, 8.0)
    assert s[fk.S_CAP_HIT] == 1.0 and s[fk.S_PYTHON] == 1.0
    assert s[fk.S_CAP_ROOM] == pytest.approx(15.5, abs=0.3)  # to the last seen cell's far side
    # the speed that fits is the planner's safe speed for the same room
    assert s[fk.S_CAP_SPEED] == pytest.approx(safe_speed_mps(s[fk.S_CAP_ROOM], CLEARANCE_M, ACCEL, PERIOD_S), rel=1e-9)
    assert s[fk.S_CAP_VMAX] == pytest.approx(8.0, rel=1e-6)


def test_slow_enough_is_left_alone():
    s = check(straight_map(20.0), 3.0)
    assert s[fk.S_CAP_HIT] == 0.0 and s[fk.S_PYTHON] == 0.0
    assert 3.0 < s[fk.S_CAP_SPEED] < 8.0


def test_unseen_space_right_ahead_allows_no_speed():
    s = check(straight_map(5.2), 1.0)  # its own cell only: 0.5 m ahead, less than the clearance
    assert s[fk.S_CAP_SPEED] == 0.0 and s[fk.S_CAP_HIT] == 1.0


def test_a_path_seen_free_to_its_end_is_not_capped():
    # the reference stops at its end by itself (within the deceleration limit)
    s = check(straight_map(20.0), 8.0, length_m=12.0)
    assert s[fk.S_CAP_HIT] == 0.0 and math.isinf(s[fk.S_CAP_SPEED])


def test_the_cap_is_off_while_the_prior_is_trusted():
    s = check(straight_map(20.0), 8.0, on=False)
    assert s[fk.S_CAP_HIT] == 0.0 and s[fk.S_CAP_ROOM] == 0.0


def test_the_reference_from_now_on_is_checked():
    # 1 s into the reference the vehicle is 8 m along: 7.5 m seen ahead of it
    s = check(straight_map(20.0), 8.0, t_s=1.0)
    assert s[fk.S_CAP_ROOM] == pytest.approx(7.5, abs=0.3)


def test_an_occupied_cell_by_the_path_cuts_the_range_unless_trusted():
    omap = straight_map(30.0)
    cell = (5 * omap.shape[1] + 11) * omap.shape[2] + 15  # z 5, y 11 (beside the path), x 15
    omap.state[cell] = 1
    s = check(omap, 3.0)
    assert s[fk.S_CAP_ROOM] < 10.0  # cut where the cell's cube comes within the radius of the path
    trusted = np.zeros(omap.logodds.size, np.uint8)
    trusted[cell] = 1  # a prior structure's cell: the trajectories keep their clearance from it exactly
    assert check(omap, 3.0, trusted=trusted)[fk.S_CAP_ROOM] > 24.0
