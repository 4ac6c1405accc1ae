import numpy as np
import pytest

from controller.mixer import Mixer


def test_unsaturated_mix_is_exact(airframe):
    mixer = Mixer(airframe)
    cmd = np.array([15.0, 0.1, -0.2, 0.02])
    out = mixer.mix(*cmd)
    np.testing.assert_allclose(airframe.allocation @ np.asarray(out.thrusts_n), cmd, atol=1e-12)
    assert not out.roll_pitch_saturated and not out.yaw_saturated


def test_yaw_gives_way_first_and_roll_pitch_survive(airframe):
    mixer = Mixer(airframe)
    out = mixer.mix(30.0, 0.3, 0.0, 0.5)  # near full thrust: cannot have everything
    f = np.array(out.thrusts_n)
    assert np.all(f >= 0) and np.all(f <= 9.0)
    w = airframe.allocation @ f
    assert w[1] == pytest.approx(0.3)  # roll torque kept
    assert out.yaw_saturated and 0.0 <= w[3] < 0.5
    assert w[0] < 30.0  # thrust shifted down to make room


def test_roll_pitch_scaled_only_when_their_spread_exceeds_the_range(airframe):
    mixer = Mixer(airframe)
    out = mixer.mix(18.0, 3.0, 0.0, 0.0)  # 3 N m needs a 9.4 N spread per side: impossible
    f = np.array(out.thrusts_n)
    assert out.roll_pitch_saturated
    assert np.all(f >= -1e-12) and np.all(f <= 9.0 + 1e-12)
    w = airframe.allocation @ f
    assert w[1] > 0 and w[2] == pytest.approx(0.0, abs=1e-9)


def test_low_thrust_scales_roll_pitch_instead_of_raising_thrust(airframe):
    mixer = Mixer(airframe)
    out = mixer.mix(0.2, 0.2, 0.0, 0.0)  # airmode off: never lift to make torque
    f = np.array(out.thrusts_n)
    assert out.roll_pitch_saturated and np.all(f >= 0)
    w = airframe.allocation @ f
    assert w[0] == pytest.approx(0.2)
    assert 0.0 < w[1] < 0.2
    assert min(f) == pytest.approx(0.0, abs=1e-12)
    zero = np.array(mixer.mix(0.0, 0.1, -0.1, 0.01).thrusts_n)
    np.testing.assert_allclose(zero, 0.0, atol=1e-12)
