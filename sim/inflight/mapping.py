"""The mission's in-flight map and replanning state (issue 29; docs/mapping.md, CONTRACTS.md section 11).

While a leg is flown, both in-flight scanners (perception/flight_scan.py) scan at `[flight_lidar]
rate_hz`; every scan goes into the occupancy map (perception/occupancy.py), which starts from the
prior map. Cells the map turns occupied that no prior structure explains go into the live planner
index (planner/replan.py); when one comes within the clearance of the rest of the leg's trajectory
the executive brakes, flies the leg again on the updated map and plans the policy again from the
current belief. This module holds that state; sim/mission/executive.py flies what it decides.

With a correct prior map nothing here changes a flight: the scanners have their own generators,
cells a mapped structure explains are no change, and so no replan happens (checked on every
regression scenario, docs/mapping.md).
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np

from controller.trajectory import ReferenceTable, _sample_segments, table_positions
from perception.flight_scan import FlightScanner
from perception.occupancy import OccupancyMap
from scipy.spatial import cKDTree

from planner.paths import PathError, clearance_m, floor_m, plan_from
from planner.policy import FlyTo, Land, Node, policy_to_dict
from planner.replan import (LegReplan, LiveSpace, VehicleState, escape_point, from_point, leg_from_stop,
                            map_change_near, polyline_samples, replan_leg, replan_policy, safe_speed_mps)
from sim.inflight.approach import least_signed_distance_m, structure_params
from sim.inflight.scan_hook import ScanHook
from sim.world.geometry import Structure
from sim.world.scenario import Scenario, flight_lidar_config

# The rest of the leg is sampled at this time step for change detection, then refined to this spacing.
TRAJECTORY_SAMPLE_S = 0.1
CHANGE_SPACING_M = 0.25
# A learned cell whose cube reaches within this of a prior structure (or the ceiling) is that structure,
# seen in part of a cell the prior's conservative cells left free: no change. Half a cube's diagonal, plus
# the lidar's range noise and grazing returns.
EXPLAINED_SLACK_M = 0.1
# More learned cells than this at once: the live index is built afresh (about 25 ms on these grids), not
# repaired (a brushfire from 10-160 cells of a tall new wall took 30-170 ms here: its columns move the
# nearest obstacle of a large volume).
REBUILD_ABOVE_CELLS = 8
# The learned cubes nearest a point (by centre) among which its nearest cube is (equal cubes: a few suffice).
NEAREST_CUBES = 8
# A return this close to an unmapped structure's surface is a ray hitting it (range noise is cm).
HIT_TOLERANCE_M = 0.15
# The vertical scanner looks at the reference this far ahead (where the path goes next).
LOOK_AHEAD_S = 1.0
# A learned cell whose cube reaches this close to the terrain stands on the ground: the rover drives round it.
STANDING_M = 2.0
# Once the flight has found the prior map wrong, a metre of a path not seen free (no flight ray crossed its cell)
# costs this much more for the policy replan: the prior's free space there is no longer trusted (as by the speed
# cap), and a path round the end of a structure seen only as far as the lidars reach may find more of it.
UNSEEN_PREMIUM = 0.5
# The speed cap's tube: a learned cell cuts the range seen free along the path when its cube comes within the
# trajectories' clearance less this (they keep it to within the tracking of their smoothing).
CAP_TUBE_SLACK_M = 0.05


def _box_around(structure: Structure, margin_m: float) -> list[float]:
    """An axis-aligned box (min xyz, max xyz) holding the structure and `margin_m` around it."""
    r = math.hypot(*structure.half_xy_m) + margin_m
    x, y = structure.center_xy_m
    return [x - r, y - r, structure.bottom_z_m - margin_m, x + r, y + r, structure.top_z_m + margin_m]


class LegThreat(Exception):
    """Raised inside the control loop: the map changed within the clearance of the rest of the leg, or
    (`cap`) the reference is too fast to brake inside the range seen free along it."""

    def __init__(self, cap: bool = False):
        super().__init__("speed cap" if cap else "map changed near the leg")
        self.cap = cap


class PolicyChanged(Exception):
    """The policy planned again at a replan goes to another site first: the leg in flight is given up."""

    def __init__(self, policy: Node):
        super().__init__("policy replanned")
        self.policy = policy


class BrakeReference:
    """A `planner.replan.BrakeSegment` as a flight reference (one quintic segment, yaw held), followed
    inside the compiled loop through its table."""

    def __init__(self, brake, yaw_rad: float, start_time_s: float) -> None:
        coeffs = np.zeros((1, 4, 6))
        coeffs[0, :3] = brake.coeffs
        coeffs[0, 3, 0] = yaw_rad
        self._starts, self._durations, self._coeffs = [start_time_s], [brake.duration_s], coeffs
        self.end_time_s = start_time_s + brake.duration_s
        self.stop_m = np.asarray(brake.stop_m, float)

    def sample(self, t_s: float):
        return _sample_segments(self._starts, self._durations, self._coeffs, t_s)

    @property
    def table(self) -> ReferenceTable:
        return ReferenceTable.segments(self._starts, self._durations, self._coeffs)


@dataclass
class UnmappedStructure:
    """A structure the prior map lacks: when a flight scan first hit it and the closest approach."""

    structure: Structure
    first_seen_s: float | None = None
    min_clearance_m: float = math.inf

    def to_dict(self) -> dict:
        return {"name": self.structure.name, "first_seen_s": self.first_seen_s,
                "min_clearance_m": None if math.isinf(self.min_clearance_m) else float(self.min_clearance_m)}


@dataclass(frozen=True)
class ReplanRecord:
    """One replan, as the `replan` event (CONTRACTS.md section 11) gives it."""

    t_s: float
    scope: str  # "leg" | "policy"
    old_length_m: float
    new_length_m: float
    planning_time_s: float
    policy: dict | None = None
    ok: bool = True
    reason: str = ""
    # a policy replan: {site name: [planned land2goal, as priced now (None: the rover cannot reach it)]} for
    # the sites whose drive to the goal what the flight learned changed
    land2goal: dict | None = None


@dataclass
class _Leg:
    goal_index: int  # the leg's end on the planner's grid: `paths.points_m[goal_index]`
    samples_t_s: np.ndarray
    samples_m: np.ndarray
    length_m: float


class FlightMapping:
    """In-flight map, live planner index and the replans of one mission.

    `routes` is the mission's `RouteTable` (its `space` and `paths`), `bounding_radius_m` the airframe's
    bounding sphere about its centre (the clearance to the unmapped structures is measured with it:
    never more than the airframe's true clearance)."""

    def __init__(self, scenario: Scenario, world, routes, bounding_radius_m: float, keep_m: float) -> None:
        space = routes.space
        self.scenario = scenario
        self.keep_m = keep_m  # the trajectories' clearance: the vehicle's centre from any structure (m)
        self.live = LiveSpace(space)
        shape = space.occupied.shape
        self.omap = OccupancyMap(space.origin_m, space.cell_m, shape, routes.column_ground_m(),
                                 prior_occupied=space.occupied)
        self._prior_occupied = np.array(space.occupied, bool, copy=True)
        self._learned: np.ndarray | None = None
        self.last_new_cells_m: np.ndarray | None = None  # cells the last scan added to the live map
        self._unsynced: list[np.ndarray] = []  # learned cells not yet in the live index
        self.scanner = FlightScanner(world.model, flight_lidar_config(scenario))
        self.prior_map = routes.prior_map
        self.paths = routes.paths  # between the cruise-floor entries; kept current by the policy replans
        self.entries_m = routes.paths.points_m
        self.new_cells_m: list[np.ndarray] = []  # cells learned since `paths` were planned
        self._unsure_pairs: frozenset = frozenset()  # pairs of `paths` known blocked, only bounded since
        self.learned_m: list[np.ndarray] = []  # every cell learned in flight that no prior structure explains
        self.bounding_radius_m = bounding_radius_m
        prior_names = {cfg.name for cfg in scenario.structures if cfg.in_prior}
        self.unmapped = [UnmappedStructure(s) for s in world.geometry.structures if s.name not in prior_names]
        self._unmapped_params = [structure_params(u.structure) for u in self.unmapped]
        self.records: list[ReplanRecord] = []
        self.last_belief = None  # (BeliefProblem, policy in the original site indices) of the last policy replan
        self._leg: _Leg | None = None
        self._explain_within_m = 0.5 * math.sqrt(3.0) * space.cell_m + EXPLAINED_SLACK_M
        self._explained = self._explained_cells()
        # Columns holding a cell a prior structure explains: a learned cell above one (the extrusion fills a
        # hit cell's column to the top, over a prior structure too) is no sign the prior is wrong.
        self._explained_columns = self._explained.reshape(shape).any(axis=0).reshape(-1)
        self._learned_at = -1  # the hook's change count the learned cells were taken at
        self.hook: ScanHook | None = None  # the scans inside the compiled loop (`attach`)

    def attach(self, flight, world, on_python) -> ScanHook:
        """The compiled scans and map updates of `flight` (sim/inflight/scan_hook.py); `on_python(hook)` is
        called when a scan needs Python (it calls `after_scan`)."""
        space = self.live.space
        cfg = self.scanner.config
        boxes = [_box_around(u.structure, HIT_TOLERANCE_M) for u in self.unmapped]
        # The speed cap along the path as seen free: braking to rest must fit in the range seen free along
        # the reference less what the trajectories keep from any structure (the vehicle's radius and the
        # clearance); a learned cell cuts that range when its cube comes within a little less than that of
        # the reference (the replanned trajectories keep that much from the learned cubes, not the planner's
        # inflation: with the inflation the cap stopped the vehicle beside a wall it was flying round). The
        # prior's structures (and the cells their returns mark) are trusted: the trajectories keep their
        # clearance from them exactly.
        trusted = self._explained | self._prior_occupied.reshape(-1)
        keep = self.keep_m
        cap = (keep, keep - CAP_TUBE_SLACK_M, self.scenario.mission.max_accel_mps2, cfg.max_range_m)
        self.hook = ScanHook(self.scanner.lidars, self.omap, space.floor_m, self.live.config.floor_tolerance_m,
                             self.prior_map.ceiling_m, self._explain_within_m, cfg.period_s, LOOK_AHEAD_S, flight,
                             world, np.array(boxes).reshape(-1, 6), self._explained, on_python, trusted=trusted,
                             cap=cap)
        return self.hook

    def _explained_cells(self) -> np.ndarray:
        """bool per cell (flat): its centre within `_explain_within_m` of a prior structure or the ceiling.
        Only the cells in each structure's box (grown by that) are measured."""
        space = self.live.space
        nz, ny, nx = space.occupied.shape
        o, c, r = np.asarray(space.origin_m, float), space.cell_m, self._explain_within_m
        out = np.zeros((nz, ny, nx), bool)
        for st in self.prior_map.structures:
            reach = math.hypot(*st.half_xy_m) + r
            lo = np.array([st.center_xy_m[0] - reach, st.center_xy_m[1] - reach, st.bottom_z_m - r])
            hi = np.array([st.center_xy_m[0] + reach, st.center_xy_m[1] + reach, st.top_z_m + r])
            i0 = np.clip(np.floor((lo - o) / c).astype(int), 0, [nx - 1, ny - 1, nz - 1])
            i1 = np.clip(np.ceil((hi - o) / c).astype(int), 0, [nx - 1, ny - 1, nz - 1])
            iz, iy, ix = np.meshgrid(np.arange(i0[2], i1[2] + 1), np.arange(i0[1], i1[1] + 1),
                                     np.arange(i0[0], i1[0] + 1), indexing="ij")
            centres = o + c * np.stack([ix.ravel(), iy.ravel(), iz.ravel()], axis=1)
            near = st.signed_distance_m(centres) <= r
            out[iz.ravel()[near], iy.ravel()[near], ix.ravel()[near]] = True
        if self.prior_map.ceiling_m is not None:
            z = o[2] + c * np.arange(nz)
            out[self.prior_map.ceiling_m - z <= r] = True
        return out.reshape(-1)

    @property
    def scans(self) -> int:
        return 0 if self.hook is None else self.hook.scans

    # ------------------------------------------------------------ counts for the summary
    @property
    def replans(self) -> int:
        return sum(r.scope == "leg" for r in self.records)

    @property
    def policy_replans(self) -> int:
        return sum(r.scope == "policy" for r in self.records)

    @property
    def max_replan_time_s(self) -> float:
        return max((r.planning_time_s for r in self.records), default=0.0)

    def learned_cells_m(self) -> np.ndarray:
        """Centres of the cells the flight found occupied that the prior map did not have (for the video)."""
        changes = -1 if self.hook is None else self.hook.total_changes
        if self._learned is None or changes != self._learned_at:  # recomputed only after a scan changed the map
            self._learned_at = changes
            new = np.flatnonzero((self.omap.occupied() & ~self._prior_occupied).ravel())
            self._learned = self.omap.cell_centres_m(new)
            self._learned_obstacles = self.omap.cell_centres_m(new[~self._explained[new]])
        return self._learned

    def learned_obstacles_m(self) -> np.ndarray:
        """Centres of the learned cells no prior structure explains: what the live index plans around."""
        self.learned_cells_m()
        return self._learned_obstacles

    def ground_with_learned(self, grid):
        """The rover's ground grid (`planner.ground.GroundGrid`) with the footprints of the learned cells no
        prior structure explains that stand on the ground (their cube reaches within STANDING_M of the
        terrain: the new structures, extruded down their columns), or `grid` itself when there are none (a
        correct prior: the drive is planned as before). Conservative: a ground cell is blocked when its own
        square overlaps a learned cell's footprint."""
        from planner.ground import GroundGrid

        cells = self.learned_obstacles_m()
        if len(cells) == 0:
            return grid
        half = 0.5 * self.live.cell_m
        ground = self.prior_map.terrain.heights_at(cells[:, :2])
        cells = cells[cells[:, 2] - half <= ground + STANDING_M]
        if len(cells) == 0:
            return grid
        ny, nx = grid.blocked.shape
        reach = half + 0.5 * grid.cell_m
        lo = np.ceil((cells[:, :2] - reach - np.asarray(grid.origin_xy_m)) / grid.cell_m - 1e-9).astype(int)
        hi = np.floor((cells[:, :2] + reach - np.asarray(grid.origin_xy_m)) / grid.cell_m + 1e-9).astype(int)
        blocked = grid.blocked.copy()
        for (x0, y0), (x1, y1) in zip(np.clip(lo, 0, [nx - 1, ny - 1]), np.clip(hi, 0, [nx - 1, ny - 1])):
            blocked[y0:y1 + 1, x0:x1 + 1] = True
        if np.array_equal(blocked, grid.blocked):
            return grid
        return GroundGrid(blocked, grid.heights_m, grid.origin_xy_m, grid.cell_m)

    # ------------------------------------------------------------ the leg in flight
    def start_leg(self, reference, goal_index: int, t_s: float) -> bool:
        """A leg (or what is left of it, after a replan) starts to be flown along `reference`. True when a cell
        learned earlier in the flight lies within the clearance of it (a leg planned on the prior map, from a
        site to another, through a structure seen since): to be replanned, in the cruise."""
        times = np.append(np.arange(t_s, reference.end_time_s, TRAJECTORY_SAMPLE_S), reference.end_time_s)
        pts = table_positions(reference.table, times)
        length = float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))
        self._leg = _Leg(goal_index, times, pts, length)
        if self.hook is not None:
            self.hook.start(t_s, times, pts)
        if not self.learned_m:
            return False
        samples = polyline_samples(pts, CHANGE_SPACING_M) if len(pts) > 1 else pts
        return map_change_near(samples, np.vstack(self.learned_m), self.live.cell_m, self.live.space.inflation_m,
                               CHANGE_SPACING_M).threatened

    def end_leg(self) -> None:
        self._leg = None
        if self.hook is not None:
            self.hook.stop()

    def remaining_length_m(self, t_s: float) -> float:
        leg = self._leg
        if leg is None:
            return 0.0
        ahead = leg.samples_m[leg.samples_t_s >= t_s]
        return float(np.sum(np.linalg.norm(np.diff(ahead, axis=0), axis=1))) if len(ahead) > 1 else 0.0

    def after_scan(self, hook: ScanHook) -> bool:
        """What the hook's last scan found, in Python: an unmapped structure's first return, the cells it
        turned occupied or free; True when a learned cell threatens the rest of the leg."""
        t_s = hook.last_scan_s
        self.last_new_cells_m = None
        if self.unmapped:
            ends = hook.candidate_ends_m()
            for i, (u, params) in enumerate(zip(self.unmapped, self._unmapped_params)):
                if u.first_seen_s is None and least_signed_distance_m(ends, params) < HIT_TOLERANCE_M:
                    u.first_seen_s = float(t_s)
                    hook.mark_seen(i)
        return self._map_changed(t_s, hook.newly_occupied(), hook.take_freed())

    def _map_changed(self, t_s: float, newly_occupied: np.ndarray, newly_freed: np.ndarray) -> bool:
        self.last_new_cells_m = None
        if newly_freed.size or newly_occupied.size:
            self._learned = None
        if newly_freed.size:
            self.live.note_freed(newly_freed)
        threatened = False
        cells = self._unexplained(newly_occupied)
        if cells.size and self.hook is not None and not self.hook.cap_on and self._contradicts_prior(cells):
            # The prior map is wrong somewhere: from now on only what the flight saw free is free for the
            # speed cap. (Until then the prior is trusted: with a correct prior nothing changes.)
            self.hook.trust_prior(False)
        if cells.size:
            # The live index is repaired only when a replan needs it (`_sync`): one brushfire from every
            # cell learned since costs a fraction of one per scan (a tall new block adds columns at each).
            self._unsynced.append(cells)
            new_m = self.live.cell_centres_m(cells)
            self.last_new_cells_m = new_m
            self.new_cells_m.append(new_m)
            self.learned_m.append(new_m)
            leg = self._leg
            if leg is not None:
                ahead = leg.samples_m[leg.samples_t_s >= t_s - TRAJECTORY_SAMPLE_S]
                if len(ahead) >= 1:
                    samples = polyline_samples(ahead, CHANGE_SPACING_M) if len(ahead) > 1 else ahead
                    threatened = map_change_near(samples, new_m, self.live.cell_m, self.live.space.inflation_m,
                                                 CHANGE_SPACING_M).threatened
        return threatened

    def _contradicts_prior(self, cells: np.ndarray) -> bool:
        """Some of these unexplained cells stand in a column no prior structure explains (cells over a prior
        structure's top are the extrusion's, of a structure the prior has: found by a 40 m wall on the prior
        map, whose top's returns extruded cells above it and turned the cap on with a correct prior)."""
        ny_nx = self._explained_columns.size
        return bool((~self._explained_columns[np.asarray(cells, np.int64) % ny_nx]).any())

    def _unexplained(self, cells: np.ndarray) -> np.ndarray:
        """The cells no prior structure (nor the ceiling) explains."""
        cells = np.asarray(cells, np.int64)
        return cells[~self._explained[cells]]

    def track(self, positions_m: np.ndarray) -> None:
        """Closest approach of the airframe (its bounding sphere) to each unmapped structure, per tick."""
        if not self.unmapped or len(positions_m) == 0:
            return
        pts = np.ascontiguousarray(positions_m, dtype=np.float64).reshape(-1, 3)
        # Compiled, a batch's exact distance costs less than bounding it first with numpy.
        for u, params in zip(self.unmapped, self._unmapped_params):
            d = least_signed_distance_m(pts, params) - self.bounding_radius_m
            if d < u.min_clearance_m:
                u.min_clearance_m = d

    # ------------------------------------------------------------ replans
    def speed_cap_mps(self) -> float:
        """The cruise speed whose braking fits in the flight lidar's range less the clearance (the range the
        scanners can have seen free ahead; what is nearer is seen at every scan)."""
        cfg = self.scanner.config
        m = self.scenario.mission
        return safe_speed_mps(cfg.max_range_m, self.live.space.inflation_m, m.max_accel_mps2,
                              latency_s=cfg.period_s)

    def _sync(self) -> None:
        """The live index with every cell learned so far."""
        if self.hook is not None:
            freed = self.hook.take_freed()
            if freed.size:
                self.live.note_freed(freed)
        if self._unsynced:
            cells = np.unique(np.concatenate(self._unsynced))
            self._unsynced = []
            if cells.size > REBUILD_ABOVE_CELLS:
                # A big structure moves the nearest obstacle of a large volume: a fresh transform is cheaper
                # than the brushfire's repair there; the search caches are kept but near the new cells
                # (freed cells are rebuilt as `rebuild` does).
                self.live.add_occupied_rebuilt(cells)
            else:
                self.live.add_occupied(cells)

    def replan_leg(self, t_s: float, state: VehicleState, search: bool = True) -> LegReplan:
        """The leg again from `state`; its planning time includes the live index's repair. `search` False: the
        brake only (not recorded yet), the path to come from the stop point (`finish_leg`)."""
        t0 = time.perf_counter()
        unsynced = None
        if search:
            self._sync()
        elif self._unsynced:
            # The brake alone is checked against the cells not in the live index yet, as cubes: the index is
            # repaired once, after the brake, for the search from its stop point (with what the brake saw).
            unsynced = self.live.cell_centres_m(np.unique(np.concatenate(self._unsynced)))
        repair_s = time.perf_counter() - t0
        leg = self._leg
        old = self.remaining_length_m(t_s)
        result = replan_leg(self.live, state, self.entries_m[leg.goal_index], self.scenario.mission.max_accel_mps2,
                            search=search, brake_keep_m=self.keep_m, unsynced_m=unsynced)
        result = dataclasses.replace(result, planning_time_s=result.planning_time_s + repair_s)
        if search or not result.ok:
            self.records.append(ReplanRecord(t_s, "leg", old, result.length_m, result.planning_time_s, None,
                                             result.ok, result.reason))
        return result

    def finish_leg(self, t_s: float, leg: LegReplan, old_length_m: float, brake_start_m,
                   path_m: np.ndarray | None = None) -> LegReplan:
        """A brake from `replan_leg(search=False)` completed with the path from its stop point: `path_m` (a
        policy replan found it from there) or searched now on the map as it is after the brake. Recorded as
        the leg replan at `t_s` (when the change was seen)."""
        t0 = time.perf_counter()
        if path_m is None:
            self._sync()
        sync_s = time.perf_counter() - t0
        brake_len = float(np.linalg.norm(leg.brake.stop_m - np.asarray(brake_start_m, float)))
        result = leg_from_stop(self.live, leg, self.entries_m[self._leg.goal_index], brake_len, path_m)
        result = dataclasses.replace(result, planning_time_s=result.planning_time_s + sync_s)
        self.records.append(ReplanRecord(t_s, "leg", old_length_m, result.length_m, result.planning_time_s, None,
                                         result.ok, result.reason))
        return result

    def below_floor(self, position_m) -> bool:
        """Below the cruise floor of its column (or off the grid): no path can be planned from there."""
        space = self.live.space
        ny, nx = space.floor_m.shape
        ix = int(round((position_m[0] - space.origin_m[0]) / space.cell_m))
        iy = int(round((position_m[1] - space.origin_m[1]) / space.cell_m))
        if not (0 <= ix < nx and 0 <= iy < ny):
            return True
        return bool(position_m[2] < space.floor_m[iy, ix] - self.live.config.floor_tolerance_m)

    def path_clear(self, path_m: np.ndarray) -> bool:
        """The polyline keeps the planner's inflation (less its tolerance) from every occupied cell of the live
        map as it is now; its first segment, from where the vehicle stopped (which may lie nearer than the
        inflation: `escape_point`), what the trajectories keep, or what the stop point has if less (measured
        as the trajectories are: `trajectory_clearance_fn`)."""
        self._sync()
        path = np.asarray(path_m, float)
        tol = self.live.config.segment_tolerance_m
        first = polyline_samples(path[:2], CHANGE_SPACING_M)
        near = self.trajectory_clearance_fn()(first)
        if near.min() < min(self.keep_m, float(near[0])) - tol:
            return False
        if len(path) < 3:
            return True
        rest = polyline_samples(path[1:], CHANGE_SPACING_M)
        return bool(clearance_m(self.live.index, rest).min() >= self.live.space.inflation_m - tol)

    def trajectory_clearance_fn(self):
        """Distance from points (k, 3) to what the vehicle knows: the prior map's structures (exactly) and the
        learned cells (as cubes, bounded by their half diagonal): what a replanned trajectory is checked
        against, as the routes are against the prior map."""
        # The cells a prior structure explains are that structure, checked exactly: as cubes they would
        # stand out of it where the search, which does not see them, plans its paths.
        learned = self.learned_obstacles_m()
        tree = cKDTree(learned) if len(learned) else None
        half = 0.5 * self.live.cell_m
        k = min(NEAREST_CUBES, len(learned))
        prior = self.prior_map.structure_clearance_m

        def clearance(points_m) -> np.ndarray:
            pts = np.asarray(points_m, float).reshape(-1, 3)
            d = prior(pts)
            if tree is not None:
                _, near = tree.query(pts, k=k)
                near = np.asarray(near).reshape(len(pts), -1)
                # exact distance to each of the nearest cubes
                gap = np.maximum(np.abs(pts[:, None, :] - learned[near]) - half, 0.0)
                d = np.minimum(d, np.linalg.norm(gap, axis=2).min(axis=1))
            return d

        return clearance

    def replan_policy(self, t_s: float, problem, sensed: dict[int, bool], position_m, current: Node,
                      old_length_m: float):
        """PPCP from the current belief on the updated map, the vehicle at `position_m`. Returns
        (policy, paths from the vehicle to each site's entry or None, the problem priced on the updated map)."""
        p = self.scenario.planner
        fly_scale = 1.0 if p.cost_model == "length" else 1.0 / self.scenario.mission.cruise_speed_mps
        t0 = time.perf_counter()
        self._sync()
        new_m = np.vstack(self.new_cells_m) if self.new_cells_m else np.zeros((0, 3))
        start = escape_point(self.live, position_m)  # the search's start, with the inflation's clearance
        try:
            # Bounded: blocked pairs between the locations are searched only when their bounds could change
            # the policy (the long detours round a big new structure were most of a replan's time).
            premium = self.unseen_premium_m if self.hook is not None and self.hook.cap_on else None
            result = replan_policy(problem, sensed, self.live, start, self.entries_m, self.paths, new_m,
                                   memory_slots=p.memory_slots, fly_scale=fly_scale, unsure=self._unsure_pairs,
                                   bounded=True, path_premium_m=premium)
        except PathError as exc:  # a site cut off on the updated map: the policy stays, the leg is replanned
            self.records.append(ReplanRecord(t_s, "policy", old_length_m, math.inf, time.perf_counter() - t0,
                                             None, False, str(exc)))
            return current, {}, problem, False
        elapsed = time.perf_counter() - t0
        # Later replans price from here: the problem's fly costs and way home as the updated map has them.
        fly = np.array(problem.fly_cost, float)
        fly[1:, :] += fly_scale * (result.paths.lengths_m[1:, :] - self.paths.lengths_m[1:, :])
        updated = dataclasses.replace(problem, fly_cost=fly,
                                      return2base_cost=problem.return2base_cost - problem.fly_cost[1:, 0] + fly[1:, 0])
        self.paths = result.paths
        self._unsure_pairs = result.unsure
        self.new_cells_m = []
        self.last_belief = (result.belief, result.policy)
        from_here = {site: None if path is None else from_point(position_m, path)
                     for site, path in zip(result.belief.sites, result.start_paths_m)}
        changed = not _same_next(current, result.policy)
        new_len = old_length_m
        first = _first_site(result.policy)
        if first is not None and from_here.get(first) is not None:
            path = from_here[first]
            new_len = float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
        self.records.append(ReplanRecord(t_s, "policy", old_length_m, new_len, elapsed,
                                         policy_to_dict(result.policy) if changed else None))
        return result.policy, from_here, updated, changed

    def unseen_m(self, path_m: np.ndarray) -> float:
        """Length of the polyline (m, 3) through cells no flight ray has crossed or hit (off the grid: unseen)."""
        path = np.asarray(path_m, float).reshape(-1, 3)
        if len(path) < 2:
            return 0.0
        om = self.omap
        pts = polyline_samples(path, 0.5 * om.cell_m)
        mid = 0.5 * (pts[1:] + pts[:-1])
        step = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        nz, ny, nx = om.shape
        iz, iy, ix = om.cell_index(mid).T
        inside = (iz >= 0) & (iy >= 0) & (ix >= 0) & (iz < nz) & (iy < ny) & (ix < nx)
        seen = np.zeros(len(mid), bool)
        flat = (iz[inside] * ny + iy[inside]) * nx + ix[inside]
        seen[inside] = om.seen[flat] != 0
        return float(step[~seen].sum())

    def unseen_premium_m(self, path_m: np.ndarray) -> float:
        return UNSEEN_PREMIUM * self.unseen_m(path_m)

    def path_from(self, position_m, goal_index: int) -> np.ndarray | None:
        """A path on the live map from `position_m` to a location's entry (None if there is none)."""
        self._sync()
        start = np.asarray(position_m, float).copy()
        # Below the floor (a climb off a pad, a stop that sank): straight up onto it first.
        start[2] = max(start[2], float(floor_m(self.live.index, start)[0]) + 0.05)
        start = escape_point(self.live, start)
        try:
            path = plan_from(self.live.index, start, self.entries_m[goal_index][None]).paths_m[0]
        except PathError:
            return None
        return None if path is None else from_point(position_m, path)


def belief_rollout_cost(belief, policy: Node, perceived: list[bool]) -> float:
    """The model cost, from the replan point on, of the branch `perceived` takes through `policy` (original
    site indices) on the belief problem it was planned on."""
    from planner.policy import ReturnToBase, rollout

    def to_belief(node: Node) -> Node:
        if isinstance(node, FlyTo):
            return FlyTo(belief.sites.index(node.site), to_belief(node.if_good), to_belief(node.if_bad))
        if isinstance(node, Land):
            return Land(belief.sites.index(node.site))
        return ReturnToBase()

    return float(rollout(belief.problem, to_belief(policy), [perceived[i] for i in belief.sites]).cost)


def _first_site(node: Node) -> int | None:
    return node.site if isinstance(node, (FlyTo, Land)) else None


def _same_next(current: Node, new: Node) -> bool:
    """The new policy goes on as the current one does (same next action, same tree)."""
    return policy_to_dict(current) == policy_to_dict(new)
