"""The lidar's compiled ray caster (perception/raycast.py) against `mj_multiRay`, and the
compiled scan against the `mj_multiRay`-based scan (`Lidar._scan_multiray`)."""
import functools
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from perception import Lidar, LidarConfig, Pose, PoseError, SweepPlan, constant_twist_pose_fn, kinematic_sweep
from perception import raycast
from perception.lidar import RAY_GEOMGROUPS
from perception.pose import quat_from_rotvec, quat_from_yaw, quat_multiply
from sim.world.build import build_world
from sim.world.scenario import load_scenario

from exact_hfield import exact_hfield_hits

REGRESSION = Path(__file__).resolve().parents[3] / "scenarios" / "regression"
CUTOFF = 30.0
TOL = 1e-9
# hills and rock meshes; a hall (ceiling slab, structure boxes); trees (cylinders) on hills;
# rubble meshes; flat tiles with a parked quadrotor (boxes, cylinders, capsules, spheres)
SCENARIOS = ("hills_sites_at_heights", "paper_indoor", "trees_over_hills", "rough_rejected", "paper_blocked_first")


@functools.lru_cache(maxsize=None)
def _world(name):
    w = build_world(load_scenario(REGRESSION / f"{name}.toml"))
    mujoco.mj_forward(w.model, w.data)
    return w


@pytest.fixture(scope="module", params=SCENARIOS)
def world(request):
    return _world(request.param)


def _multiray(model, data, origin, vec, cutoff=CUTOFF):
    n = len(vec)
    geom, dist, normal = np.zeros(n, np.int32), np.zeros(n), np.zeros(3 * n)
    mujoco.mj_multiRay(model, data, np.asarray(origin, float), np.ascontiguousarray(vec).ravel(), RAY_GEOMGROUPS,
                       1, -1, geom, dist, normal, n, cutoff)
    hit = (geom >= 0) & (dist <= cutoff)
    return np.where(hit, geom, -1), np.where(hit, dist, -1.0), normal.reshape(-1, 3) * hit[:, None]


def _assert_same(model, data, caster, origin, vec, what):
    """The caster's hits, distances, normals (up to sign) and geoms are mj_multiRay's, or
    where they differ the exact ones (`_assert_caster_is_exact`); returns (rays hit, largest
    distance and normal deviation where they agree, rays where they differ)."""
    g0, d0, n0 = _multiray(model, data, origin, vec)
    g1, d1, n1 = caster.cast(data, origin, vec, CUTOFF)
    hit = (g0 >= 0) & (g1 >= 0)
    normal_off = np.minimum(np.abs(n0 - n1).max(axis=1), np.abs(n0 + n1).max(axis=1))
    differ = ((g0 >= 0) != (g1 >= 0)) | (hit & ((np.abs(d0 - d1) > TOL) | (normal_off > TOL)))
    for i in np.flatnonzero(differ):
        _assert_caster_is_exact(model, data, origin, vec[i], (g0[i], d0[i], n0[i]),
                                            (g1[i], d1[i], n1[i]), what)
    same = hit & ~differ
    dd = np.abs(d0[same] - d1[same]).max(initial=0.0)
    dn = normal_off[same].max(initial=0.0)
    # another geom only on a tie (a ray from inside a wall leaving through its face on the floor)
    assert np.all(np.abs(d0[same & (g0 != g1)] - d1[same & (g0 != g1)]) <= TOL), what
    return int(hit.sum()), dd, dn, int(differ.sum())


def _assert_caster_is_exact(model, data, origin, direction, mujoco_hit, caster_hit, what):
    """Where the caster and mj_multiRay differ, the caster must give the exact answer,
    computed in rational arithmetic from the height fields' triangles: the nearest hit,
    with that triangle's normal (either one's, where two touch there). MuJoCo's answer is
    then wrong or equivalent: a miss, a farther hit, a nearer one on a field that ray does
    not reach (a tile's edge triangle it rounds in), or the same hit with another touching
    triangle's normal or on the next tile. The ways MuJoCo 4.1 and 4.2 get such rays wrong
    are stated case by case in `test_known_mujoco_height_field_misses` and
    docs/perception.md."""
    (g0, d0, n0), (g1, d1, n1) = mujoco_hit, caster_hit
    case = f"{what}: caster and mj_multiRay differ at {origin.tolist()} along {direction.tolist()}: {d1} vs {d0}"
    assert g1 >= 0 and model.geom_type[g1] == raycast.HFIELD, case
    fields = np.flatnonzero(model.geom_type == raycast.HFIELD)
    exact = {int(g): exact_hfield_hits(model, data, int(g), origin, direction, CUTOFF) for g in fields}
    first = min((h.distance_m for hits in exact.values() for h in hits), default=None)
    assert first is not None, f"{case}; exactly, no triangle is hit"
    nearest = [h for hits in exact.values() for h in hits if h.distance_m == first]
    assert abs(d1 - first) <= TOL, f"{case}; exactly {first}"

    def a_touching_triangles(n):
        return any(abs(abs(n @ h.normal) - 1.0) <= TOL for h in nearest)
    assert a_touching_triangles(n1), case
    if g0 < 0 or d0 > d1 + TOL:
        return
    if abs(d0 - d1) <= TOL:
        assert g0 != g1 or a_touching_triangles(n0), case
        return
    assert int(g0) in exact and not any(abs(h.distance_m - d0) <= TOL for h in exact[int(g0)]), (
        f"{case}; MuJoCo's nearer hit is a true one")


def _rotation(yaw, tilt, roll=0.0):
    q = quat_multiply(quat_from_yaw(yaw), quat_multiply(quat_from_rotvec([0.0, tilt, 0.0]),
                                                        quat_from_rotvec([roll, 0.0, 0.0])))
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _fan(beams, yaw, tilt=0.0, roll=0.0):
    """A vertical 270 deg fan (centre beam down), turned."""
    a = np.linspace(-0.75 * math.pi, 0.75 * math.pi, beams)
    return np.stack([np.sin(a), np.zeros_like(a), -np.cos(a)], axis=1) @ _rotation(yaw, tilt, roll).T


def _spread(rng, n, grazing=0.5):
    """Unit directions: random, with a share grazing (a few degrees under the horizon)."""
    v = rng.normal(size=(n, 3))
    k = int(grazing * n)
    v[:k, 2] = -np.abs(v[:k, 2]) * rng.uniform(0.0, 0.1, k)
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _origins(world, rng):
    """(what, origin, directions): over the sites at scan height, inside the height fields'
    top boxes (under the hill tops, or a hair over flat ground), on tile boundaries, at the
    map's edge looking out."""
    terrain, scenario = world.terrain, world.scenario
    hx, hy = scenario.world.half_extent_m
    top = terrain.heights_m.max()
    h = scenario.mission.scan_height_m
    cases = []
    for s in world.site_ground_m:
        for yaw in np.linspace(0.0, math.pi, 5, endpoint=False):
            for tilt in (0.0, rng.normal(0.0, 0.3)):
                cases.append(("over a site", s + [rng.normal(0, 0.3), rng.normal(0, 0.3), h], _fan(361, yaw, tilt)))
    inside = 0
    for _ in range(400):
        xy = rng.uniform([-hx + 1, -hy + 1], [hx - 1, hy - 1])
        ground = world.height_at(xy)
        if top - ground > 1.0:
            z = ground + rng.uniform(0.2, top - ground - 0.2)
        elif inside < 4:
            z = ground + 1e-4  # flat tiles: their top box is 1 mm thick
        else:
            continue
        cases.append(("inside a top box", np.array([*xy, z]), _spread(rng, 150)))
        inside += 1
        if inside == 12:
            break
    # exactly over each site, fans exactly along the axes: rays in the planes of grid lines
    for s in world.site_ground_m:
        for k in range(4):
            yaw = 0.5 * math.pi * k
            offset = _rotation(yaw, 0.0) @ [0.1, 0.0, -0.1]   # the lidar's mount
            cases.append(("on grid lines", s + [0.0, 0.0, h] + offset, _fan(361, yaw)))
    tile = scenario.world.tile_m
    for offset in (0.0, 1e-7, -1e-3):
        x = -hx + tile + offset
        y = rng.uniform(-hy + 1, hy - 1)
        cases.append(("tile boundary", np.array([x, y, world.height_at([x, y]) + rng.uniform(0.3, 3.0)]),
                      np.concatenate([_fan(181, 0.5 * math.pi), _spread(rng, 100)])))
    for _ in range(4):
        side = rng.integers(4)
        xy = np.array([rng.uniform(-hx, hx), rng.uniform(-hy, hy)])
        xy[side % 2] = (hx, hy)[side % 2] * (1 if side < 2 else -1) * 0.97
        out = np.zeros(3)
        out[side % 2] = 1 if side < 2 else -1
        v = out + 0.3 * rng.normal(size=(100, 3))
        v[:, 2] = -np.abs(v[:, 2]) * 0.1
        cases.append(("leaving the map", np.array([*xy, world.height_at(xy) + 0.5]),
                      v / np.linalg.norm(v, axis=1, keepdims=True)))
    return cases, inside


def test_caster_matches_mj_multiray_on_mission_worlds(world):
    model, data = world.model, world.data
    caster = raycast.RayCaster(model, RAY_GEOMGROUPS)
    assert caster.supported
    cases, inside = _origins(world, np.random.default_rng(7))
    assert inside >= 4
    hits = 0
    for what, origin, vec in cases:
        hits += _assert_same(model, data, caster, origin, vec, what)[0]
    assert hits > 0.3 * sum(len(v) for _, _, v in cases)


def test_every_geom_type_also_turned_and_on_moving_bodies():
    """A turned height field (base box, side walls), a plane rectangle, each primitive turned,
    a mesh on a sliding body and a box on a mocap body: equal before and after they move.
    Not seen, as by mj_multiRay: a height field in group 3, transparent geoms, and an endless
    plane whose centre is farther than the cutoff (MuJoCo's elimination by bounding radius)."""
    rng = np.random.default_rng(3)
    spec = mujoco.MjSpec()
    n = 17
    field = rng.random((n, n)) ** 2
    spec.add_hfield(name="field", size=[3.0, 2.0, 1.5, 0.7], nrow=n, ncol=n, userdata=field.ravel().tolist())
    spec.add_hfield(name="hidden", size=[2.0, 2.0, 1.0, 0.5], nrow=5, ncol=5, userdata=[0.5] * 25)
    spec.add_mesh(name="rock", uservert=(rng.normal(size=(12, 3)) * [0.4, 0.3, 0.2]).ravel().tolist())
    spec.add_material(name="glass", rgba=[1, 1, 1, 0])
    wb = spec.worldbody
    tilt = quat_multiply(quat_from_yaw(0.4), quat_from_rotvec([0.15, -0.1, 0.0]))
    wb.add_geom(type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname="field", pos=[0.3, -0.2, 0.0], quat=tilt.tolist())
    wb.add_geom(type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname="hidden", pos=[0, 0, 0.5], group=3)
    wb.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[6, 5, 1], pos=[0, 0, -0.9])
    wb.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1], pos=[CUTOFF + 15, 0, -2.0])
    wb.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[3, 3, 0.05], pos=[0, 0, 3.0], rgba=[1, 1, 1, 0])
    wb.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[3, 3, 0.05], pos=[0, 0, 3.2], material="glass")
    kinds = (mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_CAPSULE,
             mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_ELLIPSOID)
    for i, kind in enumerate(kinds):
        q = quat_from_rotvec(rng.normal(size=3))
        wb.add_body(pos=[-2.0 + i, 1.5, 2.0]).add_geom(type=kind, size=[0.3, 0.2, 0.25], quat=q.tolist())
    slider = wb.add_body(pos=[1.0, -1.0, 2.2])
    slider.add_joint(type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[1, 0, 0])
    slider.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname="rock")
    wb.add_body(name="cart", mocap=True, pos=[-1.0, -1.0, 2.0]).add_geom(
        type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.3, 0.2, 0.1])
    model = spec.compile()
    data = mujoco.MjData(model)
    caster = raycast.RayCaster(model, RAY_GEOMGROUPS)
    assert caster.supported
    for moved in (False, True):
        if moved:
            data.qpos[0] = 0.7
            data.mocap_pos[0] = [-0.5, -0.4, 1.6]
            data.mocap_quat[0] = quat_from_yaw(0.8)
        mujoco.mj_forward(model, data)
        hit_types = set()
        for _ in range(25):
            origin = np.array([rng.uniform(-3, 3), rng.uniform(-2.5, 2.5), rng.uniform(-0.5, 4.0)])
            vec = np.concatenate([_spread(rng, 200, grazing=0.3), _fan(181, rng.uniform(0, 2 * math.pi), 0.3)])
            _assert_same(model, data, caster, origin, vec, f"moved={moved}")
            g = caster.cast(data, origin, vec, CUTOFF)[0]
            hit_types |= set(model.geom_type[g[g >= 0]].tolist())
        assert hit_types == set(raycast.SUPPORTED_TYPES), hit_types


def _synthetic_field():
    """A 9 x 9 random height field, 4 x 4 m, at (10, 0, 0): grid lines every 0.5 m from 8 m."""
    n = 9
    rng = np.random.default_rng(5)
    spec = mujoco.MjSpec()
    spec.add_hfield(name="f", size=[2.0, 2.0, 1.0, 0.5], nrow=n, ncol=n, userdata=rng.random(n * n).tolist())
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname="f", pos=[10.0, 0.0, 0.0])
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


def test_rays_along_grid_lines_and_cell_corners():
    """Fans in the plane of a grid line (the ray on the edge two cells share), from a grid
    vertex and from a cell corner diagonal, where rounding decides which cell's triangle
    takes the hit."""
    model, data = _synthetic_field()
    caster = raycast.RayCaster(model, RAY_GEOMGROUPS)
    a = np.linspace(-0.75 * math.pi, 0.75 * math.pi, 721)
    for x in (8.5, 9.0, 10.5, 11.5):   # grid lines (0.5 m apart from 8 m)
        for y in (-1.5, 0.1, 1.0):
            origin = np.array([x, y, 2.0])
            along_y = np.stack([np.zeros_like(a), np.sin(a), -np.cos(a)], axis=1)
            along_x = np.stack([np.sin(a), np.zeros_like(a), -np.cos(a)], axis=1)
            diagonal = np.stack([np.sin(a), np.sin(a), -np.cos(a) * math.sqrt(2.0)], axis=1) / math.sqrt(2.0)
            for vec in (along_y, along_x, diagonal):
                _assert_same(model, data, caster, origin, vec, f"grid line at {origin}")


def _scans(lidar, data, t0, pose_fn, truth, count):
    return [lidar.scan(data, t0 + k * lidar.config.scan_period_s, pose_fn, truth) for k in range(count)]


def _assert_scans_equal(a, b):
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(np.isnan(x.ranges_m), np.isnan(y.ranges_m))
        np.testing.assert_allclose(x.ranges_m, y.ranges_m, rtol=0, atol=TOL)
        np.testing.assert_allclose(x.points_m, y.points_m, rtol=0, atol=TOL)
        np.testing.assert_allclose(x.origin_m, y.origin_m, rtol=0, atol=TOL)
        np.testing.assert_array_equal(x.beam_time_s, y.beam_time_s)


@pytest.mark.parametrize("name", ["hills_sites_at_heights", "paper_blocked_first", "paper_indoor"])
def test_scan_equals_the_mj_multiray_scan(name):
    """Default noise and dropouts, the same seed: the same returns, ranges and points, so the
    random draws are the same ones in the same order."""
    world = _world(name)
    model, data = world.model, world.data
    h = world.scenario.mission.scan_height_m
    for i, site in enumerate(world.site_ground_m[:2]):
        fast, slow = (Lidar(model, LidarConfig(seed=11 + i)) for _ in range(2))
        slow._caster = None  # mj_multiRay
        assert fast._caster is not None
        plan = SweepPlan(tuple(site + [0.07, -0.04, h]), yaw_start_rad=0.4 * i, yaw_span_rad=math.pi / 4)
        error = PoseError(position_bias_m=0.05, attitude_bias_rad=0.01, position_jitter_m=0.01,
                          attitude_jitter_rad=0.003)
        a = kinematic_sweep(fast, data, plan, np.random.default_rng(i), error)
        b = kinematic_sweep(slow, data, plan, np.random.default_rng(i), error)
        _assert_scans_equal(a.scans, b.scans)
        assert sum(s.returns for s in a.scans) > 1000


def test_flying_scan_equals_the_mj_multiray_scan():
    """The true motion read from MjData (a vehicle climbing, drifting and turning)."""
    world = _world("trees_over_hills")
    model = world.model
    data = mujoco.MjData(model)
    site = world.site_ground_m[0]
    data.qpos[:3] = site + [0.2, -0.1, world.scenario.mission.scan_height_m]
    data.qpos[3:7] = quat_multiply(quat_from_yaw(0.7), quat_from_rotvec([0.05, -0.08, 0.0]))
    data.qvel[:6] = [0.4, -0.3, 0.2, 0.3, -0.2, 2.0]
    mujoco.mj_forward(model, data)
    fast, slow = Lidar(model, LidarConfig(seed=5)), Lidar(model, LidarConfig(seed=5))
    slow._caster = None
    body = fast.body_id
    estimate = constant_twist_pose_fn(Pose(data.xpos[body] + [0.03, 0.0, -0.02], data.xquat[body].copy()),
                                      np.array([0.4, -0.3, 0.2]), np.array([0.0, 0.0, 2.0]), data.time)
    _assert_scans_equal(_scans(fast, data, data.time, estimate, None, 6),
                        _scans(slow, data, data.time, estimate, None, 6))


def test_a_geom_type_the_caster_does_not_handle_keeps_mj_multiray(monkeypatch):
    world = _world("paper_blocked_first")
    monkeypatch.setattr(raycast, "SUPPORTED_TYPES", tuple(t for t in raycast.SUPPORTED_TYPES if t != raycast.BOX))
    slow = Lidar(world.model, LidarConfig(seed=2))
    assert slow._caster is None
    monkeypatch.undo()
    fast = Lidar(world.model, LidarConfig(seed=2))
    site = world.site_ground_m[0] + [0.0, 0.0, 5.0]
    truth = lambda t: Pose(site, quat_from_yaw(1.5 * t))  # noqa: E731
    _assert_scans_equal(_scans(fast, world.data, 0.0, truth, truth, 4), _scans(slow, world.data, 0.0, truth, truth, 4))


PYRAMID = """<mujoco><asset><hfield name="f" nrow="3" ncol="3" size="1 1 1 0.1" elevation="0 0 0  0 1 0  0 0 0"/>
</asset><worldbody><geom type="hfield" hfield="f"/></worldbody></mujoco>"""


def test_known_mujoco_height_field_misses():
    """The cases to report upstream (docs/perception.md, "The caster and MuJoCo"), each
    judged by the exact intersection.

    1. A ray on an edge two triangles share: a 3 x 3 height field with one raised centre
       vertex (a pyramid), rays from (-1, 0, 2) in the plane y = 0, the grid line under the
       ridge. MuJoCo 4.1 and 4.2 round some of them out of both faces of the ridge and
       report the ground beyond it; the caster's watertight triangle test hits the ridge.
    2. A ray leaving the field's top box through its vertical edge (the issue's case:
       `test_rays_along_grid_lines_and_cell_corners`' diagonal from (8.5, -1.5, 2)). MuJoCo
       4.1 rounded it out of both faces, lost the cells beyond and missed the field;
       MuJoCo 4.2 hits, as the caster does.
    """
    model = mujoco.MjModel.from_xml_string(PYRAMID)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    caster = raycast.RayCaster(model, RAY_GEOMGROUPS)
    a = np.linspace(0.05, 0.78, 2000)   # all reach the field
    origin = np.array([-1.0, 0.0, 2.0])
    vec = np.stack([np.sin(a), np.zeros_like(a), -np.cos(a)], axis=1)
    g0, d0, _ = _multiray(model, data, origin, vec)
    g1, d1, _ = caster.cast(data, origin, vec, CUTOFF)
    exact = np.array([exact_hfield_hits(model, data, 0, origin, v, CUTOFF)[0].distance_m for v in vec])
    np.testing.assert_allclose(d1, exact, rtol=0, atol=TOL)
    through = np.flatnonzero(np.abs(d0 - exact) > TOL)
    ground_z = origin[2] + d0[through] * vec[through, 2]
    assert np.all(d0[through] > exact[through]) and np.all(np.abs(ground_z) < 1e-9), "MuJoCo's others: the ground beyond"
    assert through.size > 0, (f"MuJoCo {mujoco.__version__} now hits the ridge on every ray: the known "
                              "difference is fixed upstream, so drop it from _assert_caster_is_exact and the docs")

    model, data = _synthetic_field()
    caster = raycast.RayCaster(model, RAY_GEOMGROUPS)
    origin = np.array([8.5, -1.5, 2.0])
    vec = np.array([[0.6680787623627816, 0.6680787623627816, -0.32763017956169366]])
    exact = exact_hfield_hits(model, data, 0, origin, vec[0], CUTOFF)[0]
    assert exact.distance_m == pytest.approx(4.673193328248284, abs=1e-12)
    assert caster.cast(data, origin, vec, CUTOFF)[1][0] == pytest.approx(exact.distance_m, abs=TOL)
    assert _multiray(model, data, origin, vec)[1][0] == pytest.approx(exact.distance_m, abs=TOL)


def test_a_shared_caster_serves_only_its_own_unchanged_model():
    """A run's lidars share one caster per model (`raycast.shared_caster`): the same object while the model
    reads the same, a new one, casting as a fresh caster does, once its visibility or height field changed,
    and never another model's, even of the same scenario."""
    w = build_world(load_scenario(REGRESSION / "hills_sites_at_heights.toml"))
    model, data = w.model, w.data
    mujoco.mj_forward(model, data)
    first = raycast.shared_caster(model, RAY_GEOMGROUPS)
    assert raycast.shared_caster(model, RAY_GEOMGROUPS) is first
    other = build_world(load_scenario(REGRESSION / "hills_sites_at_heights.toml")).model
    assert raycast.shared_caster(other, RAY_GEOMGROUPS) is not first
    origin = np.array([0.0, 0.0, w.height_at((0.0, 0.0)) + 8.0])
    vec = _fan(64, 0.3, tilt=0.2)

    def cast(caster):
        return tuple(np.copy(a) for a in caster.cast(data, origin, vec, CUTOFF))

    # the height field raised: the caster made before it reads the old heights, the shared one the new
    model.hfield_data[:] = np.minimum(model.hfield_data + 0.3, 1.0)
    raised = raycast.shared_caster(model, RAY_GEOMGROUPS)
    assert raised is not first
    now = cast(raised)
    assert (now[0] >= 0).sum() > 32
    assert not np.array_equal(now[1], cast(first)[1])
    for a, b in zip(now, cast(raycast.RayCaster(model, RAY_GEOMGROUPS))):
        assert np.array_equal(a, b)
    # a geom made transparent is no longer among those cast against
    g = int(raised.geom_ids[-1])
    model.geom_rgba[g, 3] = 0.0
    if model.geom_matid[g] >= 0:
        model.mat_rgba[model.geom_matid[g], 3] = 0.0
    hidden = raycast.shared_caster(model, RAY_GEOMGROUPS)
    assert hidden is not raised and g not in hidden.geom_ids
    assert raycast.shared_caster(model, RAY_GEOMGROUPS) is hidden
