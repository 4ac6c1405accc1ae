"""PX4-structured multicopter cascade, each loop at its own rate.

position P -> velocity PID (acceleration out, feed-forward from the
reference) -> thrust vector with tilt limit and vertical priority ->
attitude setpoint -> quaternion attitude P with reduced yaw weight -> body
rate PID with feed-forward and anti-windup -> mixer with saturation handling.

The caller (`sim/flight.py`) schedules the loops: `divisors` says every how
many physics steps each loop runs. Inner loops work on plain floats because
they run up to every physics step, where numpy's per-call overhead on
3-vectors would dominate.

Step tests inject setpoints below the position loop through
`velocity_override`, `attitude_override` and `rate_override`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from controller.gains import Gains, GainsError
from controller.mixer import Mixer
from controller.state import Airframe, Setpoint, StateEstimate

LOOP_NAMES = ("position", "velocity", "attitude", "rate")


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
        self.mixer = Mixer(airframe)
        self._dt = {name: getattr(self.divisors, name) * self.physics_dt_s for name in LOOP_NAMES}
        self._mass = airframe.mass_kg
        self._g = airframe.gravity_mps2
        self._inertia = [float(v) for v in airframe.inertia_kgm2]
        self._thrust_total_max = airframe.thrust_max_n
        v = gains.velocity
        self._tan_tilt_max = math.tan(math.radians(v.tilt_max_deg))
        self._vel_alpha = _lowpass_alpha(v.derivative_cutoff_hz, self._dt["velocity"])
        self._rate_alpha = _lowpass_alpha(gains.rate.derivative_cutoff_hz, self._dt["rate"])
        a = gains.attitude
        self._yaw_weight = a.yaw_weight
        # PX4 divides the yaw gain by the weight, so small yaw errors still see yaw_p.
        self._att_p = (a.roll_p, a.pitch_p, a.yaw_p / a.yaw_weight if a.yaw_weight > 1e-4 else 0.0)
        self._rate_max = tuple(math.radians(x) for x in (a.roll_rate_max_dps, a.pitch_rate_max_dps, a.yaw_rate_max_dps))
        r = gains.rate
        self._rate_p = (r.roll_p, r.pitch_p, r.yaw_p)
        self._rate_i = (r.roll_i, r.pitch_i, r.yaw_i)
        self._rate_d = (r.roll_d, r.pitch_d, r.yaw_d)
        self._rate_ff = (r.roll_ff, r.pitch_ff, r.yaw_ff)
        # Landing spools the collective down through this ceiling (fraction of max).
        self.thrust_ceiling_fraction = 1.0
        self.velocity_override: tuple[float, float, float] | None = None
        self.attitude_override: tuple[tuple[float, float, float, float], float] | None = None
        self.rate_override: tuple[float, float, float] | None = None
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

    def reset(self, estimate: StateEstimate | None = None) -> None:
        """Clear integrators and filters; start from hover at the estimate's yaw."""
        self.velocity_correction_mps = [0.0, 0.0, 0.0]
        self.velocity_setpoint_mps = [0.0, 0.0, 0.0]
        self.acceleration_setpoint_mps2 = [0.0, 0.0, 0.0]
        self._vel_integral = [0.0, 0.0, 0.0]
        self._vel_prev: list[float] | None = None
        self._acc_filtered = [0.0, 0.0, 0.0]
        self.thrust_vector_n = [0.0, 0.0, self._mass * self._g]
        yaw = estimate.yaw_rad if estimate is not None else 0.0
        self.attitude_setpoint_wxyz = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        self.yaw_rate_setpoint_radps = 0.0
        self.collective_thrust_n = self._mass * self._g
        self.rate_setpoint_radps = [0.0, 0.0, 0.0]
        self._rate_integral = [0.0, 0.0, 0.0]
        self._rate_prev: list[float] | None = None
        self._rate_dot_filtered = [0.0, 0.0, 0.0]
        self.torque_nm = [0.0, 0.0, 0.0]
        self._saturation = (False, False)  # roll/pitch, yaw
        self._thrust_saturation = 0  # +1 at the ceiling, -1 at the floor

    # --- position loop -------------------------------------------------
    def update_position(self, estimate: StateEstimate, setpoint: Setpoint) -> None:
        p = estimate.position_m.tolist()
        r = setpoint.position_m.tolist()
        g = self.gains.position
        self.velocity_correction_mps = [g.xy_p * (r[0] - p[0]), g.xy_p * (r[1] - p[1]), g.z_p * (r[2] - p[2])]

    # --- velocity loop -> thrust vector and attitude setpoint ---------------
    def update_velocity(self, estimate: StateEstimate, setpoint: Setpoint) -> None:
        g = self.gains.velocity
        dt = self._dt["velocity"]
        v = estimate.velocity_mps.tolist()
        if self.velocity_override is not None:
            vsp = list(self.velocity_override)
            acc_ff = [0.0, 0.0, 0.0]
        else:
            ref_v = setpoint.velocity_mps.tolist()
            corr = self.velocity_correction_mps
            vsp = [ref_v[0] + corr[0], ref_v[1] + corr[1], ref_v[2] + corr[2]]
            acc_ff = setpoint.acceleration_mps2.tolist()
            pg = self.gains.position
            vxy = math.hypot(vsp[0], vsp[1])
            if vxy > pg.xy_vel_max_mps:
                s = pg.xy_vel_max_mps / vxy
                vsp[0] *= s
                vsp[1] *= s
            vsp[2] = min(max(vsp[2], -pg.z_vel_max_down_mps), pg.z_vel_max_up_mps)
        self.velocity_setpoint_mps = vsp

        if self._vel_prev is None:
            self._vel_prev = v
        alpha = self._vel_alpha
        af = self._acc_filtered
        for i in range(3):
            af[i] += alpha * ((v[i] - self._vel_prev[i]) / dt - af[i])
        self._vel_prev = v

        ev = [vsp[0] - v[0], vsp[1] - v[1], vsp[2] - v[2]]
        vi = self._vel_integral
        kp = (g.xy_p, g.xy_p, g.z_p)
        kd = (g.xy_d, g.xy_d, g.z_d)
        acc = [acc_ff[i] + kp[i] * ev[i] + vi[i] + kd[i] * (acc_ff[i] - af[i]) for i in range(3)]
        self.acceleration_setpoint_mps2 = acc

        m = self._mass
        fx, fy, fz = m * acc[0], m * acc[1], m * (acc[2] + self._g)
        fmax = self._thrust_total_max * min(g.thrust_max_fraction, self.thrust_ceiling_fraction)
        fmin = min(self._thrust_total_max * g.thrust_min_fraction, fmax)
        # Vertical priority: the vertical component is met first, within limits.
        self._thrust_saturation = 1 if fz > fmax else (-1 if fz < fmin else 0)
        fz = min(max(fz, fmin), fmax)
        fxy = math.hypot(fx, fy)
        fxy_max = min(fz * self._tan_tilt_max, math.sqrt(max(fmax * fmax - fz * fz, 0.0)))
        if fxy > fxy_max:
            s = fxy_max / fxy
            fx_lim, fy_lim = fx * s, fy * s
        else:
            fx_lim, fy_lim = fx, fy
        self.thrust_vector_n = [fx_lim, fy_lim, fz]

        # Anti-windup: tracking for xy (PX4's ARW on the unachieved acceleration),
        # conditional integration for z.
        arw = 2.0 / g.xy_p if g.xy_p > 0.0 else 0.0
        ex = ev[0] - arw * (fx - fx_lim) / m
        ey = ev[1] - arw * (fy - fy_lim) / m
        vi[0] += g.xy_i * ex * dt
        vi[1] += g.xy_i * ey * dt
        if not (self._thrust_saturation > 0 and ev[2] > 0.0) and not (self._thrust_saturation < 0 and ev[2] < 0.0):
            vi[2] += g.z_i * ev[2] * dt
        lim = g.integral_max_mps2
        for i in range(3):
            vi[i] = min(max(vi[i], -lim), lim)

        self.attitude_setpoint_wxyz = _attitude_from_thrust(fx_lim, fy_lim, fz, setpoint.yaw_rad)
        self.yaw_rate_setpoint_radps = setpoint.yaw_rate_radps

    # --- attitude loop ---------------------------------------------------
    def update_attitude(self, estimate: StateEstimate) -> None:
        q = estimate.quaternion_wxyz.tolist()
        w, x, y, z = q
        if self.attitude_override is not None:
            qd, collective = self.attitude_override
            yaw_rate_ff = 0.0
        else:
            qd = self.attitude_setpoint_wxyz
            yaw_rate_ff = self.yaw_rate_setpoint_radps
            f = self.thrust_vector_n
            # Thrust along the current body z only: no altitude sag while tilting.
            ez = (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))
            g = self.gains.velocity
            fmax = self._thrust_total_max * min(g.thrust_max_fraction, self.thrust_ceiling_fraction)
            collective = f[0] * ez[0] + f[1] * ez[1] + f[2] * ez[2]
            collective = min(max(collective, min(self._thrust_total_max * g.thrust_min_fraction, fmax)), fmax)
        self.collective_thrust_n = collective

        rates = _attitude_error_rates(q, qd, self._yaw_weight)
        kp = self._att_p
        rsp = [kp[0] * rates[0], kp[1] * rates[1], kp[2] * rates[2]]
        if yaw_rate_ff:
            # World z expressed in the body frame carries the yaw rate feed-forward.
            rsp[0] += 2.0 * (x * z - w * y) * yaw_rate_ff
            rsp[1] += 2.0 * (y * z + w * x) * yaw_rate_ff
            rsp[2] += (1.0 - 2.0 * (x * x + y * y)) * yaw_rate_ff
        for i in range(3):
            rsp[i] = min(max(rsp[i], -self._rate_max[i]), self._rate_max[i])
        self.rate_setpoint_radps = rsp

    # --- body-rate loop and mixer ------------------------------------------
    def update_rate(self, estimate: StateEstimate) -> list[float]:
        """Returns the rotor thrust commands (N), one per rotor."""
        dt = self._dt["rate"]
        omega = estimate.body_rate_radps.tolist()
        rsp = list(self.rate_override) if self.rate_override is not None else self.rate_setpoint_radps
        if self._rate_prev is None:
            self._rate_prev = omega
        alpha = self._rate_alpha
        rdf = self._rate_dot_filtered
        prev = self._rate_prev
        ri = self._rate_integral
        kp, ki, kd, kff = self._rate_p, self._rate_i, self._rate_d, self._rate_ff
        inertia = self._inertia
        sat_rp, sat_yaw = self._saturation
        lim = self.gains.rate.integral_max_radps2
        ang_acc = [0.0, 0.0, 0.0]
        for i in range(3):
            rdf[i] += alpha * ((omega[i] - prev[i]) / dt - rdf[i])
            e = rsp[i] - omega[i]
            ang_acc[i] = kp[i] * e + ri[i] - kd[i] * rdf[i] + kff[i] * rsp[i]
            if not (sat_yaw if i == 2 else sat_rp):
                ri[i] = min(max(ri[i] + ki[i] * e * dt, -lim), lim)
        self._rate_prev = omega
        ix, iy, iz = inertia
        wx, wy, wz = omega
        # Gyroscopic term w x (I w) makes the loop see a decoupled double integrator.
        tx = ix * ang_acc[0] + (iz - iy) * wy * wz
        ty = iy * ang_acc[1] + (ix - iz) * wz * wx
        tz = iz * ang_acc[2] + (iy - ix) * wx * wy
        self.torque_nm = [tx, ty, tz]
        out = self.mixer.mix(self.collective_thrust_n, tx, ty, tz)
        self._saturation = (out.roll_pitch_saturated, out.yaw_saturated)
        return out.thrusts_n


def _lowpass_alpha(cutoff_hz: float, dt_s: float) -> float:
    rc = 1.0 / (2.0 * math.pi * cutoff_hz)
    return dt_s / (rc + dt_s)


def _attitude_from_thrust(fx: float, fy: float, fz: float, yaw: float) -> tuple[float, float, float, float]:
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


def _quat_from_matrix(r00, r01, r02, r10, r11, r12, r20, r21, r22) -> tuple[float, float, float, float]:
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
    return q if q[0] >= 0.0 else (-q[0], -q[1], -q[2], -q[3])


def _qmul(a, b) -> tuple[float, float, float, float]:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def _attitude_error_rates(q, qd, yaw_weight: float) -> tuple[float, float, float]:
    """PX4's AttitudeControl: reduced attitude first, yaw blended in by `yaw_weight`.

    Returns 2 * imag(q^-1 * q_target), the body-frame rotation (rad) to correct.
    """
    w, x, y, z = q
    dw, dx, dy, dz = qd
    ez = (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))
    ezd = (2.0 * (dx * dz + dw * dy), 2.0 * (dy * dz - dw * dx), 1.0 - 2.0 * (dx * dx + dy * dy))
    # Shortest rotation taking ez onto ezd (world frame).
    dot = ez[0] * ezd[0] + ez[1] * ezd[1] + ez[2] * ezd[2]
    cx = ez[1] * ezd[2] - ez[2] * ezd[1]
    cy = ez[2] * ezd[0] - ez[0] * ezd[2]
    cz = ez[0] * ezd[1] - ez[1] * ezd[0]
    rw = 1.0 + dot
    n = math.sqrt(rw * rw + cx * cx + cy * cy + cz * cz)
    if n < 1e-6:  # ez and ezd opposite: no unique shortest arc, use the full target
        q_red = (dw, dx, dy, dz)
    else:
        q_red = _qmul((rw / n, cx / n, cy / n, cz / n), q)
    # Remaining rotation about the target's z, scaled by the yaw weight.
    rw_, rx_, ry_, rz_ = q_red
    mw, mx, my, mz = _qmul((rw_, -rx_, -ry_, -rz_), (dw, dx, dy, dz))
    if mw < 0.0:
        mw, mz = -mw, -mz
    mw = min(max(mw, -1.0), 1.0)
    mz = min(max(mz, -1.0), 1.0)
    yaw_part = (math.cos(yaw_weight * math.acos(mw)), 0.0, 0.0, math.sin(yaw_weight * math.asin(mz)))
    target = _qmul(q_red, yaw_part)
    ew, ex, ey, ez_ = _qmul((w, -x, -y, -z), target)
    if ew < 0.0:
        ex, ey, ez_ = -ex, -ey, -ez_
    return (2.0 * ex, 2.0 * ey, 2.0 * ez_)
