"""The fault monitors' compiled arithmetic (sim/faults/monitor_kernels.py) equals numpy's and scipy's, to the bit:
each reference below is the numpy the monitors ran before."""
import numpy as np
import pytest
from scipy.signal import lfilter

from sim.faults.monitor_kernels import _lowpass, drift_rates, gust_filters, motor_ratios, wind_estimates, window_means


def numpy_window_means(values, valid, n, start):
    c = np.concatenate([np.zeros((1, values.shape[1])), np.cumsum(values, axis=0)])
    bad = np.concatenate([[0], np.cumsum(~valid)])
    idx = np.arange(start, values.shape[0]) + 1
    lo = idx - n
    ok = lo >= 0
    lo = np.maximum(lo, 0)
    return (c[idx] - c[lo]) / n, ok & (bad[idx] - bad[lo] == 0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_window_means_and_motor_ratios(seed):
    rng = np.random.default_rng(seed)
    rows = rng.uniform(1.0, 9.0, (160, 4))
    valid = rng.random(160) > 0.05
    for n, start in ((100, 60), (100, 0), (3, 150)):
        means, ok = window_means(rows, valid, n, start)
        want_means, want_ok = numpy_window_means(rows, valid, n, start)
        assert np.array_equal(means, want_means) and np.array_equal(ok, want_ok)
        want = np.zeros_like(want_means)
        for r in range(4):
            want[:, r] = want_means[:, r] / np.maximum(np.delete(want_means, r, axis=1).max(axis=1), 1e-9)
        want[~want_ok] = 0.0
        assert np.array_equal(motor_ratios(means, ok), want)


def test_drift_rates():
    rng = np.random.default_rng(3)
    t = np.cumsum(np.full(260, 0.01)) + 4.0
    p, v = rng.normal(0, 5, (260, 3)), rng.normal(0, 2, (260, 3))
    rows = np.column_stack([t, p, v])
    n, m, first = 200, 20, 219
    dt = np.diff(t)[:, None]
    integral = np.concatenate([np.zeros((1, 3)), np.cumsum(0.5 * dt * (v[1:] + v[:-1]), axis=0)])
    ends, _ = numpy_window_means(p - integral, np.ones(len(t), bool), m, 0)
    i = np.arange(first, len(t))
    want = (ends[i] - ends[i - n]) / (t[i] - t[i - n])[:, None]
    rate, speed = drift_rates(rows, n, m, first)
    assert np.array_equal(rate, want) and np.array_equal(speed, np.linalg.norm(want, axis=1))


def test_the_gust_filters():
    rng = np.random.default_rng(4)
    count, mass, scale = 90, 1.4, 0.5 * 1.2 * 0.05
    velocity, force = rng.normal(0, 1, (count, 3)), rng.normal(0, 2, (count, 3))
    quat = rng.normal(0, 1, (count, 4))
    force[5, :2] = 0.0  # no drag: no airspeed
    body = np.column_stack([force[:, 0], force[:, 1], np.zeros(count)]) * mass
    q = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    twice = 2.0 * np.cross(q[:, 1:], body)
    drag = (body + q[:, :1] * twice + np.cross(q[:, 1:], twice))[:, :2]
    size = np.hypot(drag[:, 0], drag[:, 1])
    air = np.divide(drag, np.sqrt(scale * size)[:, None], out=np.zeros_like(drag), where=size[:, None] > 0)
    wind = wind_estimates(velocity, quat, force, mass, scale)
    assert np.array_equal(wind, velocity[:, :2] + air)
    fast0, slow0, spread0, before0, samples = np.array([0.3, -0.2]), np.array([0.01, 0.02]), 0.04, 0.035, 760
    fa, sa, pa, low, sigmas, period, warmup = 0.02, 0.0005, 0.0003, 3.0, 3.5, 0.01, 8.0

    def ema(x, a, state):
        return np.column_stack([lfilter([a], [1.0, a - 1.0], x[:, j], zi=[(1.0 - a) * state[j]])[0] for j in range(2)])

    n = samples + np.arange(count)
    fast = ema(wind, fa, fast0)
    raw_slow = ema(fast, sa, slow0)
    slow = raw_slow / (1.0 - (1.0 - sa) ** (n + 1))[:, None]
    deviation = np.linalg.norm(fast - slow, axis=1)
    spread = lfilter([pa], [1.0, pa - 1.0], deviation ** 2, zi=[(1.0 - pa) * spread0])[0]
    before = np.concatenate([[before0], spread[:-1]]) / (1.0 - (1.0 - pa) ** np.maximum(n, 1))
    threshold = np.maximum(low, sigmas * np.sqrt(before))
    ratio = np.where((n + 1) * period >= warmup, deviation / threshold, 0.0)
    got = gust_filters(wind, fast0, slow0, spread0, before0, samples, fa, sa, pa, low, sigmas, period, warmup)
    assert (ratio == 0.0).any() and (ratio > 0.0).any()  # the warm-up ends among these samples
    for g, w in zip(got, (fast, raw_slow, slow, deviation, spread, threshold, ratio)):
        assert np.array_equal(g, w)


def test_the_lowpass_is_scipys_lfilter():
    rng = np.random.default_rng(5)
    for _ in range(200):
        a, x, state = float(rng.uniform(1e-4, 0.5)), rng.normal(0, 5, int(rng.integers(1, 80))), float(rng.normal())
        assert np.array_equal(_lowpass(x, a, state), lfilter([a], [1.0, a - 1.0], x, zi=[(1.0 - a) * state])[0])
