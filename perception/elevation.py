"""Point cloud -> elevation grid with count, mean and spread per cell.

Cells are square, `cell_m` wide (5 cm by default: a foot is a 2 cm sphere,
and 10 cm cells average a 6 cm rock down to half its height), covering a square of side 2 * half_size_m
around `center_xy`. Points outside are ignored, and so are points above
`max_z_m`: a ceiling or an overhang the upper beams see is not the ground. A cell nobody hit has count
0 and NaN mean and spread: unknown, never flat. Scans fuse by accumulating
sums, so the order of scans does not matter.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from perception.config import PerceptionError, require_range
from perception.lidar import Scan

SUB = 2  # sub-cells per cell side kept as well (2.5 cm for the default 5 cm cells)


class ElevationMap:
    def __init__(self, center_xy: tuple[float, float], half_size_m: float = 1.5, cell_m: float = 0.05,
                 max_z_m: float = math.inf):
        require_range("cell_m", cell_m, 0.0, 10.0, lo_open=True)
        require_range("half_size_m", half_size_m, 0.0, 1000.0, lo_open=True)
        if half_size_m < cell_m:
            raise PerceptionError(f"half_size_m: must be at least one cell ({cell_m} m), got {half_size_m}")
        self.cell_m = float(cell_m)
        self.max_z_m = float(max_z_m)
        self.cells = int(math.ceil(2.0 * half_size_m / cell_m))
        self.center_xy = np.asarray(center_xy, float)
        self.half_size_m = 0.5 * self.cells * self.cell_m
        self.origin_xy = self.center_xy - self.half_size_m
        shape = (self.cells, self.cells)  # [iy, ix]
        self.count = np.zeros(shape, dtype=np.int64)
        self._sum = np.zeros(shape)
        self._sumsq = np.zeros(shape)
        # The same sums on cells of half the size (SUB x SUB per cell): where inside a cell its returns lie,
        # for the assessor's zone boundaries (`sub_stats`).
        sub = (SUB * self.cells, SUB * self.cells)
        self._sub_count = np.zeros(sub, dtype=np.int64)
        self._sub_sum = np.zeros(sub)
        self._sub_sumsq = np.zeros(sub)
        # The highest return per cell (about z_ref): the upper envelope the obstacle checks read, as a cell
        # mean shaves small rubble (`upper_envelope`).
        self._max = np.full(shape, -np.inf)
        self._sub_max = np.full(sub, -np.inf)
        scratch, sub_scratch = np.zeros((2, self.count.size)), np.zeros((2, self._sub_count.size))
        self._flat_sums = (self.count.reshape(-1), self._sum.reshape(-1), self._sumsq.reshape(-1), scratch,
                           self._sub_count.reshape(-1), self._sub_sum.reshape(-1), self._sub_sumsq.reshape(-1),
                           sub_scratch, self._max.reshape(-1), self._sub_max.reshape(-1))  # views, in `_fuse`'s order
        self._z_ref: float | None = None  # sums are kept about it, for precision far from z = 0
        self.points_added = 0
        self._range_sum = 0.0  # sensor-to-point distances of the points fused with their sensor origin
        self._ranged_points = 0

    def add_points(self, points_m: np.ndarray, origin_m=None) -> int:
        """Fuse world points (k, 3); returns how many fell inside the map. With the sensor's `origin_m`,
        their ranges are kept too: an attitude error shifts a point sideways by about its range times
        the error, which the assessor's positional margin has to cover (`mean_range_m`)."""
        points = np.ascontiguousarray(points_m, dtype=float).reshape(-1, 3)
        with_origin = origin_m is not None
        origin = np.asarray(origin_m if with_origin else (0.0, 0.0, 0.0), float)
        inside, z_ref, ranges = _fuse(points, self.origin_xy, self.cell_m, self.cell_m / SUB, self.cells,
                                      self.max_z_m, math.nan if self._z_ref is None else self._z_ref, with_origin,
                                      origin, *self._flat_sums)
        if not inside:
            return 0
        self._z_ref = z_ref
        self.points_added += inside
        if with_origin:
            self._range_sum += float(ranges.sum())  # numpy's pairwise sum, as before the kernel
            self._ranged_points += inside
        return inside

    def add_scan(self, scan: Scan) -> int:
        return self.add_points(scan.points_m, scan.origin_m)

    @property
    def mean_range_m(self) -> float:
        """Mean sensor-to-point distance of the points fused with their origin (NaN if none was)."""
        return self._range_sum / self._ranged_points if self._ranged_points else math.nan

    @property
    def mean(self) -> np.ndarray:
        """Mean height per cell in m (NaN where unknown)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.count > 0, self._sum / self.count + (self._z_ref or 0.0), np.nan)

    @property
    def max_height(self) -> np.ndarray:
        """Highest return per cell in m (NaN where unknown)."""
        return np.where(self.count > 0, self._max + (self._z_ref or 0.0), np.nan)

    @property
    def sub_max_height(self) -> np.ndarray:
        """Highest return per sub-cell in m, (SUB * cells, SUB * cells) indexed [iy, ix] (NaN where none)."""
        return np.where(self._sub_count > 0, self._sub_max + (self._z_ref or 0.0), np.nan)

    @property
    def spread(self) -> np.ndarray:
        """Standard deviation of the heights per cell in m (NaN where unknown)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            m = self._sum / self.count
            var = np.maximum(self._sumsq / self.count - m * m, 0.0)
        return np.where(self.count > 0, np.sqrt(var), np.nan)

    def sub_stats(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Count, sum and sum of squares of the heights (about `z_ref`) on sub-cells of `cell_m / SUB`,
        each (SUB * cells, SUB * cells) indexed [iy, ix]; sub-cell (iy, ix) lies in cell (iy // SUB, ix // SUB)."""
        return self._sub_count, self._sub_sum, self._sub_sumsq

    @property
    def z_ref(self) -> float:
        """The height the sums are kept about (0 before the first point)."""
        return self._z_ref or 0.0

    def cell_centers(self) -> tuple[np.ndarray, np.ndarray]:
        """x and y of the cell centres, each (cells, cells) indexed [iy, ix]."""
        c = self.origin_xy[:, None] + (np.arange(self.cells) + 0.5) * self.cell_m
        return np.meshgrid(c[0], c[1])

    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) in m, for plotting."""
        x0, y0 = self.origin_xy
        side = self.cells * self.cell_m
        return (x0, x0 + side, y0, y0 + side)


@njit(cache=True)
def _accumulate(cells, dz, count, total, total_sq, scratch):
    """count/total/total_sq[cell] += one scan's count, sum and sum of squares per cell, summed per scan
    first (as `np.bincount` sums, in point order) and touching only the cells the scan hit."""
    sums, sums_sq = scratch[0], scratch[1]
    for i in range(cells.shape[0]):
        c = cells[i]
        sums[c] += dz[i]
        sums_sq[c] += dz[i] * dz[i]
    for i in range(cells.shape[0]):
        c = cells[i]
        count[c] += 1
        if sums[c] != 0.0 or sums_sq[c] != 0.0:
            total[c] += sums[c]
            total_sq[c] += sums_sq[c]
            sums[c] = sums_sq[c] = 0.0


@njit(cache=True)
def _fuse(points, origin_xy, cell_m, sub_cell_m, cells, max_z, z_ref, with_origin, origin,
          count, total, total_sq, scratch, sub_count, sub_total, sub_total_sq, sub_scratch, cell_max, sub_max):
    """`add_points`' fusion of the points (k, 3) inside the map (cell index in range, z finite and at most
    `max_z`): their heights about `z_ref` (the first inside point's if NaN) accumulated into the cells
    and sub-cells (`_accumulate`). Returns how many were inside, `z_ref` and (with the sensor's `origin`)
    their ranges, and each cell's and sub-cell's highest height into `cell_max` and `sub_max`. The arithmetic is that of the former numpy form: floor((p - origin_xy) / cell_m) per
    axis, a sub-cell clipped into its cell, a range sqrt((dx^2 + dy^2) + dz^2) as `np.linalg.norm` by rows."""
    k = points.shape[0]
    flat, sub_flat, dz, ranges = np.empty(k, np.int64), np.empty(k, np.int64), np.empty(k), np.empty(k)
    n = SUB * cells
    m = 0
    for i in range(k):
        x, y, z = points[i, 0], points[i, 1], points[i, 2]
        fx, fy = np.floor((x - origin_xy[0]) / cell_m), np.floor((y - origin_xy[1]) / cell_m)
        if not (0.0 <= fx < cells and 0.0 <= fy < cells and np.isfinite(z) and z <= max_z):
            continue
        if np.isnan(z_ref):
            z_ref = z
        ix, iy = int(fx), int(fy)
        sx = min(max(int(np.floor((x - origin_xy[0]) / sub_cell_m)), SUB * ix), SUB * ix + SUB - 1)
        sy = min(max(int(np.floor((y - origin_xy[1]) / sub_cell_m)), SUB * iy), SUB * iy + SUB - 1)
        flat[m], sub_flat[m], dz[m] = iy * cells + ix, sy * n + sx, z - z_ref
        if with_origin:
            d0, d1, d2 = x - origin[0], y - origin[1], z - origin[2]
            ranges[m] = np.sqrt((d0 * d0 + d1 * d1) + d2 * d2)
        m += 1
    for i in range(m):
        if dz[i] > cell_max[flat[i]]:
            cell_max[flat[i]] = dz[i]
        if dz[i] > sub_max[sub_flat[i]]:
            sub_max[sub_flat[i]] = dz[i]
    _accumulate(flat[:m], dz[:m], count, total, total_sq, scratch)
    _accumulate(sub_flat[:m], dz[:m], sub_count, sub_total, sub_total_sq, sub_scratch)
    return m, z_ref, ranges[:m]
