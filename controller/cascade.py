"""PX4-structured multicopter cascade, each loop at its own rate.

position P -> velocity PID (acceleration out, feed-forward from the
reference) -> thrust vector with tilt limit and vertical priority ->
attitude setpoint -> quaternion attitude P with reduced yaw weight -> body
rate PID with feed-forward and anti-windup -> mixer with saturation handling.

The caller (`sim/physics/flight.py`) schedules the loops: `divisors` says every how
many physics steps each loop runs, and `step(...)` runs the loops due at one
physics step in a single compiled call. The control laws are numba kernels
over two records, the loop state (`STATE_FIELDS`) and the constants derived
from gains and airframe (`PARAM_FIELDS`): the rate loop and mixer run every
physics step, where interpreted Python would cost several times `mj_step`.

Step tests inject setpoints below the position loop through
`velocity_override`, `attitude_override` and `rate_override`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import carray, cfunc, njit, types

from controller.gains import Gains, GainsError
from controller.mixer import mix_into
from controller.native import voidptr
from controller.state import ESTIMATE_LAYOUT, Airframe, Setpoint, StateEstimate

LOOP_NAMES = ("position", "velocity", "attitude", "rate")
# Bits of the `ticks` mask given to `Cascade.step`.
POSITION_TICK, VELOCITY_TICK, ATTITUDE_TICK, RATE_TICK = 1, 2, 4, 8
# Layout of the packed reference sample (a Setpoint): position, velocity, acceleration, yaw, yaw rate.
_REF_POSITION, _REF_VELOCITY, _REF_ACCELERATION, _REF_YAW, _REF_YAW_RATE = 0, 3, 6, 9, 10
# Offsets into StateEstimate.packed, written here as literals: numba's cache
# keys on this file only, so constants read from another module could go stale.
_EST_RATE, _EST_QUATERNION, _EST_POSITION, _EST_VELOCITY = 0, 6, 10, 13
if (ESTIMATE_LAYOUT["body_rate_radps"][0], ESTIMATE_LAYOUT["quaternion_wxyz"][0],
        ESTIMATE_LAYOUT["position_m"][0], ESTIMATE_LAYOUT["velocity_mps"][0]) != (
        _EST_RATE, _EST_QUATERNION, _EST_POSITION, _EST_VELOCITY):
    raise ImportError("controller.cascade estimate offsets disagree with controller.state.ESTIMATE_LAYOUT")

PARAM_FIELDS = [
    ("mass_kg", "f8"), ("gravity_mps2", "f8"), ("inertia_kgm2", "f8", 3),
    ("thrust_total_max_n", "f8"), ("thrust_max_fraction", "f8"), ("thrust_min_n", "f8"), ("tan_tilt_max", "f8"),
    ("rotor_thrust_max_n", "f8"),
    ("velocity_dt_s", "f8"), ("rate_dt_s", "f8"), ("velocity_alpha", "f8"), ("rate_alpha", "f8"),
    ("position_p", "f8", 3), ("xy_vel_max_mps", "f8"), ("z_vel_max_up_mps", "f8"), ("z_vel_max_down_mps", "f8"),
    ("velocity_p", "f8", 3), ("velocity_i", "f8", 3), ("velocity_d", "f8", 3), ("velocity_integral_max_mps2", "f8"),
    ("attitude_p", "f8", 3), ("yaw_weight", "f8"), ("rate_max_radps", "f8", 3),
    ("rate_p", "f8", 3), ("rate_i", "f8", 3), ("rate_d", "f8", 3), ("rate_ff", "f8", 3),
    ("rate_integral_max_radps2", "f8"),
]

STATE_FIELDS = [
    ("velocity_correction_mps", "f8", 3), ("velocity_setpoint_mps", "f8", 3), ("velocity_error_mps", "f8", 3),
    ("acceleration_setpoint_mps2", "f8", 3), ("velocity_integral_mps2", "f8", 3),
    ("velocity_previous_mps", "f8", 3), ("acceleration_filtered_mps2", "f8", 3), ("velocity_previous_valid", "b1"),
    ("thrust_vector_n", "f8", 3), ("thrust_saturation", "i8"),
    ("attitude_setpoint_wxyz", "f8", 4), ("yaw_rate_setpoint_radps", "f8"), ("collective_thrust_n", "f8"),
    ("rate_setpoint_radps", "f8", 3), ("rate_integral_radps2", "f8", 3), ("rate_previous_radps", "f8", 3),
    ("rate_dot_filtered_radps2", "f8", 3), ("rate_previous_valid", "b1"), ("torque_nm", "f8", 3),
    ("roll_pitch_saturated", "b1"), ("yaw_saturated", "b1"),
    # Landing spools the collective down through the ceiling (fraction of max)
    # and, once the feet are down, stops pushing sideways (PX4 does the same on
    # ground contact): horizontal thrust zero, xy integrators frozen.
    ("thrust_ceiling_fraction", "f8"), ("ground_contact", "b1"),
    ("velocity_override_on", "b1"), ("velocity_override_mps", "f8", 3),
    ("attitude_override_on", "b1"), ("attitude_override_wxyz", "f8", 4), ("attitude_override_thrust_n", "f8"),
    ("rate_override_on", "b1"), ("rate_override_radps", "f8", 3),
]
# One dtype object each: numba's dispatcher types a record array fast only for
# a dtype it has seen, so every Cascade shares these.
PARAM_DTYPE = np.dtype(PARAM_FIELDS, align=True)
STATE_DTYPE = np.dtype(STATE_FIELDS, align=True)
# Fields that belong to the caller, not to the loops: `reset` keeps them.
_EXTERNAL_FIELDS = ("thrust_ceiling_fraction", "ground_contact", "velocity_override_on", "velocity_override_mps",
                    "attitude_override_on", "attitude_override_wxyz", "attitude_override_thrust_n",
                    "rate_override_on", "rate_override_radps")


@dataclass(frozen=True)
class Divisors:
    """Physics steps per tick of each loop."""

    position: int
    velocity: int
    attitude: int
    rate: int


class Cascade:
    def __init__(self, gains: Gains, airframe: Airframe, physics_dt_s: float) -> None:
        self.gains = gains
        self.airframe = airframe
        self.physics_dt_s = float(physics_dt_s)
        self.divisors = Divisors(*(self._divisor(name) for name in LOOP_NAMES))
        self._mixer = np.ascontiguousarray(airframe.mixer)
        self.thrusts_n = np.zeros(airframe.n_rotors)
        self._reference = np.zeros(11)
        self._params = np.zeros(1, PARAM_DTYPE)
        self._state = np.zeros(1, STATE_DTYPE)
        self._fill_params()
        self._state["thrust_ceiling_fraction"] = 1.0
        self.reset()

    def _divisor(self, loop: str) -> int:
        rate_hz = getattr(self.gains, loop).rate_hz
        ratio = 1.0 / (rate_hz * self.physics_dt_s)
        divisor = round(ratio)
        if divisor < 1 or abs(ratio - divisor) > 1e-6 * ratio:
            physics_hz = 1.0 / self.physics_dt_s
            raise GainsError(
                f"controller.{loop}.rate_hz = {rate_hz} must divide the physics rate {physics_hz:g} Hz"
            )
        return divisor

    def _fill_params(self) -> None:
        g, af, p = self.gains, self.airframe, self._params
        v, a, r = g.velocity, g.attitude, g.rate
        p["mass_kg"] = af.mass_kg
        p["gravity_mps2"] = af.gravity_mps2
        p["inertia_kgm2"] = af.inertia_kgm2
        p["thrust_total_max_n"] = af.thrust_max_n
        p["thrust_max_fraction"] = v.thrust_max_fraction
        p["thrust_min_n"] = af.thrust_max_n * v.thrust_min_fraction
        p["tan_tilt_max"] = math.tan(math.radians(v.tilt_max_deg))
        p["rotor_thrust_max_n"] = af.rotor_thrust_max_n
        p["velocity_dt_s"] = self.divisors.velocity * self.physics_dt_s
        p["rate_dt_s"] = self.divisors.rate * self.physics_dt_s
        p["velocity_alpha"] = _lowpass_alpha(v.derivative_cutoff_hz, self.divisors.velocity * self.physics_dt_s)
        p["rate_alpha"] = _lowpass_alpha(r.derivative_cutoff_hz, self.divisors.rate * self.physics_dt_s)
        p["position_p"] = (g.position.xy_p, g.position.xy_p, g.position.z_p)
        p["xy_vel_max_mps"] = g.position.xy_vel_max_mps
        p["z_vel_max_up_mps"] = g.position.z_vel_max_up_mps
        p["z_vel_max_down_mps"] = g.position.z_vel_max_down_mps
        p["velocity_p"] = (v.xy_p, v.xy_p, v.z_p)
        p["velocity_i"] = (v.xy_i, v.xy_i, v.z_i)
        p["velocity_d"] = (v.xy_d, v.xy_d, v.z_d)
        p["velocity_integral_max_mps2"] = v.integral_max_mps2
        # PX4 divides the yaw gain by the weight, so small yaw errors still see yaw_p.
        p["attitude_p"] = (a.roll_p, a.pitch_p, a.yaw_p / a.yaw_weight if a.yaw_weight > 1e-4 else 0.0)
        p["yaw_weight"] = a.yaw_weight
        p["rate_max_radps"] = np.radians([a.roll_rate_max_dps, a.pitch_rate_max_dps, a.yaw_rate_max_dps])
        p["rate_p"] = (r.roll_p, r.pitch_p, r.yaw_p)
        p["rate_i"] = (r.roll_i, r.pitch_i, r.yaw_i)
        p["rate_d"] = (r.roll_d, r.pitch_d, r.yaw_d)
        p["rate_ff"] = (r.roll_ff, r.pitch_ff, r.yaw_ff)
        p["rate_integral_max_radps2"] = r.integral_max_radps2

    def reset(self, estimate: StateEstimate | None = None) -> None:
        """Clear integrators and filters; start from hover at the estimate's yaw."""
        s = self._state
        kept = {name: s[name].copy() for name in _EXTERNAL_FIELDS}
        s[...] = 0
        for name, value in kept.items():
            s[name] = value
        hover = self.airframe.hover_thrust_n
        yaw = estimate.yaw_rad if estimate is not None else 0.0
        s["thrust_vector_n"] = (0.0, 0.0, hover)
        s["collective_thrust_n"] = hover
        s["attitude_setpoint_wxyz"] = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        self.thrusts_n[:] = self.airframe.hover_thrusts_n

    # --- the loops ----------------------------------------------------------
    def set_setpoint(self, setpoint: Setpoint) -> None:
        """The reference sample the position and velocity loops follow until the next one."""
        ref = self._reference
        ref[_REF_POSITION:_REF_POSITION + 3] = setpoint.position_m
        ref[_REF_VELOCITY:_REF_VELOCITY + 3] = setpoint.velocity_mps
        ref[_REF_ACCELERATION:_REF_ACCELERATION + 3] = setpoint.acceleration_mps2
        ref[_REF_YAW] = setpoint.yaw_rad
        ref[_REF_YAW_RATE] = setpoint.yaw_rate_radps

    def step(self, ticks: int, estimate: StateEstimate) -> None:
        """Run the loops whose bits are set in `ticks`, outer first; rotor commands land in `thrusts_n`."""
        _step(self._state, self._params, self._mixer, ticks, estimate.packed, self._reference, self.thrusts_n)

    @property
    def step_address(self) -> int:
        """C address of `step` for a compiled caller (`sim/physics/vehicle.py` runs the inner
        physics steps in one call): `void(state, params, mixer, n_rotors, ticks, estimate,
        reference, thrusts)`, every array by address; `kernel_addresses` gives them."""
        return _step_c.address

    @property
    def kernel_addresses(self) -> tuple[int, int, int, int]:
        """Addresses of the state, params, mixer and reference buffers (owned by this object)."""
        return (self._state.ctypes.data, self._params.ctypes.data, self._mixer.ctypes.data,
                self._reference.ctypes.data)

    def update_position(self, estimate: StateEstimate, setpoint: Setpoint) -> None:
        self.set_setpoint(setpoint)
        self.step(POSITION_TICK, estimate)

    def update_velocity(self, estimate: StateEstimate, setpoint: Setpoint) -> None:
        self.set_setpoint(setpoint)
        self.step(VELOCITY_TICK, estimate)

    def update_attitude(self, estimate: StateEstimate) -> None:
        self.step(ATTITUDE_TICK, estimate)

    def update_rate(self, estimate: StateEstimate) -> np.ndarray:
        """Returns the rotor thrust commands (N), one per rotor (a buffer reused every call)."""
        self.step(RATE_TICK, estimate)
        return self.thrusts_n

    # --- setpoints injected below the position loop (step tests) ------------
    @property
    def velocity_override(self) -> tuple[float, float, float] | None:
        return tuple(self._state["velocity_override_mps"][0]) if self._state["velocity_override_on"][0] else None

    @velocity_override.setter
    def velocity_override(self, value) -> None:
        self._state["velocity_override_on"] = value is not None
        if value is not None:
            self._state["velocity_override_mps"] = value

    @property
    def attitude_override(self):
        """(quaternion wxyz, collective thrust N) or None."""
        s = self._state
        if not s["attitude_override_on"][0]:
            return None
        return tuple(s["attitude_override_wxyz"][0]), float(s["attitude_override_thrust_n"][0])

    @attitude_override.setter
    def attitude_override(self, value) -> None:
        self._state["attitude_override_on"] = value is not None
        if value is not None:
            self._state["attitude_override_wxyz"] = value[0]
            self._state["attitude_override_thrust_n"] = value[1]

    @property
    def rate_override(self) -> tuple[float, float, float] | None:
        return tuple(self._state["rate_override_radps"][0]) if self._state["rate_override_on"][0] else None

    @rate_override.setter
    def rate_override(self, value) -> None:
        self._state["rate_override_on"] = value is not None
        if value is not None:
            self._state["rate_override_radps"] = value

    # --- landing knobs ------------------------------------------------------
    @property
    def thrust_ceiling_fraction(self) -> float:
        return float(self._state["thrust_ceiling_fraction"][0])

    @thrust_ceiling_fraction.setter
    def thrust_ceiling_fraction(self, value: float) -> None:
        self._state["thrust_ceiling_fraction"] = value

    @property
    def ground_contact(self) -> bool:
        return bool(self._state["ground_contact"][0])

    @ground_contact.setter
    def ground_contact(self, value: bool) -> None:
        self._state["ground_contact"] = value

    # --- loop outputs, for telemetry ------------------------------------------
    @property
    def velocity_setpoint_mps(self) -> np.ndarray:
        return self._state["velocity_setpoint_mps"][0]

    @property
    def acceleration_setpoint_mps2(self) -> np.ndarray:
        return self._state["acceleration_setpoint_mps2"][0]

    @property
    def thrust_vector_n(self) -> np.ndarray:
        return self._state["thrust_vector_n"][0]

    @property
    def attitude_setpoint_wxyz(self) -> np.ndarray:
        return self._state["attitude_setpoint_wxyz"][0]

    @property
    def collective_thrust_n(self) -> float:
        return float(self._state["collective_thrust_n"][0])

    @property
    def rate_setpoint_radps(self) -> np.ndarray:
        return self._state["rate_setpoint_radps"][0]

    @property
    def rate_integral_radps2(self) -> np.ndarray:
        return self._state["rate_integral_radps2"][0]

    @property
    def torque_nm(self) -> np.ndarray:
        return self._state["torque_nm"][0]


def _lowpass_alpha(cutoff_hz: float, dt_s: float) -> float:
    rc = 1.0 / (2.0 * math.pi * cutoff_hz)
    return dt_s / (rc + dt_s)


# --- compiled control laws --------------------------------------------------------
@njit(cache=True)
def _step(state, params, mixer, ticks, estimate, reference, thrusts_n):
    s, p = state[0], params[0]
    if ticks & POSITION_TICK:
        _position_law(s, p, estimate[_EST_POSITION:_EST_POSITION + 3], reference[_REF_POSITION:_REF_POSITION + 3])
    if ticks & VELOCITY_TICK:
        _velocity_law(s, p, estimate[_EST_VELOCITY:_EST_VELOCITY + 3], reference[_REF_VELOCITY:_REF_VELOCITY + 3],
                      reference[_REF_ACCELERATION:_REF_ACCELERATION + 3], reference[_REF_YAW],
                      reference[_REF_YAW_RATE])
    if ticks & ATTITUDE_TICK:
        _attitude_law(s, p, estimate[_EST_QUATERNION:_EST_QUATERNION + 4])
    if ticks & RATE_TICK:
        _rate_law(s, p, mixer, estimate[_EST_RATE:_EST_RATE + 3], thrusts_n)


@njit(cache=True)
def _clamp(x, lo, hi):
    return min(max(x, lo), hi)


@njit(cache=True)
def _position_law(s, p, position_m, ref_position_m):
    for i in range(3):
        s.velocity_correction_mps[i] = p.position_p[i] * (ref_position_m[i] - position_m[i])


@njit(cache=True)
def _velocity_law(s, p, velocity_mps, ref_velocity_mps, ref_acceleration_mps2, ref_yaw_rad, ref_yaw_rate_radps):
    dt = p.velocity_dt_s
    vsp = s.velocity_setpoint_mps
    feed_forward = 0.0 if s.velocity_override_on else 1.0
    if s.velocity_override_on:
        for i in range(3):
            vsp[i] = s.velocity_override_mps[i]
    else:
        for i in range(3):
            vsp[i] = ref_velocity_mps[i] + s.velocity_correction_mps[i]
        vxy = math.hypot(vsp[0], vsp[1])
        if vxy > p.xy_vel_max_mps:
            vsp[0] *= p.xy_vel_max_mps / vxy
            vsp[1] *= p.xy_vel_max_mps / vxy
        vsp[2] = _clamp(vsp[2], -p.z_vel_max_down_mps, p.z_vel_max_up_mps)

    # D acts on the measured acceleration: finite-differenced velocity, low-passed.
    prev, af = s.velocity_previous_mps, s.acceleration_filtered_mps2
    if not s.velocity_previous_valid:
        prev[:] = velocity_mps
        s.velocity_previous_valid = True
    ev = s.velocity_error_mps
    acc = s.acceleration_setpoint_mps2
    vi = s.velocity_integral_mps2
    for i in range(3):
        af[i] += p.velocity_alpha * ((velocity_mps[i] - prev[i]) / dt - af[i])
        prev[i] = velocity_mps[i]
        ev[i] = vsp[i] - velocity_mps[i]
        acc_ff = feed_forward * ref_acceleration_mps2[i]
        acc[i] = acc_ff + p.velocity_p[i] * ev[i] + vi[i] + p.velocity_d[i] * (acc_ff - af[i])

    m = p.mass_kg
    fx, fy, fz = m * acc[0], m * acc[1], m * (acc[2] + p.gravity_mps2)
    fmax = p.thrust_total_max_n * min(p.thrust_max_fraction, s.thrust_ceiling_fraction)
    fmin = min(p.thrust_min_n, fmax)
    # Vertical priority: the vertical component is met first, within limits;
    # the horizontal gets what the tilt limit and the collective limit leave.
    s.thrust_saturation = 1 if fz > fmax else (-1 if fz < fmin else 0)
    fz = _clamp(fz, fmin, fmax)
    fxy = math.hypot(fx, fy)
    fxy_max = 0.0 if s.ground_contact else min(fz * p.tan_tilt_max, math.sqrt(max(fmax * fmax - fz * fz, 0.0)))
    scale = fxy_max / fxy if fxy > fxy_max else 1.0
    fx_lim, fy_lim = fx * scale, fy * scale
    s.thrust_vector_n[0], s.thrust_vector_n[1], s.thrust_vector_n[2] = fx_lim, fy_lim, fz

    # Anti-windup: tracking for xy (PX4's ARW on the unachieved acceleration),
    # conditional integration for z.
    if not s.ground_contact:
        arw = 2.0 / p.velocity_p[0] if p.velocity_p[0] > 0.0 else 0.0
        vi[0] += p.velocity_i[0] * (ev[0] - arw * (fx - fx_lim) / m) * dt
        vi[1] += p.velocity_i[1] * (ev[1] - arw * (fy - fy_lim) / m) * dt
    if not (s.thrust_saturation > 0 and ev[2] > 0.0) and not (s.thrust_saturation < 0 and ev[2] < 0.0):
        vi[2] += p.velocity_i[2] * ev[2] * dt
    for i in range(3):
        vi[i] = _clamp(vi[i], -p.velocity_integral_max_mps2, p.velocity_integral_max_mps2)

    q = _attitude_from_thrust(fx_lim, fy_lim, fz, ref_yaw_rad)
    for i in range(4):
        s.attitude_setpoint_wxyz[i] = q[i]
    s.yaw_rate_setpoint_radps = ref_yaw_rate_radps


@njit(cache=True)
def _attitude_law(s, p, quaternion_wxyz):
    w, x, y, z = quaternion_wxyz[0], quaternion_wxyz[1], quaternion_wxyz[2], quaternion_wxyz[3]
    if s.attitude_override_on:
        qd = s.attitude_override_wxyz
        collective = s.attitude_override_thrust_n
        yaw_rate_ff = 0.0
    else:
        qd = s.attitude_setpoint_wxyz
        yaw_rate_ff = s.yaw_rate_setpoint_radps
        f = s.thrust_vector_n
        # Thrust along the current body z only: no altitude sag while tilting.
        collective = f[0] * 2.0 * (x * z + w * y) + f[1] * 2.0 * (y * z - w * x) + f[2] * (1.0 - 2.0 * (x * x + y * y))
        fmax = p.thrust_total_max_n * min(p.thrust_max_fraction, s.thrust_ceiling_fraction)
        collective = _clamp(collective, min(p.thrust_min_n, fmax), fmax)
    s.collective_thrust_n = collective

    ex, ey, ez = _attitude_error(w, x, y, z, qd[0], qd[1], qd[2], qd[3], p.yaw_weight)
    rsp = s.rate_setpoint_radps
    rsp[0], rsp[1], rsp[2] = p.attitude_p[0] * ex, p.attitude_p[1] * ey, p.attitude_p[2] * ez
    if yaw_rate_ff != 0.0:
        # World z expressed in the body frame carries the yaw rate feed-forward.
        rsp[0] += 2.0 * (x * z - w * y) * yaw_rate_ff
        rsp[1] += 2.0 * (y * z + w * x) * yaw_rate_ff
        rsp[2] += (1.0 - 2.0 * (x * x + y * y)) * yaw_rate_ff
    for i in range(3):
        rsp[i] = _clamp(rsp[i], -p.rate_max_radps[i], p.rate_max_radps[i])


@njit(cache=True)
def _rate_law(s, p, mixer, body_rate_radps, thrusts_n):
    rsp = s.rate_override_radps if s.rate_override_on else s.rate_setpoint_radps
    prev, rdf, ri = s.rate_previous_radps, s.rate_dot_filtered_radps2, s.rate_integral_radps2
    if not s.rate_previous_valid:
        prev[:] = body_rate_radps
        s.rate_previous_valid = True
    dt = p.rate_dt_s
    lim = p.rate_integral_max_radps2
    tau = s.torque_nm
    for i in range(3):
        omega = body_rate_radps[i]
        rdf[i] += p.rate_alpha * ((omega - prev[i]) / dt - rdf[i])
        prev[i] = omega
        e = rsp[i] - omega
        angular_accel = p.rate_p[i] * e + ri[i] - p.rate_d[i] * rdf[i] + p.rate_ff[i] * rsp[i]
        tau[i] = p.inertia_kgm2[i] * angular_accel
        # Integrate only axes the mixer could deliver last tick (anti-windup).
        if not (s.yaw_saturated if i == 2 else s.roll_pitch_saturated):
            ri[i] = _clamp(ri[i] + p.rate_i[i] * e * dt, -lim, lim)
    jx, jy, jz = p.inertia_kgm2[0], p.inertia_kgm2[1], p.inertia_kgm2[2]
    wx, wy, wz = body_rate_radps[0], body_rate_radps[1], body_rate_radps[2]
    # Gyroscopic term w x (I w) makes the loop see a decoupled double integrator.
    tau[0] += (jz - jy) * wy * wz
    tau[1] += (jx - jz) * wz * wx
    tau[2] += (jy - jx) * wx * wy
    rp_sat, yaw_sat = mix_into(mixer, p.rotor_thrust_max_n, s.collective_thrust_n, tau[0], tau[1], tau[2], thrusts_n)
    s.roll_pitch_saturated = rp_sat
    s.yaw_saturated = yaw_sat


@njit(cache=True)
def _attitude_from_thrust(fx, fy, fz, yaw):
    """Attitude whose body z is along the thrust vector, with heading `yaw` (PX4 bodyzToAttitude)."""
    n = math.sqrt(fx * fx + fy * fy + fz * fz)
    if n < 1e-9:
        zx, zy, zz = 0.0, 0.0, 1.0
    else:
        zx, zy, zz = fx / n, fy / n, fz / n
    cx, cy = math.cos(yaw), math.sin(yaw)
    # y_d = z_d x x_c, with x_c = (cos yaw, sin yaw, 0)
    yx, yy, yz = -zz * cy, zz * cx, zx * cy - zy * cx
    ny = math.sqrt(yx * yx + yy * yy + yz * yz)
    if ny < 1e-9:  # thrust horizontal and along the heading: any y works
        yx, yy, yz, ny = -cy, cx, 0.0, 1.0
    yx, yy, yz = yx / ny, yy / ny, yz / ny
    # x_d = y_d x z_d
    xx, xy_, xz = yy * zz - yz * zy, yz * zx - yx * zz, yx * zy - yy * zx
    return _quat_from_matrix(xx, yx, zx, xy_, yy, zy, xz, yz, zz)


@njit(cache=True)
def _quat_from_matrix(r00, r01, r02, r10, r11, r12, r20, r21, r22):
    trace = r00 + r11 + r22
    if trace > 0.0:
        s = 2.0 * math.sqrt(trace + 1.0)
        return (0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s)
    if r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        q = ((r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s)
    elif r11 > r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        q = ((r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        q = ((r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s)
    if q[0] >= 0.0:
        return q
    return (-q[0], -q[1], -q[2], -q[3])


@njit(cache=True)
def _attitude_error(w, x, y, z, dw, dx, dy, dz, yaw_weight):
    """PX4's AttitudeControl: the reduced (tilt) attitude first, yaw blended in by `yaw_weight`.

    q = (w, x, y, z) is the attitude, (dw, dx, dy, dz) the target. Returns
    2 imag(q^-1 q_t), the body-frame rotation (rad) that takes q to the
    weighted target q_t.
    """
    # Body z axes of the attitude and of the target, in the world frame.
    ax, ay, az = 2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)
    bx, by, bz = 2.0 * (dx * dz + dw * dy), 2.0 * (dy * dz - dw * dx), 1.0 - 2.0 * (dx * dx + dy * dy)
    # Shortest rotation taking one onto the other, q_arc = [1 + a.b, a x b] normalised.
    cw = 1.0 + ax * bx + ay * by + az * bz
    cx, cy, cz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
    n = math.sqrt(cw * cw + cx * cx + cy * cy + cz * cz)
    if n < 1e-6:  # opposite axes: no unique shortest arc, aim at the full target
        rw, rx, ry, rz = dw, dx, dy, dz
    else:
        cw, cx, cy, cz = cw / n, cx / n, cy / n, cz / n
        # q_red = q_arc * q: the current attitude tilted onto the target's z
        rw = cw * w - cx * x - cy * y - cz * z
        rx = cw * x + cx * w + cy * z - cz * y
        ry = cw * y - cx * z + cy * w + cz * x
        rz = cw * z + cx * y - cy * x + cz * w
    # q_mix = q_red^-1 * qd: what is left is a rotation about the target z.
    mw = rw * dw + rx * dx + ry * dy + rz * dz
    mz = rw * dz - rx * dy + ry * dx - rz * dw
    if mw < 0.0:
        mw, mz = -mw, -mz
    half = yaw_weight * math.acos(min(mw, 1.0))
    if mz < 0.0:
        half = -half
    yw, yz = math.cos(half), math.sin(half)
    # q_t = q_red * (yw, 0, 0, yz)
    tw, tx, ty, tz = rw * yw - rz * yz, rx * yw + ry * yz, ry * yw - rx * yz, rz * yw + rw * yz
    # q_e = q^-1 * q_t
    ew = w * tw + x * tx + y * ty + z * tz
    ex = w * tx - x * tw - y * tz + z * ty
    ey = w * ty + x * tz - y * tw - z * tx
    ez = w * tz - x * ty + y * tx - z * tw
    if ew < 0.0:
        return (-2.0 * ex, -2.0 * ey, -2.0 * ez)
    return (2.0 * ex, 2.0 * ey, 2.0 * ez)


# The entry point a compiled caller in another file reaches by address: numba's
# cache keys on the caller's own file only, so inlining `_step` there would keep
# stale control laws after an edit here. A cfunc compiles at import: keep it last.
@cfunc(types.void(*([types.intp] * 8)), cache=True)
def _step_c(state, params, mixer, n_rotors, ticks, estimate, reference, thrusts):
    _step(carray(voidptr(state), 1, STATE_DTYPE), carray(voidptr(params), 1, PARAM_DTYPE),
          carray(voidptr(mixer), (n_rotors, 4), np.float64), ticks, carray(voidptr(estimate), 16, np.float64),
          carray(voidptr(reference), 11, np.float64), carray(voidptr(thrusts), n_rotors, np.float64))
