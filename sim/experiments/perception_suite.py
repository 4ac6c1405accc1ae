"""The generated perception suite: its sites, their labels, the assessor's run on them and the scoring.

Every case is a real MuJoCo world: ground plane at a random height, the
landsite quadrotor (models/quadrotor.xml, attached, its geoms in group 3)
hovering over the site, and one kind of site content from `sim/world/contents.py`.
The lidar sweeps 180 deg of yaw kinematically (`perception.kinematic_sweep`),
the points are gridded and assessed, and the verdict is compared with the
label computed from the generating geometry and the vehicle's limits
(`sim.world.contents.ground_truth_label`), for the bare airframe.

Scoring (docs/perception.md, "How the suite is scored"):

- a site is *indeterminate* when its geometric truth would flip with a
  shift of the footprint by the assessor's touchdown allowance (its
  `Footprint.margin_m`: no assessor that keeps that allowance can find a
  spot with less slack than it; scoring C of docs/perception.md) or when its
  limit usage is within 10 % of 1; either verdict is accepted there. Every
  other site is *decided*, and the target is on the decided sites. The
  previous band (a fixed 2 cm shift) is still scored and printed beside it;
- every site called landable is landed on for real: the vehicle descends
  under the mission's own controller, descent profile and touchdown
  detector (`sim.physics.flight.Flight.land`) onto the touchdown point the assessor
  chose, displaced by the estimate's error; any contact of a non-foot
  vehicle geom, a settled tilt above 10 deg, a slide or a tip-over is an
  unsafe touchdown, on every site, indeterminate ones included;
- the margin band (the label flips when the assessor's nominal footprint
  margin is added) and the clear-cut figures of the previous scoring are
  still computed and reported.

`landsite bench perception` (sim/cli/bench_perception.py) parses, runs this
(`run_seeds`) and prints.
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

# Indeterminate: a shift of the footprint by the touchdown allowance (scoring C; INDETERMINATE_SHIFT_M, 2 cm,
# is the previous band, still reported) flips the geometric truth, or the limit usage is within 10 % of 1
# (noise of a few mm decides there). Either verdict is accepted on such a site.
from sim.world.contents import INDETERMINATE_SHIFT_M, INDETERMINATE_USAGE

MODEL_PATH = Path(__file__).resolve().parents[2] / "models" / "quadrotor.xml"
VEHICLE_ROOT = "quadrotor"

# Case mix of the suite (fractions of the total), in generation order.
# The draws cover what scenarios accept (sim/world/scenario.py, sim/world/build.py): rubble 2-100 cm (log-uniform, so
# the small rubble users write is well represented), slopes up to 60 deg, the declared-blocked contents
# ("blocked": a parked quadrotor, the 60 x 40 x 40 cm crate, four 25 cm rocks), a block standing on the
# ground barely larger than the airframe ("pedestal"), on flat ground or in hills (a hillside rising beyond
# the levelled pad), with structures (a tree trunk, a building) near the pad.
CATEGORIES = (
    ("flat", 0.07), ("slope", 0.14), ("crate", 0.12), ("rocks", 0.12), ("shifted", 0.05),
    ("parked_quadrotor", 0.05), ("ledge", 0.09), ("rubble", 0.16), ("occluded", 0.12), ("pedestal", 0.04),
    ("blocked", 0.04),
)
STRUCTURE_PROBABILITY = 0.3  # a tree trunk or a building 1.5-3 m from the centre
HILL_PROBABILITY = 0.3       # a hillside beyond the levelled pad
CRITICAL_OBSTACLE_M = 0.15
CRITICAL_SLOPE_DEG = 15.0
MIN_CORRECT_FRACTION = 0.98
MAX_SECONDS_PER_SITE = 0.2
# The physical touchdown check: the descent starts this high above the touchdown point (the slow phase
# of the mission's profile begins 0.8 m up), and the vehicle is watched this long after LANDED.
TOUCHDOWN_START_M = 1.5
SETTLE_S = 1.0
UNSAFE_TILT_DEG = 10.0
TIP_OVER_DEG = 45.0
SLIDE_M = 0.03  # motion of the feet after LANDED: they are not holding
# The feet at rest this far from the aimed point: the vehicle slid or tipped during the touchdown (on flat
# ground it comes down within a few mm; tilting onto a 10 deg slope moves the feet centre about 3 cm).
REST_OFFSET_M = 0.1
# Bins of the truth's limit usage (the best touchdown point's largest metric over its limit): near 1 a
# site sits on a limit, where a few mm of noise decide.
USAGE_BINS = (0.0, 0.8, 1.0, 1.25, math.inf)
# Positional slack of a landable site: the widest footprint margin it still fits with, found to
# SLACK_RESOLUTION_M up to SLACK_MAX_M. It gives the score an assessor knowing the geometry exactly
# would reach when it keeps a positional allowance (touchdown and map error) of each of CEILING_ALLOWANCES_M.
SLACK_MAX_M = 0.08
SLACK_RESOLUTION_M = 0.0025
CEILING_ALLOWANCES_M = (0.01, 0.02, 0.03, 0.05)


@dataclass(frozen=True)
class SuiteCase:
    """One generated site: what to build, where the sensor hovers, sensor and estimate errors."""

    name: str
    category: str
    center_xy: tuple[float, float]
    ground_z: float
    params: dict
    sensor_offset_xy: tuple[float, float]
    altitude_m: float
    yaw_start_rad: float
    yaw_rate_radps: float
    range_noise_m: float
    pose_error: dict
    seed: int

    @property
    def obstacle_m(self) -> float:
        """Tallest obstacle built at the site (an occluded site's rock included; its wall is off the site)."""
        return float(max(self.params.get("height_m", 0.0), self.params.get("rock_height_m", 0.0)))

    @property
    def slope_deg(self) -> float:
        return float(self.params.get("slope_deg", 0.0))


@dataclass
class CaseResult:
    case: SuiteCase
    truth_landable: bool
    truth_reason: str
    truth_limit_usage: float
    position_slack_m: float | None
    margin_band: bool
    predicted_landable: bool
    undecidable: bool
    reason: str
    touchdown_safe: bool          # geometric: the bare airframe fits at the (bias-corrected) touchdown point
    seconds: float
    rays: int
    ray_seconds: float
    bare_ray_seconds: float
    metrics: dict = field(repr=False, default_factory=dict)
    indeterminate: bool = False
    touchdown: "Touchdown | None" = None  # the physical landing, for every landable verdict
    indeterminate_2cm: bool = False       # the previous band (a 2 cm shift), for comparison
    confidence: float = 1.0               # the assessment's

    @property
    def unsafe_touchdown(self) -> bool:
        return self.predicted_landable and (self.touchdown is None or not self.touchdown.safe)

    @property
    def correct(self) -> bool:
        return self.truth_landable == self.predicted_landable and (
            not self.predicted_landable or (self.touchdown_safe and not self.unsafe_touchdown))

    @property
    def false_landable(self) -> bool:
        return self.predicted_landable and not self.correct

    @property
    def false_unlandable(self) -> bool:
        return self.truth_landable and not self.predicted_landable

    @property
    def critical(self) -> bool:
        """A false landable verdict on a site with a big obstacle or a steep slope."""
        return self.false_landable and (self.case.obstacle_m >= CRITICAL_OBSTACLE_M
                                        or self.case.slope_deg >= CRITICAL_SLOPE_DEG)


@dataclass(frozen=True)
class SuiteSite:
    """A drawn case with its uncompiled world, its ground-truth label (bare airframe) and
    the label of the footprint with the assessor's margin."""

    case: SuiteCase
    spec: object
    features: tuple
    truth: object
    truth_with_margin: object
    position_slack_m: float | None  # landable sites only: the widest margin the bare site still fits with
    fits_shifted: bool = False  # not-landable sites only: landable if the touchdown may go 2 cm further out
    allowance_m: float = INDETERMINATE_SHIFT_M  # the assessor's touchdown allowance: scoring C's shift
    fits_shifted_allowance: bool = False  # not-landable sites only: landable that much further out

    @property
    def margin_band(self) -> bool:
        """The label flips when the margin is added: the verdict there is the margin's policy."""
        return self.truth.landable != self.truth_with_margin.landable

    @property
    def indeterminate(self) -> bool:
        """Scoring C: a shift of the footprint by the touchdown allowance or a few mm of noise decides this
        site (either verdict accepted)."""
        return self._flips(self.allowance_m, self.fits_shifted_allowance)

    @property
    def indeterminate_2cm(self) -> bool:
        """The previous band: a 2 cm shift or a few mm of noise decides this site."""
        return self._flips(INDETERMINATE_SHIFT_M, self.fits_shifted)

    def _flips(self, shift_m: float, fits_shifted: bool) -> bool:
        shift_flips = (self.position_slack_m < shift_m) if self.truth.landable else fits_shifted
        return shift_flips or abs(self.truth.limit_usage - 1.0) < INDETERMINATE_USAGE


def generate_suite(count: int, seed: int, vehicle_xml: str, footprint, config) -> list[SuiteSite]:
    """`count` sites over CATEGORIES drawn from `seed`, every draw kept (margin-band ones too)."""
    import numpy as np

    from sim.world.contents import ground_truth_label

    rng = np.random.default_rng(seed)
    airframe = dataclasses.replace(footprint, margin_m=0.0)
    shares = _shares(count)
    sites = []
    for (category, _), n in zip(CATEGORIES, shares):
        for index in range(n):
            case = _draw_case(category, index, rng)
            spec, features = build_world(case, vehicle_xml)
            truth = ground_truth_label(features, case.center_xy, case.ground_z, airframe, config)
            with_margin = ground_truth_label(features, case.center_xy, case.ground_z, footprint, config)
            slack = _position_slack(features, case, airframe, config) if truth.landable else None
            # The mirror of the slack for a site that does not fit: a spot just beyond the shift circle.
            def fits_beyond(shift_m: float) -> bool:
                return not truth.landable and ground_truth_label(
                    features, case.center_xy, case.ground_z, airframe,
                    dataclasses.replace(config, shift_radius_m=config.shift_radius_m + shift_m)).landable

            shifted = fits_beyond(INDETERMINATE_SHIFT_M)
            # A label that does not fit 2 cm out may still fit an allowance out (the allowance is wider).
            shifted_allowance = shifted or (footprint.margin_m > INDETERMINATE_SHIFT_M
                                            and fits_beyond(footprint.margin_m))
            sites.append(SuiteSite(case, spec, tuple(features), truth, with_margin, slack, shifted,
                                   footprint.margin_m, shifted_allowance))
    return sites


def _shares(count: int) -> list[int]:
    """Sites per category: CATEGORIES' fractions of `count` by largest remainder (ties in category order),
    so they add up to `count` however small (at 220: 16 flat, 31 slopes, ... as before the last categories
    were added, flat taking the remainder)."""
    exact = [f * count for _, f in CATEGORIES]
    shares = [math.floor(e) for e in exact]
    order = sorted(range(len(exact)), key=lambda i: (-(exact[i] - shares[i]), i))
    for i in order[:count - sum(shares)]:
        shares[i] += 1
    return shares


def _position_slack(features, case: SuiteCase, airframe, config) -> float:
    """The widest footprint margin (to SLACK_RESOLUTION_M, at most SLACK_MAX_M) a landable site still
    fits with: how far the vehicle may miss the best touchdown point. A miss outward takes the touchdown
    that much nearer the circle's edge, so the point is sought within the shift circle less the margin
    (the mirror of a spot just beyond the circle for a site that does not fit). A wider margin only adds
    to every zone and takes from the circle, so the label is monotonic in it and bisection holds."""
    from sim.world.contents import ground_truth_label

    def landable_with(margin_m: float) -> bool:
        inside = dataclasses.replace(config, shift_radius_m=max(0.0, config.shift_radius_m - margin_m))
        return ground_truth_label(features, case.center_xy, case.ground_z,
                                  dataclasses.replace(airframe, margin_m=margin_m), inside).landable

    if landable_with(SLACK_MAX_M):
        return SLACK_MAX_M
    fits, fails = 0.0, SLACK_MAX_M
    while fails - fits > SLACK_RESOLUTION_M:
        middle = 0.5 * (fits + fails)
        fits, fails = (middle, fails) if landable_with(middle) else (fits, middle)
    return fits


def _uniform(rng, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def _draw_case(category: str, index: int, rng) -> SuiteCase:
    import numpy as np

    angle = float(rng.uniform(0.0, 2.0 * math.pi))
    p: dict = {}
    offset = rng.uniform(-0.4, 0.4, 2)
    altitude = float(rng.uniform(4.0, 8.0))
    yaw_rate = math.radians(90.0)
    if category == "slope":
        steep = rng.uniform() < 0.25  # scenarios accept ramps up to 60 deg
        p = {"slope_deg": float(rng.uniform(30.0, 60.0) if steep else rng.uniform(0.0, 30.0)), "direction_rad": angle}
    elif category == "crate":
        p = {"height_m": _uniform(rng, 0.03, 0.5), "size_m": tuple(rng.uniform(0.15, 0.45, 2)),
             "offset_xy": tuple(rng.uniform(-0.05, 0.05, 2))}
    elif category == "rocks":
        p = {"height_m": _uniform(rng, 0.03, 0.5), "count": int(rng.integers(1, 4)),
             "spread_m": float(rng.uniform(0.0, 0.12))}
    elif category == "shifted":
        # A large obstacle beside the nominal centre: landable only by shifting the touchdown.
        d = float(rng.uniform(0.42, 0.5))
        p = {"height_m": float(rng.uniform(0.25, 0.5)), "offset_xy": (d * math.cos(angle), d * math.sin(angle)),
             "size_m": (0.12, 0.12)}
    elif category == "parked_quadrotor":
        p = {"height_m": 0.249, "offset_xy": tuple(rng.uniform(-0.1, 0.1, 2))}
    elif category == "ledge":
        p = {"height_m": _uniform(rng, 0.03, 0.5), "edge_offset_m": float(rng.uniform(-0.3, 0.3)),
             "direction_rad": angle}
    elif category == "rubble":
        p = {"height_m": float(math.exp(rng.uniform(math.log(0.02), math.log(1.0))))}
    elif category == "pedestal":
        # The top of a block standing on the ground, from a little smaller to a little larger than the
        # footprint (its rotor disc is 0.70 m across): landable only when the whole footprint fits on it.
        p = {"height_m": _uniform(rng, 0.1, 0.5), "size_m": tuple(rng.uniform(0.5, 1.2, 2)),
             "offset_xy": tuple(rng.uniform(-0.1, 0.1, 2))}
    elif category == "blocked":
        p = {"obstacle": ("parked_quadrotor", "crate", "rocks")[int(rng.integers(0, 3))]}
    elif category == "occluded":
        # A wall between the hovering sensor and the site; its shadow ends `shadow_end_m` from
        # the site centre, hiding part of the area the touchdown may shift over.
        wall = float(rng.uniform(0.75, 1.0))
        back = float(rng.uniform(0.3, 0.8))                 # sensor beyond the wall
        altitude = float(rng.uniform(3.0, 5.0))
        shadow = wall - float(rng.uniform(0.4, 0.75))       # shadow length on the site side
        p = {"wall_distance_m": wall, "wall_height_m": altitude * shadow / (back + shadow),
             "direction_rad": angle}
        if rng.uniform() < 0.4:
            p["rock_height_m"] = _uniform(rng, 0.03, 0.4)
        offset = np.array([(wall + back) * math.cos(angle), (wall + back) * math.sin(angle)])
        yaw_rate = math.radians(45.0)  # the site is off nadir: sweep slower for the same density
    if category not in ("occluded", "shifted") and rng.uniform() < STRUCTURE_PROBABILITY:
        p["structure"] = {"kind": "tree" if rng.uniform() < 0.5 else "building",
                          "distance_m": float(rng.uniform(1.5, 3.0)), "direction_rad": float(rng.uniform(0, 2 * math.pi)),
                          "height_m": float(rng.uniform(3.0, 8.0))}
    if category != "slope" and rng.uniform() < HILL_PROBABILITY:
        p["hill"] = {"slope_deg": float(rng.uniform(5.0, 20.0)), "start_m": float(rng.uniform(1.2, 1.6)),
                     "direction_rad": float(rng.uniform(0, 2 * math.pi))}
    noise = float(rng.uniform(0.0, 0.03))
    pose_error = {"position_bias_m": float(rng.uniform(0.0, 0.05)),
                  "attitude_bias_rad": float(math.radians(rng.uniform(0.0, 0.3))),
                  "position_jitter_m": 0.003, "attitude_jitter_rad": float(math.radians(0.05))}
    return SuiteCase(name=f"{category}_{index:03d}", category=category,
                     center_xy=tuple(float(v) for v in rng.uniform(-30.0, 30.0, 2)),
                     ground_z=float(rng.uniform(-2.0, 6.0)), params=p,
                     sensor_offset_xy=(float(offset[0]), float(offset[1])), altitude_m=altitude,
                     yaw_start_rad=float(rng.uniform(0.0, 2.0 * math.pi)), yaw_rate_radps=yaw_rate,
                     range_noise_m=noise,
                     pose_error=pose_error, seed=int(rng.integers(0, 2**31)))


def build_world(case: SuiteCase, vehicle_xml: str):
    """The case's world as an uncompiled MjSpec, and the Features built into it."""
    import mujoco
    import numpy as np

    from sim.world import contents

    rng = np.random.default_rng(case.seed)
    # The vehicle's spec is the root (names unprefixed, as in sim/world/build.py): the touchdown check flies
    # the same compiled world with `sim.physics.vehicle.Vehicle`, which finds the quadrotor by its own names.
    spec = mujoco.MjSpec.from_string(vehicle_xml)
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05],
                            pos=[case.center_xy[0], case.center_xy[1], case.ground_z])
    c, z, p = case.center_xy, case.ground_z, case.params
    features = []
    if case.category == "slope":
        features.append(contents.add_slope_patch(spec, c, z, rng, slope_deg=p["slope_deg"],
                                                  direction_rad=p["direction_rad"]))
    elif case.category in ("crate", "shifted", "pedestal"):
        features.append(contents.add_crate(spec, c, z, rng, size_m=p["size_m"], height_m=p["height_m"],
                                            offset_xy=p["offset_xy"]))
    elif case.category == "rocks":
        features.append(contents.add_rocks(spec, c, z, rng, count=p["count"], height_m=p["height_m"],
                                           spread_m=p["spread_m"]))
    elif case.category == "parked_quadrotor":
        features.append(contents.add_parked_quadrotor(spec, c, z, rng, offset_xy=p["offset_xy"]))
    elif case.category == "ledge":
        features.append(contents.add_ledge(spec, c, z, rng, height_m=p["height_m"],
                                           edge_offset_m=p["edge_offset_m"], direction_rad=p["direction_rad"]))
    elif case.category == "rubble":
        features.append(contents.add_rubble(spec, c, z, rng, height_m=p["height_m"]))
    elif case.category == "blocked":
        # As sim/world/build.py builds a declared-blocked site.
        from sim.world.build import _BLOCKED_PARAMS

        builder = {"parked_quadrotor": contents.add_parked_quadrotor, "crate": contents.add_crate,
                   "rocks": contents.add_rocks}[p["obstacle"]]
        features.append(builder(spec, c, z, rng, **_BLOCKED_PARAMS[p["obstacle"]]))
    elif case.category == "occluded":
        features.append(contents.add_wall(spec, c, z, rng, distance_m=p["wall_distance_m"],
                                          height_m=p["wall_height_m"], direction_rad=p["direction_rad"]))
        if "rock_height_m" in p:
            features.append(contents.add_rocks(spec, c, z, rng, height_m=p["rock_height_m"], spread_m=0.1))
    if "structure" in p:
        features.append(_add_structure(spec, c, z, p["structure"]))
    if "hill" in p:
        _add_hillside(spec, c, z, p["hill"])
    spec.body(VEHICLE_ROOT).pos = [c[0] + case.sensor_offset_xy[0], c[1] + case.sensor_offset_xy[1],
                                   z + case.altitude_m]
    return spec, features


def _add_structure(spec, center_xy, ground_z: float, structure: dict):
    """A tree trunk (a cylinder 0.15-0.4 m in radius) or a building (a box 2 m deep, 2 m wide) near the pad,
    its near side `distance_m` from the centre: outside every footprint, but it occludes part of the site."""
    import mujoco
    import numpy as np

    from sim.world import contents

    u = np.array([math.cos(structure["direction_rad"]), math.sin(structure["direction_rad"])])
    h = structure["height_m"]
    if structure["kind"] == "tree":
        radius = 0.15 + 0.25 * (structure["distance_m"] - 1.5) / 1.5
        xy = np.asarray(center_xy) + (structure["distance_m"] + radius) * u
        spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[radius, 0.5 * h, 0],
                                pos=[xy[0], xy[1], ground_z + 0.5 * h], group=contents.OBSTACLE_GROUP)
        solid = contents.VerticalCylinder(np.array([xy[0], xy[1], ground_z + 0.5 * h]), radius, 0.5 * h)
        return contents.Feature("structure", (solid,), params=dict(structure))
    return contents.add_wall(spec, center_xy, ground_z, None, distance_m=structure["distance_m"], height_m=h,
                              width_m=2.0, thickness_m=2.0, direction_rad=structure["direction_rad"])


def _add_hillside(spec, center_xy, ground_z: float, hill: dict) -> None:
    """A hillside rising at `slope_deg` beyond `start_m` from the centre, as the terrain around a levelled
    pad in hills: a tilted slab, its low edge at the ground. Beyond every footprint (and plane fit)."""
    import mujoco
    import numpy as np

    from perception.pose import quat_from_rotvec, quat_from_yaw, quat_multiply

    theta, d = math.radians(hill["slope_deg"]), hill["direction_rad"]
    length, thickness = 3.0, 0.3
    quat = quat_multiply(quat_from_yaw(d), quat_from_rotvec(np.array([0.0, -theta, 0.0])))
    u = np.array([math.cos(d), math.sin(d)])
    mid = np.asarray(center_xy) + (hill["start_m"] + 0.5 * length * math.cos(theta)) * u
    top_z = ground_z + 0.5 * length * math.sin(theta)
    normal = np.array([-math.sin(theta) * u[0], -math.sin(theta) * u[1], math.cos(theta)])
    pos = np.array([mid[0], mid[1], top_z]) - 0.5 * thickness * normal
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.5 * length, 2.0, 0.5 * thickness],
                            pos=pos, quat=quat, rgba=(0.45, 0.5, 0.35, 1), group=0)


def sweep_site(site: SuiteSite, model):
    """Sweep the lidar over a compiled site world and map it: (map, sweep, lidar, data, plan, seconds)."""
    import mujoco
    import numpy as np

    from perception import ElevationMap, Lidar, LidarConfig, PoseError, SweepPlan, kinematic_sweep

    case = site.case
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    lidar = Lidar(model, LidarConfig(range_noise_m=case.range_noise_m, seed=case.seed % 2**31),
                  site="lidar")
    sweep_rng = np.random.default_rng(case.seed + 1)
    z_hover = case.ground_z + case.altitude_m
    plan = SweepPlan((case.center_xy[0] + case.sensor_offset_xy[0],
                      case.center_xy[1] + case.sensor_offset_xy[1], z_hover),
                     yaw_start_rad=case.yaw_start_rad, yaw_rate_radps=case.yaw_rate_radps)
    t0 = time.perf_counter()
    sweep = kinematic_sweep(lidar, data, plan, sweep_rng, PoseError(**case.pose_error))
    t_swept = time.perf_counter()
    emap = ElevationMap(case.center_xy, half_size_m=1.5)
    for scan in sweep.scans:
        emap.add_scan(scan)
    return emap, sweep, lidar, data, plan, t_swept - t0, time.perf_counter() - t0


def run_case(site: SuiteSite, footprint, assess_config, plot_dir: Path | None = None) -> CaseResult:
    """Compile, sweep, map and assess one site; land on a landable verdict's touchdown point for real."""
    import numpy as np

    from perception import PoseError, assess_site, kinematic_sweep, plot_assessment
    from sim.world.contents import ground_truth_label
    from sim.world.scenario import MissionConfig

    case = site.case
    model = site.spec.compile()
    emap, sweep, lidar, data, plan, ray_seconds, mapped_s = sweep_site(site, model)
    # The assessor is told what a real estimator would report: the standard deviations of its error
    # (never the drawn bias), so its footprint margin grows with them, and its search circle shrinks by the
    # position bias's (docs/perception.md, "The position bias and the site's circle").
    assess_config = dataclasses.replace(assess_config, attitude_sigma_rad=case.pose_error.get("attitude_bias_rad", 0.0),
                                        position_sigma_m=case.pose_error.get("position_jitter_m", 0.0),
                                        position_bias_sigma_m=case.pose_error.get("position_bias_m", 0.0))
    t0 = time.perf_counter()
    assessment = assess_site(emap, case.center_xy, footprint, assess_config)
    # As the mission does (`MissionConfig.max_rescans`), an undecidable site is swept back over, into the
    # same map, with the estimate's biases of the same hover, and assessed again.
    for _ in range(MissionConfig.max_rescans):
        if not assessment.undecidable:
            break
        plan = plan.back()
        t_sweep = time.perf_counter()
        more = kinematic_sweep(lidar, data, plan, np.random.default_rng(case.seed + 2), PoseError(**case.pose_error),
                               t_start_s=len(sweep.scans) * lidar.config.scan_period_s, held_bias=sweep)
        ray_seconds += time.perf_counter() - t_sweep
        for scan in more.scans:
            emap.add_scan(scan)
        sweep = dataclasses.replace(sweep, scans=sweep.scans + more.scans)
        assessment = assess_site(emap, case.center_xy, footprint, assess_config)
    seconds = mapped_s + time.perf_counter() - t0

    bare = _bare_multiray_seconds(lidar, data, plan, len(sweep.scans))
    safe, touchdown = True, None
    predicted = assessment.landable and not assessment.undecidable
    if predicted:
        # The vehicle lands with the estimate that placed the map, so where it really comes down is the
        # chosen point less the estimate's position bias.
        true_xyz = np.asarray(assessment.touchdown_xyz) - sweep.position_bias_m
        # The estimate's attitude bias placed the map rotated about the sensor: the spot the assessor judged
        # at the touchdown point lies `map_shift` from where the vehicle comes down. The landing below is at
        # the true point (the bias's shift of the map included, not corrected away), so the check sees the
        # terrain the vehicle really meets; the shift is recorded with it.
        judged = _world_point_of_map_point(np.asarray(assessment.touchdown_xyz), sweep, plan)
        map_shift = float(np.linalg.norm(true_xyz[:2] - judged[:2]))
        safe = ground_truth_label(site.features, true_xyz[:2], case.ground_z,
                                  dataclasses.replace(footprint, margin_m=0.0),
                                  dataclasses.replace(assess_config, shift_radius_m=0.0)).landable
        touchdown = dataclasses.replace(land_vehicle(model, true_xyz, plan.yaw_end_rad),
                                        map_shift_m=map_shift)
    if plot_dir is not None:
        plot_assessment(emap, assessment, plot_dir / f"{case.name}.png")
    return CaseResult(case=case, truth_landable=site.truth.landable, truth_reason=site.truth.reason,
                      truth_limit_usage=site.truth.limit_usage, position_slack_m=site.position_slack_m,
                      margin_band=site.margin_band,
                      predicted_landable=predicted, undecidable=assessment.undecidable,
                      reason=assessment.reason, touchdown_safe=safe, seconds=seconds,
                      rays=len(sweep.scans) * lidar.config.beams, ray_seconds=ray_seconds,
                      bare_ray_seconds=bare, metrics=assessment.metrics,
                      indeterminate=site.indeterminate, touchdown=touchdown,
                      indeterminate_2cm=site.indeterminate_2cm, confidence=assessment.confidence)


@dataclass(frozen=True)
class Touchdown:
    """One physical landing: safe, or why not."""

    safe: bool
    reason: str
    settled_tilt_deg: float
    max_tilt_deg: float
    slide_m: float
    error_m: float  # horizontal distance of the settled feet centre from the aimed point
    # Horizontal distance between where the vehicle comes down and the true place of the map point the
    # assessor judged there: the attitude bias's shift of the map (the position bias cancels).
    map_shift_m: float = 0.0

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def _world_point_of_map_point(map_xyz, sweep, plan):
    """The true world point the sweep's map shows at `map_xyz`: the estimate placed every point at
    t + b + R (p - t) (t the vehicle's true position, b its position bias, R its attitude bias), so
    p = t + R^T (map - b - t)."""
    import numpy as np

    from perception.pose import quat_from_rotvec, quat_to_matrix

    t = np.asarray(plan.position_m, float)
    rotation = quat_to_matrix(quat_from_rotvec(np.asarray(sweep.attitude_bias_rotvec, float)))
    return t + rotation.T @ (np.asarray(map_xyz, float) - sweep.position_bias_m - t)


def land_vehicle(model, touchdown_xyz, yaw_rad: float) -> Touchdown:
    """Land the quadrotor of `model` on true ground point `touchdown_xyz` under the mission's own
    controller, descent profile and touchdown detector (`Flight.land`), then watch it settle.

    Every airframe geom is made to collide for the check (legs and lidar housing are visual-only in
    the model), so a leg on a rock or the housing on a crate top is a contact, as it would be in reality.
    """
    import mujoco
    import numpy as np

    from controller.state import tilt_rad
    from sim.physics.flight import Flight
    from sim.physics.vehicle import FEET, ROOT_BODY

    root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, ROOT_BODY)
    vehicle_geoms = np.flatnonzero(model.body_rootid[model.geom_bodyid] == root)
    feet = {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f) for f in FEET}
    body_geoms = np.array([g for g in vehicle_geoms if g not in feet], int)
    model.geom_contype[body_geoms] = 1
    model.geom_conaffinity[body_geoms] = 1
    is_body = np.zeros(model.ngeom, bool)
    is_body[body_geoms] = True
    data = mujoco.MjData(model)
    flight = Flight.build(model, data)
    target = np.asarray(touchdown_xyz, float)
    flight.vehicle.place(data, target + [0.0, 0.0, flight.vehicle.rest_height_m + TOUCHDOWN_START_M], yaw_rad)
    flight.arm()
    watch = {"hit": "", "max_tilt": 0.0}
    feet_list = sorted(feet)

    def monitor(f) -> None:
        if data.ncon and not watch["hit"]:
            pairs = data.contact.geom[:data.ncon]
            hit = is_body[pairs]
            if hit.any():
                k, side = np.argwhere(hit)[0]
                g, other = pairs[k, side], pairs[k, 1 - side]
                watch["hit"] = f"body contact: {model.geom(g).name} hit geom {other}"
        watch["max_tilt"] = max(watch["max_tilt"], float(tilt_rad(data.xquat[root])))

    def feet_xy():
        # The feet, not the centre of mass: settling onto a slope swings the body a few cm over still feet.
        return data.geom_xpos[feet_list, :2].mean(axis=0)

    landed = flight.land(target, on_control=monitor)
    at_landing = feet_xy()
    if landed:
        flight.run_until(None, SETTLE_S, monitor)
    tilt = math.degrees(float(tilt_rad(data.xquat[root])))
    max_tilt = math.degrees(watch["max_tilt"])
    slide = float(np.linalg.norm(feet_xy() - at_landing))
    error = float(np.linalg.norm(feet_xy() - target[:2]))
    if not landed:
        reason = "no touchdown detected"
    elif watch["hit"]:
        reason = watch["hit"]
    elif max_tilt > TIP_OVER_DEG:
        reason = f"tipped over ({max_tilt:.0f} deg)"
    elif tilt > UNSAFE_TILT_DEG:
        reason = f"settled tilt {tilt:.1f} deg > {UNSAFE_TILT_DEG:.0f} deg"
    elif slide > SLIDE_M:
        reason = f"slid {slide:.3f} m after LANDED"
    elif error > REST_OFFSET_M:
        reason = f"came to rest {error:.2f} m from the aimed point (slid or tipped on touchdown)"
    else:
        reason = ""
    return Touchdown(not reason, reason, tilt, max_tilt, slide, error)


def _bare_multiray_seconds(lidar, data, plan, scans: int) -> float:
    """Wall time of the same number of bare mj_multiRay calls over the same fan and yaws."""
    import mujoco
    import numpy as np

    from perception.lidar import RAY_GEOMGROUPS
    from perception.pose import Pose, quat_from_yaw, quat_to_matrix

    n = lidar.config.beams
    geomid, dist = np.zeros(n, np.int32), np.zeros(n)
    fans = []
    for k in range(scans):
        sensor = Pose(np.asarray(plan.position_m, float), quat_from_yaw(
            plan.yaw_start_rad + k * lidar.config.scan_period_s * plan.yaw_rate_radps)).compose(lidar.mount)
        fans.append((sensor.position_m, (lidar.config.beam_directions() @ quat_to_matrix(sensor.quat_wxyz).T).ravel()))
    t0 = time.perf_counter()
    for origin, vec in fans:
        mujoco.mj_multiRay(lidar.model, data, origin, vec, RAY_GEOMGROUPS, 1, -1, geomid, dist, None, n,
                           lidar.config.max_range_m)
    return time.perf_counter() - t0


def _scores(results: list[CaseResult]) -> dict:
    """Counts and the confusion matrix of a set of cases, against the bare-airframe labels."""
    tp = sum(c.correct and c.predicted_landable for c in results)
    tn = sum(c.correct and not c.predicted_landable for c in results)
    fl = sum(c.false_landable for c in results)
    fu = sum(c.false_unlandable for c in results)
    return {"cases": len(results), "correct": tp + tn, "false_landable": fl, "false_unlandable": fu,
            "correct_fraction": (tp + tn) / len(results) if results else 1.0,
            "confusion": {"truth_landable": {"predicted_landable": tp, "predicted_unlandable": fu},
                          "truth_unlandable": {"predicted_landable": fl, "predicted_unlandable": tn}},
            "critical_false_landable": sum(c.critical for c in results),
            "unsafe_touchdowns": sum(c.unsafe_touchdown for c in results),
            "geometric_unsafe_touchdowns": sum(c.predicted_landable and not c.touchdown_safe for c in results),
            "undecidable": sum(c.undecidable for c in results)}


@dataclass
class SuiteResult:
    results: list[CaseResult]
    margin_m: float  # the assessor's footprint margin, which defines the margin band
    wall_s: float

    def summary(self) -> dict:
        """Top-level counts are over ALL cases (margin band included); `clear_cut` holds the
        counts the 98 % target is judged on, `margin_band` the band's outcomes."""
        r = self.results
        band = [c for c in r if c.margin_band]
        clear_cut = _scores([c for c in r if not c.margin_band])
        per_category = {}
        for c in r:
            e = per_category.setdefault(c.case.category, {"cases": 0, "margin_band": 0, "correct": 0,
                                                          "false_landable": 0, "false_unlandable": 0,
                                                          "undecidable": 0})
            e["cases"] += 1
            e["margin_band"] += c.margin_band
            e["correct"] += c.correct
            e["false_landable"] += c.false_landable
            e["false_unlandable"] += c.false_unlandable
            e["undecidable"] += c.undecidable
        rays = sum(c.rays for c in r)
        lidar_rate = rays / sum(c.ray_seconds for c in r)
        bare_rate = rays / sum(c.bare_ray_seconds for c in r)
        summary = _scores(r)
        decided = _scores([c for c in r if not c.indeterminate])
        seconds = sum(c.seconds for c in r) / len(r)
        misses = _misses(decided, summary, seconds)
        decided_2cm = _scores([c for c in r if not c.indeterminate_2cm])
        summary.update({
            "passed": not misses,
            "missed": misses,
            "indeterminate_shift_m": self.margin_m,
            "decided": _decided_entry(decided),
            "indeterminate": _indeterminate_entry([c for c in r if c.indeterminate]),
            # The previous scoring's band (a fixed 2 cm shift), for comparison: not what is judged.
            "band_2cm": {"shift_m": INDETERMINATE_SHIFT_M, "decided": _decided_entry(decided_2cm),
                         "indeterminate": _indeterminate_entry([c for c in r if c.indeterminate_2cm])},
            "touchdowns": [{"case": c.case.name, **c.touchdown.to_dict()} for c in r if c.touchdown is not None],
            "map_shift_m": _spread_of([c.touchdown.map_shift_m for c in r if c.touchdown is not None]),
            "clear_cut": clear_cut,
            "margin_band": {
                "margin_m": self.margin_m,
                "cases": len(band),
                "truth_landable": sum(c.truth_landable for c in band),
                "landed": sum(c.truth_landable and c.predicted_landable and c.touchdown_safe for c in band),
                "cautious_unlandable": sum(c.false_unlandable for c in band),
                "correct_unlandable": sum(not c.truth_landable and not c.predicted_landable for c in band),
                "false_landable": sum(c.false_landable for c in band),
                "critical_false_landable": sum(c.critical for c in band),
                "cases_list": [_case_entry(c) for c in band],
            },
            "seconds_per_site": seconds,
            "max_seconds_per_site": max(c.seconds for c in r),
            "scans_per_site": r[0].rays / 1081 if r else 0,
            "lidar_rays_per_s": lidar_rate, "bare_multiray_rays_per_s": bare_rate,
            "lidar_over_bare": lidar_rate / bare_rate,
            "suite_wall_s": self.wall_s, "per_category": per_category,
            "errors": [_case_entry(c) for c in r if not c.correct],
            "by_truth_limit_usage": _by_usage(r),
            "exact_geometry_ceiling": [
                {"allowance_m": m, "correct_fraction": 1.0 - sum(
                    c.position_slack_m is not None and c.position_slack_m < m for c in r) / len(r)}
                for m in CEILING_ALLOWANCES_M],
        })
        return summary


def _spread_of(values: list[float]) -> dict:
    import numpy as np

    return {"median": float(np.median(values)) if values else None, "max": max(values, default=None)}


def _decided_entry(decided: dict) -> dict:
    return {k: decided[k] for k in ("cases", "correct", "correct_fraction", "false_landable",
                                    "false_unlandable", "critical_false_landable", "unsafe_touchdowns")}


def _indeterminate_entry(indeterminate: list[CaseResult]) -> dict:
    return {
        "cases": len(indeterminate),
        "landed": sum(c.predicted_landable and c.correct for c in indeterminate),
        "said_not_landable": sum(not c.predicted_landable for c in indeterminate),
        "false_landable": sum(c.false_landable for c in indeterminate),
        "critical_false_landable": sum(c.critical for c in indeterminate),
        "unsafe_touchdowns": sum(c.unsafe_touchdown for c in indeterminate),
    }


def _misses(decided: dict, everything: dict, seconds_per_site: float) -> list[str]:
    """The targets a run misses, one line each (empty: passed)."""
    misses = []
    if decided["correct_fraction"] < MIN_CORRECT_FRACTION:
        misses.append(f"decided sites {100 * decided['correct_fraction']:.1f} % correct < "
                      f"{100 * MIN_CORRECT_FRACTION:.0f} %")
    if everything["critical_false_landable"]:
        misses.append(f"{everything['critical_false_landable']} critical false landable")
    if everything["unsafe_touchdowns"]:
        misses.append(f"{everything['unsafe_touchdowns']} unsafe touchdowns")
    if seconds_per_site >= MAX_SECONDS_PER_SITE:
        misses.append(f"{seconds_per_site:.3f} s per site >= {MAX_SECONDS_PER_SITE} s")
    return misses


def _by_usage(results: list[CaseResult]) -> list[dict]:
    """Cases and errors per bin of the truth's limit usage: where on the way to a limit the errors lie."""
    bins = []
    for lo, hi in zip(USAGE_BINS[:-1], USAGE_BINS[1:]):
        inside = [c for c in results if lo <= c.truth_limit_usage < hi]
        bins.append({"usage_from": lo, "usage_to": hi, "cases": len(inside),
                     "wrong": sum(not c.correct for c in inside),
                     "wrong_in_margin_band": sum(not c.correct and c.margin_band for c in inside)})
    return bins


def _case_entry(c: CaseResult) -> dict:
    return {"case": c.case.name, "margin_band": c.margin_band, "indeterminate": c.indeterminate,
            "indeterminate_2cm": c.indeterminate_2cm,
            "truth": c.truth_landable,
            "truth_reason": c.truth_reason, "truth_limit_usage": c.truth_limit_usage,
            "position_slack_m": c.position_slack_m,
            "predicted": c.predicted_landable, "reason": c.reason, "confidence": c.confidence,
            "undecidable": c.undecidable,
            "touchdown_safe": c.touchdown_safe,
            "touchdown": c.touchdown.to_dict() if c.touchdown is not None else None, "params": c.case.params}


def run_suite(count: int = 220, seed: int = 0, plot_dir: Path | None = None, progress=None) -> SuiteResult:
    """Generate and run the suite with the landsite vehicle and the default AssessConfig."""
    import mujoco

    from perception import AssessConfig
    from sim.world.contents import vehicle_footprint

    vehicle_xml = MODEL_PATH.read_text()
    footprint = vehicle_footprint(mujoco.MjModel.from_xml_string(vehicle_xml))
    config = AssessConfig()
    t0 = time.perf_counter()
    sites = generate_suite(count, seed, vehicle_xml, footprint, config)
    results = []
    for i, site in enumerate(sites):
        results.append(run_case(site, footprint, config, plot_dir))
        if progress is not None:
            progress(i + 1, len(sites))
    return SuiteResult(results, footprint.margin_m, time.perf_counter() - t0)


def combine(summaries: dict[int, dict]) -> dict:
    """The total over several seeds' summaries: what the per-seed table's last row shows."""
    rows = list(summaries.values())
    cases = sum(s["cases"] for s in rows)
    decided = sum(s["decided"]["cases"] for s in rows)
    decided_correct = sum(s["decided"]["correct"] for s in rows)
    decided_2cm = sum(s["band_2cm"]["decided"]["cases"] for s in rows)
    decided_2cm_correct = sum(s["band_2cm"]["decided"]["correct"] for s in rows)
    return {
        "seeds": list(summaries),
        "cases": cases,
        "correct": sum(s["correct"] for s in rows),
        "false_landable": sum(s["false_landable"] for s in rows),
        "false_unlandable": sum(s["false_unlandable"] for s in rows),
        "decided": {"cases": decided, "correct": decided_correct,
                    "correct_fraction": decided_correct / decided if decided else 1.0},
        "band_2cm": {"decided": {"cases": decided_2cm, "correct": decided_2cm_correct,
                                 "correct_fraction": decided_2cm_correct / decided_2cm if decided_2cm else 1.0}},
        "indeterminate": {"cases": sum(s["indeterminate"]["cases"] for s in rows)},
        "critical_false_landable": sum(s["critical_false_landable"] for s in rows),
        "unsafe_touchdowns": sum(s["unsafe_touchdowns"] for s in rows),
        "touchdowns": sum(len(s["touchdowns"]) for s in rows),
        "seconds_per_site": sum(s["seconds_per_site"] * s["cases"] for s in rows) / cases,
        "max_seconds_per_site": max(s["max_seconds_per_site"] for s in rows),
        "passed": all(s["passed"] for s in rows),
        "seeds_missed": [seed for seed, s in summaries.items() if not s["passed"]],
    }


def run_seeds(cases: int, seeds: list[int], plot_dir: Path | None = None, progress=None) -> dict[int, dict]:
    """The suite's summary per seed (`landsite bench perception`): one assessment PNG per site into
    `plot_dir` (per seed in `seed<N>/` when there are several); `progress(seed, done, total)` per site."""
    from perception import PerceptionError

    if plot_dir is not None:
        try:
            plot_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise PerceptionError(f"--plots: cannot make {plot_dir}: {exc.strerror}") from None
    summaries = {}
    for seed in seeds:
        seed_dir = plot_dir / f"seed{seed}" if plot_dir is not None and len(seeds) > 1 else plot_dir
        if seed_dir is not None:
            seed_dir.mkdir(parents=True, exist_ok=True)
        summaries[seed] = run_suite(cases, seed, seed_dir,
                                    None if progress is None else (lambda done, total, s=seed: progress(s, done, total))
                                    ).summary()
    return summaries
