"""HUD drawing and video configuration, no rendering."""
from __future__ import annotations

import numpy as np
import pytest

from sim.record.video import HudState, SiteHud, VideoConfig, VideoError, draw_hud, OUTCOME_COLORS_RGB


def scene_image(h=360, w=640):
    return np.full((h, w, 3), 200, np.uint8)


def test_hud_draws_site_outcomes_in_their_colours():
    hud = HudState(phase="sense", target_site="s2",
                   sites=(SiteHud("s1", 0.6, "bad"), SiteHud("s2", 0.4, "good"), SiteHud("s3", 0.2)),
                   expected_cost=300.0, accumulated_cost=120.0, message="s1: blocked", title="demo")
    image = scene_image()
    draw_hud(image, hud, t_s=12.3, main_view="chase", inset_box_px=(440, 6, 192, 108))
    pixels = image.reshape(-1, 3)
    for outcome in ("good", "bad"):
        colour = np.array(OUTCOME_COLORS_RGB[outcome])
        assert (np.abs(pixels.astype(int) - colour).sum(axis=1) < 30).sum() > 10, outcome
    # Panels darken the scene; the middle of the frame stays untouched.
    assert image[:20, :100].mean() < 150
    assert (image[180, 320] == 200).all()


@pytest.mark.parametrize("size", [(360, 640), (720, 1280)])
def test_hud_survives_many_sites_long_names_and_no_expectation(size):
    sites = tuple(SiteHud(f"a_very_long_site_name_{i}", i / 40, "unknown") for i in range(40))
    hud = HudState(phase="takeoff", target_site=None, sites=sites, message="x" * 300)
    image = scene_image(*size)
    draw_hud(image, hud, t_s=0.0, main_view="overview", inset_box_px=None)
    assert image.shape == (*size, 3)


def test_site_outcome_is_checked():
    with pytest.raises(ValueError, match="outcome"):
        SiteHud("s1", 0.5, "maybe")


@pytest.mark.parametrize("kwargs", [dict(width_px=641), dict(height_px=32), dict(fps=0), dict(crf=60),
                                    dict(inset_scale=0.9), dict(inset_fps=0), dict(max_scan_points=-1)])
def test_bad_video_config_is_input_error(kwargs):
    with pytest.raises(VideoError) as err:
        VideoConfig(**kwargs)
    assert err.value.input_error


def test_hd():
    assert (VideoConfig.hd().width_px, VideoConfig.hd().height_px) == (1280, 720)


def test_video_config_from_command_line_text():
    assert VideoConfig.from_options("1280x720", fps=25) == VideoConfig(width_px=1280, height_px=720, fps=25)
    assert VideoConfig.from_options() == VideoConfig()
    for bad in ("1280", "wide", "1280x720x3"):
        with pytest.raises(VideoError, match="WIDTHxHEIGHT"):
            VideoConfig.from_options(bad)
    with pytest.raises(VideoError, match="even"):
        VideoConfig.from_options("641x360")


def test_planned_paths_are_subsampled_to_the_segment_budget():
    from sim.record.video import _path_segments

    current = np.column_stack([np.linspace(0, 50, 500), np.zeros(500), np.full(500, 5.0)])
    older = np.array([[0.0, 0.0, 5.0], [0.0, 10.0, 5.0], [np.nan, 0.0, 0.0], [5.0, 10.0, 5.0]])
    segments = _path_segments((older, current), 100)
    assert segments.shape == (100, 2, 3)
    assert np.isfinite(segments).all()
    # Both paths keep their ends; the long one keeps most of the budget.
    assert np.allclose(segments[0, 0], older[0]) and np.allclose(segments[-1, 1], current[-1])
    assert (segments[:, 0, 0] == 0.0).sum() <= 3
    assert len(_path_segments((older, current), 10_000)) == 2 + 499
    # With room for fewer segments than paths, the latest paths stay.
    many = tuple(np.array([[k, 0.0, 5.0], [k, 1.0, 5.0]]) for k in range(10))
    assert np.allclose(_path_segments(many, 3)[:, 0, 0], [7, 8, 9])
    assert _path_segments((), 100).shape == (0, 2, 3)
