"""What is really at a proposed site: the truth generator.

The proposer guesses `p_good` from the survey; this module decides, from
the world itself, what a site holds. It depends on the same kind of features
as the proposer but measured on the truth (the true terrain at the world's
resolution, every true structure including the trees and new buildings the
survey missed, the time since the survey) and has its own parameters
(`TruthParams`), which the proposer never reads. So whether the proposer's
probabilities mean what they say is a measurement, not an identity.

A site is clear with probability exp(-H), H the sum of hazards:

- blocked (a parked vehicle, a crate, rocks): a base rate, clutter that
  accumulates with the survey's age, and much more near structures;
- slope: grows with the true terrain slope over the landing area;
- rough: grows with the true terrain roughness over the landing area.

A bad site's kind is drawn in proportion to its hazards, its parameters
harsh enough that `sim/world/build.py` can build it unlandable. A site whose
landing area a true structure covers (one the survey did not show, or showed
elsewhere) cannot exist in a scenario file: it is `covered`, always bad.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.sites.survey import plane_fit_moments, world_only
from sim.world.geometry import Terrain, build_structures, build_terrain
from sim.world.scenario import OBSTACLES, Scenario


@dataclass(frozen=True)
class TruthParams:
    """Hazards of the world (the generator's side; the proposer never reads these)."""

    base_hazard: float = 0.05
    clutter_per_year: float = 0.025
    near_structure_hazard: float = 0.9
    near_structure_length_m: float = 5.0      # from the landing area's edge to the structure
    slope_hazard: float = 0.35
    slope_ref_deg: float = 5.0                # hazard = slope_hazard * (slope / ref)^2
    rough_hazard: float = 0.5
    rough_ref_m: float = 0.15
    slope_deg_range: tuple[float, float] = (16.0, 28.0)
    rubble_m_range: tuple[float, float] = (0.15, 0.3)


@dataclass(frozen=True)
class SiteTruth:
    truth: str                   # clear | blocked | slope | rough | covered
    p_clear: float               # the generator's own probability (for diagnostics)
    obstacle: str | None = None
    slope_deg: float | None = None
    rubble_m: float | None = None
    covered_by: str | None = None

    @property
    def clear(self) -> bool:
        return self.truth == "clear"

    def toml_items(self) -> list[tuple[str, object]]:
        """The scenario keys of this truth (a covered site has none: it cannot be written)."""
        items: list[tuple[str, object]] = [("truth", self.truth)]
        if self.obstacle is not None:
            items.append(("obstacle", self.obstacle))
        if self.slope_deg is not None:
            items.append(("slope_deg", round(self.slope_deg, 1)))
        if self.rubble_m is not None:
            items.append(("rubble_m", round(self.rubble_m, 3)))
        return items


@dataclass(frozen=True)
class TrueWorld:
    """The truth a generator draws from: the terrain without site pads and every structure."""

    terrain: Terrain
    structures: tuple
    pad_radius_m: float

    @classmethod
    def of(cls, scenario: Scenario, terrain: Terrain | None = None) -> "TrueWorld":
        world = world_only(scenario)
        terrain = terrain or build_terrain(world)
        return cls(terrain, build_structures(world, terrain), scenario.world.pad_radius_m)


def true_features(world: TrueWorld, xy: np.ndarray) -> dict[str, np.ndarray]:
    """Slope, roughness and structure distance at site centres (k, 2), measured on the truth."""
    xy = np.asarray(xy, float).reshape(-1, 2)
    t = world.terrain
    radius = world.pad_radius_m + t.resolution_m
    # Only a window around each site: the whole map at fine resolution is not needed.
    k = int(math.ceil(radius / t.resolution_m)) + 1
    slopes, roughs = [], []
    ny, nx = t.heights_m.shape
    for x, y in xy:
        ix = int(round((x - t.origin_xy_m[0]) / t.resolution_m))
        iy = int(round((y - t.origin_xy_m[1]) / t.resolution_m))
        iy, ix = min(max(iy, 0), ny - 1), min(max(ix, 0), nx - 1)
        y0, x0 = max(0, iy - 2 * k), max(0, ix - 2 * k)
        s, r = plane_fit_moments(t.heights_m[y0:iy + 2 * k + 1, x0:ix + 2 * k + 1], t.resolution_m, radius)
        slopes.append(s[iy - y0, ix - x0])
        roughs.append(r[iy - y0, ix - x0])
    if world.structures:
        d = np.stack([s.footprint_distance_m(xy) for s in world.structures], axis=1)
        nearest = np.argmin(d, axis=1)
        dist = d[np.arange(len(xy)), nearest]
    else:
        nearest, dist = np.full(len(xy), -1), np.full(len(xy), np.inf)
    return {"slope_deg": np.array(slopes), "roughness_m": np.array(roughs), "structure_distance_m": dist,
            "nearest_structure": nearest}


def draw_truths(world: TrueWorld, xy, age_years: float, seed: int,
                params: TruthParams = TruthParams()) -> list[SiteTruth]:
    """One truth per site centre, site i from its own generator [seed, i]: same seed, same truths."""
    f = true_features(world, xy)
    out = []
    for i in range(len(f["slope_deg"])):
        rng = np.random.default_rng([seed, 0x7A07, i])
        u_clear, u_kind, u_param, u_obstacle = rng.uniform(size=4)
        gap = f["structure_distance_m"][i] - world.pad_radius_m
        if gap < 0.0:
            out.append(SiteTruth("covered", 0.0, covered_by=world.structures[f["nearest_structure"][i]].name))
            continue
        h_blocked = (params.base_hazard + params.clutter_per_year * age_years
                     + params.near_structure_hazard * math.exp(-gap / params.near_structure_length_m))
        h_slope = params.slope_hazard * (f["slope_deg"][i] / params.slope_ref_deg) ** 2
        h_rough = params.rough_hazard * (f["roughness_m"][i] / params.rough_ref_m) ** 2
        total = h_blocked + h_slope + h_rough
        p_clear = math.exp(-total)
        if u_clear < p_clear:
            out.append(SiteTruth("clear", p_clear))
        elif u_kind * total < h_blocked:
            out.append(SiteTruth("blocked", p_clear, obstacle=OBSTACLES[int(u_obstacle * len(OBSTACLES))]))
        elif u_kind * total < h_blocked + h_slope:
            lo, hi = params.slope_deg_range
            out.append(SiteTruth("slope", p_clear, slope_deg=lo + u_param * (hi - lo)))
        else:
            lo, hi = params.rubble_m_range
            out.append(SiteTruth("rough", p_clear, rubble_m=lo + u_param * (hi - lo)))
    return out
