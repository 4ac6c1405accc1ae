"""What "landable" means: the footprint, its zones and the checks, in one place.

The truth label (the simulation side, on the exact geometry sampled onto a
raster) and the assessor (on the measured map) both judge a touchdown point
with `judge`, so the two can differ only by measurement error, which the
assessor's margins cover. This module knows nothing of lidar, maps or truth.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from perception.assess_kernels import row_sum, sum_stack
from perception.config import require_range

# The touchdown position error allowance the footprint keeps (its margin). Not a free constant: it is
# sized from the mission's measured touchdown error (docs/perception.md, "The touchdown allowance"): the
# regression missions come down 0.02-0.14 mm off in calm air, 1.2 cm with sensor noise
# (paper_blocked_first) and 5.5 cm in 4 m/s wind with 1.5 m/s gusts (windy_crate), so 5 cm was short;
# 6 cm is the gust error rounded up to the cm. tests/integration/test_touchdown_allowance.py fails when
# a regression mission's error exceeds it.
TOUCHDOWN_ALLOWANCE_M = 0.06


@dataclass(frozen=True)
class Footprint:
    """The vehicle's landing geometry, all heights above the plane through the feet bottoms.

    Built by the simulation side from the vehicle model (its feet and the
    lowest parts of the airframe); perception only sees these numbers.
    """

    feet_radius_m: float          # horizontal distance of the foot centres from the vehicle axis
    foot_radius_m: float          # contact radius of one foot
    belly_clearance_m: float      # lowest airframe part inside the feet ring
    rotor_radius_m: float         # outermost airframe extent (rotor tips)
    rotor_clearance_m: float      # lowest airframe part outside the feet ring
    margin_m: float = TOUCHDOWN_ALLOWANCE_M  # touchdown position error allowance, added to the radii

    def __post_init__(self) -> None:
        require_range("footprint.feet_radius_m", self.feet_radius_m, 0.0, 10.0, lo_open=True)
        require_range("footprint.foot_radius_m", self.foot_radius_m, 0.0, self.feet_radius_m)
        require_range("footprint.belly_clearance_m", self.belly_clearance_m, 0.0, 10.0, lo_open=True)
        require_range("footprint.rotor_radius_m", self.rotor_radius_m, self.feet_radius_m, 20.0)
        require_range("footprint.rotor_clearance_m", self.rotor_clearance_m, 0.0, 10.0, lo_open=True)
        require_range("footprint.margin_m", self.margin_m, 0.0, 5.0)

    @property
    def belly_radius_m(self) -> float:
        return max(0.0, self.feet_radius_m - self.foot_radius_m - self.margin_m)

    @property
    def feet_outer_radius_m(self) -> float:
        return self.feet_radius_m + self.foot_radius_m + self.margin_m

    @property
    def radius_m(self) -> float:
        """Outer radius of everything checked."""
        return max(self.rotor_radius_m + self.margin_m, self.feet_outer_radius_m)


# The checks, in the order a reason names the first one broken (an obstacle also makes a site rough).
CHECKS = ("slope_deg", "settled_tilt_deg", "max_step_m", "max_drop_m", "max_belly_height_m", "max_rotor_height_m",
          "roughness_m")
HEIGHT_CHECKS = CHECKS[2:]

# The settled attitude is judged for the feet square at yaws this far apart over its 90 deg period: the
# vehicle's yaw at touchdown is not chosen, so the site must hold it at any.
SETTLE_YAW_STEP_DEG = 10.0
# The settled attitude (the costliest check) is computed only for touchdown points the other checks leave
# under this fraction of their limits. Elsewhere its value is given as the plane's slope: those points are
# not landable with a worst usage of at least this either way, so no verdict, and no worst usage under it,
# depends on the shortcut.
TILT_JUDGED_BELOW = 1.5


@dataclass(frozen=True)
class Limits:
    """Each check's limit, in the units of its value (deg for the slope and the tilt, m for the rest)."""

    slope_deg: float
    max_step_m: float          # |height| under a foot
    max_drop_m: float          # depth below the plane anywhere under the footprint: an edge, a pedestal's side
    max_belly_height_m: float  # height under the belly
    max_rotor_height_m: float  # height under the rotors
    roughness_m: float         # RMS height under belly and feet
    settled_tilt_deg: float = math.nan  # the attitude the feet settle at; NaN: the slope's limit

    def __post_init__(self) -> None:
        if math.isnan(self.settled_tilt_deg):
            object.__setattr__(self, "settled_tilt_deg", self.slope_deg)

    @classmethod
    def of(cls, footprint: Footprint, *, max_slope_deg: float, max_foot_step_m: float, max_drop_m: float,
           clearance_margin_m: float, max_roughness_m: float) -> "Limits":
        return cls(max_slope_deg, max_foot_step_m, max_drop_m, footprint.belly_clearance_m - clearance_margin_m,
                   footprint.rotor_clearance_m - clearance_margin_m, max_roughness_m)

    def as_dict(self) -> dict[str, float]:
        return {k: getattr(self, k) for k in CHECKS}

    def loosened(self, height_m: float, footprint: Footprint) -> "Limits":
        """Every height limit raised by `height_m`, and the settled attitude's by the tilt a foot that much
        higher makes at most (over the feet radius: a foot beside an edge the vehicle pivots on); the
        slope's kept."""
        return dataclasses.replace(
            self, **{k: getattr(self, k) + height_m for k in HEIGHT_CHECKS},
            settled_tilt_deg=self.settled_tilt_deg + math.degrees(math.atan(height_m / footprint.feet_radius_m)))


@dataclass(frozen=True)
class Judgement:
    """Per touchdown point: each check's value, its fraction of the limit, the worst one, the verdict."""

    values: dict
    usage: dict
    worst_usage: np.ndarray
    landable: np.ndarray


def judge(dx_m, dy_m, upper_m, lower_m, mid_m, gradient, footprint: Footprint, limits: Limits,
          slope_allowance_deg: float = 0.0) -> Judgement:
    """Judge touchdown points (rows) from the surface around each (columns: cells or raster samples).

    `dx_m`, `dy_m` are each column's horizontal offset from its row's touchdown point ((rows, cols) or
    (cols,)); `upper_m`, `lower_m` and `mid_m` are heights above the row's standing plane (NaN: unknown,
    judged by nothing here; coverage is the caller's): the highest the surface may reach there (obstacles),
    the lowest (drops) and its best estimate (roughness). On exact geometry the three are the same surface.
    `gradient` is each plane's (dz/dx, dz/dy) ((rows, 2) or (2,)); `slope_allowance_deg` is added to its
    slope and to the settled attitude before they are judged (an attitude error tilts a measured map).

    - feet (belly radius <= r <= feet outer radius): max(upper, -lower) <= max_step_m;
    - belly (r < belly radius) and rotors (feet outer radius < r <= footprint radius): upper <= their limit;
    - drop-offs and pedestals: -lower <= max_drop_m over the whole footprint: a footprint partly over an
      edge, or on a top barely larger than the airframe with the ground far below its rim, is not landable;
    - roughness: RMS of mid over belly and feet <= roughness_m; slope <= slope_deg;
    - the settled attitude: the tilt the feet come to rest at (`_settled_tilt_deg`) <= settled_tilt_deg. A plane
      slope and steps each under their limits can add up to a tilt over it (a ledge through the centre).
    """
    dx, dy = np.asarray(dx_m, float), np.asarray(dy_m, float)
    upper, lower, mid = (np.asarray(a, float) for a in (upper_m, lower_m, mid_m))
    gradient = np.broadcast_to(np.asarray(gradient, float), upper.shape[:-1] + (2,))
    zones = _Zones(np.hypot(dx, dy), footprint)
    values = {k: _check_value(k, zones, upper, lower, mid, gradient) for k in CHECKS if k != "settled_tilt_deg"}
    usage = {k: _usage(k, values[k] + (slope_allowance_deg if k == "slope_deg" else 0.0), limits) for k in values}
    others = np.max(np.stack(list(usage.values())), axis=0)
    tilt = values["slope_deg"].copy()
    rows = others < TILT_JUDGED_BELOW
    if rows.any():
        tilt[rows] = _settled_tilt_deg(dx[rows] if dx.ndim == 2 else dx, dy[rows] if dy.ndim == 2 else dy,
                                       upper[rows], gradient[rows], footprint)
    values["settled_tilt_deg"] = tilt
    usage["settled_tilt_deg"] = _usage("settled_tilt_deg", tilt + slope_allowance_deg, limits)
    values = {k: values[k] for k in CHECKS}
    usage = {k: usage[k] for k in CHECKS}
    worst = np.maximum(others, usage["settled_tilt_deg"])
    return Judgement(values, usage, worst, worst <= 1.0)


def _settled_tilt_deg(dx: np.ndarray, dy: np.ndarray, upper: np.ndarray, gradient: np.ndarray,
                      footprint: Footprint) -> np.ndarray:
    """The worst tilt (deg) over yaw at which the four feet, on a square of `feet_radius_m`, come to rest.

    Each foot stands on the highest surface (upper) within its radius plus the touchdown allowance of its
    place. Four feet rest on the diagonal whose mean height is the higher and tip onto one foot of the other
    diagonal (the centre of mass sits over the first diagonal, so either side may take it: both are judged);
    the tilt is that plane's, on top of the standing plane's `gradient`. Per row of `upper`.
    """
    radius = footprint.feet_radius_m
    reach = footprint.foot_radius_m + footprint.margin_m
    yaw = np.radians(np.arange(0.0, 90.0, SETTLE_YAW_STEP_DEG))
    angle = yaw[:, None] + 0.5 * np.pi * np.arange(4)[None, :]               # (yaws, feet), feet in turn
    fx, fy = radius * np.cos(angle), radius * np.sin(angle)
    cols = upper.shape[-1]
    h = _feet_heights(np.ascontiguousarray(np.reshape(dx, (-1, cols)), dtype=np.float64),
                      np.ascontiguousarray(np.reshape(dy, (-1, cols)), dtype=np.float64),
                      np.ascontiguousarray(upper.reshape(-1, cols), dtype=np.float64), fx.ravel(), fy.ravel(),
                      float(reach), dx.ndim == 1)
    h = h.reshape(upper.shape[:-1] + angle.shape)
    h0, h1, h2, h3 = (h[..., k] for k in range(4))
    first = (h0 + h2) >= (h1 + h3)                                           # the resting diagonal: 0-2
    rest = 0.5 * np.where(first, h0 + h2, h1 + h3)                           # the height at the centre
    along = np.where(first, h0 - h2, h1 - h3) / (2.0 * radius)               # along the resting diagonal
    tips = (np.where(first, h1, h0) - rest) / radius, (rest - np.where(first, h3, h2)) / radius
    u = np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)                        # towards foot 0
    v = np.stack([-np.sin(yaw), np.cos(yaw)], axis=-1)                       # towards foot 1
    diag = np.where(first[..., None], u, v)
    across = np.where(first[..., None], v, u)
    g = gradient[..., None, :]
    tilt = np.zeros(upper.shape[:-1])
    for tip in tips:
        total = g + along[..., None] * diag + tip[..., None] * across
        tilt = np.maximum(tilt, np.max(np.hypot(total[..., 0], total[..., 1]), axis=-1))
    return np.degrees(np.arctan(tilt))


@njit(cache=True)
def _feet_heights(dx, dy, upper, fx, fy, reach, shared):
    """`_settled_tilt_deg`'s foot heights, (rows, feet placements): per row the highest finite `upper` within
    `reach` of each placement (fx, fy), 0 where none is. The same numbers as its numpy form: a maximum is
    exact in any order, and a column is under a foot by the same `hypot(dx - fx, dy - fy) <= reach` (libm's
    hypot, as numpy's), asked only where neither offset alone exceeds `reach` (hypot is at least the larger
    of the two, so no column passing it is skipped). `dx`, `dy` are (rows, cols), or (1, cols) with `shared`:
    the same offsets for every row."""
    rows, cols = upper.shape
    out = np.empty((rows, fx.shape[0]))
    under = np.empty(cols, dtype=np.int64)
    count = 0
    for p in range(fx.shape[0]):
        if shared:  # the columns under the foot, once for all rows
            count = 0
            for j in range(cols):
                a, b = dx[0, j] - fx[p], dy[0, j] - fy[p]
                if abs(a) <= reach and abs(b) <= reach and math.hypot(a, b) <= reach:
                    under[count] = j
                    count += 1
        for i in range(rows):
            best = -np.inf
            if shared:
                for c in range(count):
                    v = upper[i, under[c]]
                    if math.isfinite(v) and v > best:
                        best = v
            else:
                for j in range(cols):
                    a, b = dx[i, j] - fx[p], dy[i, j] - fy[p]
                    if abs(a) > reach or abs(b) > reach or not math.hypot(a, b) <= reach:
                        continue
                    v = upper[i, j]
                    if math.isfinite(v) and v > best:
                        best = v
            out[i, p] = best if math.isfinite(best) else 0.0  # a foot over nothing known: on the plane
    return out


def slope_deg_of(gradient) -> np.ndarray:
    """The slope (deg) of planes of `gradient` (dz/dx, dz/dy) along its last axis."""
    gradient = np.asarray(gradient, float)
    return np.degrees(np.arctan(np.hypot(gradient[..., 0], gradient[..., 1])))


class _Zones:
    """The footprint's zones over the columns (`judge`)."""

    def __init__(self, r: np.ndarray, footprint: Footprint) -> None:
        self.belly = r < footprint.belly_radius_m
        self.feet = (r >= footprint.belly_radius_m) & (r <= footprint.feet_outer_radius_m)
        self.disc = r <= footprint.radius_m
        self.rotor = self.disc & ~self.belly & ~self.feet


@dataclass(frozen=True)
class RasterRows:
    """Rows of samples read from one raster on demand: row i, column c is `flat[base[i] + offsets[c]]`.

    The truth label's touchdown rasters are a few hundred touchdowns by thousands of samples, taken from a
    raster of some ten thousand cells: `all_exceed` answers the zone maxima straight from the raster and
    copies out (`gather`) only the rows still in doubt when a check needs them all (roughness, the settled
    attitude), so no 10 MB matrix is made per plane for rows one check already decides."""

    flat: np.ndarray     # (cells,) float64, C order
    base: np.ndarray     # (rows,) int64: each row's first cell
    offsets: np.ndarray  # (cols,) int64: each column's cell from its row's first

    @property
    def shape(self) -> tuple[int, int]:
        return (self.base.shape[0], self.offsets.shape[0])

    @property
    def ndim(self) -> int:
        return 2

    def gather(self) -> np.ndarray:
        return _gather_rows(self.flat, self.base, self.offsets)

    def rows(self, keep: np.ndarray) -> "RasterRows":
        return RasterRows(self.flat, self.base[keep], self.offsets)


@njit(cache=True)
def _gather_rows(flat, base, offsets):
    out = np.empty((base.shape[0], offsets.shape[0]))
    for i in range(base.shape[0]):
        for c in range(offsets.shape[0]):
            out[i, c] = flat[base[i] + offsets[c]]
    return out


@njit(cache=True)
def _raster_columns_max(flat, base, offsets, negate):
    """`_columns_max` of `RasterRows(flat, base, offsets).gather()` over all of `offsets` (the zone's columns
    already picked), without the matrix: the same comparisons in the same order, so the same numbers."""
    out = np.empty(base.shape[0])
    for i in range(base.shape[0]):
        b = base[i]
        best = -flat[b + offsets[0]] if negate else flat[b + offsets[0]]
        for c in offsets[1:]:
            v = -flat[b + c] if negate else flat[b + c]
            if v > best or v != v:
                best = v
        out[i] = best
    return out


def _zone_max(values, mask, negate: bool = False):
    """Per row the maximum of `values` (of -values with `negate`) over the zone's known values, 0 where it
    has none."""
    if isinstance(values, RasterRows):
        if mask.ndim == 1 and mask.any():
            out = _raster_columns_max(values.flat, values.base, values.offsets[np.flatnonzero(mask)], negate)
            if np.isfinite(out).all():
                return out
        values = values.gather()  # what the raster form cannot say: the matrix's own answer
    if mask.ndim == 1 and values.ndim == 2 and mask.any():
        # One zone for every row: the maximum over the zone's columns alone, which is the masked form's
        # whenever it comes out finite (a NaN or +inf in the zone, or a zone of -inf alone, does not: then
        # the masked form below, which leaves them out).
        out = _columns_max(np.ascontiguousarray(values, dtype=np.float64), np.flatnonzero(mask), negate)
        if np.isfinite(out).all():
            return out
    if negate:
        values = -values
    out = np.max(np.where(mask & np.isfinite(values), values, -np.inf), axis=-1)
    return np.where(np.isfinite(out), out, 0.0)  # a zone without a known value breaks nothing


@njit(cache=True)
def _columns_max(values, columns, negate):
    """`(-values if negate else values)[:, columns].max(axis=-1)` without the copies (the truth label's
    rasters are thousands of touchdowns by hundreds of samples): a row with a NaN among them gives NaN, as
    numpy's max does."""
    out = np.empty(values.shape[0])
    for i in range(values.shape[0]):
        best = -values[i, columns[0]] if negate else values[i, columns[0]]
        for c in columns[1:]:
            v = -values[i, c] if negate else values[i, c]
            if v > best or v != v:
                best = v
        out[i] = best
    return out


@njit(cache=True, error_model="numpy")
def _rows_roughness(mid, zone):
    """Per row the RMS of `mid` over the zone's finite values (NaN without any), its sum of squares in
    numpy's own order (`np.sum(np.where(support, mid * mid, 0.0), axis=-1)`, zeros included)."""
    rows, cols = mid.shape
    out = np.empty(rows)
    squares = np.empty(cols)
    stack = sum_stack()
    for i in range(rows):
        count = 0
        for j in range(cols):
            v = mid[i, j]
            if zone[j] and math.isfinite(v):
                squares[j] = v * v
                count += 1
            else:
                squares[j] = 0.0
        out[i] = math.sqrt(row_sum(squares, stack) / count)
    return out


def _check_value(check: str, z: _Zones, upper, lower, mid, gradient) -> np.ndarray:
    """One check's value per row (`judge`'s arithmetic: each row's value depends on that row alone), but for
    the settled attitude (`_settled_tilt_deg`)."""
    if check == "slope_deg":
        return slope_deg_of(gradient)
    if check == "max_step_m":
        return np.maximum(_zone_max(upper, z.feet), _zone_max(lower, z.feet, negate=True))
    if check == "max_drop_m":
        return np.maximum(_zone_max(lower, z.disc, negate=True), 0.0)
    if check == "max_belly_height_m":
        return _zone_max(upper, z.belly)
    if check == "max_rotor_height_m":
        return _zone_max(upper, z.rotor)
    if mid.ndim == 2 and z.belly.ndim == 1:
        rough = _rows_roughness(np.ascontiguousarray(mid, dtype=np.float64), z.belly | z.feet)
    else:
        support = (z.belly | z.feet) & np.isfinite(mid)
        with np.errstate(invalid="ignore", divide="ignore"):
            rough = np.sqrt(np.sum(np.where(support, mid * mid, 0.0), axis=-1) / np.sum(support, axis=-1))
    return np.where(np.isfinite(rough), rough, 0.0)


def _usage(check: str, value: np.ndarray, limits: Limits) -> np.ndarray:
    limit = getattr(limits, check)
    return value / limit if limit > 0 else np.where(value > 0, np.inf, 0.0)


def all_exceed(dx_m, dy_m, upper_m, lower_m, mid_m, gradient, footprint: Footprint, limits: Limits,
               threshold: float, strict: bool) -> bool:
    """Whether `judge`'s worst usage of every row is at least `threshold` (> it with `strict`), answered
    check by check on the rows still in doubt, so a row that one check already puts past the threshold is
    not judged by the others. The same verdict as `judge` bit for bit: each check's value of a row is the
    same number whichever rows are computed with it, and the worst usage is their maximum (the settled
    attitude, judged last, is computed for every row still in doubt, which `judge` computes it for too
    while `threshold` <= TILT_JUDGED_BELOW). `dx_m`, `dy_m` are (cols,), `gradient` (2,); the heights may be
    `RasterRows` (read from the raster until roughness needs the rows)."""
    dx, dy = np.asarray(dx_m, float), np.asarray(dy_m, float)
    if dx.ndim != 1:
        raise ValueError(f"all_exceed: dx_m must be (cols,), got shape {dx.shape}")
    if threshold > TILT_JUDGED_BELOW:
        raise ValueError(f"all_exceed: threshold {threshold} > TILT_JUDGED_BELOW {TILT_JUDGED_BELOW}")
    upper, lower, mid = (a if isinstance(a, RasterRows) else np.asarray(a, float) for a in (upper_m, lower_m, mid_m))
    gradient = np.asarray(gradient, float)
    zones = _Zones(np.hypot(dx, dy), footprint)
    # The slope (one number) first, then the checks over the widest zones, roughness (a sum), then the
    # settled attitude (the costliest) last.
    for check in ("slope_deg", "max_drop_m", "max_rotor_height_m", "max_step_m", "max_belly_height_m",
                  "roughness_m", "settled_tilt_deg"):
        if check == "roughness_m":  # the rows still in doubt as arrays (one copy of each distinct rows)
            upper, lower, mid = _gathered((upper, lower, mid))
        g = np.broadcast_to(gradient, upper.shape[:-1] + (2,))
        value = (_settled_tilt_deg(dx, dy, upper, g, footprint) if check == "settled_tilt_deg"
                 else _check_value(check, zones, upper, lower, mid, g))
        usage = _usage(check, value, limits)
        doubt = ~(usage > threshold if strict else usage >= threshold)
        if not doubt.any():
            return True
        if not doubt.all():  # the rows still in doubt (one copy of each distinct array)
            upper, lower, mid = _rows_of((upper, lower, mid), doubt)
    return False


def _rows_of(arrays: tuple, rows: np.ndarray) -> tuple:
    taken: dict[int, np.ndarray] = {}
    for a in arrays:
        if id(a) not in taken:
            taken[id(a)] = a.rows(rows) if isinstance(a, RasterRows) else a[rows]
    return tuple(taken[id(a)] for a in arrays)


def _gathered(arrays: tuple) -> tuple:
    made: dict[int, np.ndarray] = {}
    for a in arrays:
        if id(a) not in made:
            made[id(a)] = a.gather() if isinstance(a, RasterRows) else a
    return tuple(made[id(a)] for a in arrays)
