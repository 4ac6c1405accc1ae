"""The mission's side of faults: feeding the monitors (`sim.faults.detect`), deciding what to do about
what they notice, and the summary's `faults` report.

The monitors always run, fault or not, on the signals of every control tick (the compiled loop's rows
and Python's ticks, in tick order) and on every lidar scan. What the mission does (docs/faults.md):

- a rotor giving less thrust: with thrust left to go on (`MonitorConfig.go_on_thrust_to_weight`) it
  returns to base, or goes on with a landing under way; without, a controlled descent where it is
  (`emergency_landed`);
- a drifting position estimate: it cannot navigate, so a controlled descent where it is;
- a gust burst during a descent: the descent stops and the vehicle holds until the burst has passed,
  then descends again; in any other phase it flies on (the cascade rejects it; the safety monitors
  still watch);
- a lidar losing beams, or ranges inconsistent with the prior map's ground: the site cannot be sensed,
  so it is undecidable, swept once more like any undecidable site, and then bad (the policy branches on
  bad).

`FaultResponse` is raised inside the control loop (from the mission's per-tick work) when the mission
must stop what it is doing; the executive catches it where it can act.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from sim.faults.detect import (Airframe, Detection, DriftMonitor, GustMonitor, MonitorConfig, MotorMonitor,
                               ground_offset, lidar_returns)
from sim.physics.stepping import ROW_COLUMNS, ROW_FIELDS, ROW_SIZE, field_columns

# The monitors see the rows at least this often: the mission's per-tick work runs in Python then, so a
# fault that needs acting on is acted on within this of being noticed.
MONITOR_PERIOD_S = 0.5
# Detected this long after a fault ended it still counts as that fault (the monitors' windows lag).
REPORT_SLACK_S = 5.0
# The thrust and wind monitors read only samples estimated at least this high above the prior map's terrain
# (plus the rest height): nearer, a touchdown's contact forces reach the accelerometer and the rotors.
MIN_HEIGHT_M = 0.5
# What the monitors read of a tick, in `_take`'s order (`sim.physics.stepping.ROW_FIELDS` names), and where
# each lies in a buffered sample; `_ROW_SAMPLE`: those columns of the compiled loop's rows.
_SAMPLE_FIELDS = ("time_s", "estimate_position_m", "estimate_velocity_mps", "estimate_quat", "specific_force_mps2",
                  "motor_thrust_n")
_SAMPLE = field_columns(tuple((name, dict(ROW_FIELDS)[name]) for name in _SAMPLE_FIELDS))
_ROW_SAMPLE = np.concatenate([np.arange(ROW_SIZE)[ROW_COLUMNS[name]].reshape(-1) for name in _SAMPLE_FIELDS])
# Phases in which the vehicle is already coming down where it means to.
LANDING_PHASES = ("land", "landed", "drive", "done")


class FaultResponse(Exception):
    """Stop the manoeuvre in flight: `action` "return" (to base), "descend" (where it is) or "hold"."""

    def __init__(self, detection: Detection, action: str) -> None:
        super().__init__(f"{detection.kind}: {action}")
        self.detection = detection
        self.action = action


class FaultHandling:
    """The monitors of one mission and what it made of them."""

    def __init__(self, airframe: Airframe, beam_angles_rad: np.ndarray, terrain, rest_height_m: float,
                 config: MonitorConfig = MonitorConfig(), event=None) -> None:
        self.config = config
        self.terrain, self.rest_height_m = terrain, rest_height_m
        self.motor = MotorMonitor(config, airframe)
        self.drift = DriftMonitor(config)
        self.gust = GustMonitor(config, airframe)
        self.beam_angles_rad = beam_angles_rad
        self.detections: list[Detection] = []
        self._pending: list[Detection] = []  # noticed, not yet acted on
        self._event = event or (lambda kind, **fields: None)
        self._low_scans = 0
        self.lowest_return_fraction = 1.0   # of the scans a healthy lidar made: docs/faults.md's margins
        self.largest_ground_offset_m = 0.0
        self.next_python_s = 0.0
        self._buffer: list[tuple] = []
        self._unsensed: dict[str, list[str]] = {}  # lidar fault kind -> the sites it left undecidable
        self.start_sweep()

    # ------------------------------------------------------------ flight signals
    # The samples wait in `_buffer` (in tick order) as blocks of `_SAMPLE` columns and go through the monitors
    # together when the mission asks (`act`, a sweep's verdict, `gust_active`, the report): one pass per Python
    # tick, not two.

    def take_rows(self, rows: np.ndarray, flying: bool) -> None:
        """The compiled loop's rows (`sim.physics.stepping.ROW_FIELDS`; a view of its buffer: copied)."""
        self._buffer.append((rows[:, _ROW_SAMPLE], np.full(rows.shape[0], flying)))

    def take_tick(self, flight, flying: bool) -> None:
        e = flight.estimate
        sample = np.concatenate([(flight.t,), e.position_m, e.velocity_mps, e.quaternion_wxyz,
                                 e.specific_force_mps2, flight.cascade.thrusts_n])
        self._buffer.append((sample[None], np.array([flying])))

    def _process(self) -> None:
        if not self._buffer:
            return
        samples = np.concatenate([b[0] for b in self._buffer])
        flying = np.concatenate([b[1] for b in self._buffer])
        self._buffer.clear()
        self._take(*(samples[:, columns] for columns in _SAMPLE.values()), flying)

    @property
    def gust_active(self) -> bool:
        self._process()
        return self.gust.active

    def _take(self, t_s, position_m, velocity_mps, quat, force_mps2, thrust_n, flying: np.ndarray) -> None:
        p = position_m
        flying = flying & (p[:, 2] - self.terrain.heights_at(p[:, :2]) - self.rest_height_m >= MIN_HEIGHT_M)
        for found in (self.motor.add(t_s, np.asarray(thrust_n, float), flying),
                      self.drift.add(t_s, np.asarray(position_m, float), np.asarray(velocity_mps, float)),
                      self.gust.add(t_s, np.asarray(velocity_mps, float), np.asarray(quat, float),
                                    np.asarray(force_mps2, float), flying)):
            if found is not None:
                self._found(found)

    def _found(self, detection: Detection, pending: bool = True) -> None:
        self.detections.append(detection)
        if pending:
            self._pending.append(detection)
        self._event("fault_detected", fault=detection.kind, detected_s=detection.t_s, evidence=detection.evidence,
                    **{k: v for k, v in detection.values.items() if k != "go_on"})

    def act(self, phase: str, where: str | None, descending: bool) -> None:
        """At a Python tick: decide on what was noticed since the last one; raises `FaultResponse` when the
        manoeuvre in flight must stop (`descending`: a descent is under way)."""
        self._process()
        pending, self._pending = self._pending, []
        for i, d in enumerate(pending):
            action = self._action(d, phase, where, descending)
            if action is not None:
                self._pending = pending[i + 1:] + self._pending
                raise FaultResponse(d, action)

    def _action(self, d: Detection, phase: str, where: str | None, descending: bool) -> str | None:
        """The action for `d` in `phase`, or None with `d.response` said (nothing to stop)."""
        at = f" at {where}" if where else ""
        if d.kind == "motor_degraded":
            if phase in LANDING_PHASES:
                d.response = f"already landing{at}: went on landing"
                return None
            if d.values["go_on"]:
                if phase == "return":
                    d.response = "already returning to base: went on"
                    return None
                return "return"
            return "descend"
        if d.kind == "estimate_drift":
            if phase in LANDING_PHASES:
                d.response = f"already landing{at}: went on landing"
                return None
            return "descend"
        if d.kind == "gust_burst":
            if descending:
                return "hold"
            # (a descent about to begin waits for the burst to pass first: it says so then)
            d.response = f"flew on ({phase}{at}): the cascade held the track"
            return None
        d.response = "none"
        return None

    # ------------------------------------------------------------ the lidar
    def scan(self, t_s: float, ranges_m: np.ndarray) -> None:
        """A scan fired over a site: a run of scans with too few returns is a lidar losing beams."""
        fraction = lidar_returns(ranges_m, self.beam_angles_rad, self.config)
        if fraction < self.config.min_return_fraction:
            self._low_scans += 1
        else:
            self._low_scans = 0
            self.lowest_return_fraction = min(self.lowest_return_fraction, fraction)
        if self._low_scans == self.config.low_return_scans and self._sweep_lidar is None:
            self._sweep_lidar = Detection(
                "lidar_dropout", float(t_s),
                f"{self.config.low_return_scans} scans in a row with {100 * fraction:.0f} % of the beams aimed "
                f"within {self.config.nadir_cone_deg:g} deg of straight down returning "
                f"(a healthy scanner: over {100 * self.config.min_return_fraction:.0f} %)",
                {"return_fraction": fraction})

    def start_sweep(self) -> None:
        self._sweep_lidar: Detection | None = None
        self._low_scans = 0

    def sweep_verdict(self, t_s: float, points_m: np.ndarray, site_xy, pad_radius_m: float, terrain,
                      site: str) -> str | None:
        """After a sweep over `site`: why its scans cannot be trusted (so the site cannot be sensed), or None."""
        self._process()
        d = self._sweep_lidar
        if d is not None:
            self._remember(d, site, "lidar losing beams")
            return f"lidar fault: {d.evidence}"
        offset, n = ground_offset(points_m, site_xy, pad_radius_m, terrain, self.config)
        if not math.isfinite(offset):
            return None
        if abs(offset) <= self.config.ground_offset_m:
            self.largest_ground_offset_m = max(self.largest_ground_offset_m, abs(offset))
            return None
        if self.drift.detected is not None:
            why = "the position estimate drifts"
        else:
            why = "the position estimate is consistent, so the ranges are off"
        d = Detection("lidar_bias", float(t_s),
                      f"the ground around {site} reads {offset:+.2f} m off the prior map's terrain ({n} points, "
                      f"median; a healthy lidar: within {self.config.ground_offset_m:g} m): {why}",
                      {"ground_offset_m": offset})
        self._remember(d, site, "ranges inconsistent with the prior map's ground")
        return f"lidar fault: {d.evidence}"

    def _remember(self, d: Detection, site: str, why: str) -> None:
        """A lidar finding, acted on at once (the sweep's verdict): the first of its kind is the detection,
        and its response names every site it made undecidable."""
        first = next((x for x in self.detections if x.kind == d.kind), None)
        if first is None:
            self._found(d, pending=False)
            first = d
        sites = self._unsensed.setdefault(d.kind, [])
        if site not in sites:
            sites.append(site)
        first.response = f"could not sense {', '.join(sites)} ({why}): undecidable, so bad"

    def margins(self) -> dict[str, float]:
        """How near the healthy signals came to each monitor's threshold over the flight (1: at it)."""
        self._process()
        c = self.config
        return {"motor_ratio": self.motor.largest_ratio / c.motor_ratio,
                "drift": self.drift.largest_mps / c.drift_mps,
                "gust": self.gust.largest_ratio,
                "lidar_returns": (1.0 - self.lowest_return_fraction) / (1.0 - c.min_return_fraction),
                "ground_offset": self.largest_ground_offset_m / c.ground_offset_m}

    # ------------------------------------------------------------ the report
    def report(self, faults, outcome: str, reason: str, end_s: float) -> list[dict[str, Any]]:
        """summary.json's `faults` (CONTRACTS.md section 12): each injected fault with the first unclaimed
        detection of its kind at or after its start (and not long after its end), and the response; an
        undetected one says how the mission ended (`outcome`, `reason` at sim time `end_s`)."""
        self._process()
        used: set[int] = set()
        out = []
        for f in faults:
            match = None
            for i, d in enumerate(self.detections):
                if i not in used and d.kind == f.kind and f.start_s <= d.t_s <= f.end_or_inf_s + REPORT_SLACK_S:
                    match = i
                    break
            unseen = (f"not detected: the mission ended ({outcome}) before it began" if f.start_s > end_s else
                      f"not detected: the mission went on and ended {outcome}"
                      + ("" if outcome in ("landed", "returned_to_base") else f" ({reason})"))
            entry = {"kind": f.kind, "start_s": f.start_s, "end_s": f.end_s, "detected_s": None, "response": unseen}
            if match is not None:
                used.add(match)
                d = self.detections[match]
                entry.update(detected_s=d.t_s, response=d.response or "none", evidence=d.evidence)
            out.append(entry)
        return out
