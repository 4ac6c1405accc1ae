"""The in-flight 3D occupancy map: a dense voxel grid of log-odds, updated from lidar rays as OctoMap does.

The map is the third of the project's maps (docs/mapping.md): it starts from
the prior map's structures and learns the world from the rays the vehicle
casts in flight, so a structure missing from the prior appears and a torn-down
one disappears. Per batch of rays (one scan, or the two scanners' scans
together), as OctoMap's `insertPointCloud` does:

- the cell holding each return's end point gets a hit (log-odds + `l_hit`),
  every cell a ray crosses before it a miss (`l_miss`); a beam with no return
  clears its whole length (the sensor's maximum range);
- each cell is updated once per batch, and a hit wins over a miss, so two
  beams of one scan grazing the same wall cannot erase what a third one hit;
- log-odds are clamped to [l_min, l_max], so a changed world is re-learned
  in a bounded number of updates;
- unlike OctoMap, new structures are extruded: where a cell at least
  `extrude_above_ground_m` (2 m) over the terrain turns occupied, the cells
  of its column that no ray has crossed turn occupied too, because the
  project's structures stand on the ground and the two 2D scanners see a
  wall only along two lines (without this the planner routed over the unseen
  part of a 20 m wall, found more of it, and so on);
- unlike OctoMap, with hysteresis: a cell turns occupied above p = 0.5 and
  free again only below `free_prob` (0.25), because a cell a wall fills in
  part is hit by some beams and crossed by others grazing past, and at 0.5
  it flickers free (measured in tests/integration/test_mapping_replan.py:
  the planner then cut the end of a newly seen wall by most of a cell).

Terrain returns are not obstacles: a return whose end lies under the known
terrain surface plus `terrain_margin_m` (the terrain heights of the prior map,
the highest ground in each column) marks nothing, and the cells in that band
are never updated, so the terrain keeps its prior (solid below the surface).
The grid is the route planner's (origin, cell size and [iz, iy, ix] order of
`planner.paths.FlightSpace`): `occupied()` is its `occupied` array, and the map
stays unaware of the planner (perception and planner do not import each other).

Dense against an octree: at the planner's 1 m cells a 160 x 160 x 30 m world
is 0.8 M cells (3 MB of float32); the kernel walks each ray with a 3D DDA
(Amanatides and Woo) and touches only the cells it crosses. Measured against
OctoMap itself on the same rays in docs/mapping.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import carray, cfunc, njit, types

from perception.config import PerceptionError, require_range
from perception.native import voidptr


def logit(p: float) -> float:
    return math.log(p / (1.0 - p))


@dataclass(frozen=True)
class OccupancyConfig:
    """Sensor model and clamping; the probabilities are OctoMap's defaults."""

    prob_hit: float = 0.7
    prob_miss: float = 0.4
    clamp_min: float = 0.1192  # OctoMap's clamping thresholds
    clamp_max: float = 0.971
    prior_prob: float = 0.971  # where the prior map has a structure (at the clamp: believed, still re-learnable)
    # An occupied cell turns free only below this (hysteresis; OctoMap: 0.5). A cell a wall fills in part (its
    # end, a corner) is hit by some beams and crossed by others grazing past; at 0.5 two grazing misses after a
    # hit free it, and the planner then passes up to a cell closer to the wall than it means to.
    free_prob: float = 0.25
    terrain_margin_m: float = 0.5  # returns and cells this close above the known terrain (or under it) are ground
    # Structures are solids standing on the ground: where a cell this high above the terrain or higher turns
    # occupied (a wall the prior lacked), the cells of its column no ray has crossed count as occupied too,
    # so the planner does not route over (or under) the part of a new wall the 2D scanners have not seen.
    # Lower returns (a crate on a pad) are not extruded. None: off (OctoMap's behaviour).
    extrude_above_ground_m: float | None = 2.0

    def __post_init__(self) -> None:
        require_range("prob_hit", self.prob_hit, 0.5, 1.0, lo_open=True)
        require_range("prob_miss", self.prob_miss, 0.0, 0.5, lo_open=True)
        if self.prob_hit >= 1.0 or self.prob_miss >= 0.5:
            raise PerceptionError(f"prob_hit must be < 1 and prob_miss < 0.5, got {self.prob_hit}, {self.prob_miss}")
        require_range("clamp_min", self.clamp_min, 0.0, 0.5, lo_open=True)
        require_range("clamp_max", self.clamp_max, 0.5, 1.0, lo_open=True)
        if self.clamp_max >= 1.0 or self.clamp_min >= 0.5:
            raise PerceptionError(f"clamp_min must be < 0.5 and clamp_max < 1, got {self.clamp_min}, {self.clamp_max}")
        require_range("prior_prob", self.prior_prob, 0.5, self.clamp_max, lo_open=True)
        require_range("free_prob", self.free_prob, self.clamp_min, 0.5, lo_open=True)
        require_range("terrain_margin_m", self.terrain_margin_m, 0.0, 10.0)
        if self.extrude_above_ground_m is not None:
            require_range("extrude_above_ground_m", self.extrude_above_ground_m, 0.0, 1000.0)


@dataclass(frozen=True)
class MapUpdate:
    """What one batch of rays changed: flat cell indices ([iz, iy, ix] order) that turned occupied or free."""

    newly_occupied: np.ndarray  # int64
    newly_freed: np.ndarray  # int64
    rays: int
    cells_updated: int

    @property
    def changed(self) -> bool:
        return bool(self.newly_occupied.size or self.newly_freed.size)


# --------------------------------------------------------------------------
# Kernels. Geometry as prm = [ox, oy, oz, cell, nx, ny, nz, margin]: cell i along an axis spans
# [o + (i - 0.5) cell, o + (i + 0.5) cell], as in planner.paths.
# --------------------------------------------------------------------------

_HIT, _FREE = np.uint8(1), np.uint8(2)


@njit(cache=True, inline="always")
def _clip_t(p, d, lo, hi):
    """Parameter interval [t0, t1] of p + t d inside [lo, hi] on one axis (empty: t0 > t1)."""
    if abs(d) < 1e-12:
        if p < lo or p > hi:
            return 1.0, 0.0
        return -np.inf, np.inf
    a, b = (lo - p) / d, (hi - p) / d
    return (a, b) if a <= b else (b, a)


@njit(cache=True)
def _walk(ox, oy, oz, ex, ey, ez, include_end, ground, prm, flags, touched, n_touched):
    """3D DDA from the origin to the end point (in metres) through the grid, marking the cells crossed
    free for this batch (the end cell too when `include_end`), except cells already marked this batch
    and cells in the ground band. Returns the new number of touched cells."""
    cell = prm[3]
    nx, ny, nz = int(prm[4]), int(prm[5]), int(prm[6])
    margin = prm[7]
    # In cell units, cell i spanning [i, i + 1).
    px, py, pz = (ox - prm[0]) / cell + 0.5, (oy - prm[1]) / cell + 0.5, (oz - prm[2]) / cell + 0.5
    qx, qy, qz = (ex - prm[0]) / cell + 0.5, (ey - prm[1]) / cell + 0.5, (ez - prm[2]) / cell + 0.5
    dx, dy, dz = qx - px, qy - py, qz - pz
    t0, t1 = 0.0, 1.0
    a, b = _clip_t(px, dx, 0.0, nx)
    t0, t1 = max(t0, a), min(t1, b)
    a, b = _clip_t(py, dy, 0.0, ny)
    t0, t1 = max(t0, a), min(t1, b)
    a, b = _clip_t(pz, dz, 0.0, nz)
    t0, t1 = max(t0, a), min(t1, b)
    if t0 > t1:
        return n_touched
    clipped_end = t1 < 1.0
    sx, sy, sz = px + t0 * dx, py + t0 * dy, pz + t0 * dz
    fx, fy, fz = px + t1 * dx, py + t1 * dy, pz + t1 * dz
    ix = min(max(int(math.floor(sx)), 0), nx - 1)
    iy = min(max(int(math.floor(sy)), 0), ny - 1)
    iz = min(max(int(math.floor(sz)), 0), nz - 1)
    # The end cell (rounding may put a step of the walk one cell off its line; it stays 6-connected).
    jx = min(max(int(math.floor(fx)), 0), nx - 1)
    jy = min(max(int(math.floor(fy)), 0), ny - 1)
    jz = min(max(int(math.floor(fz)), 0), nz - 1)
    # Cells visited: the start, then one per boundary crossed (the end cell is the last one).
    steps = abs(jx - ix) + abs(jy - iy) + abs(jz - iz)
    count = steps + 1 if (include_end or clipped_end) else steps
    stx = 1 if dx > 0 else -1
    sty = 1 if dy > 0 else -1
    stz = 1 if dz > 0 else -1
    inf = np.inf
    tdx = abs(1.0 / dx) if abs(dx) > 1e-12 else inf
    tdy = abs(1.0 / dy) if abs(dy) > 1e-12 else inf
    tdz = abs(1.0 / dz) if abs(dz) > 1e-12 else inf
    tmx = ((ix + 1 - px) / dx if dx > 0 else (ix - px) / dx) if abs(dx) > 1e-12 else inf
    tmy = ((iy + 1 - py) / dy if dy > 0 else (iy - py) / dy) if abs(dy) > 1e-12 else inf
    tmz = ((iz + 1 - pz) / dz if dz > 0 else (iz - pz) / dz) if abs(dz) > 1e-12 else inf
    nyx = ny * nx
    for _ in range(count):
        c = iz * nyx + iy * nx + ix
        if flags[c] == 0 and prm[2] + iz * cell >= ground[iy, ix] + margin:
            flags[c] = _FREE
            touched[n_touched] = c
            n_touched += 1
        # Step along the axis whose boundary comes first.
        if tmx <= tmy and tmx <= tmz:
            ix += stx
            tmx += tdx
        elif tmy <= tmz:
            iy += sty
            tmy += tdy
        else:
            iz += stz
            tmz += tdz
        if ix < 0 or iy < 0 or iz < 0 or ix >= nx or iy >= ny or iz >= nz:
            break
    return n_touched


@njit(cache=True)
def _integrate(logodds, state, seen, flags, ground, prm, lprm, origins, ends, hit, touched, changed):
    """One batch of rays into the map. lprm = [l_hit, l_miss, l_min, l_max, l_free]. Returns (cells updated,
    changes); `changed[:changes]` holds the flat indices whose occupancy `state` flipped, + 1, negated when
    freed (a cell turns occupied above log-odds 0 and free again only below l_free)."""
    cell = prm[3]
    nx, ny, nz = int(prm[4]), int(prm[5]), int(prm[6])
    margin = prm[7]
    nyx = ny * nx
    n_touched = 0
    n = origins.shape[0]
    end_ok = np.zeros(n, np.bool_)  # a return that marks its end cell
    for k in range(n):
        if not hit[k]:
            continue
        ix = int(math.floor((ends[k, 0] - prm[0]) / cell + 0.5))
        iy = int(math.floor((ends[k, 1] - prm[1]) / cell + 0.5))
        iz = int(math.floor((ends[k, 2] - prm[2]) / cell + 0.5))
        if ix < 0 or iy < 0 or iz < 0 or ix >= nx or iy >= ny or iz >= nz:
            continue
        if ends[k, 2] < ground[iy, ix] + margin:
            continue  # the terrain (or within the margin above it): not an obstacle
        end_ok[k] = True
        c = iz * nyx + iy * nx + ix
        if flags[c] == 0:
            touched[n_touched] = c
            n_touched += 1
        flags[c] = _HIT
    for k in range(n):
        n_touched = _walk(origins[k, 0], origins[k, 1], origins[k, 2], ends[k, 0], ends[k, 1], ends[k, 2],
                          not hit[k], ground, prm, flags, touched, n_touched)
    l_hit, l_miss, l_min, l_max, l_free = lprm[0], lprm[1], lprm[2], lprm[3], lprm[4]
    changes = 0
    for j in range(n_touched):
        c = touched[j]
        new = logodds[c] + (l_hit if flags[c] == _HIT else l_miss)
        new = min(max(new, l_min), l_max)
        logodds[c] = new
        seen[c] = 1
        if state[c] == 0 and new > 0.0:
            state[c] = 1
            changed[changes] = c + 1
            changes += 1
        elif state[c] == 1 and new < l_free:
            state[c] = 0
            changed[changes] = -(c + 1)
            changes += 1
        flags[c] = 0
    return n_touched, changes


@njit(cache=True)
def _integrate_extrude(logodds, state, seen, flags, ground, prm, lprm, origins, ends, hit, touched, changed):
    """`_integrate`, then the extrusion of new structures: where a cell at least lprm[5] (m; NaN: off) above
    the ground turned occupied, the cells of its column no ray has crossed and not occupied turn occupied
    too, appended to `changed` as flips (+ 1). Only returns flip cells to occupied (one per ray at most), so
    `changed` needs room for the touched cells plus nz per ray. Returns (cells updated, changes)."""
    cells, changes = _integrate(logodds, state, seen, flags, ground, prm, lprm, origins, ends, hit, touched, changed)
    extrude_m = lprm[5]
    if extrude_m == extrude_m:
        nx, ny, nz = int(prm[4]), int(prm[5]), int(prm[6])
        nyx = ny * nx
        flips = changes
        for j in range(flips):
            if changed[j] <= 0:
                continue
            c = changed[j] - 1
            iz, col = c // nyx, c % nyx
            if prm[2] + iz * prm[3] - ground[col // nx, col % nx] < extrude_m:
                continue
            for kz in range(nz):
                cc = kz * nyx + col
                if seen[cc] == 0 and state[cc] == 0:
                    state[cc] = 1
                    changed[changes] = cc + 1
                    changes += 1
    return cells, changes


# `integrate_c`'s descriptor (int64): addresses, then sizes.
(IN_LOGODDS, IN_STATE, IN_SEEN, IN_FLAGS, IN_GROUND, IN_PRM, IN_LPRM, IN_ORIGINS, IN_ENDS, IN_HIT, IN_TOUCHED,
 IN_CHANGED, IN_OUT, IN_N_RAYS, IN_N_CELLS, IN_NY, IN_NX, IN_N_TOUCHED, IN_N_CHANGED) = range(19)
INTEGRATE_SIZE = 19


@cfunc(types.void(types.intp), cache=True)
def _integrate_c(descriptor):
    """`_integrate_extrude` by address (sim/inflight/scan_hook.py calls it inside the compiled flight loop);
    out = [cells updated, changes]."""
    d = carray(voidptr(descriptor), INTEGRATE_SIZE, np.int64)
    n, cells = d[IN_N_RAYS], d[IN_N_CELLS]
    u8 = np.uint8
    out = carray(voidptr(d[IN_OUT]), 2, np.float64)
    a, b = _integrate_extrude(
        carray(voidptr(d[IN_LOGODDS]), cells, np.float32), carray(voidptr(d[IN_STATE]), cells, u8),
        carray(voidptr(d[IN_SEEN]), cells, u8), carray(voidptr(d[IN_FLAGS]), cells, u8),
        carray(voidptr(d[IN_GROUND]), (d[IN_NY], d[IN_NX]), np.float64), carray(voidptr(d[IN_PRM]), 8, np.float64),
        carray(voidptr(d[IN_LPRM]), 6, np.float64), carray(voidptr(d[IN_ORIGINS]), (n, 3), np.float64),
        carray(voidptr(d[IN_ENDS]), (n, 3), np.float64), carray(voidptr(d[IN_HIT]), n, np.bool_),
        carray(voidptr(d[IN_TOUCHED]), d[IN_N_TOUCHED], np.int64), carray(voidptr(d[IN_CHANGED]), d[IN_N_CHANGED], np.int64))
    out[0], out[1] = a, b


INTEGRATE_ADDRESS = _integrate_c.address


# --------------------------------------------------------------------------
# Python side
# --------------------------------------------------------------------------


class OccupancyMap:
    """A dense log-odds voxel grid over the planner's flight-space grid.

    `shape_zyx` and `origin_m` (centre of cell [0, 0, 0]) and `cell_m` as in
    `planner.paths.FlightSpace`; `ground_m` (ny, nx) the highest known terrain
    in each column (`column_ground_m`); `prior_occupied` (nz, ny, nx) the prior
    map's solids on this grid (terrain cells included: the ground band is
    never updated, so they stay as the prior has them).
    """

    def __init__(self, origin_m, cell_m: float, shape_zyx, ground_m: np.ndarray,
                 prior_occupied: np.ndarray | None = None, config: OccupancyConfig = OccupancyConfig()):
        nz, ny, nx = (int(v) for v in shape_zyx)
        if min(nz, ny, nx) < 1:
            raise PerceptionError(f"shape_zyx: every axis needs a cell, got {tuple(shape_zyx)}")
        require_range("cell_m", cell_m, 0.0, lo_open=True)
        ground = np.ascontiguousarray(ground_m, dtype=np.float64)
        if ground.shape != (ny, nx):
            raise PerceptionError(f"ground_m: must be (ny, nx) = {(ny, nx)}, got {ground.shape}")
        self.config = config
        self.shape = (nz, ny, nx)
        self.origin_m = tuple(float(v) for v in origin_m)
        self.cell_m = float(cell_m)
        self.ground_m = ground
        self._prm = np.array([*self.origin_m, self.cell_m, nx, ny, nz, config.terrain_margin_m])
        self._lprm = np.array([logit(config.prob_hit), logit(config.prob_miss), logit(config.clamp_min),
                               logit(config.clamp_max), logit(config.free_prob),
                               np.nan if config.extrude_above_ground_m is None else config.extrude_above_ground_m])
        self.logodds = np.zeros(nz * ny * nx, np.float32)
        self.state = np.zeros(nz * ny * nx, np.uint8)  # 1: occupied (with the hysteresis of free_prob)
        self.seen = np.zeros(nz * ny * nx, np.uint8)  # crossed or hit by at least one ray
        self._flags = np.zeros(nz * ny * nx, np.uint8)
        self._walk = None  # (params, no cell trusted) of free_path_range_m, made on its first call
        if prior_occupied is not None:
            prior = np.asarray(prior_occupied, dtype=bool)
            if prior.shape != self.shape:
                raise PerceptionError(f"prior_occupied: must be {self.shape}, got {prior.shape}")
            self.logodds[prior.ravel()] = logit(config.prior_prob)
            self.state[prior.ravel()] = 1
        self.rays_integrated = 0

    def integrate(self, origins_m, ends_m, hit) -> MapUpdate:
        """One batch of rays: origins and ends (n, 3), `hit` (n,) True for a return at the end, False for a
        beam without one (it clears to its end, the sensor's maximum range)."""
        origins = np.ascontiguousarray(origins_m, dtype=np.float64).reshape(-1, 3)
        ends = np.ascontiguousarray(ends_m, dtype=np.float64).reshape(-1, 3)
        hits = np.ascontiguousarray(hit, dtype=np.bool_).reshape(-1)
        n = len(ends)
        if origins.shape[0] == 1 and n > 1:
            origins = np.ascontiguousarray(np.broadcast_to(origins, ends.shape))
        if origins.shape != ends.shape or hits.shape != (n,):
            raise PerceptionError(f"rays: origins {origins.shape}, ends {ends.shape} and hit {hits.shape} disagree")
        if n == 0:
            empty = np.zeros(0, np.int64)
            return MapUpdate(empty, empty, 0, 0)
        nz, ny, nx = self.shape
        lengths = np.linalg.norm(ends - origins, axis=1)
        # Cells a ray can cross: at most its length in cells along each axis, plus the two ends.
        budget = int(np.sum(np.ceil(lengths / self.cell_m) * 3 + 3)) + n
        touched = np.empty(min(budget, nz * ny * nx + n), np.int64)
        changed = np.empty(len(touched) + nz * n, np.int64)
        cells, changes = _integrate_extrude(self.logodds, self.state, self.seen, self._flags, self.ground_m, self._prm,
                                            self._lprm, origins, ends, hits, touched, changed)
        self.rays_integrated += n
        ch = changed[:changes]
        occupied, freed = np.unique(ch[ch > 0] - 1), -ch[ch < 0] - 1
        return MapUpdate(newly_occupied=occupied, newly_freed=freed, rays=n, cells_updated=int(cells))

    def flight_descriptor(self, origins_m: np.ndarray, ends_m: np.ndarray, hit: np.ndarray, touched: np.ndarray,
                          changed: np.ndarray, out: np.ndarray) -> np.ndarray:
        """The descriptor of `integrate_c` (INTEGRATE_ADDRESS) for rays in these arrays (float64 (n, 3), bool
        (n,)) and these buffers (int64; `changed` with room for `touched` plus nz per ray; out float64 (2,)):
        for a compiled caller that integrates rays it writes there itself."""
        nz, ny, nx = self.shape
        arrays = (self.logodds, self.state, self.seen, self._flags, self.ground_m, self._prm, self._lprm, origins_m,
                  ends_m, hit, touched, changed, out)
        for a in arrays:
            if not a.flags.c_contiguous:
                raise PerceptionError("flight_descriptor: arrays must be contiguous")
        if changed.size < touched.size + nz * len(hit):
            raise PerceptionError("flight_descriptor: `changed` needs room for the touched cells plus nz per ray")
        return np.array([a.ctypes.data for a in arrays]
                        + [len(hit), nz * ny * nx, ny, nx, touched.size, changed.size], dtype=np.int64)

    def ray_budget(self, rays: int, max_range_m: float) -> int:
        """Cells `rays` rays of at most `max_range_m` can touch in one batch (the `touched` buffer's size)."""
        return int(rays * (math.ceil(max_range_m / self.cell_m + 1.0) * 3 + 3) + rays)

    def occupied(self) -> np.ndarray:
        """bool (nz, ny, nx): cells that turned occupied (p > 0.5, OctoMap's threshold) and have not been
        freed since (p < free_prob)."""
        return (self.state != 0).reshape(self.shape)

    def probability(self) -> np.ndarray:
        return (1.0 / (1.0 + np.exp(-self.logodds.astype(np.float64)))).reshape(self.shape)

    def cell_index(self, points_m) -> np.ndarray:
        """(k, 3) integer [iz, iy, ix] of the cells holding the points (not clipped to the grid)."""
        p = np.asarray(points_m, float).reshape(-1, 3)
        ijk = np.floor((p - np.array(self.origin_m)) / self.cell_m + 0.5).astype(np.int64)
        return ijk[:, ::-1]

    def cell_centres_m(self, flat: np.ndarray) -> np.ndarray:
        """(k, 3) centres of cells given by flat indices."""
        nz, ny, nx = self.shape
        flat = np.asarray(flat, np.int64)
        ijk = np.stack([flat % nx, flat // nx % ny, flat // (nx * ny)], axis=1)
        return np.array(self.origin_m) + self.cell_m * ijk

    def free_range_m(self, origin_m, direction, max_range_m: float, radius_m: float = 0.0) -> float:
        """`free_path_range_m` along a straight line from `origin_m` in `direction`."""
        d = np.asarray(direction, float)
        norm = float(np.linalg.norm(d))
        if norm < 1e-12:
            return float(max_range_m)
        o = np.asarray(origin_m, float)
        return self.free_path_range_m(np.array([o, o + (max_range_m / norm) * d]), max_range_m, radius_m)

    def free_path_range_m(self, path_m, max_range_m: float, radius_m: float = 0.0) -> float:
        """How far along the polyline `path_m` (k, 3; the vehicle's remaining path, from where it is) the cells
        are seen free (crossed by a ray, not occupied) and no occupied cell's cube comes within `radius_m` of
        it (give a little less than the planner's inflation, which its paths keep to within a tolerance):
        the sensed range the vehicle may brake within (planner.replan.safe_speed_mps). Only the path itself
        must be seen: a 2D scanner sees a plane, not a tube."""
        from perception import flight_kernel as fk

        if self._walk is None:  # the flight kernel's walk, with no cell trusted
            params = np.zeros(fk.PARAMS_SIZE)
            params[[fk.P_OX, fk.P_OY, fk.P_OZ]] = self.origin_m
            params[fk.P_CELL] = self.cell_m
            params[[fk.P_NX, fk.P_NY, fk.P_NZ]] = self.shape[::-1]
            self._walk = (params, np.zeros(self.state.size, np.uint8))
        params, untrusted = self._walk
        pts = np.ascontiguousarray(path_m, dtype=np.float64).reshape(-1, 3)
        return float(fk.seen_free_run(self.state, self.seen, untrusted, params, pts, float(max_range_m),
                                      float(radius_m)))


def column_ground_m(heights_at, origin_m, cell_m: float, shape_zyx) -> np.ndarray:
    """(ny, nx) the highest terrain over each column's square: the centre and the four corners of the cell
    through `heights_at(xy (k, 2)) -> (k,)` (the prior map's `Terrain.heights_at`)."""
    _, ny, nx = shape_zyx
    xs = origin_m[0] + cell_m * np.arange(nx)
    ys = origin_m[1] + cell_m * np.arange(ny)
    X, Y = np.meshgrid(xs, ys)
    best = np.full((ny, nx), -np.inf)
    for ex, ey in ((0.0, 0.0), (-0.5, -0.5), (0.5, -0.5), (-0.5, 0.5), (0.5, 0.5)):
        xy = np.column_stack([(X + ex * cell_m).ravel(), (Y + ey * cell_m).ravel()])
        best = np.maximum(best, np.asarray(heights_at(xy), float).reshape(ny, nx))
    return best


def warm_up() -> None:
    """Load (or compile) the map's kernels once."""
    ground = np.zeros((6, 8))
    m = OccupancyMap((0.0, 0.0, 0.0), 1.0, (5, 6, 8), ground)
    origins = np.array([[1.0, 1.0, 2.0], [1.0, 1.0, 2.0]])
    ends = np.array([[6.0, 4.0, 3.0], [9.0, 9.0, 9.0]])
    m.integrate(origins, ends, np.array([True, False]))
    m.free_range_m(origins[0], [1.0, 0.0, 0.0], 5.0, 1.0)
