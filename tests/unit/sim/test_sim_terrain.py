import math

import numpy as np
import pytest

from sim.world.geometry import build_world_geometry, build_terrain, flight_space
from sim.world.scenario import parse_scenario


def pad_ring(terrain, xy, radius_m):
    return [terrain.height_at((xy[0] + radius_m * math.cos(a), xy[1] + radius_m * math.sin(a)))
            for a in np.linspace(0, 2 * np.pi, 12)]


def test_flat_pads_on_hills(raw):
    raw["world"].update(terrain="hills", relief_m=6.0)
    sc = parse_scenario(raw)
    terrain = build_terrain(sc)
    assert terrain.heights_m.max() - terrain.heights_m.min() > 3.0
    for xy in [sc.base_xy] + [s.xy for s in sc.sites]:
        r = sc.world.pad_radius_m - 1.5 * sc.world.resolution_m  # bilinear support inside the pad
        assert np.allclose(pad_ring(terrain, xy, r), terrain.height_at(xy), atol=1e-9)


def test_overlapping_pads_on_hills_share_one_level(raw):
    raw["world"].update(terrain="hills", relief_m=6.0)
    raw["sites"][1]["xy"] = [32, 30]  # 7 m from site1: the pads' blends overlap
    sc = parse_scenario(raw)
    terrain = build_terrain(sc)
    a, b = (terrain.height_at(s.xy) for s in sc.sites)
    assert a == pytest.approx(b, abs=1e-9)
    for s in sc.sites:
        assert np.allclose(pad_ring(terrain, s.xy, 2.0), a, atol=1e-9)


def test_level_ground_is_left_alone(raw, tmp_path):
    # a ramp east of x = 0 and level ground west of it: only the eastern pad is levelled
    grid = np.tile(np.clip(np.linspace(-1.0, 1.0, 121), 0.0, None), (121, 1))
    np.save(tmp_path / "ramp.npy", grid)
    raw["world"].update(terrain="heightmap", heightmap="ramp.npy", relief_m=10.0)
    sc = parse_scenario(raw, source=str(tmp_path / "s.toml"), base_dir=tmp_path)
    raw_terrain = 10.0 * np.clip(np.linspace(-60, 60, 241) / 60.0, 0.0, None)
    terrain = build_terrain(sc)
    west = terrain.heights_m[:, :100]  # x < -10: the base pad at x = -45 needs no levelling
    assert np.allclose(west, 0.0, atol=1e-12)
    east = sc.sites[1].xy
    assert np.allclose(pad_ring(terrain, east, 2.0), terrain.height_at(east), atol=1e-9)
    assert terrain.height_at((55.0, 0.0)) == pytest.approx(raw_terrain[230], abs=1e-6)


def test_hills_are_seeded(raw):
    raw["world"]["terrain"] = "hills"
    a = build_terrain(parse_scenario(raw)).heights_m
    b = build_terrain(parse_scenario(raw)).heights_m
    raw["seed"] = 4
    c = build_terrain(parse_scenario(raw)).heights_m
    assert np.array_equal(a, b) and not np.allclose(a, c)


def test_heightmap_file(raw, tmp_path):
    grid = np.zeros((20, 30))
    grid[:, 15:] = 1.0  # east half high
    np.save(tmp_path / "map.npy", grid)
    raw["world"].update(terrain="heightmap", heightmap="map.npy", relief_m=2.0, pad_blend_m=1.0)
    sc = parse_scenario(raw, source=str(tmp_path / "s.toml"), base_dir=tmp_path)
    terrain = build_terrain(sc)
    assert terrain.height_at((-20.0, 0.0)) == pytest.approx(0.0, abs=1e-9)
    assert terrain.height_at((20.0, 0.0)) == pytest.approx(2.0, abs=1e-9)


def test_structures_stand_on_the_lowest_ground_under_them(raw):
    raw["world"].update(terrain="hills", relief_m=6.0)
    raw["structures"] = [{"name": "hall", "shape": "box", "xy": [0, 0], "size_m": [20, 6, 5], "yaw_deg": 90},
                         {"name": "mast", "shape": "cylinder", "xy": [-20, 20], "radius_m": 0.5, "height_m": 15}]
    geometry = build_world_geometry(parse_scenario(raw))
    hall, mast = geometry.structures
    outline = hall.footprint_outline_xy()
    # yawed 90 deg: 20 m along y, 6 m along x
    assert np.ptp(outline[:, 1]) == pytest.approx(20.0) and np.ptp(outline[:, 0]) == pytest.approx(6.0)
    assert hall.bottom_z_m <= geometry.terrain.heights_at(outline).min() + 1e-9
    assert hall.top_z_m == pytest.approx(hall.bottom_z_m + 5.0)
    assert mast.top_z_m - mast.bottom_z_m == pytest.approx(15.0)


def test_signed_distance_of_box_and_cylinder(raw):
    raw["structures"] = [{"name": "b", "shape": "box", "xy": [0, 0], "size_m": [4, 2, 3], "yaw_deg": 90},
                         {"name": "c", "shape": "cylinder", "xy": [20, 0], "radius_m": 1.0, "height_m": 4}]
    geometry = build_world_geometry(parse_scenario(raw))
    box, cyl = geometry.structures
    points = np.array([[0.0, 0.0, 1.5], [3.0, 0.0, 1.0], [0.0, 5.0, 1.0], [0.0, 0.0, 7.0], [4.0, 6.0, 1.0],
                       [22.0, 0.0, 2.0], [20.0, 0.0, 6.0]])
    expected_box = [-1.0, 2.0, 3.0, 4.0, math.hypot(3.0, 4.0)]
    assert box.signed_distance_m(points[:5]) == pytest.approx(expected_box)
    assert cyl.signed_distance_m(points[5:]) == pytest.approx([1.0, 2.0])
    both = geometry.structure_distances_m(points)
    assert both[:5, 0] == pytest.approx(expected_box) and both[5:, 1] == pytest.approx([1.0, 2.0])
    assert geometry.structure_clearance_m(points[5:6]) == pytest.approx([1.0])


def test_flight_space_closes_a_wall_thinner_than_a_cell(raw):
    raw["structures"] = [{"name": "wall", "shape": "box", "xy": [0.3, 0], "size_m": [0.2, 40, 6]}]
    raw["world"]["path_cell_m"] = 1.0
    geometry = build_world_geometry(parse_scenario(raw))
    space = flight_space(geometry, cell_m=1.0, floor_height_m=8.0, inflation_m=0.9)
    x0, y0, _ = space.origin_m
    iy = int(round((0.0 - y0) / space.cell_m))
    row = space.occupied[3, iy]  # z = 3 m, along x at y = 0
    assert row.any()
    xs = x0 + space.cell_m * np.flatnonzero(row)
    assert np.all(np.abs(xs - 0.3) <= 0.5 + 0.1 + 1e-9)
    assert not space.occupied[8, iy].any()  # above the wall's 6 m top
    assert space.floor_m.min() == pytest.approx(8.0) and space.top_m > 6.0
