"""A 2D scanning lidar of the Hokuyo UTM-30LX class, cast with `mj_multiRay`'s semantics.

One scan = all beams from the sensor's optical centre, cast against the
model's lidar-visible geoms (`RAY_GEOMGROUPS`) with the results of one
`mj_multiRay` call (nearest hit, its distance and surface normal). The
scanner turns its mirror once per `scan_period_s`, so beam k leaves at
t_start + scan_period * (k-th beam angle from the start of the fan) / 360 deg;
while the vehicle turns, each beam's direction uses the sensor attitude at
its own time. The origin of all beams is the sensor position at mid-scan (at
hover speeds it moves a few mm within 25 ms).

The rays are cast by our own compiled code (`perception/raycast.py`), not by
MuJoCo: the terrain is height-field tiles, and MuJoCo's ray against a height
field tests every triangle in the rectangle under the ray's segment through
the field's top box with no early exit at the first hit, so when the hills
are higher than the vehicle one grazing beam costs thousands of triangle
tests. The caster marches the ray cell by cell and stops at the first hit;
the other geom types are ports of MuJoCo's own ray functions, with the geom
poses read from `MjData` at every scan, so the results are `mj_multiRay`'s
to rounding (tested against it). What stays with MuJoCo: a model with a
visible geom type the caster does not handle (SDF) is cast with
`mj_multiRay` itself (`Lidar._scan_multiray`, the former implementation).
A whole scan is two compiled calls (`raycast.lidar_rays`, then
`raycast.lidar_points` after the noise draw), and one more per pose
function that is a constant twist (`ConstantTwist`: its poses at the scan's
start and end, `raycast.twist_poses`).

MuJoCo adds no sensor errors; this module adds them, all drawn from the
lidar's own seeded generator: Gaussian range noise, random dropouts that
grow at grazing incidence, no return beyond `max_incidence_deg` or outside
[min_range_m, max_range_m], and the points are placed in the world with the
*estimated* pose (`pose_fn`), so the state estimate's error is carried into
the point cloud exactly as on a real vehicle. The draws per scan are
`rng.random(beams)` then `rng.normal(0, range_noise_m, returns)`, in that
order, whichever path casts the rays.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import mujoco
import numpy as np

from perception import raycast
from perception.config import PerceptionError, require_int, require_range
from perception.pose import Pose, interpolate, quat_from_rotvec, quat_multiply

MODES = ("vertical", "horizontal")

# Geom groups the beams see. 3 holds the vehicle's own geoms and 4 the
# visual-only markers; 0-2 are terrain and obstacles, 5 ray-only meshes.
RAY_GEOMGROUPS = np.array([1, 1, 1, 0, 0, 1], dtype=np.uint8)

PoseFn = Callable[[float], Pose]


@dataclass(frozen=True)
class LidarConfig:
    """Scanner parameters; defaults are the Hokuyo UTM-30LX data sheet values.

    `mode` "vertical" scans the sensor's x-z plane, centre beam along -z
    (down); "horizontal" scans its x-y plane, centre beam along +x.
    """

    mode: str = "vertical"
    fov_deg: float = 270.0
    beams: int = 1081
    scan_period_s: float = 0.025
    min_range_m: float = 0.1
    max_range_m: float = 30.0
    range_noise_m: float = 0.01
    dropout_prob: float = 0.005
    grazing_dropout_prob: float = 0.3
    max_incidence_deg: float = 85.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise PerceptionError(f"mode: must be one of {', '.join(MODES)}, got {self.mode!r}")
        require_range("fov_deg", self.fov_deg, 0.0, 360.0, lo_open=True)
        require_int("beams", self.beams, lo=2)
        require_range("scan_period_s", self.scan_period_s, 0.0, 1.0, lo_open=True)
        require_range("min_range_m", self.min_range_m, 0.0)
        require_range("max_range_m", self.max_range_m, 0.0, lo_open=True)
        if self.max_range_m <= self.min_range_m:
            raise PerceptionError(f"max_range_m: must exceed min_range_m ({self.min_range_m}), got {self.max_range_m}")
        require_range("range_noise_m", self.range_noise_m, 0.0, 1.0)
        require_range("dropout_prob", self.dropout_prob, 0.0, 1.0)
        require_range("grazing_dropout_prob", self.grazing_dropout_prob, 0.0, 1.0)
        require_range("max_incidence_deg", self.max_incidence_deg, 0.0, 90.0, lo_open=True)
        require_int("seed", self.seed, lo=0)

    @property
    def resolution_deg(self) -> float:
        return self.fov_deg / (self.beams - 1)

    def beam_angles_rad(self) -> np.ndarray:
        """Beam angles from the fan centre, in firing order."""
        return np.deg2rad(np.linspace(-0.5 * self.fov_deg, 0.5 * self.fov_deg, self.beams))

    def beam_directions(self) -> np.ndarray:
        """Unit beam directions (beams, 3) in the sensor frame."""
        a = self.beam_angles_rad()
        if self.mode == "vertical":
            return np.stack([np.sin(a), np.zeros_like(a), -np.cos(a)], axis=1)
        return np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)

    def beam_offsets_s(self) -> np.ndarray:
        """Firing time of each beam after the scan start (mirror at 360 deg per period)."""
        return self.scan_period_s * (self.beam_angles_rad() + math.radians(0.5 * self.fov_deg)) / (2.0 * math.pi)


@dataclass(frozen=True)
class Scan:
    """One scan: per-beam times and ranges, and the returned points in the world.

    `ranges_m` is NaN where a beam gave no return. `points_m` holds only the
    returns, placed with the estimated pose; `origin_m` is the estimated
    sensor position at mid-scan.
    """

    t_start_s: float
    beam_time_s: np.ndarray
    ranges_m: np.ndarray
    points_m: np.ndarray
    origin_m: np.ndarray

    @property
    def returns(self) -> int:
        return int(self.points_m.shape[0])


class Lidar:
    """The scanner mounted at site `site` of a vehicle in `model`.

    Poses passed in (`pose_fn`, `true_pose_fn`) are poses of the site's root
    body (the vehicle body the state estimate describes); the fixed mount
    offset of the site is read from the model once here, and so are the
    geometry and visibility of the geoms the beams can hit (their poses are
    read from `data` at every scan).
    """

    def __init__(self, model: mujoco.MjModel, config: LidarConfig = LidarConfig(), site: str = "lidar"):
        site_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
        if site_id < 0:
            raise PerceptionError(f"site: no site named {site!r} in the model")
        self.model = model
        self.config = config
        self.site_id = site_id
        self.body_id = int(model.body_rootid[model.site_bodyid[site_id]])
        self.mount = _mount_in_root(model, site_id)
        self._directions = config.beam_directions()
        self._offsets_s = config.beam_offsets_s()
        self._fraction = self._offsets_s / config.scan_period_s
        n = config.beams
        self._geomid = np.zeros(n, dtype=np.int32)
        self._dist = np.zeros(n)
        self._normal = np.zeros(3 * n)
        self._beams = np.zeros((n, 3))   # the true beam directions of the last scan, in the world
        self._hit = np.zeros(n, dtype=np.bool_)
        self._true_ends, self._estimated_ends = np.zeros((2, 7)), np.zeros((2, 7))  # (position, quaternion) rows
        self._cos_max_incidence = math.cos(math.radians(config.max_incidence_deg))
        self.rng = np.random.default_rng(config.seed)
        # The compiled caster (perception/raycast.py); None: `mj_multiRay` (a visible geom
        # type the caster does not handle). Tests set it to None to compare with MuJoCo.
        caster = raycast.shared_caster(model, RAY_GEOMGROUPS)
        self._caster = caster if caster.supported else None
        # A sensor fault, or None: `beam_fault(t_start_s, hit, distance_m)` edits the scan's true returns
        # in place (a beam lost, a range off) before the range noise is drawn, so the scan carries it as a
        # faulty scanner would (sim/faults/inject.py). Nothing is drawn from the lidar's generator for it.
        self.beam_fault: Callable[[float, np.ndarray, np.ndarray], None] | None = None

    def true_pose_fn(self, data: mujoco.MjData) -> PoseFn:
        """The root body's true pose near `data.time`, extrapolated with its twist."""
        twist = np.zeros(6)
        mujoco.mj_objectVelocity(self.model, data, mujoco.mjtObj.mjOBJ_BODY, self.body_id, twist, 0)
        return constant_twist_pose_fn(Pose(data.xpos[self.body_id], data.xquat[self.body_id]), twist[3:], twist[:3],
                                      float(data.time), body_rates=False)  # (copied by ConstantTwist)

    def scan(self, data: mujoco.MjData, t_start_s: float, pose_fn: PoseFn,
             true_pose_fn: PoseFn | None = None) -> Scan:
        """Fire one scan that starts at `t_start_s`.

        `pose_fn(t)` is the state estimate of the vehicle body at time t (it
        is asked for the scan's start and end). The true motion during the
        scan comes from `true_pose_fn` if given (kinematic sweeps), else it
        is extrapolated from `data` (the flying vehicle).
        """
        if self._caster is None:
            return self._scan_multiray(data, t_start_s, pose_fn, true_pose_fn)
        return self._scan_compiled(data, t_start_s, pose_fn, true_pose_fn, self.mount)[0]

    def scan_rays(self, data: mujoco.MjData, t_start_s: float, pose_fn: PoseFn,
                  true_pose_fn: PoseFn | None = None, turret_yaw_rad: float = 0.0) -> "RayScan":
        """`scan`, and every beam as a ray for the occupancy map (`RayScan`), with the scanner turned by
        `turret_yaw_rad` about its own z axis (the in-flight vertical scanner faces the direction of
        travel: perception/flight_scan.py). Same draws as `scan`."""
        mount = self.mount
        if turret_yaw_rad != 0.0:
            mount = mount.compose(Pose(np.zeros(3), quat_from_rotvec(np.array([0.0, 0.0, float(turret_yaw_rad)]))))
        cfg = self.config
        if self._caster is None:
            scan = self._scan_multiray(data, t_start_s, pose_fn, true_pose_fn, mount)
            est = _scan_ends(pose_fn, t_start_s, t_start_s + cfg.scan_period_s, np.zeros((2, 7)))
        else:
            scan, est = self._scan_compiled(data, t_start_s, pose_fn, true_pose_fn, mount)
        origins, ends = np.empty((cfg.beams, 3)), np.empty((cfg.beams, 3))
        raycast.lidar_ray_ends(est[0, :3], est[0, 3:], est[1, :3], est[1, 3:], mount.position_m, mount.quat_wxyz,
                               self._directions, self._fraction, scan.ranges_m, float(cfg.max_range_m), origins, ends)
        return RayScan(scan=scan, origins_m=origins, ends_m=ends, hit=~np.isnan(scan.ranges_m))

    def _scan_compiled(self, data: mujoco.MjData, t_start_s: float, pose_fn: PoseFn,
                       true_pose_fn: PoseFn | None, mount: Pose) -> tuple[Scan, np.ndarray]:
        """One scan through the compiled caster, and the estimated (position, quaternion) rows at its ends."""
        cfg = self.config
        t_end_s = t_start_s + cfg.scan_period_s
        truth = _scan_ends(true_pose_fn or self.true_pose_fn(data), t_start_s, t_end_s, self._true_ends)
        # The random draws, in the order of `_scan_multiray`: one uniform per beam, then one
        # Gaussian per return.
        uniform = self.rng.random(cfg.beams)
        returns = raycast.lidar_rays(
            truth[0, :3], truth[0, 3:], truth[1, :3], truth[1, 3:], mount.position_m, mount.quat_wxyz,
            self._directions, self._fraction, uniform, float(cfg.min_range_m), float(cfg.max_range_m),
            self._cos_max_incidence, float(cfg.dropout_prob), float(cfg.grazing_dropout_prob),
            *self._caster.tables, data.geom_xpos, data.geom_xmat, self._beams, self._geomid, self._dist,
            self._normal.reshape(-1, 3), self._hit)
        if self.beam_fault is not None:
            self.beam_fault(t_start_s, self._hit, self._dist)
            returns = int(np.count_nonzero(self._hit))
        noise = self.rng.normal(0.0, cfg.range_noise_m, returns)
        est = _scan_ends(pose_fn, t_start_s, t_end_s, self._estimated_ends)
        ranges, points, origin = raycast.lidar_points(
            est[0, :3], est[0, 3:], est[1, :3], est[1, 3:], mount.position_m, mount.quat_wxyz, self._directions,
            self._fraction, self._hit, self._dist, noise)
        return Scan(t_start_s=t_start_s, beam_time_s=t_start_s + self._offsets_s, ranges_m=ranges,
                    points_m=points, origin_m=origin), est

    def _scan_multiray(self, data: mujoco.MjData, t_start_s: float, pose_fn: PoseFn,
                       true_pose_fn: PoseFn | None, mount: Pose | None = None) -> Scan:
        """`scan` with one `mj_multiRay` call and numpy around it (the reference the
        compiled scan is tested against, and the path for models it does not handle)."""
        cfg = self.config
        mount = self.mount if mount is None else mount
        t_end_s = t_start_s + cfg.scan_period_s
        truth = true_pose_fn or self.true_pose_fn(data)
        true_positions, directions = interpolate(
            truth(t_start_s).compose(mount), truth(t_end_s).compose(mount), self._fraction,
            self._directions)
        origin = true_positions[cfg.beams // 2].copy()
        mujoco.mj_multiRay(self.model, data, origin, directions.reshape(-1), RAY_GEOMGROUPS, 1, -1,
                           self._geomid, self._dist, self._normal, cfg.beams, cfg.max_range_m)

        hit = (self._geomid >= 0) & (self._dist >= cfg.min_range_m) & (self._dist <= cfg.max_range_m)
        cos_incidence = np.abs(np.einsum("ni,ni->n", self._normal.reshape(-1, 3), directions))
        hit &= cos_incidence >= self._cos_max_incidence
        dropout = cfg.dropout_prob + cfg.grazing_dropout_prob * (1.0 - cos_incidence) ** 2
        hit &= self.rng.random(cfg.beams) >= dropout
        if self.beam_fault is not None:
            self.beam_fault(t_start_s, hit, self._dist)
        ranges = np.full(cfg.beams, np.nan)
        ranges[hit] = self._dist[hit] + self.rng.normal(0.0, cfg.range_noise_m, int(hit.sum()))

        est_start, est_end = pose_fn(t_start_s).compose(mount), pose_fn(t_end_s).compose(mount)
        est_positions, est_directions = interpolate(est_start, est_end, self._fraction[hit], self._directions[hit])
        points = est_positions + ranges[hit, None] * est_directions
        return Scan(t_start_s=t_start_s, beam_time_s=t_start_s + self._offsets_s, ranges_m=ranges,
                    points_m=points, origin_m=0.5 * (est_start.position_m + est_end.position_m))


@dataclass(frozen=True)
class RayScan:
    """A scan (`scan`) with every beam as a ray in the estimated frame: `origins_m` and `ends_m` (beams, 3),
    the end at the measured range where `hit`, else at the maximum range (a beam with no return: the
    space along it is free as far as the sensor sees; a dropout looks the same to the vehicle)."""

    scan: Scan
    origins_m: np.ndarray
    ends_m: np.ndarray
    hit: np.ndarray


class ConstantTwist:
    """A pose at `t_ref_s` moved on at constant velocity and angular velocity: a `PoseFn`.

    Built by `constant_twist_pose_fn`; `Lidar.scan` evaluates it compiled at a scan's two ends
    (`raycast.twist_poses`, the same numbers as `__call__`).
    """

    def __init__(self, pose: Pose, velocity_mps, angular_velocity_radps, t_ref_s: float, body_rates: bool):
        self.position = np.array(pose.position_m, dtype=float)
        self.quat = np.array(pose.quat_wxyz, dtype=float)
        self.velocity = np.array(velocity_mps, dtype=float)
        self.angular_velocity = np.array(angular_velocity_radps, dtype=float)
        self.t_ref_s = t_ref_s
        self.body_rates = body_rates

    def __call__(self, t_s: float) -> Pose:
        dt = t_s - self.t_ref_s
        turn = quat_from_rotvec(self.angular_velocity * dt)
        return Pose(self.position + self.velocity * dt,
                    quat_multiply(self.quat, turn) if self.body_rates else quat_multiply(turn, self.quat))


def constant_twist_pose_fn(pose: Pose, velocity_mps: np.ndarray, angular_velocity_radps: np.ndarray,
                           t_ref_s: float, body_rates: bool = True) -> PoseFn:
    """A pose at `t_ref_s` moved on at constant velocity and angular velocity.

    Builds `pose_fn` for `Lidar.scan` from a state estimate: position,
    attitude, world-frame velocity and the body rates (gyro, `body_rates`)
    or world-frame angular velocity.
    """
    return ConstantTwist(pose, velocity_mps, angular_velocity_radps, t_ref_s, body_rates)


def _scan_ends(pose_fn: PoseFn, t_start_s: float, t_end_s: float, out: np.ndarray) -> np.ndarray:
    """The poses of `pose_fn` at a scan's start and end as rows (position, quaternion) of `out` (2, 7)."""
    if isinstance(pose_fn, ConstantTwist):
        f = pose_fn
        raycast.twist_poses(f.position, f.quat, f.velocity, f.angular_velocity, t_start_s - f.t_ref_s,
                            t_end_s - f.t_ref_s, f.body_rates, out)
    else:
        for row, t_s in enumerate((t_start_s, t_end_s)):
            pose = pose_fn(t_s)
            out[row, :3], out[row, 3:] = pose.position_m, pose.quat_wxyz
    return out


def _mount_in_root(model: mujoco.MjModel, site_id: int) -> Pose:
    """The site's pose in its root body, through the fixed bodies between."""
    mount = Pose(model.site_pos[site_id].copy(), model.site_quat[site_id].copy())
    body = int(model.site_bodyid[site_id])
    root = int(model.body_rootid[body])
    while body != root:
        if model.body_jntnum[body] > 0:
            raise PerceptionError(f"site: the lidar site's body {body} moves relative to its root body")
        mount = Pose(model.body_pos[body].copy(), model.body_quat[body].copy()).compose(mount)
        body = int(model.body_parentid[body])
    return mount
