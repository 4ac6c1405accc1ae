"""Scenario generators and truth redraws for campaigns: raw scenario dicts in, raw dicts out.

Both work on the raw TOML dict a scenario file parses to (before
`sim.world.scenario.parse_scenario` validates it), so a generated or redrawn
scenario goes through exactly the validation, world builder and mission a
file would: nothing here touches the world builder.

`paper_instance` turns the seed paper's random instances (section V.A,
`planner.problem.random_problem`) into flyable worlds, scaled by
`GenerateConfig.scale`: every length and every cost is multiplied by it, so
the planner's decisions are those of the unscaled instance up to the
vertical parts of each flown route (climb to the cruise floor, descent to
the scan height), which the paper has no counterpart for. Divide a flown
cost by `scale` to compare it with the paper's figures.
"""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from sim.world.scenario import OBSTACLES, ScenarioError, key_text

# The paper's geometry: base at (0, 0), goal at (1000, 1000), sites uniform on
# the 100 m square centred at the goal; sense U[10, 100], land U[50, 150].
PAPER_BASE_TO_GOAL_M = 1000.0 * math.sqrt(2.0)
PAPER_SQUARE_M = 100.0
PAPER_SENSE_COST = (10.0, 100.0)
PAPER_LAND_COST = (50.0, 150.0)
PAPER_LAND2GOAL_FACTOR = 5.0
# Placement draws per site before the instance is re-drawn as a whole: the
# square must also hold every landing area apart (sites 2 pad radii apart).
_PLACEMENT_TRIES = 200

# Bad-site contents a truth redraw picks from, with parameter ranges harsh
# enough that the world builder's geometric label agrees on the first draws
# (the regression suite's slopes and rubble are 15-20 deg and 0.15-0.25 m).
BAD_KINDS = ("blocked", "slope", "rough")
REDRAW_SLOPE_DEG = (18.0, 30.0)
REDRAW_RUBBLE_M = (0.2, 0.3)
# Distinct from the world builder's obstacle stream (0x517E) and every other seeded stream.
TRUTH_STREAM = 0x7AE7
GENERATE_STREAM = 0x6E4E


@dataclass(frozen=True)
class GenerateConfig:
    """The spec's `[generate]` table (docs/campaigns.md)."""

    count: int = 10
    sites: int = 10
    seed: int = 0
    scale: float = 0.25
    name: str = "paper"
    pad_radius_m: float = 2.0
    # Keeps PPCP's clear-preference assumption (return2base >= land + land2goal) as
    # the paper's long way home does; in cost units after scaling.
    return2base_penalty: float = 0.0

    @property
    def base_xy(self) -> tuple[float, float]:
        h = 0.5 * PAPER_BASE_TO_GOAL_M / math.sqrt(2.0) * self.scale
        return (-h, -h)

    @property
    def goal_xy(self) -> tuple[float, float]:
        h = 0.5 * PAPER_BASE_TO_GOAL_M / math.sqrt(2.0) * self.scale
        return (h, h)

    @property
    def size_m(self) -> tuple[float, float]:
        # Base and goal symmetric about the centre; the square and a margin for the pads and the
        # vehicle's overshoot around the outermost site.
        span = 2.0 * self.goal_xy[0] + 0.5 * PAPER_SQUARE_M * self.scale + self.pad_radius_m
        side = 2.0 * (0.5 * span + 10.0)
        return (round(side, 1), round(side, 1))


def parse_generate(table: dict[str, Any], source: str) -> GenerateConfig:
    """Validate the `[generate]` table; every error names the file and key."""
    d = GenerateConfig()
    known = {"count", "sites", "seed", "scale", "name", "pad_radius_m", "return2base_penalty"}
    for key in table:
        if key not in known:
            raise ScenarioError(f"{source}: generate.{key_text(key)}: unknown key (known: {', '.join(sorted(known))})")

    def integer(key, lo, hi):
        v = table.get(key, getattr(d, key))
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise ScenarioError(f"{source}: generate.{key}: expected an integer in [{lo}, {hi}], got {v!r}")
        return v

    def number(key, lo, hi):
        v = table.get(key, getattr(d, key))
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (lo <= v <= hi):
            raise ScenarioError(f"{source}: generate.{key}: expected a number in [{lo}, {hi}], got {v!r}")
        return float(v)

    name = table.get("name", d.name)
    if not isinstance(name, str) or not name:
        raise ScenarioError(f"{source}: generate.name: expected a non-empty string, got {name!r}")
    cfg = GenerateConfig(count=integer("count", 1, 100_000), sites=integer("sites", 1, 15),
                         seed=integer("seed", 0, 2**63 - 1), scale=number("scale", 0.02, 1.0), name=name,
                         pad_radius_m=number("pad_radius_m", 1.0, 5.0),
                         return2base_penalty=number("return2base_penalty", 0.0, 1e6))
    square = PAPER_SQUARE_M * cfg.scale
    # Random sequential placement jams near 55 % area cover; ask for at most half of that.
    if cfg.sites * math.pi * cfg.pad_radius_m ** 2 > 0.27 * (square + 2 * cfg.pad_radius_m) ** 2:
        raise ScenarioError(f"{source}: generate.sites: {cfg.sites} landing areas of radius {cfg.pad_radius_m} m "
                            f"do not fit apart in the {square:.1f} m square (raise scale or lower pad_radius_m)")
    return cfg


def paper_instance(cfg: GenerateConfig, index: int) -> dict[str, Any]:
    """Instance `index` of the generator as a raw scenario dict (flat terrain, no structures).

    The site truths are drawn from their p_good like a campaign's truth redraw, so
    draw 0 of a generated scenario is already a random world."""
    rng = np.random.default_rng(np.random.SeedSequence([GENERATE_STREAM, cfg.seed, index]))
    s = cfg.scale
    goal = np.array(cfg.goal_xy)
    half_square = 0.5 * PAPER_SQUARE_M * s
    xy: list[np.ndarray] = []
    while len(xy) < cfg.sites:
        for _ in range(_PLACEMENT_TRIES):
            p = goal + rng.uniform(-half_square, half_square, size=2)
            if all(np.linalg.norm(p - q) >= 2.0 * cfg.pad_radius_m for q in xy):
                xy.append(p)
                break
        else:
            xy = []  # jammed: start the placement over (the next draws of the same stream)
    p_good = rng.uniform(0.0, 1.0, size=cfg.sites)
    sense = rng.uniform(*PAPER_SENSE_COST, size=cfg.sites) * s
    land = rng.uniform(*PAPER_LAND_COST, size=cfg.sites) * s
    sites = [{"name": f"site{i + 1}", "xy": [round(float(v), 3) for v in xy[i]], "p_good": round(float(p_good[i]), 4),
              "sense_cost": round(float(sense[i]), 3), "land_cost": round(float(land[i]), 3), "truth": "clear"}
             for i in range(cfg.sites)]
    raw = {
        "name": f"{cfg.name}{index:03d}",
        "description": f"seed paper's random instance {index} (generate.seed {cfg.seed}), scaled by {s}",
        "seed": int(index),
        "world": {"size_m": list(cfg.size_m), "terrain": "flat", "pad_radius_m": cfg.pad_radius_m},
        "base": {"xy": list(cfg.base_xy)},
        "goal": {"xy": list(cfg.goal_xy)},
        "planner": {"land2goal_factor": PAPER_LAND2GOAL_FACTOR, "return2base_penalty": cfg.return2base_penalty},
        "sites": sites,
    }
    return redraw_truths(raw, np.random.SeedSequence([GENERATE_STREAM, cfg.seed, index, 1]))


def truth_seed(scenario_name: str, seed: int, truth_draw: int) -> np.random.SeedSequence:
    """The generator of one truth draw: a function of (scenario name, seed, draw) only."""
    name_key = [int(b) for b in scenario_name.encode("utf-8")]
    return np.random.SeedSequence([TRUTH_STREAM, int(seed), int(truth_draw), len(name_key), *name_key])


def redraw_truths(raw: dict[str, Any], seed_sequence: np.random.SeedSequence) -> dict[str, Any]:
    """A copy of `raw` with every site's truth redrawn: good with probability p_good
    (then "clear"), else a bad-site kind and its contents drawn from the same generator.

    Each site consumes a fixed number of draws, so site i's truth does not depend on
    what was drawn for the sites before it."""
    out = copy.deepcopy(raw)
    sites = out.get("sites")
    if not isinstance(sites, list):
        return out  # parse_scenario reports the missing or malformed [[sites]]
    rng = np.random.default_rng(seed_sequence)
    for site in sites:
        u_good, u_kind, u_param, u_obstacle = rng.random(4)
        if not isinstance(site, dict):
            continue
        p = site.get("p_good")
        for key in ("truth", "obstacle", "slope_deg", "rubble_m"):
            site.pop(key, None)
        if isinstance(p, bool) or not isinstance(p, (int, float)):
            site["truth"] = "clear"  # parse_scenario names the bad p_good
            continue
        if u_good < p:
            site["truth"] = "clear"
            continue
        kind = BAD_KINDS[min(int(u_kind * len(BAD_KINDS)), len(BAD_KINDS) - 1)]
        site["truth"] = kind
        if kind == "blocked":
            site["obstacle"] = OBSTACLES[min(int(u_obstacle * len(OBSTACLES)), len(OBSTACLES) - 1)]
        elif kind == "slope":
            lo, hi = REDRAW_SLOPE_DEG
            site["slope_deg"] = round(lo + (hi - lo) * float(u_param), 2)
        else:
            lo, hi = REDRAW_RUBBLE_M
            site["rubble_m"] = round(lo + (hi - lo) * float(u_param), 3)
    return out
