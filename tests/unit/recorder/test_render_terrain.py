"""The terrain as the video shows it: the baked texture makes the relief visible
from the chase camera and on the overview map (a flat single colour fails), and
every video run leaves a poster frame of its decisive moment."""
from __future__ import annotations

import json

import cv2
import mujoco
import numpy as np
import pytest

from sim.record.recorder import Recorder
from sim.record.video import HudState, SceneRenderer, SiteHud, VideoConfig
from sim.world.build import build_world
from sim.world.scenario import load_scenario

pytestmark = pytest.mark.render

HILLS_TOML = """
name = "hills_texture"
seed = 5

[world]
size_m = [60, 60]
terrain = "hills"
relief_m = 3.0
hill_wavelength_m = 25.0
resolution_m = 1.0

[base]
xy = [-18, -18]

[goal]
xy = [18, 18]

[[sites]]
name = "site1"
xy = [12, 10]
p_good = 0.7
sense_cost = 10.0
land_cost = 20.0
truth = "clear"
"""


@pytest.fixture(scope="module")
def hills(tmp_path_factory):
    toml = tmp_path_factory.mktemp("hills") / "hills.toml"
    toml.write_text(HILLS_TOML)
    world = build_world(load_scenario(toml))
    world.data.qpos[:3] = [-8.0, -8.0, world.height_at((-8.0, -8.0)) + 5.0]
    mujoco.mj_forward(world.model, world.data)
    return world


def terrain_mask(world, view_camera: mujoco.MjvCamera, config: VideoConfig) -> np.ndarray:
    """Pixels whose nearest geom is a terrain tile, from a segmentation render with the same camera."""
    renderer = mujoco.Renderer(world.model, config.height_px, config.width_px)
    option = mujoco.MjvOption()
    option.geomgroup[3] = option.geomgroup[4] = 1   # the vehicle and markers hide terrain, as in the video
    try:
        renderer.enable_segmentation_rendering()
        renderer.update_scene(world.data, view_camera, scene_option=option)
        seg = renderer.render()[..., 0]
    finally:
        renderer.close()
    tiles = [g for g in range(world.model.ngeom) if world.model.geom(g).name.startswith("terrain_")]
    return np.isin(seg, tiles)


def luminance_spread(image: np.ndarray, mask: np.ndarray) -> float:
    """5th to 95th percentile of the luminance over the masked pixels (0-255)."""
    y = image.astype(float) @ [0.299, 0.587, 0.114]
    lo, hi = np.percentile(y[mask], [5, 95])
    return float(hi - lo)


@pytest.mark.parametrize("view", ["chase", "overview"])
def test_terrain_shows_its_relief_not_a_flat_colour(hills, view):
    config = VideoConfig(width_px=320, height_px=180, inset_scale=0.0)
    renderer = SceneRenderer(hills.model, config)
    try:
        frame = np.zeros((config.height_px, config.width_px, 3), np.uint8)
        renderer.render(hills.data, view, frame, None, HudState(phase="cruise", target_site=None))
        camera = renderer._view_camera(hills.data, view)
    finally:
        renderer.close()
    mask = terrain_mask(hills, camera, config)
    assert mask.mean() > 0.3, "the view should be mostly terrain"
    # Measured: the checker these worlds had gives about 18 (chase) and 10 (overview),
    # the baked texture about 73 and 95.
    spread = luminance_spread(frame, mask)
    assert spread > 40.0, f"terrain luminance spread {spread:.1f}: renders as (nearly) one colour"


def test_poster_is_the_frame_after_the_decisive_assessment(hills, tmp_path):
    world = hills
    config = VideoConfig(width_px=320, height_px=180, fps=10, end_card_s=0.5, inset_scale=0.0)
    site = world.site_ground_m[0]
    hud = HudState(phase="sense", target_site="site1",
                   sites=(SiteHud("site1", 0.7, position_m=tuple(site)),))
    posters = {}
    with Recorder(tmp_path, world.model, video=config) as rec:
        for k in range(40):
            t = k / 10
            world.data.time = t
            # Far from the site, over it from 1.5 s to 2.5 s, then away again.
            xy = site[:2] + ([0.0, 0.0] if 1.5 <= t < 2.5 else [-15.0 + t, -15.0])
            world.data.qpos[:3] = [*xy, world.height_at(xy) + 4.0]
            mujoco.mj_forward(world.model, world.data)
            if k == 15:
                rec.event(t, "site_assessed", site="site1", landable=False)   # outranked below
            if k == 20:
                rec.event(t, "site_assessed", site="site1", landable=True)
            if k == 30:
                rec.event(t, "touchdown", where="site1")                     # ranks lower
            rec.frame(world.data, hud)
            if k in (20, 39):
                posters[k] = rec._video._last_frame.copy()
        rec.finish({"outcome": "landed", "landed_site": "site1"})
    poster = cv2.imread(str(tmp_path / "poster.png"))[:, :, ::-1].astype(int)
    assert poster.shape == (180, 320, 3)
    assert np.abs(poster - posters[20]).max() == 0, "poster is the frame right after the landable assessment"
    assert np.abs(poster - posters[39].astype(int)).mean() > 3, "and not the last frame"
    assert json.loads((tmp_path / "summary.json").read_text())["outcome"] == "landed"
