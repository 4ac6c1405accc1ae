"""Landing-site assessment from an elevation map.

The footprint is radially symmetric (the vehicle may touch down at any yaw):
an inner *belly* disc, the *feet* annulus and an outer *rotor* ring. For
each candidate touchdown point within `shift_radius_m` of the nominal site
centre, a plane is fitted robustly (locally optimised MSAC, then Tukey
IRLS, on 10 cm block means over 1.5 footprint radii, so neither an obstacle
nor a step tilts it) and the cell residuals are checked zone by zone
against the vehicle's limits:

- feet annulus: |height - plane| <= max_foot_step_m (a foot on a rock or in
  a hole tilts the vehicle), also against a drop hidden in a lidar shadow,
- belly disc / rotor ring: height above the plane <= that zone's clearance
  minus `clearance_margin_m` (nothing may touch the underside),
- slope of the plane <= max_slope_deg, RMS residual <= max_roughness_m,
- coverage (fraction of footprint cells with enough points) >= min_coverage,
  else that candidate is undecidable.

Thresholds work on cell means, not on raw points, so range noise does not
raise false alarms; under the feet a cell's step is raised by `peak_spread_k`
times its spread beyond the site's noise floor, because a 5 cm cell mean
averages a rock's peak down below what a 2 cm foot stands on. A cell across
a zone border is judged, zone by zone, on the returns of its sub-cells
(`ElevationMap.sub_stats`) inside that zone, and a sub-cell whose mean stands
out of its cell's is judged on its own too. Belly and rotor heights are judged
`margin_sigmas` standard errors of their mean on the unsafe side. The
positional margin grows with the estimate's reported uncertainty
(`positional_margin_m`). The best landable
candidate (lowest landing cost) wins; when no grid candidate passes, the grid
points that could pass somewhere in their grid cell are refined on a finer
grid (`refine_step_m`) first. If none is landable the reason is that of the
candidate closest to passing.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from perception import assess_kernels as kernels
from perception.config import PerceptionError, require_int, require_range
from perception.elevation import SUB, ElevationMap
from perception.landable import Footprint, Limits, judge

TUKEY_C = 2.0  # residuals beyond 2 scales get no weight: a step of a few cm must not tilt the plane
HOLE_REACH_CELLS = 2  # how far from an unknown cell the known heights bounding it are looked for
REFINED_HYPOTHESES = 6  # best plane hypotheses per candidate that are refined and compared
NOISE_VARIANCE_SIGMAS = 1.0  # spread counted as a peak only beyond the noise variance plus its own scatter
REFINE_LEVELS = 2  # margin reductions a grid candidate is tried with to rank it for refinement
# A not-landable verdict whose broken limits are each missed by less than this many standard errors of
# the check's value is undecidable (swept again, then bad): at 3 cm of range noise a level spot's steps
# read 4.1-4.6 cm against the 4 cm limit, and a 9 deg slope's settled attitude 10.5-12 deg.
NOISE_UNSURE_SIGMAS = 1.0
ENVELOPE_SIGMAS = 1.25  # standard deviations of a noisy level cell's highest return taken off it (upper_envelope)


@dataclass(frozen=True)
class AssessConfig:
    max_slope_deg: float = 10.0
    max_foot_step_m: float = 0.04
    clearance_margin_m: float = 0.03
    max_roughness_m: float = 0.03
    # Deepest the surface may fall below the standing plane anywhere under the footprint (landable.judge):
    # deeper is an edge or a pedestal's side, not a dip; twice the foot step, so a ledge of a step or two
    # under a rotor tip is a dip, and the 3-4 cm noise of a sparse cell's mean is not a drop.
    max_drop_m: float = 0.08
    min_coverage: float = 0.7
    min_points_per_cell: int = 3
    plane_radius_factor: float = 1.5  # the plane is fitted over this many footprint radii
    plane_cell_m: float = 0.1         # cell size the plane is fitted on (block means of map cells)
    shift_radius_m: float = 0.2
    shift_step_m: float = 0.05
    # When no grid candidate passes: the grid points that could pass somewhere in their grid cell are
    # refined on this finer grid over that cell (0: no refinement), at most refine_candidates of them.
    refine_step_m: float = 0.01
    refine_candidates: int = 6
    inlier_scale_m: float = 0.01      # residual scale of the plane fit (block-mean noise); a 5 cm step is 5 of it
    plane_iterations: int = 5
    ransac_hypotheses: int = 256
    ransac_seed: int = 0
    confident_margin: float = 0.5     # normalised margin to a limit at which confidence saturates
    # Below this confidence a landable spot is undecidable, never landable (docs/perception.md,
    # "Confidence"): the less of the footprint was seen, the wider the margin the seen part must keep to
    # every limit: none at full coverage (0.5 is a spot on a limit there), 12.5 % of the limit at 80 %
    # coverage, 21 % at the least coverage decided (0.7).
    min_confidence: float = 0.5
    peak_spread_k: float = 0.4        # a feet cell's step is raised by this many of its spread in excess of the noise
    # The state estimate's error between the sweep and the touchdown, as standard deviations: an attitude
    # error shifts the map by about the sensor range times it (relative to the position the vehicle then
    # lands with) and tilts it, a position error (drift, jitter) moves the touchdown. The footprint margin
    # grows with both, hypot(footprint margin, margin_sigmas * that offset's sigma), and the slope limit
    # shrinks by margin_sigmas attitude sigmas. margin_sigmas is also how many standard errors the belly
    # and rotor heights are raised by, and the allowance a distinct sub-cell is judged with.
    attitude_sigma_rad: float = 0.0
    position_sigma_m: float = 0.0
    margin_sigmas: float = 1.5
    # The standard deviation (per axis) of the estimate's position bias, held over a sweep and the landing
    # after it, when the touchdown must lie within shift_radius_m of the nominal point in the world, not
    # only in the estimate's frame. The bias moves the map and the touchdown alike, so it cancels under
    # the footprint (a landable spot is landable wherever the bias puts the circle), but not against the
    # site's circle: with it the touchdown is chosen within shift_radius_m less margin_sigmas of it on
    # both horizontal axes (their hypot). Off (0) by default: docs/perception.md, "The position bias and
    # the site's circle", has what it costs.
    position_bias_sigma_m: float = 0.0

    def __post_init__(self) -> None:
        require_range("max_slope_deg", self.max_slope_deg, 0.0, 60.0, lo_open=True)
        require_range("max_foot_step_m", self.max_foot_step_m, 0.0, 1.0, lo_open=True)
        require_range("clearance_margin_m", self.clearance_margin_m, 0.0, 1.0)
        require_range("max_roughness_m", self.max_roughness_m, 0.0, 1.0, lo_open=True)
        require_range("max_drop_m", self.max_drop_m, 0.0, 1.0, lo_open=True)
        require_range("min_coverage", self.min_coverage, 0.0, 1.0, lo_open=True)
        require_int("min_points_per_cell", self.min_points_per_cell, lo=1)
        require_range("plane_radius_factor", self.plane_radius_factor, 1.0, 5.0)
        require_range("plane_cell_m", self.plane_cell_m, 0.0, 1.0, lo_open=True)
        require_range("shift_radius_m", self.shift_radius_m, 0.0, 10.0)
        require_range("shift_step_m", self.shift_step_m, 0.0, 10.0, lo_open=True)
        require_range("refine_step_m", self.refine_step_m, 0.0, self.shift_step_m)
        if 0.0 < self.refine_step_m < 0.1 * self.shift_step_m:
            raise PerceptionError(f"refine_step_m: must be 0 or >= shift_step_m / 10 "
                                  f"({0.1 * self.shift_step_m}), got {self.refine_step_m}")
        require_int("refine_candidates", self.refine_candidates, lo=1)
        require_range("inlier_scale_m", self.inlier_scale_m, 0.0, 1.0, lo_open=True)
        require_int("plane_iterations", self.plane_iterations, lo=1)
        require_int("ransac_hypotheses", self.ransac_hypotheses, lo=1)
        require_int("ransac_seed", self.ransac_seed, lo=0)
        require_range("confident_margin", self.confident_margin, 0.0, 10.0, lo_open=True)
        require_range("min_confidence", self.min_confidence, 0.0, 1.0)
        require_range("peak_spread_k", self.peak_spread_k, 0.0, 2.0)
        require_range("attitude_sigma_rad", self.attitude_sigma_rad, 0.0, 0.2)
        require_range("position_sigma_m", self.position_sigma_m, 0.0, 1.0)
        require_range("margin_sigmas", self.margin_sigmas, 0.0, 10.0)
        require_range("position_bias_sigma_m", self.position_bias_sigma_m, 0.0, 1.0)


@dataclass(frozen=True)
class Assessment:
    """The verdict on one site.

    `landing_cost` is dimensionless: 1 on a level, smooth pad at the nominal
    centre, plus each metric's fraction of its limit and the shift's
    fraction of the shift radius (so it exceeds 2 when some limit is broken;
    infinite for an undecidable site).
    `confidence` in [0, 1]: coverage times how far the deciding metric is
    from its limit (0.5 on the limit). `undecidable` means no candidate had
    enough coverage, or no landable candidate reached `min_confidence`, or the
    closest to passing missed a limit by less than `min_confidence` allows on
    its coverage; such a site is not landable.
    """

    landable: bool
    undecidable: bool
    reason: str
    metrics: dict
    landing_cost: float
    confidence: float
    touchdown_xyz: tuple[float, float, float]
    nominal_xy: tuple[float, float]
    footprint: Footprint = field(repr=False)
    config: AssessConfig = field(repr=False)

    def to_dict(self) -> dict:
        """Plain JSON types; what is undefined for an undecidable site is null."""
        return {"landable": self.landable, "undecidable": self.undecidable, "reason": self.reason,
                "landing_cost": _finite(self.landing_cost), "confidence": self.confidence,
                "touchdown_xyz": [_finite(v) for v in self.touchdown_xyz], "nominal_xy": list(self.nominal_xy),
                "metrics": self.metrics}


def assess_site(elevation_map: ElevationMap, nominal_xy: tuple[float, float], footprint: Footprint,
                config: AssessConfig = AssessConfig()) -> Assessment:
    """Decide whether the vehicle can land within `shift_radius_m` of `nominal_xy`."""
    nominal = np.asarray(nominal_xy, float)
    bias_m = math.sqrt(2.0) * config.margin_sigmas * config.position_bias_sigma_m
    config = dataclasses.replace(config, shift_radius_m=max(0.0, config.shift_radius_m - bias_m),
                                 position_bias_sigma_m=0.0)
    footprint = dataclasses.replace(footprint, margin_m=positional_margin_m(elevation_map, footprint, config))
    fit_radius = config.plane_radius_factor * footprint.radius_m
    reach = max(fit_radius, footprint.radius_m) + config.shift_radius_m
    if reach > elevation_map.half_size_m - np.max(np.abs(nominal - elevation_map.center_xy)):
        raise PerceptionError(
            f"footprint: radius {footprint.radius_m:.3f} m (x plane_radius_factor {config.plane_radius_factor} "
            f"for the plane fit) + shift_radius_m {config.shift_radius_m} m "
            f"around {tuple(nominal)} does not fit in the map (half_size_m {elevation_map.half_size_m} m "
            f"around {tuple(elevation_map.center_xy)})")

    site = _site_cells(elevation_map, nominal, reach, footprint.radius_m + config.shift_radius_m, config)
    centers = _candidate_centers(nominal, config)
    ev = _evaluate(site, centers, _planes(site, centers, fit_radius, footprint, config), footprint, config)
    if not ev["landable"].any() and config.refine_step_m > 0:
        # The grid may miss a spot between its points: look between the grid points that could still
        # pass somewhere in their grid cell (docs/perception.md, "Local candidate refinement").
        fine = _refined_centers(site, centers, ev, footprint, config)
        if len(fine):
            fine_ev = _evaluate(site, fine, _planes(site, fine, fit_radius, footprint, config), footprint, config)
            centers = np.concatenate([centers, fine])
            ev = {k: np.concatenate([v, fine_ev[k]]) if k != "m" and k != "usage" else
                  {kk: np.concatenate([vv, fine_ev[k][kk]]) for kk, vv in v.items()} for k, v in ev.items()}
    return _verdict(elevation_map, site, nominal, centers, ev, footprint, config)


def _site_cells(elevation_map: ElevationMap, nominal: np.ndarray, reach: float, zone_reach: float,
                config: AssessConfig) -> dict:
    """The map cells any candidate footprint can touch (within `zone_reach` of the nominal centre), their
    sub-cells, and the plane-fit blocks within `reach`, flattened, with what the checks need."""
    cx, cy = elevation_map.cell_centers()
    dist = np.hypot(cx - nominal[0], cy - nominal[1])
    known_grid = elevation_map.count >= config.min_points_per_cell
    mean_grid = np.where(known_grid, elevation_map.mean, np.nan)
    spread_grid = np.where(known_grid, elevation_map.spread, np.nan)
    floor = _noise_floor(spread_grid[dist <= reach + elevation_map.cell_m])
    near = dist <= zone_reach + elevation_map.cell_m
    # The plane is fitted on coarser cells (block means): as good for a plane, several times cheaper.
    px, py, pz, pknown = _blocks(elevation_map, config)
    pnear = np.hypot(px - nominal[0], py - nominal[1]) <= reach + config.plane_cell_m
    count, mean = elevation_map.count[near], mean_grid[near]
    hole_low = _hole_floor(mean_grid, known_grid, elevation_map.count > 0)[near]

    # Sub-cells (SUB x SUB per cell), rows = cells, columns = sub-cells.
    n = elevation_map.cells
    sub = [a.reshape(n, SUB, n, SUB).transpose(0, 2, 1, 3)[near].reshape(-1, SUB * SUB).astype(float)
           for a in elevation_map.sub_stats()]
    offsets = ((np.arange(SUB) + 0.5) / SUB - 0.5) * elevation_map.cell_m
    sub_dy, sub_dx = (v.ravel() for v in np.meshgrid(offsets, offsets, indexing="ij"))
    sub_n = sub[0]
    sub_enough = sub_n >= config.min_points_per_cell
    with np.errstate(invalid="ignore", divide="ignore"):
        sub_mean = np.where(sub_enough, sub[1] / sub_n + elevation_map.z_ref, np.nan)
    # A sub-cell whose mean stands out of its cell's by more than margin_sigmas of its own noise holds
    # structure the cell mean averages away (a block's edge, a rock's flank): it is judged on its own.
    sub_noise = config.margin_sigmas * floor / np.sqrt(np.maximum(sub_n, 1))
    distinct = sub_enough & known_grid[near][:, None] & (np.abs(sub_mean - mean[:, None]) > sub_noise)
    cell_i, sub_j = np.nonzero(distinct)
    return {
        "nominal": nominal, "near": near, "floor": floor,
        "x": cx[near], "y": cy[near], "z": mean, "known": known_grid[near], "count": count,
        "peak_excess": _peak_excess(spread_grid[near], count, floor),
        "hole_low": hole_low,
        # The columns the one definition of landable (`landable.judge`) reads: obstacles on each cell's
        # upper envelope, drops on cell and sub-cell means (or, unseen, the hole floor).
        **_landable_columns(elevation_map, near, known_grid[near], mean, count, hole_low, sub_n, sub_mean,
                         sub_dx, sub_dy, cx[near], cy[near], floor),
        "sub_n": sub_n, "sub_sum": sub[1], "sub_sumsq": sub[2], "z_ref": elevation_map.z_ref,
        "sub_dx": sub_dx, "sub_dy": sub_dy, "sub_reach": float(np.hypot(offsets[0], offsets[0])),
        "distinct_cell": cell_i, "distinct_dx": sub_dx[sub_j], "distinct_dy": sub_dy[sub_j],
        "distinct_mean": sub_mean[cell_i, sub_j], "distinct_noise": sub_noise[cell_i, sub_j],
        "px": px[pnear], "py": py[pnear], "pz": np.where(pknown[pnear], pz[pnear], 0.0), "pknown": pknown[pnear],
    }


def _landable_columns(elevation_map: ElevationMap, near: np.ndarray, known: np.ndarray, mean: np.ndarray,
                   count: np.ndarray, hole_low: np.ndarray, sub_n: np.ndarray, sub_mean: np.ndarray,
                   sub_dx: np.ndarray, sub_dy: np.ndarray, x: np.ndarray, y: np.ndarray, floor: float) -> dict:
    """Columns (x, y, upper, lower, mid) for `landable.judge` (the compiled checks already judge the
    means, roughness included, so mid is unknown here):

    - every known cell's upper envelope, placed at the sub-cell holding its highest return: an obstacle is
      placed to a sub-cell's half diagonal while its height is judged on the cell's returns (a sub-cell's
      1-3 returns are too few to tell a peak from noise);
    - for drops, every cell's mean (or, unseen, its hole floor: the lowest known height around it) at its
      centre, as the compiled checks place a cell's value, and every sub-cell's lower envelope at the
      sub-cell's centre where it holds min_points_per_cell returns (an edge placed to a sub-cell).
    """
    n = elevation_map.cells
    sub_max = elevation_map.sub_max_height.reshape(n, SUB, n, SUB).transpose(0, 2, 1, 3)[near].reshape(-1, SUB * SUB)
    top = np.argmax(np.where(np.isfinite(sub_max), sub_max, -np.inf), axis=1)
    envelope = np.where(known, upper_envelope(elevation_map.max_height[near], mean, count, floor), np.nan)
    own = np.isfinite(sub_mean)
    cell_i, sub_j = np.nonzero(own)
    k, nothing = len(x), np.full(len(x) + len(cell_i), np.nan)
    return {"col_x": np.concatenate([x + sub_dx[top], x, x[cell_i] + sub_dx[sub_j]]),
            "col_y": np.concatenate([y + sub_dy[top], y, y[cell_i] + sub_dy[sub_j]]),
            "upper": np.concatenate([envelope, nothing]),
            "lower": np.concatenate([np.full(k, np.nan), np.where(known, mean, hole_low),
                                     lower_envelope(sub_mean, sub_n, floor)[cell_i, sub_j]]),
            "mid": np.concatenate([np.full(k, np.nan), nothing])}


def _planes(site: dict, centers: np.ndarray, fit_radius: float, footprint: Footprint,
            config: AssessConfig) -> np.ndarray:
    px, py, pknown = site["px"], site["py"], site["pknown"]
    fitted = np.empty((len(centers), len(px)), bool)
    kernels.within_mask(np.ascontiguousarray(centers[:, 0]), np.ascontiguousarray(centers[:, 1]), px, py,
                        float(fit_radius), fitted)
    fitted &= pknown[None, :]
    return _robust_planes(px, py, site["pz"], pknown, centers, fitted, footprint.radius_m, config)


def _evaluate(site: dict, centers: np.ndarray, plane: np.ndarray, footprint: Footprint,
              config: AssessConfig, sub_cells: bool = True) -> dict:
    """Metrics, limit usage and verdict of every candidate touchdown point (rows of `centers`) on its plane.

    A cell belongs to the zone its centre lies in. With `sub_cells`, a cell across a zone border is judged,
    for each zone its sub-cells reach, on the returns of those sub-cells alone (when they hold at least
    `min_points_per_cell`; else the whole cell, in its centre's zone only), and every distinct sub-cell
    (`_site_cells`) is judged on its own as well, less margin_sigmas of its noise.
    """
    n, cells = len(centers), len(site["x"])
    used, in_footprint = np.empty((n, cells), bool), np.empty((n, cells), bool)
    n_used, n_footprint = np.empty(n, np.int64), np.empty(n, np.int64)
    worst, roughness_sq = np.empty((3, n)), np.empty(n)
    # A lidar shadow hides what lies below the line of sight past its occluder, so an unknown cell may hide
    # a drop down to the lowest known height around its hole (the ground behind a ledge), never something
    # taller than the visible occluder: feet are checked against that drop; unknown cells never count as
    # coverage. Value margins: belly and rotor heights are judged margin_sigmas standard errors of their
    # cell's mean on the unsafe side (feet cells are not: see docs/perception.md, "Value margins").
    # Scalars as floats and np.nonzero's strided indices made contiguous: one compiled signature.
    kernels.evaluate_cells(
        np.ascontiguousarray(centers, dtype=float), np.ascontiguousarray(plane, dtype=float), site["x"], site["y"],
        site["z"], site["known"], site["floor"] / np.sqrt(np.maximum(site["count"], 1)), site["hole_low"],
        site["peak_excess"], np.array([footprint.belly_radius_m, footprint.feet_outer_radius_m, footprint.radius_m]),
        float(site["sub_reach"]), float(config.margin_sigmas), float(config.peak_spread_k),
        float(NOISE_VARIANCE_SIGMAS), int(config.min_points_per_cell), float(site["floor"]), float(site["z_ref"]),
        bool(sub_cells), site["sub_n"], site["sub_sum"], site["sub_sumsq"], site["sub_dx"], site["sub_dy"],
        np.ascontiguousarray(site["distinct_cell"]), site["distinct_dx"], site["distinct_dy"], site["distinct_mean"],
        site["distinct_noise"],
        used, in_footprint, n_used, n_footprint, worst, roughness_sq)
    coverage = n_used / np.maximum(n_footprint, 1)
    m = {
        "coverage": coverage,
        "slope_deg": np.degrees(np.arctan(np.hypot(plane[:, 0], plane[:, 1]))),
        "roughness_m": np.sqrt(roughness_sq),
        "max_step_m": np.where(np.isfinite(worst[1]), worst[1], 0.0),
        "max_belly_height_m": np.where(np.isfinite(worst[0]), worst[0], 0.0),
        "max_rotor_height_m": np.where(np.isfinite(worst[2]), worst[2], 0.0),
    }
    m = with_landable_checks(site, centers, plane, footprint, config, m)
    limits = _limits(footprint, config)
    judged = dict(m, **{k: m[k] + a for k, a in _allowances(config).items()})
    usage = {k: judged[k] / v if v > 0 else np.where(judged[k] > 0, np.inf, 0.0) for k, v in limits.items()}
    worst_usage = np.max(np.stack(list(usage.values())), axis=0)
    decidable = coverage >= config.min_coverage
    return {"plane": plane, "used": used, "in_footprint": in_footprint, "coverage": coverage, "m": m,
            "usage": usage, "worst_usage": worst_usage, "decidable": decidable,
            "landable": decidable & (worst_usage <= 1.0)}


def with_landable_checks(site: dict, centers: np.ndarray, plane: np.ndarray, footprint: Footprint,
                         config: AssessConfig, m: dict) -> dict:
    """The metrics `m` of the compiled checks, each made the worse of itself and the one definition of
    landable (`landable.judge`) on the measured map, whose drop-off check is added.

    The compiled checks are the feet, belly and rotor checks on cell means refined by sub-cells and value
    margins; the definition reads obstacles on the upper envelope and drops (edges, a pedestal's sides)
    under the whole footprint."""
    dx, dy = site["col_x"][None, :] - centers[:, :1], site["col_y"][None, :] - centers[:, 1:]
    level = plane[:, :1] * dx + plane[:, 1:2] * dy + plane[:, 2:]
    shared = judge(dx, dy, site["upper"] - level, site["lower"] - level, site["mid"] - level,
                   plane[:, :2], footprint, landable_limits(footprint, config)).values
    m = dict(m)
    for key in ("max_step_m", "max_belly_height_m", "max_rotor_height_m"):
        m[key] = np.fmax(m[key], shared[key])
    m["max_drop_m"] = shared["max_drop_m"]
    m["settled_tilt_deg"] = shared["settled_tilt_deg"]
    return m


def _allowances(config: AssessConfig) -> dict:
    """What is added to a measured metric before it is judged against its limit."""
    # The whole map tilts with the estimate's attitude error, so the slope is judged on its unsafe side.
    tilt = math.degrees(config.margin_sigmas * config.attitude_sigma_rad)
    return {"slope_deg": tilt, "settled_tilt_deg": tilt}


def landable_limits(footprint: Footprint, config: AssessConfig) -> Limits:
    """The limits of the one definition of landable (`perception.landable.judge`) for this config."""
    return Limits.of(footprint, max_slope_deg=config.max_slope_deg, max_foot_step_m=config.max_foot_step_m,
                     max_drop_m=config.max_drop_m, clearance_margin_m=config.clearance_margin_m,
                     max_roughness_m=config.max_roughness_m)


def _limits(footprint: Footprint, config: AssessConfig) -> dict:
    return {
        "slope_deg": config.max_slope_deg,
        "settled_tilt_deg": config.max_slope_deg,
        "max_step_m": config.max_foot_step_m,
        "max_drop_m": config.max_drop_m,
        "max_belly_height_m": footprint.belly_clearance_m - config.clearance_margin_m,
        "max_rotor_height_m": footprint.rotor_clearance_m - config.clearance_margin_m,
        "roughness_m": config.max_roughness_m,
    }


def _refined_centers(site: dict, centers: np.ndarray, ev: dict, footprint: Footprint,
                     config: AssessConfig) -> np.ndarray:
    """Touchdown points between the grid points, around the grid points that could still pass in their
    grid cell.

    A footprint moved by d has every zone inside the same zone of the unmoved footprint widened by d, so a
    point within d of a grid point can only pass if the grid point passes with its margin reduced by d (on
    about the same plane). The grid points are ranked by the smallest reduction, in REFINE_LEVELS steps up
    to the half diagonal of their grid cell, they pass with (cell centres only, for speed); the best
    `refine_candidates` of them are refined on a `refine_step_m` grid over their cell, within the shift
    radius. Grid points just outside the shift circle count too (with the plane of the nearest
    candidate): their cells reach into it.
    """
    d = config.shift_step_m / math.sqrt(2.0)
    nominal = site["nominal"]
    outer = _candidate_centers(nominal, dataclasses.replace(config, shift_radius_m=config.shift_radius_m + d))
    outer = outer[np.hypot(*(outer - nominal).T) > config.shift_radius_m + 1e-9]
    points = np.concatenate([centers, outer])
    nearest = np.argmin(np.hypot(outer[:, None, 0] - centers[None, :, 0], outer[:, None, 1] - centers[None, :, 1]),
                        axis=1)
    a, b, c = ev["plane"][nearest].T
    moved = outer - centers[nearest]
    plane = np.concatenate([ev["plane"], np.stack([a, b, c + a * moved[:, 0] + b * moved[:, 1]], axis=1)])
    decidable = np.concatenate([ev["decidable"], np.ones(len(outer), bool)])
    need = np.full(len(points), np.inf)
    usage_at_need = np.full(len(points), np.inf)
    for j in range(REFINE_LEVELS, 0, -1):
        loose = dataclasses.replace(footprint, margin_m=max(0.0, footprint.margin_m - d * j / REFINE_LEVELS))
        near = _evaluate(site, points, plane, loose, config, sub_cells=False)
        ok = near["landable"] & decidable
        need = np.where(ok, j, need)
        usage_at_need = np.where(ok, near["worst_usage"], usage_at_need)
    hopeful = np.flatnonzero(np.isfinite(need))
    if not len(hopeful):
        return np.empty((0, 2))
    order = np.lexsort((usage_at_need[hopeful], need[hopeful]))
    seeds = points[hopeful[order[:config.refine_candidates]]]
    k = int(math.floor(0.5 * config.shift_step_m / config.refine_step_m + 1e-9))
    g = np.arange(-k, k + 1) * config.refine_step_m
    ox, oy = np.meshgrid(g, g)
    offsets = np.stack([ox.ravel(), oy.ravel()], axis=1)
    offsets = offsets[np.any(offsets != 0.0, axis=1)]
    fine = (seeds[:, None, :] + offsets[None, :, :]).reshape(-1, 2)
    return fine[np.hypot(*(fine - nominal).T) <= config.shift_radius_m + 1e-9]


def _verdict(elevation_map: ElevationMap, site: dict, nominal: np.ndarray, centers: np.ndarray, ev: dict,
             footprint: Footprint, config: AssessConfig) -> Assessment:
    """The landable candidate with the lowest landing cost, else the one closest to passing."""
    m, usage, worst_usage, coverage = ev["m"], ev["usage"], ev["worst_usage"], ev["coverage"]
    decidable, landable, plane, used = ev["decidable"], ev["landable"], ev["plane"], ev["used"]
    limits = _limits(footprint, config)
    shift = np.hypot(*(centers - nominal).T)
    # The settled attitude judges but does not rank: it is the slope and the steps together, each ranked.
    cost = 1.0 + np.sum(np.stack([u for k, u in usage.items() if k != "settled_tilt_deg"]), axis=0) + (
        shift / config.shift_radius_m if config.shift_radius_m > 0 else 0.0)

    # Confidence: coverage times how far the deciding metric is from its limit (0.5 on the limit). A
    # landable spot below min_confidence is not a landing: if no spot reaches it, the site is undecidable
    # (the mission sweeps it again, then counts it bad), never landable.
    landable_confidence = coverage * (0.5 + 0.5 * np.minimum(1.0, (1.0 - worst_usage) / config.confident_margin))
    confident = landable & (landable_confidence >= config.min_confidence)
    unsure = landable.any() and not confident.any()
    within_noise = False
    if confident.any():
        best = int(np.argmin(np.where(confident, cost, np.inf)))
        reason = ""
        margin = 1.0 - worst_usage[best]
    elif unsure:
        best = int(np.argmax(np.where(landable, landable_confidence, -np.inf)))
        margin = 1.0 - worst_usage[best]
        reason = (f"confidence {float(landable_confidence[best]):.2f} < min_confidence {config.min_confidence:.2f} "
                  f"(coverage {coverage[best]:.2f}, worst limit usage {worst_usage[best]:.2f})")
    elif decidable.any():
        best = int(np.argmin(np.where(decidable, worst_usage + 1e-3 * cost, np.inf)))
        # Name the most specific broken limit (an obstacle also makes the site rough).
        key = next((k for k in _REASONS if usage[k][best] > 1.0), None)
        reason = _reason(key, m[key][best], limits[key], allowance=_allowances(config).get(key, 0.0)) if key \
            else "no plane fits the footprint"
        margin = worst_usage[best] - 1.0
        band = _undecided_band(site, used[best], footprint, limits, config)
        broken = [k for k in _REASONS if usage[k][best] > 1.0]
        if broken and all(usage[k][best] - 1.0 <= band.get(k, 0.0) for k in broken):
            within_noise = True
            reason += f", within the measurement noise ({band[key] * limits[key]:.3f} {_REASONS[key][1]})"
    else:
        best = int(np.argmax(coverage))
        reason = f"coverage {coverage[best]:.2f} < min_coverage {config.min_coverage:.2f}"
        margin = 0.0

    a, b, c = plane[best]
    confidence = float(coverage[best] * (0.5 + 0.5 * min(1.0, abs(margin) / config.confident_margin)))
    # The same holds for "not landable": a spot that misses a limit by less than the confidence needs, on a
    # partly seen footprint, is undecided (swept again, then counted bad), as a spot that passes by as little.
    unsure = unsure or within_noise or (decidable.any() and not landable.any() and confidence < config.min_confidence)
    metrics = {k: _finite(v[best]) for k, v in m.items()}
    metrics.update({
        "shift_m": float(shift[best]),
        "margin_m": float(footprint.margin_m),
        "known_cells": int(used[best].sum()),
        "footprint_cells": int(ev["in_footprint"][best].sum()),
        "points": int(elevation_map.count[site["near"]][used[best]].sum()),
        "plane_normal": _unit([-a, -b, 1.0]) if np.isfinite(c) else None,
        "limits": {k: float(v) for k, v in limits.items()} | {"min_coverage": config.min_coverage},
    })
    return Assessment(
        landable=bool(confident[best]), undecidable=unsure or not bool(decidable.any()), reason=reason,
        metrics=metrics, landing_cost=float(cost[best]) if np.isfinite(cost[best]) else float("inf"),
        confidence=confidence, touchdown_xyz=(float(centers[best, 0]), float(centers[best, 1]),
                                              float(c) if np.isfinite(c) else float("nan")),
        nominal_xy=(float(nominal[0]), float(nominal[1])), footprint=footprint, config=config)


def _undecided_band(site: dict, used: np.ndarray, footprint: Footprint, limits: dict,
                    config: AssessConfig) -> dict:
    """Per height-read check, how far past its limit (in fractions of it) a value must read at a touchdown
    point for the miss to stand out of the measurement noise: NOISE_UNSURE_SIGMAS standard errors, and for
    the belly and rotor heights, judged margin_sigmas standard errors on the unsafe side, those as well.

    The heights are read on cell means (and envelopes that stand on them) of floor / sqrt(n) noise, n the
    median returns per footprint cell; the settled attitude on the height difference of a foot and the mean
    of a diagonal over the feet radius (sqrt(1.5) of that error). The plane's slope and the roughness pool
    the whole footprint and count as exact."""
    counts = site["count"][used]
    height = float(site["floor"]) / math.sqrt(max(float(np.median(counts)) if counts.size else 1.0, 1.0))
    tilt = math.degrees(math.atan(math.sqrt(1.5) * height / footprint.feet_radius_m))
    sigmas = {"max_step_m": 0.0, "max_drop_m": 0.0, "max_belly_height_m": config.margin_sigmas,
              "max_rotor_height_m": config.margin_sigmas}
    band = {k: (NOISE_UNSURE_SIGMAS + extra) * height / limits[k] for k, extra in sigmas.items() if limits[k] > 0}
    return band | {"settled_tilt_deg": NOISE_UNSURE_SIGMAS * tilt / limits["settled_tilt_deg"]}


def positional_margin_m(elevation_map: ElevationMap, footprint: Footprint, config: AssessConfig) -> float:
    """The footprint margin for this map: the footprint's own (cell size, candidate grid) combined with
    `margin_sigmas` standard deviations of where the map and the touchdown may lie relative to each other.

    The map is placed with the estimated attitude, so its offset grows with the sensor range; points
    fused without their sensor origin carry no range, and then only the position term counts.
    """
    rng = elevation_map.mean_range_m
    offset = math.hypot(config.attitude_sigma_rad * (rng if math.isfinite(rng) else 0.0), config.position_sigma_m)
    return math.hypot(footprint.margin_m, config.margin_sigmas * offset)


def _blocks(elevation_map: ElevationMap, config: AssessConfig):
    """Cell centres x, y, mean heights and known flags of blocks of about `plane_cell_m`."""
    k = max(1, int(round(config.plane_cell_m / elevation_map.cell_m)))
    n = -(-elevation_map.cells // k) * k
    count = np.zeros((n, n))
    total = np.zeros((n, n))
    c = elevation_map.count
    count[:c.shape[0], :c.shape[1]] = c
    total[:c.shape[0], :c.shape[1]] = np.where(c > 0, elevation_map.mean, 0.0) * c
    count = count.reshape(n // k, k, n // k, k).sum(axis=(1, 3))
    total = total.reshape(n // k, k, n // k, k).sum(axis=(1, 3))
    side = k * elevation_map.cell_m
    centres = elevation_map.origin_xy[:, None] + (np.arange(n // k) + 0.5) * side
    x, y = np.meshgrid(centres[0], centres[1])
    known = count >= config.min_points_per_cell
    with np.errstate(invalid="ignore", divide="ignore"):
        return x, y, np.where(known, total / count, np.nan), known


def upper_envelope(max_height: np.ndarray, mean: np.ndarray, count: np.ndarray, floor: float) -> np.ndarray:
    """Per cell, the highest its surface can be shown to reach: its highest return less what range noise
    alone puts above the surface, never below its mean.

    The highest of n returns of a level surface with noise sigma (`floor`) lies E_n sigma above it on
    average, with a standard deviation of S_n sigma (E_n, S_n: the mean and standard deviation of the
    largest of n standard normals, `_max_of_normals`). E_n + ENVELOPE_SIGMAS S_n sigmas are taken off:
    pure noise rarely reads as a step (2-3 cm under the feet at 3 cm of range noise), while a 6 cm rubble
    piece whose cell mean reads 3.4 cm still reads above the 4 cm step limit at 1 cm of noise.
    """
    e, sd = _max_of_normals(np.maximum(count, 1).astype(int))
    return np.fmax(mean, max_height - floor * (e + ENVELOPE_SIGMAS * sd))


def lower_envelope(sub_mean: np.ndarray, sub_n: np.ndarray, floor: float) -> np.ndarray:
    """Per sub-cell (rows: cells, columns: their sub-cells), the lowest its surface can be shown to reach:
    its mean raised by what range noise alone puts the lowest of a level cell's sub-cell means below it.

    A sub-cell holds a few returns (3 at the least judged), so its mean's noise is floor / sqrt(n): at 3 cm
    of range noise a level cell's lowest of four sub-cell means lies 1.8 cm below the surface on average,
    and the lowest of the hundreds under a footprint read as a 4-5 cm dip under a foot. As the upper
    envelope does for the highest return, E_m + ENVELOPE_SIGMAS S_m of those standard errors are added
    (E_m, S_m: the mean and standard deviation of the lowest of the m sub-cell means a cell has): an edge
    still shows at its depth less 2-3 cm at that noise, and at the sub-cell it runs through."""
    m = np.maximum(np.sum(np.isfinite(sub_mean), axis=1), 1)
    e, sd = _max_of_normals(m)
    sigma = floor / np.sqrt(np.maximum(sub_n, 1))
    return sub_mean + sigma * (e + ENVELOPE_SIGMAS * sd)[:, None]


def _max_of_normals(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard deviation of the largest of n standard normal draws, per element of n (>= 1)."""
    from scipy.special import ndtr

    top = int(n.max(initial=1))
    if top > len(_MAX_OF_NORMALS[0]):
        x = np.linspace(-8.0, 8.0, 3201)
        k = np.arange(1, 2 * top + 1)[:, None]
        density = k * np.exp(-0.5 * x * x) / math.sqrt(2.0 * math.pi) * ndtr(x) ** (k - 1)  # of the max of k
        dx = x[1] - x[0]
        mean = (density * x).sum(axis=1) * dx
        var = (density * x * x).sum(axis=1) * dx - mean * mean
        _MAX_OF_NORMALS[0], _MAX_OF_NORMALS[1] = mean, np.sqrt(np.maximum(var, 0.0))
    return _MAX_OF_NORMALS[0][n - 1], _MAX_OF_NORMALS[1][n - 1]


_MAX_OF_NORMALS = [np.empty(0), np.empty(0)]  # filled on first use, for 1..N returns


def _noise_floor(spread: np.ndarray) -> float:
    """The median spread of the known cells around the site: most cells are level ground, so it holds
    range noise and pose jitter without knowing the lidar's configuration."""
    finite = np.isfinite(spread)
    return float(np.median(spread[finite])) if finite.any() else 0.0


def _peak_excess(spread: np.ndarray, count: np.ndarray, floor: float) -> np.ndarray:
    """Per cell, the part of its height spread that the range noise does not explain (m, 0 where unknown);
    `count` is the cell's number of returns, `floor` the noise floor (`_noise_floor`).

    A cell mean averages a rock's peak or a step's top edge down; the cell's
    spread beyond the noise floor is the height variation inside it.
    """
    finite = np.isfinite(spread)
    # The sample variance of n noisy points scatters by sqrt(2 / (n - 1)) of the noise variance:
    # a sparse level cell must not read as a peak because its few returns happened to spread.
    noise_var = floor * floor * (1.0 + NOISE_VARIANCE_SIGMAS * np.sqrt(2.0 / np.maximum(count - 1, 1)))
    return np.where(finite, np.sqrt(np.maximum(np.where(finite, spread, 0.0) ** 2 - noise_var, 0.0)), 0.0)


def _hole_floor(mean: np.ndarray, known: np.ndarray, seen: np.ndarray) -> np.ndarray:
    """Per cell, its own mean if known, else the lowest known mean around it (NaN if none):
    within two cells of a cell without a return, within one of a cell with a few returns.

    Local on purpose: a lidar shadow next to a drop is a strip a few cells
    wide, while unknown cells of a sparse scan pattern chain far across a site.
    A cell with returns lies at most at the border of a shadow.
    """
    from scipy import ndimage

    heights = np.where(known, mean, np.inf)
    lowest = np.where(seen, ndimage.minimum_filter(heights, size=3, mode="constant", cval=np.inf),
                      ndimage.minimum_filter(heights, size=2 * HOLE_REACH_CELLS + 1, mode="constant", cval=np.inf))
    return np.where(known, mean, np.where(np.isfinite(lowest), lowest, np.nan))


def _candidate_centers(nominal: np.ndarray, config: AssessConfig) -> np.ndarray:
    """Touchdown candidates on a grid within the shift radius, nominal first."""
    k = int(math.floor(config.shift_radius_m / config.shift_step_m + 1e-9))
    g = np.arange(-k, k + 1) * config.shift_step_m
    ox, oy = np.meshgrid(g, g)
    offsets = np.stack([ox.ravel(), oy.ravel()], axis=1)
    offsets = offsets[np.hypot(offsets[:, 0], offsets[:, 1]) <= config.shift_radius_m + 1e-9]
    offsets = offsets[np.argsort(np.hypot(offsets[:, 0], offsets[:, 1]), kind="stable")]
    return nominal + offsets


def _robust_planes(x: np.ndarray, y: np.ndarray, z: np.ndarray, known: np.ndarray, centers: np.ndarray,
                   used: np.ndarray, radius_m: float, config: AssessConfig) -> np.ndarray:
    """Planes z = a dx + b dy + c about each candidate centre (rows of `centers`).

    Locally optimised MSAC: plane hypotheses through triples of nearby known
    cells are scored per candidate by the truncated squared residual over
    its cells (`used`: within plane_radius_factor footprint radii, wider
    than the footprint so that a tilted plane cannot hide a step); the best few are refined by Tukey-weighted least squares with
    the residual scale fixed at `inlier_scale_m` and scored again. So the
    plane follows the largest consistent surface (the ground, a flat top),
    never a compromise tilted across a step. Rows without three known cells
    stay NaN (they are undecidable).
    """
    n = len(centers)
    idx = np.flatnonzero(known)
    if len(idx) < 3:
        return np.full((n, 3), np.nan)
    rng = np.random.default_rng(config.ransac_seed)
    h = config.ransac_hypotheses
    first = rng.choice(idx, h)
    # The other two points of a triple lie within one footprint radius of the first: the two of
    # lowest uniform draw among them.
    pick = np.empty((h, 2), np.int64)
    kernels.hypothesis_pairs(x[idx], y[idx], np.searchsorted(idx, first), float(radius_m), rng.random((h, len(idx))),
                             pick)
    tri = np.stack([first, idx[pick[:, 0]], idx[pick[:, 1]]], axis=1)
    p = np.stack([x[tri], y[tri], z[tri]], axis=2)                      # (h, 3 points, xyz)
    normal = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    valid = np.abs(normal[:, 2]) > 0.5 * np.linalg.norm(normal, axis=1) + 1e-12  # slopes under 60 deg
    normal[~valid, 2] = 1.0
    ga, gb = -normal[:, 0] / normal[:, 2], -normal[:, 1] / normal[:, 2]  # z = ga x + gb y + g0
    g0 = p[:, 0, 2] - ga * p[:, 0, 0] - gb * p[:, 0, 1]
    tol = float(config.inlier_scale_m)
    score = np.empty((n, h))                                            # (candidates, h)
    kernels.hypothesis_scores(x, y, z, known, ga, gb, g0, valid, tol, used, np.empty((len(x), h)), score)
    k = min(REFINED_HYPOTHESES, h)
    top = np.argsort(score, axis=1)[:, :k]                              # (candidates, k)

    # Refine the k best of every candidate together: rows are (candidate, hypothesis) pairs.
    cx, cy = np.repeat(centers[:, 0], k), np.repeat(centers[:, 1], k)
    t = top.ravel()
    plane = np.stack([ga[t], gb[t], g0[t] + ga[t] * cx + gb[t] * cy], axis=1)
    centers = np.ascontiguousarray(centers, dtype=float)
    plane = _tukey_refine(plane, x, y, z, centers, k, used, TUKEY_C * tol, config.plane_iterations)
    refined = np.empty(n * k)
    kernels.truncated_losses(plane, x, y, z, centers, k, used, tol, refined, np.empty(len(x)))
    refined = refined.reshape(n, k)
    best = np.argmin(np.where(np.isfinite(refined), refined, np.inf), axis=1)
    plane = plane.reshape(n, k, 3)[np.arange(n), best]
    plane[used.sum(1) < 3] = np.nan
    return plane


def _tukey_refine(plane: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray, centers: np.ndarray, k: int,
                  used: np.ndarray, c: float, iterations: int) -> np.ndarray:
    """Iteratively reweighted least squares with Tukey's biweight at fixed cut-off `c`; row r of `plane`
    is about centre r // k over the cells `used[r // k]`."""
    lhs, rhs, scratch = np.empty((len(plane), 3, 3)), np.empty((len(plane), 3)), np.empty((9, len(x)))
    for _ in range(iterations):
        # A ridge of 1e-9 keeps rows with collinear cells solvable; LAPACK solves (its order is its own).
        kernels.tukey_normal_equations(plane, x, y, z, centers, k, used, c, lhs, rhs, scratch)
        plane = np.linalg.solve(lhs, rhs[..., None])[..., 0]
    return plane


def _finite(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None


def _unit(v) -> list[float]:
    v = np.asarray(v, float)
    return [float(c) for c in v / np.linalg.norm(v)]


# What a metric's unsafe-side allowance stands for, where it is added to the measured value.
_ALLOWANCE_NAMES = {"slope_deg": "attitude allowance", "settled_tilt_deg": "attitude allowance"}
_REASONS = {
    "slope_deg": ("slope", "deg", "max_slope_deg"),
    "max_step_m": ("step under a foot", "m", "max_foot_step_m"),
    "max_drop_m": ("drop under the footprint (an edge)", "m", "max_drop_m"),
    "max_belly_height_m": ("obstacle under the belly", "m", "belly clearance"),
    "max_rotor_height_m": ("obstacle under the rotors", "m", "rotor clearance"),
    "roughness_m": ("roughness", "m", "max_roughness_m"),
    "settled_tilt_deg": ("settled tilt (plane and steps together)", "deg", "max_slope_deg"),
}


def _reason(key: str, value: float, limit: float, allowance: float = 0.0) -> str:
    """Why `key` fails: its measured `value` (plus the `allowance` it is judged with) over `limit`."""
    what, unit, name = _REASONS[key]
    digits = 3
    while digits < 6 and f"{value:.{digits}f}" == f"{limit:.{digits}f}":  # never "0.040 m > 0.040 m"
        digits += 1
    # Named only where the measurement alone would pass: never "9.8 deg > 10 deg".
    judged = f" + {allowance:.{digits}f} {unit} {_ALLOWANCE_NAMES[key]}" if value <= limit < value + allowance else ""
    return f"{what} {value:.{digits}f} {unit}{judged} > {limit:.{digits}f} {unit} ({name})"


def plot_assessment(elevation_map: ElevationMap, assessment: Assessment, path_png) -> None:
    """PNG of the site's elevation map with the chosen footprint and the verdict."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    fig, ax = plt.subplots(figsize=(6.4, 5.6), dpi=100)
    mean = elevation_map.mean
    known = mean[np.isfinite(mean)]
    # Percentile limits: a wall or a tall occluder beside the site must not flatten the colours.
    lo, hi = (np.percentile(known, [2, 98]) if known.size else (0.0, 1.0))
    cmap = plt.get_cmap("viridis").with_extremes(bad="0.8")
    image = ax.imshow(np.ma.masked_invalid(mean), origin="lower", extent=elevation_map.extent(), cmap=cmap,
                      interpolation="nearest", vmin=lo, vmax=max(hi, lo + 0.05))
    fig.colorbar(image, ax=ax, label="cell mean height [m] (grey: unknown)")
    fp = assessment.footprint
    tx, ty, _ = assessment.touchdown_xyz
    colour = "white" if assessment.landable else ("orange" if assessment.undecidable else "red")
    for radius, style in ((fp.belly_radius_m, ":"), (fp.feet_outer_radius_m, "-"), (fp.radius_m, "--")):
        ax.add_patch(Circle((tx, ty), radius, fill=False, color=colour, linestyle=style, linewidth=1.5))
    nx, ny = assessment.nominal_xy
    ax.add_patch(Circle((nx, ny), assessment.config.shift_radius_m, fill=False, color="k", linestyle=":"))
    ax.plot([nx], [ny], "k+", markersize=10)
    ax.plot([tx], [ty], "x", color=colour, markersize=8)
    m = assessment.metrics
    verdict = "LANDABLE" if assessment.landable else ("UNDECIDABLE" if assessment.undecidable else "NOT LANDABLE")
    title = f"{verdict}  cost {assessment.landing_cost:.2f}  confidence {assessment.confidence:.2f}"
    if assessment.reason:
        title += f"\n{assessment.reason}"
    ax.set_title(title, fontsize=9)
    ax.set_xlabel(
        f"x [m]   slope {m['slope_deg'] or 0:.1f} deg, step {m['max_step_m'] or 0:.3f} m, "
        f"rough {m['roughness_m'] or 0:.3f} m, coverage {m['coverage']:.2f}", fontsize=8)
    ax.set_ylabel("y [m]")
    fig.tight_layout()
    fig.savefig(path_png)
    plt.close(fig)
