"""Perception: from lidar rays to a landing decision.

`lidar` casts scans with the results of `mj_multiRay`, through `raycast`, a
compiled ray caster of our own: the terrain is height fields, and MuJoCo's
height-field ray has no early exit at the first hit, so `raycast` marches the
terrain cell by cell and stops there; the other geoms use its ports of
MuJoCo's ray functions (a model with a geom type it does not handle is cast
by `mj_multiRay` itself). `elevation` grids the points, `assess` decides
whether a site is landable.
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
