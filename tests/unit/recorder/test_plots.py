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


def test_assessment_maps_are_plotted_per_site(tmp_path, demo_scenario):
    from perception.assess import AssessConfig, Footprint, assess_site
    from perception.elevation import ElevationMap

    rng = np.random.default_rng(0)
    footprint = Footprint(feet_radius_m=0.25, foot_radius_m=0.02, belly_clearance_m=0.12,
                          rotor_radius_m=0.45, rotor_clearance_m=0.15)
    assessments = {}
    for name, obstacle_m in (("flat", 0.0), ("crate", 0.3)):
        emap = ElevationMap((0.0, 0.0), half_size_m=1.5, cell_m=0.05)
        xy = rng.uniform(-1.5, 1.5, size=(40000, 2))
        z = rng.normal(0.0, 0.005, len(xy)) + obstacle_m * (np.abs(xy) < 0.3).all(axis=1)
        emap.add_points(np.column_stack([xy, z]))
        assessments[name] = (emap, assess_site(emap, (0.0, 0.0), footprint, AssessConfig()))
    assert assessments["flat"][1].landable and not assessments["crate"][1].landable
    scenario, terrain = demo_scenario
    (tmp_path / "assessment_site9.png").write_bytes(b"from an older run")
    paths = plot_run(tmp_path, scenario, terrain, summary={}, assessments=assessments)
    assert not (tmp_path / "assessment_site9.png").exists()
    assert [p.name for p in paths] == ["top_view.png", "assessment_flat.png", "assessment_crate.png"]
    flat, crate = read_png(paths[1]), read_png(paths[2])
    assert flat.shape == crate.shape and np.abs(flat.astype(int) - crate.astype(int)).mean() > 1
