"""Collision-free all-pairs flight paths on an occupancy grid (pure numpy/scipy/numba).

Free space for the vehicle's centre: at least `inflation_m` from every
occupied cell (each occupied cell centre stands for the cube around it) and
from the ceiling plane top_m + inflation_m, inside the grid's columns, and
`floor_m[column] <= z <= top_m`. Paths are 3D shortest paths in that space up
to the tolerances below: over a low building, around a tall one, over hills
of the floor. Measured by `landsite bench paths` (planner/paths_bench.py).

1. `SpaceIndex`: one scipy feature transform (nearest occupied cell of every
   cell). Clearance at any point is then exact for the union of occupied
   cubes: the nearest cubes of the 8 surrounding cell centres and their
   26-neighbours (the 8 alone were off by up to 13 cm at the stair steps of
   yawed buildings).
2. A* per source on a 26-connected lattice of every 2nd cell
   (`search_cell_m`), toward every later point not in direct sight, with the
   heuristic min over those targets of the Euclidean distance (consistent,
   so the search stops once the smallest f reaches the worst target's cost).
   Nodes and edges are checked lazily and cached in the index. A pair the
   lattice misses (a passage narrower than it) is searched again on every
   cell. On the bench city, 15 sites, cold: the 1 m lattice took 1.65 s,
   2 m 0.27 s, 3 m 0.15 s and 4 m 0.13 s, but with 3 or 4 m 8 of the 120
   pairs came out over 2 % (up to 10 %) longer than the best any lattice
   found (passages lost), against 1 of 120 (5 %) with 2 m or 1 m: the
   lattice picks the homotopy class, and its metric bias can pick the
   longer of two routes that are within a few % of each other.
3. Each lattice polyline is pulled taut: greedy line-of-sight shortcuts,
   then rounds of corner cutting (each bend replaced by the widest free cut,
   which ends up tangent to what it wraps) and shortcuts again, so a path
   wraps an inflated corner as a polyline close to the true arc. Moving each
   vertex toward its neighbours' chord instead got stuck on collinear
   vertices (5 % long around a wall end) and, added to corner cutting, cost
   3x the refinement time for < 0.01 % of length.

Segment checks are exact for the floor (column by column) and the ceiling,
and bound the clearance over the whole segment, not at samples: an interval
whose end clearances c0, c1 overlap is free down to the radius of the two
balls' intersection circle, so it is split only until that radius is within
`segment_tolerance_m` of the inflation.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from numba import njit
from scipy import ndimage

# Lattice directions: every (dx, dy, dz) in {-1, 0, 1}^3 but zero, in an order
# where direction d and 25 - d are opposite.
_DIRS = np.array([(dx, dy, dz) for dz in (-1, 0, 1) for dy in (-1, 0, 1) for dx in (-1, 0, 1)
                  if (dx, dy, dz) != (0, 0, 0)], dtype=np.int64)

_NODE_UNKNOWN, _NODE_FREE, _NODE_BLOCKED = 0, 1, 2
_EPS = 1e-9


@dataclass(frozen=True, eq=False)  # eq=False: array fields do not compare as a whole; identity hash
class FlightSpace:
    """Where the vehicle's centre may fly, on a voxel grid (cell centres at origin_m + index * cell_m, index order [iz, iy, ix])."""

    occupied: np.ndarray  # bool (nz, ny, nx): cell centre inside a structure or the terrain (raw geometry, NOT inflated)
    origin_m: tuple[float, float, float]  # centre of cell [0, 0, 0] (x, y, z)
    cell_m: float
    floor_m: np.ndarray  # float (ny, nx): lowest altitude the vehicle centre may cruise at in each column
    top_m: float  # highest altitude of the vehicle centre (ceiling minus inflation, or a sky limit)
    inflation_m: float  # the centre keeps at least this from every occupied surface (vehicle radius + clearance)


@dataclass(frozen=True)
class PathConfig:
    search_cell_m: float = 2.0  # coarse search lattice spacing; passages it misses fall back to the 1 m grid
    floor_tolerance_m: float = 0.05  # a query point this far below its floor is accepted and lifted onto it
    segment_tolerance_m: float = 0.002  # a checked segment may pass this much closer than the inflation
    refine_rounds: int = 6  # corner-cutting rounds after the line-of-sight shortcut (each halves the bends)
    bend_min_deg: float = 2.0  # bends below this are not cut
    connect_rings: int = 3  # lattice cells around a query point searched for a visible node


class PathError(ValueError):
    """A query point outside free space, or a pair with no path; the message names them."""

    input_error = True


@dataclass
class PathSet:
    points_m: np.ndarray  # (k, 3) the query points
    lengths_m: np.ndarray  # (k, k) symmetric path lengths, 0 on the diagonal
    stats: dict  # timings (s) of each stage, node counts, grid-biased lengths, ... for the bench
    _paths: dict = field(default_factory=dict, repr=False)  # (a, b) with a < b -> (m, 3) polyline

    def path(self, a: int, b: int) -> np.ndarray:
        """(m, 3) polyline from points_m[a] to points_m[b] inclusive (the reverse of path(b, a))."""
        k = len(self.points_m)
        if not (0 <= a < k and 0 <= b < k):
            raise IndexError(f"path({a}, {b}): points are 0..{k - 1}")
        if a == b:
            return self.points_m[a:a + 1].copy()
        return self._paths[(a, b)].copy() if a < b else self._paths[(b, a)][::-1].copy()


# ---------------------------------------------------------------------------------------------
# Numba kernels. Geometry travels as `geo = (feat, occ, floor_c, prm)`, all in cell units with
# cell [0, 0, 0] at the origin: feat/occ flat over [iz, iy, ix], floor_c (ny, nx), and
# prm = [nx, ny, nz, ceiling_c, top_c, radius_c, tol_c, has_occupied].

@njit(cache=True)
def _clearance(px, py, pz, feat, occ, prm):
    """Exact distance (cells) from (px, py, pz) to the union of occupied cubes and the ceiling plane."""
    nx, ny, nz = int(prm[0]), int(prm[1]), int(prm[2])
    ceiling = max(prm[3] - pz, 0.0)
    if prm[7] == 0.0:
        return ceiling
    nyx = ny * nx
    x0, y0, z0 = int(math.floor(px)), int(math.floor(py)), int(math.floor(pz))
    uniq = np.empty(8, np.int64)
    nu = 0
    for a in range(2):
        z = min(max(z0 + a, 0), nz - 1)
        for b in range(2):
            y = min(max(y0 + b, 0), ny - 1)
            for c in range(2):
                x = min(max(x0 + c, 0), nx - 1)
                f = feat[z * nyx + y * nx + x]
                seen = False
                for u in range(nu):
                    if uniq[u] == f:
                        seen = True
                        break
                if not seen:
                    uniq[nu] = f
                    nu += 1
    best = ceiling * ceiling
    for u in range(nu):
        f = uniq[u]
        fz, fy, fx = f // nyx, (f // nx) % ny, f % nx
        for gz in range(max(fz - 1, 0), min(fz + 2, nz)):
            dz = max(abs(pz - gz) - 0.5, 0.0)
            for gy in range(max(fy - 1, 0), min(fy + 2, ny)):
                dy = max(abs(py - gy) - 0.5, 0.0)
                for gx in range(max(fx - 1, 0), min(fx + 2, nx)):
                    if occ[gz * nyx + gy * nx + gx]:
                        dx = max(abs(px - gx) - 0.5, 0.0)
                        d = dz * dz + dy * dy + dx * dx
                        if d < best:
                            best = d
    return math.sqrt(best)


@njit(cache=True)
def _clearance_many(pts, feat, occ, prm):
    out = np.empty(pts.shape[0])
    for i in range(pts.shape[0]):
        out[i] = _clearance(pts[i, 0], pts[i, 1], pts[i, 2], feat, occ, prm)
    return out


@njit(cache=True)
def _in_grid(px, py, prm):
    return -0.5 <= px <= prm[0] - 0.5 and -0.5 <= py <= prm[1] - 0.5


@njit(cache=True)
def _floor_under(px, py, floor_c, prm):
    """The highest floor of the columns whose closed square holds (px, py)."""
    nx, ny = int(prm[0]), int(prm[1])
    top = -np.inf
    for ex in (-1e-7, 1e-7):
        ix = min(max(int(math.floor(px + 0.5 + ex)), 0), nx - 1)
        for ey in (-1e-7, 1e-7):
            iy = min(max(int(math.floor(py + 0.5 + ey)), 0), ny - 1)
            top = max(top, floor_c[iy, ix])
    return top


@njit(cache=True)
def _floor_ok_at(px, py, z, floor_c, prm):
    return z >= _floor_under(px, py, floor_c, prm) - _EPS


@njit(cache=True)
def _segment_floor_ok(a, b, floor_c, prm):
    """The segment is above the (piecewise constant) floor all along: z is linear, so checking it where
    the segment enters and leaves each column is exact."""
    if not (_floor_ok_at(a[0], a[1], a[2], floor_c, prm) and _floor_ok_at(b[0], b[1], b[2], floor_c, prm)):
        return False
    for axis in range(2):
        lo, hi = min(a[axis], b[axis]), max(a[axis], b[axis])
        span = b[axis] - a[axis]
        if abs(span) < 1e-12:
            continue
        k = math.ceil(lo - 0.5)
        while k + 0.5 <= hi:
            t = (k + 0.5 - a[axis]) / span
            if 0.0 <= t <= 1.0:
                px = a[0] + t * (b[0] - a[0])
                py = a[1] + t * (b[1] - a[1])
                if not _floor_ok_at(px, py, a[2] + t * (b[2] - a[2]), floor_c, prm):
                    return False
            k += 1
    return True


@njit(cache=True, inline="always")
def _lens_bound(c0, c1, length):
    """Lower bound on the clearance along a segment of `length` whose ends have clearance c0, c1."""
    if c0 + c1 <= length:
        return -1.0
    if length < 1e-12:
        return min(c0, c1)
    x = (length * length + c0 * c0 - c1 * c1) / (2.0 * length)
    if x <= 0.0:
        return c0
    if x >= length:
        return c1
    return math.sqrt(max(c0 * c0 - x * x, 0.0))


@njit(cache=True)
def _segment_free_c(a, b, c0, c1, geo):
    """Segment a-b in free space, given the end clearances c0, c1 (cells)."""
    feat, occ, floor_c, prm = geo
    r, tol = prm[5], prm[6]
    if c0 < r - _EPS or c1 < r - _EPS:
        return False
    if max(a[2], b[2]) > prm[4] + _EPS:
        return False
    if not (_in_grid(a[0], a[1], prm) and _in_grid(b[0], b[1], prm)):
        return False
    if not _segment_floor_ok(a, b, floor_c, prm):
        return False
    dx, dy, dz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    length = math.sqrt(dx * dx + dy * dy + dz * dz)
    if _lens_bound(c0, c1, length) >= r - tol:
        return True
    # Depth-first split of [t0, t1]; interior samples may sit tol/2 inside, so the split stops
    # once an interval is short enough for its lens bound to pass.
    stack_t = np.empty((64, 4))
    stack_t[0, 0], stack_t[0, 1], stack_t[0, 2], stack_t[0, 3] = 0.0, 1.0, c0, c1
    top = 1
    while top > 0:
        top -= 1
        t0, t1, e0, e1 = stack_t[top, 0], stack_t[top, 1], stack_t[top, 2], stack_t[top, 3]
        span = (t1 - t0) * length
        if _lens_bound(e0, e1, span) >= r - tol or span < 1e-4:
            continue
        tm = 0.5 * (t0 + t1)
        em = _clearance(a[0] + tm * dx, a[1] + tm * dy, a[2] + tm * dz, feat, occ, prm)
        if em < r - 0.5 * tol:
            return False
        if top + 2 > stack_t.shape[0]:
            grown = np.empty((stack_t.shape[0] * 2, 4))
            grown[:top] = stack_t[:top]
            stack_t = grown
        stack_t[top, 0], stack_t[top, 1], stack_t[top, 2], stack_t[top, 3] = tm, t1, em, e1
        stack_t[top + 1, 0], stack_t[top + 1, 1], stack_t[top + 1, 2], stack_t[top + 1, 3] = t0, tm, e0, em
        top += 2
    return True


@njit(cache=True)
def _point_clear(p, geo):
    feat, occ, _, prm = geo
    return _clearance(p[0], p[1], p[2], feat, occ, prm)


@njit(cache=True)
def _segment_free(a, b, geo):
    return _segment_free_c(a, b, _point_clear(a, geo), _point_clear(b, geo), geo)


@njit(cache=True)
def _node_pos(node, dims, step):
    mx, my = dims[0], dims[1]
    kx, ky, kz = node % mx, (node // mx) % my, node // (mx * my)
    return np.array([kx * step[0], ky * step[0], kz * step[1]], dtype=np.float64)


@njit(cache=True)
def _node_free(node, dims, step, state, nclear, geo):
    """Cached: the lattice node lies in free space (its clearance is cached too)."""
    s = state[node]
    if s == _NODE_UNKNOWN:
        _, _, floor_c, prm = geo
        p = _node_pos(node, dims, step)
        c = _point_clear(p, geo)
        nclear[node] = c
        ok = (c >= prm[5] and p[2] <= prm[4] + _EPS and _floor_ok_at(p[0], p[1], p[2], floor_c, prm))
        s = _NODE_FREE if ok else _NODE_BLOCKED
        state[node] = s
    return s == _NODE_FREE


_MASK_DONE = np.uint32(1 << 26)


@njit(cache=True)
def _node_mask(u, dims, step, state, nclear, mask, floor_hi, geo):
    """Cached: bit d set when the lattice edge from free node u in direction d is free (bit 26: computed).
    An edge already decided from its other end is read from there; one whose end clearances cover it and
    that stays above every floor within a lattice step of u needs no segment check."""
    m = mask[u]
    if m & _MASK_DONE:
        return m
    mx, my, mz = dims[0], dims[1], dims[2]
    kx, ky, kz = u % mx, (u // mx) % my, u // (mx * my)
    a = _node_pos(u, dims, step)
    prm = geo[3]
    m = _MASK_DONE
    for d in range(26):
        x, y, z = kx + _DIRS[d, 0], ky + _DIRS[d, 1], kz + _DIRS[d, 2]
        if x < 0 or y < 0 or z < 0 or x >= mx or y >= my or z >= mz:
            continue
        v = (z * my + y) * mx + x
        sv = state[v]
        if sv == _NODE_BLOCKED or (sv == _NODE_UNKNOWN and not _node_free(v, dims, step, state, nclear, geo)):
            continue
        mv = mask[v]
        if mv & _MASK_DONE:
            ok = (mv >> np.uint32(25 - d)) & np.uint32(1) != 0
        else:
            ddx, ddy, ddz = _DIRS[d, 0] * step[0], _DIRS[d, 1] * step[0], _DIRS[d, 2] * step[1]
            length = math.sqrt(ddx * ddx + ddy * ddy + ddz * ddz)
            ok = (min(kz, z) * step[1] >= floor_hi[ky, kx] + _EPS
                  and _lens_bound(nclear[u], nclear[v], length) >= prm[5] - prm[6])
            if not ok:
                ok = _segment_free_c(a, _node_pos(v, dims, step), nclear[u], nclear[v], geo)
        if ok:
            m |= np.uint32(1 << d)
    mask[u] = m
    return m


@njit(cache=True)
def _grow(keys, vals):
    nk = np.empty(2 * keys.shape[0])
    nv = np.empty(2 * keys.shape[0], np.int64)
    nk[:keys.shape[0]] = keys
    nv[:keys.shape[0]] = vals
    return nk, nv


@njit(cache=True, inline="always")
def _sift_up(keys, vals, size, key, val):
    """Push (key, val) on the binary min-heap keys[:size]; returns the new size."""
    i = size
    while i > 0:
        parent = (i - 1) >> 1
        if keys[parent] <= key:
            break
        keys[i], vals[i] = keys[parent], vals[parent]
        i = parent
    keys[i], vals[i] = key, val
    return size + 1


@njit(cache=True, inline="always")
def _sift_down(keys, vals, size):
    """Move the last entry keys[size] to the root and restore the heap on keys[:size]."""
    key, val = keys[size], vals[size]
    i = 0
    while True:
        child = 2 * i + 1
        if child >= size:
            break
        if child + 1 < size and keys[child + 1] < keys[child]:
            child += 1
        if key <= keys[child]:
            break
        keys[i], vals[i] = keys[child], vals[child]
        i = child
    keys[i], vals[i] = key, val


@njit(cache=True, inline="always")
def _heuristic(x, y, z, tgt_pts):
    h = np.inf
    for t in range(tgt_pts.shape[0]):
        ex, ey, ez = x - tgt_pts[t, 0], y - tgt_pts[t, 1], z - tgt_pts[t, 2]
        h = min(h, ex * ex + ey * ey + ez * ez)
    return math.sqrt(h)


@njit(cache=True)
def _astar(dims, step, state, nclear, mask, floor_hi, geo, src_nodes, src_cost, tgt_ptr, tgt_nodes, tgt_cost, tgt_pts):
    """A* from a set of seeded lattice nodes toward several targets (each reached through its own seeded
    nodes), with the heuristic min over targets of the Euclidean distance, which stays consistent.
    Returns (best cost per target, node it was reached through, parent array, expanded count)."""
    mx, my, mz = dims[0], dims[1], dims[2]
    n = mx * my * mz
    g = np.full(n, np.inf)
    parent = np.full(n, -1, np.int64)
    closed = np.zeros(n, np.bool_)
    n_tgt = tgt_ptr.shape[0] - 1
    best = np.full(n_tgt, np.inf)
    best_node = np.full(n_tgt, -1, np.int64)
    # node -> targets it connects to, for the cost check at expansion
    is_tgt = np.zeros(n, np.bool_)
    for j in range(tgt_nodes.shape[0]):
        is_tgt[tgt_nodes[j]] = True
    weights = np.empty(26)
    offsets = np.empty(26, np.int64)
    for d in range(26):
        offsets[d] = (_DIRS[d, 2] * my + _DIRS[d, 1]) * mx + _DIRS[d, 0]
        ddx, ddy, ddz = _DIRS[d, 0] * step[0], _DIRS[d, 1] * step[0], _DIRS[d, 2] * step[1]
        weights[d] = math.sqrt(ddx * ddx + ddy * ddy + ddz * ddz)
    keys = np.empty(1024)
    vals = np.empty(1024, np.int64)
    size = 0

    sxy, sz = float(step[0]), float(step[1])
    for j in range(src_nodes.shape[0]):
        v = src_nodes[j]
        if src_cost[j] < g[v]:
            g[v] = src_cost[j]
            h = _heuristic(v % mx * sxy, v // mx % my * sxy, v // (mx * my) * sz, tgt_pts)
            if size == keys.shape[0]:
                keys, vals = _grow(keys, vals)
            size = _sift_up(keys, vals, size, g[v] + h, v)
    expanded = 0
    worst = np.inf  # the largest best cost over the targets: none can improve once f reaches it
    while size > 0:
        f, u = keys[0], vals[0]
        size -= 1
        _sift_down(keys, vals, size)
        if closed[u]:
            continue
        if f >= worst:
            break
        closed[u] = True
        expanded += 1
        if is_tgt[u]:
            for t in range(n_tgt):
                for j in range(tgt_ptr[t], tgt_ptr[t + 1]):
                    if tgt_nodes[j] == u and g[u] + tgt_cost[j] < best[t]:
                        best[t] = g[u] + tgt_cost[j]
                        best_node[t] = u
                worst = best.max()
        m = mask[u]
        if not m & _MASK_DONE:
            m = _node_mask(u, dims, step, state, nclear, mask, floor_hi, geo)
        kx, ky, kz = u % mx, (u // mx) % my, u // (mx * my)
        gu = g[u]
        for d in range(26):
            if not (m >> np.uint32(d)) & np.uint32(1):
                continue
            v = u + offsets[d]
            cand = gu + weights[d]
            if cand >= g[v]:
                continue
            g[v] = cand
            parent[v] = u
            h = _heuristic((kx + _DIRS[d, 0]) * sxy, (ky + _DIRS[d, 1]) * sxy, (kz + _DIRS[d, 2]) * sz, tgt_pts)
            if size == keys.shape[0]:
                keys, vals = _grow(keys, vals)
            size = _sift_up(keys, vals, size, cand + h, v)
    return best, best_node, parent, expanded


@njit(cache=True)
def _polyline_length(poly):
    total = 0.0
    for i in range(poly.shape[0] - 1):
        d = poly[i + 1] - poly[i]
        total += math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    return total


@njit(cache=True)
def _shortcut(poly, clear, geo):
    """Greedy line of sight: from each kept vertex jump to the farthest vertex found by doubling then
    bisection on the index (visibility is not monotone, the later rounds catch what this misses)."""
    n = poly.shape[0]
    keep = np.empty(n, np.int64)
    keep[0] = 0
    m = 1
    i = 0
    while i < n - 1:
        if _segment_free_c(poly[i], poly[n - 1], clear[i], clear[n - 1], geo):
            j = n - 1
        else:
            good, stride = i + 1, 1
            bad = n - 1
            while good + stride < n - 1:
                probe = good + stride
                if _segment_free_c(poly[i], poly[probe], clear[i], clear[probe], geo):
                    good = probe
                    stride *= 2
                else:
                    bad = probe
                    break
            while bad - good > 1:
                mid = (good + bad) // 2
                if _segment_free_c(poly[i], poly[mid], clear[i], clear[mid], geo):
                    good = mid
                else:
                    bad = mid
            j = good
        keep[m] = j
        m += 1
        i = j
    out = np.empty((m, 3))
    out_c = np.empty(m)
    for k in range(m):
        out[k] = poly[keep[k]]
        out_c[k] = clear[keep[k]]
    return out, out_c


@njit(cache=True)
def _cut_corners(poly, clear, cos_min, geo):
    """Replace each bend sharper than acos(cos_min) by two vertices on its segments, as far out as the
    cut between them stays free (bisection), so the cut ends up tangent to what the bend wraps. The
    pieces kept are parts of free segments, so only the cut needs a check. Repeated, the polyline
    closes on the arc around an inflated corner."""
    n = poly.shape[0]
    out = np.empty((2 * n, 3))
    out_c = np.empty(2 * n)
    out[0], out_c[0] = poly[0], clear[0]
    m = 1
    for i in range(1, n - 1):
        v = poly[i]
        da, db = poly[i - 1] - v, poly[i + 1] - v
        la, lb = math.sqrt(da @ da), math.sqrt(db @ db)
        if la < 1e-6 or lb < 1e-6 or -(da @ db) / (la * lb) >= cos_min:
            out[m], out_c[m] = v, clear[i]
            m += 1
            continue
        da, db = da / la, db / lb
        lo, hi = 0.0, 0.5 * min(la, lb)
        best = 0.0
        best_u1, best_u2 = v, v
        c1 = c2 = 0.0
        for it in range(8):
            step = hi if it == 0 else 0.5 * (lo + hi)
            u1, u2 = v + step * da, v + step * db
            e1, e2 = _point_clear(u1, geo), _point_clear(u2, geo)
            if _segment_free_c(u1, u2, e1, e2, geo):
                best, best_u1, best_u2, c1, c2 = step, u1, u2, e1, e2
                if it == 0:
                    break
                lo = step
            else:
                hi = step
        if best > 0.0:
            out[m], out_c[m] = best_u1, c1
            out[m + 1], out_c[m + 1] = best_u2, c2
            m += 2
        else:
            out[m], out_c[m] = v, clear[i]
            m += 1
    out[m], out_c[m] = poly[n - 1], clear[n - 1]
    return out[:m + 1].copy(), out_c[:m + 1].copy()


@njit(cache=True)
def _refine(poly, rounds, cos_min, geo):
    n = poly.shape[0]
    clear = np.empty(n)
    for i in range(n):
        clear[i] = _point_clear(poly[i], geo)
    poly, clear = _shortcut(poly, clear, geo)
    for _ in range(rounds):
        if poly.shape[0] <= 2:
            break
        poly, clear = _cut_corners(poly, clear, cos_min, geo)
        poly, clear = _shortcut(poly, clear, geo)
    return poly


# ---------------------------------------------------------------------------------------------
# Python side.

class _Lattice:
    """A search lattice on every `step`-th cell of the grid, with its lazily filled node/edge caches
    (state, clearance and free-edge mask per node: kernels `_node_free`, `_node_mask`)."""

    def __init__(self, shape_zyx: tuple[int, int, int], step: int, floor_c: np.ndarray):
        nz, ny, nx = shape_zyx
        self.step = step
        self.steps = np.array([step, step], dtype=np.int64)  # (horizontal, vertical) for the kernels
        self.dims = np.array([(nx - 1) // step + 1, (ny - 1) // step + 1, (nz - 1) // step + 1], dtype=np.int64)
        self.n_nodes = int(np.prod(self.dims))
        self.state = np.zeros(self.n_nodes, np.int8)
        self.nclear = np.zeros(self.n_nodes)
        self.mask = np.zeros(self.n_nodes, np.uint32)
        # the highest floor an edge from each lattice column can pass over (it spans a step each way)
        self.floor_hi = np.ascontiguousarray(
            ndimage.maximum_filter(floor_c, size=2 * step + 1, mode="nearest")[::step, ::step])

    def node_at(self, kx: int, ky: int, kz: int) -> int:
        return int((kz * self.dims[1] + ky) * self.dims[0] + kx)

    def node_xyz(self, nodes: np.ndarray) -> np.ndarray:
        mx, my = self.dims[0], self.dims[1]
        return self.step * np.stack([nodes % mx, nodes // mx % my, nodes // (mx * my)], axis=1).astype(float)


class SpaceIndex:
    """Everything plan_all_pairs derives from a FlightSpace: the feature transform (built here) and the
    search lattices with their node/edge caches (built and filled on first use). Reuse one across calls
    on the same, unchanged space; a second call then skips the transform and most segment checks."""

    def __init__(self, space: FlightSpace, config: PathConfig = PathConfig()):
        t0 = time.perf_counter()
        occupied = np.asarray(space.occupied, dtype=bool)
        if occupied.ndim != 3:
            raise PathError(f"occupied must be (nz, ny, nx), got shape {occupied.shape}")
        nz, ny, nx = occupied.shape
        floor_m = np.asarray(space.floor_m, dtype=float)
        if floor_m.shape != (ny, nx):
            raise PathError(f"floor_m must be (ny, nx) = {(ny, nx)}, got {floor_m.shape}")
        if not (space.cell_m > 0 and space.inflation_m >= 0):
            raise PathError(f"cell_m must be > 0 and inflation_m >= 0, got {space.cell_m}, {space.inflation_m}")
        self.space = space
        self.config = config
        self.shape = occupied.shape
        self.origin = np.asarray(space.origin_m, dtype=float)
        self.cell = float(space.cell_m)
        has_occupied = bool(occupied.any())
        if has_occupied:
            idx = ndimage.distance_transform_edt(~occupied, return_distances=False, return_indices=True)
            feat = ((idx[0].astype(np.int64) * ny + idx[1]) * nx + idx[2]).ravel()
        else:
            feat = np.zeros(occupied.size, np.int64)
        oz = self.origin[2]
        prm = np.array([nx, ny, nz, (space.top_m + space.inflation_m - oz) / self.cell, (space.top_m - oz) / self.cell,
                        space.inflation_m / self.cell, config.segment_tolerance_m / self.cell,
                        1.0 if has_occupied else 0.0])
        self.geo = (feat, occupied.ravel().view(np.uint8), (floor_m - oz) / self.cell, prm)
        self.search_step = max(1, int(round(config.search_cell_m / self.cell)))
        self.steps = sorted({self.search_step, 1}, reverse=True)  # the search lattice, then the fallback
        self._lattices: dict[int, _Lattice] = {}
        self.build_s = time.perf_counter() - t0

    def lattice(self, step: int) -> _Lattice:
        if step not in self._lattices:
            self._lattices[step] = _Lattice(self.shape, step, self.geo[2])
        return self._lattices[step]

    def to_cells(self, points_m: np.ndarray) -> np.ndarray:
        return (points_m - self.origin) / self.cell

    def to_m(self, points_c: np.ndarray) -> np.ndarray:
        return points_c * self.cell + self.origin


def clearance_m(space: FlightSpace | SpaceIndex, points_m) -> np.ndarray:
    """Distance (m) from each point (k, 3) to the nearest occupied surface (structures, terrain) or to the
    ceiling plane top_m + inflation_m: exact for the occupied cells taken as cubes, so far better than the
    few cm needed. Used to check smoothed trajectories against the clearance. Pass the SpaceIndex of the
    space when there is one, to skip the feature transform."""
    index = space if isinstance(space, SpaceIndex) else SpaceIndex(space)
    pts = np.atleast_2d(np.asarray(points_m, dtype=float))
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise PathError(f"points must be (k, 3), got shape {pts.shape}")
    feat, occ, _, prm = index.geo
    return _clearance_many(np.ascontiguousarray(index.to_cells(pts)), feat, occ, prm) * index.cell


def floor_m(index: SpaceIndex, points_m) -> np.ndarray:
    """The flight space's floor (m) under each point (k, 3): the lowest a search may start from there."""
    pts = np.atleast_2d(np.asarray(points_m, dtype=float))
    _, _, floor_c, prm = index.geo
    cells = index.to_cells(pts)
    return np.array([_floor_under(p[0], p[1], floor_c, prm) for p in cells]) * index.cell + index.origin[2]


def _label(i: int, names) -> str:
    return f"{names[i]!r} (point {i})" if names is not None else f"point {i}"


def _check_and_lift(index: SpaceIndex, pts_c: np.ndarray, names) -> np.ndarray:
    """Each query point's start for the search (cells): itself, or lifted onto its floor when within the
    tolerance below it. Raises PathError for a point outside free space."""
    feat, occ, floor_c, prm = index.geo
    cell, space = index.cell, index.space
    lifted = pts_c.copy()
    for i, p in enumerate(pts_c):
        where = f"{_label(i, names)} at {np.round(index.to_m(p), 3).tolist()} m"
        if not np.all(np.isfinite(p)):
            raise PathError(f"{where}: not a finite position")
        if not _in_grid(p[0], p[1], prm):
            raise PathError(f"{where}: outside the grid")
        if p[2] > prm[4] + _EPS:
            raise PathError(f"{where}: above top_m {space.top_m:g} m")
        floor = _floor_under(p[0], p[1], floor_c, prm)
        if p[2] < floor - index.config.floor_tolerance_m / cell:
            raise PathError(f"{where}: {(floor - p[2]) * cell:.3f} m below the floor of its column "
                            f"({floor * cell + index.origin[2]:.3f} m)")
        lifted[i, 2] = max(p[2], floor)
        c = min(_clearance(p[0], p[1], p[2], feat, occ, prm), _clearance(*lifted[i], feat, occ, prm)) * cell
        if c < space.inflation_m - _EPS:
            raise PathError(f"{where}: {c:.3f} m from an obstacle or the ceiling, closer than the inflation "
                            f"{space.inflation_m:g} m")
    return lifted


def _connectors(index: SpaceIndex, lattice: _Lattice, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Free lattice nodes with a free segment to p and their distances (cells), from the lattice cell
    around p outwards, ring by ring until some are found."""
    geo, step = index.geo, lattice.step
    base = np.floor(p / step).astype(int)
    for ring in range(index.config.connect_rings):
        nodes, costs = [], []
        lo, hi = np.maximum(base - ring, 0), np.minimum(base + 1 + ring, lattice.dims - 1)
        for kz in range(lo[2], hi[2] + 1):
            for ky in range(lo[1], hi[1] + 1):
                for kx in range(lo[0], hi[0] + 1):
                    node = lattice.node_at(kx, ky, kz)
                    if not _node_free(node, lattice.dims, lattice.steps, lattice.state, lattice.nclear, geo):
                        continue
                    q = step * np.array([kx, ky, kz], dtype=float)
                    if _segment_free(p, q, geo):
                        nodes.append(node)
                        costs.append(float(np.linalg.norm(q - p)))
        if nodes:
            return np.array(nodes, np.int64), np.array(costs)
    return np.zeros(0, np.int64), np.zeros(0)


def _search(index: SpaceIndex, lattice: _Lattice, starts: np.ndarray, a: int, goals: list[int],
            connectors: dict) -> tuple[dict[int, np.ndarray], int]:
    """Lattice polylines (cells) from point a to each goal point the lattice reaches, and the nodes
    expanded. `connectors` caches each point's lattice connections across sources."""

    def conn(i):
        if (lattice.step, i) not in connectors:
            connectors[(lattice.step, i)] = _connectors(index, lattice, starts[i])
        return connectors[(lattice.step, i)]

    src_nodes, src_cost = conn(a)
    if len(src_nodes) == 0:
        return {}, 0
    tgt = [conn(b) for b in goals]
    ptr = np.concatenate([[0], np.cumsum([len(nodes) for nodes, _ in tgt])]).astype(np.int64)
    tgt_nodes = np.concatenate([nodes for nodes, _ in tgt]).astype(np.int64)
    tgt_cost = np.concatenate([costs for _, costs in tgt]).astype(float)
    best, best_node, parent, expanded = _astar(
        lattice.dims, lattice.steps, lattice.state, lattice.nclear, lattice.mask, lattice.floor_hi, index.geo,
        src_nodes, src_cost, ptr, tgt_nodes, tgt_cost, np.ascontiguousarray(starts[goals]))
    found = {}
    for t, b in enumerate(goals):
        if np.isfinite(best[t]):
            chain = [int(best_node[t])]
            while parent[chain[-1]] >= 0:
                chain.append(int(parent[chain[-1]]))
            nodes = lattice.node_xyz(np.array(chain[::-1], np.int64))
            found[b] = np.vstack([starts[a], nodes, starts[b]])
    return found, expanded


def plan_all_pairs(space: FlightSpace | SpaceIndex, points_m, names=None, config: PathConfig = PathConfig()) -> PathSet:
    """Shortest free paths between every pair of `points_m` (k, 3); `names` label points in errors.
    Pass a SpaceIndex of the space instead of the FlightSpace to reuse its transform and caches (its own
    config then applies)."""
    t_start = time.perf_counter()
    index = space if isinstance(space, SpaceIndex) else SpaceIndex(space, config)
    cold = index is not space
    config = index.config
    pts_m = np.atleast_2d(np.asarray(points_m, dtype=float))
    if pts_m.ndim != 2 or pts_m.shape[1] != 3:
        raise PathError(f"points must be (k, 3), got shape {pts_m.shape}")
    k = len(pts_m)
    if names is not None and len(names) != k:
        raise PathError(f"{len(names)} names for {k} points")
    t_check = time.perf_counter()
    pts_c = index.to_cells(pts_m)
    starts = _check_and_lift(index, pts_c, names)
    geo = index.geo

    # Pairs in direct line of sight need no search.
    raw: dict[tuple[int, int], np.ndarray] = {}
    for a in range(k):
        for b in range(a + 1, k):
            if _segment_free(starts[a], starts[b], geo):
                raw[(a, b)] = np.vstack([starts[a], starts[b]])
    in_sight = len(raw)
    t_search = time.perf_counter()

    connectors: dict = {}
    expanded = dict.fromkeys(index.steps, 0)
    fallbacks = []
    for a in range(k - 1):
        todo = [b for b in range(a + 1, k) if (a, b) not in raw]
        for step in index.steps:
            if not todo:
                break
            found, n_expanded = _search(index, index.lattice(step), starts, a, todo, connectors)
            expanded[step] += n_expanded
            for b, poly in found.items():
                raw[(a, b)] = poly
                if step != index.search_step:
                    fallbacks.append((a, b))
            todo = [b for b in todo if b not in found]
        if todo:
            raise PathError("no free path between " + ", ".join(f"{_label(a, names)} and {_label(b, names)}"
                                                               for b in todo))
    t_refine = time.perf_counter()

    cos_min = math.cos(math.radians(config.bend_min_deg))
    lengths = np.zeros((k, k))
    grid_lengths = np.zeros((k, k))
    paths = {}
    for (a, b), poly in raw.items():
        grid_lengths[a, b] = grid_lengths[b, a] = _polyline_length(poly) * index.cell
        pieces = [_refine(np.ascontiguousarray(poly), config.refine_rounds, cos_min, geo)]
        # a lifted query point keeps its short vertical hop onto the floor
        if starts[a, 2] != pts_c[a, 2]:
            pieces.insert(0, pts_c[a:a + 1])
        if starts[b, 2] != pts_c[b, 2]:
            pieces.append(pts_c[b:b + 1])
        paths[(a, b)] = index.to_m(np.vstack(pieces))
        lengths[a, b] = lengths[b, a] = _polyline_length(paths[(a, b)])
    t_end = time.perf_counter()
    stats = {
        "cold": cold,
        "index_build_s": index.build_s if cold else 0.0,
        "check_s": t_search - t_check,
        "search_s": t_refine - t_search,
        "refine_s": t_end - t_refine,
        "total_s": t_end - t_start,
        "pairs": k * (k - 1) // 2,
        "pairs_in_sight": in_sight,
        "fine_fallback_pairs": fallbacks,
        "search_cell_m": index.search_step * index.cell,
        "nodes_expanded": {f"{step * index.cell:g} m": n for step, n in expanded.items()},
        "grid_lengths_m": grid_lengths,  # the lattice polylines before shortcutting (straight when in sight)
    }
    return PathSet(points_m=pts_m.copy(), lengths_m=lengths, stats=stats, _paths=paths)


@dataclass(frozen=True)
class SourcePaths:
    """Shortest free paths from one source point to each target (`plan_from`); None where there is none."""

    source_m: np.ndarray  # (3,)
    targets_m: np.ndarray  # (k, 3)
    paths_m: tuple[np.ndarray | None, ...]  # (m, 3) polylines source -> target, or None
    reasons: tuple[str, ...]  # "" or why target i has no path (outside free space, no connection)

    @property
    def lengths_m(self) -> np.ndarray:
        return np.array([np.inf if p is None else float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))
                         for p in self.paths_m])


def plan_from(space: FlightSpace | SpaceIndex, source_m, targets_m, names=None,
              config: PathConfig = PathConfig()) -> SourcePaths:
    """Shortest free paths from `source_m` to each of `targets_m` (k, 3): one search for all targets, the
    same lattice, fallback and line-of-sight refinement as `plan_all_pairs`. A target outside free space or
    not connected has path None and a reason (the ground rover's sites may be unreachable); a source
    outside free space raises PathError. `names` label the source, then the targets."""
    index = space if isinstance(space, SpaceIndex) else SpaceIndex(space, config)
    config = index.config
    source = np.asarray(source_m, dtype=float).reshape(1, 3)
    targets = np.atleast_2d(np.asarray(targets_m, dtype=float))
    pts_m = np.vstack([source, targets])
    k = len(pts_m)
    starts = index.to_cells(pts_m)
    starts[:1] = _check_and_lift(index, starts[:1], None if names is None else names[:1])
    reasons = [""] * k
    for i in range(1, k):
        try:
            starts[i] = _check_and_lift(index, starts[i:i + 1], None)[0]
        except PathError as exc:
            reasons[i] = str(exc).replace("point 0", _label(i, names), 1)
    geo = index.geo
    raw: dict[int, np.ndarray] = {}
    todo = []
    for b in range(1, k):
        if reasons[b]:
            continue
        if _segment_free(starts[0], starts[b], geo):
            raw[b] = np.vstack([starts[0], starts[b]])
        else:
            todo.append(b)
    connectors: dict = {}
    for step in index.steps:
        if not todo:
            break
        found, _ = _search(index, index.lattice(step), starts, 0, todo, connectors)
        raw.update(found)
        todo = [b for b in todo if b not in found]
    for b in todo:
        reasons[b] = f"no free path from {_label(0, names)} to {_label(b, names)}"
    cos_min = math.cos(math.radians(config.bend_min_deg))
    paths: list[np.ndarray | None] = [None] * (k - 1)
    for b, poly in raw.items():
        paths[b - 1] = index.to_m(_refine(np.ascontiguousarray(poly), config.refine_rounds, cos_min, geo))
    return SourcePaths(pts_m[0].copy(), pts_m[1:].copy(), tuple(paths), tuple(reasons[1:]))


def warm_up() -> None:
    """Load (or compile) every numba kernel once, so that later timings measure planning only."""
    occupied = np.zeros((6, 12, 12), dtype=bool)
    occupied[:, 2:10, 5] = True
    space = FlightSpace(occupied, (0.0, 0.0, 0.0), 1.0, np.full((12, 12), 1.0), 4.0, 0.6)
    plan_all_pairs(space, [[2.0, 5.0, 2.0], [9.0, 6.0, 2.0], [2.0, 11.0, 1.5]])
    clearance_m(space, [[0.0, 0.0, 0.0]])
