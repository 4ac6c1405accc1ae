"""Replanning on a changing map: the current leg, the speed that keeps braking inside the seen space,
change detection along the remaining trajectory, and the policy from the current belief (pure numpy/numba).

The mission's in-flight map (perception/occupancy.py) turns cells occupied
or free as the lidar sees the world. This module takes those changes on the
planner's grid (`planner.paths.FlightSpace`) and answers four questions:

1. `LiveSpace`: the route planner's index (`SpaceIndex`) kept up to date as
   cells turn occupied, without rebuilding it. The nearest-occupied-cell
   transform is repaired by a brushfire from the new cells (a cell takes a
   new cell as its nearest when it is nearer than its old one; checked
   against scipy's exact transform in the tests), and the search lattices'
   cached nodes and edges are reset only within reach of the new cells
   (inflation + a lattice edge + half a cell's diagonal: farther, a cached
   clearance may be stale but only ever decides edges whose true clearance
   is larger anyway).
   Freed cells (a torn-down structure) are kept occupied until `rebuild()`
   (a fresh index, as at the policy replan): keeping them is conservative.
2. `replan_leg`: the leg again from the vehicle's state (position, velocity,
   acceleration). The new trajectory starts with a brake to rest along the
   current motion (`BrakeSegment`, a quintic per axis continuous in
   position, velocity and acceleration; it stays in space the speed cap
   guarantees was seen free) and goes on from the stop point along the
   path found on the updated map (`plan_from`: A* on the repaired lattice,
   line-of-sight refinement). No incremental search (D* Lite, AD*) is built:
   on the repaired index with its warm caches a fresh A* takes about 3 ms
   (median search part on the 160 x 160 x 20 m bench, 70k lattice nodes;
   docs/mapping.md), and the start moves between replans, which is what
   D* Lite's reuse needs to pay for; the bench's baseline is the fresh index.
3. `safe_speed_mps` and `map_change_near`: the speed cap (braking distance
   within the sensed free range less the clearance) and the trigger (the map
   turned a cell occupied within the clearance of the remaining trajectory).
4. `replan_policy`: fly costs of every remaining pair on the updated map
   (only the pairs whose path the new cells come near are searched again:
   adding obstacles never shortens a path, so an untouched path stays the
   shortest), then PPCP from the current belief (`belief_problem`: sites
   sensed bad are dropped, a remembered good one is a certain site sensed
   with its quick-sense cost, and the vehicle's position is the new start).
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.spatial import cKDTree

from planner.paths import FlightSpace, PathConfig, PathError, PathSet, SpaceIndex, clearance_m, plan_all_pairs, plan_from
from planner.policy import FlyTo, Land, Node, ReturnToBase
from planner.problem import LandingProblem

# The brake's velocity follows a smoothstep to rest: peak deceleration 1.5 v / T over T, distance v T / 2,
# so the distance at peak deceleration a is 0.75 v^2 / a (a constant deceleration would need 0.5 v^2 / a).
BRAKE_DISTANCE_FACTOR = 0.75
# Brakes shorter than this (nearly at rest already) take this long, so the quintic stays well conditioned.
MIN_BRAKE_S = 0.2
# The brake is checked against the clearance at this spacing of time.
BRAKE_CHECK_SAMPLES = 64


@dataclass(frozen=True)
class VehicleState:
    position_m: np.ndarray  # (3,)
    velocity_mps: np.ndarray  # (3,)
    accel_mps2: np.ndarray  # (3,)

    @classmethod
    def at_rest(cls, position_m) -> "VehicleState":
        return cls(np.asarray(position_m, float), np.zeros(3), np.zeros(3))


# ---------------------------------------------------------------------------------------------
# Speed cap and braking


def braking_distance_m(speed_mps: float, accel_mps2: float, latency_s: float = 0.0) -> float:
    """Distance covered from `speed_mps` to rest by `BrakeSegment` at peak deceleration `accel_mps2`, after
    `latency_s` of reaction (the scan period plus the replanning time)."""
    return speed_mps * latency_s + BRAKE_DISTANCE_FACTOR * speed_mps ** 2 / accel_mps2


def safe_speed_mps(free_range_m: float, clearance_m: float, accel_mps2: float, latency_s: float = 0.0,
                   path_left_m: float | None = None) -> float:
    """The highest speed whose braking distance (`braking_distance_m`) fits in the range seen free ahead less
    the clearance: the vehicle never flies into space it has not seen free within its stopping distance.
    With `path_left_m` (what is left of the path) seen free all along, the room is the path's end instead,
    where the vehicle stops anyway (no clearance to keep from a goal)."""
    room = free_range_m - clearance_m
    if path_left_m is not None and free_range_m >= path_left_m - 1e-9:
        room = path_left_m
    if room <= 0.0:
        return 0.0
    k = BRAKE_DISTANCE_FACTOR / accel_mps2
    # k v^2 + latency v - room = 0
    return (-latency_s + math.sqrt(latency_s * latency_s + 4.0 * k * room)) / (2.0 * k)


@dataclass(frozen=True)
class BrakeSegment:
    """A quintic per axis from the vehicle's state to rest at `stop_m`: `coeffs[axis]` ascending in seconds
    from the segment's start (the layout of controller.trajectory's segments), zero velocity and
    acceleration at the end."""

    coeffs: np.ndarray  # (3, 6)
    duration_s: float
    stop_m: np.ndarray  # (3,)

    def sample(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity, acceleration at `t_s` after the start (at rest at the stop point after it)."""
        t = min(max(t_s, 0.0), self.duration_s)
        c = self.coeffs
        powers = t ** np.arange(6)
        pos = c @ powers
        vel = c[:, 1:] @ (np.arange(1, 6) * t ** np.arange(5))
        acc = c[:, 2:] @ (np.array([2.0, 6.0, 12.0, 20.0]) * t ** np.arange(4))
        return pos, vel, acc

    def positions_m(self, t_s: np.ndarray) -> np.ndarray:
        """Positions (k, 3) at times `t_s` (k,) after the start."""
        t = np.clip(np.asarray(t_s, float), 0.0, self.duration_s)
        return (t[:, None] ** np.arange(6)[None]) @ self.coeffs.T


def brake_to_rest(state: VehicleState, accel_mps2: float) -> BrakeSegment:
    """The brake from `state`: velocity a cubic in time from v0 (with the current acceleration a0) to rest,
    slowed until its deceleration stays within `accel_mps2`."""
    p0 = np.asarray(state.position_m, float)
    v0 = np.asarray(state.velocity_mps, float)
    a0 = np.asarray(state.accel_mps2, float)
    speed = float(np.linalg.norm(v0))
    T = max(MIN_BRAKE_S, 1.5 * speed / accel_mps2)
    for _ in range(40):
        # v(t) = v0 + a0 t + c2 t^2 + c3 t^3 with v(T) = a(T) = 0
        c2 = (-3.0 * v0 - 2.0 * a0 * T) / T ** 2
        c3 = (2.0 * v0 + a0 * T) / T ** 3
        t = np.linspace(0.0, T, BRAKE_CHECK_SAMPLES)
        acc = a0[None] + 2.0 * c2[None] * t[:, None] + 3.0 * c3[None] * t[:, None] ** 2
        # the current acceleration is what it is: only what the brake adds must stay in the limit
        if np.linalg.norm(acc[1:], axis=1).max() <= max(accel_mps2, float(np.linalg.norm(a0))) * 1.001:
            break
        T *= 1.1
    coeffs = np.stack([p0, v0, 0.5 * a0, c2 / 3.0, c3 / 4.0, np.zeros(3)], axis=1)
    stop = p0 + v0 * T + 0.5 * a0 * T ** 2 + c2 * T ** 3 / 3.0 + c3 * T ** 4 / 4.0
    return BrakeSegment(coeffs=coeffs, duration_s=float(T), stop_m=stop)


# ---------------------------------------------------------------------------------------------
# The live index


@njit(cache=True)
def _brushfire(feat, dist2, nx, ny, nz, new_cells, queue):
    """Mark `new_cells` occupied (distance 0 to themselves) and repair the nearest-occupied-cell transform
    `feat` and its squared distances `dist2` (cells) from them. Returns (cells newly occupied, cells whose
    nearest changed)."""
    nyx = ny * nx
    head, tail = 0, 0
    added = 0
    for j in range(new_cells.shape[0]):
        c = new_cells[j]
        if dist2[c] == 0:
            continue
        feat[c] = c
        dist2[c] = 0
        added += 1
        if tail == queue.shape[0]:
            grown = np.empty(2 * queue.shape[0], np.int64)
            grown[:tail] = queue[:tail]
            queue = grown
        queue[tail] = c
        tail += 1
    changed = added
    while head < tail:
        u = queue[head]
        head += 1
        f = feat[u]
        fz, fy, fx = f // nyx, (f // nx) % ny, f % nx
        uz, uy, ux = u // nyx, (u // nx) % ny, u % nx
        for z in range(max(uz - 1, 0), min(uz + 2, nz)):
            ddz = (z - fz) * (z - fz)
            for y in range(max(uy - 1, 0), min(uy + 2, ny)):
                ddy = ddz + (y - fy) * (y - fy)
                row = z * nyx + y * nx
                for x in range(max(ux - 1, 0), min(ux + 2, nx)):
                    v = row + x
                    d = ddy + (x - fx) * (x - fx)
                    if d < dist2[v]:  # a tie keeps the old nearest: same distance, nothing to spread
                        dist2[v] = d
                        feat[v] = f
                        changed += 1
                        if tail == queue.shape[0]:
                            grown = np.empty(2 * queue.shape[0], np.int64)
                            grown[:tail] = queue[:tail]
                            queue = grown
                        queue[tail] = v
                        tail += 1
    return added, changed


@njit(cache=True)
def _reset_near(cells, nx, ny, reach, step, dims, state, mask):
    """Forget the cached state and edges of lattice nodes within `reach` cells (Chebyshev) of `cells`."""
    mx, my, mz = dims[0], dims[1], dims[2]
    nyx = ny * nx
    reset = 0
    for j in range(cells.shape[0]):
        c = cells[j]
        z, y, x = c // nyx, (c // nx) % ny, c % nx
        k0x, k1x = max((x - reach + step - 1) // step, 0), min((x + reach) // step, mx - 1)
        k0y, k1y = max((y - reach + step - 1) // step, 0), min((y + reach) // step, my - 1)
        k0z, k1z = max((z - reach + step - 1) // step, 0), min((z + reach) // step, mz - 1)
        for kz in range(k0z, k1z + 1):
            for ky in range(k0y, k1y + 1):
                for kx in range(k0x, k1x + 1):
                    node = (kz * my + ky) * mx + kx
                    if state[node] != 0 or mask[node] != 0:
                        state[node] = 0
                        mask[node] = 0
                        reset += 1
    return reset


@njit(cache=True)
def _feature_distances2(feat, nx, ny):
    """Squared distance (cells) from each cell to its nearest occupied cell `feat`."""
    nyx = nx * ny
    out = np.empty(feat.size, np.int64)
    for c in range(feat.size):
        f = feat[c]
        dz = c // nyx - f // nyx
        dy = (c // nx) % ny - (f // nx) % ny
        dx = c % nx - f % nx
        out[c] = dz * dz + dy * dy + dx * dx
    return out


class LiveSpace:
    """A FlightSpace (its own copy of the occupancy) and its SpaceIndex, kept current as cells turn occupied."""

    def __init__(self, space: FlightSpace, config: PathConfig = PathConfig(), copy: bool = True):
        self.config = config
        # Its own occupancy (the index's arrays are views of it, repaired in place); `copy=False` only for a
        # space nobody else reads afterwards.
        self.space = (dataclasses.replace(space, occupied=np.array(space.occupied, dtype=bool, copy=True))
                      if copy else space)
        self.pending_free = np.zeros(0, np.int64)  # freed cells kept occupied until rebuild()
        self._queue = np.empty(4096, np.int64)
        self._index(SpaceIndex(self.space, config))

    def _index(self, index: SpaceIndex) -> None:
        self.index = index
        self._dist2 = None  # squared distances to the nearest occupied cell: made when a repair needs them

    def _distances2(self) -> np.ndarray:
        if self._dist2 is None:
            feat, _, _, prm = self.index.geo
            nz, ny, nx = self.index.shape
            self._dist2 = (_feature_distances2(feat, nx, ny) if prm[7] != 0.0
                           else np.full(feat.size, np.iinfo(np.int64).max, np.int64))
        return self._dist2

    @property
    def cell_m(self) -> float:
        return self.space.cell_m

    def add_occupied(self, cells: np.ndarray) -> int:
        """Cells (flat [iz, iy, ix] indices) turned occupied; returns how many were new. Repairs the transform
        and resets the lattices' caches within reach."""
        cells = np.ascontiguousarray(cells, dtype=np.int64).reshape(-1)
        if cells.size == 0:
            return 0
        feat, occ, _, prm = self.index.geo
        nz, ny, nx = self.index.shape
        added, _ = _brushfire(feat, self._distances2(), nx, ny, nz, cells, self._queue)
        if added:
            occ[cells] = 1
            prm[7] = 1.0
            self._reset_lattices(cells)
        return int(added)

    def _reset_lattices(self, cells: np.ndarray) -> None:
        """Forget the search lattices' cached nodes and edges within reach of new occupied `cells`."""
        nz, ny, nx = self.index.shape
        # A cached node or edge can change only when a new cell's cube comes within the inflation of it:
        # for an edge from a node, within a lattice edge (step sqrt 3 cells) plus the inflation plus half
        # a cube's diagonal of the node. Farther nodes keep stale (too large) clearances, which decide
        # only edges that pass farther than that from every new cell, so are still right.
        r_cells = (self.space.inflation_m + self.config.segment_tolerance_m) / self.space.cell_m
        for step, lattice in self.index._lattices.items():
            reach = int(math.ceil(r_cells + (step + 0.5) * math.sqrt(3.0) + 1e-9))
            _reset_near(cells, nx, ny, reach, step, lattice.dims, lattice.state, lattice.mask)

    def add_occupied_rebuilt(self, cells: np.ndarray) -> int:
        """As `add_occupied`, but the transform built afresh (cheaper than the brushfire's repair for a big
        structure, whose columns move the nearest obstacle of a large volume). The search lattices and their
        caches are kept but within reach of the new cells, as `add_occupied` keeps them: a fresh index would
        make the next searches check every node and edge again (most of a long detour's search time). With
        freed cells pending it is `rebuild()`, the caches reset near the new cells too."""
        cells = np.ascontiguousarray(cells, dtype=np.int64).reshape(-1)
        occ = self.space.occupied.reshape(-1)
        new = cells[~occ[cells]]
        if self.pending_free.size:
            occ[new] = True
            self.rebuild()
            if new.size:
                self._reset_lattices(new)
            return int(new.size)
        if new.size == 0:
            return 0
        occ[new] = True
        lattices = self.index._lattices
        self._index(SpaceIndex(self.space, self.config))
        self.index._lattices = lattices
        self._reset_lattices(new)
        return int(new.size)

    def note_freed(self, cells: np.ndarray) -> None:
        """Cells the map found free again: kept occupied (conservative) until `rebuild`."""
        self.pending_free = np.union1d(self.pending_free, np.asarray(cells, np.int64).reshape(-1))

    def rebuild(self) -> None:
        """A fresh transform with the freed cells cleared (it cannot be repaired in place for those). The search
        lattices keep their caches but within reach of the freed cells, by `add_occupied`'s argument turned
        round: an edge whose freedom a freed cell decided passes within the inflation of it, so both its ends
        are reset (a fresh lattice made every search after a rebuild, and indoors every pair searched again,
        check every node and edge again)."""
        freed = self.pending_free
        if freed.size:
            occ = self.space.occupied.reshape(-1)
            occ[freed] = False
            self.pending_free = np.zeros(0, np.int64)
        lattices = self.index._lattices
        self._index(SpaceIndex(self.space, self.config))
        self.index._lattices = lattices
        if freed.size:
            self._reset_lattices(freed)

    def cell_centres_m(self, cells: np.ndarray) -> np.ndarray:
        nz, ny, nx = self.index.shape
        cells = np.asarray(cells, np.int64)
        ijk = np.stack([cells % nx, cells // nx % ny, cells // (nx * ny)], axis=1)
        return self.index.origin + self.cell_m * ijk


# ---------------------------------------------------------------------------------------------
# Change detection


@dataclass(frozen=True)
class MapChange:
    """New occupied cells near the remaining trajectory."""

    threatened: bool
    first_sample: int  # index of the first sample within the clearance (-1: none)
    min_distance_m: float  # least distance between a sample and a new cell's cube (inf: none near)


@njit(cache=True)
def _cubes_near(samples, cells, half_cell, reach, threshold):
    """(first sample whose nearest cube lies within `threshold`, -1 if none; least cube distance over the
    samples with a cell centre within `reach`, inf if none). Distances as numpy's norm sums them."""
    reach2 = reach * reach
    first, least = -1, np.inf
    for i in range(samples.shape[0]):
        sx, sy, sz = samples[i, 0], samples[i, 1], samples[i, 2]
        near = False
        for j in range(cells.shape[0]):  # most samples have no cell within reach: cheap to rule out
            dx, dy, dz = sx - cells[j, 0], sy - cells[j, 1], sz - cells[j, 2]
            if dx * dx + dy * dy + dz * dz < reach2:
                near = True
                break
        if not near:
            continue
        cube = np.inf
        for j in range(cells.shape[0]):
            qx = max(abs(sx - cells[j, 0]) - half_cell, 0.0)
            qy = max(abs(sy - cells[j, 1]) - half_cell, 0.0)
            qz = max(abs(sz - cells[j, 2]) - half_cell, 0.0)
            cube = min(cube, math.sqrt(qx * qx + qy * qy + qz * qz))
        least = min(least, cube)
        if first < 0 and cube < threshold:
            first = i
    return first, least


def map_change_near(samples_m: np.ndarray, new_cells_m: np.ndarray, cell_m: float, clearance_m: float,
                    sample_spacing_m: float = 0.0) -> MapChange:
    """Did the map turn occupied a cell within `clearance_m` of the remaining trajectory (`samples_m` (m, 3) in
    flight order, at most `sample_spacing_m` apart)? Distances are to the cells' cubes (centre +- half a cell).
    Compiled (`_cubes_near`): at every scan that learns cells in flight, a k-d tree and numpy's pairwise
    cube distances cost 0.4 ms here, most of the Python side of a scan."""
    samples = np.ascontiguousarray(np.atleast_2d(np.asarray(samples_m, float)))
    cells = np.ascontiguousarray(np.atleast_2d(np.asarray(new_cells_m, float)))
    if len(samples) == 0 or cells.size == 0:
        return MapChange(False, -1, math.inf)
    # The nearest cell centre bounds the cube distance from below by half a cell diagonal: samples with no
    # centre within reach cannot be within the clearance.
    half_diag = 0.5 * math.sqrt(3.0) * cell_m
    reach = clearance_m + half_diag + 0.5 * sample_spacing_m
    first, least = _cubes_near(samples, cells, 0.5 * cell_m, reach, clearance_m + 0.5 * sample_spacing_m)
    return MapChange(first >= 0, int(first), float(least))


# ---------------------------------------------------------------------------------------------
# Leg replan


@dataclass(frozen=True)
class LegReplan:
    """The leg planned again: brake to rest, then `path_m` from the stop point to the goal (ok), or only the
    brake and a hover at its stop point (not ok, `reason` says why)."""

    ok: bool
    brake: BrakeSegment
    path_m: np.ndarray | None  # (k, 3) polyline from brake.stop_m to the goal
    length_m: float  # brake distance + path length (inf when not ok)
    planning_time_s: float
    reason: str = ""


def brake_clearance_m(live: LiveSpace, brake: BrakeSegment, unsynced_m: np.ndarray | None = None) -> float:
    """Least clearance (m) of the brake's samples on the live map, and to the cubes of `unsynced_m` (centres
    (k, 3) of occupied cells not yet in the live index: the brake is checked without repairing it first)."""
    pts = brake.positions_m(np.linspace(0.0, brake.duration_s, BRAKE_CHECK_SAMPLES))
    c = float(clearance_m(live.index, pts).min())
    if unsynced_m is not None and len(unsynced_m):
        cells = np.asarray(unsynced_m, float).reshape(-1, 3)
        gap = np.maximum(np.abs(pts[:, None, :] - cells[None]) - 0.5 * live.cell_m, 0.0)
        c = min(c, float(np.sqrt((gap * gap).sum(axis=2)).min()))
    return c


def replan_leg(live: LiveSpace, state: VehicleState, goal_m, accel_mps2: float, search: bool = True,
               brake_keep_m: float | None = None, unsynced_m: np.ndarray | None = None) -> LegReplan:
    """Plan the leg again from `state` to `goal_m` on the live map: brake to rest along the current motion,
    then the shortest free path from the stop point (`search` False: the brake only, `path_m` None and the
    length inf, for a caller that finds the path from the stop point itself: `leg_from_stop`). The brake
    must keep `brake_keep_m` from every obstacle (default the inflation: a caller whose trajectories keep
    less, as the mission's smoothed ones do, gives what they keep). `unsynced_m`: occupied cells (centres)
    not in the live index yet, which the brake is checked against too (`brake_clearance_m`)."""
    t0 = time.perf_counter()
    brake = brake_to_rest(state, accel_mps2)
    inflation = live.space.inflation_m
    keep = inflation if brake_keep_m is None else min(inflation, brake_keep_m)
    brake_length = float(np.linalg.norm(brake.stop_m - np.asarray(state.position_m, float)))
    # At rest there is nothing to brake: the vehicle is where it is, and the search starts from the nearest
    # point with the inflation's clearance (`escape_point`).
    if brake_length > 1e-3 and brake_clearance_m(live, brake, unsynced_m) < keep - live.config.segment_tolerance_m:
        return LegReplan(False, brake, None, math.inf, time.perf_counter() - t0,
                         "the brake to rest passes closer than the inflation to an obstacle")
    if not search:
        return LegReplan(True, brake, None, math.inf, time.perf_counter() - t0)
    return leg_from_stop(live, LegReplan(True, brake, None, math.inf, time.perf_counter() - t0), goal_m,
                         brake_length)


def leg_from_stop(live: LiveSpace, leg: LegReplan, goal_m, brake_length_m: float,
                  path_m: np.ndarray | None = None) -> LegReplan:
    """`leg` (a brake, no path yet) with the shortest free path from its stop point to `goal_m` on the live
    map as it is now, or with `path_m` when given (found from the stop point by a policy replan)."""
    t0 = time.perf_counter()
    brake = leg.brake
    if path_m is not None:
        length = brake_length_m + float(np.sum(np.linalg.norm(np.diff(path_m, axis=0), axis=1)))
        return dataclasses.replace(leg, path_m=path_m, length_m=length)
    start = escape_point(live, brake.stop_m)
    try:
        result = plan_from(live.index, start, np.asarray(goal_m, float)[None])
    except PathError as exc:
        return LegReplan(False, brake, None, math.inf, leg.planning_time_s + time.perf_counter() - t0, str(exc))
    path = result.paths_m[0]
    if path is None:
        return LegReplan(False, brake, None, math.inf, leg.planning_time_s + time.perf_counter() - t0,
                         result.reasons[0])
    path = from_point(brake.stop_m, path)
    length = brake_length_m + float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
    return LegReplan(True, brake, path, length, leg.planning_time_s + time.perf_counter() - t0)


def escape_point(live: LiveSpace, point_m, margin_m: float = 0.05, rounds: int = 6) -> np.ndarray:
    """A point near `point_m` with the inflation (and `margin_m`) of clearance on the live map, stepped away
    from the nearest obstacle along the clearance's gradient; `point_m` itself when it has that clearance
    already, or when no step finds the way out. A trajectory smoothed to keep less than the inflation (the
    mission's keep the vehicle's radius and its clearance) can leave the vehicle where no search may start."""
    p = np.asarray(point_m, float).copy()
    need = live.space.inflation_m + margin_m
    h = 0.25 * live.cell_m
    steps = np.vstack([np.eye(3) * h, -np.eye(3) * h])
    for _ in range(rounds):
        c = float(clearance_m(live.index, p[None])[0])
        if c >= need:
            return p
        around = clearance_m(live.index, p + steps)
        grad = (around[:3] - around[3:]) / (2.0 * h)
        norm = float(np.linalg.norm(grad))
        if norm < 1e-9:
            break
        p = p + grad / norm * (need - c + 0.5 * h)
    c = float(clearance_m(live.index, p[None])[0])
    return p if c >= need else np.asarray(point_m, float).copy()


def from_point(point_m, path_m: np.ndarray) -> np.ndarray:
    """`path_m` with `point_m` before it (a path planned from an escape point, flown from where it began)."""
    p = np.asarray(point_m, float)
    return path_m if np.linalg.norm(path_m[0] - p) < 1e-6 else np.vstack([p, path_m])


def fresh_replan_leg(space: FlightSpace, state: VehicleState, goal_m, accel_mps2: float,
                     config: PathConfig = PathConfig()) -> LegReplan:
    """The baseline: the same replan on an index built from scratch for the updated space."""
    t0 = time.perf_counter()
    result = replan_leg(LiveSpace(space, config, copy=False), state, goal_m, accel_mps2)
    return dataclasses.replace(result, planning_time_s=time.perf_counter() - t0)


# ---------------------------------------------------------------------------------------------
# Policy replan


@dataclass(frozen=True)
class BeliefProblem:
    """A LandingProblem over the sites still open, starting where the vehicle is (location 0)."""

    problem: LandingProblem
    sites: tuple[int, ...]  # original index of each site of `problem`


def belief_problem(problem: LandingProblem, sensed: dict[int, bool], start_fly_m: np.ndarray,
                   fly_cost: np.ndarray | None = None) -> BeliefProblem:
    """The problem from the current belief: `sensed` maps original site indices to their outcome (True good);
    `start_fly_m` (n,) is the cost from the vehicle's position to each site; `fly_cost` ((n+1, n+1), default
    the problem's) the updated costs between locations. Sites sensed bad are dropped (nothing they offer is
    left); a site sensed good but not landed at (remembered, with memory slots) stays as a certain site
    (p_good 1) whose sensing is its quick-sense cost, which is what flying back to it costs."""
    fly = np.asarray(problem.fly_cost if fly_cost is None else fly_cost, float)
    start = np.asarray(start_fly_m, float).reshape(-1)
    n = problem.n_sites
    if start.shape != (n,) or fly.shape != (n + 1, n + 1):
        raise ValueError(f"start_fly_m must be ({n},) and fly_cost ({n + 1}, {n + 1}), got {start.shape}, {fly.shape}")
    keep = tuple(i for i in range(n) if sensed.get(i, None) is not False)
    if not keep:
        raise ValueError("every site is sensed bad: nothing to plan but the return to base")
    idx = np.array(keep)
    good = np.array([sensed.get(i) is True for i in keep])
    sub_fly = np.zeros((len(keep) + 1, len(keep) + 1))
    sub_fly[0, 1:] = start[idx]
    sub_fly[1:, 1:] = fly[np.ix_(idx + 1, idx + 1)]
    # Location 0 is where the vehicle is now; nothing flies back to it, so its column holds the way home.
    sub_fly[1:, 0] = fly[idx + 1, 0]
    sub = LandingProblem.from_matrix(
        names=[problem.names[i] for i in keep],
        p_good=np.where(good, 1.0, problem.p_good[idx]),
        sense_cost=np.where(good, problem.quicksense_cost[idx], problem.sense_cost[idx]),
        land_cost=problem.land_cost[idx],
        land2goal_cost=problem.land2goal_cost[idx],
        quicksense_cost=problem.quicksense_cost[idx],
        # the way home is priced as before, changed by what the updated map changed its flight by
        return2base_cost=problem.return2base_cost[idx] - problem.fly_cost[idx + 1, 0] + fly[idx + 1, 0],
        fly_cost=sub_fly,
        source="belief",
    )
    return BeliefProblem(sub, keep)


def remap_policy(node: Node, sites: tuple[int, ...]) -> Node:
    """A policy over a BeliefProblem's sites, in the original problem's site indices."""
    if isinstance(node, FlyTo):
        return FlyTo(sites[node.site], remap_policy(node.if_good, sites), remap_policy(node.if_bad, sites))
    if isinstance(node, Land):
        return Land(sites[node.site])
    return ReturnToBase()


@dataclass(frozen=True)
class PolicyReplan:
    policy: Node  # in the original problem's site indices
    expected_cost: float
    belief: BeliefProblem
    paths: PathSet | None  # the updated paths between the locations, when `replan_fly_costs` made them
    start_paths_m: tuple[np.ndarray | None, ...]
    paths_s: float  # all of the fly costs
    ppcp_s: float
    pairs_s: float = 0.0  # of which the pairs between locations (the rest: paths from the vehicle)
    unsure: frozenset = frozenset()  # pairs known blocked whose length is only bounded (not searched)


def polyline_samples(poly: np.ndarray, spacing_m: float) -> np.ndarray:
    """Points along a polyline (m, d) at most `spacing_m` apart, its vertices included."""
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(poly, axis=0), axis=1))])
    s = np.union1d(np.arange(0.0, cum[-1], spacing_m), cum)
    return np.column_stack([np.interp(s, cum, poly[:, i]) for i in range(poly.shape[1])])


def pairs_near(points_m: np.ndarray, paths: PathSet, cell_m: float, inflation_m: float,
               new_cells_m: np.ndarray) -> set[tuple[int, int]]:
    """The pairs (a < b) whose path in `paths` comes within `inflation_m` of a new occupied cell's cube."""
    cells = np.atleast_2d(np.asarray(new_cells_m, float))
    if not cells.size:
        return set()
    tree = cKDTree(cells)
    reach = inflation_m + 0.5 * math.sqrt(3.0) * cell_m + 0.25 * cell_m
    near = set()
    for (a, b), poly in paths._paths.items():
        samples = polyline_samples(poly, 0.5 * cell_m)
        d, _ = tree.query(samples, distance_upper_bound=reach)
        if np.isfinite(d).any() and map_change_near(samples, cells, cell_m, inflation_m, 0.5 * cell_m).threatened:
            near.add((a, b))
    return near


def replan_fly_costs(live: LiveSpace, points_m: np.ndarray, old: PathSet,
                     new_cells_m: np.ndarray, redo: set[tuple[int, int]] | None = None) -> tuple[PathSet, int]:
    """Path lengths between the locations on the updated map: the pairs whose old path comes within the
    inflation of a new occupied cell are searched again (or the pairs `redo` when given), the others keep
    their path (obstacles were only added, so it is still the shortest). Returns the new PathSet and how
    many pairs were searched."""
    k = len(points_m)
    lengths = old.lengths_m.copy()
    paths = dict(old._paths)
    if redo is None:
        redo = pairs_near(points_m, old, live.cell_m, live.space.inflation_m, new_cells_m)
    redo = sorted(redo)
    # One search per source reaches all its targets: cover the pairs with few sources (greedy vertex cover).
    # (Repairing only the blocked stretch of each path was measured too: no faster here, and up to 13 %
    # longer.)
    todo = set(redo)
    while todo:
        count: dict[int, int] = {}
        for a, b in todo:
            count[a] = count.get(a, 0) + 1
            count[b] = count.get(b, 0) + 1
        src = max(sorted(count), key=count.get)
        targets = sorted({b if a == src else a for a, b in todo if src in (a, b)})
        res = plan_from(live.index, points_m[src], points_m[targets])
        for t, p in zip(targets, res.paths_m):
            if p is None:
                raise PathError(f"no free path between point {src} and point {t} on the updated map")
            a, b = (src, t) if src < t else (t, src)
            paths[(a, b)] = p if src < t else p[::-1].copy()
            lengths[a, b] = lengths[b, a] = float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))
            todo.discard((a, b))
    return PathSet(points_m=np.asarray(points_m, float).copy(), lengths_m=lengths,
                   stats={"pairs_searched": len(redo), "pairs": k * (k - 1) // 2}, _paths=paths), len(redo)


# A policy replan bounds at most this many blocked pairs instead of searching them (2^k PPCP solves).
MAX_BOUNDED_PAIRS = 3


def _corner_policies(problem, sensed, start_fly, base_fly, pairs, lo, hi, fly_scale, memory_slots):
    """PPCP's policy at every corner of the box of fly costs [lo, hi] of `pairs` (the other costs as in
    `base_fly`, priced on `lo`); None as soon as two corners disagree, else (policy, expected cost at lo,
    belief problem at lo)."""
    import itertools

    from planner.policy import policy_to_dict
    from planner.ppcp import solve_ppcp

    first = None
    for corner in itertools.product((0, 1), repeat=len(pairs)):
        fly = base_fly.copy()
        for (a, b), up, l0, l1 in zip(pairs, corner, lo, hi):
            fly[a, b] = fly[b, a] = base_fly[a, b] + fly_scale * ((l1 if up else l0) - l0)
        belief = belief_problem(problem, sensed, start_fly, fly)
        plan = solve_ppcp(belief.problem, memory_slots=memory_slots)
        policy = remap_policy(plan.policy, belief.sites)
        if first is None:
            first = (policy, float(plan.expected_cost), belief, policy_to_dict(policy))
        elif policy_to_dict(policy) != first[3]:
            return None
    return first[:3]


def replan_policy(problem: LandingProblem, sensed: dict[int, bool], live: LiveSpace, position_m,
                  site_points_m: np.ndarray, paths: PathSet, new_cells_m: np.ndarray, memory_slots: int = 0,
                  fly_scale: float = 1.0, unsure: frozenset = frozenset(), bounded: bool = False,
                  path_premium_m=None) -> PolicyReplan:
    """Fly costs on the updated map and PPCP from the current belief (after `live.rebuild()` and with every
    pair searched again when the map freed cells: `LiveSpace.note_freed`). `site_points_m` (n + 1, 3) are the
    locations (base first) whose `paths` were planned on the map before the change and priced in
    `problem.fly_cost`; a path the change lengthened costs `fly_scale` per metre it gained, a path from the
    vehicle `fly_scale` per metre (the mission prices trajectories; this is the planner's share).

    `unsure`: pairs whose path in `paths` is known blocked but was not searched again (a bounded replan
    before): searched (or bounded) as the pairs the new cells come near. `bounded`: the blocked pairs
    between open locations are first bounded instead of searched: at least their old length (adding
    obstacles never shortens a path), at most the way through the vehicle (its paths to both ends, found
    anyway). When PPCP gives the same policy at every corner of that box of costs, the policy is that one
    (each policy's expected cost is linear in the fly costs, so where one is best is convex) and the pairs
    stay `unsure` (`PolicyReplan.unsure`), priced at their old length; otherwise they are searched. Pairs with
    a site sensed bad are never searched: nothing flies them again.

    `path_premium_m(polyline) -> metres`: what a path costs on top of its length for PPCP (the mission: the
    stretch of it not seen free, once the prior map has been found wrong), priced at `fly_scale` on the
    paths from the vehicle and between the open locations. Only the policy is chosen with it (and
    `expected_cost` is PPCP's with it): the paths, their lengths and the problem the replan returns
    (`belief`, what the mission's model cost prices the policy on) are without it."""
    from planner.ppcp import solve_ppcp

    t0 = time.perf_counter()
    n = problem.n_sites
    open_sites = [i for i in range(n) if sensed.get(i, None) is not False]
    still_unsure: set[tuple[int, int]] = set()
    if live.pending_free.size:
        # Something was torn down: paths may get shorter anywhere, so a fresh index and every pair again.
        live.rebuild()
        updated = plan_all_pairs(live.index, site_points_m)
        redo: set[tuple[int, int]] = set()
    else:
        redo = pairs_near(site_points_m, paths, live.cell_m, live.space.inflation_m, new_cells_m) | set(unsure)
        open_points = {0} | {i + 1 for i in open_sites}
        dropped = {p for p in redo if not (p[0] in open_points and p[1] in open_points)}
        still_unsure |= dropped
        redo -= dropped
        updated = None
    t_pairs = time.perf_counter()
    start = plan_from(live.index, position_m, site_points_m[[i + 1 for i in open_sites]])
    start_fly = np.full(n, 1e12)  # sites dropped from the belief never use theirs
    plain_start = start_fly.copy()
    for i, length, poly in zip(open_sites, start.lengths_m, start.paths_m):
        if not math.isfinite(length):
            raise PathError(f"no free path from the vehicle to site {problem.names[i]!r} on the updated map")
        plain_start[i] = fly_scale * length
        start_fly[i] = fly_scale * (length + (0.0 if path_premium_m is None else path_premium_m(poly)))
    open_points = [0] + [i + 1 for i in open_sites]
    t_start = time.perf_counter()
    result = None
    if updated is None and bounded and 0 < len(redo) <= MAX_BOUNDED_PAIRS:
        from_vehicle = {i + 1: length for i, length in zip(open_sites, start.lengths_m)}
        if any(0 in p for p in redo):
            home = plan_from(live.index, position_m, site_points_m[[0]]).lengths_m[0]
            from_vehicle[0] = home
        pairs = sorted(redo)
        lo = [float(paths.lengths_m[a, b]) for a, b in pairs]
        hi = [max(l0, from_vehicle.get(a, math.inf) + from_vehicle.get(b, math.inf)) for (a, b), l0 in zip(pairs, lo)]
        if all(math.isfinite(h) for h in hi):
            base_fly = np.array(problem.fly_cost, float) + _premiums(paths, open_points, path_premium_m, fly_scale)
            result = _corner_policies(problem, sensed, start_fly, base_fly, pairs, lo, hi, fly_scale, memory_slots)
        if result is not None:
            still_unsure |= redo
            k = len(site_points_m)
            updated = PathSet(points_m=np.asarray(site_points_m, float).copy(), lengths_m=paths.lengths_m.copy(),
                              stats={"pairs_searched": 0, "pairs_bounded": len(pairs), "pairs": k * (k - 1) // 2},
                              _paths=dict(paths._paths))
    if updated is None:
        updated, _ = replan_fly_costs(live, site_points_m, paths, new_cells_m, redo=redo)
    t_searched = time.perf_counter()
    # The mission's costs stay where the paths did not change; a changed path changes its cost by the
    # length it gained, priced at fly_scale (the site-to-base column too: the way home).
    fly = np.array(problem.fly_cost, float)
    fly[1:, :] += fly_scale * (updated.lengths_m[1:, :] - paths.lengths_m[1:, :])
    t1 = time.perf_counter()
    if result is not None:
        policy, expected, belief = result
    else:
        belief = belief_problem(problem, sensed, start_fly, fly + _premiums(updated, open_points, path_premium_m,
                                                                             fly_scale))
        plan = solve_ppcp(belief.problem, memory_slots=memory_slots)
        policy, expected = remap_policy(plan.policy, belief.sites), float(plan.expected_cost)
    if path_premium_m is not None:
        belief = belief_problem(problem, sensed, plain_start, fly)
    t2 = time.perf_counter()
    paths_s = (t_pairs - t0) + (t_start - t_pairs) + (t_searched - t_start if result is None else 0.0)
    return PolicyReplan(policy, expected, belief, updated, start.paths_m, paths_s, t2 - t1 + (
        t_searched - t_start if result is not None else 0.0), t_pairs - t0 + (t_searched - t_start if result is None else 0.0),
        frozenset(still_unsure))


def _premiums(paths: PathSet, points: list[int], path_premium_m, fly_scale: float) -> np.ndarray:
    """(k, k) fly-cost premiums of the paths between these locations (zeros without `path_premium_m`)."""
    k = len(paths.points_m)
    out = np.zeros((k, k))
    if path_premium_m is None:
        return out
    keep = set(points)
    for (a, b), poly in paths._paths.items():
        if a in keep and b in keep:
            out[a, b] = out[b, a] = fly_scale * path_premium_m(poly)
    return out


def warm_up() -> None:
    """Load (or compile) the replanner's kernels once."""
    occupied = np.zeros((6, 14, 14), dtype=bool)
    occupied[0] = True
    occupied[:, 3:12, 7] = True  # a wall, so the search lattices are built and used
    space = FlightSpace(occupied, (0.0, 0.0, 0.0), 1.0, np.full((14, 14), 1.0), 4.0, 0.6)
    live = LiveSpace(space)
    plan_all_pairs(live.index, [[2.0, 6.0, 2.0], [11.0, 7.0, 2.0]])
    live.add_occupied(np.array([(2 * 14 + 12) * 14 + 9, (3 * 14 + 12) * 14 + 9]))
    replan_leg(live, VehicleState(np.array([2.0, 2.0, 2.0]), np.array([1.0, 1.0, 0.0]), np.zeros(3)),
               [11.0, 11.0, 2.0], 3.0)
    map_change_near(np.array([[2.0, 2.0, 2.0], [4.0, 2.0, 2.0]]), np.array([[3.0, 3.0, 2.0]]), 1.0, 1.0, 0.25)
