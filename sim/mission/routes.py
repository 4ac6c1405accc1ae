"""Flight routes between the mission's locations, and the planner's problem priced with them.

Locations: the base (on the ground) and the hover point over every site. A
route from a to b climbs vertically from a to the cruise floor
(`mission.cruise_height_m` above the terrain), follows the collision-free
shortest path through the prior map (`sim.world.geometry.build_prior_map`,
on `planner.paths`' voxel grid: around or over
structures, under a ceiling, kept `mission.clearance_m` plus the vehicle's
radius from every structure), and descends vertically onto b. It is flown as
one smooth trajectory (`controller.trajectory.CornerPath`), checked against
the structures' exact distance, and its fly cost is that trajectory's length
or duration: the cost of what the vehicle will actually fly. Pricing needs
only the length and duration (`controller.trajectory.corner_shape`, the same
solve): the trajectory object itself is built for the legs actually flown.
"""
from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass

import mujoco
import numpy as np

from controller.trajectory import CornerPath, CornerShape, PathLimits, TrajectoryError, corner_shape
from planner import LandingProblem
from planner.paths import FlightSpace, PathError, PathSet, plan_all_pairs
from sim.mission.rover import GroundRoutes, drive_cost, plan_ground_routes
from sim.physics.vehicle import ROOT_BODY, VEHICLE_XML
from sim.world.geometry import MapGeometry, Terrain, build_prior_map, flight_space
from sim.world.scenario import Scenario, ScenarioError, SiteConfig

# Paths are planned this much further from structures than the trajectory must
# keep, so a smoothed corner has room before it is re-solved.
PATH_MARGIN_M = 0.15
# Routes leave and join the cruise floor this far above it: the grid's floor is
# interpolated between cell centres, the terrain between its own samples.
FLOOR_MARGIN_M = 0.05
# Path-planning cells when `world.path_cell_m` is not given; where a pair has no
# path the grid is refined down to FINEST_CELL_M before the file is refused.
OUTDOOR_CELL_M = 1.0
INDOOR_CELL_M = 0.25
FINEST_CELL_M = 0.25
# Vertical climbs and descents are checked at this spacing.
COLUMN_STEP_M = 0.25


@functools.cache
def vehicle_radius_m() -> float:
    """Horizontal reach of the airframe from its centre (propeller tips), from models/quadrotor.xml."""
    model = mujoco.MjModel.from_xml_path(str(VEHICLE_XML))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, ROOT_BODY)
    geoms = np.flatnonzero(model.geom_bodyid == body)
    centre = data.xpos[body]
    return float(max(np.linalg.norm(data.geom_xpos[g][:2] - centre[:2]) + model.geom_rbound[g] for g in geoms))


def hover_point(scenario: Scenario, terrain: Terrain, xy) -> np.ndarray:
    return np.array([xy[0], xy[1], terrain.height_at(xy) + scenario.mission.scan_height_m])


def path_limits(scenario: Scenario) -> PathLimits:
    m = scenario.mission
    return PathLimits(speed_mps=m.cruise_speed_mps, climb_speed_mps=m.climb_speed_mps, accel_mps2=m.max_accel_mps2)


def trajectory_clearance_m(scenario: Scenario) -> float:
    """Least distance between the vehicle's centre and a structure along any trajectory."""
    return vehicle_radius_m() + scenario.mission.clearance_m


@dataclass(frozen=True)
class Route:
    """One planned leg: its waypoints and the trajectory through them (starting at t = 0), or only that
    trajectory's shape (its length and duration: what the fly costs need) with the limits it was solved
    with; then the trajectory is built when first asked for, from the same solve."""

    waypoints_m: np.ndarray  # (k, 3) from the start location to the end location
    planned: CornerPath | CornerShape
    straight_length_m: float  # up to the cruise floor, straight across, down: the open-field leg
    limits: PathLimits | None = None  # with a CornerShape: the limits of its solve

    @property
    def length_m(self) -> float:
        return self.planned.length_m

    @property
    def duration_s(self) -> float:
        return self.planned.duration_s

    @functools.cached_property
    def trajectory(self) -> CornerPath:
        # Only the legs a mission flies get here (2-4 of the 110 routes of a 10-site instance).
        if isinstance(self.planned, CornerPath):
            return self.planned
        return CornerPath.of_shape(self.planned, 0.0, 0.0, limits=self.limits)

    def cost(self, cost_model: str) -> float:
        return self.length_m if cost_model == "length" else self.duration_s


@dataclass(frozen=True)
class RouteTable:
    """Routes between every pair of locations (0 = base, i + 1 = site i)."""

    names: tuple[str, ...]
    points_m: np.ndarray  # (n + 1, 3): base on the ground, then each site's hover point
    routes: dict[tuple[int, int], Route]
    prior_map: MapGeometry
    planning_time_s: float
    ground: GroundRoutes | None = None  # the rover's drives from the goal (None with the rover off)
    # The prior map's flight space the paths were planned on and those paths (between the cruise-floor entry
    # points over the locations, `paths.points_m`): where the in-flight map and the replanners start
    # (sim/inflight/mapping.py).
    space: FlightSpace | None = None
    paths: PathSet | None = None

    def route(self, a: int, b: int) -> Route:
        return self.routes[(a, b)]

    def column_ground_m(self) -> np.ndarray:
        """The prior map's highest terrain over each column of `space` (`perception.occupancy.column_ground_m`,
        the in-flight map's ground), a copy of one made for every run these routes serve."""
        return self._column_ground.copy()

    @functools.cached_property
    def _column_ground(self) -> np.ndarray:
        from perception.occupancy import column_ground_m

        s = self.space
        return column_ground_m(self.prior_map.terrain.heights_at, s.origin_m, s.cell_m, s.occupied.shape)

    def fly_cost(self, cost_model: str) -> np.ndarray:
        n = len(self.names)
        fly = np.zeros((n, n))
        for (a, b), route in self.routes.items():
            fly[a, b] = route.cost(cost_model)
        return fly


def plan_routes(scenario: Scenario, prior_map: MapGeometry | None = None) -> RouteTable:
    """All-pairs routes of a scenario, deterministic in the scenario and its seed."""
    t0 = time.perf_counter()
    prior_map = prior_map or build_prior_map(scenario)
    m, w = scenario.mission, scenario.world
    terrain = prior_map.terrain
    names = ("base",) + scenario.site_names
    base = np.array([*scenario.base_xy, terrain.height_at(scenario.base_xy)])
    points = np.array([base] + [hover_point(scenario, terrain, s.xy) for s in scenario.sites])
    keep_m = trajectory_clearance_m(scenario)
    cell_m = w.path_cell_m or (INDOOR_CELL_M if w.ceiling_m is not None else OUTDOOR_CELL_M)
    space = flight_space(prior_map, cell_m, m.cruise_height_m, keep_m + PATH_MARGIN_M, m.max_altitude_m)
    _check_heights(scenario, terrain, points, space.top_m)
    # The cruise floor over each location, a little above the grid's own floor
    # (interpolated between cell centres on hills).
    floor = terrain.heights_at(points[:, :2]) + m.cruise_height_m + FLOOR_MARGIN_M
    entries = points.copy()
    entries[:, 2] = np.minimum(np.maximum(floor, points[:, 2]), space.top_m)
    for name, p, e in zip(names, points, entries):
        _check_column(scenario, prior_map, name, p, e, keep_m)
    while True:
        try:
            paths = plan_all_pairs(space, entries, names=names)
            break
        except PathError as exc:
            # Cells a structure touches count as solid, so a passage a few cells
            # wide may close on a coarse grid: look again on a finer one.
            if space.cell_m <= FINEST_CELL_M:
                raise ScenarioError(f"{scenario.source}: structures: {exc} (on {space.cell_m:g} m cells)") from None
            space = flight_space(prior_map, max(FINEST_CELL_M, 0.5 * space.cell_m), m.cruise_height_m,
                                 keep_m + PATH_MARGIN_M, m.max_altitude_m)
    limits = path_limits(scenario)
    # With no structure and no ceiling the clearance is infinite everywhere: sampling it changes nothing.
    clearance_fn = prior_map.structure_clearance_m if prior_map.structures or prior_map.ceiling_m is not None \
        else None
    routes = {}
    for a in range(len(names)):
        for b in range(len(names)):
            if a == b:
                continue
            waypoints = _dedupe(np.vstack([points[a], paths.path(a, b), points[b]]))
            try:
                shape = corner_shape(waypoints, limits=limits, clearance_fn=clearance_fn, min_clearance_m=keep_m)
            except TrajectoryError as exc:
                raise ScenarioError(f"{scenario.source}: route {names[a]} -> {names[b]}: {exc}") from None
            straight = (abs(entries[a, 2] - points[a, 2]) + math.dist(entries[a], entries[b])
                        + abs(entries[b, 2] - points[b, 2]))
            routes[(a, b)] = Route(waypoints, shape, straight, limits)
    ground = plan_ground_routes(scenario, prior_map)
    return RouteTable(names, points, routes, prior_map, time.perf_counter() - t0, ground, space, paths)


def _dedupe(waypoints: np.ndarray) -> np.ndarray:
    keep = np.concatenate([[True], np.linalg.norm(np.diff(waypoints, axis=0), axis=1) > 1e-3])
    return waypoints[keep]


def _check_heights(scenario: Scenario, terrain: Terrain, points: np.ndarray, top_m: float) -> None:
    """Under a ceiling or an airspace limit, the hover points and the cruise floor must leave room for the vehicle."""
    max_alt = scenario.mission.max_altitude_m
    if scenario.world.ceiling_m is None and max_alt is None:
        return
    if max_alt is not None and (scenario.world.ceiling_m is None or max_alt < scenario.world.ceiling_m
                                - trajectory_clearance_m(scenario) - PATH_MARGIN_M):
        limit = f"the airspace's top mission.max_altitude_m = {max_alt:g} m"
        key = "mission.max_altitude_m"
    else:
        limit = f"the ceiling's limit {top_m:.2f} m (world.ceiling_m less the vehicle radius and mission.clearance_m)"
        key = None
    if points[1:, 2].max() > top_m:
        raise ScenarioError(f"{scenario.source}: {key or 'mission.scan_height_m'}: hover points reach "
                            f"{points[1:, 2].max():.2f} m, above {limit}")
    # Under a ceiling the whole cruise floor must fit; under an airspace limit only the floor over the
    # locations (a hill that reaches past the limit is flown around).
    ground = terrain.heights_m.max() if key is None else terrain.heights_at(points[:, :2]).max()
    floor = float(ground) + scenario.mission.cruise_height_m
    if floor > top_m:
        raise ScenarioError(f"{scenario.source}: {key or 'mission.cruise_height_m'}: the cruise floor reaches "
                            f"{floor:.2f} m, above {limit}")


def _check_column(scenario: Scenario, prior_map: MapGeometry, name: str, point: np.ndarray, entry: np.ndarray,
                  keep_m: float) -> None:
    """The vertical climb from a location to the cruise floor must be clear of structures."""
    n = max(2, int(math.ceil(abs(entry[2] - point[2]) / COLUMN_STEP_M)) + 1)
    column = point + np.linspace(0.0, 1.0, n)[:, None] * (entry - point)
    clearance = prior_map.structure_clearance_m(column)
    worst = int(np.argmin(clearance))
    if clearance[worst] >= keep_m:
        return
    distances = {f"structure {s.name!r}": float(s.signed_distance_m(column[worst])) for s in prior_map.structures}
    if prior_map.ceiling_m is not None:
        distances["the ceiling"] = prior_map.ceiling_m - float(column[worst, 2])
    what = min(distances, key=distances.get)
    raise ScenarioError(f"{scenario.source}: structures: the climb over {name} passes {clearance[worst]:.2f} m "
                        f"from {what} at {column[worst, 2]:.1f} m (needs {keep_m:.2f} m: vehicle radius "
                        f"{vehicle_radius_m():.2f} m + mission.clearance_m)")


# --------------------------------------------------------------------------
# The planner's problem (priors + geometry, never truth)
# --------------------------------------------------------------------------


def land2goal_cost(scenario: Scenario, site: SiteConfig, touchdown_xy=None, routes: RouteTable | None = None) -> float:
    """The site's own `land2goal_cost`; else, with the rover's `routes.ground`, factor x its planned drive
    (`sim/mission/rover.py`: length, or duration with the time cost model; `rover.unreachable_penalty` where it
    has no path); else factor x distance(site or touchdown point, goal), the seed paper's rule."""
    if site.land2goal_cost is not None:
        return site.land2goal_cost
    if routes is not None and routes.ground is not None:
        i = scenario.site_names.index(site.name)
        if not routes.ground.reachable(i):
            return scenario.rover.unreachable_penalty
        return drive_cost(scenario, float(routes.ground.drive_m[i]))
    xy = site.xy if touchdown_xy is None else touchdown_xy
    return scenario.planner.land2goal_factor * math.dist(tuple(xy[:2]), scenario.goal_xy)


def landing_problem(scenario: Scenario, routes: RouteTable | None = None) -> LandingProblem:
    """The planner's LandingProblem from priors and geometry only.

    fly_cost[a][b] is the cost (trajectory length or duration) of the route
    between locations a and b (0 = base, where the vehicle starts on the
    ground); return2base is the route from the site's hover point down onto
    the base pad plus `return2base_penalty` (coming home undelivered);
    land2goal = factor x the rover's planned drive from the goal (or, with the
    rover off, x distance(site, goal) as in the seed paper).
    """
    routes = routes or plan_routes(scenario)
    fly = routes.fly_cost(scenario.planner.cost_model)
    sites = scenario.sites
    return LandingProblem.from_matrix(
        names=scenario.site_names,
        p_good=np.array([s.p_good for s in sites]),
        sense_cost=np.array([s.sense_cost for s in sites]),
        land_cost=np.array([s.land_cost for s in sites]),
        land2goal_cost=np.array([land2goal_cost(scenario, s, routes=routes) for s in sites]),
        quicksense_cost=np.array([s.quicksense_cost for s in sites]),
        return2base_cost=fly[1:, 0] + scenario.planner.return2base_penalty,
        fly_cost=fly,
        site_xy=np.array([s.xy for s in sites]),
        base_xy=np.array(scenario.base_xy),
        goal_xy=np.array(scenario.goal_xy),
        source=scenario.source,
    )
