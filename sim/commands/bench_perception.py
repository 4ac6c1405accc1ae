"""`landsite bench perception`: the generated perception suite, measured.

Every case is a real MuJoCo world: ground plane at a random height, the
landsite quadrotor (models/quadrotor.xml, attached, its geoms in group 3)
hovering over the site, and one kind of site content from `sim/obstacles.py`.
The lidar sweeps 180 deg of yaw kinematically (`perception.kinematic_sweep`),
the points are gridded and assessed, and the verdict is compared with the
label computed from the generating geometry and the vehicle's limits
(`sim.obstacles.ground_truth_label`). A landable verdict also has its chosen
touchdown point checked against the true geometry.

Labels are about the bare airframe. The assessor adds a footprint margin
(its allowance for map and touchdown errors), so a site whose label changes
when that margin is added to the footprint lies in the *margin band*: its
verdict is a question of that policy, not of perception. No drawn site is
dropped. Band sites are decided from the geometry alone (the label computed
twice, bare and with the margin), never from the assessor's verdict; they
stay in the suite, scored against the bare label: "not landable" on a
bare-landable band site is the designed caution (it counts as false
unlandable over all cases), "landable" on an unsafe one is a false landable
wherever it happens.

Printed: the confusion matrix over the clear-cut sites (what the 98 % target
is judged on) and over all sites, the margin band's outcomes, per-category
results, wall time per site (sweep + map + assessment) and lidar rays/s
beside bare `mj_multiRay` rays/s measured on the same worlds in the same run.
"""
from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

EXIT_OK, EXIT_FAILED = 0, 1
MODEL_PATH = Path(__file__).resolve().parents[2] / "models" / "quadrotor.xml"
VEHICLE_PREFIX = "vehicle/"

# Case mix of the suite (fractions of the total), in generation order.
CATEGORIES = (
    ("flat", 0.08), ("slope", 0.16), ("crate", 0.14), ("rocks", 0.14), ("shifted", 0.06),
    ("parked_quadrotor", 0.06), ("ledge", 0.09), ("rubble", 0.12), ("occluded", 0.15),
)
CRITICAL_OBSTACLE_M = 0.15
CRITICAL_SLOPE_DEG = 15.0
MIN_CORRECT_FRACTION = 0.98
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
    touchdown_safe: bool
    seconds: float
    rays: int
    ray_seconds: float
    bare_ray_seconds: float
    metrics: dict = field(repr=False, default_factory=dict)

    @property
    def correct(self) -> bool:
        return self.truth_landable == self.predicted_landable and (self.touchdown_safe or not self.predicted_landable)

    @property
    def false_landable(self) -> bool:
        return self.predicted_landable and not (self.truth_landable and self.touchdown_safe)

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

    @property
    def margin_band(self) -> bool:
        """The label flips when the margin is added: the verdict there is the margin's policy."""
        return self.truth.landable != self.truth_with_margin.landable


def generate_suite(count: int, seed: int, vehicle_xml: str, footprint, config) -> list[SuiteSite]:
    """`count` sites over CATEGORIES drawn from `seed`, every draw kept (margin-band ones too)."""
    import numpy as np

    from sim.obstacles import ground_truth_label

    rng = np.random.default_rng(seed)
    airframe = dataclasses.replace(footprint, margin_m=0.0)
    shares = [max(1, round(f * count)) for _, f in CATEGORIES]
    shares[0] += count - sum(shares)
    sites = []
    for (category, _), n in zip(CATEGORIES, shares):
        for index in range(n):
            case = _draw_case(category, index, rng)
            spec, features = build_world(case, vehicle_xml)
            truth = ground_truth_label(features, case.center_xy, case.ground_z, airframe, config)
            with_margin = ground_truth_label(features, case.center_xy, case.ground_z, footprint, config)
            slack = _position_slack(features, case, airframe, config) if truth.landable else None
            sites.append(SuiteSite(case, spec, tuple(features), truth, with_margin, slack))
    return sites


def _position_slack(features, case: SuiteCase, airframe, config) -> float:
    """The widest footprint margin (to SLACK_RESOLUTION_M, at most SLACK_MAX_M) a landable site still
    fits with: how far the vehicle may miss the best touchdown point. A wider margin only adds to
    every zone, so the label is monotonic in it and bisection holds."""
    from sim.obstacles import ground_truth_label

    def landable_with(margin_m: float) -> bool:
        return ground_truth_label(features, case.center_xy, case.ground_z,
                                  dataclasses.replace(airframe, margin_m=margin_m), config).landable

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
        p = {"slope_deg": float(rng.uniform(0.0, 30.0)), "direction_rad": angle}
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
        p = {"height_m": _uniform(rng, 0.08, 0.3)}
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

    from sim import obstacles

    rng = np.random.default_rng(case.seed)
    spec = mujoco.MjSpec()
    vehicle = mujoco.MjSpec.from_string(vehicle_xml)
    spec.option.integrator = vehicle.option.integrator
    spec.option.timestep = vehicle.option.timestep
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05],
                            pos=[case.center_xy[0], case.center_xy[1], case.ground_z])
    c, z, p = case.center_xy, case.ground_z, case.params
    features = []
    if case.category == "slope":
        features.append(obstacles.add_slope_patch(spec, c, z, rng, slope_deg=p["slope_deg"],
                                                  direction_rad=p["direction_rad"]))
    elif case.category in ("crate", "shifted"):
        features.append(obstacles.add_crate(spec, c, z, rng, size_m=p["size_m"], height_m=p["height_m"],
                                            offset_xy=p["offset_xy"]))
    elif case.category == "rocks":
        features.append(obstacles.add_rocks(spec, c, z, rng, count=p["count"], height_m=p["height_m"],
                                            spread_m=p["spread_m"]))
    elif case.category == "parked_quadrotor":
        features.append(obstacles.add_parked_quadrotor(spec, c, z, rng, offset_xy=p["offset_xy"]))
    elif case.category == "ledge":
        features.append(obstacles.add_ledge(spec, c, z, rng, height_m=p["height_m"],
                                            edge_offset_m=p["edge_offset_m"], direction_rad=p["direction_rad"]))
    elif case.category == "rubble":
        features.append(obstacles.add_rubble(spec, c, z, rng, height_m=p["height_m"]))
    elif case.category == "occluded":
        features.append(obstacles.add_wall(spec, c, z, rng, distance_m=p["wall_distance_m"],
                                           height_m=p["wall_height_m"], direction_rad=p["direction_rad"]))
        if "rock_height_m" in p:
            features.append(obstacles.add_rocks(spec, c, z, rng, height_m=p["rock_height_m"], spread_m=0.1))
    hover = spec.worldbody.add_frame(pos=[c[0] + case.sensor_offset_xy[0], c[1] + case.sensor_offset_xy[1],
                                          z + case.altitude_m])
    hover.attach_body(vehicle.body("quadrotor"), VEHICLE_PREFIX, "")
    return spec, features


def run_case(site: SuiteSite, footprint, assess_config, plot_dir: Path | None = None) -> CaseResult:
    """Compile, sweep, map and assess one site; check a landable verdict's touchdown point."""
    import mujoco
    import numpy as np

    from perception import (ElevationMap, Lidar, LidarConfig, PoseError, SweepPlan, assess_site,
                            kinematic_sweep, plot_assessment)
    from sim.obstacles import ground_truth_label

    case = site.case
    model = site.spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    lidar = Lidar(model, LidarConfig(range_noise_m=case.range_noise_m, seed=case.seed % 2**31),
                  site=VEHICLE_PREFIX + "lidar")
    sweep_rng = np.random.default_rng(case.seed + 1)
    z_hover = case.ground_z + case.altitude_m
    plan = SweepPlan((case.center_xy[0] + case.sensor_offset_xy[0],
                      case.center_xy[1] + case.sensor_offset_xy[1], z_hover),
                     yaw_start_rad=case.yaw_start_rad, yaw_rate_radps=case.yaw_rate_radps)

    t0 = time.perf_counter()
    sweep = kinematic_sweep(lidar, data, plan, sweep_rng, PoseError(**case.pose_error))
    scans = sweep.scans
    t_swept = time.perf_counter()
    emap = ElevationMap(case.center_xy, half_size_m=1.5)
    for scan in scans:
        emap.add_scan(scan)
    assessment = assess_site(emap, case.center_xy, footprint, assess_config)
    seconds = time.perf_counter() - t0

    bare = _bare_multiray_seconds(lidar, data, plan, len(scans))
    safe = True
    predicted = assessment.landable and not assessment.undecidable
    if predicted:
        # The bare airframe where the vehicle lands: at the touchdown point its biased estimate gives.
        true_xy = np.asarray(assessment.touchdown_xyz[:2]) - sweep.position_bias_m[:2]
        safe = ground_truth_label(site.features, true_xy, case.ground_z, dataclasses.replace(footprint, margin_m=0.0),
                                  dataclasses.replace(assess_config, shift_radius_m=0.0)).landable
    if plot_dir is not None:
        plot_assessment(emap, assessment, plot_dir / f"{case.name}.png")
    return CaseResult(case=case, truth_landable=site.truth.landable, truth_reason=site.truth.reason,
                      truth_limit_usage=site.truth.limit_usage, position_slack_m=site.position_slack_m,
                      margin_band=site.margin_band,
                      predicted_landable=predicted, undecidable=assessment.undecidable,
                      reason=assessment.reason, touchdown_safe=safe, seconds=seconds,
                      rays=len(scans) * lidar.config.beams, ray_seconds=t_swept - t0,
                      bare_ray_seconds=bare, metrics=assessment.metrics)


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
    tp = sum(c.truth_landable and c.predicted_landable and c.touchdown_safe for c in results)
    tn = sum(not c.truth_landable and not c.predicted_landable for c in results)
    fl = sum(c.false_landable for c in results)
    fu = sum(c.false_unlandable for c in results)
    return {"cases": len(results), "correct": tp + tn, "false_landable": fl, "false_unlandable": fu,
            "correct_fraction": (tp + tn) / len(results) if results else 1.0,
            "confusion": {"truth_landable": {"predicted_landable": tp, "predicted_unlandable": fu},
                          "truth_unlandable": {"predicted_landable": fl, "predicted_unlandable": tn}},
            "critical_false_landable": sum(c.critical for c in results),
            "unsafe_touchdowns": sum(c.predicted_landable and not c.touchdown_safe for c in results),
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
        passed = (clear_cut["correct_fraction"] >= MIN_CORRECT_FRACTION and summary["critical_false_landable"] == 0)
        summary.update({
            "passed": passed,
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
            "seconds_per_site": sum(c.seconds for c in r) / len(r),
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
    return {"case": c.case.name, "margin_band": c.margin_band, "truth": c.truth_landable,
            "truth_reason": c.truth_reason, "truth_limit_usage": c.truth_limit_usage,
            "position_slack_m": c.position_slack_m,
            "predicted": c.predicted_landable, "reason": c.reason,
            "touchdown_safe": c.touchdown_safe, "params": c.case.params}


def run_suite(count: int = 220, seed: int = 0, plot_dir: Path | None = None, progress=None) -> SuiteResult:
    """Generate and run the suite with the landsite vehicle and the default AssessConfig."""
    import mujoco

    from perception import AssessConfig
    from sim.obstacles import vehicle_footprint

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


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "perception", help="generated lidar/assessment suite: confusion matrix, time per site, rays/s",
        description="Generate COUNT real MuJoCo site worlds (flat, slopes 0-30 deg, crates and rocks "
                    "3-50 cm, parked quadrotor, ledges, rubble, partly occluded sites; range noise up to "
                    "3 cm, pose error), sweep the lidar over each, assess it and compare with the label "
                    "from the generating geometry. Sites whose label flips when the assessor's footprint "
                    "margin is added (the margin band, decided from the geometry) are kept and reported "
                    "apart. Exit 1 if fewer than 98 % of the clear-cut sites are correct or any site, "
                    "band included, with an obstacle >= 15 cm or a slope >= 15 deg is called landable.")
    p.add_argument("--cases", type=int, default=220, help="number of generated sites (default 220)")
    p.add_argument("--seed", type=int, default=0, help="suite seed (default 0)")
    p.add_argument("--plots", metavar="DIR", help="write one assessment PNG per site into DIR")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the tables")
    p.set_defaults(handler=bench)


def bench(args) -> int:
    from perception import PerceptionError

    if args.cases < 1:
        raise PerceptionError(f"--cases: must be >= 1, got {args.cases}")
    plot_dir = None
    if args.plots:
        plot_dir = Path(args.plots)
        plot_dir.mkdir(parents=True, exist_ok=True)

    def progress(done: int, total: int) -> None:
        if done % 20 == 0 or done == total:
            print(f"  perception suite: {done}/{total} sites", file=sys.stderr, flush=True)

    s = run_suite(args.cases, args.seed, plot_dir, progress).summary()
    if args.json:
        print(json.dumps(s))
    else:
        _print_tables(s)
    return EXIT_OK if s["passed"] else EXIT_FAILED


def _print_tables(s: dict) -> None:
    k, b = s["clear_cut"], s["margin_band"]
    print(f"perception suite: {s['cases']} sites = {k['cases']} clear-cut + {b['cases']} in the margin band "
          f"(bare-airframe label flips when the {100 * b['margin_m']:.0f} cm footprint margin is added); "
          f"truth is the bare-geometry label throughout")
    print(f"clear-cut (judged, target >= {100 * MIN_CORRECT_FRACTION:.0f} %): {_headline(k)}")
    print(f"all sites, band included:          {_headline(s)}")
    print(f"margin band: {b['cases']} sites ({b['truth_landable']} landable bare): {b['landed']} landed safely, "
          f"{b['cautious_unlandable']} cautious 'not landable' (designed), {b['correct_unlandable']} rightly "
          f"not landable, {b['false_landable']} false landable ({b['critical_false_landable']} critical)")
    print(f"critical (obstacle >= 15 cm or slope >= 15 deg called landable), all sites: "
          f"{s['critical_false_landable']}; unsafe touchdowns: {s['unsafe_touchdowns']}")
    print()
    _print_matrix("clear-cut", k["confusion"])
    _print_matrix("all sites", s["confusion"])
    print(f"{'truth limit usage':18s}{'cases':>7s}{'wrong':>7s}{'in band':>9s}   (usage: the best touchdown point's "
          f"largest metric / its limit; > 1 not landable)")
    for u in s["by_truth_limit_usage"]:
        print(f"{u['usage_from']:>6.2f} - {u['usage_to']:<9.2f}{u['cases']:>7d}{u['wrong']:>7d}{u['wrong_in_margin_band']:>9d}")
    print()
    print("exact-geometry ceiling (an assessor knowing every surface exactly, keeping a positional allowance): "
          + ", ".join(f"{100 * e['allowance_m']:.0f} cm {100 * e['correct_fraction']:.1f} %"
                      for e in s["exact_geometry_ceiling"]))
    print()
    print(f"{'category':18s}{'cases':>7s}{'band':>6s}{'correct':>9s}{'false L':>9s}{'false U':>9s}{'undecid.':>10s}")
    for name, e in s["per_category"].items():
        print(f"{name:18s}{e['cases']:>7d}{e['margin_band']:>6d}{e['correct']:>9d}{e['false_landable']:>9d}"
              f"{e['false_unlandable']:>9d}{e['undecidable']:>10d}")
    print()
    print(f"sweep ({s['scans_per_site']:.0f} scans) + map + assessment: {s['seconds_per_site']:.3f} s per site "
          f"(max {s['max_seconds_per_site']:.3f} s; target < 0.2 s)")
    print(f"lidar {s['lidar_rays_per_s'] / 1e6:.2f} M rays/s (noise, timing, points included) vs bare "
          f"mj_multiRay {s['bare_multiray_rays_per_s'] / 1e6:.2f} M rays/s in this run: ratio {s['lidar_over_bare']:.2f}")
    listed = {e["case"] for e in s["errors"]}
    for e in s["errors"] + [e for e in b["cases_list"] if e["case"] not in listed]:
        truth = "landable" if e["truth"] else f"not landable ({e['truth_reason']})"
        said = "landable" if e["predicted"] else f"not landable ({e['reason']})"
        verdict = "wrong" if e["case"] in listed else "right"
        where = " [margin band]" if e["margin_band"] else ""
        print(f"  {verdict}: {e['case']}{where}: truth {truth}, said {said}"
              f"{'' if e['touchdown_safe'] else ', touchdown unsafe'}")


def _headline(s: dict) -> str:
    return (f"{s['correct']}/{s['cases']} correct ({100 * s['correct_fraction']:.1f} %), "
            f"{s['false_landable']} false landable, {s['false_unlandable']} false unlandable, "
            f"{s['undecidable']} undecidable")


def _print_matrix(title: str, c: dict) -> None:
    print(f"{title:22s}{'said landable':>15s}{'said not':>10s}")
    print(f"{'  truth landable':22s}{c['truth_landable']['predicted_landable']:>15d}"
          f"{c['truth_landable']['predicted_unlandable']:>10d}")
    print(f"{'  truth not landable':22s}{c['truth_unlandable']['predicted_landable']:>15d}"
          f"{c['truth_unlandable']['predicted_unlandable']:>10d}")
    print()
