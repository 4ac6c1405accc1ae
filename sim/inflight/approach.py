"""The least signed distance from a batch of points to one structure, compiled (issue 29; docs/mapping.md).

The mission tracks the airframe's closest approach to every structure the prior map lacks at every control
tick (`FlightMapping.track`), and looks for a scan's first return on one (`after_scan`): numpy's
`Structure.signed_distance_m` over a batch of ticks is a dozen array operations, about 0.1 ms a batch
whatever its size, most of the Python side of a flight along a new block. The same arithmetic here, in the
same order (the values are equal to the bit: `tests/unit/sim/test_approach.py`).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from sim.world.geometry import Structure


def structure_params(structure: Structure) -> np.ndarray:
    """What `least_signed_distance_m` reads of a structure: [cylinder?, centre x, y, half x, y, cos yaw, sin yaw,
    centre z, half height], each computed as `Structure` and `sim.world.shapes` compute it."""
    return np.array([structure.shape == "cylinder", *structure.center_xy_m, *structure.half_xy_m,
                     math.cos(structure.yaw_rad), math.sin(structure.yaw_rad), structure.center_m[2],
                     structure.half_height_m], dtype=np.float64)


@njit("f8(f8[:, ::1], f8[::1])", cache=True)
def least_signed_distance_m(points_m, params):
    """min over `points_m` (n, 3) of `Structure.signed_distance_m` (inf for none)."""
    cylinder, cx, cy, hx, hy, c, s, cz, hh = (params[0] != 0.0, params[1], params[2], params[3], params[4],
                                              params[5], params[6], params[7], params[8])
    least = np.inf
    for i in range(points_m.shape[0]):
        d0, d1 = points_m[i, 0] - cx, points_m[i, 1] - cy
        l0, l1 = c * d0 + s * d1, -s * d0 + c * d1
        if cylinder:
            horizontal = math.sqrt(l0 * l0 + l1 * l1) - hx
        else:
            q0, q1 = abs(l0) - hx, abs(l1) - hy
            o0, o1 = max(q0, 0.0), max(q1, 0.0)
            horizontal = math.sqrt(o0 * o0 + o1 * o1) + min(max(q0, q1), 0.0)
        vertical = abs(points_m[i, 2] - cz) - hh
        d = math.hypot(max(horizontal, 0.0), max(vertical, 0.0)) + min(max(horizontal, vertical), 0.0)
        least = min(least, d)
    return least
