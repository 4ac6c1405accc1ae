import numpy as np
import pytest

from controller.mixer import mix_into


def mix(airframe, thrust_n, roll_nm, pitch_nm, yaw_nm):
    out = np.empty(airframe.n_rotors)
    saturated = mix_into(np.ascontiguousarray(airframe.mixer), airframe.rotor_thrust_max_n, thrust_n, roll_nm,
                         pitch_nm, yaw_nm, out)
    return out, saturated


def test_unsaturated_mix_is_exact(airframe):
    cmd = np.array([15.0, 0.1, -0.2, 0.02])
    f, (rp_sat, yaw_sat) = mix(airframe, *cmd)
    np.testing.assert_allclose(airframe.allocation @ f, cmd, atol=1e-12)
    assert not rp_sat and not yaw_sat


def test_yaw_gives_way_first_and_roll_pitch_survive(airframe):
    f, (rp_sat, yaw_sat) = mix(airframe, 30.0, 0.3, 0.0, 0.5)  # near full thrust: cannot have everything
    assert np.all(f >= 0) and np.all(f <= 9.0)
    w = airframe.allocation @ f
    assert w[1] == pytest.approx(0.3)  # roll torque kept
    assert yaw_sat and not rp_sat and 0.0 <= w[3] < 0.5
    assert w[0] < 30.0  # thrust lowered to make room


def test_roll_pitch_scaled_only_when_their_spread_exceeds_the_range(airframe):
    f, (rp_sat, _) = mix(airframe, 18.0, 3.0, 0.0, 0.0)  # 3 N m needs a 9.4 N spread per side: impossible
    assert rp_sat
    assert np.all(f >= -1e-12) and np.all(f <= 9.0 + 1e-12)
    w = airframe.allocation @ f
    assert w[1] > 0 and w[2] == pytest.approx(0.0, abs=1e-9)


def test_low_thrust_scales_roll_pitch_instead_of_raising_thrust(airframe):
    f, (rp_sat, _) = mix(airframe, 0.2, 0.2, 0.0, 0.0)  # airmode off: never lift to make torque
    assert rp_sat and np.all(f >= 0)
    w = airframe.allocation @ f
    assert w[0] == pytest.approx(0.2)
    assert 0.0 < w[1] < 0.2
    assert min(f) == pytest.approx(0.0, abs=1e-12)
    zero, _ = mix(airframe, 0.0, 0.1, -0.1, 0.01)
    np.testing.assert_allclose(zero, 0.0, atol=1e-12)
