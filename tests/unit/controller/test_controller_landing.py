import numpy as np
import pytest

from controller.landing import Descent, DescentProfile, DetectorConfig, LandingStage, TouchdownDetector


def feed(det, duration_s, dt=0.01, t0=0.0, **signals):
    t = t0
    stages = []
    while t < t0 + duration_s - 1e-12:
        stages.append(det.update(t, signals["thrust"], signals["velocity"], signals["vz_sp"], signals["rate"]))
        t += dt
    return t, stages


def test_stages_need_their_hold_times_and_reset():
    det = TouchdownDetector()
    on_ground = dict(thrust=0.8, velocity=(0, 0, 0.01), vz_sp=-0.3, rate=(0, 0, 0))
    t, stages = feed(det, 0.15, **on_ground)
    assert set(stages) == {LandingStage.FLYING}
    t, stages = feed(det, 0.2, t0=t, **on_ground)
    assert stages[-1] == LandingStage.GROUND_CONTACT
    t, stages = feed(det, 1.0, t0=t, **on_ground)
    assert LandingStage.LANDED not in stages  # thrust never spooled down
    t, stages = feed(det, 0.05, t0=t, **{**on_ground, "velocity": (0, 0, -0.5)})
    assert stages[-1] == LandingStage.FLYING
    low = {**on_ground, "thrust": 0.2}
    t, stages = feed(det, 1.0, t0=t, **low)
    assert stages[-1] == LandingStage.LANDED and det.landed
    cfg = DetectorConfig()
    assert det.landed_time_s == pytest.approx(t - 1.0 + cfg.ground_contact_hold_s + cfg.maybe_landed_hold_s
                                              + cfg.landed_hold_s, abs=0.011)


@pytest.mark.parametrize("signals", [
    dict(thrust=0.2, velocity=(0, 0, -1.5), vz_sp=-1.5, rate=(0, 0, 0)),  # fast descent
    dict(thrust=0.2, velocity=(0, 0, 0.0), vz_sp=0.0, rate=(0, 0, 0)),  # hovering, no descent asked
    dict(thrust=0.2, velocity=(2.0, 0, 0.0), vz_sp=-0.3, rate=(0, 0, 0)),  # moving sideways
    dict(thrust=1.0, velocity=(0, 0, 0.0), vz_sp=-0.3, rate=(0, 0, 0)),  # holding itself up
    dict(thrust=0.2, velocity=(0, 0, 0.0), vz_sp=-0.3, rate=(1.0, 0, 0)),  # rotating
])
def test_never_lands_in_flight_like_conditions(signals):
    det = TouchdownDetector()
    _, stages = feed(det, 10.0, **signals)
    assert LandingStage.LANDED not in stages


def test_descent_profile_is_smooth_then_slow_then_presses():
    profile = DescentProfile(fast_speed_mps=1.0, slow_speed_mps=0.3, slow_height_m=0.8, press_depth_m=0.3)
    d = Descent([1.0, 2.0], 5.0, 0.21, 100.0, profile)
    t = np.linspace(100.0, d.expected_contact_time_s + 3, 5000)
    z = np.array([d.sample(s).position_m[2] for s in t])
    vz = np.array([d.sample(s).velocity_mps[2] for s in t])
    assert np.all(np.diff(z) <= 1e-12)
    assert vz.min() >= -1.0 - 1e-9
    slow = t >= d.slow_start_time_s
    assert np.all(vz[slow & (z > 0.21 - 0.3 + 1e-9)] == pytest.approx(-0.3))
    assert d.sample(d.slow_start_time_s).position_m[2] == pytest.approx(0.21 + 0.8)
    assert z[-1] == pytest.approx(0.21 - 0.3)
    assert d.sample(d.expected_contact_time_s).position_m[2] == pytest.approx(0.21)
    np.testing.assert_allclose(d.sample(101.0).position_m[:2], [1.0, 2.0])
