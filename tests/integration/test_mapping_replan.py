"""Scan -> map update -> change detection -> leg replan, end to end, on a kinematic flight past an unmapped wall.

The vehicle follows its leg as a point (no physics: that is the mission's part) through a MuJoCo world whose
wall the prior map lacks, scans with both in-flight scanners at 10 Hz (the lidar's noise model), learns the
wall, replans the leg when the wall comes within the clearance of what is left of it, and must never come
closer to the wall than the clearance, never exceed the speed cap, and arrive.
"""
import math

import mujoco
import numpy as np
import pytest

from perception.flight_scan import FlightLidarConfig, FlightScanner
from perception.lidar import LidarConfig, constant_twist_pose_fn
from perception.occupancy import OccupancyMap, column_ground_m
from perception.pose import Pose, quat_from_yaw
from planner.paths import FlightSpace, plan_from
from planner.replan import (LiveSpace, VehicleState, map_change_near, polyline_samples, replan_leg,
                            safe_speed_mps)

HALF_M, RELIEF_M, N = 40.0, 2.0, 81
WALL_LO, WALL_HI = np.array([-12.0, 10.0, 0.0]), np.array([12.0, 11.0, 20.0])
CELL_M, INFLATION_M, ACCEL_MPS2, CRUISE_MPS, DT_S = 1.0, 1.2, 3.0, 6.0, 0.1


def hills(xy):
    xy = np.asarray(xy, float).reshape(-1, 2)
    return 0.5 * RELIEF_M * (1.0 + np.sin(xy[:, 0] / 7.0) * np.cos(xy[:, 1] / 9.0))


def world():
    spec = mujoco.MjSpec()
    g = np.linspace(-HALF_M, HALF_M, N)
    X, Y = np.meshgrid(g, g)
    spec.add_hfield(name="ground", size=[HALF_M, HALF_M, RELIEF_M, 1.0], nrow=N, ncol=N,
                    userdata=(hills(np.column_stack([X.ravel(), Y.ravel()])) / RELIEF_M).tolist())
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname="ground")
    centre, half = 0.5 * (WALL_LO + WALL_HI), 0.5 * (WALL_HI - WALL_LO)
    spec.worldbody.add_body(pos=centre.tolist()).add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=half.tolist())
    spec.worldbody.add_body(name="vehicle", mocap=True).add_site(name="lidar")
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


def prior_space():
    """The prior map on the planner's grid: the hills, no wall; the cruise floor 4 m over the ground."""
    n = int(2 * HALF_M / CELL_M) - 1
    nz = 16
    origin = (-HALF_M + CELL_M, -HALF_M + CELL_M, 0.0)
    X, Y = np.meshgrid(origin[0] + CELL_M * np.arange(n), origin[1] + CELL_M * np.arange(n))
    ground = hills(np.column_stack([X.ravel(), Y.ravel()])).reshape(n, n)
    z = CELL_M * np.arange(nz)
    occupied = z[:, None, None] < ground[None]
    return FlightSpace(occupied, origin, CELL_M, ground + 4.0, nz - 1 - INFLATION_M, INFLATION_M)


def wall_distance(points):
    outside = np.maximum(np.maximum(WALL_LO - points, points - WALL_HI), 0.0)
    return np.linalg.norm(outside, axis=1)


def advance(path, position, distance):
    """The point `distance` further along the polyline from `position` (which lies on it), and the rest."""
    pts = np.vstack([position, path])
    for i in range(len(pts) - 1):
        seg = float(np.linalg.norm(pts[i + 1] - pts[i]))
        if distance <= seg:
            p = pts[i] + (pts[i + 1] - pts[i]) * (distance / seg if seg > 0 else 0.0)
            return p, pts[i + 1:]
        distance -= seg
    return pts[-1], pts[-1:]


DEV_SEEDS = (3,)
HELD_OUT_SEEDS = (9,)


@pytest.mark.parametrize("seed", DEV_SEEDS + HELD_OUT_SEEDS)
def test_an_unmapped_wall_is_seen_in_time_and_flown_around(seed):
    model, data = world()
    space = prior_space()
    live = LiveSpace(space)
    shape = space.occupied.shape
    omap = OccupancyMap(space.origin_m, space.cell_m, shape,
                        column_ground_m(hills, space.origin_m, space.cell_m, shape), prior_occupied=space.occupied)
    cfg = FlightLidarConfig(horizontal=LidarConfig(mode="horizontal", beams=271, seed=seed),
                            vertical=LidarConfig(mode="vertical", beams=271, seed=seed + 1))
    scanner = FlightScanner(model, cfg)
    start, goal = np.array([0.0, -30.0, 7.0]), np.array([0.0, 30.0, 7.0])
    path = plan_from(live.index, start, goal[None]).paths_m[0]
    assert len(path) == 2  # the prior map knows no wall: straight through it
    position, velocity = start.copy(), np.zeros(3)
    queue = []  # positions of a brake still to fly
    pending = False  # a change seen while braking is acted on once the brake is flown
    flown, replans, speeds, caps = [start.copy()], 0, [], []
    t = 0.0
    for _ in range(600):
        if np.linalg.norm(position - goal) < 0.05:
            break
        pose = Pose(position, quat_from_yaw(0.0))
        motion = constant_twist_pose_fn(pose, velocity, np.zeros(3), t, body_rates=False)
        data.mocap_pos[0] = position
        mujoco.mj_forward(model, data)
        look = (path[0] - position) if np.linalg.norm(path[0] - position) > 0.5 else path[-1] - position
        scan = scanner.scan(data, t, motion, velocity, true_pose_fn=motion, look_along=look)  # 1. scan
        update = omap.integrate(scan.origins_m, scan.ends_m, scan.hit)      # 2. map update
        if live.add_occupied(update.newly_occupied):
            ahead = polyline_samples(np.vstack([position, path]), 0.25)
            change = map_change_near(ahead, omap.cell_centres_m(update.newly_occupied), CELL_M,  # 3. change
                                     INFLATION_M, 0.25)
            pending |= change.threatened
        if pending and not queue:
            pending = False
            leg = replan_leg(live, VehicleState(position, velocity, np.zeros(3)), goal, ACCEL_MPS2)  # 4.
            assert leg.ok, leg.reason
            replans += 1
            times = np.arange(DT_S, leg.brake.duration_s + 1e-9, DT_S)
            queue = list(leg.brake.positions_m(times)) + [leg.brake.stop_m]
            path = leg.path_m[1:]
        if queue:
            new = queue.pop(0)
        else:
            ahead = np.vstack([position, path])
            left = float(np.sum(np.linalg.norm(np.diff(ahead, axis=0), axis=1)))
            free = omap.free_path_range_m(ahead, cfg.max_range_m, radius_m=INFLATION_M - 0.05)
            cap = safe_speed_mps(free, INFLATION_M, ACCEL_MPS2, latency_s=cfg.period_s, path_left_m=left)
            speed = min(CRUISE_MPS, cap, float(np.linalg.norm(velocity)) + ACCEL_MPS2 * DT_S)
            caps.append(cap)
            speeds.append(speed)
            new, path = advance(path, position, speed * DT_S)
        velocity = (new - position) / DT_S
        position = new
        flown.append(position.copy())
        t += DT_S
    flown = np.array(flown)
    assert np.linalg.norm(position - goal) < 0.05, "did not arrive"
    assert replans >= 1
    # never closer to the unmapped wall than the clearance (the brake stays in space seen free)
    dense = polyline_samples(flown, 0.05)
    assert wall_distance(dense).min() >= INFLATION_M - 0.05
    # it went round the wall's end, and never flew faster than the cap allowed
    assert np.abs(flown[:, 0]).max() > 12.0 + INFLATION_M - 0.05
    assert all(s <= c + 1e-9 for s, c in zip(speeds, caps))
    # the wall is on the map now; nothing else was learned occupied but the wall (no phantoms)
    new = omap.occupied() & ~space.occupied
    centres = omap.cell_centres_m(np.flatnonzero(new.ravel()))
    assert len(centres) > 30 and wall_distance(centres).max() <= 0.5 * math.sqrt(3) * CELL_M + 0.02
