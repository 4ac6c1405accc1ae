"""The in-flight scanners (perception/flight_scan.py) into the occupancy map, with the lidar's noise model."""
import math

import mujoco
import numpy as np
import pytest

from perception.config import PerceptionError
from perception.flight_scan import FlightLidarConfig, FlightScanner, turret_yaw_rad
from perception.lidar import LidarConfig, constant_twist_pose_fn
from perception.occupancy import OccupancyConfig, OccupancyMap, column_ground_m
from perception.pose import Pose, quat_from_yaw

DEV_SEEDS = (0, 1)
HELD_OUT_SEEDS = (7,)

HALF_M, RELIEF_M, N = 40.0, 3.0, 81
WALL_LO, WALL_HI = np.array([-10.0, 18.0, 0.0]), np.array([10.0, 19.0, 9.0])


def hills(xy):
    xy = np.asarray(xy, float).reshape(-1, 2)
    return 0.5 * RELIEF_M * (1.0 + np.sin(xy[:, 0] / 7.0) * np.cos(xy[:, 1] / 9.0))


def world():
    """Hills as a height field (1 m samples), a wall across the +y direction, a mocap body with the lidar site."""
    spec = mujoco.MjSpec()
    g = np.linspace(-HALF_M, HALF_M, N)
    X, Y = np.meshgrid(g, g)  # rows along y, as MuJoCo stores a height field
    z = hills(np.column_stack([X.ravel(), Y.ravel()]))
    spec.add_hfield(name="ground", size=[HALF_M, HALF_M, RELIEF_M, 1.0], nrow=N, ncol=N,
                    userdata=(z / RELIEF_M).tolist())
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname="ground")
    centre, half = 0.5 * (WALL_LO + WALL_HI), 0.5 * (WALL_HI - WALL_LO)
    spec.worldbody.add_body(pos=centre.tolist()).add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=half.tolist())
    spec.worldbody.add_body(name="vehicle", mocap=True).add_site(name="lidar")
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


def fly(seed, speed_mps=6.0, yaw_rad=0.0, config=None, map_config=OccupancyConfig(extrude_above_ground_m=None)):
    """Fly from (0, -20) toward the wall at 8 m over z = 0, scanning at the scanners' rate; the map and scans."""
    model, data = world()
    cfg = config or FlightLidarConfig(horizontal=LidarConfig(mode="horizontal", seed=seed),
                                      vertical=LidarConfig(mode="vertical", seed=seed + 1))
    scanner = FlightScanner(model, cfg)
    cell = 0.5
    nx = ny = int(2 * HALF_M / cell) - 1
    nz = 30
    origin = (-HALF_M + cell, -HALF_M + cell, 0.0)
    ground = column_ground_m(hills, origin, cell, (nz, ny, nx))
    zc = cell * np.arange(nz)
    X, Y = np.meshgrid(origin[0] + cell * np.arange(nx), origin[1] + cell * np.arange(ny))
    prior = zc[:, None, None] < hills(np.column_stack([X.ravel(), Y.ravel()])).reshape(ny, nx)[None]
    omap = OccupancyMap(origin, cell, (nz, ny, nx), ground, prior, map_config)
    velocity = np.array([0.0, speed_mps, 0.0])
    start = np.array([0.0, -20.0, 8.0])
    scans, updates = [], []
    for t in scanner.scan_times_s(0.0, 5.0):
        pose = Pose(start + velocity * t, quat_from_yaw(yaw_rad))
        motion = constant_twist_pose_fn(pose, velocity, np.zeros(3), float(t), body_rates=False)
        data.mocap_pos[0] = pose.position_m
        data.mocap_quat[0] = pose.quat_wxyz
        mujoco.mj_forward(model, data)
        scan = scanner.scan(data, float(t), motion, velocity, true_pose_fn=motion)
        scans.append(scan)
        updates.append(omap.integrate(scan.origins_m, scan.ends_m, scan.hit))
    return omap, prior, scans, updates


def wall_distance(points):
    outside = np.maximum(np.maximum(WALL_LO - points, points - WALL_HI), 0.0)
    return np.linalg.norm(outside, axis=1)


@pytest.mark.parametrize("seed", DEV_SEEDS + HELD_OUT_SEEDS)
def test_the_wall_appears_and_noise_makes_no_phantoms(seed):
    omap, prior, scans, updates = fly(seed)
    new = omap.occupied() & ~prior
    centres = omap.cell_centres_m(np.flatnonzero(new.ravel()))
    # every cell learned occupied holds part of the wall (within a cell's half diagonal): no phantom
    # obstacles from range noise, dropouts or the terrain
    assert len(centres) > 40
    assert wall_distance(centres).max() <= 0.5 * math.sqrt(3) * omap.cell_m + 0.02
    # the face toward the vehicle is mapped across its width at the vehicle's height (the horizontal scanner)
    face = np.array([[x, 18.0, 8.0] for x in np.arange(-9.0, 9.5, 0.5)])
    ijk = omap.cell_index(face)
    assert omap.occupied()[ijk[:, 0], ijk[:, 1], ijk[:, 2]].mean() > 0.9
    # the map's reported changes add up to what it holds
    reported = np.concatenate([u.newly_occupied for u in updates])
    assert set(np.flatnonzero(new.ravel())) <= set(reported)
    # the terrain was not cleared
    assert omap.occupied()[prior].all()
    # the air the vehicle flew through was seen free
    assert omap.free_range_m([0.0, -10.0, 8.0], [0.0, 1.0, 0.0], 40.0) == pytest.approx(27.75, abs=0.6)


def test_unseen_cells_of_a_new_walls_columns_count_as_occupied():
    # With the default extrusion the map also holds the unseen cells of the wall's columns: never outside
    # the wall's footprint, never a cell a ray crossed.
    plain = fly(2)[0]
    omap, prior, _, _ = fly(2, map_config=OccupancyConfig())
    extra = omap.occupied() & ~plain.occupied()
    centres = omap.cell_centres_m(np.flatnonzero(extra.ravel()))
    assert len(centres) > 100
    footprint = np.maximum(np.maximum(WALL_LO[:2] - centres[:, :2], centres[:, :2] - WALL_HI[:2]), 0.0)
    assert np.linalg.norm(footprint, axis=1).max() <= 0.5 * math.sqrt(2) * omap.cell_m + 1e-9
    assert not omap.seen[np.flatnonzero(extra.ravel())].any()
    # off the vertical scanner's plane only the horizontal line is seen: the wall's column there is closed
    # from the ground band up, so no route passes under or over the part of the wall nobody saw
    column = omap.cell_index(np.array([[5.0, 18.0, z] for z in np.arange(4.0, 14.0, 0.5)]))
    assert omap.occupied()[column[:, 0], column[:, 1], column[:, 2]].all()
    # in the vertical scanner's plane the rays saw over the wall's top: free there
    above = omap.cell_index(np.array([[0.0, 18.0, 12.0]]))[0]
    assert not omap.occupied()[tuple(above)] and omap.seen[np.ravel_multi_index(tuple(above), omap.shape)]


def test_the_vertical_scanner_faces_the_direction_of_travel():
    # The body faces +x while it flies along +y: the vertical plane is turned by +90 deg.
    _, _, scans, _ = fly(3, yaw_rad=0.0)
    scan = scans[-1]
    assert scan.turret_yaw_rad == pytest.approx(math.pi / 2)
    vertical = scan.scans[1]
    rays = vertical.ends_m - vertical.origins_m
    # its beams stay in the plane x = const (through the direction of travel and the vertical)
    assert np.abs(rays[:, 0]).max() < 1e-6
    assert rays[:, 1].max() > 20.0  # ahead
    assert turret_yaw_rad(quat_from_yaw(math.pi / 2), [0.0, 6.0, 0.0]) == pytest.approx(0.0, abs=1e-12)
    assert turret_yaw_rad(quat_from_yaw(0.3), [0.1, 0.1, 0.0]) == 0.0  # hovering: faces the heading


def test_scans_are_seeded_and_the_rate_is_kept():
    a = fly(5)[2]
    b = fly(5)[2]
    assert len(a) == 25  # 5 Hz for 5 s
    assert all(np.array_equal(x.ends_m, y.ends_m) and np.array_equal(x.hit, y.hit) for x, y in zip(a, b))
    c = fly(6)[2]
    assert not np.array_equal(a[10].ends_m, c[10].ends_m)


def test_keys_are_validated_with_file_and_key():
    cfg = FlightLidarConfig.from_mapping({"rate_hz": 20.0, "horizontal": {"max_range_m": 15.0, "beams": 541},
                                          "vertical": {"range_noise_m": 0.02}}, "f.toml", seed=4)
    assert cfg.rate_hz == 20.0 and cfg.horizontal.max_range_m == 15.0 and cfg.horizontal.beams == 541
    assert cfg.vertical.beams == 136 and FlightLidarConfig().horizontal.beams == 136  # 2 deg apart in flight
    assert cfg.horizontal.mode == "horizontal" and cfg.vertical.mode == "vertical"
    assert cfg.horizontal.seed == 4 and cfg.vertical.seed == 5
    for mapping, message in (
            ({"rate_hz": 0.0}, r"^f.toml \[flight_lidar\]: rate_hz"),
            ({"rate_hz": 50.0}, r"^f.toml \[flight_lidar\]: rate_hz: 50 scans per second do not fit"),
            ({"speed": 1}, r"^f.toml \[flight_lidar\]: speed: unknown key"),
            ({"horizontal": {"max_range_m": -1.0}}, r"^f.toml \[flight_lidar.horizontal\]: max_range_m"),
            ({"vertical": {"mode": "horizontal"}}, r"^f.toml \[flight_lidar.vertical\]: mode"),
            ({"vertical": {"beam": 3}}, r"^f.toml \[flight_lidar.vertical\]: beam: unknown key")):
        with pytest.raises(PerceptionError, match=message):
            FlightLidarConfig.from_mapping(mapping, "f.toml")
