"""sim/world/contents.py: the builders' exact geometry agrees with what MuJoCo built, and the labels."""
import dataclasses
import math

import mujoco
import numpy as np
import pytest

from perception import AssessConfig
from sim.world import contents
from tests.unit.perception.worlds import plane_world

CENTER, GROUND = (4.0, -3.0), 1.25


def _true_top(features, x, y, ground_z=GROUND):
    surfaces = [f.surface for f in features if f.surface is not None]
    top = surfaces[0].height(x, y) if surfaces else np.full(x.shape, ground_z)
    for f in features:
        for solid in f.solids:
            top = np.maximum(top, solid.top(x, y))
    return top


def _ray_down(model, data, x, y, z_from=10.0):
    n = x.size
    vec = np.tile([0.0, 0.0, -1.0], n)
    geomid, dist = np.zeros(n, np.int32), np.zeros(n)
    hits = np.full(n, np.nan)
    for i in range(n):  # one origin per ray: mj_multiRay shares its origin
        hits[i] = mujoco.mj_ray(model, data, np.array([x.flat[i], y.flat[i], z_from]), vec[:3], None, 1, -1,
                                geomid[i:i + 1])
    return z_from - hits


BUILDERS = {
    "crate": lambda s, r: contents.add_crate(s, CENTER, GROUND, r, size_m=(0.4, 0.25), height_m=0.3),
    "rocks": lambda s, r: contents.add_rocks(s, CENTER, GROUND, r, count=3, height_m=0.2, spread_m=0.3),
    "parked_quadrotor": lambda s, r: contents.add_parked_quadrotor(s, CENTER, GROUND, r),
    "slope": lambda s, r: contents.add_slope_patch(s, CENTER, GROUND, r, slope_deg=20.0),
    "rubble": lambda s, r: contents.add_rubble(s, CENTER, GROUND, r, height_m=0.15),
    "ledge": lambda s, r: contents.add_ledge(s, CENTER, GROUND, r, height_m=0.3, edge_offset_m=0.1),
    "wall": lambda s, r: contents.add_wall(s, CENTER, GROUND, r, distance_m=0.5, height_m=1.5),
}


@pytest.mark.parametrize("kind", sorted(BUILDERS))
def test_feature_geometry_matches_the_built_world(kind):
    model, data, feature = plane_world(GROUND, lambda s, r: BUILDERS[kind](s, r), with_vehicle=False, seed=3)
    g = np.linspace(-0.7, 0.7, 29)
    x, y = np.meshgrid(CENTER[0] + g, CENTER[1] + g)
    seen = _ray_down(model, data, x, y)
    expected = _true_top([feature], x, y)
    # Rays hit the mesh and primitive surfaces; the label's geometry must be the same surface.
    np.testing.assert_allclose(seen.ravel(), expected.ravel(), atol=2e-3)
    assert np.max(expected) > GROUND + 0.1  # something was built
    if kind != "slope":
        assert all(model.geom_group[g] == contents.OBSTACLE_GROUP for g in range(1, model.ngeom))


def test_rocks_are_meshes_in_bodies_of_their_own():
    model, _, _ = plane_world(GROUND, BUILDERS["rocks"], with_vehicle=False)
    meshes = [g for g in range(model.ngeom) if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH]
    assert len(meshes) == 3
    bodies = [model.geom_bodyid[g] for g in meshes]
    assert len(set(bodies)) == 3 and 0 not in bodies
    assert all(model.body_geomnum[b] == 1 for b in bodies)


def test_obstacles_collide():
    model, _, _ = plane_world(GROUND, BUILDERS["parked_quadrotor"], with_vehicle=False)
    assert all(model.geom_contype[g] and model.geom_conaffinity[g] for g in range(model.ngeom))


def test_vehicle_footprint_is_read_from_the_model(footprint):
    assert footprint.feet_radius_m == pytest.approx(math.hypot(0.15, 0.15))
    assert footprint.foot_radius_m == pytest.approx(0.02)
    # Feet bottoms at z = -0.21; the lidar housing bottom (-0.10) and the legs' inner parts
    # are the lowest things inside the feet ring; prop discs (bottom 0.031) outside it.
    assert footprint.belly_clearance_m == pytest.approx(0.11, abs=0.005)
    assert footprint.rotor_clearance_m == pytest.approx(0.241, abs=0.002)
    assert footprint.rotor_radius_m == pytest.approx(math.hypot(0.1591, 0.1591) + 0.127, abs=0.002)


def _label(build, footprint, **cfg):
    spec = mujoco.MjSpec()
    feature = build(spec, np.random.default_rng(0))
    return contents.ground_truth_label([feature], CENTER, GROUND, footprint, AssessConfig(**cfg))


def test_labels_from_geometry_and_vehicle_limits(footprint):
    assert contents.ground_truth_label([], CENTER, GROUND, footprint).landable
    assert not _label(BUILDERS["crate"], footprint).landable
    assert not _label(BUILDERS["parked_quadrotor"], footprint).landable
    assert not _label(BUILDERS["slope"], footprint).landable
    gentle = _label(lambda s, r: contents.add_slope_patch(s, CENTER, GROUND, r, slope_deg=6.0), footprint)
    assert gentle.landable and gentle.slope_deg == pytest.approx(6.0)
    pebble = _label(lambda s, r: contents.add_rocks(s, CENTER, GROUND, r, height_m=0.05, max_width_m=0.12),
                    footprint)
    assert pebble.landable  # 5 cm under the belly (clearance 0.11 m - 0.03 m margin)
    # A tall block 0.4 m off centre: landable only because the touchdown may shift.
    aside = lambda s, r: contents.add_crate(s, CENTER, GROUND, r, size_m=(0.1, 0.1), height_m=0.4,  # noqa: E731
                                            offset_xy=(0.4, 0.0))
    assert _label(aside, footprint).landable
    assert not _label(aside, footprint, shift_radius_m=0.0).landable
    # A flat platform wide enough to stand on is landable on top.
    assert _label(lambda s, r: contents.add_ledge(s, CENTER, GROUND, r, height_m=0.3, edge_offset_m=-0.9),
                  footprint).landable


@pytest.mark.parametrize("slope_deg", [2.0, 6.0, 9.5, 10.5, 14.0])
def test_limit_usage_is_the_fraction_of_the_nearest_limit(footprint, slope_deg):
    label = _label(lambda s, r: contents.add_slope_patch(s, CENTER, GROUND, r, slope_deg=slope_deg), footprint)
    assert label.limit_usage == pytest.approx(slope_deg / AssessConfig().max_slope_deg)
    assert label.landable == (label.limit_usage <= 1.0)


def test_limit_usage_of_steps_under_a_foot(footprint):
    r_foot = footprint.feet_radius_m
    for height_m in (0.03, 0.05):
        step = _label(lambda s, r: contents.add_crate(s, CENTER, GROUND, r, size_m=(0.05, 0.05), height_m=height_m,
                                                      offset_xy=(r_foot, 0.0), yaw_rad=0.0),
                      footprint, shift_radius_m=0.0)
        assert step.limit_usage == pytest.approx(height_m / AssessConfig().max_foot_step_m, rel=0.02)
        assert step.landable == (height_m < AssessConfig().max_foot_step_m)


@pytest.mark.parametrize("margin_m", [0.0, 0.05])
def test_ledge_labels_agree_with_the_exact_ledge_geometry(footprint, margin_m):
    # A straight edge at edge_offset_m along `direction`, a flat top beyond: the vehicle
    # stands on the top iff its feet ring (radius R) clears the edge, t >= e + R, and, for a
    # ledge deeper than max_drop_m, its whole footprint does (t >= e + footprint radius: no
    # part over the edge); or on the ground iff t <= e - R (or e - rotor radius for a ledge
    # taller than the rotor clearance), for some shift |t| <= shift_radius_m. Edges 3-6 mm
    # either side of those limits, in oblique directions: the raster must place zone edges to
    # better than that.
    fp = dataclasses.replace(footprint, margin_m=margin_m)
    config = AssessConfig()
    feet = fp.feet_outer_radius_m
    rotor_limit = fp.rotor_clearance_m - config.clearance_margin_m
    cases = []
    for miss in (-0.006, -0.003, 0.003, 0.006):
        cases.append((0.06, config.shift_radius_m - feet + miss, miss <= 0))          # on a low ledge's top
        cases.append((0.1, feet - config.shift_radius_m - miss, miss <= 0))           # stand below the edge
        cases.append((0.3, fp.radius_m - config.shift_radius_m - miss, miss <= 0))    # below a tall ledge
    for miss in (-0.006, -0.003, 0.003, 0.006):
        cases.append((0.1, config.shift_radius_m - fp.radius_m + miss, miss <= 0))    # on a deep one's top
    for k, (height, edge, landable) in enumerate(cases):
        assert (height < rotor_limit) == (height < 0.2) and (height > config.max_drop_m) == (height >= 0.1)
        label = _label(lambda s, r: contents.add_ledge(s, CENTER, GROUND, r, height_m=height, edge_offset_m=edge,
                                                        direction_rad=0.3 + 0.7 * k), fp)
        assert label.landable == landable, (height, edge, label.reason)


@pytest.mark.parametrize("width_m, landable", [(0.6, False), (0.68, False), (1.2, True)])
def test_a_pedestal_top_is_landable_only_when_the_whole_footprint_stands_on_it(footprint, width_m, landable):
    """A 28 cm block standing on the ground, its top a little larger than the feet ring (the rubble block
    the vehicle landed on in issue 25): not landable unless no part of the footprint is over its edge."""
    fp = dataclasses.replace(footprint, margin_m=0.0)
    assert 2 * fp.feet_outer_radius_m < 0.6 and 0.68 < 2 * fp.radius_m < 1.2
    label = _label(lambda s, r: contents.add_crate(s, CENTER, GROUND, r, size_m=(width_m, width_m), height_m=0.28,
                                                    yaw_rad=0.2), fp)
    assert label.landable == landable, label
    if not landable:
        assert label.reason.startswith("drop under the footprint")


def test_a_wide_tilted_block_top_is_a_standing_plane_of_the_truth(footprint):
    """The truth asks about the same surfaces the assessor fits its plane to: the top face of a wide rubble
    block, tilted 3 deg, is landable (the ground around it is not: the block is under every footprint)."""
    fp = dataclasses.replace(footprint, margin_m=0.0)
    half = np.array([0.8, 0.8, 0.15])
    quat = contents.quat_from_rotvec(np.array([math.radians(3.0), 0.0, 0.0]))
    solid = contents._box_solid(np.array([CENTER[0], CENTER[1], GROUND + 0.1]), half, quat)
    label = contents.ground_truth_label([contents.Feature("rubble", (solid,))], CENTER, GROUND, fp, AssessConfig())
    assert label.landable and label.slope_deg == pytest.approx(3.0, abs=0.01), label
    # The same block as a rock of a kind without standing faces (a wall, say) is never stood on.
    wall = contents.ground_truth_label([contents.Feature("wall", (solid,))], CENTER, GROUND, fp, AssessConfig())
    assert not wall.landable
