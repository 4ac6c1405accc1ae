"""The baked terrain texture: lit from the north-west, pads painted, contours on
slopes only, each tile's piece oriented as MuJoCo maps it, reproducible."""
from __future__ import annotations

import numpy as np
import pytest

from sim.world.geometry import Terrain
from sim.world.scenario import parse_scenario
from sim.world.texture import bake_terrain_texture, nice_step

RAW = {"name": "tex", "seed": 1, "world": {"size_m": [40, 40], "terrain": "hills", "resolution_m": 1.0},
       "base": {"xy": [-12, -12]}, "goal": {"xy": [12, 12]},
       "sites": [{"name": "s1", "xy": [10, -10], "p_good": 0.5, "sense_cost": 1.0, "land_cost": 1.0,
                  "truth": "clear"}]}


@pytest.fixture(scope="module")
def scenario():
    return parse_scenario(RAW, source="<test>")


def pyramid() -> Terrain:
    """A 4 m pyramid, 20 m across, on level ground: four faces, one per compass quarter."""
    xs = np.linspace(-20.0, 20.0, 41)
    X, Y = np.meshgrid(xs, xs)
    return Terrain(np.maximum(0.0, 4.0 - 0.4 * np.maximum(np.abs(X), np.abs(Y))), (-20.0, -20.0), 1.0)


def texel_at(tex, terrain, xy) -> np.ndarray:
    i = int((xy[0] - terrain.origin_xy_m[0]) / tex.texel_m)
    j = int((xy[1] - terrain.origin_xy_m[1]) / tex.texel_m)
    return tex.rgb[j, i].astype(float)


def test_sun_from_the_north_west_lights_that_face(scenario):
    terrain = pyramid()
    tex = bake_terrain_texture(terrain, scenario)
    # Same height on every face, so only the shading differs.
    nw, se = texel_at(tex, terrain, (-5.3, 5.3)).sum(), texel_at(tex, terrain, (5.3, -5.3)).sum()
    ne, sw = texel_at(tex, terrain, (5.3, 5.3)).sum(), texel_at(tex, terrain, (-5.3, -5.3)).sum()
    assert nw > 1.3 * se
    assert se < min(ne, sw) <= max(ne, sw) < nw


def test_pads_are_gravel_and_the_tile_pieces_are_north_up(scenario):
    terrain = pyramid()
    tex = bake_terrain_texture(terrain, scenario)
    def greenness(rgb):
        return rgb[1] - 0.5 * (rgb[0] + rgb[2])

    # The pad is grey; the terrain 6 m away on the same face is green.
    pad, beside = texel_at(tex, terrain, scenario.base_xy), texel_at(tex, terrain, (-12.0, -6.0))
    assert greenness(pad) < 0.3 * greenness(beside)
    assert tex.rgb.shape == (40 * tex.texels_per_cell, 40 * tex.texels_per_cell, 3)
    k = tex.texels_per_cell
    piece = tex.tile(0, 20, 20, 40)   # cells x 0..20, y 20..40: the north-west quarter
    assert piece.shape == (20 * k, 20 * k, 3)
    np.testing.assert_array_equal(piece[0], tex.rgb[40 * k - 1, :20 * k])    # row 0 is the north edge
    np.testing.assert_array_equal(piece[-1], tex.rgb[20 * k, :20 * k])


def test_contours_only_on_slopes_and_bake_is_reproducible(scenario):
    terrain = pyramid()
    a, b = bake_terrain_texture(terrain, scenario), bake_terrain_texture(terrain, scenario)
    np.testing.assert_array_equal(a.rgb, b.rgb)
    assert a.contour_interval_m == nice_step(4.0, 12) == 0.5
    # Along a line down the west face: darker texels where the height crosses a contour.
    k = a.texels_per_cell
    row = a.rgb[20 * k, :18 * k].astype(float).sum(axis=1)
    dips = np.flatnonzero((row[1:-1] < row[:-2] - 8) & (row[1:-1] <= row[2:]))
    assert len(dips) >= 6                                # 0.5 m steps over the 4 m face (and the grid)
    flat = a.rgb[2 * k:4 * k, 2 * k:4 * k].reshape(-1, 3).astype(float)   # level ground at height 0, no lines
    assert np.ptp(flat.sum(axis=1)) < 60


def test_nice_steps():
    assert [nice_step(s, 12) for s in (2.0, 15.0, 120.0, 300.0, 3.0)] == [0.2, 2.0, 10.0, 25.0, 0.25]


def test_jacksboro_heightmap_is_what_its_script_makes():
    """The committed DEM window is the script's output, and the scenario scales it to 15 m over 300 m."""
    import importlib.util
    from pathlib import Path

    from sim.world.geometry import build_terrain
    from sim.world.scenario import load_scenario

    root = Path(__file__).resolve().parents[3] / "scenarios"
    spec = importlib.util.spec_from_file_location("make_jacksboro", root / "heightmaps" / "make_jacksboro.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    np.testing.assert_allclose(np.load(root / "heightmaps" / "jacksboro.npy"), script.jacksboro_window(), atol=1e-3)
    terrain = build_terrain(load_scenario(root / "jacksboro.toml"))
    assert terrain.heights_m.shape == (151, 151)
    assert np.ptp(terrain.heights_m) == pytest.approx(15.0, abs=0.5)
