"""Measuring the controller: step, tracking and frequency-response metrics, feasibility, plots, gain search.

Pure numpy/scipy/matplotlib, no MuJoCo: the experiments that produce the
signals (real MuJoCo closed-loop runs) live in `sim/experiments/tuning.py`; this module
scores, checks and draws them, and searches gains over any cost callback.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from controller.gains import GainSpec


class TuningError(ValueError):
    """A tuning request that cannot be answered (no gain acts on the objective, a bad budget)."""

    input_error = True


# --- step responses -------------------------------------------------------------
@dataclass(frozen=True)
class StepMetrics:
    rise_time_s: float  # 10 % -> 90 % of the step (NaN if 90 % never reached)
    overshoot_pct: float  # peak beyond the target, % of the step
    settling_time_s: float  # last exit from the 2 % band (NaN unless settled)
    steady_state_error: float  # |mean error| over the last 10 % of the window (NaN unless settled)
    max_altitude_loss_m: float  # largest drop below the initial height (or a given floor), >= 0
    settled: bool = True  # inside the 2 % band over the whole last 10 % of the window
    window_s: float = float("nan")  # measured time after the step
    final_error: float = float("nan")  # response - target at the end of the window, in the response's unit
    max_altitude_change_m: float = 0.0  # signed largest excursion: + above the initial height (ceiling), - below
    max_altitude_rise_m: float = 0.0  # largest rise above the initial height (or a given ceiling), >= 0

    def to_dict(self) -> dict[str, float | bool | None]:
        return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in asdict(self).items()}


def step_metrics(t_s: np.ndarray, response: np.ndarray, initial: float, target: float, step_time_s: float,
                 altitude_m: np.ndarray | None = None, altitude_floor_m: float | None = None,
                 band: float = 0.02, altitude_ceiling_m: float | None = None,
                 tail_fraction: float = 0.1) -> StepMetrics:
    """Rise, overshoot, settling and steady state of one step; `settled` only if the response stays in
    the band over the whole tail used for the steady-state error (a response that enters the band at the
    last sample, or still oscillates, has no steady state to report)."""
    t = np.asarray(t_s, dtype=float)
    y = np.asarray(response, dtype=float)
    after = t >= step_time_s
    t, y = t[after] - step_time_s, y[after]
    delta = target - initial
    if abs(delta) < 1e-12 or len(t) < 2:
        raise ValueError("step metrics need a non-zero step and samples after it")
    window = float(t[-1])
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
    tail_start = (1.0 - tail_fraction) * window
    settled = bool(np.isfinite(settling) and settling <= tail_start)
    tail = y[t >= tail_start]
    sse = abs(float(np.mean(tail)) - target) if settled else float("nan")
    loss = rise_m = 0.0
    if altitude_m is not None:
        z = np.asarray(altitude_m, dtype=float)[after]
        floor = float(z[0]) if altitude_floor_m is None else altitude_floor_m
        ceiling = float(z[0]) if altitude_ceiling_m is None else altitude_ceiling_m
        loss = max(0.0, floor - float(z.min()))
        rise_m = max(0.0, float(z.max()) - ceiling)
    change = rise_m if rise_m >= loss else -loss
    return StepMetrics(float(rise_time), overshoot, settling if settled else float("nan"), sse, loss,
                       settled, window, float(y[-1] - target), change, rise_m)


def step_cost(m: StepMetrics, amplitude: float) -> float:
    """`tune auto`'s objective for a step: settling time + 0.1 rise + 0.2 per % overshoot above 5 %.

    An unsettled response scores twice the window plus the window times its final error as a fraction of
    the step, so the search still sees a slope towards settling instead of a flat plateau.
    """
    w = m.window_s
    rise = m.rise_time_s if math.isfinite(m.rise_time_s) else w
    base = 0.1 * rise + 0.2 * max(0.0, m.overshoot_pct - 5.0)
    if m.settled:
        return m.settling_time_s + base
    return 2.0 * w + w * min(10.0, abs(m.final_error) / abs(amplitude)) + base


# The window is this many times the sum of the time constants the step passes through, within these
# bounds: long enough for a well-tuned loop to settle several times over, short enough to keep a search quick.
WINDOW_TIME_CONSTANTS = 8.0
WINDOW_MIN_S, WINDOW_MAX_S = 0.25, 30.0


def loop_time_constants_s(loop: str, axis: str, gains: Mapping[str, float], motor_time_constant_s: float) -> float:
    """Sum of 1/P of every loop a step of `loop`/`axis` goes through, plus the motor lag.

    A P gain of zero gives infinity (the loop cannot answer; the window then hits its cap).
    """
    def inv(key: str) -> float:
        p = gains[f"controller.{key}"]
        return 1.0 / p if p > 0 else math.inf

    def rate(a: str) -> float:
        return inv(f"rate.{a}_p") + motor_time_constant_s

    def attitude(a: str) -> float:
        return inv(f"attitude.{a}_p") + rate(a)

    if loop == "rate":
        return rate(axis)
    if axis == "yaw":  # attitude or position yaw: the same raw yaw step through the cascade
        return attitude("yaw")
    if loop == "attitude":
        return attitude(axis)
    vel = inv("velocity.z_p") + motor_time_constant_s if axis == "z" else inv("velocity.xy_p") + attitude("roll")
    if loop == "velocity":
        return vel
    return (inv("position.z_p") if axis == "z" else inv("position.xy_p")) + vel


def step_window_s(loop: str, axis: str, gains: Mapping[str, float], motor_time_constant_s: float) -> float:
    tau = loop_time_constants_s(loop, axis, gains, motor_time_constant_s)
    return float(min(WINDOW_MAX_S, max(WINDOW_MIN_S, WINDOW_TIME_CONSTANTS * tau)))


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


# --- feasibility of a path ------------------------------------------------------
@dataclass(frozen=True)
class FlightLimits:
    """What the vehicle and the gains allow, from gains.toml and the airframe."""

    xy_speed_mps: float  # controller.position.xy_vel_max_mps
    climb_speed_mps: float  # controller.position.z_vel_max_up_mps
    descent_speed_mps: float  # controller.position.z_vel_max_down_mps
    tilt_max_deg: float  # controller.velocity.tilt_max_deg
    thrust_accel_max_mps2: float  # collective limit / mass (controller.velocity.thrust_max_fraction x rotors)
    gravity_mps2: float = 9.81


@dataclass(frozen=True)
class PathDemand:
    """The most a reference asks of the vehicle over its samples."""

    horizontal_speed_mps: float
    climb_speed_mps: float
    descent_speed_mps: float
    horizontal_accel_mps2: float
    tilt_deg: float  # tilt of the thrust vector m (a + g) that the feed-forward acceleration needs
    thrust_accel_mps2: float  # |a + g|: collective thrust per mass

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


@dataclass(frozen=True)
class Finding:
    what: str
    asked: float
    limit: float
    unit: str
    limit_key: str
    feasible: bool  # False: the limit is exceeded; True: within it but with little left for feedback

    def message(self) -> str:
        verdict = "exceeds" if not self.feasible else "is close to"
        return (f"{self.what} {self.asked:.3g} {self.unit} {verdict} the limit {self.limit:.3g} {self.unit} "
                f"({self.limit_key})")

    def to_dict(self) -> dict:
        return {**asdict(self), "message": self.message()}


def path_demand(velocity_mps: np.ndarray, acceleration_mps2: np.ndarray, gravity_mps2: float = 9.81) -> PathDemand:
    v = np.asarray(velocity_mps, dtype=float).reshape(-1, 3)
    a = np.asarray(acceleration_mps2, dtype=float).reshape(-1, 3)
    a_xy = np.linalg.norm(a[:, :2], axis=1)
    vertical = gravity_mps2 + a[:, 2]
    tilt = np.degrees(np.arctan2(a_xy, vertical))
    return PathDemand(float(np.linalg.norm(v[:, :2], axis=1).max()), float(max(0.0, v[:, 2].max())),
                      float(max(0.0, -v[:, 2].min())), float(a_xy.max()), float(tilt.max()),
                      float(np.hypot(a_xy, vertical).max()))


# Above this fraction of a limit the feed-forward alone uses nearly all of it: the feedback has little left.
FEASIBILITY_MARGIN = 0.85


def check_feasibility(demand: PathDemand, limits: FlightLimits, margin: float = FEASIBILITY_MARGIN) -> tuple[Finding, ...]:
    """Every demand above `margin` x its limit, as a Finding (infeasible above the limit itself)."""
    rows = (
        ("horizontal speed", demand.horizontal_speed_mps, limits.xy_speed_mps, "m/s", "controller.position.xy_vel_max_mps"),
        ("climb speed", demand.climb_speed_mps, limits.climb_speed_mps, "m/s", "controller.position.z_vel_max_up_mps"),
        ("descent speed", demand.descent_speed_mps, limits.descent_speed_mps, "m/s",
         "controller.position.z_vel_max_down_mps"),
        ("tilt for the path's acceleration", demand.tilt_deg, limits.tilt_max_deg, "deg", "controller.velocity.tilt_max_deg"),
        ("collective thrust per mass", demand.thrust_accel_mps2, limits.thrust_accel_max_mps2, "m/s^2",
         "controller.velocity.thrust_max_fraction"),
    )
    return tuple(Finding(what, asked, limit, unit, key, asked <= limit)
                 for what, asked, limit, unit, key in rows if asked > margin * limit)


# --- frequency response ---------------------------------------------------------
def sweep_frequencies_hz(f_min_hz: float, f_max_hz: float, count: int, period_s: float) -> np.ndarray:
    """About `count` log-spaced lines, each a whole number of cycles per `period_s` (so one period of the
    multisine holds every line exactly and the DFT has no leakage)."""
    base = 1.0 / period_s
    k = np.unique(np.maximum(1, np.round(np.geomspace(f_min_hz, f_max_hz, count) / base).astype(int)))
    return k * base


@dataclass(frozen=True)
class Multisine:
    """Sum of cosines at `frequencies_hz` with Schroeder phases (low crest factor), peak `amplitude`.

    Callable at any time (scalar or array), so loops that sample it at their own ticks see the same signal.
    """

    frequencies_hz: np.ndarray
    phases_rad: np.ndarray
    scale: float  # amplitude / peak of the unit sum over one period

    @classmethod
    def build(cls, frequencies_hz: np.ndarray, amplitude: float, period_s: float, samples: int = 20000) -> "Multisine":
        f = np.asarray(frequencies_hz, dtype=float)
        n = len(f)
        phases = -math.pi * np.arange(n) * (np.arange(n) + 1) / n
        unit = cls(f, phases, 1.0)
        peak = float(np.abs(unit(np.linspace(0.0, period_s, samples, endpoint=False))).max())
        return cls(f, phases, amplitude / peak)

    def __call__(self, t_s):
        t = np.asarray(t_s, dtype=float)
        arg = 2 * math.pi * np.multiply.outer(t, self.frequencies_hz) + self.phases_rad
        return self.scale * np.cos(arg).sum(axis=-1)


def line_spectrum(t_s: np.ndarray, x: np.ndarray, frequencies_hz: np.ndarray) -> np.ndarray:
    """Complex amplitude of `x` at each frequency (a DFT at exactly those lines; t must span whole periods)."""
    t = np.asarray(t_s, dtype=float)
    x = np.asarray(x, dtype=float) - np.mean(x)
    return np.array([2.0 * np.mean(x * np.exp(-2j * math.pi * f * t)) for f in frequencies_hz])


@dataclass(frozen=True)
class LoopFigures:
    bandwidth_hz: float  # closed loop: first frequency where |T| falls below -3 dB (NaN: not within the sweep)
    peak_gain_db: float  # closed loop: largest |T| (resonance)
    crossover_hz: float  # open loop: |L| = 1 (NaN if not crossed within the sweep)
    phase_margin_deg: float  # 180 + arg L at the crossover
    phase_crossover_hz: float  # open loop: first frequency above the crossover where arg L = -180 (NaN if none)
    gain_margin_db: float  # -20 log10 |L| there (NaN: no phase crossover within the sweep)

    def to_dict(self) -> dict[str, float | None]:
        return {k: (None if not np.isfinite(v) else float(v)) for k, v in asdict(self).items()}


def _crossing(f: np.ndarray, y: np.ndarray, level: float, start: int = 0, falling: bool = True) -> float:
    """First log-frequency-interpolated crossing of `level` by y (from above if falling) at index >= start."""
    for i in range(max(start, 0), len(f) - 1):
        a, b = y[i] - level, y[i + 1] - level
        if (a >= 0 > b) if falling else (a <= 0 < b):
            w = a / (a - b)
            return float(np.exp(np.log(f[i]) + w * (np.log(f[i + 1]) - np.log(f[i]))))
    return float("nan")


def _interp_log(f: np.ndarray, y: np.ndarray, at: float) -> float:
    return float(np.interp(np.log(at), np.log(f), y))


def open_loop_phase_deg(open_loop: np.ndarray) -> np.ndarray:
    """Unwrapped phase of L, shifted so that its lowest-frequency value lies in (-360, 0]."""
    ph = np.degrees(np.unwrap(np.angle(open_loop)))
    return ph - 360.0 * np.ceil(ph[0] / 360.0)


def loop_figures(frequencies_hz: np.ndarray, closed_loop: np.ndarray, open_loop: np.ndarray) -> LoopFigures:
    f = np.asarray(frequencies_hz, dtype=float)
    t_db = 20 * np.log10(np.abs(closed_loop))
    bandwidth = _crossing(f, t_db, -3.0103)
    l_db = 20 * np.log10(np.abs(open_loop))
    phase = open_loop_phase_deg(open_loop)
    crossover = _crossing(f, l_db, 0.0)
    pm = 180.0 + _interp_log(f, phase, crossover) if np.isfinite(crossover) else float("nan")
    start = int(np.searchsorted(f, crossover)) - 1 if np.isfinite(crossover) else 0
    phase_cross = float("nan")
    for level in (-180.0, -540.0):
        c = _crossing(f, phase, level, start)
        if np.isfinite(c) and (not np.isfinite(phase_cross) or c < phase_cross):
            phase_cross = c
    gm = -_interp_log(f, l_db, phase_cross) if np.isfinite(phase_cross) else float("nan")
    return LoopFigures(bandwidth, float(t_db.max()), crossover, pm, phase_cross, gm)


# --- gain search ----------------------------------------------------------------
@dataclass(frozen=True)
class Evaluation:
    gains: dict[str, float]  # the searched gains of this simulation
    cost: float
    metrics: dict = field(default_factory=dict)
    phase: str = "local"  # start | probe | local | global | restart


@dataclass(frozen=True)
class Sensitivity:
    """The one-gain probe that opens the search: does this gain act on the objective at all?"""

    key: str
    start_value: float
    probe_value: float
    start_cost: float
    probe_cost: float
    active: bool

    def message(self) -> str:
        return (f"{self.key}: cost {self.start_cost:.6g} at {self.start_value:.4g} and {self.probe_cost:.6g} at "
                f"{self.probe_value:.4g}")


@dataclass(frozen=True)
class SearchResult:
    start: dict[str, float]
    best: dict[str, float]
    start_cost: float
    best_cost: float
    evaluations: int
    history: tuple[Evaluation, ...] = ()
    best_index: int = 0  # into history (0-based); the best evaluation ever made, never a later worse one
    sensitivity: tuple[Sensitivity, ...] = ()
    searched: tuple[str, ...] = ()  # the keys whose probe changed the cost
    restarts: int = 0  # global restarts after the local search stalled


# Relative cost change below which a probed gain counts as not acting on the objective (the simulation is
# deterministic: a gain that does not enter the loop gives the same cost to the last digits).
INSENSITIVE_REL = 1e-6
PROBE_STEP = 0.08  # of each gain's declared range, also the size of the first simplex


class _BudgetSpent(Exception):
    pass


def search_gains(cost: Callable[[dict[str, float]], float | tuple[float, Mapping]], specs: Mapping[str, GainSpec],
                 keys: Sequence[str], start: Mapping[str, float], max_evaluations: int = 40,
                 seed: int = 0) -> SearchResult:
    """Minimise `cost(gains)` over `keys` within their declared ranges, in at most `max_evaluations` calls.

    Coordinates are normalised to each gain's range, so one step means the same fraction of every range.
    1. The start and one probe per gain (+8 % of its range, or - near the top): a gain whose probe does not
       change the cost is left out (`sensitivity`); if none acts, `TuningError` with the numbers.
    2. Bounded Nelder-Mead (scipy.optimize) from the start, its first simplex made of the probes.
    3. While budget remains after it stalls: Sobol points (scipy.stats.qmc) over the box, and another
       Nelder-Mead from the best of them, so a local minimum next to the start is not the last word.
    `cost` may return a float or (float, metrics); non-finite costs count as 1e9.
    """
    from scipy.optimize import minimize
    from scipy.stats import qmc

    keys = tuple(keys)
    n = len(keys)
    if n == 0:
        raise TuningError("no gains to search")
    if max_evaluations < n + 2:
        raise TuningError(f"--evaluations must be at least {n + 2} for {n} gains (the start, one probe per gain "
                          f"and one search step), got {max_evaluations}")
    lo = np.array([specs[k].min for k in keys])
    hi = np.array([specs[k].max for k in keys])
    span = np.where(hi > lo, hi - lo, 1.0)
    x0 = np.clip((np.array([start[k] for k in keys]) - lo) / span, 0.0, 1.0)
    history: list[Evaluation] = []
    cache: dict[tuple, float] = {}

    def to_gains(x: np.ndarray) -> dict[str, float]:
        values = lo + np.clip(x, 0.0, 1.0) * (hi - lo)
        return {k: float(v) for k, v in zip(keys, values)}

    def evaluate(x: np.ndarray, phase: str) -> float:
        x = np.clip(x, 0.0, 1.0)
        tag = tuple(np.round(x, 6))
        if tag in cache:
            return cache[tag]
        if len(history) >= max_evaluations:
            raise _BudgetSpent
        gains = to_gains(x)
        out = cost(gains)
        value, metrics = (out[0], dict(out[1])) if isinstance(out, tuple) else (out, {})
        value = float(value) if np.isfinite(value) else 1e9
        history.append(Evaluation(gains, value, metrics, phase))
        cache[tag] = value
        return value

    c0 = evaluate(x0, "start")
    probes, sensitivity = [], []
    for i, k in enumerate(keys):
        x = x0.copy()
        x[i] = np.clip(x0[i] + (PROBE_STEP if x0[i] < 1.0 - PROBE_STEP else -PROBE_STEP), 0.0, 1.0)
        c = evaluate(x, "probe")
        probes.append(x)
        active = abs(c - c0) > INSENSITIVE_REL * max(1.0, abs(c0))
        sensitivity.append(Sensitivity(k, float(to_gains(x0)[k]), float(to_gains(x)[k]), c0, c, active))
    active = [i for i, s in enumerate(sensitivity) if s.active]
    if not active:
        raise TuningError("no searched gain changes the cost: " + "; ".join(s.message() for s in sensitivity))

    def sub(z: np.ndarray) -> np.ndarray:
        x = x0.copy()
        x[active] = z
        return x

    restarts = 0
    try:
        simplex = np.array([x0[active]] + [probes[i][active] for i in active])
        _nelder_mead(minimize, lambda z: evaluate(sub(z), "local"), x0[active], simplex, max_evaluations)
        sobol = qmc.Sobol(len(active), scramble=True, seed=seed)
        while max_evaluations - len(history) >= len(active) + 2:
            restarts += 1
            points = sobol.random(max(4, 2 * len(active)))
            scores = [evaluate(sub(p), "global") for p in points]
            z = points[int(np.argmin(scores))]
            simplex = np.array([z] + [np.clip(z + PROBE_STEP * e * np.where(z < 0.5, 1, -1), 0, 1)
                                      for e in np.eye(len(active))])
            _nelder_mead(minimize, lambda z: evaluate(sub(z), "restart"), z, simplex, max_evaluations)
    except _BudgetSpent:
        pass
    best_index = int(np.argmin([e.cost for e in history]))
    best = history[best_index]
    return SearchResult(to_gains(x0), dict(best.gains), c0, best.cost, len(history), tuple(history), best_index,
                        tuple(sensitivity), tuple(keys[i] for i in active), restarts)


def _nelder_mead(minimize, f, z0: np.ndarray, simplex: np.ndarray, budget: int) -> None:
    # maxfev counts cached calls too: generous, the budget of real simulations is enforced by `evaluate`.
    minimize(f, z0, method="Nelder-Mead", bounds=[(0.0, 1.0)] * len(z0),
             options={"maxfev": 4 * budget, "initial_simplex": simplex, "xatol": 1e-3, "fatol": 1e-4})


# --- text and plots -------------------------------------------------------------
def describe_step(m: StepMetrics, unit: str) -> str:
    """One line a person reads: an unsettled response says so instead of printing a settling time."""
    rise = f"rise {m.rise_time_s:.3f} s" if math.isfinite(m.rise_time_s) else "never reaches 90 %"
    if m.settled:
        tail = f"2% settling {m.settling_time_s:.3f} s, ss error {m.steady_state_error:.3g} {unit}"
    else:
        tail = f"not settled in {m.window_s:.2f} s (final error {m.final_error:+.3g} {unit})"
    return f"{rise}, overshoot {m.overshoot_pct:.1f} %, {tail}"


@dataclass(frozen=True)
class StepTrace:
    """One step response to draw (a gain set's run)."""

    label: str
    t_s: np.ndarray
    setpoint: np.ndarray
    response: np.ndarray
    altitude_m: np.ndarray | None
    metrics: StepMetrics


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path_png) -> None:
    """Save a figure, making its folder as `landsite run --out` does."""
    Path(path_png).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path_png, dpi=110)


def _draw_steps(axes, traces: Sequence[StepTrace], label: str, unit: str) -> None:
    ax = axes[0]
    ax.plot(traces[0].t_s, traces[0].setpoint, "k--", lw=1.2, label="setpoint")
    for i, tr in enumerate(traces):
        name = f"{tr.label}: {describe_step(tr.metrics, unit)}" if len(traces) > 1 else "response"
        ax.plot(tr.t_s, tr.response, f"C{i}", lw=1.6, label=name)
        if not tr.metrics.settled:
            ax.annotate("not settled", (tr.t_s[-1], tr.response[-1]), color=f"C{i}", ha="right", va="bottom",
                        fontsize=8)
    ax.set_ylabel(f"{label} [{unit}]")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=7 if len(traces) > 1 else 9)
    if len(axes) > 1:
        for i, tr in enumerate(traces):
            if tr.altitude_m is not None:
                axes[1].plot(tr.t_s, tr.altitude_m, f"C{i}", label=tr.label)
        axes[1].set_ylabel("altitude [m]")
        axes[1].grid(alpha=0.3)


def plot_steps(path_png: str, traces: Sequence[StepTrace], label: str, unit: str, title: str | None = None) -> None:
    """Step responses of one or several gain sets on common axes (response, and altitude below)."""
    plt = _pyplot()
    rows = 2 if any(tr.altitude_m is not None for tr in traces) else 1
    fig, axes = plt.subplots(rows, 1, figsize=(9, 3.4 * rows), sharex=True, squeeze=False)
    axes = axes[:, 0]
    _draw_steps(axes, traces, label, unit)
    axes[0].set_title(title or (describe_step(traces[0].metrics, unit) if len(traces) == 1 else label), fontsize=9)
    axes[-1].set_xlabel("time [s]")
    fig.tight_layout()
    _save(fig, path_png)
    plt.close(fig)


def plot_step(path_png: str, t_s, setpoint, response, label: str, unit: str, metrics: StepMetrics,
              altitude_m=None) -> None:
    plot_steps(path_png, [StepTrace("response", np.asarray(t_s), np.asarray(setpoint), np.asarray(response),
                                    None if altitude_m is None else np.asarray(altitude_m), metrics)], label, unit)


def _draw_history(ax, history: Sequence[Evaluation], best_index: int) -> None:
    costs = np.array([e.cost for e in history])
    shown = np.minimum(costs, 10 * np.min(costs) + 1.0)  # keep a 1e9 failure from flattening the plot
    phases = [e.phase for e in history]
    for i, phase in enumerate(dict.fromkeys(phases)):
        idx = [j for j, p in enumerate(phases) if p == phase]
        ax.plot(np.array(idx) + 1, shown[idx], "o", ms=4, color=f"C{i}", label=phase)
    ax.plot(np.arange(1, len(costs) + 1), np.minimum.accumulate(costs), "k-", lw=1.2, label="best so far")
    ax.plot(best_index + 1, costs[best_index], "r*", ms=12, label=f"best: eval {best_index + 1}")
    ax.set_xlabel("evaluation")
    ax.set_ylabel("cost")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)


def plot_search_steps(path_png: str, before: StepTrace, after: StepTrace, label: str, unit: str,
                      history: Sequence[Evaluation], best_index: int, title: str) -> None:
    """`tune auto --plot` for a step objective: responses before/after, altitude, and the cost history."""
    plt = _pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(9, 10), gridspec_kw={"height_ratios": [3, 1.5, 2.5]})
    _draw_steps(axes[:2], [before, after], label, unit)
    axes[1].set_xlabel("time [s]")
    axes[0].set_title(title, fontsize=9)
    _draw_history(axes[2], history, best_index)
    fig.tight_layout()
    _save(fig, path_png)
    plt.close(fig)


def plot_search_track(path_png: str, reference_m, flown_before_m, flown_after_m, history: Sequence[Evaluation],
                      best_index: int, title: str) -> None:
    """`tune auto --loop track --plot`: the flown path before/after and the cost history."""
    plt = _pyplot()
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(12, 4.8))
    ref = np.asarray(reference_m)
    ax.plot(ref[:, 0], ref[:, 1], "k--", lw=1.2, label="reference")
    ax.plot(np.asarray(flown_before_m)[:, 0], np.asarray(flown_before_m)[:, 1], "C0", lw=1.2, label="before")
    ax.plot(np.asarray(flown_after_m)[:, 0], np.asarray(flown_after_m)[:, 1], "C1", lw=1.2, label="after")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(title, fontsize=9)
    _draw_history(ax2, history, best_index)
    fig.tight_layout()
    _save(fig, path_png)
    plt.close(fig)


def plot_track(path_png: str, reference_m, flown_m, metrics: TrackingMetrics, title: str) -> None:
    plt = _pyplot()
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


def plot_bode(path_png: str, frequencies_hz, closed_loop, open_loop, figures: LoopFigures, title: str) -> None:
    """Bode magnitude and phase of the closed loop T and the open loop L, with bandwidth and margins marked."""
    plt = _pyplot()
    f = np.asarray(frequencies_hz)
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    ax.semilogx(f, 20 * np.log10(np.abs(closed_loop)), "C0o-", ms=3, label="closed loop T (setpoint -> output)")
    ax.semilogx(f, 20 * np.log10(np.abs(open_loop)), "C1s-", ms=3, label="open loop L (at the plant input)")
    ax.axhline(-3.0103, color="C0", ls=":", lw=1)
    ax.axhline(0.0, color="k", lw=0.8)
    fig_d = figures.to_dict()
    if fig_d["bandwidth_hz"]:
        ax.axvline(figures.bandwidth_hz, color="C0", ls="--", lw=1)
    if fig_d["crossover_hz"]:
        ax.axvline(figures.crossover_hz, color="C1", ls="--", lw=1)
    ax.set_ylabel("gain [dB]")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)

    def fmt(v, unit):
        return "n/a (outside the sweep)" if v is None else f"{v:.3g} {unit}"

    ax.set_title(f"{title}\nbandwidth {fmt(fig_d['bandwidth_hz'], 'Hz')}, phase margin "
                 f"{fmt(fig_d['phase_margin_deg'], 'deg')} at {fmt(fig_d['crossover_hz'], 'Hz')}, gain margin "
                 f"{fmt(fig_d['gain_margin_db'], 'dB')}", fontsize=9)
    ax2.semilogx(f, np.degrees(np.unwrap(np.angle(closed_loop))), "C0o-", ms=3, label="T")
    ax2.semilogx(f, open_loop_phase_deg(open_loop), "C1s-", ms=3, label="L")
    ax2.axhline(-180.0, color="k", lw=0.8)
    ax2.set_ylabel("phase [deg]")
    ax2.set_xlabel("frequency [Hz]")
    ax2.grid(alpha=0.3, which="both")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    _save(fig, path_png)
    plt.close(fig)
