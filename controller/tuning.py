"""Measuring the controller: step-response and tracking metrics, plots, gain search.

Pure numpy/scipy/matplotlib: the experiments that produce the signals (real
MuJoCo runs) live in `sim/commands/tune.py`; this module scores and draws them.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from controller.gains import GainSpec


@dataclass(frozen=True)
class StepMetrics:
    rise_time_s: float  # 10 % -> 90 % of the step (NaN if never reached)
    overshoot_pct: float  # peak beyond the target, % of the step
    settling_time_s: float  # after the step, last exit from the 2 % band (NaN if never settled)
    steady_state_error: float  # |mean error| over the last 10 % of the window, in the response's unit
    max_altitude_loss_m: float  # largest drop below the initial height (or a given floor) during the window

    def to_dict(self) -> dict[str, float]:
        return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in asdict(self).items()}


def step_metrics(t_s: np.ndarray, response: np.ndarray, initial: float, target: float, step_time_s: float,
                 altitude_m: np.ndarray | None = None, altitude_floor_m: float | None = None,
                 band: float = 0.02) -> StepMetrics:
    t = np.asarray(t_s, dtype=float)
    y = np.asarray(response, dtype=float)
    after = t >= step_time_s
    t, y = t[after] - step_time_s, y[after]
    delta = target - initial
    if abs(delta) < 1e-12 or len(t) < 2:
        raise ValueError("step metrics need a non-zero step and samples after it")
    progress = (y - initial) / delta
    rise = _first_time(t, progress >= 0.1), _first_time(t, progress >= 0.9)
    rise_time = rise[1] - rise[0]
    overshoot = max(0.0, float(progress.max()) - 1.0) * 100.0
    outside = np.nonzero(np.abs(progress - 1.0) > band)[0]
    if len(outside) == 0:
        settling = 0.0
    elif outside[-1] == len(t) - 1:
        settling = float("nan")
    else:
        settling = float(t[outside[-1] + 1])
    tail = y[int(0.9 * len(y)):]
    sse = abs(float(np.mean(tail)) - target)
    loss = 0.0
    if altitude_m is not None:
        z = np.asarray(altitude_m, dtype=float)[after]
        floor = float(z[0]) if altitude_floor_m is None else altitude_floor_m
        loss = max(0.0, floor - float(z.min()))
    return StepMetrics(float(rise_time), overshoot, settling, sse, loss)


@dataclass(frozen=True)
class TrackingMetrics:
    rms_error_m: float
    max_error_m: float
    duration_s: float

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def tracking_metrics(t_s: np.ndarray, reference_m: np.ndarray, flown_m: np.ndarray) -> TrackingMetrics:
    err = np.linalg.norm(np.asarray(flown_m) - np.asarray(reference_m), axis=1)
    return TrackingMetrics(float(np.sqrt(np.mean(err**2))), float(err.max()), float(t_s[-1] - t_s[0]))


def _first_time(t: np.ndarray, mask: np.ndarray) -> float:
    idx = np.nonzero(mask)[0]
    return float(t[idx[0]]) if len(idx) else float("nan")


def _save(fig, path_png) -> None:
    """Save a figure, making its folder as `landsite run --out` does."""
    Path(path_png).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path_png, dpi=110)


def plot_step(path_png: str, t_s, setpoint, response, label: str, unit: str, metrics: StepMetrics,
              altitude_m=None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = 2 if altitude_m is not None else 1
    fig, axes = plt.subplots(rows, 1, figsize=(8, 3.2 * rows), sharex=True, squeeze=False)
    ax = axes[0, 0]
    ax.plot(t_s, setpoint, "k--", lw=1.2, label="setpoint")
    ax.plot(t_s, response, "C0", lw=1.6, label="response")
    ax.set_ylabel(f"{label} [{unit}]")
    ax.set_title(
        f"rise {metrics.rise_time_s:.3f} s, overshoot {metrics.overshoot_pct:.1f} %, "
        f"2% settling {metrics.settling_time_s:.2f} s, ss error {metrics.steady_state_error:.2g}"
    )
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    if altitude_m is not None:
        ax2 = axes[1, 0]
        ax2.plot(t_s, altitude_m, "C2")
        ax2.set_ylabel("altitude [m]")
        ax2.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("time [s]")
    fig.tight_layout()
    _save(fig, path_png)
    plt.close(fig)


def plot_track(path_png: str, reference_m, flown_m, metrics: TrackingMetrics, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ref, flown = np.asarray(reference_m), np.asarray(flown_m)
    err = np.linalg.norm(flown - ref, axis=1)
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.5), gridspec_kw={"width_ratios": [3, 2]})
    ax.plot(ref[:, 0], ref[:, 1], "k--", lw=1.2, label="reference")
    ax.plot(flown[:, 0], flown[:, 1], "C0", lw=1.4, label="flown")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(f"{title}: RMS {metrics.rms_error_m:.4f} m, max {metrics.max_error_m:.4f} m")
    ax2.plot(np.linspace(0, metrics.duration_s, len(err)), err * 100, "C3")
    ax2.set_xlabel("time [s]")
    ax2.set_ylabel("tracking error [cm]")
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    _save(fig, path_png)
    plt.close(fig)


@dataclass(frozen=True)
class SearchResult:
    start: dict[str, float]
    best: dict[str, float]
    start_cost: float
    best_cost: float
    evaluations: int


def search_gains(cost: Callable[[dict[str, float]], float], specs: Mapping[str, GainSpec],
                 keys: Sequence[str], start: Mapping[str, float], max_evaluations: int = 40) -> SearchResult:
    """Minimise `cost(gains)` over `keys` within their declared ranges.

    Nelder-Mead (scipy.optimize, bounded) in coordinates normalised to each
    gain's range, so one simplex step means the same fraction of every range.
    """
    from scipy.optimize import minimize

    lo = np.array([specs[k].min for k in keys])
    hi = np.array([specs[k].max for k in keys])
    x0 = (np.array([start[k] for k in keys]) - lo) / (hi - lo)
    evaluations = 0
    cache: dict[tuple, float] = {}

    def to_gains(x: np.ndarray) -> dict[str, float]:
        values = lo + np.clip(x, 0.0, 1.0) * (hi - lo)
        return {k: float(v) for k, v in zip(keys, values)}

    def f(x: np.ndarray) -> float:
        nonlocal evaluations
        key = tuple(np.round(x, 6))
        if key not in cache:
            evaluations += 1
            value = cost(to_gains(x))
            cache[key] = value if np.isfinite(value) else 1e9
        return cache[key]

    start_cost = f(x0)
    simplex = [x0] + [np.clip(x0 + 0.08 * np.eye(len(keys))[i] * np.where(x0 < 0.9, 1, -1), 0, 1) for i in range(len(keys))]
    res = minimize(f, x0, method="Nelder-Mead", bounds=list(zip(np.zeros(len(keys)), np.ones(len(keys)))),
                   options={"maxfev": max_evaluations, "initial_simplex": np.array(simplex), "xatol": 1e-3, "fatol": 1e-4})
    best_x = res.x if res.fun <= start_cost else x0
    return SearchResult(to_gains(x0), to_gains(best_x), start_cost, min(float(res.fun), start_cost), evaluations)
