"""The airframe's closest approach to any structure or the ceiling over a flight (`min_clearance_m`).

Per control tick: the distance from the vehicle's centre to the world
geometry's solids (`sim.world.geometry.MapGeometry.structure_clearance_m`, here compiled to the
bit) less the airframe's bounding radius; within `EXACT_CLEARANCE_WITHIN_M`
of a structure, geom to geom with `mj_geomDistance` for every pair whose
bounding spheres come closer than the minimum so far. The distance field
moves no faster than the vehicle, so a tick whose distance from the last
evaluated point cannot bring the sphere below the minimum (or into the
exact band) is skipped.

`update()` runs the compiled step from Python; the mission's compiled loop
calls the same code by `address` with `descriptor` (sim/physics/stepping.py), so
either side gives the same minimum to the bit.
"""
from __future__ import annotations

import math

import mujoco
import numpy as np
from numba import carray, cfunc, njit, types

from controller.native import call_double, voidptr
from sim.physics.stepping import mujoco_address
from sim.world.geometry import MapGeometry

# Within this of a structure (by the airframe's bounding sphere), the clearance is
# measured geom to geom; further out the bounding-sphere distance is exact enough.
EXACT_CLEARANCE_WITHIN_M = 1.0
# `StructureClearance.state`
C_MIN, C_ANCHOR_X, C_ANCHOR_Y, C_ANCHOR_Z, C_AT_ANCHOR = range(5)
# `StructureClearance.params`
P_BOUNDING_RADIUS, P_CEILING, P_HAS_CEILING = range(3)
_MJ_GEOM_DISTANCE = mujoco_address("mj_geomDistance")
_DESCRIPTOR_SIZE = 21


class StructureClearance:
    """`min_clearance_m` of the vehicle body `body_id` (geoms `vehicle_geom_ids`) to `geometry`'s
    structures and ceiling, whose geoms in the world are `structure_geom_ids`."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, geometry: MapGeometry, body_id: int,
                 vehicle_geom_ids, structure_geom_ids) -> None:
        self.vehicle_geom_ids = np.array(sorted(vehicle_geom_ids), dtype=np.int64)
        self.structure_geom_ids = np.array(sorted(structure_geom_ids), dtype=np.int64)
        self.state = np.array([math.inf, math.nan, math.nan, math.nan, -math.inf])
        self.params = np.array([_bounding_radius_m(model, data, body_id, self.vehicle_geom_ids),
                                math.nan if geometry.ceiling_m is None else geometry.ceiling_m,
                                geometry.ceiling_m is not None])
        s = geometry.structures
        self._solids = tuple(np.ascontiguousarray(a, dtype=np.float64) for a in (
            np.array([x.center_xy_m for x in s], float).reshape(-1, 2),
            np.array([x.half_xy_m for x in s], float).reshape(-1, 2),
            np.cos([x.yaw_rad for x in s]), np.sin([x.yaw_rad for x in s]),
            np.array([x.center_m[2] for x in s], float), np.array([x.half_height_m for x in s], float),
            np.array([x.shape == "cylinder" for x in s], float)))
        geom_xpos = data.geom_xpos
        if not geom_xpos.flags.c_contiguous:
            raise RuntimeError("mjData.geom_xpos is not contiguous (a MuJoCo upgrade?)")
        self._xpos = data.xpos[body_id]
        self._keep = (model, data, geom_xpos, model.geom_rbound)
        arrays = (self.state, self.params, self._xpos, geom_xpos, model.geom_rbound, self.vehicle_geom_ids,
                  self.structure_geom_ids) + self._solids
        # addresses are passed at run time: a constant would be frozen into the cached machine code
        self.descriptor = np.array([a.ctypes.data for a in arrays]
                                   + [len(s), len(self.vehicle_geom_ids), len(self.structure_geom_ids), model.ngeom,
                                      model._address, data._address, _MJ_GEOM_DISTANCE], dtype=np.int64)
        self.address = _update_c.address

    @property
    def min_clearance_m(self) -> float:
        return float(self.state[C_MIN])

    def update(self) -> None:
        """The clearance at the current state (after a physics step: MuJoCo's positions of that step)."""
        _update_c.ctypes(self.descriptor.ctypes.data)


def _bounding_radius_m(model, data, body_id: int, geom_ids: np.ndarray) -> float:
    centre = data.xpos[body_id]
    return float(max(np.linalg.norm(data.geom_xpos[g] - centre) + model.geom_rbound[g] for g in geom_ids))


@njit(cache=True)
def _min(a, b):
    """np.minimum's choice (the first when equal)."""
    return a if a <= b else b


@njit(cache=True)
def _max(a, b):
    return a if a >= b else b


@njit(cache=True)
def structure_clearance_m(x, y, z, centre_xy, half_xy, cos, sin, centre_z, half_z, cylinder, ceiling, has_ceiling):
    """`MapGeometry.structure_clearance_m` of one point, to the bit (tests/unit/sim/test_clearance.py)."""
    d = math.inf
    for k in range(centre_xy.shape[0]):
        dx, dy = x - centre_xy[k, 0], y - centre_xy[k, 1]
        lx = cos[k] * dx + sin[k] * dy
        ly = -sin[k] * dx + cos[k] * dy
        qx, qy = abs(lx) - half_xy[k, 0], abs(ly) - half_xy[k, 1]
        if cylinder[k] != 0.0:
            horizontal = math.sqrt(lx * lx + ly * ly) - half_xy[k, 0]
        else:
            px, py = _max(qx, 0.0), _max(qy, 0.0)
            horizontal = math.sqrt(px * px + py * py) + _min(_max(qx, qy), 0.0)
        vertical = abs(z - centre_z[k]) - half_z[k]
        distance = math.hypot(_max(horizontal, 0.0), _max(vertical, 0.0)) + _min(_max(horizontal, vertical), 0.0)
        d = _min(d, distance)
    if has_ceiling:
        d = _min(d, ceiling - z)
    return d


@njit(cache=True)
def _update(state, params, xpos, geom_xpos, rbound, g_ids, s_ids, centre_xy, half_xy, cos, sin, centre_z, half_z,
            cylinder, model, data, geom_distance):
    x, y, z = xpos[0], xpos[1], xpos[2]
    floor = max(state[C_MIN], EXACT_CLEARANCE_WITHIN_M)
    if state[C_AT_ANCHOR] > -math.inf:
        ex, ey, ez = x - state[C_ANCHOR_X], y - state[C_ANCHOR_Y], z - state[C_ANCHOR_Z]
        # 1 um of slack for rounding in the distance field
        if state[C_AT_ANCHOR] - math.sqrt(ex * ex + ey * ey + ez * ez) - 1e-6 >= floor:
            return
    sphere = structure_clearance_m(x, y, z, centre_xy, half_xy, cos, sin, centre_z, half_z, cylinder,
                                   params[P_CEILING], params[P_HAS_CEILING] != 0.0) - params[P_BOUNDING_RADIUS]
    state[C_ANCHOR_X], state[C_ANCHOR_Y], state[C_ANCHOR_Z], state[C_AT_ANCHOR] = x, y, z, sphere
    if sphere >= EXACT_CLEARANCE_WITHIN_M:
        state[C_MIN] = min(state[C_MIN], sphere)
        return
    # Pairs whose bounding spheres are no closer than the minimum so far cannot lower it.
    start = state[C_MIN]
    for i in range(s_ids.shape[0]):
        s = s_ids[i]
        for j in range(g_ids.shape[0]):
            g = g_ids[j]
            ex, ey = geom_xpos[s, 0] - geom_xpos[g, 0], geom_xpos[s, 1] - geom_xpos[g, 1]
            ez = geom_xpos[s, 2] - geom_xpos[g, 2]
            if math.sqrt(ex * ex + ey * ey + ez * ez) - rbound[s] - rbound[g] < start:
                distance = call_double(geom_distance, (model, data, np.int32(g), np.int32(s),
                                                       EXACT_CLEARANCE_WITHIN_M + 1.0, 0))
                state[C_MIN] = min(state[C_MIN], distance)


@cfunc(types.void(types.intp), cache=True)
def _update_c(descriptor):
    """`_update` for the compiled loop (sim/physics/stepping.py), by address: void(descriptor)."""
    d = carray(voidptr(descriptor), _DESCRIPTOR_SIZE, np.int64)
    n_solids, n_vehicle, n_structure, ngeom = d[14], d[15], d[16], d[17]
    f = np.float64
    _update(carray(voidptr(d[0]), 5, f), carray(voidptr(d[1]), 3, f), carray(voidptr(d[2]), 3, f),
            carray(voidptr(d[3]), (ngeom, 3), f), carray(voidptr(d[4]), ngeom, f),
            carray(voidptr(d[5]), n_vehicle, np.int64), carray(voidptr(d[6]), n_structure, np.int64),
            carray(voidptr(d[7]), (n_solids, 2), f), carray(voidptr(d[8]), (n_solids, 2), f),
            carray(voidptr(d[9]), n_solids, f), carray(voidptr(d[10]), n_solids, f),
            carray(voidptr(d[11]), n_solids, f), carray(voidptr(d[12]), n_solids, f),
            carray(voidptr(d[13]), n_solids, f), d[18], d[19], d[20])
