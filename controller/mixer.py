"""Control allocation: collective thrust and body torques -> rotor thrusts.

The mixing matrix is the pseudo-inverse of the airframe's allocation matrix,
which `sim/vehicle.py` derives from the model's rotor sites and gears. Motor
saturation is handled in PX4's order of priority, airmode off (PX4's
default): roll/pitch first, scaled down only if their spread alone exceeds
the rotor range; then collective thrust, lowered when a rotor would exceed
its maximum; at the low end roll/pitch are scaled down rather than thrust
raised, so a vehicle spooling down on the ground never lifts to make torque;
yaw last, scaled to what is left.
"""
from __future__ import annotations

from dataclasses import dataclass

from controller.state import Airframe


@dataclass
class MixerOutput:
    thrusts_n: list[float]
    roll_pitch_saturated: bool = False
    yaw_saturated: bool = False


class Mixer:
    def __init__(self, airframe: Airframe) -> None:
        mixer = airframe.mixer
        self.n_rotors = airframe.n_rotors
        # Plain floats: the mixer runs every rate-loop tick, where numpy's
        # per-call overhead on 4-vectors costs more than the arithmetic.
        self._rows = tuple(tuple(float(v) for v in row) for row in mixer)
        self._thrust_col = [float(v) for v in mixer[:, 0]]
        self._roll_col = [float(v) for v in mixer[:, 1]]
        self._pitch_col = [float(v) for v in mixer[:, 2]]
        self._yaw_col = [float(v) for v in mixer[:, 3]]
        self.rotor_thrust_max_n = float(airframe.rotor_thrust_max_n)
        self.output = MixerOutput([0.0] * self.n_rotors)

    def mix(self, thrust_n: float, roll_nm: float, pitch_nm: float, yaw_nm: float) -> MixerOutput:
        f = [t * thrust_n + r * roll_nm + p * pitch_nm + y * yaw_nm for t, r, p, y in self._rows]
        out = self.output
        if min(f) >= 0.0 and max(f) <= self.rotor_thrust_max_n:
            out.thrusts_n = f
            out.roll_pitch_saturated = out.yaw_saturated = False
            return out
        return self._desaturate(thrust_n, roll_nm, pitch_nm, yaw_nm)

    def _desaturate(self, thrust_n: float, roll_nm: float, pitch_nm: float, yaw_nm: float) -> MixerOutput:
        fmax = self.rotor_thrust_max_n
        out = self.output
        out.roll_pitch_saturated = False
        rp = [r * roll_nm + p * pitch_nm for r, p in zip(self._roll_col, self._pitch_col)]
        spread = max(rp) - min(rp)
        if spread > fmax:
            rp = [x * fmax / spread for x in rp]
            out.roll_pitch_saturated = True
        base = [t * thrust_n for t in self._thrust_col]
        # Too much: lower the collective (along its column, so only thrust changes).
        over = max((b + x - fmax) / t for b, x, t in zip(base, rp, self._thrust_col))
        if over > 0.0:
            base = [b - over * t for b, t in zip(base, self._thrust_col)]
        # Too little: scale roll/pitch down until the lowest rotor is at zero.
        if min(b + x for b, x in zip(base, rp)) < 0.0:
            scale = min((max(b, 0.0) / -x for b, x in zip(base, rp) if x < 0.0), default=1.0)
            rp = [scale * x for x in rp]
            out.roll_pitch_saturated = True
        u = [b + x for b, x in zip(base, rp)]
        fy = [y * yaw_nm for y in self._yaw_col]
        lam = 1.0
        for ui, y in zip(u, fy):
            if y > 0.0:
                lam = min(lam, (fmax - ui) / y)
            elif y < 0.0:
                lam = min(lam, -ui / y)
        lam = max(lam, 0.0)
        out.yaw_saturated = lam < 1.0
        out.thrusts_n = [min(max(ui + lam * y, 0.0), fmax) for ui, y in zip(u, fy)]
        return out
