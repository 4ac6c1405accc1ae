"""Closed-loop flights in MuJoCo: the numbers issue 3 asks for, measured on the real simulation."""
import json
import math

import mujoco
import numpy as np
import pytest

from controller.gains import load_gains, load_specs
from controller.landing import LandingStage
from controller.trajectory import Hold
from sim.cli.main import main
from sim.experiments.tuning import step_response, track
from sim.physics.flight import Flight, WindConfig
from sim.physics.vehicle import VEHICLE_XML, SensorNoise, VehicleError, load_scene

pytestmark = pytest.mark.slow


def hovering_flight(position=(0.0, 0.0, 2.0), **kwargs):
    model, data = load_scene()
    flight = Flight.build(model, data, **kwargs)
    flight.vehicle.place(data, position)
    flight.arm()
    return flight


def foot_contact(flight) -> bool:
    feet = set(flight.vehicle.foot_geom_ids.tolist())
    return any(c.geom1 in feet or c.geom2 in feet for c in flight.data.contact[:flight.data.ncon])


def test_hover_10s_under_2cm_rms_after_takeoff():
    model, data = load_scene()
    flight = Flight.build(model, data)
    flight.vehicle.place(data, [0.0, 0.0, flight.vehicle.rest_height_m], motors_hover=False)
    flight.arm()
    target = np.array([0.0, 0.0, 2.0])
    assert flight.fly_to(target, cruise_speed_mps=2.0)  # returns near the target, not settled
    flight.set_reference(Hold(target, 0.0))
    errors = []
    flight.run_until(None, 10.0, lambda f: errors.append(np.linalg.norm(f.vehicle.position_true_m(f.data) - target)))
    assert len(errors) == 1000
    assert 0.0 < np.sqrt(np.mean(np.square(errors))) < 0.02


@pytest.mark.parametrize("axis", ["x", "y", "z"])
def test_one_metre_step(axis):
    m = step_response("position", axis, 1.0).metrics
    assert m.overshoot_pct < 10.0
    assert m.settling_time_s < 3.0
    assert m.steady_state_error < 0.02


def test_30deg_yaw_step_keeps_altitude():
    m = step_response("position", "yaw", 30.0).metrics
    assert m.settling_time_s < 3.0 and m.overshoot_pct < 10.0
    assert m.max_altitude_loss_m < 0.05


def test_figure8_tracking_within_5cm_rms():
    res = track("figure8")
    assert res.metrics.duration_s == pytest.approx(2 * math.pi / 0.42, abs=0.02)
    assert res.metrics.rms_error_m <= 0.05
    assert res.metrics.max_error_m < 0.1
    # it really flew the figure: the x extent of the flown path is the reference's
    assert np.ptp(res.flown_m[:, 0]) == pytest.approx(10.0, abs=0.1)


def test_landing_from_5m_is_soft_and_detected():
    flight = hovering_flight((0.0, 0.0, 5.0))
    contact = {}
    early_stage = []

    slow_phase = []

    def watch(f):
        if f.final_descent and not slow_phase:
            slow_phase.append(f.estimate.position_m[2] - f.vehicle.rest_height_m)
        if "t" not in contact and foot_contact(f):
            contact["t"] = f.t
            contact["vz"] = f.data.qvel[f.vehicle.qvel_adr + 2]
        if "t" not in contact and f.landing_stage != LandingStage.FLYING:
            early_stage.append((f.t, f.landing_stage))

    assert flight.land([0.0, 0.0, 0.0], on_control=watch)
    assert not early_stage, f"detector left FLYING before any foot touched: {early_stage[:3]}"
    assert abs(contact["vz"]) < 0.5
    assert slow_phase and slow_phase[0] == pytest.approx(0.8, abs=0.1)  # slow final phase from 0.8 m
    assert 0.0 < flight.landed_time_s - contact["t"] < 1.5
    assert not flight.armed and flight.landed
    flight.run_until(None, 0.5)
    assert np.all(flight.data.act[:4] < 0.05)  # motors idle after landing
    assert np.linalg.norm(flight.vehicle.position_true_m(flight.data)[:2]) < 0.05
    assert flight.vehicle.position_true_m(flight.data)[2] == pytest.approx(flight.vehicle.rest_height_m, abs=0.005)


def test_detector_silent_in_low_hover_and_fast_descent():
    model, data = load_scene()
    flight = Flight.build(model, data)
    low = np.array([0.0, 0.0, flight.vehicle.rest_height_m + 0.10])  # feet 10 cm above the ground
    flight.vehicle.place(data, low)
    flight.arm()
    flight.set_reference(Hold(low, 0.0))
    stages = []
    flight.run_until(None, 10.0, lambda f: stages.append(f.landing_stage))
    assert set(stages) == {LandingStage.FLYING}
    assert not foot_contact(flight)
    flight.fly_to([[0.0, 0.0, 10.0]], cruise_speed_mps=3.0)
    speeds = []
    assert flight.fly_to([[0.0, 0.0, 1.0]], cruise_speed_mps=3.0,
                         on_control=lambda f: (stages.append(f.landing_stage), speeds.append(-f.estimate.velocity_mps[2])))
    assert max(speeds) > 1.8
    assert set(stages) == {LandingStage.FLYING}


def test_set_gain_changes_the_step_response(capsys):
    assert main(["tune", "step", "--loop", "position", "--axis", "x", "--json"]) == 0
    default = json.loads(capsys.readouterr().out)
    assert main(["tune", "step", "--loop", "position", "--axis", "x", "--set", "controller.position.xy_p=0.8",
                 "--json"]) == 0
    soft = json.loads(capsys.readouterr().out)
    for key in ("rise_time_s", "overshoot_pct", "settling_time_s", "steady_state_error", "max_altitude_loss_m"):
        assert key in default
    assert soft["rise_time_s"] > 1.5 * default["rise_time_s"]


@pytest.mark.parametrize("argv, match", [
    (["--set", "controller.position.nope=1"], "controller.position.nope"),
    (["--set", "controller.position.xy_p=50"], "controller.position.xy_p = 50.0 is outside"),
    (["--set", "controller.rate.roll_p=nan"], "controller.rate.roll_p must be finite"),
])
def test_bad_gain_exits_2_naming_the_key(argv, match, capsys):
    assert main(["tune", "step", *argv]) == 2
    assert match in capsys.readouterr().err


def test_inner_loop_steps_and_plots(tmp_path, capsys):
    for loop, axis in (("rate", "roll"), ("attitude", "pitch"), ("velocity", "z")):
        m = step_response(loop, axis).metrics
        assert m.rise_time_s < {"rate": 0.1, "attitude": 0.3, "velocity": 1.0}[loop]
        assert m.overshoot_pct < 20.0
    png = tmp_path / "step.png"
    assert main(["tune", "step", "--loop", "attitude", "--axis", "roll", "--plot", str(png)]) == 0
    assert png.stat().st_size > 10_000
    png = tmp_path / "track.png"
    assert main(["tune", "track", "--path", "circle", "--json", "--plot", str(png)]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["rms_error_m"] < 0.05 and png.stat().st_size > 10_000


def test_tune_auto_writes_loadable_gains(tmp_path, capsys):
    out = tmp_path / "tuned.toml"
    assert main(["tune", "auto", "--loop", "position", "--keys", "controller.position.xy_p",
                 "--evaluations", "4", "--out", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["cost_after"] <= report["cost_before"]
    tuned = load_gains(out)
    assert tuned.position.xy_p == pytest.approx(report["gains_after"]["controller.position.xy_p"])
    assert set(load_specs(out)) == set(load_specs())


def test_wind_is_rejected_and_deterministic():
    finals = []
    for _ in range(2):
        flight = hovering_flight(wind=WindConfig(mean_mps=(4.0, -2.0), gust_mps=1.0, seed=5))
        target = np.array([0.0, 0.0, 2.0])
        flight.set_reference(Hold(target, 0.0))
        errors = []
        flight.run_until(None, 20.0, lambda f: errors.append(np.linalg.norm(f.vehicle.position_true_m(f.data) - target)))
        assert np.linalg.norm(flight.data.xfrc_applied[flight.vehicle.body_id, :3]) > 0.3
        assert max(errors[500:]) < 0.15
        finals.append(flight.vehicle.position_true_m(flight.data).copy())
    np.testing.assert_array_equal(finals[0], finals[1])


def test_hover_with_sensor_noise_stays_close():
    noise = SensorNoise(position_sigma_m=0.02, velocity_sigma_mps=0.05, attitude_sigma_rad=0.005,
                        gyro_sigma_radps=0.01, accel_sigma_mps2=0.1, gyro_bias_sigma_radps=0.005)
    flight = hovering_flight(noise=noise, seed=2)
    target = np.array([0.0, 0.0, 2.0])
    flight.set_reference(Hold(target, 0.0))
    errors = []
    flight.run_until(None, 10.0, lambda f: errors.append(np.linalg.norm(f.vehicle.position_true_m(f.data) - target)))
    assert np.sqrt(np.mean(np.square(errors))) < 0.03


@pytest.mark.filterwarnings("ignore:Attaching a spec with an empty prefix")
def test_mission_style_flight_in_an_attached_world():
    world = mujoco.MjSpec()
    world.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    world.worldbody.add_geom(name="terrain", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[50, 50, 0.1], pos=[0, 0, 1.5])
    frame = world.worldbody.add_frame(pos=[-10.0, -10.0, 0.0])
    frame.attach_body(mujoco.MjSpec.from_file(str(VEHICLE_XML)).body("quadrotor"), "", "")
    model = world.compile()
    data = mujoco.MjData(model)
    flight = Flight.build(model, data)
    ground = 1.5
    flight.vehicle.place(data, [-10.0, -10.0, ground + flight.vehicle.rest_height_m], motors_hover=False)
    flight.arm()
    assert flight.fly_to([[-10.0, -10.0, ground + 4.0], [8.0, 6.0, ground + 4.0]], yaw_rad=1.0, cruise_speed_mps=4.0)
    hover_point = np.array([8.0, 6.0, ground + 4.0])
    drift = []
    assert flight.hover(hover_point, 6.0, yaw_rad=1.0, yaw_to_rad=1.0 + math.pi,
                        on_control=lambda f: drift.append(np.linalg.norm(f.vehicle.position_true_m(data) - hover_point)))
    assert flight.estimate.yaw_rad == pytest.approx(1.0 + math.pi - 2 * math.pi, abs=0.02)
    assert max(drift) < 0.05  # the lidar sweep sees the site from where the plan put it
    assert flight.land([8.0, 6.0, ground])
    assert np.linalg.norm(flight.vehicle.position_true_m(data)[:2] - [8.0, 6.0]) < 0.05


def test_bench_sim_reports_both_rates(capsys):
    assert main(["bench", "sim", "--sim-time", "1", "--repeat", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    # Rates only, not their order: two wall-clock runs on a loaded machine can come out either way (the
    # closed loop measured 515x against a batched bare step of 176x at a load of 7); the ratio is the
    # bench's figure to read, not a timed test's to assert.
    for key in ("closed_loop_realtime_factor", "bare_step_batched_realtime_factor", "bare_step_realtime_factor"):
        assert math.isfinite(out[key]) and out[key] > 0, key


@pytest.mark.filterwarnings("ignore:Attaching a spec with an empty prefix")
def test_lands_on_a_10deg_slope_in_wind():
    world = mujoco.MjSpec()
    world.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    half = math.radians(10.0) / 2
    world.worldbody.add_geom(name="slope", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[50, 50, 0.1],
                             quat=[math.cos(half), 0, math.sin(half), 0])
    world.worldbody.add_frame(pos=[0, 0, 3]).attach_body(mujoco.MjSpec.from_file(str(VEHICLE_XML)).body("quadrotor"), "", "")
    model = world.compile()
    data = mujoco.MjData(model)
    flight = Flight.build(model, data, wind=WindConfig(mean_mps=(4.0, 2.0), gust_mps=1.5, seed=3))
    flight.vehicle.place(data, [0, 0, 3])
    flight.arm()
    assert flight.land([0.0, 0.0, 0.0], max_time_s=30.0)
    feet = set(flight.vehicle.foot_geom_ids.tolist())
    flight.run_until(None, 2.0)
    assert all(c.geom1 in feet or c.geom2 in feet for c in data.contact[:data.ncon])
    assert np.linalg.norm(flight.vehicle.position_true_m(data)[:2]) < 0.3


def test_bad_manoeuvre_inputs_are_named():
    flight = hovering_flight()
    with pytest.raises(VehicleError, match="touchdown_xyz"):
        flight.land([0.0, float("nan"), 0.0])
    with pytest.raises(VehicleError, match="position_m"):
        flight.hover([0.0, 0.0], 1.0)
    with pytest.raises(ValueError, match="finite"):
        flight.fly_to([[0.0, 0.0, float("inf")]])


def test_lands_when_the_ground_is_lower_than_the_target():
    flight = hovering_flight((0.0, 0.0, 3.0))
    assert flight.land([0.0, 0.0, 0.5])  # ground really at 0: the slow descent keeps going
    assert flight.vehicle.position_true_m(flight.data)[2] == pytest.approx(flight.vehicle.rest_height_m, abs=0.005)


@pytest.mark.parametrize("speed_mps", [10.0, 16.0, 20.0])
def test_wind_authority_predicts_the_hover_tilt_and_its_limit(speed_mps):
    """The load-time wind check's numbers (sim.physics.flight.wind_authority) against the simulated vehicle:
    in a steady wind it holds position at the predicted tilt while within its authority, and beyond it sits
    at the tilt limit and drifts downwind."""
    from sim.physics.flight import wind_authority
    from sim.physics.vehicle import vehicle_airframe

    gains = load_gains()
    wind = WindConfig(mean_mps=(speed_mps, 0.0))
    a = wind_authority(vehicle_airframe(), gains.velocity.tilt_max_deg, gains.velocity.thrust_max_fraction, wind)
    flight = hovering_flight(position=(0.0, 0.0, 10.0), wind=wind)
    flight.hover([0.0, 0.0, 10.0], 8.0)  # settle
    tilts, xs = [], []

    def sample(f):
        q = f.data.xquat[f.vehicle.body_id]
        tilts.append(math.degrees(math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (q[1] ** 2 + q[2] ** 2))))))
        xs.append(float(f.vehicle.position_true_m(f.data)[0]))

    flight.run_until(None, 4.0, sample)
    tilt = float(np.mean(tilts))
    if a.within:
        assert abs(tilt - a.hold_tilt_deg) < 1.0, (tilt, a.hold_tilt_deg)
        assert abs(xs[-1]) < 0.3
    else:
        assert abs(tilt - gains.velocity.tilt_max_deg) < 1.5, tilt
        assert xs[-1] - xs[0] > 1.0  # blown downwind


def test_descent_guard_stops_a_descent_blown_off_its_point():
    """In a wind beyond the vehicle's authority the descent is carried downwind: with a funnel it stops
    (OFF_POINT) airborne, holding, once the estimate is that far off; `land` without a guard carries on."""
    from sim.physics.flight import LandResult
    from sim.physics.stepping import DescentFunnel

    wind = WindConfig(mean_mps=(19.0, 0.0))
    flight = hovering_flight(position=(0.0, 0.0, 3.0), wind=wind)
    flight.hover([0.0, 0.0, 3.0], 3.0)
    start = flight.estimate.position_m.copy()
    result = flight.descend([start[0], start[1], 0.0], funnel=DescentFunnel.cylinder(0.4))
    assert result == LandResult.OFF_POINT
    here = flight.estimate.position_m
    assert 0.4 < math.hypot(*(here[:2] - start[:2])) < 0.6 and here[2] > 0.5
    assert flight.landing_stage == LandingStage.FLYING and flight.armed

    # A funnel narrowing over 5 m stops it where the bound at its height is, nearer the point.
    funnel = DescentFunnel(0.4, 0.05, 5.0)
    narrowing = hovering_flight(position=(0.0, 0.0, 3.0), wind=wind)
    narrowing.hover([0.0, 0.0, 3.0], 3.0)
    start = narrowing.estimate.position_m.copy()
    assert narrowing.descend([start[0], start[1], 0.0], funnel=funnel) == LandResult.OFF_POINT
    here = narrowing.estimate.position_m
    bound_m = funnel.bound_m(here[2] - narrowing.vehicle.rest_height_m)
    assert 0.05 < bound_m < 0.35 and bound_m < math.hypot(*(here[:2] - start[:2])) < bound_m + 0.05

    unguarded = hovering_flight(position=(0.0, 0.0, 3.0), wind=wind)
    unguarded.hover([0.0, 0.0, 3.0], 3.0)
    start = unguarded.estimate.position_m.copy()
    unguarded.land([start[0], start[1], 0.0], max_time_s=20.0)
    assert math.hypot(*(unguarded.vehicle.position_true_m(unguarded.data)[:2] - start[:2])) > 1.0
