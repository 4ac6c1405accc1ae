"""The in-flight scans and map updates as one compiled step per control tick (issue 29; docs/mapping.md).

`_scan_tick_c` (SCAN_TICK_ADDRESS, a cfunc void(descriptor, t_s)) is what sim/inflight/scan_hook.py's tick hook
runs inside the compiled flight loop: at the tick a scan is due (the scanners' clock, `state`), in the
cruise (the estimate above the cruise floor of its column), it builds both scanners' true and estimated
motion, turns the vertical scanner towards where the reference goes next (the look samples), casts both
scanners' rays (`raycast.flight_rays_c`), makes returns from the ceiling rays that clear short of it, and
integrates the rays into the occupancy map with its extrusion (`occupancy.integrate_c`), all by C address
(numba's cache keys on a function's own file only). It sets `state[S_PYTHON]` when the caller's Python is
needed: a cell turned occupied that `explained` (a prior structure or the ceiling) does not cover, a return
inside the box of an unmapped structure not seen yet, the freed cells' buffer half full, the draws' pools
used up, or asked for (`S_ASK`). Addresses are passed in the descriptor at run time: a constant would be
frozen into the cached machine code, and be wrong in the next process.
"""
from __future__ import annotations

import math

import numpy as np
from numba import carray, cfunc, njit, types

from perception.native import call_void, voidptr
from perception.raycast import FLIGHT_RAYS_SIZE, FR_NORMAL, FR_UNIFORM, MOTION_SIZE

# `state` (the float64 array the descriptor's H_STATE points to)
(S_PYTHON, S_ON, S_NEXT_S, S_PERIOD_S, S_REFILL, S_CANDIDATE, S_CHANGES, S_SCANS, S_POOL_AT, S_POOL_SCANS,
 S_FLOOR_TOL_M, S_CEILING_M, S_CEILING_SLACK_M, S_LOOK_AHEAD_S, S_N_LOOK, S_LAST_T, S_SKIPPED, S_N_BOXES,
 S_N_FREED, S_TOTAL_CHANGES, S_ASK, S_CAP_ON, S_CAP_HIT, S_CAP_CLEAR_M, S_CAP_RADIUS_M, S_CAP_ACCEL,
 S_CAP_RANGE_M, S_CAP_SUSPEND_S, S_CAP_SPEED, S_CAP_ROOM, S_CAP_VMAX) = range(31)
STATE_SIZE = 31
# `ScanHook.params`: the grid (origin x, y; cell), each scanner's scan duration and beams, the grid's z origin
# and its size in cells.
P_OX, P_OY, P_CELL, P_PERIOD0, P_PERIOD1, P_N0, P_N1, P_OZ, P_NX, P_NY, P_NZ = range(11)
PARAMS_SIZE = 11
# The speed cap's braking: the brake to rest (planner.replan.brake_to_rest) covers this times v^2 / a.
BRAKE_DISTANCE_FACTOR = 0.75
# Scans drawn ahead in the pools (Python tops them up whenever it has the tick, and when they run out).
POOL_SCANS = 256
# Below this horizontal distance to where the reference is LOOK_AHEAD_S ahead, the scanner looks at its end.
LOOK_MIN_M = 0.5
# Estimate offsets in controller.state's packed estimate (sim/inflight/scan_hook.py checks them against it).
EST_RATE, EST_QUATERNION, EST_POSITION, EST_VELOCITY = 0, 6, 10, 13
_MJOBJ_BODY = 1
# The descriptor (int64) of `_scan_tick_c`.
(H_STATE, H_PARAMS, H_PACKED, H_EST_TIME, H_XPOS, H_XQUAT, H_TWIST, H_MODEL, H_DATA, H_BODY, H_MOTION0,
 H_MOTION1, H_MOUNT0, H_BASE_MOUNT1, H_MOUNT1, H_DESC0, H_DESC1, H_POOL_U0, H_POOL_U1, H_POOL_N0, H_POOL_N1,
 H_INT_DESC, H_INT_OUT, H_ORIGINS, H_ENDS, H_HIT, H_FLOOR, H_NY, H_NX, H_LOOK_T, H_LOOK_P, H_N_LOOK_CAP,
 H_BOXES, H_BOX_SEEN, H_N_RAYS, H_OBJECT_VELOCITY, H_FLIGHT_RAYS, H_INTEGRATE, H_CHANGED, H_N_CHANGED,
 H_EXPLAINED, H_N_CELLS, H_FREED, H_OCC, H_SEEN, H_TRUSTED) = range(46)
DESCRIPTOR_SIZE = 46


@njit(cache=True)
def _look_yaw(state, look_t, look_p, quat, ex, ey, ez, t):
    """The vertical scanner's turn about the body's z axis towards where the reference is LOOK_AHEAD_S
    ahead (its end when that is under LOOK_MIN_M away); 0 when there is nowhere to look."""
    n = int(state[S_N_LOOK])
    if n == 0:
        return 0.0
    at = min(t + state[S_LOOK_AHEAD_S], look_t[n - 1])
    k = 0
    while k + 1 < n and look_t[k + 1] <= at:
        k += 1
    if k + 1 < n and look_t[k + 1] > look_t[k]:
        f = (at - look_t[k]) / (look_t[k + 1] - look_t[k])
        ax = look_p[k, 0] + f * (look_p[k + 1, 0] - look_p[k, 0]) - ex
        ay = look_p[k, 1] + f * (look_p[k + 1, 1] - look_p[k, 1]) - ey
        az = look_p[k, 2] + f * (look_p[k + 1, 2] - look_p[k, 2]) - ez
    else:
        ax, ay, az = look_p[k, 0] - ex, look_p[k, 1] - ey, look_p[k, 2] - ez
    if math.hypot(ax, ay) < LOOK_MIN_M:
        ax, ay, az = look_p[n - 1, 0] - ex, look_p[n - 1, 1] - ey, look_p[n - 1, 2] - ez
    if math.hypot(ax, ay) < 1e-9:
        return 0.0
    # into the body frame: R(q)^T a
    w, x, y, z = quat[0], quat[1], quat[2], quat[3]
    nq = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / nq, x / nq, y / nq, z / nq
    bx = (1 - 2 * (y * y + z * z)) * ax + 2 * (x * y + w * z) * ay + 2 * (x * z - w * y) * az
    by = 2 * (x * y - w * z) * ax + (1 - 2 * (x * x + z * z)) * ay + 2 * (y * z + w * x) * az
    if math.hypot(bx, by) < 1e-9:
        return 0.0
    return math.atan2(by, bx)


@njit(cache=True)
def _motion(motion, xpos, xquat, twist, packed, t, est_t, period):
    """`flight_rays`' motion of one scan from tick time `t`: the true pose and world twist (reference time
    `t`), the estimate (reference time `est_t`, body rates)."""
    for i in range(3):
        motion[i] = xpos[i]
        motion[7 + i] = twist[3 + i]
        motion[10 + i] = twist[i]
        motion[13 + i] = packed[EST_POSITION + i]
        motion[20 + i] = packed[EST_VELOCITY + i]
        motion[23 + i] = packed[EST_RATE + i]
    for i in range(4):
        motion[3 + i] = xquat[i]
        motion[16 + i] = packed[EST_QUATERNION + i]
    motion[26], motion[27] = 0.0, period
    motion[28], motion[29] = t - est_t, t + period - est_t


@njit(cache=True)
def seen_free_run(occ, seen, trusted, params, pts, max_range, radius):
    """Distance along the polyline `pts` (k, 3) while its cells are seen (crossed or hit by a flight ray) and
    not occupied, and no occupied cell's cube comes within `radius` (m) of it; at most `max_range`. An
    occupied cell `trusted` flags (a prior structure's, or one its returns marked: that structure, which the
    trajectories keep their clearance from exactly) cuts nothing: the prior is trusted where it knows a
    structure (none is, in `OccupancyMap.free_path_range_m`)."""
    cell = params[P_CELL]
    ox, oy, oz = params[P_OX], params[P_OY], params[P_OZ]
    nx, ny, nz = int(params[P_NX]), int(params[P_NY]), int(params[P_NZ])
    nyx = ny * nx
    step = 0.25 * cell
    tube = int(math.ceil(radius / cell)) + 1
    done = 0.0
    for k in range(pts.shape[0] - 1):
        sx, sy, sz = pts[k, 0], pts[k, 1], pts[k, 2]
        ux, uy, uz = pts[k + 1, 0] - sx, pts[k + 1, 1] - sy, pts[k + 1, 2] - sz
        length = math.sqrt(ux * ux + uy * uy + uz * uz)
        if length < 1e-12:
            continue
        ux, uy, uz = ux / length, uy / length, uz / length
        r = 0.0
        while r < length:
            if done + r >= max_range:
                return max_range
            x, y, z = sx + r * ux, sy + r * uy, sz + r * uz
            ix = int(math.floor((x - ox) / cell + 0.5))
            iy = int(math.floor((y - oy) / cell + 0.5))
            iz = int(math.floor((z - oz) / cell + 0.5))
            if ix < 0 or iy < 0 or iz < 0 or ix >= nx or iy >= ny or iz >= nz:
                return done + r
            c = iz * nyx + iy * nx + ix
            if seen[c] == 0 or (occ[c] != 0 and trusted[c] == 0):
                return done + r
            if radius > 0.0:
                for jz in range(max(iz - tube, 0), min(iz + tube + 1, nz)):
                    dz = max(abs(z - (oz + jz * cell)) - 0.5 * cell, 0.0)
                    for jy in range(max(iy - tube, 0), min(iy + tube + 1, ny)):
                        dy = max(abs(y - (oy + jy * cell)) - 0.5 * cell, 0.0)
                        for jx in range(max(ix - tube, 0), min(ix + tube + 1, nx)):
                            j = jz * nyx + jy * nx + jx
                            if occ[j] != 0 and trusted[j] == 0:
                                dx = max(abs(x - (ox + jx * cell)) - 0.5 * cell, 0.0)
                                if dx * dx + dy * dy + dz * dz < radius * radius:
                                    return done + r
            r += step
        done += length
    return min(done, max_range)


@njit(cache=True)
def cap_check(state, params, look_t, look_p, occ, seen, trusted, t):
    """The speed cap along the path as seen free, at a scan at `t`: the reference from `t` on (the look
    samples) against the range seen free along it (`seen_free_run`). Until the next scan (the scanners'
    period later) the vehicle follows the reference; then it must still be able to brake to rest
    (BRAKE_DISTANCE_FACTOR v^2 / a) inside that range less the clearance. Sets S_CAP_HIT when the
    reference's speed over the period exceeds the speed that allows it (S_CAP_SPEED; S_CAP_ROOM the range,
    S_CAP_VMAX the speed); nothing when the whole rest of the reference is seen free (it stops at its end
    anyway) or the cap is off (the prior is trusted until the flight finds it wrong) or suspended."""
    n = int(state[S_N_LOOK])
    if state[S_CAP_ON] == 0.0 or n < 2 or t < state[S_CAP_SUSPEND_S]:
        return
    k = 0
    while k < n and look_t[k] <= t:
        k += 1
    if k >= n:
        return  # at the reference's end
    pts = np.empty((n - k + 1, 3))
    if k == 0:
        for a in range(3):
            pts[0, a] = look_p[0, a]
    else:
        span = look_t[k] - look_t[k - 1]
        f = (t - look_t[k - 1]) / span if span > 1e-12 else 1.0
        for a in range(3):
            pts[0, a] = look_p[k - 1, a] + f * (look_p[k, a] - look_p[k - 1, a])
    for j in range(k, n):
        for a in range(3):
            pts[j - k + 1, a] = look_p[j, a]
    period = state[S_PERIOD_S]
    vmax, left, tprev = 0.0, 0.0, t
    for j in range(1, pts.shape[0]):
        d = math.sqrt((pts[j, 0] - pts[j - 1, 0]) ** 2 + (pts[j, 1] - pts[j - 1, 1]) ** 2
                      + (pts[j, 2] - pts[j - 1, 2]) ** 2)
        left += d
        tj = look_t[k + j - 1]
        if tprev < t + period and tj - tprev > 1e-9:
            vmax = max(vmax, d / (tj - tprev))
        tprev = tj
    state[S_CAP_VMAX] = vmax
    seen_m = seen_free_run(occ, seen, trusted, params, pts, state[S_CAP_RANGE_M], state[S_CAP_RADIUS_M])
    state[S_CAP_ROOM] = seen_m
    if seen_m >= left - 1e-9:
        state[S_CAP_SPEED] = math.inf
        return
    room = seen_m - state[S_CAP_CLEAR_M]
    if room <= 0.0:
        v_safe = 0.0
    else:
        kb = BRAKE_DISTANCE_FACTOR / state[S_CAP_ACCEL]
        v_safe = (-period + math.sqrt(period * period + 4.0 * kb * room)) / (2.0 * kb)
    state[S_CAP_SPEED] = v_safe
    if vmax > v_safe + 1e-6:
        state[S_CAP_HIT] = 1.0
        state[S_PYTHON] = 1.0


@njit(cache=True)
def _scan_tick(state, params, packed, est_time, xpos, xquat, twist, model, data, body, motion0, motion1,
               mount0, base_mount1, mount1, desc0, desc1, pool_u0, pool_u1, pool_n0, pool_n1, int_desc, int_out,
               origins, ends, hit, floor, look_t, look_p, boxes, box_seen, object_velocity, flight_rays, integrate,
               changed, explained, freed, occ, seen, trusted, t):
    if state[S_ON] == 0.0 or t < state[S_NEXT_S] - 1e-9:
        return
    if state[S_POOL_AT] >= state[S_POOL_SCANS]:
        state[S_REFILL] = 1.0  # Python tops the pools up and runs this tick again
        state[S_PYTHON] = 1.0
        return
    while state[S_NEXT_S] <= t + 1e-9:
        state[S_NEXT_S] += state[S_PERIOD_S]
    ex, ey, ez = packed[EST_POSITION], packed[EST_POSITION + 1], packed[EST_POSITION + 2]
    # Only in the cruise: below the cruise floor (the climb off a pad, the descent onto a hover point) the
    # vertical scanner's blind wedge faces the way it goes and no path could be planned from there.
    cell = params[P_CELL]
    ix = int(np.rint((ex - params[P_OX]) / cell))
    iy = int(np.rint((ey - params[P_OY]) / cell))
    if not (0 <= ix < floor.shape[1] and 0 <= iy < floor.shape[0]) or ez < floor[iy, ix] - state[S_FLOOR_TOL_M]:
        state[S_SKIPPED] += 1.0
        return
    call_void(object_velocity, (model, data, np.int32(_MJOBJ_BODY), np.int32(body), twist.ctypes.data,
                                    np.int32(0)))
    est_t = est_time[0]
    _motion(motion0, xpos, xquat, twist, packed, t, est_t, params[P_PERIOD0])
    _motion(motion1, xpos, xquat, twist, packed, t, est_t, params[P_PERIOD1])
    yaw = _look_yaw(state, look_t, look_p, packed[EST_QUATERNION:EST_QUATERNION + 4], ex, ey, ez, t)
    # the vertical scanner's mount turned by `yaw` about its own z: q_mount * (cos yaw/2, 0, 0, sin yaw/2)
    c, s = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    a0, a1, a2, a3 = base_mount1[3], base_mount1[4], base_mount1[5], base_mount1[6]
    mount1[0], mount1[1], mount1[2] = base_mount1[0], base_mount1[1], base_mount1[2]
    mount1[3], mount1[4], mount1[5], mount1[6] = a0 * c - a3 * s, a1 * c + a2 * s, a2 * c - a1 * s, a3 * c + a0 * s
    at = int(state[S_POOL_AT])
    n0, n1 = int(params[P_N0]), int(params[P_N1])
    desc0[FR_UNIFORM], desc0[FR_NORMAL] = pool_u0.ctypes.data + 8 * at * n0, pool_n0.ctypes.data + 8 * at * n0
    desc1[FR_UNIFORM], desc1[FR_NORMAL] = pool_u1.ctypes.data + 8 * at * n1, pool_n1.ctypes.data + 8 * at * n1
    state[S_POOL_AT] += 1.0
    call_void(flight_rays, (desc0.ctypes.data,))
    call_void(flight_rays, (desc1.ctypes.data,))
    # Returns from the ceiling are no obstacle (the planner's space ends under it): rays that clear the
    # space up to a cell short of it and mark nothing. Marked, the extrusion of new structures would fill
    # every column under them (phantom walls from floor to ceiling).
    ceiling = state[S_CEILING_M]
    n = origins.shape[0]
    if ceiling == ceiling:
        top = ceiling - state[S_CEILING_SLACK_M]
        for k in range(n):
            if hit[k] and ends[k, 2] >= top:
                dx, dy, dz = ends[k, 0] - origins[k, 0], ends[k, 1] - origins[k, 1], ends[k, 2] - origins[k, 2]
                length = math.sqrt(dx * dx + dy * dy + dz * dz)
                back = min(length, cell) / max(length, 1e-9)
                ends[k, 0] -= dx * back
                ends[k, 1] -= dy * back
                ends[k, 2] -= dz * back
                hit[k] = False
    call_void(integrate, (int_desc.ctypes.data,))
    state[S_SCANS] += 1.0
    state[S_LAST_T] = t
    if state[S_ASK] != 0.0:  # Python asked for the first scan in the cruise (`ask_after_next_scan`)
        state[S_ASK] = 0.0
        state[S_PYTHON] = 1.0
    changes = int(int_out[1])
    state[S_CHANGES] = changes
    state[S_TOTAL_CHANGES] += changes
    # Python is needed for a cell turned occupied that no prior structure (nor the ceiling) explains; cells
    # turned free are kept for it (the live index keeps them occupied until it is rebuilt at a replan).
    nf = int(state[S_N_FREED])
    for j in range(changes):
        v = changed[j]
        if v > 0:
            if explained[v - 1] == 0:
                state[S_PYTHON] = 1.0
        else:
            freed[nf] = -v - 1
            nf += 1
    state[S_N_FREED] = nf
    if 2 * nf > freed.shape[0]:
        state[S_PYTHON] = 1.0  # before the next scan could overflow it
    # A return inside the box around a structure the prior lacks and no scan has hit yet: Python checks it.
    nb = int(state[S_N_BOXES])
    for b in range(nb):
        if box_seen[b] != 0.0:
            continue
        for k in range(n):
            if (hit[k] and boxes[b, 0] <= ends[k, 0] <= boxes[b, 3] and boxes[b, 1] <= ends[k, 1] <= boxes[b, 4]
                    and boxes[b, 2] <= ends[k, 2] <= boxes[b, 5]):
                state[S_CANDIDATE] = 1.0
                state[S_PYTHON] = 1.0
                break
    cap_check(state, params, look_t, look_p, occ, seen, trusted, t)


@cfunc(types.void(types.intp, types.float64), cache=True)
def _scan_tick_c(descriptor, t_s):
    """`_scan_tick` for the compiled flight loop (sim/physics/stepping.py's tick hook), by address:
    void(descriptor, t_s)."""
    d = carray(voidptr(descriptor), DESCRIPTOR_SIZE, np.int64)
    f = np.float64
    n, ny, nx, nl = d[H_N_RAYS], d[H_NY], d[H_NX], d[H_N_LOOK_CAP]
    p = carray(voidptr(d[H_PARAMS]), PARAMS_SIZE, f)
    n0, n1 = int(p[P_N0]), int(p[P_N1])
    state = carray(voidptr(d[H_STATE]), STATE_SIZE, f)
    pool = int(state[S_POOL_SCANS])
    nb = max(int(state[S_N_BOXES]), 1)
    _scan_tick(state, p, carray(voidptr(d[H_PACKED]), 16, f), carray(voidptr(d[H_EST_TIME]), 1, f),
               carray(voidptr(d[H_XPOS]), 3, f), carray(voidptr(d[H_XQUAT]), 4, f), carray(voidptr(d[H_TWIST]), 6, f),
               d[H_MODEL], d[H_DATA], d[H_BODY], carray(voidptr(d[H_MOTION0]), MOTION_SIZE, f),
               carray(voidptr(d[H_MOTION1]), MOTION_SIZE, f), carray(voidptr(d[H_MOUNT0]), 7, f),
               carray(voidptr(d[H_BASE_MOUNT1]), 7, f), carray(voidptr(d[H_MOUNT1]), 7, f),
               carray(voidptr(d[H_DESC0]), FLIGHT_RAYS_SIZE, np.int64),
               carray(voidptr(d[H_DESC1]), FLIGHT_RAYS_SIZE, np.int64),
               carray(voidptr(d[H_POOL_U0]), pool * n0, f), carray(voidptr(d[H_POOL_U1]), pool * n1, f),
               carray(voidptr(d[H_POOL_N0]), pool * n0, f), carray(voidptr(d[H_POOL_N1]), pool * n1, f),
               carray(voidptr(d[H_INT_DESC]), 19, np.int64), carray(voidptr(d[H_INT_OUT]), 2, f),
               carray(voidptr(d[H_ORIGINS]), (n, 3), f), carray(voidptr(d[H_ENDS]), (n, 3), f),
               carray(voidptr(d[H_HIT]), n, np.bool_), carray(voidptr(d[H_FLOOR]), (ny, nx), f),
               carray(voidptr(d[H_LOOK_T]), nl, f), carray(voidptr(d[H_LOOK_P]), (nl, 3), f),
               carray(voidptr(d[H_BOXES]), (nb, 6), f), carray(voidptr(d[H_BOX_SEEN]), nb, f), d[H_OBJECT_VELOCITY],
               d[H_FLIGHT_RAYS], d[H_INTEGRATE], carray(voidptr(d[H_CHANGED]), d[H_N_CHANGED], np.int64),
               carray(voidptr(d[H_EXPLAINED]), d[H_N_CELLS], np.uint8), carray(voidptr(d[H_FREED]), d[H_N_CHANGED], np.int64),
               carray(voidptr(d[H_OCC]), d[H_N_CELLS], np.uint8), carray(voidptr(d[H_SEEN]), d[H_N_CELLS], np.uint8),
               carray(voidptr(d[H_TRUSTED]), d[H_N_CELLS], np.uint8), t_s)


SCAN_TICK_ADDRESS = _scan_tick_c.address


def scan_tick(descriptor: np.ndarray, t_s: float) -> None:
    """The same step from Python (a tick the compiled loop handed over)."""
    _scan_tick_c.ctypes(descriptor.ctypes.data, t_s)
