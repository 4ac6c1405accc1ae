"""Mission plots from a run folder."""
from __future__ import annotations

import cv2
import numpy as np

from sim.plots import phase_spans, plot_run, tilt_deg


def read_png(path):
    image = cv2.imread(str(path))
    assert image is not None, path
    return image


def test_plot_run_writes_top_view_and_timeseries(finished_run, demo_scenario):
    scenario, terrain = demo_scenario
    paths = plot_run(finished_run, scenario, terrain)
    assert [p.name for p in paths] == ["top_view.png", "timeseries.png"]
    for path in paths:
        image = read_png(path)
        assert image.shape[0] > 400 and image.shape[1] > 600
        assert image.std() > 20
    # Sites are drawn in their outcome colours: red (bad site1) and green (good site2) appear.
    top = read_png(paths[0]).reshape(-1, 3).astype(int)
    assert (np.abs(top - [40, 39, 214]).sum(axis=1) < 40).sum() > 50   # #d62728 in BGR
    assert (np.abs(top - [44, 160, 44]).sum(axis=1) < 40).sum() > 50   # #2ca02c


def test_plot_run_without_telemetry_or_summary(tmp_path, demo_scenario):
    scenario, terrain = demo_scenario
    paths = plot_run(tmp_path, scenario, terrain)
    assert [p.name for p in paths] == ["top_view.png"]


def test_tilt_and_phase_spans():
    half = np.sin(np.radians(30) / 2)
    quats = np.array([[1, 0, 0, 0], [np.cos(np.radians(15)), half, 0, 0], [0, 0, 0, 1]])
    assert np.allclose(tilt_deg(quats), [0, 30, 0])
    t = np.arange(6.0)
    phases = np.array(["a", "a", "b", "b", "b", "a"])
    assert phase_spans(t, phases) == [("a", 0.0, 2.0), ("b", 2.0, 5.0), ("a", 5.0, 5.0)]
