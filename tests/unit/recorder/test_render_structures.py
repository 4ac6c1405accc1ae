"""The video in an indoor world with a wall: the ceiling is never drawn (the
vehicle stays in sight from inside and from above), and the planned paths are
drawn in the 3D view and on the overview map, over the structures."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest

from sim.record.video import PLANNED_PATH_RGB, HudState, SceneRenderer, SiteHud, VideoConfig
from sim.world.build import build_world
from sim.world.scenario import load_scenario

pytestmark = pytest.mark.render

INDOOR_TOML = """
name = "indoor"
seed = 3

[world]
size_m = [40, 30]
terrain = "flat"
resolution_m = 1.0
ceiling_m = 5.0

[base]
xy = [-12, -6]

[goal]
xy = [12, 6]

[mission]
cruise_height_m = 2.5

[[sites]]
name = "site1"
xy = [10, 6]
p_good = 0.8
sense_cost = 10.0
land_cost = 20.0
truth = "clear"

[[structures]]
name = "wall"
shape = "box"
xy = [0, 0]
size_m = [2, 8, 3]
"""
VEHICLE_AT_M = (-6.0, -3.0, 2.0)   # inside: 3 m under the ceiling, beside the wall
PATH_M = np.array([[-12.0, -6.0, 2.0], [-6.0, -7.0, 2.0], [4.0, -6.0, 2.0], [10.0, 6.0, 2.0]])


@pytest.fixture(scope="module")
def indoor(tmp_path_factory):
    toml = tmp_path_factory.mktemp("indoor") / "indoor.toml"
    toml.write_text(INDOOR_TOML)
    world = build_world(load_scenario(toml))
    world.data.qpos[:3] = VEHICLE_AT_M
    mujoco.mj_forward(world.model, world.data)
    return world


def hud(world, paths=()) -> HudState:
    return HudState(phase="cruise", target_site="site1", planned_paths_m=paths,
                    sites=(SiteHud("site1", 0.8, position_m=tuple(world.site_ground_m[0])),))


def render(renderer, world, view, state) -> np.ndarray:
    frame = np.zeros((renderer.config.height_px, renderer.config.width_px, 3), np.uint8)
    renderer.render(world.data, view, frame, None, state)
    return frame.astype(int)


def near(image, rgb, tolerance=60) -> np.ndarray:
    return np.abs(image - np.asarray(rgb)).sum(axis=-1) < tolerance


def test_ceiling_is_not_drawn_so_the_vehicle_is_seen_from_inside_and_above(indoor):
    assert mujoco.mj_name2id(indoor.model, mujoco.mjtObj.mjOBJ_GEOM, "ceiling") >= 0
    renderer = SceneRenderer(indoor.model, VideoConfig(inset_scale=0.0))
    try:
        # The chase camera is under the ceiling, the bird view above it: a drawn ceiling
        # slab would veil the whole bird view grey, vehicle included.
        for view in ("chase", "bird"):
            image = render(renderer, indoor, view, hud(indoor))
            h, w = image.shape[:2]
            centre = image[h // 2 - 60:h // 2 + 60, w // 2 - 80:w // 2 + 80]
            r, g, b = centre[..., 0], centre[..., 1], centre[..., 2]
            orange = (r > 170) & (g > 50) & (g < 150) & (b < 90)          # props and lidar housing
            assert orange.sum() > 20, f"{view}: no vehicle at the image centre"
            r, g, b = image[..., 0], image[..., 1], image[..., 2]
            floor = (g - r > 20) & (g - b > 30)                           # the green ground, unveiled
            assert floor.mean() > 0.2, f"{view}: the ground is hidden"
    finally:
        renderer.close()


def test_planned_paths_are_drawn_in_the_scene_and_on_the_overview_map(indoor):
    renderer = SceneRenderer(indoor.model, VideoConfig())
    try:
        plain = render(renderer, indoor, "chase", hud(indoor))
        scene = renderer._main_scene
        assert not any(scene.geoms[i].type == mujoco.mjtGeom.mjGEOM_LINE for i in range(scene.ngeom))
        drawn = render(renderer, indoor, "chase", hud(indoor, (PATH_M,)))
        lines = sum(scene.geoms[i].type == mujoco.mjtGeom.mjGEOM_LINE for i in range(scene.ngeom))
        project = renderer._overview_projection
    finally:
        renderer.close()
    assert lines == len(PATH_M) - 1
    x, y, w, h = renderer.inset_box_px
    main = np.ones(plain.shape[:2], bool)
    main[y:y + h, x:x + w] = False
    assert near(drawn, PLANNED_PATH_RGB)[main].sum() > 50
    assert near(plain, PLANNED_PATH_RGB)[main].sum() == 0
    # On the map: magenta at each segment's midpoint, not there without paths.
    for a, b in zip(PATH_M[:-1], PATH_M[1:]):
        u, v = project(0.5 * (a + b))
        assert 0 <= u < w and 0 <= v < h
        around = (slice(y + v - 1, y + v + 2), slice(x + u - 1, x + u + 2))
        assert near(drawn[around], PLANNED_PATH_RGB).any(), f"no path at {0.5 * (a + b)} on the map"
        assert not near(plain[around], PLANNED_PATH_RGB).any()
    # The static map shows the wall (its top the structure's pale stone, not the green
    # floor) and no ceiling (which would veil the floor grey).
    u, v = project((0.0, 0.0, 3.0))
    top = plain[y + v, x + u]
    assert top.min() > 110 and np.ptp(top) < 40, f"wall top on the map is {top}"
    u, v = project((-4.0, 6.0, 0.0))
    r, g, b = plain[y + v, x + u]
    assert g - r > 20 and g - b > 30, f"floor on the map is {(r, g, b)}"
