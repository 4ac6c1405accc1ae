"""Mission plots from a run folder."""
from __future__ import annotations

import json

import cv2
import numpy as np

from sim.record.plots import phase_spans, plot_run, tilt_deg


def read_png(path):
    image = cv2.imread(str(path))
    assert image is not None, path
    return image


def test_plot_run_writes_top_view_and_timeseries(finished_run, demo_scenario):
    scenario, geometry = demo_scenario
    paths = plot_run(finished_run, scenario, geometry)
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
    scenario, geometry = demo_scenario
    paths = plot_run(tmp_path, scenario, geometry)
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
    scenario, geometry = demo_scenario
    (tmp_path / "assessment_site9.png").write_bytes(b"from an older run")
    paths = plot_run(tmp_path, scenario, geometry, summary={}, assessments=assessments)
    assert not (tmp_path / "assessment_site9.png").exists()
    assert [p.name for p in paths] == ["top_view.png", "assessment_flat.png", "assessment_crate.png"]
    flat, crate = read_png(paths[1]), read_png(paths[2])
    assert flat.shape == crate.shape and np.abs(flat.astype(int) - crate.astype(int)).mean() > 1


def _structures_and_legs(geometry):
    """The demo's world geometry with a box and a taller cylinder added, and two flown legs that
    go around the box (paths the straight policy arrows do not follow)."""
    from sim.world.geometry import MapGeometry, Structure

    hangar = Structure("hangar", "box", (4.0, 2.0), (6.0, 2.0), 0.4, 0.5, 6.5)
    silo = Structure("silo", "cylinder", (-30.0, 30.0), (3.0, 3.0), 0.0, 0.2, 12.2)
    legs = [{"from": "base", "to": "site1", "waypoints_m": [[-12, -8, 6], [-6, 8, 6], [10, 12, 6], [24, 22, 6]]},
            {"from": "site1", "to": "site2", "waypoints_m": [[24, 22, 6], [30, 30, 6], [18, 36, 6]]}]
    return MapGeometry(geometry.terrain, (hangar, silo), None), legs


def test_top_view_shows_structures_shaded_by_height_and_dashed_planned_paths(tmp_path, finished_run,
                                                                              demo_scenario):
    from matplotlib.patches import Circle, Polygon

    from sim.record.plots import PLANNED_PATH_COLOR, top_view_figure

    scenario, geometry = demo_scenario
    geometry, legs = _structures_and_legs(geometry)
    flown = json.loads((finished_run / "summary.json").read_text())
    summary = flown | {"legs": legs}
    fig = top_view_figure(scenario, geometry, summary, telemetry=None)
    ax = fig.axes[0]
    patches = {p.get_gid(): p for p in ax.patches}
    hangar, silo = patches["structure_hangar"], patches["structure_silo"]
    assert isinstance(hangar, Polygon) and isinstance(silo, Circle)
    assert np.allclose(hangar.get_xy(), geometry.structures[0].footprint_outline_xy())
    assert np.allclose(silo.center, (-30.0, 30.0)) and silo.radius == 3.0
    # Grey, darker for the taller one.
    h_rgb, s_rgb = np.array(hangar.get_facecolor()[:3]), np.array(silo.get_facecolor()[:3])
    assert np.ptp(h_rgb) < 0.02 and np.ptp(s_rgb) < 0.02 and s_rgb.sum() < h_rgb.sum() - 0.5
    planned = [line for line in ax.lines if line.get_gid() == "planned_path"]
    assert len(planned) == 2 and all(line.get_linestyle() == "--" for line in planned)
    for line, leg in zip(planned, legs):
        assert np.allclose(np.column_stack([line.get_xdata(), line.get_ydata()]),
                           np.array(leg["waypoints_m"])[:, :2])

    # The saved picture: the hangar's shade inside its footprint, magenta dashes where the legs run.
    png = tmp_path / "figure.png"
    fig.savefig(png)
    image = read_png(png)[:, :, ::-1].astype(int)
    x, y = ax.transData.transform((4.0 + 4.0 * np.cos(0.4), 2.0 + 4.0 * np.sin(0.4)))   # inside, off the label
    assert np.abs(image[image.shape[0] - int(round(y)), int(round(x))] - 255 * h_rgb).max() < 12
    magenta = np.array([int(PLANNED_PATH_COLOR[i:i + 2], 16) for i in (1, 3, 5)])
    dashes = (np.abs(image - magenta).sum(axis=2) < 40).sum()
    without = read_png(plot_run(finished_run, scenario, geometry, summary=flown)[0])[:, :, ::-1].astype(int)
    assert dashes > 200 and (np.abs(without - magenta).sum(axis=2) < 40).sum() < 20
    # plot_run draws the same top view (telemetry aside) from the prior map and the summary's legs.
    tmp_run = tmp_path / "run"
    tmp_run.mkdir()
    assert np.array_equal(read_png(plot_run(tmp_run, scenario, geometry, summary=summary)[0]), read_png(png))
