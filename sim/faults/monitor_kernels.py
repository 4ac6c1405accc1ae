"""The motor and drift monitors' window arithmetic, compiled (sim/faults/detect.py).

The monitors run at every Python tick of the mission (twice a simulated second, `MONITOR_PERIOD_S`); in numpy
each pass was a few dozen small array operations, about 0.15 ms a monitor, as much as a second of bare physics
costs outdoors. The same arithmetic here, in numpy's order (cumulative sums are sequential, a norm sums its
squares left to right), so every value is equal to the bit (`tests/unit/sim/test_monitor_kernels.py`).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def window_means(values, valid, n, start):
    """Means of the `n` rows of `values` (m, k) ending at each row from `start` on, and whether all `n` were
    `valid` (a row with fewer before it averages what there is over `n`, and is not ok)."""
    m, k = values.shape
    c = np.zeros((m + 1, k))
    bad = np.zeros(m + 1, np.int64)
    for i in range(m):
        for j in range(k):
            c[i + 1, j] = c[i, j] + values[i, j]
        bad[i + 1] = bad[i] + (0 if valid[i] else 1)
    means = np.empty((m - start, k))
    ok = np.empty(m - start, np.bool_)
    for r in range(m - start):
        idx = start + r + 1
        lo = idx - n
        ok[r] = lo >= 0
        lo = max(lo, 0)
        for j in range(k):
            means[r, j] = (c[idx, j] - c[lo, j]) / n
        ok[r] = ok[r] and bad[idx] - bad[lo] == 0
    return means, ok


@njit(cache=True)
def motor_ratios(means, ok):
    """Each rotor's mean command over the largest of the others' (at least 1e-9); 0 where the window was not ok."""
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
def drift_rates(rows, n, m, first):
    """The drift monitor's rate (the window's change of position less the velocity's integral, per second) at each
    row of `rows` (t, position, velocity) from `first` on, and its norm."""
    count = rows.shape[0]
    residual = np.empty((count, 3))
    integral = np.zeros(3)
    for j in range(3):
        residual[0, j] = rows[0, 1 + j] - integral[j]
    for i in range(1, count):
        half_dt = 0.5 * (rows[i, 0] - rows[i - 1, 0])
        for j in range(3):
            integral[j] = integral[j] + half_dt * (rows[i, 4 + j] + rows[i - 1, 4 + j])
            residual[i, j] = rows[i, 1 + j] - integral[j]
    ends, _ = window_means(residual, np.ones(count, np.bool_), m, 0)
    rate = np.empty((count - first, 3))
    speed = np.empty(count - first)
    for r in range(count - first):
        i = first + r
        span = rows[i, 0] - rows[i - n, 0]
        for j in range(3):
            rate[r, j] = (ends[i, j] - ends[i - n, j]) / span
        speed[r] = math.sqrt(rate[r, 0] * rate[r, 0] + rate[r, 1] * rate[r, 1] + rate[r, 2] * rate[r, 2])
    return rate, speed


@njit(cache=True)
def _lowpass(x, a, state):
    """scipy's `lfilter([a], [1, a - 1], x, zi=[(1 - a) * state])` (its transposed direct form, operation for
    operation): an exponential mean from `state`."""
    y = np.empty(x.shape[0])
    z = (1.0 - a) * state
    a1 = a - 1.0
    for k in range(x.shape[0]):
        y[k] = z + a * x[k]
        z = x[k] * 0.0 - y[k] * a1
    return y


@njit(cache=True)
def wind_estimates(velocity, quat, force, mass, scale):
    """(n, 2) horizontal wind: the ground velocity plus the airspeed the accelerometer's body x/y (drag alone)
    give (`GustMonitor.wind_estimate`)."""
    count = quat.shape[0]
    wind = np.empty((count, 2))
    for i in range(count):
        b0, b1, b2 = force[i, 0] * mass, force[i, 1] * mass, 0.0 * mass
        qn = math.sqrt(quat[i, 0] * quat[i, 0] + quat[i, 1] * quat[i, 1] + quat[i, 2] * quat[i, 2]
                       + quat[i, 3] * quat[i, 3])
        w, u0, u1, u2 = quat[i, 0] / qn, quat[i, 1] / qn, quat[i, 2] / qn, quat[i, 3] / qn
        # the body vector in the world: v + 2w (u x v) + 2 u x (u x v)
        t0, t1, t2 = 2.0 * (u1 * b2 - u2 * b1), 2.0 * (u2 * b0 - u0 * b2), 2.0 * (u0 * b1 - u1 * b0)
        d0 = (b0 + w * t0) + (u1 * t2 - u2 * t1)
        d1 = (b1 + w * t1) + (u2 * t0 - u0 * t2)
        size = math.hypot(d0, d1)
        if size > 0:
            root = math.sqrt(scale * size)
            wind[i, 0], wind[i, 1] = velocity[i, 0] + d0 / root, velocity[i, 1] + d1 / root
        else:
            wind[i, 0], wind[i, 1] = velocity[i, 0] + 0.0, velocity[i, 1] + 0.0
    return wind


@njit(cache=True)
def gust_filters(wind, fast0, slow0, spread0, spread_before0, samples0, fast_a, slow_a, spread_a, min_mps, sigmas,
                 period_s, warmup_s):
    """The gust monitor's pass over new wind estimates (n, 2): the fast mean, the slow one (raw and divided by its
    weight so far), the deviation between them, its mean square (raw), the threshold each sample is judged by
    (the variation before it) and the deviation over it (0 before the warm-up)."""
    count = wind.shape[0]
    fast, raw_slow, slow = np.empty((count, 2)), np.empty((count, 2)), np.empty((count, 2))
    for j in range(2):
        fast[:, j] = _lowpass(wind[:, j], fast_a, fast0[j])
        raw_slow[:, j] = _lowpass(fast[:, j], slow_a, slow0[j])
    deviation, square = np.empty(count), np.empty(count)
    for i in range(count):
        weight = 1.0 - (1.0 - slow_a) ** float(samples0 + i + 1)
        slow[i, 0], slow[i, 1] = raw_slow[i, 0] / weight, raw_slow[i, 1] / weight
        e0, e1 = fast[i, 0] - slow[i, 0], fast[i, 1] - slow[i, 1]
        deviation[i] = math.sqrt(e0 * e0 + e1 * e1)
        square[i] = deviation[i] * deviation[i]
    spread = _lowpass(square, spread_a, spread0)
    threshold, ratio = np.empty(count), np.empty(count)
    for i in range(count):
        n = samples0 + i
        before = (spread_before0 if i == 0 else spread[i - 1]) / (1.0 - (1.0 - spread_a) ** float(max(n, 1)))
        threshold[i] = max(min_mps, sigmas * math.sqrt(before))
        ratio[i] = deviation[i] / threshold[i] if (n + 1) * period_s >= warmup_s else 0.0
    return fast, raw_slow, slow, deviation, spread, threshold, ratio


def warm_up() -> None:
    """Load (or compile) the kernels with the argument types the monitors pass, once."""
    rows, valid = np.zeros((8, 7)), np.ones(8, np.bool_)
    rows[:, 0] = np.arange(8) * 0.01
    means, ok = window_means(rows[:, :4].copy(), valid, 2, 1)
    motor_ratios(means, ok)
    drift_rates(rows, 2, 1, 3)
    quat = np.zeros((8, 4))
    quat[:, 0] = 1.0
    wind = wind_estimates(rows[:, :3].copy(), quat, rows[:, 3:6].copy(), 1.0, 0.5)
    gust_filters(wind, np.zeros(2), np.zeros(2), 0.0, 0.0, 0, 0.1, 0.01, 0.01, 3.0, 3.5, 0.01, 8.0)
