"""Compile (or load from the cache) every numba kernel a mission uses, once.

`make setup` runs `python -m sim.mission.warmup`, so a newcomer's first `landsite run`
does not spend a minute or more compiling inside what it reports as planning time. In a
process, `warm_up_kernels()` returns the seconds spent per part; the run
reports them apart from planning (`kernel_load_s` in summary.json).
"""
from __future__ import annotations

import os
import sys
import time


def warm_up_planner(algorithm: str = "ppcp") -> float:
    """Load the planner's kernels for `algorithm` and the route planner's; seconds spent."""
    from planner import warm_up
    from planner.paths import warm_up as warm_paths
    from planner.replan import warm_up as warm_replan

    t0 = time.perf_counter()
    warm_up(algorithm)
    warm_paths()
    warm_replan()  # the live index's repair and the leg replan (issue 29)
    return time.perf_counter() - t0


def warm_up_controller() -> float:
    """Fly the bare quadrotor for a few control ticks: the cascade, mixer and trajectory kernels."""
    import mujoco
    import numpy as np

    from controller.trajectory import MinJerkPath, table_positions
    from sim.physics.flight import Flight
    from sim.physics.vehicle import VEHICLE_XML, Vehicle

    t0 = time.perf_counter()
    model = mujoco.MjModel.from_xml_path(str(VEHICLE_XML))
    data = mujoco.MjData(model)
    Vehicle(model, data).place(data, [0.0, 0.0, 2.0])
    Flight.build(model, data).hover(np.array([0.0, 0.0, 2.0]), 0.05, yaw_rad=0.0, yaw_to_rad=0.1)
    # a leg's reference sampled at once (the in-flight map's change detection)
    table_positions(MinJerkPath([[0.0, 0.0, 2.0], [1.0, 0.0, 2.0]], [0.0, 0.0], 0.0, durations_s=[1.0]).table,
                    np.array([0.0, 0.5]))
    return time.perf_counter() - t0


def warm_up_lidar() -> float:
    """One scan and one plain cast in a small world with every geom type the lidar's ray
    caster handles (perception/raycast.py: `twist_poses`, `lidar_rays`, `lidar_points`, `_cast`)."""
    import mujoco
    import numpy as np

    from perception.lidar import Lidar, LidarConfig, constant_twist_pose_fn
    from perception.pose import Pose, quat_from_yaw

    t0 = time.perf_counter()
    spec = mujoco.MjSpec()
    x = np.linspace(-4.0, 4.0, 9)
    spec.add_hfield(name="ground", size=[4.0, 4.0, 1.0, 0.5], nrow=9, ncol=9,
                    userdata=(0.5 + 0.5 * np.sin(x)[:, None] * np.cos(x)[None, :]).ravel().tolist())
    spec.add_mesh(name="rock", uservert=[0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1])
    world = spec.worldbody
    world.add_geom(type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname="ground")
    world.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1], pos=[0, 0, -1])
    for kind, pos in ((mujoco.mjtGeom.mjGEOM_BOX, [1, 0, 1.5]), (mujoco.mjtGeom.mjGEOM_SPHERE, [-1, 0, 1.5]),
                      (mujoco.mjtGeom.mjGEOM_CAPSULE, [0, 1, 1.5]), (mujoco.mjtGeom.mjGEOM_CYLINDER, [0, -1, 1.5]),
                      (mujoco.mjtGeom.mjGEOM_ELLIPSOID, [2, 2, 1.5])):
        world.add_body(pos=pos).add_geom(type=kind, size=[0.2, 0.3, 0.25])
    world.add_body(pos=[-2, -2, 1.2]).add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname="rock")
    world.add_body(name="sensor", mocap=True).add_site(name="lidar")
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    lidar = Lidar(model, LidarConfig(beams=181))
    pose = Pose(np.array([0.0, 0.0, 3.0]), quat_from_yaw(0.3))
    hover = constant_twist_pose_fn(pose, np.zeros(3), np.zeros(3), 0.0)  # what a mission scans with
    lidar.scan(data, 0.0, hover, hover)
    lidar._caster.cast(data, pose.position_m, lidar._beams, 30.0)
    # The in-flight scans as rays, into the occupancy map (perception/flight_scan.py, occupancy.py).
    from perception.occupancy import warm_up as warm_occupancy

    lidar.scan_rays(data, 0.0, hover, hover, turret_yaw_rad=0.2)
    warm_occupancy()
    return time.perf_counter() - t0


def warm_up_perception() -> float:
    """Fuse a sweep's worth of points into an elevation map and assess a site on it: the map's and the
    assessor's kernels (perception/elevation.py, perception/assess_kernels.py); and judge a raster of
    touchdowns as the truth label does (perception/landable.py)."""
    import mujoco
    import numpy as np

    from perception.assess import AssessConfig, assess_site, landable_limits
    from perception.elevation import ElevationMap
    from perception.landable import RasterRows, all_exceed
    from sim.physics.vehicle import VEHICLE_XML
    from sim.world.contents import vehicle_footprint

    t0 = time.perf_counter()
    rng = np.random.default_rng(0)
    xy = rng.uniform(-1.5, 1.5, (20000, 2))
    emap = ElevationMap((0.0, 0.0), half_size_m=1.5)
    emap.add_points(np.column_stack([xy, rng.normal(0.0, 0.01, len(xy))]), origin_m=(0.0, 0.0, 3.0))
    footprint = vehicle_footprint(mujoco.MjModel.from_xml_path(str(VEHICLE_XML)))
    assess_site(emap, (0.0, 0.0), footprint)
    # the truth label's judgement of touchdown rasters (sim/world/contents.py)
    dx = np.linspace(0.0, footprint.radius_m, 50)
    heights = rng.normal(0.0, 0.01, (20, 50))
    all_exceed(dx, np.zeros_like(dx), heights, heights, heights, np.zeros(2), footprint,
               landable_limits(footprint, AssessConfig()), 1.0, False)
    # ... and as a site's contents are judged decisively bad (`RasterRows` on the shared, read-only layout of
    # sim/world/contents.py, and the rows of it still in doubt, writable: each its own kernel signature)
    shared = np.arange(50, dtype=np.int64)
    shared.flags.writeable = False
    for base in (shared[:20], shared[:20].copy()):
        for offsets in (shared, shared.copy()):
            rows = RasterRows(np.zeros(70), base, offsets)
            all_exceed(shared * 0.0, shared * 0.0, rows, rows, rows, np.zeros(2), footprint,
                       landable_limits(footprint, AssessConfig()), 1.0, False)
            rows.gather()
    from sim.world.contents import _axis_bound

    _axis_bound(np.ones((3, 3), bool))  # the top faces' shortcut
    flat_dx = np.linspace(0.0, footprint.radius_m, 50)
    flat_dx.flags.writeable = False
    all_exceed(flat_dx, flat_dx, heights, heights, heights, np.zeros(2), footprint,
               landable_limits(footprint, AssessConfig()), 1.0, False)
    return time.perf_counter() - t0


def warm_up_mission() -> float:
    """The structure clearance, the rover's drive, the in-flight scans' tick step (with the rays and the map
    update it calls) and the closest approach to unmapped structures: compiled, built (or loaded) on import;
    the fault monitors' kernels, loaded here."""
    t0 = time.perf_counter()
    import perception.flight_kernel  # noqa: F401
    import sim.inflight.approach  # noqa: F401
    import sim.mission.clearance  # noqa: F401
    import sim.physics.rover  # noqa: F401
    from sim.faults.detect import warm_up_monitors

    warm_up_monitors()
    return time.perf_counter() - t0


def warm_up_planners() -> dict[str, float]:
    return {"planner_s": warm_up_planner("ppcp") + warm_up_planner("exact")}


def warm_up_flight() -> dict[str, float]:
    return {"controller_s": warm_up_controller(), "lidar_s": warm_up_lidar(), "perception_s": warm_up_perception(),
            "mission_s": warm_up_mission()}


def _with_cpu_time(part):
    """`part`'s seconds per kernel group, and the CPU seconds its process spent (what a loaded machine
    does not inflate)."""
    cpu0 = time.process_time()
    times = part()
    return times, time.process_time() - cpu0


def warm_up_kernels() -> dict[str, float]:
    return warm_up_planners() | warm_up_flight()


def main() -> int:
    """Compile in two processes when there are two cores: the planner's kernels (about half of the
    compile time) beside everything else's; they share no module, so no cache file is written twice."""
    from concurrent.futures import ProcessPoolExecutor

    t0 = time.perf_counter()
    if (os.cpu_count() or 1) >= 2:
        with ProcessPoolExecutor(max_workers=2) as pool:
            parts = [pool.submit(_with_cpu_time, part).result for part in (warm_up_planners, warm_up_flight)]
            (planners, cpu_a), (flight, cpu_b) = parts[0](), parts[1]()
        times, cpu_s = planners | flight, cpu_a + cpu_b
    else:
        times, cpu_s = _with_cpu_time(warm_up_kernels)
    print(f"numba kernels ready in {time.perf_counter() - t0:.1f} s ({cpu_s:.0f} s of CPU): "
          + ", ".join(f"{k[:-2]} {v:.1f} s" for k, v in times.items()), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
