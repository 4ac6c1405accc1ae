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
    assert math.isnan(m.settling_time_s) and not m.settled and m.final_error == pytest.approx(1.0)
    d = m.to_dict()
    assert d["settling_time_s"] is None and d["steady_state_error"] is None and d["settled"] is False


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


def test_loop_figures_of_an_analytic_loop():
    from controller.tuning import loop_figures

    k, tau = 10.0, 0.05  # L = k / (s (tau s + 1)): crossover and phase margin in closed form
    f = np.geomspace(0.1, 100, 400)
    s = 2j * math.pi * f
    L = k / (s * (tau * s + 1)) * np.exp(-0.004 * s)  # a small delay gives a phase crossover
    T = L / (1 + L)
    fig = loop_figures(f, T, L)
    wc = np.sqrt((-1 + np.sqrt(1 + 4 * (k * tau) ** 2)) / (2 * tau**2))
    assert fig.crossover_hz == pytest.approx(wc / (2 * math.pi), rel=0.01)
    pm = 180 - 90 - math.degrees(math.atan(tau * wc)) - math.degrees(0.004 * wc)
    assert fig.phase_margin_deg == pytest.approx(pm, abs=0.5)
    assert np.isfinite(fig.gain_margin_db) and fig.gain_margin_db > 0
    assert fig.bandwidth_hz > fig.crossover_hz * 0.9


def test_search_returns_best_of_history_and_rejects_inert_gains():
    from controller.tuning import TuningError

    specs = load_specs()
    keys = ["controller.position.xy_p", "controller.position.z_p"]

    def cost(g):  # z_p plays no part
        return (g.get("controller.position.xy_p", 2.0) - 3.3) ** 2, {}

    res = search_gains(cost, specs, keys, {"controller.position.xy_p": 2.0, "controller.position.z_p": 1.6}, 25)
    assert res.searched == ("controller.position.xy_p",)
    assert res.best == res.history[res.best_index].gains and res.best["controller.position.z_p"] == 1.6
    assert res.best_cost == min(e.cost for e in res.history) < 0.01 and len(res.history) <= 25
    with pytest.raises(TuningError, match="controller.position.z_p: cost"):
        search_gains(cost, specs, ["controller.position.z_p"], {"controller.position.z_p": 1.6}, 5)
