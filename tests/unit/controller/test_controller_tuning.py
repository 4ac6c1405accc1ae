import math

import numpy as np
import pytest

from controller.gains import load_specs
from controller.tuning import search_gains, step_metrics, tracking_metrics


def test_step_metrics_of_a_known_second_order_response():
    zeta, wn = 0.5, 4.0
    t = np.linspace(0, 10, 100001)
    wd = wn * math.sqrt(1 - zeta**2)
    y = 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t))
    m = step_metrics(t + 1.0, 2.0 + 3.0 * y, 2.0, 5.0, 1.0, altitude_m=np.full_like(t, 2.0))
    assert m.overshoot_pct == pytest.approx(100 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2)), rel=1e-3)
    assert m.settling_time_s == pytest.approx(2.0, abs=0.2)  # ~4 / (zeta wn)
    assert 0.25 < m.rise_time_s < 0.45
    assert m.steady_state_error < 1e-6 and m.max_altitude_loss_m == 0.0


def test_step_metrics_unsettled_and_downward():
    t = np.linspace(0, 2, 201)
    m = step_metrics(t, -0.5 * t, 0.0, -2.0, 0.0)
    assert math.isnan(m.settling_time_s) and m.steady_state_error > 0.9
    assert m.to_dict()["settling_time_s"] is None


def test_tracking_metrics():
    t = np.linspace(0, 1, 11)
    ref = np.zeros((11, 3))
    flown = ref.copy()
    flown[:, 0] = 0.1
    flown[5, 1] = 0.3
    m = tracking_metrics(t, ref, flown)
    assert m.max_error_m == pytest.approx(math.hypot(0.1, 0.3))
    assert m.rms_error_m == pytest.approx(math.sqrt((10 * 0.01 + 0.1) / 11))


def test_search_stays_in_range_and_improves():
    specs = load_specs()
    keys = ["controller.position.xy_p", "controller.velocity.xy_p"]
    target = {"controller.position.xy_p": 1.3, "controller.velocity.xy_p": 7.5}

    def cost(g):
        for k in keys:
            assert specs[k].min <= g[k] <= specs[k].max
        return sum(((g[k] - target[k]) / (specs[k].max - specs[k].min)) ** 2 for k in keys)

    res = search_gains(cost, specs, keys, {"controller.position.xy_p": 2.0, "controller.velocity.xy_p": 6.0}, 60)
    assert res.best_cost < 0.1 * res.start_cost and res.evaluations <= 61
