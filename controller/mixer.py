"""Control allocation: collective thrust and body torques -> rotor thrusts.

The mixing matrix is the pseudo-inverse of the airframe's allocation matrix,
which `sim/physics/vehicle.py` derives from the model's rotor sites and gears. Motor
saturation is handled in PX4's order of priority, airmode off (PX4's
default): roll/pitch first, scaled down only if their spread alone exceeds
the rotor range; then collective thrust, lowered when a rotor would exceed
its maximum; at the low end roll/pitch are scaled down rather than thrust
raised, so a vehicle spooling down on the ground never lifts to make torque;
yaw last, scaled to what is left.

`mix_into` is compiled (numba): the cascade's rate loop calls it every tick.
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def mix_into(mixer: np.ndarray, rotor_thrust_max_n: float, thrust_n: float, roll_nm: float, pitch_nm: float,
             yaw_nm: float, out: np.ndarray) -> tuple[bool, bool]:
    """Rotor thrusts into `out`; returns (roll/pitch saturated, yaw saturated)."""
    n = mixer.shape[0]
    fmax = rotor_thrust_max_n
    feasible = True
    for i in range(n):
        f = mixer[i, 0] * thrust_n + mixer[i, 1] * roll_nm + mixer[i, 2] * pitch_nm + mixer[i, 3] * yaw_nm
        out[i] = f
        if f < 0.0 or f > fmax:
            feasible = False
    if feasible:
        return False, False
    rp_saturated = False
    rp = np.empty(n)
    base = np.empty(n)
    for i in range(n):
        rp[i] = mixer[i, 1] * roll_nm + mixer[i, 2] * pitch_nm
        base[i] = mixer[i, 0] * thrust_n
    spread = rp.max() - rp.min()
    if spread > fmax:
        rp *= fmax / spread
        rp_saturated = True
    # Too much: lower the collective (along its column, so only thrust changes).
    over = -np.inf
    for i in range(n):
        over = max(over, (base[i] + rp[i] - fmax) / mixer[i, 0])
    if over > 0.0:
        for i in range(n):
            base[i] -= over * mixer[i, 0]
    # Too little: scale roll/pitch down until the lowest rotor is at zero.
    if (base + rp).min() < 0.0:
        scale = 1.0
        for i in range(n):
            if rp[i] < 0.0:
                scale = min(scale, max(base[i], 0.0) / -rp[i])
        rp *= scale
        rp_saturated = True
    lam = 1.0
    for i in range(n):
        u = base[i] + rp[i]
        y = mixer[i, 3] * yaw_nm
        if y > 0.0:
            lam = min(lam, (fmax - u) / y)
        elif y < 0.0:
            lam = min(lam, -u / y)
    lam = max(lam, 0.0)
    for i in range(n):
        out[i] = min(max(base[i] + rp[i] + lam * mixer[i, 3] * yaw_nm, 0.0), fmax)
    return rp_saturated, lam < 1.0
