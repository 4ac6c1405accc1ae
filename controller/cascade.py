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
        self._thrust_max_fraction = v.thrust_max_fraction
        self._thrust_min_n = self._thrust_total_max * v.thrust_min_fraction
        self._vel_alpha = _lowpass_alpha(v.derivative_cutoff_hz, self._dt["velocity"])
        self._rate_alpha = _lowpass_alpha(gains.rate.derivative_cutoff_hz, self._dt["rate"])
        a = gains.attitude
        self._yaw_weight = a.yaw_weight
        # PX4 divides the yaw gain by the weight, so small yaw errors still see yaw_p.
        self._att_p = (a.roll_p, a.pitch_p, a.yaw_p / a.yaw_weight if a.yaw_weight > 1e-4 else 0.0)
        self._rate_max = tuple(math.radians(x) for x in (a.roll_rate_max_dps, a.pitch_rate_max_dps, a.yaw_rate_max_dps))
        r = gains.rate
        self._rate_gains = ((r.roll_p, r.pitch_p, r.yaw_p), (r.roll_i, r.pitch_i, r.yaw_i),
                            (r.roll_d, r.pitch_d, r.yaw_d), (r.roll_ff, r.pitch_ff, r.yaw_ff))
        self._rate_integral_max = r.integral_max_radps2
        self._dt_rate = self._dt["rate"]
        self._inv_dt_rate = 1.0 / self._dt_rate
        # Landing spools the collective down through this ceiling (fraction of max)
        # and, once the feet are down, stops pushing sideways (PX4 does the same on
        # ground contact): horizontal thrust zero, xy integrators frozen.
        self.thrust_ceiling_fraction = 1.0
        self.ground_contact = False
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
        self.rate_setpoint_radps = (0.0, 0.0, 0.0)
        self._rate_integral = (0.0, 0.0, 0.0)
        self._rate_prev: tuple[float, float, float] | None = None
        self._rate_dot_filtered = (0.0, 0.0, 0.0)
        self.torque_nm = (0.0, 0.0, 0.0)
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
        if self.ground_contact:
            fxy_max = 0.0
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
        if not self.ground_contact:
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
        w, x, y, z = estimate.quaternion_wxyz.tolist()
        if self.attitude_override is not None:
            qd, collective = self.attitude_override
            yaw_rate_ff = 0.0
        else:
            qd = self.attitude_setpoint_wxyz
            yaw_rate_ff = self.yaw_rate_setpoint_radps
            fx, fy, fz = self.thrust_vector_n
            # Thrust along the current body z only: no altitude sag while tilting.
            collective = (fx * 2.0 * (x * z + w * y) + fy * 2.0 * (y * z - w * x)
                          + fz * (1.0 - 2.0 * (x * x + y * y)))
            fmax = self._thrust_total_max * min(self._thrust_max_fraction, self.thrust_ceiling_fraction)
            collective = min(max(collective, min(self._thrust_min_n, fmax)), fmax)
        self.collective_thrust_n = collective

        ex, ey, ez = _attitude_error(w, x, y, z, qd, self._yaw_weight)
        kx, ky, kz = self._att_p
        rx, ry, rz = kx * ex, ky * ey, kz * ez
        if yaw_rate_ff:
            # World z expressed in the body frame carries the yaw rate feed-forward.
            rx += 2.0 * (x * z - w * y) * yaw_rate_ff
            ry += 2.0 * (y * z + w * x) * yaw_rate_ff
            rz += (1.0 - 2.0 * (x * x + y * y)) * yaw_rate_ff
        mx, my, mz = self._rate_max
        self.rate_setpoint_radps = (min(max(rx, -mx), mx), min(max(ry, -my), my), min(max(rz, -mz), mz))

    # --- body-rate loop and mixer ------------------------------------------
    def update_rate(self, estimate: StateEstimate) -> list[float]:
        """Returns the rotor thrust commands (N), one per rotor."""
        wx, wy, wz = estimate.body_rate_radps.tolist()
        sx, sy, sz = self.rate_override if self.rate_override is not None else self.rate_setpoint_radps
        if self._rate_prev is None:
            self._rate_prev = (wx, wy, wz)
        px, py, pz = self._rate_prev
        self._rate_prev = (wx, wy, wz)
        a, inv_dt, dt = self._rate_alpha, self._inv_dt_rate, self._dt_rate
        dx, dy, dz = self._rate_dot_filtered
        dx += a * ((wx - px) * inv_dt - dx)
        dy += a * ((wy - py) * inv_dt - dy)
        dz += a * ((wz - pz) * inv_dt - dz)
        self._rate_dot_filtered = (dx, dy, dz)
        ex, ey, ez = sx - wx, sy - wy, sz - wz
        (kpx, kpy, kpz), (kix, kiy, kiz), (kdx, kdy, kdz), (kfx, kfy, kfz) = self._rate_gains
        ix_, iy_, iz_ = self._rate_integral
        ax = kpx * ex + ix_ - kdx * dx + kfx * sx
        ay = kpy * ey + iy_ - kdy * dy + kfy * sy
        az = kpz * ez + iz_ - kdz * dz + kfz * sz
        # Integrate only axes the mixer could deliver last tick (anti-windup).
        sat_rp, sat_yaw = self._saturation
        lim = self._rate_integral_max
        if not sat_rp:
            ix_ = min(max(ix_ + kix * ex * dt, -lim), lim)
            iy_ = min(max(iy_ + kiy * ey * dt, -lim), lim)
        if not sat_yaw:
            iz_ = min(max(iz_ + kiz * ez * dt, -lim), lim)
        self._rate_integral = (ix_, iy_, iz_)
        jx, jy, jz = self._inertia
        # Gyroscopic term w x (I w) makes the loop see a decoupled double integrator.
        tx = jx * ax + (jz - jy) * wy * wz
        ty = jy * ay + (jx - jz) * wz * wx
        tz = jz * az + (jy - jx) * wx * wy
        self.torque_nm = (tx, ty, tz)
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


def _attitude_error(w: float, x: float, y: float, z: float, qd, yaw_weight: float) -> tuple[float, float, float]:
    """PX4's AttitudeControl: the reduced (tilt) attitude first, yaw blended in by `yaw_weight`.

    q = (w, x, y, z) is the attitude, qd the target. Returns 2 imag(q^-1 q_t),
    the body-frame rotation (rad) that takes q to the weighted target q_t.
    Written out in floats: this runs at the attitude rate.
    """
    dw, dx, dy, dz = qd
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
    half = yaw_weight * math.acos(min(mw, 1.0)) if mz >= 0.0 else -yaw_weight * math.acos(min(mw, 1.0))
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
