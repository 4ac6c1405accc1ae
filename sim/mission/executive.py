"""The mission executive: fly the planner's policy tree with live outcomes.

`FlyTo(i)`: fly the planned route (`sim/mission/routes.py`: up to the cruise floor,
around or over structures, down to the hover point) to site i as one smooth
trajectory, settle, sweep the lidar by yawing the vehicle (a scan every scan period),
assess; an undecidable site is swept once more and then counts as bad.
Branch on the perceived outcome. `Land(i)`: if i is not the current site,
fly back and quick-sense it (a shorter sweep), then descend until the
touchdown detector fires. `ReturnToBase`: fly home and land on the pad.

Safety monitors run at every control tick and end the run: a contact of any
vehicle geom but the feet, any contact with a structure, tilt beyond the limit, leaving the map, a
non-finite state (`crashed`), or the time limit (`timeout`). The per-tick work (monitors,
odometry, telemetry) runs in Python only for the ticks that need it (`_Watch`: a
contact, a frame due, a check near its limit); the compiled loop does the rest, the
structure clearance (`sim.mission.clearance`) included, and snapshots the ticks that have a
lidar scan due, which Python fires when the loop returns.

Cost accounting uses the planner's cost model: the same actions priced with
measured flight (path length or time) and the real touchdown point, beside
the planner's expected cost and the model cost of the branch taken. Each
flown leg is logged beside its plan (`legs`), and the closest approach of the
airframe to any structure over the whole flight (`min_clearance_m`).
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import mujoco
import numpy as np

from controller.state import tilt_from_cos, tilt_rad
from sim.faults.respond import MONITOR_PERIOD_S, FaultHandling, FaultResponse
from sim.inflight.mapping import BrakeReference, FlightMapping, LegThreat, PolicyChanged
from sim.mission.clearance import StructureClearance, _bounding_radius_m
from sim.mission.routes import (Route, RouteTable, hover_point, land2goal_cost, path_limits,
                                trajectory_clearance_m)
from sim.physics.flight import AIR_DENSITY_KGPM3
from sim.physics.stepping import (GEOM_BODY, GEOM_STRUCTURE, GEOM_VEHICLE, O_AIRBORNE_S, O_DISTANCE, O_LAST_T, O_LAST_X,
                                  O_LAST_Z, O_MIN_COS_TILT, ROW_COLUMNS, SNAPSHOT_COLUMNS, W_AIRBORNE, W_COS_TILT,
                                  W_CRUISE_FROM_Z, W_HALF_X, W_HALF_Y, W_NEXT_PYTHON_T, W_SCAN_END, W_SCAN_NEXT,
                                  W_SCAN_PERIOD, W_TIME_LIMIT, DescentFunnel, Reached, TickWatch)
from sim.world.build import World
from sim.world.scenario import Scenario

TOUCHDOWN_SETTLE_S = 0.5
# A leg is flown when the estimate is within this of the hover point after the settle time.
ARRIVAL_TOLERANCE_M = 0.5
# Slack beyond a manoeuvre's planned duration before it counts as a timeout.
LEG_TIMEOUT_MARGIN_S = 20.0
SWEEP_TIMEOUT_MARGIN_S = 5.0
LANDING_TIMEOUT_S = 60.0
# A descent stopped by a gust burst waits at most this long for it to pass before descending anyway.
GUST_HOLD_MAX_S = 30.0
# A descent is guarded by a funnel around its touchdown point. High up its radius is the vehicle's
# footprint radius (`Footprint.radius_m`: rotor tips plus the assessor's touchdown allowance, 0.41 m for
# models/quadrotor.xml): beyond it part of the airframe is over ground the assessor never checked for this
# touchdown. Over the last DESCENT_FUNNEL_HEIGHT_M it narrows to the touchdown allowance itself
# (`Footprint.margin_m`), the shift of the footprint the assessor checked: a vehicle further off than that
# near the ground would touch down where nothing was assessed. A descent leaving the funnel before touching
# down is stopped; the vehicle climbs back to where the descent began, re-approaches the point and descends
# again, at most MAX_REAPPROACHES times; then the mission ends `landing_aborted`.
DESCENT_FUNNEL_HEIGHT_M = 1.0
MAX_REAPPROACHES = 2
# `location` of a vehicle a policy replan left between sites (where it braked), not at the base or a site.
HERE = -1
# A leg with no safe path after a replan hovers this long at the brake's stop point, then looks again
# (the map may have cleared), at most MAX_HOLDS times; then a site it was flying to is unreachable (counted
# bad, and the policy goes on), and a leg home ends the mission.
HOLD_S = 1.0
MAX_HOLDS = 10
# Paths planned again from rest in a row (each found blocked by what the scans learned meanwhile) before
# the vehicle holds instead.
MAX_RETRIES = 3
# Shorter hops keep the current heading: the bearing of a metre is mostly position error.
MIN_TURN_DISTANCE_M = 1.0
# The speed cap's brake found the vehicle this slow already: it is at rest where it cannot see the path
# ahead free; after CAP_MAX_REST_BRAKES of those in a row (looking along the path for CAP_LOOK_S each), the
# path runs where no scanner can look from there (straight up or down, the scanners' blind wedge) and the
# cap is suspended for CAP_SUSPEND_S.
CAP_REST_MPS = 0.3
CAP_LOOK_S = 0.5
CAP_MAX_REST_BRAKES = 3
CAP_SUSPEND_S = 2.0
# Lidar points on the video: every 8th point of the last 40 scans (1 s of sweep at 25 ms a scan).
VIDEO_SCAN_STRIDE = 8
VIDEO_SCANS_SHOWN = 40


class MissionEnded(Exception):
    """Raised inside the control loop by a safety monitor."""

    def __init__(self, outcome: str, reason: str):
        super().__init__(reason)
        self.outcome = outcome
        self.reason = reason


class SiteUnreachable(Exception):
    """No safe path to a site's hover point on the in-flight map (what the flight learned stands within the
    trajectories' clearance of it, or of every way there): the site can be neither sensed nor landed on."""


@dataclass
class SiteRecord:
    """What the mission learned about one sensed site."""

    name: str
    outcome: str  # "good" | "bad"
    reason: str
    truth: str

    @property
    def perceived_equals_truth(self) -> bool:
        return (self.outcome == "good") == (self.truth == "clear")


@dataclass
class Costs:
    """The running total in the planner's cost model, item by item."""

    actual: float = 0.0
    items: list[tuple[str, str, float]] = field(default_factory=list)

    def add(self, kind: str, where: str, cost: float) -> None:
        self.actual += float(cost)
        self.items.append((kind, where, float(cost)))


class Mission:
    """One run of a scenario in a built world, following `plan`.

    `recorder` follows the `sim.record.recorder.Recorder` interface (or is None);
    `progress(phase, t_s)` is called about once per sim second for the CLI.
    """

    def __init__(self, scenario: Scenario, world: World, problem, plan, routes: RouteTable, recorder=None,
                 progress: Callable[[str, float], None] | None = None):
        from controller.gains import load_gains
        from perception.assess import AssessConfig
        from perception.lidar import Lidar, LidarConfig
        from sim.faults.detect import Airframe as MonitorAirframe
        from sim.faults.inject import LidarFaults, physics_table
        from sim.physics.flight import Flight, WindConfig
        from sim.physics.vehicle import SensorNoise

        self.scenario = scenario
        self.world = world
        self.problem = problem
        self.plan = plan
        self.routes = routes
        self.recorder = recorder
        self.progress = progress
        m = scenario.mission
        w = scenario.wind
        self.flight = Flight.build(
            world.model, world.data, gains=load_gains(overrides=dict(scenario.controller_overrides)),
            wind=WindConfig(mean_mps=w.mean_mps, gust_mps=w.gust_mps, gust_time_constant_s=w.gust_time_s,
                            seed=scenario.seed),
            noise=SensorNoise(**dict(scenario.estimator_noise)), seed=scenario.seed,
            faults=physics_table(scenario.faults) if scenario.faults else None)
        lidar_cfg = LidarConfig(**{"seed": scenario.seed, **dict(scenario.lidar_overrides)})
        self.lidar = Lidar(world.model, lidar_cfg)
        # The scenario's faults go into the simulation here and are never looked at again by the mission:
        # what it knows of them is what its monitors notice.
        self.lidar.beam_fault = LidarFaults.of(scenario.faults, lidar_cfg, scenario.seed)
        af = self.flight.vehicle.airframe
        self.fault_handling = FaultHandling(
            MonitorAirframe(mass_kg=af.mass_kg, gravity_mps2=af.gravity_mps2, rotor_thrust_max_n=af.rotor_thrust_max_n,
                            rotors=af.allocation.shape[1], drag_area_m2=WindConfig().drag_area_m2,
                            air_density_kgpm3=AIR_DENSITY_KGPM3),
            lidar_cfg.beam_angles_rad(), world.terrain, world.rest_height_m, event=self._event)
        if self.lidar.body_id != world.vehicle_body_id:
            raise ValueError("the lidar is not on the vehicle's body (the compiled loop snapshots that body for scans)")
        self.footprint = world.footprint()
        self.descent_funnel = DescentFunnel(self.footprint.radius_m, self.footprint.margin_m,
                                            DESCENT_FUNNEL_HEIGHT_M)
        # The assessor is told the estimator's error (its standard deviations), as the perception suite
        # tells it; the scenario's [assess] keys override.
        noise = dict(scenario.estimator_noise)
        told = {"attitude_sigma_rad": noise.get("attitude_sigma_rad", 0.0),
                "position_sigma_m": noise.get("position_sigma_m", 0.0),
                "position_bias_sigma_m": noise.get("position_bias_sigma_m", 0.0)}
        self.assess_config = AssessConfig(**{**told, **dict(scenario.assess_overrides)})
        self.tilt_limit_rad = math.radians(m.tilt_limit_deg)
        self._vehicle_geom = np.zeros(world.model.ngeom, bool)
        self._vehicle_geom[list(world.vehicle_geom_ids)] = True
        self._body_geom = self._vehicle_geom.copy()  # vehicle geoms that must never touch anything
        self._body_geom[list(world.foot_geom_ids)] = False
        self._structure_geom = np.zeros(world.model.ngeom, bool)
        self._structure_geom[list(world.structure_geom_ids)] = True
        self._clearance = StructureClearance(world.model, world.data, world.geometry, world.vehicle_body_id,
                                             world.vehicle_geom_ids, world.structure_geom_ids) \
            if world.structure_geom_ids else None
        # The in-flight map and the replans (issue 29): scans only while a leg is flown.
        self.mapping = None if routes.space is None else FlightMapping(
            scenario, world, routes, _bounding_radius_m(world.model, world.data, world.vehicle_body_id,
                                                        np.array(sorted(world.vehicle_geom_ids))),
            trajectory_clearance_m(scenario))
        self._problem_now = problem  # priced on the map as it stands (the policy replans update it)
        self._node = None  # the policy node being flown
        self._policy_override = None  # a replanned policy going on to the same site
        self._here_paths: dict[int, np.ndarray] = {}  # from where a policy replan left the vehicle
        self._braking = False
        self._threat_pending = False
        self.speed_cap_brakes = 0  # brakes the speed cap along the path as seen free made
        self._cap_rest_brakes = 0
        self._cost_at_policy_replan = 0.0  # actual cost when the last policy replan was made
        # Views of MjData built once (the bindings build a new array object per access);
        # qpos and qvel are finite iff their dot product with zeros is 0.
        d = world.data
        self._qpos, self._qvel = d.qpos, d.qvel
        self._qpos_zeros, self._qvel_zeros = np.zeros(world.model.nq), np.zeros(world.model.nv)
        self._vehicle_xpos = d.xpos[world.vehicle_body_id]
        self._vehicle_xquat = d.xquat[world.vehicle_body_id]
        self.legs: list[dict[str, Any]] = []
        self.flown_paths: list[np.ndarray] = []  # waypoints of every leg flown or in flight, for the video
        self.phase = "idle"
        self.target: str | None = None
        self.message = ""
        self.costs = Costs()
        self.sensed: dict[str, SiteRecord] = {}
        self.assessments: dict[str, tuple[Any, Any]] = {}  # site -> (ElevationMap, Assessment), for the plots
        self.visited: list[str] = []
        self._tap = _ControlTap(self)
        if self.mapping is not None:
            self.mapping.attach(self.flight, world, self._after_scan)
        self._odometry = self._tap.watch.odometry
        self._odometry[O_MIN_COS_TILT] = math.inf
        self._max_tilt_python_rad = 0.0  # of the ticks Python monitored; the loop keeps the others'
        self.energy_j = 0.0
        self._last_position = self._odometry[O_LAST_X:O_LAST_Z + 1]
        self._last_position[:] = world.data.xpos[world.vehicle_body_id]
        self._next_progress_t = 0.0
        self._sweep_state: _SweepScans | None = None  # the scans of the sweep in progress
        # Scans are fired later from the loop's snapshots only while nothing the lidar sees can move:
        # no body with a joint or a mocap body but the vehicle's and the (parked) rover's.
        model = world.model
        movable = {int(model.body_rootid[b]) for b in range(model.nbody)
                   if model.body_jntnum[b] > 0 or model.body_mocapid[b] >= 0}
        self._scan_from_snapshots = movable <= {world.vehicle_body_id, world.rover_body_id}
        self._video_scans: list[np.ndarray] = []  # the points of the last scans, for the video
        self.touchdown_error_m: float | None = None
        self._open_leg: tuple[float, float] | None = None  # (t, distance) at the start of the leg in flight
        self._cruise_from_z: float | None = None
        self.touchdown_xyz: np.ndarray | None = None
        self._touchdown_target: np.ndarray | None = None  # assessed touchdown point of the site just sensed
        self.land2goal: dict[str, Any] | None = None  # the rover's drive (CONTRACTS.md section 9)
        self._open_drive: tuple[Any, float] | None = None  # (Drive, start time) of the drive under way
        self._course_changed = False  # a fault made the mission leave its policy
        self._location: int | None = None  # where the policy walk last arrived (None: base)
        self._last_sweep: _SweepScans | None = None

    @property
    def min_clearance_m(self) -> float:
        """Closest approach of the airframe to a structure or the ceiling so far (inf without either)."""
        return math.inf if self._clearance is None else self._clearance.min_clearance_m

    # ------------------------------------------------ odometry (shared with the compiled loop)
    @property
    def distance_m(self) -> float:
        return float(self._odometry[O_DISTANCE])

    @distance_m.setter
    def distance_m(self, value: float) -> None:
        self._odometry[O_DISTANCE] = value

    @property
    def airborne_s(self) -> float:
        return float(self._odometry[O_AIRBORNE_S])

    @airborne_s.setter
    def airborne_s(self, value: float) -> None:
        self._odometry[O_AIRBORNE_S] = value

    @property
    def _last_t(self) -> float:
        return float(self._odometry[O_LAST_T])

    @_last_t.setter
    def _last_t(self, value: float) -> None:
        self._odometry[O_LAST_T] = value

    @property
    def max_tilt_rad(self) -> float:
        """Largest tilt over every monitored tick (arccos is monotonic: the loop keeps the smallest cosine)."""
        min_cos = self._odometry[O_MIN_COS_TILT]
        return max(self._max_tilt_python_rad, float(tilt_from_cos(min_cos)) if math.isfinite(min_cos) else 0.0)

    # ------------------------------------------------------------------ run
    def run(self) -> dict[str, Any]:
        from planner.policy import FlyTo, Land, ReturnToBase

        wall_start = time.perf_counter()
        sc = self.scenario
        rover = self.world.rover_body_id
        self._event("mission_start", sites=[s.name for s in sc.sites], base_xy=list(sc.base_xy),
                    goal_xy=list(sc.goal_xy), seed=sc.seed,
                    site_ground_m={s.name: list(self.world.site_ground_m[i]) for i, s in enumerate(sc.sites)},
                    # where the rover waits (null with it off): its pose until it drives (the Rerun export)
                    rover_m=None if rover < 0 else self.world.data.xpos[rover].tolist(),
                    rover_quat=None if rover < 0 else self.world.data.xquat[rover].tolist())
        self._event("plan", plan=self.plan.to_dict(), problem=self.problem.to_dict())
        outcome, landed_site, reason, error = "aborted", None, "", None
        node = self.plan.policy
        self._location = None  # None = base
        try:
            try:
                while True:
                    if isinstance(node, FlyTo):
                        self._node = node
                        try:
                            self._fly_to_site(node.site, self._location)
                        except PolicyChanged as change:  # the replanned policy goes elsewhere first
                            node, self._location = change.policy, HERE
                            continue
                        except SiteUnreachable as gone:  # as if sensed bad, from where the vehicle holds
                            self._unreachable(node.site, str(gone))
                            node, self._location = node.if_bad, HERE
                            continue
                        finally:
                            self._node = None
                        if self._policy_override is not None:  # replanned, on to the same site
                            node, self._policy_override = self._policy_override, None
                        self._location = node.site
                        good = self._sense(node.site, quick=False)
                        node = node.if_good if good else node.if_bad
                    elif isinstance(node, Land):
                        site = sc.sites[node.site]
                        if self._location != node.site:
                            self._node = node  # a remembered site: the policy is planned again at a replan too
                            try:
                                self._fly_to_site(node.site, self._location)
                            except PolicyChanged as change:
                                node, self._location = change.policy, HERE
                                continue
                            except SiteUnreachable as gone:  # no branch left for this either: go home
                                self._unreachable(node.site, str(gone))
                                self._return_to_base(HERE)
                                outcome, reason = "returned_to_base", f"{site.name} unreachable"
                                break
                            finally:
                                self._node = None
                            self._policy_override = None  # on to the same site: it lands there (after its check)
                            self._location = node.site
                            if not self._sense(node.site, quick=True):
                                # The policy assumed the remembered site is still good;
                                # with no branch left for this, go home.
                                self._return_to_base(self._location)
                                outcome, reason = "returned_to_base", f"{site.name} failed its quick check"
                                break
                        self._land_at_site(node.site)
                        outcome, landed_site, reason = "landed", site.name, "policy: land"
                        break
                    elif isinstance(node, ReturnToBase):
                        self._return_to_base(self._location)
                        outcome, reason = "returned_to_base", "every site sensed bad"
                        break
                    else:
                        raise TypeError(f"unknown policy node {node!r}")
            except FaultResponse as fault:
                outcome, reason = self._respond(fault)
            # Motors off: the monitors keep watching that it stays on its feet.
            self.flight.run_until(None, TOUCHDOWN_SETTLE_S, on_control=self._tap)
            if landed_site is not None:
                rover = self._drive_rover(sc.site_names.index(landed_site))
                if rover in ("timeout", "stuck", "error"):
                    outcome, reason = f"rover_{rover}", self.land2goal["reason"]
                elif rover == "unreachable_priced":  # landed as planned; the summary says how the rover fared
                    reason = f"{reason}; {self.land2goal['reason']}"
        except MissionEnded as end:
            outcome, reason = end.outcome, end.reason
            self._event("safety_stop", outcome=end.outcome, reason=end.reason)
        except KeyboardInterrupt as stop:
            # Ctrl-C, or SIGTERM turned into KeyboardInterrupt by the recorder: end
            # with the whole summary so far rather than a bare "aborted".
            outcome, reason = "aborted", "interrupted"
            error = f"{type(stop).__name__}: {stop}" if str(stop) else type(stop).__name__
        self._charge_open_leg()
        self._set_phase("done", None)
        self._event("fault_monitors", **self.fault_handling.margins())
        self._event("mission_end", outcome=outcome, landed_site=landed_site, reason=reason)
        summary = self._summary(outcome, landed_site, reason, time.perf_counter() - wall_start)
        return summary if error is None else summary | {"error": error}

    # ------------------------------------------------------------ faults
    def _respond(self, fault: FaultResponse) -> tuple[str, str]:
        """Act on a fault that stopped the policy: return to base, or come down where the vehicle is. A worse
        fault noticed meanwhile takes over (a return becomes a descent). The outcome and its reason."""
        self._course_changed = True
        while True:
            d = fault.detection
            self._charge_open_leg()
            self._event("fault_response", fault=d.kind, action=fault.action, phase=self.phase, target_site=self.target,
                        position_m=self.flight.estimate.position_m.tolist())
            try:
                if fault.action == "return":
                    d.response = f"returned to base from {self._where_now()}"
                    self._return_after_fault()
                    return "returned_to_base", f"{d.kind}: {d.evidence}; returned to base"
                d.response = f"controlled descent where it was ({self._where_now()})"
                self._emergency_descent()
                xy = self.touchdown_xyz
                d.response = f"controlled descent where it was: down at [{xy[0]:.1f}, {xy[1]:.1f}]"
                return "emergency_landed", f"{d.kind}: {d.evidence}; came down at [{xy[0]:.1f}, {xy[1]:.1f}]"
            except FaultResponse as worse:
                d.response += f", until {worse.detection.kind} at {worse.detection.t_s:.1f} s"
                fault = worse
            except MissionEnded as end:  # the response did not save it: the entry says so, never silently
                d.response += f"; then {end.outcome}: {end.reason}"
                raise

    def _where_now(self) -> str:
        p = self.flight.estimate.position_m
        what = f"{self.phase} {self.target}" if self.target else self.phase
        return f"{what}, [{p[0]:.1f}, {p[1]:.1f}, {p[2]:.1f}] m"

    def _return_after_fault(self) -> None:
        """Home from where the vehicle is: along the planned route when it is at a location's hover point,
        else on a path planned now on the in-flight map around every structure known so far, or, in a world
        without structures (no flight space), straight at the cruise floor (docs/faults.md)."""
        from controller.trajectory import CornerPath

        sc, terrain = self.scenario, self.world.terrain
        here = self.flight.estimate.position_m.copy()
        at = self._location
        if at != HERE:
            over = hover_point(sc, terrain, sc.base_xy if at is None else sc.sites[at].xy)
            if np.linalg.norm(here - over) < 2.0 * ARRIVAL_TOLERANCE_M:
                self._return_to_base(at)
                return
        if self.mapping is not None:
            self._return_to_base(HERE)
            return
        base = hover_point(sc, terrain, sc.base_xy)
        cruise_z = max(here[2], float(terrain.height_at(here[:2])) + sc.mission.cruise_height_m,
                       float(base[2]) + sc.mission.cruise_height_m - sc.mission.scan_height_m)
        waypoints = [here]
        if cruise_z - here[2] > 0.1:
            waypoints.append(np.array([here[0], here[1], cruise_z]))
        waypoints += [np.array([base[0], base[1], cruise_z]), base]
        self._set_phase("return", "base")
        start = self._measure_start()
        self._open_leg = start
        yaw0 = self.flight.estimate.yaw_rad
        ref = CornerPath(np.array(waypoints), yaw0, yaw0, start_time_s=self.flight.t, limits=path_limits(sc))
        self.flown_paths.append(np.array(waypoints))
        self.flight.set_reference(ref)
        settle = sc.mission.settle_time_s
        self._run_until(Reached(ref.end_time_s + settle, tuple(base), ARRIVAL_TOLERANCE_M),
                        ref.end_time_s - self.flight.t + settle + LEG_TIMEOUT_MARGIN_S, "reach base")
        self._descend(np.array([*sc.base_xy, self.world.base_ground_m[2]]), "base")
        self.costs.add("return2base", "fault->base", self._measured_since(start) + sc.planner.return2base_penalty)
        self._open_leg = None

    def _emergency_descent(self) -> None:
        """Straight down onto the prior map's terrain under the estimate, no funnel: the vehicle cannot go on."""
        here = self.flight.estimate.position_m
        ground = np.array([here[0], here[1], self.world.terrain.height_at(here[:2])])
        self._descend(ground, "emergency", funnel=None)

    def _hold_out_gust(self, where: str, over_xyz: np.ndarray, approach_z: float) -> None:
        """A gust burst during a descent: hold where the vehicle is until the monitor says it passed (or
        GUST_HOLD_MAX_S), then climb back over the point to descend again."""
        f, faults = self.flight, self.fault_handling
        d = faults.gust.burst
        t0 = f.t
        here = f.estimate.position_m.copy()
        height = float(here[2] - over_xyz[2])
        self._event("fault_response", fault="gust_burst", action="hold", where=where, height_m=height)
        while faults.gust_active and f.t - t0 < GUST_HOLD_MAX_S:
            f.hover(here, 0.5, on_control=self._tap)
        held = f.t - t0
        above = [over_xyz[0], over_xyz[1], approach_z]
        if not f.fly_to(above, on_control=self._tap, tolerance_m=0.2):
            raise MissionEnded("timeout", f"{where}: could not climb back over the touchdown point")
        f.hover(above, self.scenario.mission.settle_time_s, on_control=self._tap)
        if d is not None:
            passed = "the burst passed" if not faults.gust_active else f"no end to the burst in {GUST_HOLD_MAX_S:g} s"
            d.response = (f"held the descent at {where} {height:.1f} m up for {held:.1f} s until {passed}, "
                          f"then descended again")

    # ------------------------------------------------------------ legs
    def _fly_to_site(self, site_index: int, location: int | None) -> None:
        site = self.scenario.sites[site_index]
        target = hover_point(self.scenario, self.world.terrain, site.xy)
        self._set_phase("takeoff" if location is None else "cruise", site.name)
        route = self._route(location, site_index + 1, target)
        self._fly_leg(route, target, cost_kind="fly", where=f"{self._loc_name(location)}->{site.name}",
                      goal_index=site_index + 1)

    def _route(self, location: int | None, to: int, target_m: np.ndarray) -> Route:
        """The planned route from a location to location `to`; from where a policy replan left the vehicle,
        the path that replan found (or one found now on the in-flight map)."""
        if location != HERE:
            return self.routes.route(self._route_index(location), to)
        from controller.trajectory import CornerPath

        here = self.flight.estimate.position_m.copy()
        path = self._here_paths.get(to - 1) if to > 0 else None
        if path is None:
            path = self.mapping.path_from(here, to)
        if path is None:
            reason = f"no free path on the in-flight map to {self.routes.names[to]}"
            raise SiteUnreachable(reason) if to > 0 else MissionEnded("timeout", reason)
        waypoints = np.vstack([here, path, target_m])
        waypoints = waypoints[np.concatenate([[True], np.linalg.norm(np.diff(waypoints, axis=0), axis=1) > 1e-3])]
        trajectory = CornerPath(waypoints, 0.0, 0.0, limits=self._limits(),
                                clearance_fn=self.mapping.trajectory_clearance_fn(),
                                min_clearance_m=trajectory_clearance_m(self.scenario))
        straight = float(np.sum(np.linalg.norm(np.diff(waypoints, axis=0), axis=1)))
        return Route(waypoints, trajectory, straight)

    def _limits(self):
        """The path limits, the cruise speed capped so braking fits in the flight lidar's range."""
        limits = path_limits(self.scenario)
        if self.mapping is not None and self.mapping.speed_cap_mps() < limits.speed_mps:
            limits = dataclasses.replace(limits, speed_mps=self.mapping.speed_cap_mps())
        return limits

    def _return_to_base(self, location: int | None) -> None:
        base_xy = self.scenario.base_xy
        self._set_phase("return", "base")
        target = hover_point(self.scenario, self.world.terrain, base_xy)
        where = f"{self._loc_name(location)}->base"
        self._open_leg = self._measure_start()
        self._fly_leg(self._route(location, 0, target), target, cost_kind=None, where=where, goal_index=0)
        self._descend(np.array([*base_xy, self.world.base_ground_m[2]]), "base")
        flown = self._measured_since(self._open_leg)
        self.legs[-1]["flown_length_m"] = self.distance_m - self._open_leg[1]
        self.costs.add("return2base", where, flown + self.scenario.planner.return2base_penalty)
        self._open_leg = None

    def _fly_leg(self, route: Route, target_m: np.ndarray, cost_kind: str | None, where: str,
                 goal_index: int) -> None:
        """Fly `route`'s trajectory from where the vehicle is to `target_m` (the route's end, or
        the hover point above it when the route ends on the ground); location `goal_index` is where it
        goes (its entry on the planner's grid is where a replanned path ends)."""
        from controller.trajectory import CornerPath, unwrap_yaw

        start = self.flight.estimate.position_m.copy()
        yaw0 = self.flight.estimate.yaw_rad
        d = target_m[:2] - start[:2]
        heading = unwrap_yaw(yaw0, math.atan2(d[1], d[0])) if np.hypot(*d) > MIN_TURN_DISTANCE_M else yaw0
        # The planned waypoints (with any the clearance check inserted) are kept;
        # only the ends move to where the vehicle is and where it must stop.
        waypoints = route.trajectory.waypoints_m.copy()
        waypoints[0], waypoints[-1] = start, target_m
        t0 = self.flight.t
        ref = CornerPath(waypoints, yaw0, heading, start_time_s=t0, limits=self._limits())
        self.flown_paths.append(waypoints)
        leg_start = self._measure_start()
        if cost_kind is not None:
            self._open_leg = leg_start
        self.flight.set_reference(ref)
        if self.phase == "takeoff":
            self._cruise_from_z = float(waypoints[1, 2]) - ARRIVAL_TOLERANCE_M  # the climb ends at the first corner
        settle = self.scenario.mission.settle_time_s
        names = where.split("->")
        if self.mapping is not None:
            self._tap.watch.hook = self.mapping.hook  # the scans, in the compiled loop while the leg is flown
        first = True
        try:
            while True:
                # A route of the prior map through a structure seen earlier in the flight: replanned at the
                # first scan in the cruise. (A replanned trajectory was planned knowing it.)
                if self.mapping is not None and self.mapping.start_leg(ref, goal_index, self.flight.t) and first:
                    self._threat_pending = True
                    self.mapping.hook.ask_after_next_scan()
                first = False
                try:
                    self._run_until(Reached(ref.end_time_s + settle, tuple(target_m), ARRIVAL_TOLERANCE_M),
                                    ref.end_time_s - self.flight.t + settle + LEG_TIMEOUT_MARGIN_S,
                                    f"reach {names[-1]}")
                    break
                except LegThreat as threat:
                    ref = (self._cap_brake(ref, target_m, heading) if threat.cap
                           else self._replan_leg(target_m, heading))
                    self.flown_paths.append(ref.waypoints_m)
        except PolicyChanged:
            # The leg is given up where the vehicle braked: what was flown of it is charged.
            self.legs.append({"from": names[0], "to": names[1], "planned_length_m": route.length_m,
                              "flown_length_m": self.distance_m - leg_start[1],
                              "planned_cost": route.cost(self.scenario.planner.cost_model),
                              "straight_length_m": route.straight_length_m,
                              "planned_duration_s": route.duration_s, "flown_duration_s": self.flight.t - t0,
                              "waypoints_m": route.waypoints_m.round(3).tolist(), "given_up": True})
            if cost_kind is not None:
                self.costs.add(cost_kind, f"{where} (given up)", self._measured_since(self._open_leg))
                self._open_leg = None
            raise
        finally:
            if self.mapping is not None:
                self.mapping.end_leg()
                self._tap.watch.hook = None
        self.legs.append({"from": names[0], "to": names[1], "planned_length_m": route.length_m,
                          "flown_length_m": self.distance_m - leg_start[1],
                          "planned_cost": route.cost(self.scenario.planner.cost_model),
                          "straight_length_m": route.straight_length_m,
                          "planned_duration_s": route.duration_s, "flown_duration_s": self.flight.t - t0,
                          "waypoints_m": route.waypoints_m.round(3).tolist()})
        if cost_kind is not None:
            self.costs.add(cost_kind, where, self._measured_since(self._open_leg))
            self._open_leg = None

    def _replan_leg(self, target_m: np.ndarray, heading_rad: float):
        """The map changed near the rest of the leg: brake, plan the policy again (when flying to sense a site),
        then the leg again from where the brake stopped. Returns the new reference (a CornerPath)."""
        self._braking = True  # changes seen while braking, holding or planning are acted on after it
        try:
            return self._replan_leg_braking(target_m, heading_rad)
        finally:
            self._braking = False

    def _replan_leg_braking(self, target_m: np.ndarray, heading_rad: float):
        from controller.trajectory import CornerPath, TrajectoryError
        from planner.policy import FlyTo, Land
        from planner.replan import VehicleState

        f, mp = self.flight, self.mapping
        # From the reference's state, not the estimate's: the controller tracks the reference, and a brake
        # starting where the reference is keeps it continuous in position, velocity and acceleration.
        sp = f.setpoint
        t_seen, old_length = f.t, mp.remaining_length_m(f.t)
        start = sp.position_m.copy()
        # Flying to sense a site, the policy is planned again after the brake, from its stop point to every
        # open site: the leg's path comes from that search (one search and one index rebuild fewer a replan,
        # and it knows what was seen while braking).
        with_policy = self._node is not None
        leg = mp.replan_leg(f.t, VehicleState(start, sp.velocity_mps.copy(), sp.acceleration_mps2.copy()),
                            search=not with_policy)
        if not with_policy or not leg.ok:
            self._replan_event(mp.records[-1])
        self._fly_brake(leg.brake, sp.yaw_rad)
        stop = leg.brake.stop_m
        if with_policy and leg.ok:  # which site is best may have changed
            sensed = {self.scenario.site_names.index(k): v.outcome == "good" for k, v in self.sensed.items()}
            priced, plan_sensed, land2goal = self._priced_on_learned_ground(self._problem_now, sensed)
            policy, from_here, self._problem_now, changed = mp.replan_policy(
                f.t, priced, plan_sensed, stop, self._node, old_length)
            self._cost_at_policy_replan = self.cost_so_far()
            policy_record = mp.records[-1]
            if land2goal:
                policy_record = mp.records[-1] = dataclasses.replace(policy_record, land2goal=land2goal)
            leg = mp.finish_leg(t_seen, leg, old_length, start, from_here.get(self._node.site))
            self._replan_event(mp.records[-1])
            self._replan_event(policy_record)
            # a change seen while braking threatened the path given up; this one was found after it
            # (`path_clear` below checks it on the map as it is)
            self._threat_pending = False
            if changed:
                self._here_paths = from_here
                if not (isinstance(policy, (FlyTo, Land)) and policy.site == self._node.site):
                    raise PolicyChanged(policy)
                self._policy_override = policy
        holds = retries = 0
        while True:
            if leg.ok and self._threat_pending is False and not mp.path_clear(leg.path_m):
                self._threat_pending = True  # what was learned while braking blocks the path found before it
                retries += 1
                if retries > MAX_RETRIES:  # a path found on the map as it is, and still not clear: hold
                    leg = dataclasses.replace(leg, ok=False, reason="the path found is not clear of the map")
            if leg.ok and not self._threat_pending:
                waypoints = np.vstack([stop, leg.path_m[1:], target_m])
                keep = np.concatenate([[True], np.linalg.norm(np.diff(waypoints, axis=0), axis=1) > 1e-3])
                clearance_fn = mp.trajectory_clearance_fn()
                # Tracking error may have left the stop point a little nearer than the clearance: the
                # trajectory away from it keeps what the stop point has.
                keep_m = min(trajectory_clearance_m(self.scenario), float(clearance_fn(stop[None])[0]) - 0.01)
                try:
                    ref = CornerPath(waypoints[keep], float(f.estimate.yaw_rad), heading_rad, start_time_s=f.t,
                                     limits=self._limits(), clearance_fn=clearance_fn, min_clearance_m=keep_m)
                    f.set_reference(ref)
                    return ref
                except TrajectoryError as exc:
                    leg = dataclasses.replace(leg, ok=False, reason=f"no smooth trajectory: {exc}")
            if not leg.ok:  # no safe trajectory: hover where the brake stopped, then look again
                self._event("replan_failed", reason=leg.reason)
                if holds >= MAX_HOLDS:
                    reason = f"no safe path after {holds} holds: {leg.reason}"
                    raise SiteUnreachable(reason) if self._node is not None else MissionEnded("timeout", reason)
                holds += 1
                hold = f.setpoint.position_m.copy()
                mp.hook.look(np.array([f.t]), hold[None])
                f.hover(hold, HOLD_S, on_control=self._tap)
            # Seen while braking or holding: plan again from rest on the map as it now is.
            self._threat_pending = False
            leg = mp.replan_leg(f.t, VehicleState.at_rest(f.setpoint.position_m.copy()))
            self._replan_event(mp.records[-1])
            stop = leg.brake.stop_m

    def _priced_on_learned_ground(self, problem, sensed: dict[int, bool]):
        """The problem with the rover's land2goal of every open site priced on the ground as the flight has
        mapped it (`FlightMapping.ground_with_learned`: the prior's grid with the learned cells that stand on
        the ground), for the policy replan: a structure the prior lacks across a site's drive to the goal
        makes that site dearer, and may make another the better one. Returns (problem, the sensed outcomes
        the policy is planned with, {site name: [planned land2goal, now]} for the sites priced otherwise than
        in the mission's plan). A site the rover can no longer reach costs `rover.unreachable_penalty`; without
        one it is planned as bad (landing there delivers nothing), unless that leaves no site open."""
        from sim.mission.rover import drive_cost, drives_on

        sc, ground = self.scenario, self.routes.ground
        if ground is None or self.mapping is None:
            return problem, sensed, {}
        grid = self.mapping.ground_with_learned(ground.grid)
        if grid is ground.grid:  # nothing learned stands on the ground: the drives are the planned ones
            return problem, sensed, {}
        open_sites = [i for i in range(len(sc.sites)) if sensed.get(i) is not False]
        priced = [i for i in open_sites if sc.sites[i].land2goal_cost is None]
        drives = drives_on(sc, ground, grid, self.routes.prior_map, priced)
        land2goal = np.array(problem.land2goal_cost, float)
        cut = []
        for i, drive_m in drives.items():
            if math.isfinite(drive_m):
                land2goal[i] = drive_cost(sc, drive_m)
            elif sc.rover.unreachable_penalty is not None:
                land2goal[i] = sc.rover.unreachable_penalty
            else:
                cut.append(i)
        plan_sensed = dict(sensed)
        if cut and len(cut) < len(open_sites):
            plan_sensed.update({i: False for i in cut})
        else:
            cut = []
        planned = self.problem.land2goal_cost
        changes = {sc.sites[i].name: [float(planned[i]), None if i in cut else float(land2goal[i])]
                   for i in priced if i in cut or abs(land2goal[i] - planned[i]) > 1e-9}
        return dataclasses.replace(problem, land2goal_cost=land2goal), plan_sensed, changes

    def _cap_brake(self, ref, target_m: np.ndarray, heading_rad: float):
        """The reference was too fast to brake inside the range seen free along it (`flight_kernel.cap_check`):
        brake to rest now (within that range: the check runs a scan period ahead), then fly the rest of the
        leg's waypoints from the stop point. A change seen meanwhile is replanned as any other."""
        from controller.trajectory import CornerPath, TrajectoryError
        from planner.replan import VehicleState, brake_to_rest

        f, mp = self.flight, self.mapping
        sp = f.setpoint
        speed = float(np.linalg.norm(sp.velocity_mps))
        vmax, v_safe, seen_m = mp.hook.cap_reading()
        self.speed_cap_brakes += 1
        self._event("speed_cap", speed_mps=speed, reference_speed_mps=vmax, cap_mps=v_safe, seen_free_m=seen_m)
        self._braking = True
        try:
            brake = brake_to_rest(VehicleState(sp.position_m.copy(), sp.velocity_mps.copy(),
                                               sp.acceleration_mps2.copy()), self.scenario.mission.max_accel_mps2)
            self._fly_brake(brake, sp.yaw_rad)
            stop = f.setpoint.position_m.copy()
            waypoints = _rest_of(ref.waypoints_m, stop, target_m)
            if speed < CAP_REST_MPS:
                # At rest and still not seen: look along the path a while; repeatedly so, the path runs where no
                # scanner looks from here.
                self._cap_rest_brakes += 1
                mp.hook.look(np.array([f.t, f.t + 1.0]), waypoints[:2] if len(waypoints) > 1 else waypoints)
                f.hover(stop, CAP_LOOK_S, on_control=self._tap)
                if self._cap_rest_brakes >= CAP_MAX_REST_BRAKES:
                    self._cap_rest_brakes = 0
                    mp.hook.suspend_cap(f.t + CAP_SUSPEND_S)
                    self._event("speed_cap_suspended", seconds=CAP_SUSPEND_S)
            else:
                self._cap_rest_brakes = 0
        finally:
            self._braking = False
        if self._threat_pending:  # the map changed near the path while braking: replanned from rest
            return self._replan_leg(target_m, heading_rad)
        clearance_fn = mp.trajectory_clearance_fn()
        keep_m = min(trajectory_clearance_m(self.scenario), float(clearance_fn(stop[None])[0]) - 0.01)
        try:
            new = CornerPath(waypoints, float(f.estimate.yaw_rad), heading_rad, start_time_s=f.t,
                             limits=self._limits(), clearance_fn=clearance_fn, min_clearance_m=keep_m)
        except TrajectoryError:
            return self._replan_leg(target_m, heading_rad)
        f.set_reference(new)
        return new

    def _fly_brake(self, brake, yaw_rad: float) -> None:
        """Fly the brake to rest; changes seen meanwhile are kept for after it."""
        ref = BrakeReference(brake, yaw_rad, self.flight.t)
        self.flight.set_reference(ref)
        times = np.append(np.arange(ref.end_time_s - brake.duration_s, ref.end_time_s, 0.1), ref.end_time_s)
        self.mapping.hook.look(times, np.array([ref.sample(float(t)).position_m for t in times]))
        self._run_until(Reached(ref.end_time_s), brake.duration_s + SWEEP_TIMEOUT_MARGIN_S, "brake")

    def _replan_event(self, r) -> None:
        fields = {"t": r.t_s, "scope": r.scope, "old_length_m": r.old_length_m,
                  "new_length_m": r.new_length_m if math.isfinite(r.new_length_m) else None,
                  "planning_time_s": r.planning_time_s, "target_site": self.target}
        if r.policy is not None:
            fields["policy"] = r.policy
        if r.land2goal:
            fields["land2goal"] = r.land2goal
        if not r.ok:
            fields["reason"] = r.reason
        self.message = f"replan ({r.scope})"
        self._event("replan", **fields)

    def _charge_open_leg(self) -> None:
        """A leg cut short (Ctrl-C, a safety stop) still cost what was flown of it."""
        if self._open_leg is not None:
            self.costs.add("fly", f"{self.target or '?'} (unfinished)", self._measured_since(self._open_leg))
            self._open_leg = None

    def _route_index(self, location: int | None) -> int:
        return 0 if location is None else location + 1

    def _measure_start(self) -> tuple[float, float]:
        return self.flight.t, self.distance_m

    def _measured_since(self, start: tuple[float, float]) -> float:
        """Flight since `start` in the planner's cost model: metres flown or seconds."""
        t0, d0 = start
        return self.distance_m - d0 if self.scenario.planner.cost_model == "length" else self.flight.t - t0

    # ------------------------------------------------------------ sensing
    def _unreachable(self, site_index: int, reason: str) -> None:
        """A site no safe path reaches is bad, as a sensed one (the policy's replans and branches take it so);
        paths a policy replan found from elsewhere no longer start where the vehicle is."""
        site = self.scenario.sites[site_index]
        self.sensed[site.name] = SiteRecord(site.name, "bad", f"unreachable: {reason}", site.truth)
        self._here_paths = {}
        self.message = f"{site.name}: unreachable ({reason})"
        self._event("site_unreachable", site=site.name, reason=reason)
        self._event("decision", site=site.name, outcome="bad")

    def _sense(self, site_index: int, quick: bool) -> bool:
        from perception.assess import assess_site
        from perception.elevation import ElevationMap

        sc = self.scenario
        site = sc.sites[site_index]
        m = sc.mission
        self._set_phase("quicksense" if quick else "sense", site.name)
        if not quick:
            self.visited.append(site.name)
        # Returns from above half the scan height (a ceiling, an overhang) are not the site's ground.
        ground_z = float(self.world.site_ground_m[site_index][2])
        emap = ElevationMap(site.xy, half_size_m=sc.world.pad_radius_m, max_z_m=ground_z + 0.5 * m.scan_height_m)
        self._event("sense_start", site=site.name, quick=quick)
        # A quick check is one sweep, never repeated; a full sense may re-scan
        # (sweeping back) while the site is undecidable.
        sweeps, direction, scans = 0, 1.0, 0
        rescans = 0 if quick else m.max_rescans
        while True:
            self.fault_handling.start_sweep()
            scans += self._sweep(emap, direction * math.radians(m.sweep_deg), m.sweep_time_s)
            sweeps += 1
            assessment = assess_site(emap, site.xy, self.footprint, self.assess_config)
            # A lidar that cannot be trusted leaves the site undecidable, whatever its points say.
            unsensed = self.fault_handling.sweep_verdict(
                self.flight.t, self._sweep_points(), site.xy, sc.world.pad_radius_m, self.world.terrain, site.name)
            undecidable = bool(assessment.undecidable) or unsensed is not None
            why = unsensed or assessment.reason
            if not undecidable or sweeps > rescans:
                break
            self._event("rescan", site=site.name, reason=why)
            direction = -direction
        good = bool(assessment.landable) and not undecidable
        reason = assessment.reason or "landable"
        if undecidable:
            reason = f"undecidable after {sweeps - 1} re-scan(s): {why}"
        kind, cost = ("quicksense", site.quicksense_cost) if quick else ("sense", site.sense_cost * sweeps)
        self.costs.add(kind, site.name, cost)
        record = SiteRecord(site.name, "good" if good else "bad", reason, site.truth)
        self._touchdown_target = np.asarray(assessment.touchdown_xyz, float) if good else None
        if not quick:
            self.sensed[site.name] = record
            self.assessments[site.name] = (emap, assessment)
        self.message = f"{site.name}: {'good' if good else 'bad'} ({reason})"
        self._event("site_assessed", site=site.name, quick=quick, landable=good, reason=reason,
                    undecidable=undecidable, sweeps=sweeps, scans=scans,
                    metrics=dict(assessment.metrics), truth=site.truth,
                    perceived_equals_truth=record.perceived_equals_truth)
        self._event("decision", site=site.name, outcome=record.outcome)
        return good

    def _sweep(self, emap, span_rad: float, duration_s: float) -> int:
        """Yaw through `span_rad` over the hover point, scanning every scan period."""
        from controller.trajectory import MinJerkPath

        f = self.flight
        here = f.setpoint.position_m.copy()
        yaw0 = f.estimate.yaw_rad
        t0 = f.t
        ref = MinJerkPath([here, here], [yaw0, yaw0 + span_rad], start_time_s=t0, durations_s=[duration_s])
        f.set_reference(ref)
        sweep = _SweepScans(emap, t0, self.lidar.config.scan_period_s, ref.end_time_s)
        self._sweep_state = sweep
        self._last_sweep = sweep
        self._video_scans = []
        try:
            self._run_until(Reached(ref.end_time_s), duration_s + SWEEP_TIMEOUT_MARGIN_S, "sweep")
        finally:
            self._sweep_state = None
            if self.recorder is not None and sweep.saved and hasattr(self.recorder, "sweep"):
                self.recorder.sweep(f.t, self.target, sweep.saved)
        return sweep.scans

    def _sweep_points(self) -> np.ndarray:
        saved = self._last_sweep.saved
        return np.concatenate([points for _, points, _ in saved]) if saved else np.zeros((0, 3))

    def _fire_scans(self, t_s: float, pose_fn, true_pose_fn=None) -> None:
        """The sweep's scans due at tick `t_s`: `pose_fn` the tick's state estimate, `true_pose_fn`
        the vehicle's true motion from that tick (None: from the world now, the tick itself)."""
        sweep = self._sweep_state
        while sweep.next_s + sweep.period_s <= t_s and sweep.next_s < sweep.end_s:
            scan = self.lidar.scan(self.world.data, sweep.next_s, pose_fn, true_pose_fn)
            sweep.emap.add_scan(scan)
            self.fault_handling.scan(sweep.next_s, scan.ranges_m)
            self._video_scans.append(scan.points_m[::VIDEO_SCAN_STRIDE])
            del self._video_scans[:-VIDEO_SCANS_SHOWN]
            sweep.saved.append((sweep.next_s, scan.points_m, scan.origin_m))
            sweep.next_s += sweep.period_s
            sweep.scans += 1

    def _take_snapshots(self, snapshots: np.ndarray) -> None:
        """Ticks of the compiled loop that had scans due: fire them from each tick's snapshot."""
        from perception.lidar import constant_twist_pose_fn
        from perception.pose import Pose

        c = SNAPSHOT_COLUMNS
        for snap in snapshots.copy():
            t = float(snap[c["time_s"]])
            # as `_estimated_pose_fn` and `Lidar.true_pose_fn` build them at the tick
            pose_fn = constant_twist_pose_fn(
                Pose(snap[c["estimate_position_m"]], snap[c["estimate_quat"]]), snap[c["estimate_velocity_mps"]],
                snap[c["estimate_body_rates_radps"]], float(snap[c["estimate_time_s"]]))
            twist = snap[c["twist"]]
            true_pose_fn = constant_twist_pose_fn(Pose(snap[c["position_m"]], snap[c["quat"]]), twist[3:], twist[:3], t,
                                                  body_rates=False)
            self._fire_scans(t, pose_fn, true_pose_fn)

    def _estimated_pose_fn(self):
        """The body pose the state estimate gives, moved on with its velocity and body rates."""
        from perception.lidar import constant_twist_pose_fn
        from perception.pose import Pose

        est = self.flight.estimate
        return constant_twist_pose_fn(Pose(est.position_m.copy(), est.quaternion_wxyz.copy()),
                                      est.velocity_mps.copy(), est.body_rate_radps.copy(), est.time_s)

    # ------------------------------------------------------------ landing
    def _land_at_site(self, site_index: int) -> None:
        site = self.scenario.sites[site_index]
        target = self._touchdown_target if self._touchdown_target is not None else \
            self.world.site_ground_m[site_index]
        self._descend(target, site.name)
        self.costs.add("land", site.name, site.land_cost)
        # land2goal is charged by `_drive_rover`, with what the rover drove.

    def _descend(self, ground_xyz: np.ndarray, where: str, funnel: DescentFunnel | None | str = "guard") -> None:
        """Down onto `ground_xyz`, guarded by the descent funnel (`funnel` None: unguarded)."""
        from sim.physics.flight import LandResult

        self._set_phase("land", where)
        self._event("land_start", target=where, touchdown_target_m=list(ground_xyz))
        ground_xyz = np.asarray(ground_xyz, float)
        funnel = self.descent_funnel if funnel == "guard" else funnel
        attempt = 1
        gust = self.fault_handling.gust
        held = None  # the burst last waited out: each is waited out once (at most GUST_HOLD_MAX_S)
        while True:
            approach_z = float(self.flight.estimate.position_m[2])
            # not into a burst already noticed: wait it out first
            if self.fault_handling.gust_active and gust.burst is not held:
                held = gust.burst
                self._hold_out_gust(where, ground_xyz, approach_z)
                continue
            try:
                result = self.flight.descend(ground_xyz, on_control=self._tap, max_time_s=LANDING_TIMEOUT_S,
                                             funnel=funnel)
            except FaultResponse as fault:
                if fault.action != "hold":
                    raise
                held = gust.burst
                self._hold_out_gust(where, ground_xyz, approach_z)
                continue
            if result == LandResult.LANDED:
                break
            if result == LandResult.TIMEOUT:
                raise MissionEnded("timeout", f"no touchdown detected at {where}")
            # blown off by a burst noticed: wait it out, no try lost
            if self.fault_handling.gust_active and gust.burst is not held:
                continue
            here = self.flight.estimate.position_m
            error_m = float(math.hypot(here[0] - ground_xyz[0], here[1] - ground_xyz[1]))
            height_m = float(here[2] - ground_xyz[2])
            bound_m = funnel.bound_m(height_m - self.world.rest_height_m)
            self._event("descent_off_point", where=where, attempt=attempt, error_m=error_m, bound_m=bound_m,
                        height_m=height_m, climb_back=attempt <= MAX_REAPPROACHES)
            if attempt > MAX_REAPPROACHES:
                raise MissionEnded("landing_aborted",
                                   f"{where}: {attempt} descents left the descent funnel (the last {error_m:.2f} m off "
                                   f"the touchdown point at {height_m:.2f} m, against {bound_m:.2f} m there)")
            # Back up to where the descent began, over the point, settled: then descend again. (Not back over
            # the point low down: in a gale that tipped the vehicle over.)
            above = [ground_xyz[0], ground_xyz[1], approach_z]
            if not self.flight.fly_to(above, on_control=self._tap, tolerance_m=0.2):
                raise MissionEnded("timeout", f"{where}: could not climb back over the touchdown point")
            self.flight.hover(above, self.scenario.mission.settle_time_s, on_control=self._tap)
            attempt += 1
        self.touchdown_xyz = self.world.data.xpos[self.world.vehicle_body_id].copy()
        self.touchdown_xyz[2] -= self.world.rest_height_m
        self.touchdown_error_m = float(np.linalg.norm(self.touchdown_xyz[:2] - ground_xyz[:2]))
        self._event("touchdown", where=where, position_m=list(self.touchdown_xyz),
                    error_m=self.touchdown_error_m)
        self._set_phase("landed", where)

    # ------------------------------------------------------------ the rover
    def _drive_rover(self, site_index: int) -> str:
        """The rover drives from the goal to the touchdown point (planned again to the measured point) and
        stops `rover.stop_distance_m` short of the vehicle; land2goal = factor x what it drove (length or
        time). Returns its outcome: arrived | timeout | stuck | error (impossible odometry) | disabled |
        unreachable_priced (no path, as planned: the plan priced the site's drive as unreachable)."""
        from controller.pursuit import PursuitConfig
        from planner.ground import drive_paths
        from sim.mission.rover import drive_cost, drive_length_m
        from sim.physics.rover import ROVER_ACTUATORS, ROVER_PREFIX, Drive
        from sim.world.geometry import blocked_pads

        sc, w = self.scenario, self.world
        site = sc.sites[site_index]
        touchdown = self.touchdown_xyz[:2].copy()
        ground = self.routes.ground
        if ground is None or w.rover_body_id < 0:
            self.land2goal = {"planned_m": math.dist(tuple(touchdown), sc.goal_xy), "driven_m": None,
                              "drive_time_s": None, "outcome": "disabled", "reason": ""}
            self.costs.add("land2goal", site.name, land2goal_cost(sc, site, touchdown))
            return "disabled"
        # From where the rover stands, around the pads of every other site not sensed good: what made
        # a site bad, or the unknown contents of one never sensed, may stop the rover too. A pad next to
        # where the rover stands (or must reach) is closed only as far as leaves it room there.
        start = w.data.xpos[w.rover_body_id][:2].copy()
        # Round what the flight learned stands on the ground too (a structure the prior lacks): the prior's
        # ground path may cross it (with a correct prior this is the prior's grid itself).
        learned = ground.grid if self.mapping is None else self.mapping.ground_with_learned(ground.grid)
        grid = learned
        for i, s in enumerate(sc.sites):
            if i == site_index or (s.name in self.sensed and self.sensed[s.name].outcome == "good"):
                continue
            centre = w.site_ground_m[i][:2]
            room_m = min(math.dist(centre, start), math.dist(centre, touchdown)) - ground.inflation_m \
                - 2.0 * grid.cell_m
            if min(sc.world.pad_radius_m, room_m) > 0.0:
                grid = blocked_pads(grid, [centre], min(sc.world.pad_radius_m, room_m))
        found = drive_paths(ground.index_for(grid), start, [touchdown], ("rover", site.name))
        if found.paths_m[0] is None and grid is not learned:  # the pads close the way: drive across them
            found = drive_paths(ground.index_for(learned), start, [touchdown], ("rover", site.name))
        path = found.paths_m[0]
        if path is None:
            self.costs.add("land2goal", site.name, land2goal_cost(sc, site, touchdown, routes=self.routes))
            if not ground.reachable(site_index):
                # Planned unreachable: the plan priced this in (rover.unreachable_penalty or the site's
                # land2goal_cost stood in for the drive) and chose the site anyway. Not a failure.
                priced = "the site's land2goal_cost" if site.land2goal_cost is not None else \
                    "rover.unreachable_penalty"
                self.land2goal = {"planned_m": None, "driven_m": 0.0, "drive_time_s": 0.0,
                                  "outcome": "unreachable_priced",
                                  "reason": f"rover: {found.reasons[0]}; planned so, priced with {priced}"}
                self._event("rover_end", site=site.name, **self.land2goal)
                return "unreachable_priced"
            # planned reachable, but the touchdown point (or the way to it) is not
            self.land2goal = {"planned_m": None, "driven_m": 0.0, "drive_time_s": 0.0, "outcome": "stuck",
                              "reason": f"rover: {found.reasons[0]}"}
            self._event("rover_end", site=site.name, **self.land2goal)
            return "stuck"
        route_xy, planned_m = drive_length_m(path, self.routes.prior_map, sc.rover.stop_distance_m)  # as planned
        ground_z = w.terrain.heights_at(route_xy) + 0.05
        self.flown_paths.append(np.column_stack([route_xy, ground_z]))
        ctrl = [mujoco.mj_name2id(w.model, mujoco.mjtObj.mjOBJ_ACTUATOR, ROVER_PREFIX + n) for n in ROVER_ACTUATORS]
        d, body = w.data, w.rover_body_id
        t0 = self.flight.t
        # The pursuit cuts a corner by no more than the clearance the planner kept from the obstacles there.
        budget = planned_m / sc.rover.speed_mps + sc.rover.timeout_margin_s
        drive = Drive(d, body, ctrl, route_xy, PursuitConfig(cruise_speed_mps=sc.rover.speed_mps,
                                                             max_corner_cut_m=sc.rover.clearance_m), t0,
                      self.flight.control_period_s, track_s=budget)
        self.land2goal = {"planned_m": planned_m, "driven_m": 0.0, "drive_time_s": 0.0, "outcome": "timeout",
                          "reason": ""}
        self._set_phase("drive", site.name)
        w.rover_parked(False)
        self._event("rover_start", site=site.name, planned_m=planned_m, path_m=route_xy.round(3).tolist())
        self._tap.watch.hook = drive  # each control tick drives, after the mission's own work
        self._open_drive = (drive, t0)
        try:
            self.flight.run_until(drive, budget, on_control=self._tap)
        finally:
            self._tap.watch.hook = None
            self._open_drive = None
            if self.recorder is not None:  # the rover's track, an interrupted drive's too (docs/recording.md)
                t_s, position_m, quat = drive.track()
                self.recorder.telemetry_series(rover_time_s=t_s, rover_position_m=position_m,
                                               rover_attitude_quat=quat)
            d.ctrl[ctrl] = 0.0  # brake
            elapsed = self.flight.t - t0
            outcome = "error" if drive.impossible else "arrived" if drive.arrived else (
                "timeout" if elapsed >= budget - 1e-6 else "stuck")
            if outcome == "error":
                reason = (f"rover: impossible odometry, {drive.driven_m:.1f} m in {elapsed:.1f} s (top speed "
                          f"{drive.top_speed_mps:.1f} m/s): the simulation diverged; the drive is not priced")
            elif outcome == "timeout":
                reason = f"rover: not at {site.name} within {budget:.0f} s"
            elif outcome == "stuck":
                reason = (f"rover: stuck {math.dist(tuple(d.xpos[body][:2]), tuple(route_xy[-1])):.1f} m short "
                          f"of {site.name}")
            else:
                reason = ""
            self.land2goal.update(driven_m=drive.driven_m, drive_time_s=elapsed, outcome=outcome, reason=reason)
        if outcome != "error":  # a diverged simulation measured nothing: no cost is made of it
            self.costs.add("land2goal", site.name, drive_cost(sc, drive.driven_m, elapsed))
        self._event("rover_end", site=site.name, **{k: v for k, v in self.land2goal.items()})
        self._set_phase("landed", site.name)
        return outcome

    # ------------------------------------------------------------ loop taps
    def _run_until(self, predicate, max_time_s: float, what: str) -> None:
        if not self.flight.run_until(predicate, max_time_s, on_control=self._tap):
            raise MissionEnded("timeout", f"{what}: not done within {max_time_s:.1f} s")

    def _on_control(self, flight) -> None:
        d, w = self.world.data, self.world
        t = flight.t
        self._monitor(t)
        if self._cruise_from_z is not None and flight.estimate.position_m[2] >= self._cruise_from_z:
            self._cruise_from_z = None
            self._set_phase("cruise", self.target)
        if self._sweep_state is not None:
            self._fire_scans(t, self._estimated_pose_fn())
        pos = self._vehicle_xpos
        mp = self.mapping
        if mp is not None:
            mp.track(pos)
        step = float(np.linalg.norm(pos - self._last_position))
        dt = t - self._last_t
        thrust = np.asarray(flight.motor_thrusts_n, float)
        if self._airborne:
            self.distance_m += step
            self.airborne_s += dt
            # ideal induced power of each rotor (momentum theory): T^1.5 / sqrt(2 rho A)
            self.energy_j += dt * float(np.sum(np.maximum(thrust, 0.0) ** 1.5)) / math.sqrt(
                2.0 * AIR_DENSITY_KGPM3 * w.rotor_disc_area_m2)
        self._last_position[:] = pos
        self._last_t = t
        if self.recorder is not None:
            self._record(flight, t, thrust)
        if self.progress is not None and t >= self._next_progress_t:
            self.progress(self.phase, t)
            self._next_progress_t = t + 1.0
        faults = self.fault_handling
        faults.take_tick(flight, self._flying)
        if t >= faults.next_python_s:
            faults.next_python_s = t + MONITOR_PERIOD_S
        faults.act(self.phase, self.target, flight.descending)

    def _after_scan(self, hook) -> None:
        """A flight scan the compiled loop made needs Python (sim/inflight/scan_hook.py): what it found is
        mapped, and a change within the clearance of the rest of the leg ends the run (LegThreat), except
        while braking, holding or planning (kept pending, acted on after it)."""
        mp = self.mapping
        cap = hook.cap_hit
        if mp.after_scan(hook):
            self._threat_pending = True
        if mp.last_new_cells_m is not None and self.recorder is not None:
            self._event("map_learned", cells_m=mp.last_new_cells_m.round(2).tolist(), cell_m=mp.live.cell_m)
        if self._threat_pending and not self._braking:
            self._threat_pending = False
            raise LegThreat()
        if cap and not self._braking:
            raise LegThreat(cap=True)

    def _monitor(self, t: float) -> None:
        m, d = self.world.model, self.world.data
        if self._qpos @ self._qpos_zeros != 0.0 or self._qvel @ self._qvel_zeros != 0.0:
            raise MissionEnded("crashed", "non-finite simulation state")
        if d.ncon:
            self._tap.watch.learn_contacts(d)
            pairs = d.contact.geom[:d.ncon]
            hit = ((self._body_geom[pairs] & ~self._vehicle_geom[pairs[:, ::-1]])
                   | (self._vehicle_geom[pairs] & self._structure_geom[pairs[:, ::-1]]))
            if hit.any():
                k, side = np.argwhere(hit)[0]
                g, other = pairs[k, side], pairs[k, 1 - side]
                raise MissionEnded("crashed", f"body contact: {m.geom(g).name} hit {m.geom(other).name or other}")
        if self._clearance is not None:
            self._clearance.update()
        tilt = float(tilt_rad(self._vehicle_xquat))
        self._max_tilt_python_rad = max(self._max_tilt_python_rad, tilt)
        if tilt > self.tilt_limit_rad:
            raise MissionEnded("crashed", f"tilt {math.degrees(tilt):.0f} deg beyond the limit")
        if not self.scenario.world.contains((self._vehicle_xpos[0], self._vehicle_xpos[1])):
            raise MissionEnded("crashed", "left the map")
        if t > self.scenario.mission.time_limit_s:
            raise MissionEnded("timeout", f"time limit {self.scenario.mission.time_limit_s:.0f} s")

    def _refresh_watch(self, w: np.ndarray) -> None:
        """The compiled loop's copy of `_on_control`'s tests: a tick passing all of them needs no Python."""
        sc = self.scenario
        w[W_TIME_LIMIT] = sc.mission.time_limit_s
        w[W_HALF_X], w[W_HALF_Y] = sc.world.half_extent_m
        w[W_COS_TILT] = math.cos(self.tilt_limit_rad)
        frame_due = getattr(self.recorder, "frame_due_from_s", 0.0) if self.recorder is not None else math.inf
        progress_due = self._next_progress_t if self.progress is not None else math.inf
        sweep = self._sweep_state
        scan_due = math.inf if sweep is None or sweep.next_s >= sweep.end_s else sweep.next_s + sweep.period_s
        w[W_NEXT_PYTHON_T] = min(frame_due, progress_due, math.inf if self._scan_from_snapshots else scan_due,
                                 self.fault_handling.next_python_s)
        if sweep is None or not self._scan_from_snapshots:
            w[W_SCAN_END] = -math.inf
        else:
            w[W_SCAN_NEXT], w[W_SCAN_PERIOD], w[W_SCAN_END] = sweep.next_s, sweep.period_s, sweep.end_s
        w[W_CRUISE_FROM_Z] = self._cruise_from_z if self._cruise_from_z is not None else math.inf
        w[W_AIRBORNE] = self._airborne

    def _take_rows(self, rows: np.ndarray) -> None:
        """Ticks the compiled loop did: their energy and telemetry."""
        columns = {name: rows[:, at] for name, at in ROW_COLUMNS.items()}
        if self.mapping is not None:
            self.mapping.track(columns["position_m"])
        self.fault_handling.take_rows(rows, self._flying)
        if self._airborne:
            # per tick as `_on_control` adds it: dt * sum(T^1.5) / sqrt(2 rho A), summed in tick order
            thrust = np.ascontiguousarray(np.maximum(columns["motor_thrust_n"], 0.0))
            increments = columns["dt_s"] * np.sum(thrust ** 1.5, axis=1) / math.sqrt(
                2.0 * AIR_DENSITY_KGPM3 * self.world.rotor_disc_area_m2)
            for increment in increments.tolist():
                self.energy_j += increment
        if self.recorder is not None:
            c = columns  # the fields and order of `_record`
            self.recorder.telemetry_rows(
                c["time_s"], position_m=c["position_m"], velocity_mps=c["velocity_mps"],
                attitude_quat=c["attitude_quat"], body_rates_radps=c["body_rates_radps"],
                setpoint_position_m=c["setpoint_position_m"], setpoint_velocity_mps=c["setpoint_velocity_mps"],
                setpoint_yaw_rad=c["setpoint_yaw_rad"], motor_thrust_n=c["motor_thrust_n"], phase=self.phase,
                estimate_position_m=c["estimate_position_m"], wind_mps=c["wind_mps"])

    @property
    def _airborne(self) -> bool:
        return self.phase not in ("idle", "landed", "drive", "done")

    @property
    def _flying(self) -> bool:
        """Off the ground under control: what the thrust and wind monitors can read."""
        return self._airborne and self.flight.armed and self.flight.landing_stage == 0

    def _record(self, flight, t: float, thrust: np.ndarray) -> None:
        d = self.world.data
        sp = flight.setpoint
        qvel_adr = flight.vehicle.qvel_adr
        self.recorder.telemetry(
            t,
            # views: the recorder copies each sample into its own arrays
            position_m=self._vehicle_xpos,
            velocity_mps=self._qvel[qvel_adr:qvel_adr + 3],
            attitude_quat=self._vehicle_xquat,
            body_rates_radps=self._qvel[qvel_adr + 3:qvel_adr + 6],
            setpoint_position_m=sp.position_m, setpoint_velocity_mps=sp.velocity_mps,
            setpoint_yaw_rad=sp.yaw_rad, motor_thrust_n=thrust, phase=self.phase,
            estimate_position_m=flight.estimate.position_m,
            wind_mps=flight.wind_mps,
        )
        if self.recorder.frame_due(t):
            self.recorder.frame(d, self._hud(),
                                scan_points=np.concatenate(self._video_scans) if self._video_scans else None)

    def cost_so_far(self) -> float:
        """actual_cost as it stands now: what is charged, plus the leg in flight and the drive under way
        (their costs are charged when they end; the HUD's cost bar must not leave them out meanwhile)."""
        cost = self.costs.actual
        if self._open_leg is not None:
            cost += self._measured_since(self._open_leg)
        if self._open_drive is not None:
            from sim.mission.rover import drive_cost

            drive, t0 = self._open_drive
            cost += drive_cost(self.scenario, drive.driven_m, self.flight.t - t0)
        return cost

    def _hud(self):
        from sim.record.recorder import HudState, SiteHud

        sites = tuple(SiteHud(s.name, s.p_good, self.sensed[s.name].outcome if s.name in self.sensed else "unknown",
                              position_m=tuple(self.world.site_ground_m[i]))
                      for i, s in enumerate(self.scenario.sites))
        return HudState(phase=self.phase, target_site=self.target, sites=sites,
                        expected_cost=float(self.plan.expected_cost), accumulated_cost=self.cost_so_far(),
                        message=self.message, title=self.scenario.name,
                        planned_paths_m=tuple(self.flown_paths),
                        learned_cells_m=None if self.mapping is None else self.mapping.learned_cells_m())

    # ------------------------------------------------------------ bookkeeping
    def _set_phase(self, phase: str, target: str | None) -> None:
        self.phase, self.target = phase, target
        self._event("phase", phase=phase, target_site=target)

    def _event(self, kind: str, **fields) -> None:
        if self.recorder is not None:
            self.recorder.event(self.flight.t, kind, **fields)

    def _loc_name(self, location: int | None) -> str:
        if location == HERE:
            return "here"
        return "base" if location is None else self.scenario.sites[location].name

    def _summary(self, outcome: str, landed_site: str | None, reason: str, wall_s: float) -> dict[str, Any]:
        from planner.policy import rollout

        sc = self.scenario
        perceived = [self.sensed[s.name].outcome == "good" if s.name in self.sensed else s.p_good >= 0.5
                     for s in sc.sites]
        model_cost = None
        if outcome in ("landed", "returned_to_base") and not self._course_changed:  # the policy's branch, flown
            if self.mapping is not None and self.mapping.last_belief is not None:
                # replanned: the cost up to the last policy replan, then that policy's branch on its problem
                from sim.inflight.mapping import belief_rollout_cost

                belief, policy = self.mapping.last_belief
                model_cost = self._cost_at_policy_replan + belief_rollout_cost(belief, policy, perceived)
            else:
                model_cost = rollout(self.problem, self.plan.policy, perceived).cost
        return {
            "scenario": sc.name,
            "seed": sc.seed,
            "outcome": outcome,
            "reason": reason,
            "landed_site": landed_site,
            "visited": list(self.visited),
            "sensed": {k: v.outcome for k, v in self.sensed.items()},
            "sense_reasons": {k: v.reason for k, v in self.sensed.items()},
            "truth": {s.name: s.truth for s in sc.sites},
            "perceived_equals_truth": {k: v.perceived_equals_truth for k, v in self.sensed.items()},
            "expected_cost": float(self.plan.expected_cost),  # the planner's own estimate (PPCP: v(start))
            # the exact expected cost of the plan's tree over the priors; differs from the estimate
            # only where clear preferences fail (or PPCP did not converge)
            "evaluated_cost": None if self.plan.evaluated_cost is None else float(self.plan.evaluated_cost),
            "model_cost": model_cost,
            "actual_cost": self.costs.actual,
            "cost_items": [{"kind": k, "where": w, "cost": c} for k, w, c in self.costs.items],
            "cost_model": sc.planner.cost_model,
            "sim_time_s": float(self.flight.t),
            "wall_time_s": wall_s,
            "flight_time_s": self.airborne_s,
            "distance_m": self.distance_m,
            "energy_proxy_j": self.energy_j,
            "touchdown_error_m": self.touchdown_error_m,
            "touchdown_m": None if self.touchdown_xyz is None else [float(x) for x in self.touchdown_xyz],
            "max_tilt_deg": math.degrees(self.max_tilt_rad),
            "min_clearance_m": None if math.isinf(self.min_clearance_m) else self.min_clearance_m,
            "legs": [dict(leg) for leg in self.legs],
            "land2goal": None if self.land2goal is None else {k: v for k, v in self.land2goal.items() if k != "reason"},
            "route_planning_time_s": self.routes.planning_time_s,
            # issue 29 (CONTRACTS.md section 11)
            "replans": 0 if self.mapping is None else self.mapping.replans,
            "speed_cap_brakes": self.speed_cap_brakes,
            "policy_replans": 0 if self.mapping is None else self.mapping.policy_replans,
            "max_replan_time_s": 0.0 if self.mapping is None else self.mapping.max_replan_time_s,
            "unmapped": [] if self.mapping is None else [u.to_dict() for u in self.mapping.unmapped],
            "plan": self.plan.to_dict(),
            "faults": self.fault_handling.report(sc.faults, outcome, reason, float(self.flight.t)),
        }


@dataclass
class _SweepScans:
    """The scans of one sweep: every `period_s` from `next_s` until `end_s`, into `emap`."""

    emap: Any
    next_s: float
    period_s: float
    end_s: float
    scans: int = 0
    saved: list = field(default_factory=list)  # (t_s, points, origin) of every scan, for the recorder


class _Watch(TickWatch):
    def __init__(self, mission: "Mission") -> None:
        super().__init__(ngeom=mission.world.model.ngeom)
        self.mission = mission
        self.geom_flags[mission._body_geom] |= GEOM_BODY
        self.geom_flags[mission._vehicle_geom] |= GEOM_VEHICLE
        self.geom_flags[mission._structure_geom] |= GEOM_STRUCTURE
        if mission._clearance is not None:
            self.clearance[:] = (mission._clearance.address, mission._clearance.descriptor.ctypes.data)

    def refresh(self) -> None:
        self.mission._refresh_watch(self.params)

    def flush(self, rows: np.ndarray) -> None:
        self.mission._take_rows(rows)

    def scan(self, snapshots: np.ndarray) -> None:
        self.mission._take_snapshots(snapshots)


class _ControlTap:
    """The mission's per-tick work: called in Python for the ticks its `watch` hands over."""

    def __init__(self, mission: "Mission") -> None:
        self.mission = mission
        self.watch = _Watch(mission)

    def __call__(self, flight) -> None:
        self.mission._on_control(flight)
        hook = self.watch.hook
        if hook is not None:
            hook.tick(flight.t)
            if hook.wants_python:
                hook.on_python(flight)


def _rest_of(waypoints_m: np.ndarray, point_m: np.ndarray, target_m: np.ndarray) -> np.ndarray:
    """`point_m`, then the waypoints after the segment of the polyline nearest to it, ending at `target_m`."""
    w = np.asarray(waypoints_m, float)
    p = np.asarray(point_m, float)
    best, at = math.inf, len(w) - 2
    for i in range(len(w) - 1):
        a, b = w[i], w[i + 1]
        ab = b - a
        u = 0.0 if float(ab @ ab) < 1e-12 else min(max(float((p - a) @ ab) / float(ab @ ab), 0.0), 1.0)
        d = float(np.linalg.norm(a + u * ab - p))
        if d < best - 1e-9:
            best, at = d, i
    out = np.vstack([p, w[at + 1:-1], np.asarray(target_m, float)])
    return out[np.concatenate([[True], np.linalg.norm(np.diff(out, axis=0), axis=1) > 1e-3])]


def plan_mission(scenario: Scenario, world: World, routes: RouteTable | None = None):
    """The routes between every pair of locations on the prior map (what the vehicle and the planner
    know of the world beforehand: `sim.world.geometry.build_prior_map`; `routes` when planned already,
    as a campaign reuses them across an instance's runs), the planner's problem priced with them
    (priors + geometry) and its plan."""
    from planner import solve
    from sim.mission.routes import landing_problem, plan_routes
    from sim.world.geometry import build_prior_map

    if routes is None:
        routes = plan_routes(scenario, build_prior_map(scenario, world.geometry))
    problem = landing_problem(scenario, routes)
    p = scenario.planner
    plan = solve(problem, algorithm=p.algorithm, memory_slots=p.memory_slots, time_limit_s=p.time_limit_s)
    return problem, plan, routes


def run_scenario(scenario: Scenario, recorder=None, progress=None) -> dict[str, Any]:
    """Build the world, plan on the priors, fly the mission without recording; the summary."""
    from sim.world.build import build_world

    world = build_world(scenario, markers=recorder is not None)  # the markers only for a recorder's video
    problem, plan, routes = plan_mission(scenario, world)
    return Mission(scenario, world, problem, plan, routes, recorder=recorder, progress=progress).run()
