"""Candidate landing sites and their priors, from the surveyed map alone.

"Based on prior terrain information and its analysis, the helicopter
identifies 7 possible landing sites" (the seed paper, Sec. I). Here the
analysis is terrain analysis at the survey's scale (`sim/sites/survey.py`):

1. At every survey cell, a plane fitted over the landing area (pad radius plus
   a cell): slope and residual roughness; the roughness the map's own stated
   height noise explains is taken off.
2. Clearance to the built cells and to the map edge, distance from the base.
3. Feasible cells keep the slope and roughness limits, room for the landing
   area plus a margin clear of built cells and the edge.
4. `p_good` is a logistic model of predictive features: the margin to each
   limit, the survey's age, cell size and stated height noise, the clearance to
   structures. Its coefficients are fitted on development worlds
   (`landsite sites calibrate --fit`, `sim/sites/calibration.py`) and stored in
   `sim/sites/site_model.toml`; it never sees the truth generator's parameters.
5. `land_cost` grows with the same margins (a worse site takes a slower,
   more careful descent); land2goal is left to the planner's factor x distance.
6. Sites are picked greedily by p_good x exp(-distance to goal / reach_m),
   each at least `spacing_m` from the ones already picked and from the base.

Never reads the scenario's structures, sites or truth: only the raster.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import ndimage

from sim.sites.survey import SurveyError, SurveyMap, plane_fit_moments

MODEL_PATH = Path(__file__).with_name("site_model.toml")
# Features of the p_good model, in the order of the model file's coefficients.
FEATURES = ("bias", "slope_usage", "roughness_usage", "near_structure", "age_decades", "cell_m_per_5m",
            "height_sigma_per_m")
# Clearance to structures enters p_good through exp(-clearance / this).
NEAR_STRUCTURE_SCALE_M = 8.0


@dataclass(frozen=True)
class ProposalConfig:
    """Limits and preferences of the proposer (its own parameters; SI units)."""

    pad_radius_m: float = 3.0
    max_slope_deg: float = 8.0        # at the survey's scale, over the landing area
    max_roughness_m: float = 0.3      # RMS residual to the plane, noise taken off
    structure_margin_m: float = 1.0   # beyond the pad radius and half a survey cell
    edge_margin_m: float = 1.0        # beyond the pad radius
    spacing_m: float | None = None    # default 4 x pad radius
    reach_m: float = 40.0             # preference for sites near the goal
    sense_cost: float = 20.0
    base_land_cost: float = 30.0

    @property
    def min_spacing_m(self) -> float:
        return max(self.spacing_m if self.spacing_m is not None else 4.0 * self.pad_radius_m,
                   2.0 * self.pad_radius_m)


@dataclass(frozen=True)
class PGoodModel:
    """Logistic p_good over FEATURES; `fitted_on` says which worlds the coefficients came from."""

    coefficients: tuple[float, ...]
    fitted_on: str = "not fitted"

    def p_good(self, features: np.ndarray) -> np.ndarray:
        z = np.asarray(features, float) @ np.asarray(self.coefficients, float)
        return 1.0 / (1.0 + np.exp(-z))


def load_model(path: str | Path = MODEL_PATH) -> PGoodModel:
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise SurveyError(f"{path}: cannot read the p_good model ({exc})") from None
    coef = raw.get("coefficients")
    if not isinstance(coef, dict) or set(coef) != set(FEATURES):
        raise SurveyError(f"{path}: coefficients: expected the keys {', '.join(FEATURES)}")
    values = tuple(float(coef[k]) for k in FEATURES)
    if not all(math.isfinite(v) for v in values):
        raise SurveyError(f"{path}: coefficients: must be finite")
    return PGoodModel(values, str(raw.get("fitted_on", "")))


def write_model(model: PGoodModel, path: str | Path = MODEL_PATH, note: str = "") -> None:
    lines = ["# The proposer's p_good model (sim/sites/proposal.py), written by `landsite sites calibrate --fit`.",
             *(f"# {line}" for line in note.splitlines()),
             f"fitted_on = {_toml_string(model.fitted_on)}", "", "[coefficients]"]
    lines += [f"{k} = {v:.6g}" for k, v in zip(FEATURES, model.coefficients)]
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")


@dataclass(frozen=True)
class FeatureMaps:
    """Per survey cell: the terrain analysis the proposer decides on."""

    slope_deg: np.ndarray
    roughness_m: np.ndarray
    structure_clearance_m: np.ndarray   # from the cell centre to the nearest built cell's edge
    edge_clearance_m: np.ndarray
    x_m: np.ndarray                     # cell centres
    y_m: np.ndarray


def feature_maps(survey: SurveyMap, config: ProposalConfig) -> FeatureMaps:
    cell = survey.cell_m
    slope, rough = plane_fit_moments(survey.heights_m, cell, config.pad_radius_m + cell)
    # The map's stated noise adds about sigma^2 to the residual variance: take it off.
    rough = np.sqrt(np.maximum(rough ** 2 - survey.height_sigma_m ** 2, 0.0))
    if survey.built.any():
        clearance = ndimage.distance_transform_edt(~survey.built) * cell - 0.5 * cell
    else:
        clearance = np.full(survey.heights_m.shape, np.inf)
    xs, ys = survey.grid_xy_m()
    X, Y = np.meshgrid(xs, ys)
    hx, hy = 0.5 * survey.size_m[0], 0.5 * survey.size_m[1]
    edge = np.minimum(hx - np.abs(X), hy - np.abs(Y))
    return FeatureMaps(slope, rough, clearance, edge, X, Y)


def model_features(slope_deg, roughness_m, structure_clearance_m, survey: SurveyMap,
                   config: ProposalConfig) -> np.ndarray:
    """(k, len(FEATURES)) predictive features of k candidate centres."""
    slope_deg = np.asarray(slope_deg, float)
    k = slope_deg.shape[0]
    gap = np.maximum(np.asarray(structure_clearance_m, float) - config.pad_radius_m, 0.0)
    return np.column_stack([
        np.ones(k),
        slope_deg / config.max_slope_deg,
        np.asarray(roughness_m, float) / config.max_roughness_m,
        np.exp(-gap / NEAR_STRUCTURE_SCALE_M),
        np.full(k, survey.age_years / 10.0),
        np.full(k, survey.cell_m / 5.0),
        np.full(k, survey.height_sigma_m),
    ])


@dataclass(frozen=True)
class ProposedSite:
    name: str
    xy: tuple[float, float]
    p_good: float
    sense_cost: float
    land_cost: float
    slope_deg: float
    roughness_m: float
    structure_clearance_m: float
    goal_distance_m: float
    features: tuple[float, ...] = field(repr=False, default=())


def propose_sites(survey: SurveyMap, base_xy, goal_xy, count: int, config: ProposalConfig = ProposalConfig(),
                  model: PGoodModel | None = None) -> list[ProposedSite]:
    """Up to `count` sites from the survey alone, best first (fewer if the map has no more room)."""
    model = model or load_model()
    f = feature_maps(survey, config)
    feasible = ((f.slope_deg <= config.max_slope_deg) & (f.roughness_m <= config.max_roughness_m)
                & (f.structure_clearance_m >= config.pad_radius_m + config.structure_margin_m + 0.5 * survey.cell_m)
                & (f.edge_clearance_m >= config.pad_radius_m + config.edge_margin_m)
                & (np.hypot(f.x_m - base_xy[0], f.y_m - base_xy[1]) >= config.min_spacing_m))
    iy, ix = np.nonzero(feasible)
    if not len(iy):
        return []
    feats = model_features(f.slope_deg[iy, ix], f.roughness_m[iy, ix],
                           np.minimum(f.structure_clearance_m[iy, ix], 1e6), survey, config)
    p = model.p_good(feats)
    xy = np.column_stack([f.x_m[iy, ix], f.y_m[iy, ix]])
    goal_d = np.hypot(xy[:, 0] - goal_xy[0], xy[:, 1] - goal_xy[1])
    score = p * np.exp(-goal_d / config.reach_m)
    order = np.argsort(-score, kind="stable")
    picked: list[int] = []
    spacing2 = config.min_spacing_m ** 2
    chosen = np.empty((0, 2))
    # Greedy in score order; each candidate only checks the few sites picked so far.
    for j in order:
        if chosen.size and np.min(np.sum((chosen - xy[j]) ** 2, axis=1)) < spacing2:
            continue
        picked.append(int(j))
        chosen = np.vstack([chosen, xy[j]])
        if len(picked) == count:
            break
    out = []
    for n, j in enumerate(picked, start=1):
        usage = feats[j, 1] + feats[j, 2]
        land = config.base_land_cost * (1.0 + 0.5 * usage + feats[j, 3])
        out.append(ProposedSite(
            name=f"site{n}", xy=(round(float(xy[j, 0]), 2), round(float(xy[j, 1]), 2)),
            p_good=round(float(p[j]), 3), sense_cost=config.sense_cost, land_cost=round(float(land), 1),
            slope_deg=float(f.slope_deg[iy[j], ix[j]]), roughness_m=float(f.roughness_m[iy[j], ix[j]]),
            structure_clearance_m=float(min(f.structure_clearance_m[iy[j], ix[j]], 1e6)),
            goal_distance_m=float(goal_d[j]), features=tuple(float(v) for v in feats[j])))
    return out


def _toml_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", " ") + '"'
