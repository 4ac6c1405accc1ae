"""Compiled inner loops of the site assessment (`perception/assess.py`), the same numbers to the bit.

Each kernel replaces a chain of numpy expressions over (rows, cells) arrays
and reproduces it operation by operation: the same elementwise operations in
the same order (numba contracts no multiply-add), and every row sum in
numpy's own order (`pairwise_sum`). What numpy does in an order a loop cannot
follow (einsum's SIMD accumulation, argsort's tie order, LAPACK's solve)
stays with numpy in the caller. The tests compare each kernel with the numpy
expression it replaces on random inputs.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

PW_BLOCKSIZE = 128  # numpy's pairwise summation block (numpy/_core/src/umath/loops_utils.h.src)
STACK_DEPTH = 64  # halvings of a pairwise sum: far more than any array has


@njit(cache=True)
def _block_sum(a, lo, n):
    """numpy's pairwise sum of a[lo:lo + n] for n <= PW_BLOCKSIZE: eight interleaved accumulators."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    while i < n - n % 8:
        j = lo + i
        r0 += a[j]
        r1 += a[j + 1]
        r2 += a[j + 2]
        r3 += a[j + 3]
        r4 += a[j + 4]
        r5 += a[j + 5]
        r6 += a[j + 6]
        r7 += a[j + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@njit(cache=True)
def sum_stack():
    """Scratch for `row_sum`: per pending half, its start, length and halves summed, and their sums."""
    return np.empty((STACK_DEPTH, 3), dtype=np.int64), np.empty((STACK_DEPTH, 2))


@njit(cache=True)
def row_sum(a, stack):
    """`a.sum()` of a contiguous 1-D float64 array, to the bit: numpy's `pairwise_sum_DOUBLE` (halved,
    at multiples of eight, down to blocks of PW_BLOCKSIZE) added to a zero start. The halving is walked
    with an explicit stack (`sum_stack()`) as numba's cache cannot load a recursive function."""
    n = a.shape[0]
    if n <= PW_BLOCKSIZE:
        return 0.0 + _block_sum(a, 0, n)
    todo, halves = stack
    todo[0, 0], todo[0, 1], todo[0, 2] = 0, n, 0
    top = 0
    while True:
        lo, m, done = todo[top, 0], todo[top, 1], todo[top, 2]
        if m > PW_BLOCKSIZE and done < 2:  # sum the next half first
            half = m // 2
            half -= half % 8
            todo[top, 2] = done + 1
            top += 1
            todo[top, 0] = lo if done == 0 else lo + half
            todo[top, 1] = half if done == 0 else m - half
            todo[top, 2] = 0
            continue
        value = _block_sum(a, lo, m) if m <= PW_BLOCKSIZE else halves[top, 0] + halves[top, 1]
        if top == 0:
            return 0.0 + value
        top -= 1
        halves[top, todo[top, 2] - 1] = value


@njit(cache=True)
def tukey_normal_equations(plane, x, y, z, centers, k, used, c, lhs, rhs, scratch):
    """One IRLS step's weighted normal equations of `assess._tukey_refine`, into `lhs` (rows, 3, 3,
    ridge added) and `rhs` (rows, 3).

    Row r refines plane r (z = a dx + b dy + c0) about centre r // k over the cells `used[r // k]`;
    dx, dy are the cells' x, y less that centre. `scratch` is (9, cells).
    """
    cells = x.shape[0]
    stack = sum_stack()
    for r in range(plane.shape[0]):
        cx, cy = centers[r // k, 0], centers[r // k, 1]
        a, b, c0 = plane[r, 0], plane[r, 1], plane[r, 2]
        row = used[r // k]
        for j in range(cells):
            dx = x[j] - cx
            dy = y[j] - cy
            u = (z[j] - (a * dx + b * dy + c0)) / c
            w = 0.0
            if row[j] and abs(u) < 1.0:
                t = 1.0 - u * u
                w = t * t
            wx = w * dx
            wy = w * dy
            scratch[0, j] = wx * dx
            scratch[1, j] = wx * dy
            scratch[2, j] = wy * dy
            scratch[3, j] = wx
            scratch[4, j] = wy
            scratch[5, j] = w
            scratch[6, j] = wx * z[j]
            scratch[7, j] = wy * z[j]
            scratch[8, j] = w * z[j]
        sxx, sxy, syy = row_sum(scratch[0], stack), row_sum(scratch[1], stack), row_sum(scratch[2], stack)
        sx, sy, s1 = row_sum(scratch[3], stack), row_sum(scratch[4], stack), row_sum(scratch[5], stack)
        # + the ridge 1e-9 * eye(3), off-diagonal zeros included (they turn a -0.0 into 0.0 as numpy's do)
        lhs[r, 0, 0], lhs[r, 0, 1], lhs[r, 0, 2] = sxx + 1e-9, sxy + 0.0, sx + 0.0
        lhs[r, 1, 0], lhs[r, 1, 1], lhs[r, 1, 2] = sxy + 0.0, syy + 1e-9, sy + 0.0
        lhs[r, 2, 0], lhs[r, 2, 1], lhs[r, 2, 2] = sx + 0.0, sy + 0.0, s1 + 1e-9
        rhs[r, 0], rhs[r, 1] = row_sum(scratch[6], stack), row_sum(scratch[7], stack)
        rhs[r, 2] = row_sum(scratch[8], stack)


@njit(cache=True)
def truncated_losses(plane, x, y, z, centers, k, used, tol, out, scratch):
    """Per row of `tukey_normal_equations`' layout, the sum over the used cells of min(residual^2, tol^2)
    (`assess._robust_planes`' score of a refined plane), into `out`. `scratch` is (cells,)."""
    tol2 = tol * tol
    stack = sum_stack()
    for r in range(plane.shape[0]):
        cx, cy = centers[r // k, 0], centers[r // k, 1]
        a, b, c0 = plane[r, 0], plane[r, 1], plane[r, 2]
        row = used[r // k]
        for j in range(x.shape[0]):
            v = 0.0
            if row[j]:
                res = z[j] - (a * (x[j] - cx) + b * (y[j] - cy) + c0)
                v = res * res
                if v > tol2:  # np.minimum, NaN staying NaN
                    v = tol2
            scratch[j] = v
        out[r] = row_sum(scratch, stack)


@njit(cache=True, error_model="numpy")
def _zone(r, belly_r, feet_r, outer_r):
    """assess._zone of one distance."""
    return (1 if r >= belly_r else 0) + (1 if r > feet_r else 0) + (1 if r > outer_r else 0)


@njit(cache=True, error_model="numpy")
def _fmax(a, b):
    """np.fmax: the other where one is NaN."""
    if a != a:
        return b
    if b != b:
        return a
    return a if a >= b else b


@njit(cache=True, error_model="numpy")
def evaluate_cells(centers, plane, x, y, z, known, sigma, hole_low, peak_excess, radii, sub_reach, margin_sigmas,
                   peak_spread_k, noise_sigmas, min_points, floor, z_ref, sub_cells, sub_n, sub_sum, sub_sumsq,
                   sub_dx, sub_dy, distinct_cell, distinct_dx, distinct_dy, distinct_mean, distinct_noise,
                   used, in_footprint, n_used, n_footprint, worst, roughness_sq):
    """The per-cell part of `assess._evaluate` for every candidate (rows of `centers`, their planes):
    into `used` and `in_footprint` (candidates, cells), their row counts, `worst` (3 zones, candidates:
    the worst belly height, foot step, rotor height; cells across a zone border and distinct sub-cells
    judged on their sub-cells' returns and on their own when `sub_cells`) and `roughness_sq` (the mean
    squared residual under the feet support, NaN without a known cell there).
    `sigma` is a cell's standard error (floor / sqrt(count)), `radii` the belly, feet and outer radius.
    The arrays are `assess._site_cells`' (sub-cell sums (cells, SUB * SUB)), the scalars its config's."""
    belly_r, feet_r, outer_r = radii[0], radii[1], radii[2]
    cells = x.shape[0]
    nsub = sub_dx.shape[0]
    squares = np.empty(cells)
    stack = sum_stack()
    for q in range(centers.shape[0]):
        cx, cy = centers[q, 0], centers[q, 1]
        a, b, c = plane[q, 0], plane[q, 1], plane[q, 2]
        best = np.full(3, -np.inf)   # _nanmax over the cells of each zone: 0 when there is none
        seen = np.zeros(3, np.bool_)
        border_worst = np.full(3, np.nan)
        nu, nf, supported = 0, 0, 0
        for j in range(cells):
            dx, dy = x[j] - cx, y[j] - cy
            r = math.hypot(dx, dy)
            zone = _zone(r, belly_r, feet_r, outer_r)
            inside = zone < 3
            u = inside and known[j]
            used[q, j], in_footprint[q, j] = u, inside
            nu += u
            nf += inside
            level = a * dx + b * dy + c
            residual = z[j] - level if u else np.nan
            hidden = hole_low[j] - level if inside and not known[j] else np.nan
            v0 = residual + margin_sigmas * sigma[j]
            v1 = _fmax(abs(residual) + peak_spread_k * peak_excess[j], abs(hidden))
            values = (v0, v1, v0)
            sq = residual * residual if r <= feet_r else np.nan
            if sq == sq:
                squares[j] = sq
                supported += 1
            else:
                squares[j] = 0.0
            across = sub_cells and (abs(r - belly_r) < sub_reach or abs(r - feet_r) < sub_reach
                                    or abs(r - outer_r) < sub_reach)
            if not across:
                if zone < 3 and values[zone] == values[zone]:
                    seen[zone] = True
                    best[zone] = max(best[zone], values[zone])
                continue
            # Across a zone border: each zone on the returns of the sub-cells inside it.
            for k in range(3):
                # In order from 0.0, as numpy sums so few: the zeros it adds for the other sub-cells change nothing.
                n = s = sq_sum = 0.0
                for i in range(nsub):
                    sx, sy = x[j] + sub_dx[i] - cx, y[j] + sub_dy[i] - cy
                    if _zone(math.hypot(sx, sy), belly_r, feet_r, outer_r) == k:
                        n += sub_n[j, i]
                        s += sub_sum[j, i]
                        sq_sum += sub_sumsq[j, i]
                if n >= min_points:
                    mean = s / n
                    var = sq_sum / n - mean * mean
                    spread = math.sqrt(var if var >= 0.0 or var != var else 0.0)
                    res = mean + z_ref - level
                    if k == 1:
                        v = abs(res) + peak_spread_k * _peak_excess(spread, n, floor, noise_sigmas)
                    else:
                        v = res + margin_sigmas * floor / math.sqrt(max(n, 1.0))
                else:  # (an unknown cell's sub-cells never hold enough: its hidden drop stays with its centre)
                    v = values[k] if zone == k else np.nan
                if np.isfinite(v):
                    border_worst[k] = _fmax(border_worst[k], v)
        n_used[q], n_footprint[q] = nu, nf
        for k in range(3):
            worst[k, q] = _fmax(best[k] if seen[k] else 0.0, border_worst[k])
        roughness_sq[q] = row_sum(squares, stack) / supported  # 0 / 0 without any: NaN, as numpy's
        if not sub_cells:
            continue
        # Distinct sub-cells, each on its own less its noise (np.nanmax: NaN when a zone has none).
        distinct = np.full(3, np.nan)
        for d in range(distinct_cell.shape[0]):
            sx = x[distinct_cell[d]] + distinct_dx[d] - cx
            sy = y[distinct_cell[d]] + distinct_dy[d] - cy
            zone = _zone(math.hypot(sx, sy), belly_r, feet_r, outer_r)
            if zone == 3:
                continue
            res = distinct_mean[d] - (a * sx + b * sy + c)
            v = (abs(res) if zone == 1 else res) - distinct_noise[d]
            if v == v and not v <= distinct[zone]:
                distinct[zone] = v
        for k in range(3):
            worst[k, q] = _fmax(worst[k, q], distinct[k])


@njit(cache=True, error_model="numpy")
def _peak_excess(spread, n, floor, noise_sigmas):
    """assess._peak_excess of one finite spread of n returns (`noise_sigmas`: its NOISE_VARIANCE_SIGMAS)."""
    noise_var = floor * floor * (1.0 + noise_sigmas * math.sqrt(2.0 / max(n - 1.0, 1.0)))
    excess = spread * spread - noise_var
    return math.sqrt(excess if excess >= 0.0 else 0.0)


@njit(cache=True)
def _within(dx, dy, radius):
    """np.hypot(dx, dy) <= radius, decided exactly but with libm's hypot only near the circle: the
    squared distance is off by a few ulps at most, far less than the 1e-9 relative margin."""
    d2 = dx * dx + dy * dy
    r2 = radius * radius
    if d2 < r2 * (1.0 - 1e-9):
        return True
    if d2 > r2 * (1.0 + 1e-9):
        return False
    return math.hypot(dx, dy) <= radius


@njit(cache=True)
def within_mask(ax, ay, bx, by, radius, out):
    """out[i, j] = np.hypot(bx[j] - ax[i], by[j] - ay[i]) <= radius."""
    for i in range(ax.shape[0]):
        for j in range(bx.shape[0]):
            out[i, j] = _within(bx[j] - ax[i], by[j] - ay[i], radius)


@njit(cache=True)
def hypothesis_pairs(xi, yi, first, radius, keys, pick):
    """`assess._robust_planes`' other two points of each hypothesis (rows of `pick`, as indices into xi, yi):
    np.argsort(keys + ~near, axis=1)[:, :2], with near within `radius` of point first[h], found without
    sorting (the keys are uniform draws, distinct but with probability 2^-40 or so)."""
    for h in range(first.shape[0]):
        fx, fy = xi[first[h]], yi[first[h]]
        b0 = b1 = np.inf
        i0 = i1 = 0
        for j in range(xi.shape[0]):
            key = keys[h, j] + (0.0 if _within(xi[j] - fx, yi[j] - fy, radius) else 1.0)
            if key < b0:
                b1, i1 = b0, i0
                b0, i0 = key, j
            elif key < b1:
                b1, i1 = key, j
        pick[h, 0], pick[h, 1] = i0, i1


@njit(cache=True)
def hypothesis_scores(x, y, z, known, ga, gb, g0, valid, tol, used, loss, score):
    """`assess._robust_planes`' MSAC scores: score[n, h] = sum over the cells used[n] of the truncated
    squared residual min(res^2, tol^2) of hypothesis h (z = ga x + gb y + g0; 1e9 if not valid), the cells
    in order from 0.0 as np.einsum sums them; its zero products for the other cells change nothing, the
    losses being finite. `loss` is scratch (cells, hypotheses)."""
    tol2 = tol * tol
    for c in range(x.shape[0]):
        for h in range(ga.shape[0]):
            v = 0.0
            if known[c]:
                res = z[c] - (ga[h] * x[c] + gb[h] * y[c] + g0[h])
                v = res * res
                if v > tol2:
                    v = tol2
            loss[c, h] = v if valid[h] else 1e9
    score[:] = 0.0
    for n in range(used.shape[0]):
        row = score[n]
        for c in range(x.shape[0]):
            if used[n, c]:
                lc = loss[c]
                for h in range(row.shape[0]):
                    row[h] += lc[h]
