"""Perception: from lidar rays to a landing decision.

`lidar` casts scans with `mj_multiRay` (the only use of MuJoCo here),
`elevation` grids the points, `assess` decides whether a site is landable.
This package never imports `sim`, `planner` or `controller`.
"""
from perception.assess import AssessConfig, Assessment, Footprint, assess_site, plot_assessment
from perception.config import PerceptionError
from perception.elevation import ElevationMap
from perception.lidar import Lidar, LidarConfig, Scan, constant_twist_pose_fn
from perception.pose import Pose
from perception.sweep import PoseError, Sweep, SweepPlan, kinematic_sweep

__all__ = [
    "AssessConfig", "Assessment", "ElevationMap", "Footprint", "Lidar", "LidarConfig", "PerceptionError",
    "Pose", "PoseError", "Scan", "Sweep", "SweepPlan", "assess_site", "constant_twist_pose_fn", "kinematic_sweep",
    "plot_assessment",
]
