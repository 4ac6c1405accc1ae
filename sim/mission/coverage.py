"""Predict, before the world is built, whether the sweep settings can decide a site.

Settings inside their documented ranges (`sweep_deg = 30`, `sweep_time_s = 0.5`,
`scan_height_m = 25`, a sparse lidar) can leave every site undecidable, and the
run then ends in `returned_to_base` after flying the whole tree. The prediction
flies the real lidar (`perception.lidar.Lidar`, same mount, beams, dropouts and
noise) through the mission's sweeps over a level plane in a tiny MuJoCo model
and hands the points to the real assessor: level ground is the best case, so
a site undecidable here is undecidable everywhere.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.world.scenario import Scenario


@dataclass(frozen=True)
class CoveragePrediction:
    coverage: float            # best footprint coverage the assessor would find on level ground
    min_coverage: float        # assess.min_coverage
    sweeps: int                # 1 + max_rescans: every sweep of an undecidable site
    scans: int                 # per sweep
    points: int                # returns inside the site's map, all sweeps

    @property
    def decidable(self) -> bool:
        return self.coverage >= self.min_coverage

    def warning(self, scenario: Scenario) -> str:
        m = scenario.mission
        return (f"{scenario.source}: every site will be undecidable: predicted coverage {self.coverage:.2f} < "
                f"assess.min_coverage {self.min_coverage:.2f} on level ground after {self.sweeps} sweep(s) of "
                f"{self.scans} scans (mission.sweep_deg {m.sweep_deg:g}, mission.sweep_time_s {m.sweep_time_s:g}, "
                f"mission.scan_height_m {m.scan_height_m:g}, {self.points} points); the run will end "
                f"returned_to_base")


def predict_coverage(scenario: Scenario) -> CoveragePrediction:
    """Coverage of the landing footprint after every sweep the mission may fly at a site."""
    import mujoco

    from controller.gains import load_gains
    from perception.assess import AssessConfig, assess_site
    from perception.elevation import ElevationMap
    from perception.lidar import Lidar, LidarConfig
    from perception.pose import Pose, quat_from_yaw
    from sim.physics.vehicle import VEHICLE_XML
    from sim.world.contents import vehicle_footprint

    spec = mujoco.MjSpec.from_file(str(VEHICLE_XML))
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[50, 50, 0.1])
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    lidar = Lidar(model, LidarConfig(**{"seed": scenario.seed, **dict(scenario.lidar_overrides)}))
    assess = AssessConfig(**dict(scenario.assess_overrides))
    m = scenario.mission
    emap = ElevationMap((0.0, 0.0), half_size_m=scenario.world.pad_radius_m, max_z_m=0.5 * m.scan_height_m)
    hover = np.array([0.0, 0.0, m.scan_height_m])
    span = math.radians(m.sweep_deg)
    period = lidar.config.scan_period_s
    sweeps = 1 + m.max_rescans
    # The sweep's reference is a minimum-jerk yaw over sweep_time_s (sim.mission.executive._sweep), but the
    # attitude loop caps the yaw rate: a fast sweep turns through less than sweep_deg.
    rate_max = math.radians(load_gains(overrides=dict(scenario.controller_overrides)).attitude.yaw_rate_max_dps)
    dt = 1e-3
    t_fine = np.arange(0.0, m.sweep_time_s + period + dt, dt)
    s = np.clip(t_fine / m.sweep_time_s, 0.0, 1.0)
    reference = span * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5)
    turned = np.empty_like(reference)
    turned[0] = 0.0
    for k in range(1, len(t_fine)):
        turned[k] = turned[k - 1] + np.clip(reference[k] - turned[k - 1], -rate_max * dt, rate_max * dt)
    scans = 0
    yaw0 = 0.0
    for sweep in range(sweeps):
        direction = 1.0 if sweep % 2 == 0 else -1.0

        def pose(t_s: float, yaw0=yaw0, direction=direction) -> Pose:
            return Pose(hover, quat_from_yaw(yaw0 + direction * float(np.interp(t_s, t_fine, turned))))

        t, scans = 0.0, 0
        while t < m.sweep_time_s:  # the mission fires a scan every period while the sweep lasts
            emap.add_scan(lidar.scan(data, t, pose, true_pose_fn=pose))
            t += period
            scans += 1
        yaw0 += direction * float(np.interp(m.sweep_time_s, t_fine, turned))  # the next sweep turns back from here
    footprint = vehicle_footprint(model)
    result = assess_site(emap, (0.0, 0.0), footprint, assess)
    return CoveragePrediction(coverage=float(result.metrics["coverage"] or 0.0), min_coverage=assess.min_coverage,
                              sweeps=sweeps, scans=scans, points=int(emap.points_added))
