import mujoco
import numpy as np
import pytest

from sim.physics.vehicle import FEET
from sim.world.build import MARKER_GROUP, build_world
from sim.world.scenario import ScenarioError, parse_scenario


@pytest.fixture
def hilly(raw):
    raw["world"].update(terrain="hills", relief_m=5.0)
    return parse_scenario(raw)


def test_same_scenario_same_model_bytes(hilly, raw):
    a, b = build_world(hilly), build_world(hilly)
    assert a.model_bytes() == b.model_bytes()
    assert np.array_equal(a.data.qpos, b.data.qpos)
    raw["seed"] = 99
    c = build_world(parse_scenario(raw))
    assert c.model_bytes() != a.model_bytes()


def test_height_field_surface_is_the_terrain(hilly):
    world = build_world(hilly)
    m, d = world.model, world.data
    rng = np.random.default_rng(0)
    geomgroup = np.array([1, 0, 0, 0, 0, 0], np.uint8)  # terrain only
    for x, y in rng.uniform(-55, 55, size=(40, 2)):
        geom = np.zeros(1, np.int32)
        dist = mujoco.mj_ray(m, d, np.array([x, y, 50.0]), np.array([0, 0, -1.0]), geomgroup, 1, -1, geom)
        # MuJoCo triangulates each cell, height_at is bilinear: equal to a millimetre
        assert 50.0 - dist == pytest.approx(world.height_at((x, y)), abs=2e-3)


def test_markers_are_visual_only(hilly):
    m = build_world(hilly).model
    markers = [i for i in range(m.ngeom) if m.geom(i).name.startswith("marker_")]
    assert len(markers) > 10
    for g in markers:
        assert m.geom_group[g] == MARKER_GROUP
        assert m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0
    assert all(m.geom_group[g] < MARKER_GROUP for g in range(m.ngeom) if g not in markers and
               m.geom_bodyid[g] == 0)


def test_cameras_and_vehicle_names(hilly):
    world = build_world(hilly)
    m = world.model
    for cam in ("chase", "overview"):
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, cam) >= 0
    assert m.cam_mode[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "chase")] == \
        mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM
    for name in ("rotor0", "rotor3", "lidar"):
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name) >= 0
    assert {m.geom(g).name for g in world.foot_geom_ids} == set(FEET)
    assert m.opt.timestep <= 0.002


def test_vehicle_rests_on_the_base_pad(hilly):
    world = build_world(hilly)
    m, d = world.model, world.data
    start = d.qpos[:3].copy()
    while d.time < 1.0:
        mujoco.mj_step(m, d)
    assert np.linalg.norm(d.qpos[:3] - start) < 0.01
    touching = {d.contact[i].geom1 for i in range(d.ncon)} | {d.contact[i].geom2 for i in range(d.ncon)}
    vehicle_touching = touching & world.vehicle_geom_ids
    assert vehicle_touching and vehicle_touching <= world.foot_geom_ids
    assert d.qpos[2] - world.base_ground_m[2] == pytest.approx(world.rest_height_m, abs=0.01)


def test_site_truth_builds_obstacles_deterministically(raw):
    raw["sites"][0].update(truth="blocked", obstacle="parked_quadrotor")
    raw["sites"][1].update(truth="rough", rubble_m=0.15)
    raw["sites"].append({"name": "site3", "xy": [-10, 40], "p_good": 0.5, "sense_cost": 10.0,
                         "land_cost": 10.0, "truth": "slope", "slope_deg": 15.0})
    raw["sites"].append({"name": "site4", "xy": [45, -20], "p_good": 0.5, "sense_cost": 10.0,
                         "land_cost": 10.0, "truth": "blocked", "obstacle": "rocks"})
    sc = parse_scenario(raw)
    a, b = build_world(sc), build_world(sc)
    assert a.model_bytes() == b.model_bytes()
    m = a.model
    all_clear = [{k: v for k, v in site.items() if k not in ("obstacle", "rubble_m", "slope_deg")} | {"truth": "clear"}
                 for site in raw["sites"]]
    clear = build_world(parse_scenario({**raw, "sites": all_clear}))
    assert m.ngeom > clear.model.ngeom
    for site, ground in zip(sc.sites, a.site_ground_m):
        near = [g for g in range(m.ngeom) if g not in a.vehicle_geom_ids
                and not m.geom(g).name.startswith(("marker_", "terrain_"))
                and np.linalg.norm(a.data.geom_xpos[g][:2] - ground[:2]) < 2.0]
        assert near, site.name
        assert all(m.geom_group[g] <= 2 and m.geom_contype[g] != 0 for g in near)


def test_bad_site_contents_must_really_be_bad(raw):
    # 10.5 deg against the 10 deg limit is decided by noise, not decisively bad (gentler ramps are refused
    # by the scenario parser already); the error names the smallest slope that is: 10 % over the limit.
    raw["sites"][0].update(truth="slope", slope_deg=10.5)
    with pytest.raises(ScenarioError, match=r"sites\[0\]\.slope_deg: .*20 draws of 'slope'.*smallest that works is 11$"):
        build_world(parse_scenario(raw))


def test_declared_rough_site_is_decisively_rough(raw):
    """Rubble of 5 cm builds pieces at 1.02-1.12 of the 4 cm step limit, which perception calls landable
    about as often as not: the scenario is refused, naming the smallest rubble_m that works, and that
    value builds a site outside the indeterminate band."""
    import dataclasses

    from perception.assess import AssessConfig
    from sim.physics.vehicle import VEHICLE_XML
    from sim.world import contents
    from sim.world.build import _decisive_draw
    from sim.world.geometry import build_world_geometry

    def terrain_ground(sc, i):
        xy = sc.sites[i].xy
        return (float(xy[0]), float(xy[1])), float(build_world_geometry(sc).terrain.height_at(xy))

    raw["sites"][0].update(truth="rough", rubble_m=0.05)
    with pytest.raises(ScenarioError, match=r"sites\[0\]\.rubble_m: 0\.05 is not decisively bad") as err:
        build_world(parse_scenario(raw))
    smallest = float(str(err.value).rsplit(" ", 1)[1])
    assert 0.05 < smallest <= 0.1
    # The named value works: its first decisive draw in the fixed sequence is outside the band.
    footprint = contents.vehicle_footprint(mujoco.MjModel.from_xml_path(str(VEHICLE_XML)))
    sc = parse_scenario(raw)
    xy, z = terrain_ground(sc, 0)
    seed = _decisive_draw(contents.add_rubble, {"height_m": smallest}, [sc.seed, 0x517E, 0], xy, z, footprint,
                          AssessConfig())
    assert seed is not None
    feature = contents.add_rubble(mujoco.MjSpec(), xy, z, np.random.default_rng(seed), height_m=smallest)
    label = contents.ground_truth_label([feature], xy, z, dataclasses.replace(footprint, margin_m=0.0))
    assert not label.landable and label.limit_usage >= 1.1


def test_a_site_bad_only_by_less_than_the_lidar_resolves_is_not_decisively_bad():
    """The 6 cm rubble draw the vehicle landed on (seed 1 of tests/integration/test_declared_bad_sites.py):
    every spot is 1.12 of the step limit for the bare airframe, the best one 4.3 cm with the touchdown
    allowance beyond the circle, which the assessor read as 3.97 cm. Bad by 10 % but not by the 1.5 cm the
    sensed heights may be low by, so the builder must not keep it."""
    import dataclasses

    from perception.assess import AssessConfig
    from sim.physics.vehicle import VEHICLE_XML
    from sim.world import contents

    footprint = contents.vehicle_footprint(mujoco.MjModel.from_xml_path(str(VEHICLE_XML)))
    xy, z = (15.0, 10.0), 0.0
    feature = contents.add_rubble(mujoco.MjSpec(), xy, z, np.random.default_rng([1, 0x517E, 0, 0]), height_m=0.06)
    bare = dataclasses.replace(footprint, margin_m=0.0)
    label = contents.ground_truth_label([feature], xy, z, bare)
    assert not label.landable and label.limit_usage >= 1.1
    assert contents.ground_truth_label([feature], xy, z, bare, height_allowance_m=0.005).landable
    assert not contents.decisively_unlandable([feature], xy, z, footprint, AssessConfig())


def test_the_touchdown_layout_kept_for_reuse_is_that_of_its_own_footprint_and_radius():
    """`_Touchdowns` takes its sample indices from a cache: whatever was asked before, each footprint and
    shift radius must get the layout made for it, and each touchdown's row must be its own window's samples
    (the raster's kept cells around it), as the raster form (`plane_rows`) reads them too."""
    import dataclasses

    from perception.assess import AssessConfig
    from sim.physics.vehicle import VEHICLE_XML
    from sim.world import contents

    footprint = contents.vehicle_footprint(mujoco.MjModel.from_xml_path(str(VEHICLE_XML)))
    xy, z = (15.0, 10.0), 0.0
    feature = contents.add_rubble(mujoco.MjSpec(), xy, z, np.random.default_rng([1, 0x517E, 0, 0]), height_m=0.06)
    asked = [(dataclasses.replace(footprint, margin_m=m), AssessConfig(shift_radius_m=r))
             for m in (0.0, 0.06) for r in (0.3, 0.45)]
    counts = set()
    for fp, config in asked + asked[::-1]:
        t = contents._Touchdowns([feature], xy, z, fp, config, 0.0)
        fresh = contents._touchdown_layout.__wrapped__(fp, config.shift_radius_m, t.above.shape)
        for got, want in zip((t._keep, t.dx, t.dy, t._n, t._index, t._base, t._offsets), fresh):
            assert np.array_equal(got, want)
        n, width = t._n, t.above.shape[1]
        for row in (0, len(t._base) // 2, len(t._base) - 1):
            r, c = divmod(int(t._base[row]), width)
            window = t.above[r:r + n, c:c + n].ravel()[t._keep]
            assert np.array_equal(next(t.planes())[0][row], window)
            assert np.array_equal(next(t.plane_rows())[0].gather()[row], window)
        counts.add(t._index.shape)
    assert len(counts) == len(asked)  # four layouts, none served for another


def test_the_narrow_face_shortcut_answers_as_the_distance_transform():
    # Faces of every size and place, touching the raster's edges or not, with strips across it: the bounds
    # that skip the transform may only skip those whose largest inner distance is short of what is needed.
    from scipy import ndimage

    from sim.world import contents

    rng = np.random.default_rng(5)
    skipped = 0
    for trial in range(300):
        face = np.zeros((60, 60), bool)
        r, c = rng.integers(0, 60, 2)
        h, w = rng.integers(1, 61, 2)
        face[r:r + h, c:c + w] = True
        if trial % 3 == 0:  # and a strip across the raster, as a tilted top's plane meets the ground
            i, j = np.indices(face.shape)
            face |= np.abs(i - rng.uniform(-1.0, 1.0) * j - rng.uniform(0, 60)) < rng.uniform(0.5, 30.0)
        face &= rng.random(face.shape) > (0.0 if trial % 2 else 0.05)
        if not face.any():
            continue
        need = float(rng.uniform(1.0, 25.0))
        largest = contents._largest_inner_distance(face, ndimage)
        assert contents._inner_distance_reaches(face, need, ndimage) == (largest >= need)
        rows, cols = np.flatnonzero(face.any(axis=1)), np.flatnonzero(face.any(axis=0))
        skipped += min(rows[-1] - rows[0], cols[-1] - cols[0]) + 2 < 2 * need and 0 < rows[0] and 0 < cols[0]
    assert skipped > 20  # the shortcut was taken, not only the transform


def test_the_hulls_kept_for_reuse_are_those_of_their_own_points():
    """Rocks and blocks are drawn twice from one seed (judged, then built), so their hulls are kept by their
    points: each point set, asked again after others or changed by one coordinate's last bit, must get its
    own hull, the numbers qhull and trimesh give for it afresh."""
    import trimesh
    from scipy.spatial import ConvexHull

    from sim.world import contents

    rng = np.random.default_rng(17)
    sets = [rng.normal(size=(int(rng.integers(8, 40)), 3)) for _ in range(6)]
    nudged = sets[0].copy()
    nudged[3, 1] = np.nextafter(nudged[3, 1], np.inf)
    sets.append(nudged)
    for points in sets + sets[::-1]:
        solid = contents.ConvexSolid.from_vertices(points)
        eq = ConvexHull(points).equations
        assert np.array_equal(solid.normals, eq[:, :3]) and np.array_equal(solid.offsets, eq[:, 3])
        vertices, faces = contents._rock_hull(points)
        fresh = trimesh.convex.convex_hull(points)
        assert np.array_equal(vertices, fresh.vertices) and np.array_equal(faces, fresh.faces)
    assert contents.ConvexSolid.from_vertices(sets[0]) is not contents.ConvexSolid.from_vertices(nudged)
