"""Control allocation: collective thrust and body torques -> rotor thrusts.

The mixing matrix is the pseudo-inverse of the airframe's allocation matrix,
which `sim/vehicle.py` derives from the model's rotor sites and gears. Motor
saturation is handled in PX4's order of priority: roll/pitch first (scaled
down only if their spread alone exceeds the rotor range), then collective
thrust (shifted to fit), then yaw (scaled down to what is left).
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
        fy = [y * yaw_nm for y in self._yaw_col]
        rp = [r * roll_nm + p * pitch_nm for r, p in zip(self._roll_col, self._pitch_col)]
        u = [t * thrust_n + x for t, x in zip(self._thrust_col, rp)]
        spread = max(rp) - min(rp)
        if spread > fmax:
            scale = fmax / spread
            u = [t * thrust_n + scale * x for t, x in zip(self._thrust_col, rp)]
            out.roll_pitch_saturated = True
        # Shift along the collective-thrust column so only the thrust changes.
        over = max((ui - fmax) / t for ui, t in zip(u, self._thrust_col))
        under = min(ui / t for ui, t in zip(u, self._thrust_col))
        shift = -over if over > 0.0 else (-under if under < 0.0 else 0.0)
        u = [ui + shift * t for ui, t in zip(u, self._thrust_col)]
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
