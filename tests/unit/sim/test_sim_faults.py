"""Injected faults (sim/faults/): the `[[faults]]` reader, the injection in the lidar and the compiled loop,
and the monitors on signals made here (docs/faults.md)."""
import math

import numpy as np
import pytest

from sim.faults.detect import (Airframe, DriftMonitor, GustMonitor, MonitorConfig, MotorMonitor, ground_offset,
                               lidar_returns)
from sim.faults.inject import LidarFaults, physics_table
from sim.faults.kinds import EstimateDrift, GustBurst, LidarBias, LidarDropout, MotorDegraded
from sim.physics.flight import AIR_DENSITY_KGPM3, Flight
from sim.physics.vehicle import load_scene
from sim.world.scenario import ScenarioError, parse_scenario

CONFIG = MonitorConfig()
AIRFRAME = Airframe(mass_kg=1.5, gravity_mps2=9.81, rotor_thrust_max_n=9.0, rotors=4, drag_area_m2=0.05,
                    air_density_kgpm3=AIR_DENSITY_KGPM3)
HOVER_N = 1.5 * 9.81 / 4


# ------------------------------------------------------------------ the reader
def test_each_kind_reads_with_its_defaults(raw):
    raw["faults"] = [{"kind": "lidar_dropout", "start_s": 3},
                     {"kind": "lidar_bias", "start_s": 0, "end_s": 9.5, "bias_m": -0.3},
                     {"kind": "motor_degraded", "start_s": 10, "motor": 3, "efficiency": 0.0},
                     {"kind": "estimate_drift", "start_s": 1, "drift_mps": [0.1, -0.2, 0]},
                     {"kind": "gust_burst", "start_s": 2, "end_s": 4, "speed_mps": [5, -1]}]
    faults = parse_scenario(raw, source="s.toml").faults
    assert faults == (LidarDropout(3.0, None, 1.0), LidarBias(0.0, 9.5, -0.3), MotorDegraded(10.0, None, 3, 0.0),
                      EstimateDrift(1.0, None, (0.1, -0.2, 0.0)), GustBurst(2.0, 4.0, (5.0, -1.0)))
    assert faults[1].active(0.0) and faults[1].active(9.4) and not faults[1].active(9.5)
    assert faults[0].active(1e9) and not faults[0].active(2.9)


def test_no_faults_table_is_no_faults(raw):
    assert parse_scenario(raw, source="s.toml").faults == ()


@pytest.mark.parametrize("fault, key, words", [
    ({"kind": "motor_degraded", "start_s": 1, "motor": 4, "efficiency": 0.5}, "faults[0].motor", "above the maximum 3"),
    ({"kind": "motor_degraded", "start_s": 1, "motor": 1.0, "efficiency": 0.5}, "faults[0].motor", "integer"),
    ({"kind": "motor_degraded", "start_s": 1, "motor": 1}, "faults[0].efficiency", "required"),
    ({"kind": "motor_degraded", "start_s": 1, "motor": 1, "efficiency": math.nan}, "faults[0].efficiency", "finite"),
    ({"kind": "motor_degraded", "start_s": 1, "motor": 1, "efficiency": 1.2}, "faults[0].efficiency", "maximum"),
    ({"kind": "lidar_dropout", "start_s": 1, "fraction": -0.1}, "faults[0].fraction", "minimum"),
    ({"kind": "lidar_dropout", "start_s": 1, "fraction": "all"}, "faults[0].fraction", "expected a number"),
    ({"kind": "lidar_dropout", "start_s": 5, "end_s": 5}, "faults[0].end_s", "not after start_s"),
    ({"kind": "lidar_dropout", "start_s": -1}, "faults[0].start_s", "minimum"),
    ({"kind": "lidar_dropout", "start_s": 301}, "faults[0].start_s", "maximum"),
    ({"kind": "lidar_dropout"}, "faults[0].start_s", "required"),
    ({"start_s": 1}, "faults[0].kind", "required"),
    ({"kind": "lidar_stuck", "start_s": 1}, "faults[0].kind", "not one of"),
    ({"kind": "lidar_dropout", "start_s": 1, "bias_m": 1}, "faults[0].bias_m", "only for kind = 'lidar_bias'"),
    ({"kind": "lidar_dropout", "start_s": 1, "colour": 1}, "faults[0].colour", "unknown key"),
    ({"kind": "estimate_drift", "start_s": 1, "drift_mps": [1, 2]}, "faults[0].drift_mps", "3 numbers"),
    ({"kind": "estimate_drift", "start_s": 1, "drift_mps": [1, 2, math.inf]}, "faults[0].drift_mps", "finite"),
    ({"kind": "gust_burst", "start_s": 1, "speed_mps": [40, 0]}, "faults[0].speed_mps", "[-30.0, 30.0]"),
    ({"kind": "lidar_bias", "start_s": 1, "bias_m": True}, "faults[0].bias_m", "expected a number"),
])
def test_a_bad_fault_is_one_line_naming_file_and_key(raw, fault, key, words):
    raw["faults"] = [fault]
    with pytest.raises(ScenarioError) as err:
        parse_scenario(raw, source="some/file.toml")
    msg = str(err.value)
    assert msg.startswith(f"some/file.toml: {key}: ") and words in msg and "\n" not in msg


def test_faults_must_be_an_array_of_tables(raw):
    raw["faults"] = {"kind": "lidar_dropout", "start_s": 1}
    with pytest.raises(ScenarioError, match=r"^s.toml: faults: expected an array of tables"):
        parse_scenario(raw, source="s.toml")


def test_a_detection_delay_needs_faults(raw):
    raw["expect"] = {"outcome": "landed", "max_detection_delay_s": 2.0}
    with pytest.raises(ScenarioError, match=r"^s.toml: expect.max_detection_delay_s: "):
        parse_scenario(raw, source="s.toml")
    raw["faults"] = [{"kind": "lidar_dropout", "start_s": 1}]
    raw["expect"]["outcome"] = "emergency_landed"
    assert parse_scenario(raw, source="s.toml").expect.max_detection_delay_s == 2.0


# ------------------------------------------------------------------ injection
def test_the_loop_gets_only_the_flight_faults():
    table = physics_table((LidarDropout(0.0), MotorDegraded(2.0, None, 1, 0.6), EstimateDrift(1.0, 3.0, (0.1, 0.2, 0.3)),
                           GustBurst(4.0, 5.0, (6.0, 7.0))))
    np.testing.assert_array_equal(table, [[1, 2, math.inf, 1, 0.6, 0], [2, 1, 3, 0.1, 0.2, 0.3], [3, 4, 5, 6, 7, 0]])
    assert physics_table((LidarBias(0.0, None, 1.0),)).shape == (0, 6)


def test_lidar_faults_lose_beams_and_bias_ranges_only_while_active():
    faults = LidarFaults((LidarDropout(1.0, 2.0, 0.5), LidarBias(3.0, None, 0.4)), 0.1, 30.0, seed=1)
    hit, dist = np.ones(10000, bool), np.full(10000, 5.0)
    faults(0.5, hit, dist)
    assert hit.all() and (dist == 5.0).all()
    faults(1.5, hit, dist)
    assert 0.47 < hit.mean() < 0.53 and (dist == 5.0).all()
    hit[:], dist[:] = True, 29.8
    dist[:10] = 5.0
    faults(3.0, hit, dist)
    assert hit[:10].all() and not hit[10:].any()  # pushed beyond the maximum range: no return
    np.testing.assert_allclose(dist[:10], 5.4)
    assert LidarFaults.of((MotorDegraded(0.0, None, 0, 0.5),), None, 0) is None


def _hover(faults=None, seconds=6.0):
    model, data = load_scene()
    flight = Flight.build(model, data, faults=faults)
    flight.hover(data.xpos[flight.vehicle.body_id].copy(), seconds)
    return flight, model, data


def test_a_degraded_rotor_gives_its_efficiency_of_the_command_and_the_cascade_commands_more():
    flight, model, data = _hover(physics_table((MotorDegraded(1.0, None, 2, 0.6),)))
    command = flight.cascade.thrusts_n
    force = data.actuator_force[flight.vehicle.actuator_ids]
    assert force[2] == pytest.approx(0.6 * command[2], rel=1e-3)
    np.testing.assert_allclose(force, HOVER_N, rtol=0.02)  # the vehicle still hovers, balanced
    assert command[2] == pytest.approx(HOVER_N / 0.6, rel=0.03)


def test_a_drift_moves_the_estimate_off_the_truth_at_its_rate_and_ends():
    flight, model, data = _hover(physics_table((EstimateDrift(1.0, 5.0, (0.2, -0.1, 0.05)),)), seconds=4.0)
    error = flight.estimate.position_m - data.xpos[flight.vehicle.body_id]
    np.testing.assert_allclose(error, np.array([0.2, -0.1, 0.05]) * 3.0, atol=0.01)
    flight.hover(flight.setpoint.position_m, 2.0)
    assert np.linalg.norm(flight.estimate.position_m - data.xpos[flight.vehicle.body_id]) < 1e-6


def test_a_gust_burst_blows_in_still_air_between_its_times():
    flight, model, data = _hover(physics_table((GustBurst(1.0, 3.0, (5.0, -2.0)),)), seconds=2.0)
    np.testing.assert_array_equal(flight.wind_mps[:2], [5.0, -2.0])
    flight.hover(flight.setpoint.position_m, 1.5)
    np.testing.assert_array_equal(flight.wind_mps[:2], [0.0, 0.0])


def test_faults_not_yet_active_fly_as_no_faults_to_the_bit():
    later = physics_table((MotorDegraded(50.0, None, 0, 0.5), EstimateDrift(50.0, None, (1, 1, 1))))
    a, _, data_a = _hover(None, 3.0)
    b, _, data_b = _hover(later, 3.0)
    np.testing.assert_array_equal(data_a.qpos, data_b.qpos)
    np.testing.assert_array_equal(a.estimate.packed, b.estimate.packed)


# ------------------------------------------------------------------ the monitors
def _commands(n, per_rotor):
    rng = np.random.default_rng(0)
    return np.asarray(per_rotor, float) + rng.normal(0.0, 0.05, (n, 4))


def test_the_motor_monitor_reads_a_weak_rotor_and_the_thrust_left():
    t = np.arange(300) * 0.01
    monitor = MotorMonitor(CONFIG, AIRFRAME)
    assert monitor.add(t[:150], _commands(150, [HOVER_N] * 4), True) is None
    weak = monitor.add(t[150:], _commands(150, [HOVER_N, HOVER_N, HOVER_N / 0.7, HOVER_N]), True)
    assert weak is not None and weak.values["motor"] == 2
    assert weak.values["efficiency"] == pytest.approx(0.7, abs=0.03)
    assert weak.values["thrust_to_weight"] == pytest.approx(4 * 0.7 * 9.0 / (1.5 * 9.81), rel=0.05)
    assert weak.values["go_on"]
    # noticed once the window and the hold have passed, not before
    assert 1.5 + 0.5 <= weak.t_s <= 1.5 + CONFIG.motor_window_s + CONFIG.motor_hold_s
    dead = MotorMonitor(CONFIG, AIRFRAME).add(t, _commands(300, [HOVER_N, HOVER_N / 0.45, HOVER_N, HOVER_N]), True)
    assert dead.values["motor"] == 1 and not dead.values["go_on"]


class _History:  # the monitors' sample windows before the batched kernels (the references')
    """The last `keep` samples of one signal, (n, k) float rows."""

    def __init__(self, width: int, keep: int) -> None:
        self.rows = np.zeros((0, width))
        self.keep = keep

    def extend(self, new: np.ndarray) -> tuple[np.ndarray, int]:
        """All kept rows with `new` appended, and where `new` starts in them."""
        rows = np.ascontiguousarray(np.concatenate([self.rows, new]))  # C order: the kernels' one layout
        self.rows = rows[-self.keep:]
        return rows, rows.shape[0] - new.shape[0]


class _MotorMonitorOneByOne(MotorMonitor):
    """The motor monitor as it called its kernels one by one (before `kernels.motor_batch`): the reference."""

    def __init__(self, config, airframe):
        super().__init__(config, airframe)
        self.thrust, self.valid = _History(airframe.rotors, self.n + 1), _History(1, self.n + 1)

    def add(self, t_s, thrust_n, flying):
        from sim.faults import kernels

        rows, start = self.thrust.extend(thrust_n)
        valid_rows, _ = self.valid.extend(np.broadcast_to(np.asarray(flying, float), (thrust_n.shape[0],))[:, None])
        if self.detected is not None:
            return None
        means, ok = kernels.window_means(rows, valid_rows[:, 0] > 0.5, self.n, start)
        ratio = kernels.motor_ratios(means, ok)
        if ratio.size:
            self.largest_ratio = max(self.largest_ratio, float(ratio.max()))
        at, self.run = kernels.first_held(ratio.max(axis=1) > self.c.motor_ratio, self.run, self.hold)
        if at < 0:
            return None
        self.detected = (int(np.argmax(ratio[at])), float(t_s[at]), means[at].tobytes(), ratio[at].tobytes())
        return self.detected


def test_the_batched_motor_monitor_gives_the_numbers_of_its_kernels_one_by_one():
    # Random streams in random batches (a sample alone, as a Python tick gives one, or many), ground and
    # flight mixed, a rotor weakening at a random time in most: the largest ratio, the run and each
    # detection's time, rotor and numbers equal to the bit.
    rng = np.random.default_rng(29)
    found = 0
    for stream in range(60):
        n = int(rng.integers(200, 600))
        t = np.arange(n) * 0.01
        thrust = HOVER_N * (1.0 + rng.normal(0.0, 0.05, (n, 4)))
        if stream % 4:
            at = int(rng.integers(0, 0.6 * n))
            thrust[at:, int(rng.integers(0, 4))] /= rng.uniform(0.4, 0.9)
        flying = np.ones(n, bool)
        if stream % 3 == 0:  # on the ground for a while: the windows over it are not judged
            lo = int(rng.integers(0, n))
            flying[lo:lo + int(rng.integers(1, 150))] = False
        new, old = MotorMonitor(CONFIG, AIRFRAME), _MotorMonitorOneByOne(CONFIG, AIRFRAME)
        i = 0
        while i < n:
            k = 1 if rng.random() < 0.3 else int(rng.integers(1, 80))
            batch = slice(i, min(n, i + k))
            scalar = rng.random() < 0.2
            fly = bool(flying[i]) if scalar else flying[batch]
            got = new.add(t[batch], thrust[batch], fly)
            want = old.add(t[batch], thrust[batch], fly)
            assert (got is None) == (want is None)
            if got is not None:
                found += 1
                motor, t_s, means, ratio = want
                assert (got.values["motor"], got.t_s) == (motor, t_s)
                efficiency = float(np.delete(np.frombuffer(means), motor).mean() / np.frombuffer(means)[motor])
                assert got.values["efficiency"] == efficiency
            assert (new.largest_ratio, new.run) == (old.largest_ratio, old.run)
            i = batch.stop
    assert found > 20


class _DriftMonitorOneByOne(DriftMonitor):
    """The drift monitor as it called its kernels one by one (before `kernels.drift_batch`): the reference."""

    def __init__(self, config):
        super().__init__(config)
        self.samples = _History(7, self.n + self.m + 1)

    def add(self, t_s, position_m, velocity_mps):
        from sim.faults import kernels

        rows, start = self.samples.extend(np.column_stack([t_s, position_m, velocity_mps]))
        if self.detected is not None:
            return None
        t = rows[:, 0]
        first = max(start, self.n + self.m - 1)
        if first >= len(t):
            return None
        rate, speed = kernels.drift_rates(t, rows[:, 1:4], rows[:, 4:7], self.n, self.m, first)
        if speed.size:
            self.largest_mps = max(self.largest_mps, float(speed.max()))
        at, self.run = kernels.first_held(speed > self.c.drift_mps, self.run, self.hold)
        if at < 0:
            return None
        self.detected = (float(t[first + at]), rate[at].tobytes())
        return self.detected


def test_the_batched_drift_monitor_gives_the_numbers_of_its_kernels_one_by_one():
    # A fix drifting from a random time in most streams, a vehicle manoeuvring in all, in random batches:
    # the largest rate, the run and each detection's time and rate equal to the bit.
    rng = np.random.default_rng(31)
    found = 0
    for stream in range(60):
        n = int(rng.integers(150, 700))
        t = np.arange(n) * 0.01 + rng.uniform(0.0, 5.0)
        velocity = np.cumsum(rng.normal(0.0, 0.05, (n, 3)), axis=0)
        position = np.cumsum(velocity * 0.01, axis=0) + rng.normal(0.0, 0.01, (n, 3))
        if stream % 4:
            at = int(rng.integers(0, 0.6 * n))
            position[at:] += np.outer(t[at:] - t[at], rng.normal(0.0, 0.4, 3))
        new, old = DriftMonitor(CONFIG), _DriftMonitorOneByOne(CONFIG)
        i = 0
        while i < n:
            batch = slice(i, min(n, i + (1 if rng.random() < 0.3 else int(rng.integers(1, 80)))))
            got = new.add(t[batch], position[batch], velocity[batch])
            want = old.add(t[batch], position[batch], velocity[batch])
            assert (got is None) == (want is None)
            if got is not None:
                found += 1
                assert (got.t_s, np.array(got.values["drift_mps"]).tobytes()) == want
            assert (new.largest_mps, new.run) == (old.largest_mps, old.run)
            i = batch.stop
    assert found > 20


def test_the_motor_monitor_ignores_a_yaw_a_roll_and_the_ground():
    t = np.arange(400) * 0.01
    yaw = [1.3 * HOVER_N, 1.3 * HOVER_N, 0.7 * HOVER_N, 0.7 * HOVER_N]  # one spin direction up, the other down
    roll = [1.3 * HOVER_N, 0.7 * HOVER_N, 0.7 * HOVER_N, 1.3 * HOVER_N]
    for pattern in (yaw, roll):
        assert MotorMonitor(CONFIG, AIRFRAME).add(t, _commands(400, pattern), True) is None
    assert MotorMonitor(CONFIG, AIRFRAME).add(t, _commands(400, [0.1, 0.1, 2.0, 0.1]), False) is None


def _integrated(t, velocity, drift=(0.0, 0.0, 0.0), start_s=0.0, sigma=0.02, seed=1):
    rng = np.random.default_rng(seed)
    position = np.cumsum(velocity * 0.01, axis=0)
    position += np.outer(np.maximum(t - start_s, 0.0), drift) + 0.3  # a constant bias is no drift
    return position + rng.normal(0, sigma, position.shape), velocity + rng.normal(0, sigma, velocity.shape)


def test_the_drift_monitor_finds_a_position_fix_drifting_and_not_a_manoeuvring_vehicle():
    t = np.arange(1500) * 0.01
    velocity = np.column_stack([3 * np.sin(t), 2 * np.cos(0.5 * t), 0.5 * np.sin(2 * t)])
    position, v = _integrated(t, velocity)
    assert DriftMonitor(CONFIG).add(t, position, v) is None
    position, v = _integrated(t, velocity, drift=(0.3, 0.0, 0.0), start_s=8.0)
    monitor = DriftMonitor(CONFIG)
    found = [monitor.add(t[i:i + 25], position[i:i + 25], v[i:i + 25]) for i in range(0, 1500, 25)]
    found = [d for d in found if d is not None]
    assert len(found) == 1 and found[0].kind == "estimate_drift"
    assert 8.0 < found[0].t_s < 8.0 + 2.5
    assert found[0].values["drift_mps"][0] > 0.15 and abs(found[0].values["drift_mps"][1]) < 0.05


def _drag_signals(t, wind_xy, velocity_xy=None):
    """The accelerometer's body x/y of a level vehicle in a wind: drag / mass."""
    velocity_xy = np.zeros_like(wind_xy) if velocity_xy is None else velocity_xy
    rel = wind_xy - velocity_xy
    drag = 0.5 * AIR_DENSITY_KGPM3 * 0.05 * np.linalg.norm(rel, axis=1, keepdims=True) * rel
    force = np.column_stack([drag / 1.5, np.full(len(t), 9.81)])
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (len(t), 1))
    velocity = np.column_stack([velocity_xy, np.zeros(len(t))])
    return velocity, quat, force


def test_the_wind_estimate_is_the_air_the_drag_says():
    t = np.arange(5) * 0.01
    wind = np.tile([3.0, -4.0], (5, 1))
    velocity, quat, force = _drag_signals(t, wind, velocity_xy=np.tile([0.5, 0.2], (5, 1)))
    np.testing.assert_allclose(GustMonitor(CONFIG, AIRFRAME).wind_estimate(velocity, quat, force), wind, atol=1e-9)


def test_the_gust_monitor_finds_a_burst_and_its_end_but_not_a_steady_or_gusty_wind():
    t = np.arange(6000) * 0.01
    rng = np.random.default_rng(4)
    gusty = np.column_stack([4.0 + np.convolve(rng.normal(0, 1.5, 6000), np.ones(50) / 7, "same"),
                             np.convolve(rng.normal(0, 1.5, 6000), np.ones(50) / 7, "same")])
    assert GustMonitor(CONFIG, AIRFRAME).add(t, *_drag_signals(t, gusty), True) is None
    burst = np.tile([2.0, 0.0], (6000, 1))
    burst[(t >= 30.0) & (t < 35.0)] += [0.0, 7.0]
    monitor = GustMonitor(CONFIG, AIRFRAME)
    found = [monitor.add(t[i:i + 25], *_drag_signals(t[i:i + 25], burst[i:i + 25]), True) for i in range(0, 6000, 25)]
    found = [d for d in found if d is not None]
    assert len(found) == 1 and 30.0 < found[0].t_s < 31.5
    assert found[0].values["gust_mps"][1] > 3.0
    assert not monitor.active and 35.0 < found[0].values["passed_s"] < 39.0
    # at cruise speed the samples do not count (no wind model, no drag: the estimate is the ground speed)
    fast = GustMonitor(CONFIG, AIRFRAME)
    v = np.tile([8.0, 0.0], (6000, 1))
    v[t > 30] = 0.0
    assert fast.add(t, np.column_stack([v, np.zeros(6000)]), np.tile([1.0, 0, 0, 0], (6000, 1)),
                    np.tile([0.0, 0.0, 9.81], (6000, 1)), True) is None


def test_the_lidar_return_share_counts_the_beams_aimed_down():
    angles = np.radians(np.linspace(-135, 135, 1081))
    ranges = np.where(np.abs(angles) < np.radians(80), 5.0, np.nan)  # the sky gives nothing back
    assert lidar_returns(ranges, angles, CONFIG) == 1.0
    ranges[::2] = np.nan
    assert lidar_returns(ranges, angles, CONFIG) == pytest.approx(0.5, abs=0.01)


class _Plane:
    def heights_at(self, xy):
        return 0.1 * np.asarray(xy)[:, 0]


def test_the_ground_offset_is_the_ring_outside_the_pad_against_the_map():
    rng = np.random.default_rng(2)
    xy = rng.uniform(-12, 12, (20000, 2))
    z = 0.1 * xy[:, 0] - 0.4 + rng.normal(0, 0.01, 20000)
    crate = np.hypot(xy[:, 0], xy[:, 1]) < 1.0
    z[crate] += 0.8  # the site's contents are inside the pad, not counted
    offset, n = ground_offset(np.column_stack([xy, z]), (0.0, 0.0), 3.0, _Plane(), CONFIG)
    assert offset == pytest.approx(-0.4, abs=0.01) and n > 5000
    assert ground_offset(np.zeros((0, 3)), (0.0, 0.0), 3.0, _Plane(), CONFIG)[1] == 0
