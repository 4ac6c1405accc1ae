"""The fault monitors' arithmetic compiled (`sim.faults.detect`): one call per monitor and batch of samples.

The monitors see a batch of about 50 samples every half second of flight; in numpy each batch cost some
sixty small array operations per monitor, a tenth of a campaign run's wall time. These kernels do the same
operations in the same order, so every value is the number numpy gave to the bit: sums run sequentially
as `np.cumsum` and `np.linalg.norm(axis=1)` of a few columns do, the filters as `scipy.signal.lfilter`'s
direct form II transposed of order 1 (y = z + b0 x; z = x b1 - y a1 with b1 = 0), cross products as
`np.cross`. Powers stay in numpy (numba raises to an integer power by repeated squaring, numpy by `pow`).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def window_means(values, valid, n, start):
    """Means of the `n` rows ending at each row from `start` on, and whether all `n` were valid (a row
    fewer than `n` from the top is not)."""
    rows, k = values.shape
    c = np.zeros((rows + 1, k))
    bad = np.zeros(rows + 1, np.int64)
    for i in range(rows):
        for j in range(k):
            c[i + 1, j] = c[i, j] + values[i, j]
        bad[i + 1] = bad[i] + (0 if valid[i] else 1)
    m = max(rows - start, 0)
    means = np.empty((m, k))
    ok = np.empty(m, np.bool_)
    for r in range(m):
        idx = start + r + 1
        lo = idx - n
        ok[r] = lo >= 0
        lo = max(lo, 0)
        for j in range(k):
            means[r, j] = (c[idx, j] - c[lo, j]) / n
        ok[r] = ok[r] and bad[idx] - bad[lo] == 0
    return means, ok


@njit(cache=True)
def first_held(condition, run, hold):
    """The index where `condition` has held `hold` samples running (counting `run` from before; -1 when
    nowhere), and the run now."""
    for i in range(condition.shape[0]):
        run = run + 1 if condition[i] else 0
        if run >= hold:
            return i, run
    return -1, run


@njit(cache=True)
def motor_ratios(means, ok):
    """Each rotor's window mean over the largest of the others' (at least 1e-9); 0 where the window is
    not all valid."""
    m, k = means.shape
    ratio = np.zeros((m, k))
    for i in range(m):
        if not ok[i]:
            continue
        for r in range(k):
            others = -np.inf
            for j in range(k):
                if j != r and means[i, j] > others:
                    others = means[i, j]
            ratio[i, r] = means[i, r] / max(others, 1e-9)
    return ratio


@njit(cache=True)
def drift_rates(t, position, velocity, n, m, first):
    """Rows `first` on: the rate (3) at which the position estimate moved apart from the velocity's
    integral over the last `n` rows (each end the mean of `m` rows), and its size."""
    rows = t.shape[0]
    residual = np.empty((rows, 3))
    integral = np.zeros(3)
    for j in range(3):
        residual[0, j] = position[0, j]
    for i in range(1, rows):
        half_dt = 0.5 * (t[i] - t[i - 1])
        for j in range(3):
            integral[j] = integral[j] + half_dt * (velocity[i, j] + velocity[i - 1, j])
            residual[i, j] = position[i, j] - integral[j]
    ends, _ = window_means(residual, np.ones(rows, np.bool_), m, 0)
    count = max(rows - first, 0)
    rate = np.empty((count, 3))
    speed = np.empty(count)
    for r in range(count):
        i = first + r
        span = t[i] - t[i - n]
        s = 0.0
        for j in range(3):
            rate[r, j] = (ends[i, j] - ends[i - n, j]) / span
            s = rate[r, j] * rate[r, j] if j == 0 else s + rate[r, j] * rate[r, j]
        speed[r] = math.sqrt(s)
    return rate, speed


@njit(cache=True)
def wind_estimate(velocity, quat, force, mass_kg, drag_scale):
    """(n, 2) horizontal wind: the accelerometer's body x/y force (drag alone) turned into the world by the
    attitude, as an airspeed (|drag| = scale v^2), plus the ground velocity."""
    rows = quat.shape[0]
    wind = np.empty((rows, 2))
    body, u, twice, drag = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    for i in range(rows):
        body[0], body[1], body[2] = force[i, 0] * mass_kg, force[i, 1] * mass_kg, 0.0 * mass_kg
        norm = math.sqrt(quat[i, 0] * quat[i, 0] + quat[i, 1] * quat[i, 1] + quat[i, 2] * quat[i, 2]
                         + quat[i, 3] * quat[i, 3])
        w = quat[i, 0] / norm
        for j in range(3):
            u[j] = quat[i, 1 + j] / norm
        # the body vector in the world: v + 2w (u x v) + 2 u x (u x v)
        twice[0] = 2.0 * (u[1] * body[2] - u[2] * body[1])
        twice[1] = 2.0 * (u[2] * body[0] - u[0] * body[2])
        twice[2] = 2.0 * (u[0] * body[1] - u[1] * body[0])
        drag[0] = body[0] + w * twice[0] + (u[1] * twice[2] - u[2] * twice[1])
        drag[1] = body[1] + w * twice[1] + (u[2] * twice[0] - u[0] * twice[2])
        size = math.hypot(drag[0], drag[1])
        for j in range(2):
            air = drag[j] / math.sqrt(drag_scale * size) if size > 0 else 0.0
            wind[i, j] = velocity[i, j] + air
    return wind


@njit(cache=True)
def ema(x, a, state):
    """Per column the average y += a (x - y) from `state`, as lfilter([a], [1, a - 1], x, zi=(1 - a) state)."""
    rows, k = x.shape
    out = np.empty((rows, k))
    a1 = a - 1.0
    for j in range(k):
        z = (1.0 - a) * state[j]
        for i in range(rows):
            y = z + a * x[i, j]
            z = x[i, j] * 0.0 - y * a1
            out[i, j] = y
    return out


@njit(cache=True)
def gust_filters(wind, fast_a, slow_a, spread_a, fast_state, slow_state, spread_state, slow_weight):
    """The wind's fast mean, slow mean (raw, and divided by its weight so far), their distance and its mean
    square (`GustMonitor.add`)."""
    fast = ema(wind, fast_a, fast_state)
    raw_slow = ema(fast, slow_a, slow_state)
    rows = wind.shape[0]
    slow = np.empty((rows, 2))
    deviation = np.empty(rows)
    spread = np.empty(rows)
    z = (1.0 - spread_a) * spread_state
    a1 = spread_a - 1.0
    for i in range(rows):
        for j in range(2):
            slow[i, j] = raw_slow[i, j] / slow_weight[i]
        d0, d1 = fast[i, 0] - slow[i, 0], fast[i, 1] - slow[i, 1]
        deviation[i] = math.sqrt(d0 * d0 + d1 * d1)
        square = deviation[i] * deviation[i]
        y = z + spread_a * square
        z = square * 0.0 - y * a1
        spread[i] = y
    return fast, raw_slow, slow, deviation, spread


@njit(cache=True)
def distances(points, origin):
    """|row - origin| of (n, 2) rows, as np.linalg.norm(points - origin, axis=1)."""
    out = np.empty(points.shape[0])
    for i in range(points.shape[0]):
        d0, d1 = points[i, 0] - origin[0], points[i, 1] - origin[1]
        out[i] = math.sqrt(d0 * d0 + d1 * d1)
    return out


@njit(cache=True)
def _nan_max(values):
    """`np.max` of a non-empty 1-D array: NaN as soon as one is."""
    best = values[0]
    for v in values[1:]:
        if v > best or v != v:
            best = v
    return best


@njit(cache=True)
def motor_batch(history, history_valid, thrust, flying, keep, n, run, hold, limit):
    """`MotorMonitor.add`'s arithmetic in one call: the kept rows (history, then `thrust`) and their validity
    (the last `keep` of each), the window means and ratios from the new rows on, the largest ratio (NaN
    when one is; -inf without any), and `first_held` of a row's largest ratio over `limit`."""
    h, k = history.shape[0], thrust.shape[0]
    rows = np.empty((h + k, history.shape[1]))
    rows[:h] = history
    rows[h:] = thrust
    valid = np.empty(h + k)
    valid[:h] = history_valid
    valid[h:] = flying
    means, ok = window_means(rows, valid > 0.5, n, h)
    ratio = motor_ratios(means, ok)
    row_max = np.empty(ratio.shape[0])
    for i in range(ratio.shape[0]):
        row_max[i] = _nan_max(ratio[i]) if ratio.shape[1] else -np.inf
    largest = _nan_max(row_max) if row_max.shape[0] and ratio.shape[1] else -np.inf
    at, run = first_held(row_max > limit, run, hold)
    return rows[-keep:].copy(), valid[-keep:].copy(), means, ratio, at, run, largest


@njit(cache=True)
def drift_batch(history, t_s, position, velocity, keep, n, m, run, hold, limit):
    """`DriftMonitor.add`'s arithmetic in one call: the kept rows (t, position, velocity: history, then the
    new samples; the last `keep`), and from the first row with a full window on (none: `judged` False) the
    drift rates and speeds, the largest speed (NaN when one is) and `first_held` of a speed over `limit`."""
    h, k = history.shape[0], t_s.shape[0]
    rows = np.empty((h + k, 7))
    rows[:h] = history
    for i in range(k):
        rows[h + i, 0] = t_s[i]
        for j in range(3):
            rows[h + i, 1 + j] = position[i, j]
            rows[h + i, 4 + j] = velocity[i, j]
    kept = rows[-keep:].copy()
    first = max(h, n + m - 1)
    if first >= h + k:
        return kept, np.empty((0, 3)), np.empty(0), False, -1, run, -np.inf, first
    rate, speed = drift_rates(rows[:, 0], rows[:, 1:4], rows[:, 4:7], n, m, first)
    largest = _nan_max(speed) if speed.shape[0] else -np.inf
    at, run = first_held(speed > limit, run, hold)
    return kept, rate, speed, True, at, run, largest, first
