"""The in-flight scans: the seed paper's two scanners, one horizontal and one vertical turned along the travel.

The seed paper's vehicle carries a horizontal Hokuyo (localization and
mapping) and a vertical one it turns "in the direction of interest". In flight
the direction of interest is ahead: the vertical scanner's plane is turned
about the sensor's z axis to hold the direction of travel (the estimated
velocity; the body's heading when hovering), so it sees the ground ahead and
whatever stands across the path up to 45 deg above the horizon, while the
horizontal one fans 270 deg around the body at its own height. Both are
`perception.lidar.Lidar`s on the vehicle's lidar site, through the same
compiled ray caster and noise model (range noise, dropouts, grazing,
the estimated pose) as the site sweeps, each with its own generator.

Scenario keys (`[flight_lidar]`, docs/mapping.md): `rate_hz` (scans per second
of each scanner while flying; a scan takes `scan_period_s`) and one table per
scanner, `[flight_lidar.horizontal]` and `[flight_lidar.vertical]`, holding
`LidarConfig` fields (`max_range_m`, `beams`, `fov_deg`, `range_noise_m`, ...;
not `mode`, which the table's name fixes). The defaults are the site lidar's
(the Hokuyo's data sheet) but for `beams`, FLIGHT_BEAMS.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping

import mujoco
import numpy as np

from perception import raycast
from perception.config import PerceptionError, config_from_mapping, require_range
from perception.lidar import Lidar, LidarConfig, PoseFn, RayScan
from perception.pose import quat_to_matrix

SCANNERS = ("horizontal", "vertical")
# In flight every 8th of the Hokuyo's 1081 beams (2 deg apart) is used: at 30 m they are 1 m apart, one
# beam per cell of the 1 m planning grid, at an eighth of the cast and map cost. Measured against every 4th
# (docs/mapping.md): the unmapped structures of the regression scenarios are first seen at the same ranges
# (the 30 m wall and block at the lidar's range, the furniture 9 and 12 m out).
FLIGHT_BEAMS = 136
# Below this speed the vertical scanner faces the body's heading, not the (noisy) velocity.
TURN_MIN_SPEED_MPS = 0.3


def _default(mode: str) -> LidarConfig:
    return LidarConfig(mode=mode, beams=FLIGHT_BEAMS)


@dataclass(frozen=True)
class FlightLidarConfig:
    """`[flight_lidar]`: the two in-flight scanners and how often they scan."""

    # 5 scans per second of each scanner in the cruise: at 6 m/s the vehicle flies 1.2 m between scans of a
    # 30 m range, and the regression scenarios' unmapped structures are first seen where 10 Hz saw them
    # (docs/mapping.md); each scan costs about 0.15-0.3 ms of the flight loop.
    rate_hz: float = 5.0
    horizontal: LidarConfig = field(default_factory=lambda: _default("horizontal"))
    vertical: LidarConfig = field(default_factory=lambda: _default("vertical"))

    def __post_init__(self) -> None:
        require_range("rate_hz", self.rate_hz, 0.0, 100.0, lo_open=True)
        for name in SCANNERS:
            cfg = getattr(self, name)
            if cfg.mode != name:
                raise PerceptionError(f"{name}.mode: the {name} scanner scans in mode {name!r}, got {cfg.mode!r}")
            if 1.0 / self.rate_hz < cfg.scan_period_s:
                raise PerceptionError(f"rate_hz: {self.rate_hz:g} scans per second do not fit the {name} scanner's "
                                      f"scan_period_s {cfg.scan_period_s:g} s")

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def max_range_m(self) -> float:
        return max(self.horizontal.max_range_m, self.vertical.max_range_m)

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, Any], source: str, seed: int = 0,
                     table: str = "flight_lidar") -> "FlightLidarConfig":
        """From a `[flight_lidar]` table of file `source` (nested tables for the scanners); a bad key or
        value raises PerceptionError naming the file, the table and the key. Each scanner's seed defaults
        to `seed` (horizontal) and `seed + 1` (vertical), so the two draw independent noise."""
        where = f"{source} [{table}]"
        top = {k: v for k, v in mapping.items() if k not in SCANNERS}
        unknown = sorted(set(top) - {"rate_hz"})
        if unknown:
            raise PerceptionError(f"{where}: {unknown[0]}: unknown key (known: horizontal, rate_hz, vertical)")
        scanners = {}
        for i, name in enumerate(SCANNERS):
            values = mapping.get(name, {})
            if not isinstance(values, Mapping):
                raise PerceptionError(f"{where}: {name}: expected a table of lidar keys, got {values!r}")
            if "mode" in values:
                raise PerceptionError(f"{source} [{table}.{name}]: mode: fixed by the table's name ({name!r})")
            scanners[name] = config_from_mapping(LidarConfig, {"mode": name, "seed": seed + i, "beams": FLIGHT_BEAMS,
                                                               **values},
                                                 f"{source} [{table}.{name}]")
        try:
            return cls(**top, **scanners)
        except PerceptionError as exc:
            raise PerceptionError(f"{where}: {exc}") from None


@dataclass(frozen=True)
class FlightScan:
    """The rays of both scanners fired at one scan time, ready for `OccupancyMap.integrate`."""

    t_start_s: float
    origins_m: np.ndarray  # (n, 3)
    ends_m: np.ndarray  # (n, 3)
    hit: np.ndarray  # (n,) bool
    turret_yaw_rad: float  # the vertical scanner's turn relative to the body
    scans: tuple[RayScan, ...]  # per scanner, in SCANNERS order

    @property
    def points_m(self) -> np.ndarray:
        """The returns (k, 3), for the recorder."""
        return self.ends_m[self.hit]


def turret_yaw_rad(quat_wxyz: np.ndarray, velocity_mps: np.ndarray) -> float:
    """The vertical scanner's turn about the body's z that puts the direction of travel in its scan plane
    (0 below TURN_MIN_SPEED_MPS of horizontal speed, or when the travel is vertical)."""
    v = np.asarray(velocity_mps, float)
    if math.hypot(v[0], v[1]) < TURN_MIN_SPEED_MPS:
        return 0.0
    body = quat_to_matrix(np.asarray(quat_wxyz, float)).T @ v
    if math.hypot(body[0], body[1]) < 1e-9:
        return 0.0
    return math.atan2(body[1], body[0])


class FlightScanner:
    """The two in-flight scanners on the vehicle's lidar site of `model`."""

    def __init__(self, model: mujoco.MjModel, config: FlightLidarConfig = FlightLidarConfig(), site: str = "lidar"):
        self.config = config
        self.lidars = tuple(Lidar(model, getattr(config, name), site=site) for name in SCANNERS)
        self.rays_per_scan = sum(c.beams for c in (config.horizontal, config.vertical))

    def scan(self, data: mujoco.MjData, t_start_s: float, pose_fn: PoseFn, velocity_mps,
             true_pose_fn: PoseFn | None = None, look_along=None) -> FlightScan:
        """Both scanners from `t_start_s`, the vertical one turned along `velocity_mps` (the estimated
        world velocity), or along `look_along` (a world direction: where the path goes next) when given,
        so a vehicle slowed or stopped by what it has not seen yet still looks where it is going.
        `pose_fn`, `true_pose_fn` as in `Lidar.scan`."""
        quat = pose_fn(t_start_s).quat_wxyz
        if look_along is None:
            turn = turret_yaw_rad(quat, velocity_mps)
        else:
            d = np.asarray(look_along, float)
            norm = math.hypot(d[0], d[1])
            turn = turret_yaw_rad(quat, d * (TURN_MIN_SPEED_MPS / norm)) if norm > 1e-9 else 0.0
        horizontal = self.lidars[0].scan_rays(data, t_start_s, pose_fn, true_pose_fn)
        vertical = self.lidars[1].scan_rays(data, t_start_s, pose_fn, true_pose_fn, turret_yaw_rad=turn)
        scans = (horizontal, vertical)
        return FlightScan(t_start_s=t_start_s,
                          origins_m=np.concatenate([s.origins_m for s in scans]),
                          ends_m=np.concatenate([s.ends_m for s in scans]),
                          hit=np.concatenate([s.hit for s in scans]),
                          turret_yaw_rad=turn, scans=scans)

    def scan_times_s(self, t0_s: float, t1_s: float) -> np.ndarray:
        """Scan start times in [t0_s, t1_s) on the scanners' clock (multiples of the period)."""
        p = self.config.period_s
        k0 = math.ceil(t0_s / p - 1e-9)
        k1 = math.ceil(t1_s / p - 1e-9)
        return p * np.arange(k0, k1)


class ScannerRays:
    """One scanner's arrays and the descriptor of `raycast.flight_rays_c` (FLIGHT_RAYS_ADDRESS), for compiled
    code that scans with it (sim/inflight/scan_hook.py): it writes `motion`, the turned `mount` and the draws'
    addresses, the call writes the rays into `origins`, `ends`, `hit` (contiguous, the caller's)."""

    def __init__(self, lidar: Lidar, data: mujoco.MjData, origins: np.ndarray, ends: np.ndarray,
                 hit: np.ndarray) -> None:
        if lidar._caster is None:
            raise PerceptionError("flight scans: the world has a geom type the compiled caster does not handle")
        r, cfg, n = raycast, lidar.config, lidar.config.beams
        self.motion, self.poses = np.zeros(r.MOTION_SIZE), np.zeros((4, 7))
        self.mount = np.concatenate([lidar.mount.position_m, lidar.mount.quat_wxyz]).astype(np.float64)
        self.dirs = np.ascontiguousarray(lidar._directions, dtype=np.float64)
        self.fraction = np.ascontiguousarray(lidar._fraction, dtype=np.float64)
        self.prm = np.array([cfg.min_range_m, cfg.max_range_m, lidar._cos_max_incidence, cfg.dropout_prob,
                             cfg.grazing_dropout_prob, cfg.range_noise_m], dtype=np.float64)
        self.directions, self.dist, self.normal = np.zeros((n, 3)), np.zeros(n), np.zeros((n, 3))
        self.geomid, self.returns = np.zeros(n, np.int32), np.zeros(1)
        geoms, sizes, items, hdata, blocks, vert, face, aabb, child, nodeid = lidar._caster.tables
        self._keep = (lidar._caster.tables, data, origins, ends, hit)  # the addresses stay valid while these live
        xpos, xmat = data.geom_xpos, data.geom_xmat
        d = np.zeros(r.FLIGHT_RAYS_SIZE, dtype=np.int64)
        arrays = {r.FR_MOTION: self.motion, r.FR_POSES: self.poses, r.FR_MOUNT: self.mount, r.FR_DIRS: self.dirs,
                  r.FR_FRACTION: self.fraction, r.FR_PRM: self.prm, r.FR_GEOMS: geoms, r.FR_SIZES: sizes,
                  r.FR_ITEMS: items, r.FR_HDATA: hdata, r.FR_BLOCKS: blocks, r.FR_MESH_VERT: vert,
                  r.FR_MESH_FACE: face, r.FR_BVH_AABB: aabb, r.FR_BVH_CHILD: child, r.FR_BVH_NODEID: nodeid,
                  r.FR_XPOS: xpos, r.FR_XMAT: xmat, r.FR_DIRECTIONS: self.directions, r.FR_OUT_GEOM: self.geomid,
                  r.FR_OUT_DIST: self.dist, r.FR_OUT_NORMAL: self.normal, r.FR_HIT: hit, r.FR_ORIGINS: origins,
                  r.FR_ENDS: ends, r.FR_RETURNS: self.returns}
        for slot, a in arrays.items():
            if not a.flags.c_contiguous:
                raise PerceptionError(f"flight scans: array {slot} of the descriptor is not contiguous")
            d[slot] = a.ctypes.data
        d[r.FR_N_BEAMS], d[r.FR_N_GEOMS], d[r.FR_N_ITEMS], d[r.FR_N_HDATA] = n, len(geoms), len(items), len(hdata)
        d[r.FR_N_BLOCKS], d[r.FR_N_VERT], d[r.FR_N_FACE] = len(blocks), len(vert), len(face)
        d[r.FR_N_BVH], d[r.FR_N_MODEL_GEOMS] = len(aabb), len(xpos)
        self.descriptor = d
