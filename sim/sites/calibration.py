"""Do the proposer's probabilities mean what they say? Calibration over generated worlds.

Each world seed gives a random world (hills, a town near the goal, trees and
sheds scattered), a random survey of it (2-5 m cells, 0.05-0.5 m height
noise, 0-10 years old: `sim/sites/survey.py`), the proposer's sites on that
survey alone, and the truth generator's verdict on each (`sim/sites/truth.py`).

"Found clear" is the truth label: the geometric truth of the built site,
which `sim/world/build.py` enforces when it builds the contents (a bad site is
redrawn until no landable spot is left), with a `covered` site (a structure
the survey missed on the landing area) bad. Perception is measured against
that same label elsewhere (`landsite bench perception`); folding its errors
in here would make the figure depend on the lidar's seed rather than the
priors'. `--physics N` flies a sample through `landsite run`'s mission for
the perceived outcome too.

Development seeds fit the proposer's model (`--fit`); held-out seeds, never
used for fitting, give the reported expected calibration error (ECE).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from sim.sites.proposal import FEATURES, PGoodModel, ProposalConfig, propose_sites
from sim.sites.survey import Degradation, SurveyMap, survey_from_scenario
from sim.sites.truth import TrueWorld, draw_truths
from sim.world.scenario import PlannerConfig, Scenario, StructureConfig, WorldConfig

DEV_SEEDS = range(0, 120)
HELD_OUT_SEEDS = range(10_000, 10_200)
SITES_PER_WORLD = 15
BINS = 10


@dataclass(frozen=True)
class GeneratedWorld:
    scenario: Scenario
    truth: TrueWorld
    survey: SurveyMap
    truth_seed: int


def generate_world(seed: int) -> GeneratedWorld:
    """A random world, its survey and a truth seed, all from `seed`."""
    rng = np.random.default_rng([seed, 0xCA1])
    size = (float(rng.uniform(150, 240)), float(rng.uniform(150, 240)))
    hx, hy = size[0] / 2, size[1] / 2
    world = WorldConfig(size_m=size, terrain="hills", relief_m=float(rng.uniform(0.0, 12.0)),
                        hill_wavelength_m=float(rng.uniform(25.0, 120.0)), resolution_m=1.0)
    base = (float(-hx + rng.uniform(10, 25)), float(-hy + rng.uniform(10, 25)))
    goal = (float(rng.uniform(-0.6, 0.6) * hx), float(rng.uniform(-0.6, 0.6) * hy))
    structures: list[StructureConfig] = []

    def fits(half: float, xy) -> bool:
        return (abs(xy[0]) + half < hx and abs(xy[1]) + half < hy
                and math.dist(xy, base) > half + world.pad_radius_m + 2.0)

    town = (goal[0] + rng.uniform(-30, 30), goal[1] + rng.uniform(-30, 30))
    for _ in range(int(rng.integers(0, 13))):
        length, width = rng.uniform(8, 25, 2)
        xy = (float(town[0] + rng.normal(0, 30)), float(town[1] + rng.normal(0, 30)))
        if fits(0.75 * math.hypot(length, width), xy):
            structures.append(StructureConfig(f"b{len(structures)}", "box", xy,
                                              (float(length), float(width), float(rng.uniform(5, 25))),
                                              float(rng.uniform(0, 180))))
    for _ in range(int(rng.integers(0, 9))):
        side = float(rng.uniform(2.0, 4.0))
        xy = (float(rng.uniform(-hx, hx)), float(rng.uniform(-hy, hy)))
        if fits(side, xy):
            structures.append(StructureConfig(f"shed{len(structures)}", "box", xy, (side, side, 2.5),
                                              float(rng.uniform(0, 180))))
    for _ in range(int(rng.integers(0, 61))):
        r = float(rng.uniform(0.3, 0.8))
        xy = (float(rng.uniform(-hx, hx)), float(rng.uniform(-hy, hy)))
        if fits(r, xy):
            structures.append(StructureConfig(f"tree{len(structures)}", "cylinder", xy, radius_m=r,
                                              height_m=float(rng.uniform(5, 15))))
    scenario = Scenario(name=f"generated{seed}", source=f"<generated world {seed}>", seed=seed, world=world,
                        base_xy=base, goal_xy=goal, planner=PlannerConfig(), sites=(),
                        structures=tuple(structures))
    truth = TrueWorld.of(scenario)
    degradation = Degradation(cell_m=float(rng.choice([2.0, 3.0, 4.0, 5.0])),
                              height_sigma_m=float(rng.uniform(0.05, 0.5)), age_years=float(rng.uniform(0, 10)))
    survey = survey_from_scenario(scenario, seed=int(rng.integers(2 ** 31)), degradation=degradation,
                                  terrain=truth.terrain)
    return GeneratedWorld(scenario, truth, survey, truth_seed=int(rng.integers(2 ** 31)))


@dataclass(frozen=True)
class SiteRecord:
    world_seed: int
    p_good: float
    clear: bool
    truth: str
    features: tuple[float, ...] = field(repr=False)


def collect(seeds, model: PGoodModel, config: ProposalConfig = ProposalConfig(),
            sites_per_world: int = SITES_PER_WORLD, cache: dict | None = None,
            progress: Callable[[str], None] | None = None) -> list[SiteRecord]:
    """Propose on each world's survey, draw each site's truth, one record per proposed site."""
    records = []
    for n, seed in enumerate(seeds):
        w = cache.get(seed) if cache is not None else None
        if w is None:
            w = generate_world(seed)
            if cache is not None:
                cache[seed] = w
        sites = propose_sites(w.survey, w.scenario.base_xy, w.scenario.goal_xy, sites_per_world, config, model)
        truths = draw_truths(w.truth, [s.xy for s in sites], w.survey.age_years, w.truth_seed)
        records += [SiteRecord(seed, s.p_good, t.clear, t.truth, s.features) for s, t in zip(sites, truths)]
        if progress and (n + 1) % 20 == 0:
            progress(f"{n + 1} worlds, {len(records)} sites")
    return records


def fit_logistic(x: np.ndarray, y: np.ndarray, ridge: float = 1e-3, iterations: int = 50) -> np.ndarray:
    """Maximum-likelihood logistic coefficients by Newton steps (IRLS), a small ridge off the bias."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    beta = np.zeros(x.shape[1])
    penalty = ridge * len(y) * np.diag([0.0] + [1.0] * (x.shape[1] - 1))
    for _ in range(iterations):
        p = 1.0 / (1.0 + np.exp(-(x @ beta)))
        grad = x.T @ (y - p) - penalty @ beta
        hess = (x * (p * (1 - p))[:, None]).T @ x + penalty
        step = np.linalg.solve(hess + 1e-9 * np.eye(len(beta)), grad)
        beta += step
        if np.max(np.abs(step)) < 1e-8:
            break
    return beta


def fit_model(seeds=DEV_SEEDS, rounds: int = 3, progress=None) -> tuple[PGoodModel, list[SiteRecord]]:
    """Fit on development worlds. Which sites get proposed depends on the model's
    p_good, so propose, fit, and propose again with the new model a few rounds."""
    model = PGoodModel(tuple([0.5] + [0.0] * (len(FEATURES) - 1)), "start")
    cache: dict = {}
    seeds = list(seeds)
    for r in range(rounds):
        records = collect(seeds, model, cache=cache, progress=progress)
        beta = fit_logistic(np.array([rec.features for rec in records]), np.array([rec.clear for rec in records]))
        model = PGoodModel(tuple(float(b) for b in beta),
                           f"development world seeds {seeds[0]}-{seeds[-1]} ({len(records)} sites, "
                           f"{rounds} propose-fit rounds, sim/sites/calibration.py)")
        if progress:
            progress(f"round {r + 1}: {len(records)} sites, clear {np.mean([x.clear for x in records]):.3f}")
    return model, records


@dataclass(frozen=True)
class Reliability:
    sites: int
    worlds: int
    ece: float
    ece_floor: float         # mean ECE of perfectly calibrated labels drawn from the same p_good: sampling noise
    mean_p_good: float
    clear_fraction: float
    bin_edges: tuple[float, ...]
    bin_count: tuple[int, ...]
    bin_mean_p: tuple[float, ...]
    bin_clear: tuple[float, ...]
    truths: dict


def expected_calibration_error(p: np.ndarray, y: np.ndarray, bins: int = BINS) -> float:
    """Sum over equal-width bins of (share of sites) x |mean p - fraction clear|."""
    p, y = np.asarray(p, float), np.asarray(y, float)
    idx = np.minimum((p * bins).astype(int), bins - 1)
    ece = 0.0
    for b in range(bins):
        m = idx == b
        if m.any():
            ece += m.mean() * abs(p[m].mean() - y[m].mean())
    return float(ece)


def reliability(records: list[SiteRecord], bins: int = BINS, floor_draws: int = 200) -> Reliability:
    p = np.array([r.p_good for r in records])
    y = np.array([r.clear for r in records], float)
    idx = np.minimum((p * bins).astype(int), bins - 1)
    count, mean_p, clear = [], [], []
    for b in range(bins):
        m = idx == b
        count.append(int(m.sum()))
        mean_p.append(float(p[m].mean()) if m.any() else math.nan)
        clear.append(float(y[m].mean()) if m.any() else math.nan)
    rng = np.random.default_rng(0)
    floor = float(np.mean([expected_calibration_error(p, rng.uniform(size=len(p)) < p, bins)
                           for _ in range(floor_draws)]))
    kinds: dict[str, int] = {}
    for r in records:
        kinds[r.truth] = kinds.get(r.truth, 0) + 1
    return Reliability(len(records), len({r.world_seed for r in records}), expected_calibration_error(p, y, bins),
                       floor, float(p.mean()), float(y.mean()), tuple(np.linspace(0, 1, bins + 1).tolist()),
                       tuple(count), tuple(mean_p), tuple(clear), dict(sorted(kinds.items())))


def plot_reliability(rel: Reliability, path: str | Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, hist) = plt.subplots(2, 1, figsize=(5.5, 6.5), gridspec_kw={"height_ratios": [3, 1]}, sharex=True)
    ax.plot([0, 1], [0, 1], color="0.6", lw=1, ls="--", label="perfect calibration")
    mp, cl, n = np.array(rel.bin_mean_p), np.array(rel.bin_clear), np.array(rel.bin_count)
    ok = n > 0
    se = np.sqrt(np.clip(cl[ok] * (1 - cl[ok]), 1e-6, None) / n[ok])
    ax.errorbar(mp[ok], cl[ok], yerr=1.96 * se, fmt="o-", color="C0", capsize=3,
                label="proposed sites (95 % binomial interval)")
    ax.set_ylabel("fraction found clear (truth label)")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_title(f"{title}\n{rel.sites} sites on {rel.worlds} held-out worlds: "
                 f"ECE {rel.ece:.3f} (sampling floor {rel.ece_floor:.3f})", fontsize=9)
    ax.legend(loc="upper left", fontsize=8)
    edges = np.array(rel.bin_edges)
    hist.bar(edges[:-1], n, width=np.diff(edges), align="edge", color="C0", alpha=0.6, edgecolor="white")
    hist.set_xlabel("proposed p_good")
    hist.set_ylabel("sites")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def calibrate(worlds: int, plot: str | Path, model_path: str | Path | None = None, fit: bool = False,
              dev_worlds: int = len(DEV_SEEDS), progress=None) -> tuple[dict, Reliability, range]:
    """`sites calibrate`: with `fit`, refit the model on `dev_worlds` development seeds and write it to
    `model_path` (default the proposer's own); then the reliability diagram (to `plot`) on `worlds`
    held-out seeds. The `--json` object, the reliability and the held-out seeds."""
    from sim.sites.proposal import MODEL_PATH, load_model, write_model

    model_path = model_path or MODEL_PATH
    if fit:
        dev = range(DEV_SEEDS.start, DEV_SEEDS.start + dev_worlds)
        model, dev_records = fit_model(dev, progress=progress)
        dev_rel = reliability(dev_records)
        write_model(model, model_path, note=f"Development ECE {dev_rel.ece:.4f} on {dev_rel.sites} sites.")
        if progress:
            progress(f"wrote {model_path}: development ECE {dev_rel.ece:.4f} over {dev_rel.sites} sites")
    model = load_model(model_path)
    held = range(HELD_OUT_SEEDS.start, HELD_OUT_SEEDS.start + worlds)
    records = collect(held, model, progress=progress)
    rel = reliability(records)
    Path(plot).parent.mkdir(parents=True, exist_ok=True)
    plot_reliability(rel, plot, f"held-out world seeds {held.start}-{held.stop - 1}")
    result = {"held_out_seeds": [held.start, held.stop - 1], "sites": rel.sites, "worlds": rel.worlds,
              "ece": round(rel.ece, 4), "ece_sampling_floor": round(rel.ece_floor, 4),
              "mean_p_good": round(rel.mean_p_good, 4), "clear_fraction": round(rel.clear_fraction, 4),
              "truths": rel.truths, "model_fitted_on": model.fitted_on, "plot": str(plot),
              "bins": [{"from": round(a, 2), "to": round(b, 2), "sites": n,
                        "mean_p_good": None if n == 0 else round(p, 4), "clear": None if n == 0 else round(y, 4)}
                       for a, b, n, p, y in zip(rel.bin_edges[:-1], rel.bin_edges[1:], rel.bin_count,
                                                rel.bin_mean_p, rel.bin_clear)]}
    return result, rel, held
