"""The mission's fault monitors: what an autopilot can notice from its own signals.

They read only what a flight controller has: the state estimate (position, velocity, attitude, the
accelerometer's specific force), its own rotor thrust commands, the lidar's scans and the prior map.
Never the injected faults, never the true state. Each returns a `Detection`: the fault it diagnoses,
when, and the evidence as one line.

- `MotorMonitor`: in steady flight the four rotors of a quad-X carry equal thrust (roll, pitch and yaw
  balance force it), so a rotor whose command stays well above every other's is giving less thrust per
  command: its effectiveness is about the others' mean command over its own. With it the monitor
  bounds the thrust left: four rotors at most that effectiveness times their maximum.
- `DriftMonitor`: the position estimate (a GNSS-like fix) and the velocity estimate come from
  separate sensors; the change of position over a window must equal the integral of velocity over it.
  A residual held above `drift_mps` is a position estimate drifting at that rate (an EKF's innovation
  test on the position fix).
- `GustMonitor`: a multirotor's thrust is along its body z, so the accelerometer's body x and y read
  the aerodynamic drag alone; with the airframe's drag area that is the airspeed, and airspeed plus
  ground velocity is the wind. A wind estimate that leaves its slow mean by more than the gusts seen so
  far explain (`gust_sigmas` of its own variation, at least `gust_min_mps`) is a gust burst.
- `lidar_returns`: over level ground every beam aimed within `nadir_cone_deg` of straight down has
  ground within reach at the scan height, so nearly all return (the healthy scanner loses 0.5 % plus a
  few at grazing angles); a scan where fewer than `min_return_fraction` did is a scanner losing beams.
- `ground_offset`: outside a site's landing area the ground is the prior map's terrain; the lidar's
  ground points (placed with the estimated pose) must lie on it. A median offset beyond
  `ground_offset_m` means the ranges, or the altitude estimate, are off; with the estimate consistent
  (`DriftMonitor` quiet) it is the ranges.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sim.faults import kernels


@dataclass(frozen=True)
class MonitorConfig:
    """Thresholds of the monitors (SI units). Chosen so that no scenario of the regression suite
    without faults trips any of them (docs/faults.md gives the margins measured)."""

    sample_period_s: float = 0.01         # the velocity-loop tick the samples come at
    motor_window_s: float = 1.0
    motor_ratio: float = 1.25             # one rotor's mean command over every other's (efficiency < 0.8)
    motor_hold_s: float = 0.5
    go_on_thrust_to_weight: float = 1.4   # what is left must carry this much: else a controlled descent
    drift_window_s: float = 2.0
    drift_end_s: float = 0.2              # each end of the window is the mean of this much
    drift_mps: float = 0.15
    drift_hold_s: float = 0.5
    gust_fast_s: float = 0.5              # time constants of the wind estimate's fast and slow means
    gust_slow_s: float = 20.0
    gust_spread_s: float = 30.0           # ... and of the variation it is judged against
    gust_min_mps: float = 3.0
    gust_sigmas: float = 3.5              # x the rms deviation: 4.9 sigma of a Gaussian gust per axis
    gust_hold_s: float = 0.5
    gust_warmup_s: float = 8.0            # in slow flight this long before a burst can be told from the mean
    gust_passed_fraction: float = 0.5     # passed: back within this share of the threshold ...
    gust_passed_s: float = 2.0            # ... for this long
    gust_ground_speed_mps: float = 1.5    # judged only while slower than this (hover, sweep, descent)
    nadir_cone_deg: float = 45.0
    min_return_fraction: float = 0.8
    low_return_scans: int = 3
    ground_offset_m: float = 0.25
    ground_ring_m: tuple[float, float] = (0.5, 10.0)  # beyond the landing area by the first, out to the second
    ground_window_m: float = 2.0          # points further off the terrain are structures, not ground


@dataclass
class Detection:
    """A fault the mission noticed: `kind` as `sim.faults.kinds` names it (the diagnosis), `t_s` the sim
    time it was noticed, `evidence` one line, `values` the numbers; `response` what the mission did."""

    kind: str
    t_s: float
    evidence: str
    values: dict = field(default_factory=dict)
    response: str = ""


@dataclass(frozen=True)
class Airframe:
    """What the monitors know of the vehicle (its own data sheet)."""

    mass_kg: float
    gravity_mps2: float
    rotor_thrust_max_n: float
    rotors: int
    drag_area_m2: float
    air_density_kgpm3: float

    @property
    def weight_n(self) -> float:
        return self.mass_kg * self.gravity_mps2


class MotorMonitor:
    def __init__(self, config: MonitorConfig, airframe: Airframe) -> None:
        self.c, self.a = config, airframe
        self.n = max(1, round(config.motor_window_s / config.sample_period_s))
        self.hold = max(1, round(config.motor_hold_s / config.sample_period_s))
        self._rows = np.zeros((0, airframe.rotors))  # the last n + 1 thrust commands and whether flying
        self._valid = np.zeros(0)
        self.run = 0
        self.detected: Detection | None = None
        self.largest_ratio = 0.0  # over the flight (docs/faults.md: the margin in healthy runs)

    def add(self, t_s: np.ndarray, thrust_n: np.ndarray, flying) -> Detection | None:
        """New samples; `flying` (per sample, or one for all): off the ground under control. A spun-down,
        idle or touching-down vehicle has no balance to read."""
        if self.detected is not None:
            return None  # (nothing reads the windows once a fault is found)
        valid = np.asarray(flying, float)
        if valid.ndim == 0:
            valid = np.full(thrust_n.shape[0], float(valid))
        # One compiled call for the windows and ratios (kernels.motor_batch): the numbers of window_means,
        # motor_ratios and first_held as they were called one by one, without the dozen array operations
        # between them that a batch of 50 samples twice a second paid for.
        self._rows, self._valid, means, ratio, at, self.run, largest = kernels.motor_batch(
            self._rows, self._valid, np.ascontiguousarray(thrust_n, dtype=np.float64),
            np.ascontiguousarray(valid), self.n + 1, self.n, self.run, self.hold, self.c.motor_ratio)
        if ratio.size:
            self.largest_ratio = max(self.largest_ratio, float(largest))
        if at < 0:
            return None
        motor = int(np.argmax(ratio[at]))
        m = means[at]
        efficiency = float(np.delete(m, motor).mean() / m[motor])
        thrust_left = self.a.rotors * efficiency * self.a.rotor_thrust_max_n
        tw = thrust_left / self.a.weight_n
        go_on = tw >= self.c.go_on_thrust_to_weight
        self.detected = Detection(
            "motor_degraded", float(t_s[at]),
            f"rotor{motor} commanded {ratio[at, motor]:.2f} x the others for {self.c.motor_hold_s:g} s: effectiveness "
            f"about {efficiency:.2f}, thrust-to-weight left {tw:.2f} "
            f"(needs {self.c.go_on_thrust_to_weight:g} to go on)",
            {"motor": motor, "efficiency": efficiency, "thrust_to_weight": tw, "go_on": go_on})
        return self.detected


class DriftMonitor:
    def __init__(self, config: MonitorConfig) -> None:
        self.c = config
        self.n = max(2, round(config.drift_window_s / config.sample_period_s))
        self.m = max(1, round(config.drift_end_s / config.sample_period_s))
        self.hold = max(1, round(config.drift_hold_s / config.sample_period_s))
        self._rows = np.zeros((0, 7))  # the last n + m + 1 samples: t, position, velocity
        self.run = 0
        self.detected: Detection | None = None
        self.largest_mps = 0.0

    def add(self, t_s: np.ndarray, position_m: np.ndarray, velocity_mps: np.ndarray) -> Detection | None:
        if self.detected is not None:
            return None  # (nothing reads the window once a drift is found)
        # The position estimate less the velocity's integral (trapezoids) is constant while the two agree (up
        # to noise): its change over the window, each end a mean, is the drift. One compiled call
        # (kernels.drift_batch: drift_rates and first_held as they were called one by one).
        before = self._rows.shape[0]
        self._rows, rate, speed, judged, at, run, largest, first = kernels.drift_batch(
            self._rows, np.ascontiguousarray(t_s, dtype=np.float64),
            np.ascontiguousarray(position_m, dtype=np.float64), np.ascontiguousarray(velocity_mps, dtype=np.float64),
            self.n + self.m + 1, self.n, self.m, self.run, self.hold, self.c.drift_mps)
        if not judged:
            return None
        self.run = run
        if speed.size:
            self.largest_mps = max(self.largest_mps, float(largest))
        if at < 0:
            return None
        r = rate[at]
        self.detected = Detection(
            "estimate_drift", float(t_s[first + at - before]),
            f"position estimate moves {float(speed[at]):.2f} m/s apart from the velocity's integral "
            f"([{r[0]:.2f}, {r[1]:.2f}, {r[2]:.2f}] m/s over {self.c.drift_window_s:g} s): the position fix drifts",
            {"drift_mps": [float(x) for x in r]})
        return self.detected


class GustMonitor:
    def __init__(self, config: MonitorConfig, airframe: Airframe) -> None:
        self.c, self.a = config, airframe
        dt = config.sample_period_s
        self.fast_a, self.slow_a, self.spread_a = (1.0 - math.exp(-dt / tau) for tau in
                                                   (config.gust_fast_s, config.gust_slow_s, config.gust_spread_s))
        self.fast = self.slow = None  # filter states (2,)
        self.spread = None           # mean square deviation (an average from 0: divided by its weight when read)
        self.samples = 0
        self.hold = max(1, round(config.gust_hold_s / dt))
        self.passed_hold = max(1, round(config.gust_passed_s / dt))
        self.run = 0
        self.burst: Detection | None = None   # the burst in progress
        self.baseline: np.ndarray | None = None  # the slow mean when it began
        self.quiet_run = 0
        self.detections: list[Detection] = []
        self.largest_ratio = 0.0  # deviation over threshold, healthy flight (docs/faults.md)
        self.last_deviation_mps = 0.0

    def wind_estimate(self, velocity_mps: np.ndarray, quat: np.ndarray, force_mps2: np.ndarray) -> np.ndarray:
        """(n, 2) horizontal wind from the accelerometer's body x/y (drag alone) and the ground velocity."""
        return kernels.wind_estimate(np.asarray(velocity_mps, float), np.asarray(quat, float),
                                     np.asarray(force_mps2, float), self.a.mass_kg,
                                     0.5 * self.a.air_density_kgpm3 * self.a.drag_area_m2)

    @property
    def active(self) -> bool:
        return self.burst is not None

    def add(self, t_s: np.ndarray, velocity_mps: np.ndarray, quat: np.ndarray, force_mps2: np.ndarray,
            flying) -> Detection | None:
        """New samples; a burst that starts among them (None otherwise). Only samples of slow flight count
        (hover, sweeps, descents: where the mission's response depends on the wind; and a simulation
        without a wind model has no drag, so there the estimate is the vehicle's own speed): the filters
        wait through the others."""
        slow = np.hypot(velocity_mps[:, 0], velocity_mps[:, 1]) < self.c.gust_ground_speed_mps
        slow &= np.broadcast_to(np.asarray(flying, bool), slow.shape)
        if not slow.any():
            self.run = 0
            return None
        t_s, velocity_mps, quat, force_mps2 = t_s[slow], velocity_mps[slow], quat[slow], force_mps2[slow]
        wind = self.wind_estimate(velocity_mps, quat, force_mps2)
        if self.fast is None:
            self.fast = wind[0].copy()
            self.slow, self.spread, self.spread_before = np.zeros(2), 0.0, 0.0
        n = self.samples + np.arange(len(t_s))  # samples before each
        # The slow mean and the spread are averages started from zero: divided by their weight so far (as
        # Adam's moments are) they are the mean of what was seen, not of zeros and the first samples.
        fast, raw_slow, slow, deviation, spread = kernels.gust_filters(
            wind, self.fast_a, self.slow_a, self.spread_a, self.fast, self.slow, self.spread,
            1.0 - (1.0 - self.slow_a) ** (n + 1))
        self.fast, self.slow, self.spread = fast[-1].copy(), raw_slow[-1].copy(), float(spread[-1])
        # Each sample is judged against the variation before it (a burst must not raise its own bar first).
        weight = 1.0 - (1.0 - self.spread_a) ** np.maximum(n, 1)
        before = np.concatenate([[self.spread_before], spread[:-1]]) / weight
        self.spread_before = float(spread[-1])
        self.samples += len(t_s)
        threshold = np.maximum(self.c.gust_min_mps, self.c.gust_sigmas * np.sqrt(before))
        warm = (n + 1) * self.c.sample_period_s >= self.c.gust_warmup_s
        if self.burst is not None:
            # over when the fast mean is back near the mean the burst left, for a while
            back = kernels.distances(fast, self.baseline) < self.c.gust_passed_fraction * self.burst.values[
                "threshold_mps"]
            at, self.quiet_run = kernels.first_held(back, self.quiet_run, self.passed_hold)
            self.last_deviation_mps = float(np.linalg.norm(fast[-1] - self.baseline))
            if at >= 0:
                self.burst.values["passed_s"] = float(t_s[at])
                self.burst = None
            return None
        ratio = np.where(warm, deviation / threshold, 0.0)
        self.largest_ratio = max(self.largest_ratio, float(ratio.max()))
        at, self.run = kernels.first_held(ratio > 1.0, self.run, self.hold)
        if at < 0:
            return None
        d = fast[at] - slow[at]
        self.baseline = slow[at].copy()
        self.quiet_run = 0
        self.burst = Detection(
            "gust_burst", float(t_s[at]),
            f"wind estimate {float(deviation[at]):.1f} m/s off its mean ([{d[0]:.1f}, {d[1]:.1f}] m/s, threshold "
            f"{float(threshold[at]):.1f} m/s) for {self.c.gust_hold_s:g} s",
            {"gust_mps": [float(d[0]), float(d[1])], "threshold_mps": float(threshold[at])})
        self.detections.append(self.burst)
        return self.burst


def lidar_returns(ranges_m: np.ndarray, beam_angles_rad: np.ndarray, config: MonitorConfig) -> float:
    """Share of the beams aimed within the nadir cone (angle from the fan's centre, which points straight
    down while the vehicle hovers level) that returned."""
    cone = np.abs(beam_angles_rad) <= math.radians(config.nadir_cone_deg)
    return float(np.count_nonzero(~np.isnan(ranges_m[cone]))) / max(1, int(np.count_nonzero(cone)))


def ground_offset(points_m: np.ndarray, site_xy, pad_radius_m: float, terrain,
                  config: MonitorConfig) -> tuple[float, int]:
    """Median height of the lidar's ground points above the prior map's terrain, in the ring around a site's
    landing area (its contents are inside it), and how many points it is of (NaN, 0 when none)."""
    if points_m.shape[0] == 0:
        return math.nan, 0
    r = np.hypot(points_m[:, 0] - site_xy[0], points_m[:, 1] - site_xy[1])
    near, far = config.ground_ring_m
    ring = points_m[(r >= pad_radius_m + near) & (r <= far)]
    if ring.shape[0] == 0:
        return math.nan, 0
    offset = ring[:, 2] - terrain.heights_at(ring[:, :2])
    offset = offset[np.abs(offset) <= config.ground_window_m]
    if offset.shape[0] == 0:
        return math.nan, 0
    return float(np.median(offset)), int(offset.shape[0])


def warm_up_monitors() -> None:
    """Compile (or load) the monitors' kernels for the arrays a mission feeds them (`sim.mission.warmup`)."""
    config = MonitorConfig()
    airframe = Airframe(mass_kg=1.0, gravity_mps2=9.81, rotor_thrust_max_n=5.0, rotors=4, drag_area_m2=0.05,
                        air_density_kgpm3=1.2)
    n = 10
    t = config.sample_period_s * np.arange(1, n + 1)
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    MotorMonitor(config, airframe).add(t, np.full((n, 4), 2.5), True)
    DriftMonitor(config).add(t, np.zeros((n, 3)), np.zeros((n, 3)))
    GustMonitor(config, airframe).add(t, np.zeros((n, 3)), quat, np.zeros((n, 3)), True)
    kernels.distances(np.zeros((n, 2)), np.zeros(2))
