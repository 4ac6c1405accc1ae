"""Site proposal from a surveyed map (issue 16): survey, proposer, truth generator, calibration, CLI."""
import math
from pathlib import Path

import numpy as np
import pytest

from sim.cli.main import main
from sim.sites.calibration import expected_calibration_error, fit_logistic
from sim.sites.proposal import ProposalConfig, load_model, model_features, propose_sites
from sim.sites.survey import (Degradation, SurveyError, SurveyMap, plane_fit_moments, survey_from_file,
                              survey_from_scenario)
from sim.sites.truth import TrueWorld, draw_truths
from sim.world.scenario import WorldConfig, load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parents[3]
FIG2 = ROOT / "scenarios" / "fig2_village.toml"


def trees_and_hall(raw):
    raw["structures"] = [{"name": "hall", "shape": "box", "xy": [0, 0], "size_m": [30, 20, 10]}]
    raw["structures"] += [{"name": f"tree{i}", "shape": "cylinder", "xy": [-50 + 10 * i, -20], "radius_m": 0.5,
                           "height_m": 8} for i in range(10)]
    return parse_scenario(raw)


def test_survey_is_coarse_noisy_and_misses_small_structures(raw):
    raw["world"].update(terrain="hills", relief_m=4.0)
    sc = trees_and_hall(raw)
    d = Degradation(cell_m=3.0, height_sigma_m=0.3, age_years=0.0)
    survey = survey_from_scenario(sc, seed=5, degradation=d)
    assert survey.cell_m == pytest.approx(3.0) and survey.heights_m.shape == (40, 40)
    exact = survey_from_scenario(sc, seed=5, degradation=Degradation(cell_m=3.0, height_sigma_m=0.0, age_years=0.0))
    noise = survey.heights_m - exact.heights_m
    assert 0.25 < noise.std() < 0.35
    names = [s.name for s in survey.structures]
    assert "hall" in names  # not small, not old: kept where it is
    assert sum(n.startswith("tree") for n in names) <= 6  # 70 % of the trees missing, 10 of them
    hall = next(s for s in survey.structures if s.name == "hall")
    assert hall.center_xy_m == (0.0, 0.0)
    assert survey.built[20, 20] and not survey.built[2, 2]
    again = survey_from_scenario(sc, seed=5, degradation=d)
    other = survey_from_scenario(sc, seed=6, degradation=d)
    assert np.array_equal(survey.heights_m, again.heights_m) and not np.allclose(survey.heights_m, other.heights_m)


def test_an_old_survey_moves_and_invents_structures(raw):
    sc = trees_and_hall(raw)
    old = Degradation(age_years=40.0, moved_per_year=0.5, ghosts_per_hectare_year=0.05, small_missing_prob=0.0,
                      new_per_year=0.0)
    survey = survey_from_scenario(sc, seed=1, degradation=old)
    true_xy = {c.name: c.xy for c in sc.structures}
    moved = [s for s in survey.structures if s.name in true_xy and math.dist(s.center_xy_m, true_xy[s.name]) >= 1.0]
    assert len(moved) >= 9
    assert any(s.name.startswith("ghost") for s in survey.structures)


def test_surface_model_file_gives_ground_and_built_cells(tmp_path):
    dsm = np.zeros((100, 100))
    dsm[10:20, 60:80] = 12.0  # a building in the north-east (row 0 is north)
    np.save(tmp_path / "dsm.npy", dsm)
    survey = survey_from_file(tmp_path / "dsm.npy", WorldConfig(size_m=(200.0, 200.0)), 3.0, 0.1)
    assert survey.cell_m == pytest.approx(2.0)
    xs, ys = survey.grid_xy_m()
    iy, ix = np.nonzero(survey.built)
    assert set(np.round(ys[iy])) <= set(np.round(ys[(ys > 58) & (ys < 82)]))
    assert xs[ix].min() > 18 and xs[ix].max() < 62 and len(iy) == 200
    assert np.all(survey.heights_m == 0.0)  # built cells carry the ground, not the roof
    with pytest.raises(SurveyError, match="not square"):
        survey_from_file(tmp_path / "dsm.npy", WorldConfig(size_m=(200.0, 100.0)), 3.0, 0.1)
    (tmp_path / "dsm.png").write_bytes(b"")
    with pytest.raises(SurveyError, match="prior-relief-m"):
        survey_from_file(tmp_path / "dsm.png", WorldConfig(size_m=(200.0, 200.0)), 3.0, 0.1)


def test_plane_fit_slope_and_roughness():
    x = np.arange(60.0)
    plane = np.tile(math.tan(math.radians(10.0)) * x, (60, 1))
    slope, rough = plane_fit_moments(plane, 1.0, 4.0)
    assert np.allclose(slope[10:-10, 10:-10], 10.0) and np.allclose(rough[10:-10, 10:-10], 0.0, atol=1e-6)
    noisy = plane + np.random.default_rng(0).normal(0.0, 0.2, plane.shape)
    slope, rough = plane_fit_moments(noisy, 1.0, 4.0)
    assert np.median(rough) == pytest.approx(0.2 * math.sqrt(1 - 3 / 81), rel=0.1)
    assert np.median(slope) == pytest.approx(10.0, abs=1.0)


def flat_survey(size=200.0, cell=2.0, built=None, heights=None, age=2.0, sigma=0.1):
    n = int(size / cell)
    h = np.zeros((n, n)) if heights is None else heights
    return SurveyMap(h, np.zeros((n, n), bool) if built is None else built, (-size / 2 + cell / 2,) * 2, cell,
                     (size, size), age, sigma)


def test_proposed_sites_keep_the_limits():
    n = 100
    built = np.zeros((n, n), bool)
    built[45:55, 45:55] = True  # a 20 m block at the centre
    heights = np.zeros((n, n))
    heights[:, :30] = np.arange(30)[::-1] * 2.0 * math.tan(math.radians(20))  # a steep slope on the west
    survey = flat_survey(built=built, heights=heights)
    cfg = ProposalConfig()
    sites = propose_sites(survey, (-80.0, -80.0), (0.0, 25.0), 15, cfg)
    assert len(sites) == 15
    xy = np.array([s.xy for s in sites])
    d = np.hypot(*(xy[:, None] - xy[None]).transpose(2, 0, 1))
    assert d[np.triu_indices(15, 1)].min() >= cfg.min_spacing_m - 1e-9
    assert np.all(xy[:, 0] > -40 + cfg.pad_radius_m)  # off the 20 deg slope
    assert np.all(np.abs(xy) <= 100 - cfg.pad_radius_m - cfg.edge_margin_m)
    block = np.maximum(np.abs(xy) - 10.0, 0.0)
    assert np.all(np.hypot(block[:, 0], block[:, 1]) >= cfg.pad_radius_m + cfg.structure_margin_m)
    assert min(math.dist(s.xy, (0.0, 25.0)) for s in sites) < 10.0  # the goal side of the block is preferred
    assert all(0.0 < s.p_good < 1.0 and s.land_cost > 0 for s in sites)


def test_fitted_model_means_structures_and_age_cost_p_good():
    model = load_model()
    survey_new, survey_old = flat_survey(age=0.0), flat_survey(age=10.0)
    cfg = ProposalConfig()
    near, far = model_features([1.0, 1.0], [0.05, 0.05], [cfg.pad_radius_m + 1.0, 60.0], survey_new, cfg)
    assert model.p_good(near[None])[0] < model.p_good(far[None])[0] - 0.1
    old = model_features([1.0], [0.05], [60.0], survey_old, cfg)
    assert model.p_good(old)[0] < model.p_good(far[None])[0]


def test_truth_generator_blocks_sites_near_structures_more_often(raw):
    raw["structures"] = [{"name": "hall", "shape": "box", "xy": [0, 0], "size_m": [30, 20, 10]}]
    world = TrueWorld.of(parse_scenario(raw))
    near = [(18.5, y) for y in np.linspace(-9, 9, 200)]       # 3.5 m from the wall: 0.5 m beyond the pad
    far = [(x, 50.0) for x in np.linspace(-50, 50, 200)]
    t_near = draw_truths(world, near, 1.0, seed=3)
    t_far = draw_truths(world, far, 1.0, seed=3)
    blocked = lambda ts: np.mean([t.truth == "blocked" for t in ts])  # noqa: E731
    assert blocked(t_near) > blocked(t_far) + 0.3
    assert [t.truth for t in draw_truths(world, near, 1.0, seed=3)] == [t.truth for t in t_near]
    assert draw_truths(world, [(14.0, 0.0)], 1.0, seed=3)[0].truth == "covered"
    assert all(t.slope_deg is None or t.slope_deg > 15.0 for t in t_near + t_far)


def test_expected_calibration_error_and_logistic_fit():
    rng = np.random.default_rng(1)
    p = rng.uniform(size=20000)
    y = rng.uniform(size=p.size) < p
    assert expected_calibration_error(p, y) < 0.02
    assert expected_calibration_error(np.clip(p + 0.2, 0, 1), y) > 0.12
    x = np.column_stack([np.ones(5000), rng.normal(size=5000)])
    y = rng.uniform(size=5000) < 1 / (1 + np.exp(-(0.5 - 1.5 * x[:, 1])))
    assert fit_logistic(x, y, ridge=0.0) == pytest.approx([0.5, -1.5], abs=0.15)


def test_cli_propose_writes_a_loadable_scenario(tmp_path, capsys):
    out = tmp_path / "proposed.toml"
    assert main(["sites", "propose", str(FIG2), "--count", "7", "--out", str(out)]) == 0
    original, proposed = load_scenario(FIG2), load_scenario(out)
    assert len(proposed.sites) == 7 and proposed.structures == original.structures
    assert (proposed.world, proposed.mission, proposed.planner, proposed.seed) == \
           (original.world, original.mission, original.planner, original.seed)
    assert "truth seed 21" in out.read_text()
    assert proposed.sites == original.sites  # the shipped file is this command's output
    assert main(["sites", "propose", str(FIG2), "--count", "3", "--prior", str(tmp_path / "none.npy")]) == 2
    assert "none.npy" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text(FIG2.read_text().replace("relief_m = 2.5", "relief_m = -1"))
    assert main(["sites", "propose", str(bad), "--count", "3"]) == 2
    assert "world.relief_m" in capsys.readouterr().err
