"""The surveyed map the site proposer works on: coarse, noisy and outdated.

Not the prior map the vehicle and the planner fly with (that is
`sim.world.geometry.build_prior_map`): this is the coarse survey a site
proposer gets before any candidate site exists. (The `sites propose` options
that set it are `--prior-*`, the CLI's word for it.)

The scenario describes the world as it is (terrain, every structure). A real
vehicle does not get that: it gets a survey made some years ago at a few
metres per cell. `survey_from_scenario` makes such a survey from a scenario
and a seed, with the world's defects a survey has:

- ground heights as block means over 2-5 m cells, plus Gaussian height noise;
- small structures (trees, masts, sheds) mostly missing;
- structures built since the survey missing, some moved (rebuilt, badly
  registered), and some shown that have been demolished since (ghosts).

`survey_from_file` reads a digital surface model instead (.npy in metres, or a
grey .png scaled to a stated relief) covering the scenario's map, and finds
the built cells as the ones standing well above the local ground.

The proposer (`sim/sites/proposal.py`) reads only a `SurveyMap`. How the
survey was degraded (`Degradation`) is a fact of the world, never shown to it;
only the survey's metadata (cell size, age, stated height accuracy) are, as a
map product states them.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import ndimage

from sim.world.geometry import Structure, Terrain, build_structures, build_terrain
from sim.world.scenario import Scenario, WorldConfig

# A structure whose footprint is smaller than this is "small": trees, masts, sheds.
SMALL_FOOTPRINT_M2 = 25.0
# In a surface model, a cell this far above the local ground is built.
BUILT_HEIGHT_M = 2.0
# The local ground of a surface model is its grey opening over this width:
# wider than any building expected, narrower than the hills.
GROUND_WINDOW_M = 30.0
# Sub-samples per cell side when block-averaging the true terrain.
BLOCK_SAMPLES = 3


class SurveyError(ValueError):
    """A survey file or setting that cannot be used (an input error: exit 2)."""

    input_error = True


@dataclass(frozen=True)
class SurveyMap:
    """What the proposer knows: ground heights and built cells on a coarse grid.

    Cell (iy, ix) is centred at origin + (ix, iy) * cell_m; the grid covers the
    scenario's map. `structures` are the survey's own (possibly moved or ghost)
    structures when it has vectors (none from a surface-model file); the
    proposer uses `built`, the pictures draw `structures`.
    """

    heights_m: np.ndarray
    built: np.ndarray
    origin_xy_m: tuple[float, float]
    cell_m: float
    size_m: tuple[float, float]
    age_years: float
    height_sigma_m: float
    structures: tuple[Structure, ...] = ()
    source: str = ""

    def grid_xy_m(self) -> tuple[np.ndarray, np.ndarray]:
        ny, nx = self.heights_m.shape
        return (self.origin_xy_m[0] + self.cell_m * np.arange(nx),
                self.origin_xy_m[1] + self.cell_m * np.arange(ny))


@dataclass(frozen=True)
class Degradation:
    """How the survey differs from the world (the world generator's side, hidden from the proposer)."""

    cell_m: float = 3.0
    height_sigma_m: float = 0.25
    age_years: float = 2.0
    small_missing_prob: float = 0.7        # trees, masts, sheds the survey does not show
    new_per_year: float = 0.03             # hazard of a structure being built after the survey
    moved_per_year: float = 0.08           # hazard of a structure standing elsewhere than mapped
    moved_m: tuple[float, float] = (1.0, 4.0)
    ghosts_per_hectare_year: float = 0.01  # demolished since: on the map, gone from the world

    def __post_init__(self) -> None:
        for name, lo, hi in (("cell_m", 0.25, 20.0), ("height_sigma_m", 0.0, 10.0), ("age_years", 0.0, 100.0),
                             ("small_missing_prob", 0.0, 1.0), ("new_per_year", 0.0, 10.0),
                             ("moved_per_year", 0.0, 10.0), ("ghosts_per_hectare_year", 0.0, 10.0)):
            v = getattr(self, name)
            if not (math.isfinite(v) and lo <= v <= hi):
                raise SurveyError(f"prior.{name}: {v} is outside [{lo}, {hi}]")


def world_only(scenario: Scenario) -> Scenario:
    """The scenario without its sites: the terrain with no pads levelled for sites that may be replaced."""
    return dataclasses.replace(scenario, sites=(), expect=None)


def survey_grid(world: WorldConfig, cell_m: float) -> tuple[tuple[float, float], float, tuple[int, int]]:
    """Origin (centre of cell 0, 0), cell size and (ny, nx) of a grid of about `cell_m` covering the map."""
    nx = max(2, int(round(world.size_m[0] / cell_m)))
    ny = max(2, int(round(world.size_m[1] / cell_m)))
    cell = world.size_m[0] / nx  # square cells; y may over- or under-hang by under half a cell
    hx, hy = world.half_extent_m
    return (-hx + 0.5 * cell, -hy + 0.5 * (world.size_m[1] - (ny - 1) * cell)), cell, (ny, nx)


def block_mean_heights(terrain: Terrain, origin, cell_m: float, shape) -> np.ndarray:
    """Mean true height over each survey cell (BLOCK_SAMPLES^2 bilinear samples): what a survey averages."""
    ny, nx = shape
    k = BLOCK_SAMPLES
    sub = (np.arange(k) + 0.5) / k - 0.5
    xs = origin[0] + cell_m * (np.arange(nx)[:, None] + sub[None]).ravel()
    ys = origin[1] + cell_m * (np.arange(ny)[:, None] + sub[None]).ravel()
    X, Y = np.meshgrid(xs, ys)
    z = terrain.heights_at(np.column_stack([X.ravel(), Y.ravel()])).reshape(ny * k, nx * k)
    return z.reshape(ny, k, nx, k).mean(axis=(1, 3))


def degrade_structures(structures, world: WorldConfig, d: Degradation,
                       rng: np.random.Generator) -> tuple[Structure, ...]:
    """The structures as the survey shows them: small ones mostly missing, new ones missing,
    some moved, ghosts added."""
    out = []
    p_new = 1.0 - math.exp(-d.new_per_year * d.age_years)
    p_moved = 1.0 - math.exp(-d.moved_per_year * d.age_years)
    hx, hy = world.half_extent_m
    for s in structures:
        area = (math.pi * s.half_xy_m[0] ** 2 if s.shape == "cylinder" else 4.0 * s.half_xy_m[0] * s.half_xy_m[1])
        missing = d.small_missing_prob if area < SMALL_FOOTPRINT_M2 else p_new
        u_missing, u_moved, dist, angle = rng.uniform(size=4)
        if u_missing < missing:
            continue
        if u_moved < p_moved:
            r = d.moved_m[0] + dist * (d.moved_m[1] - d.moved_m[0])
            a = 2.0 * math.pi * angle
            xy = (float(np.clip(s.center_xy_m[0] + r * math.cos(a), -hx, hx)),
                  float(np.clip(s.center_xy_m[1] + r * math.sin(a), -hy, hy)))
            s = dataclasses.replace(s, center_xy_m=xy)
        out.append(s)
    hectares = world.size_m[0] * world.size_m[1] / 1e4
    for i in range(rng.poisson(d.ghosts_per_hectare_year * hectares * d.age_years)):
        half = tuple(rng.uniform(3.0, 8.0, 2))
        xy = (float(rng.uniform(-hx + half[0], hx - half[0])), float(rng.uniform(-hy + half[1], hy - half[1])))
        out.append(Structure(f"ghost{i}", "box", xy, half, float(rng.uniform(0, math.pi)), 0.0,
                             float(rng.uniform(4.0, 12.0))))
    return tuple(out)


def rasterise_built(structures, origin, cell_m: float, shape) -> np.ndarray:
    """Cells a structure's footprint reaches (within half a cell of the cell centre)."""
    ny, nx = shape
    built = np.zeros(shape, bool)
    for s in structures:
        reach = max(s.half_xy_m) * math.sqrt(2.0) + cell_m
        ix0 = max(0, int((s.center_xy_m[0] - reach - origin[0]) / cell_m))
        ix1 = min(nx, int((s.center_xy_m[0] + reach - origin[0]) / cell_m) + 2)
        iy0 = max(0, int((s.center_xy_m[1] - reach - origin[1]) / cell_m))
        iy1 = min(ny, int((s.center_xy_m[1] + reach - origin[1]) / cell_m) + 2)
        if ix0 >= ix1 or iy0 >= iy1:
            continue
        X, Y = np.meshgrid(origin[0] + cell_m * np.arange(ix0, ix1), origin[1] + cell_m * np.arange(iy0, iy1))
        built[iy0:iy1, ix0:ix1] |= s.footprint_distance_m(np.stack([X, Y], axis=-1)) <= 0.5 * cell_m
    return built


def survey_from_scenario(scenario: Scenario, seed: int, degradation: Degradation = Degradation(),
                         terrain: Terrain | None = None) -> SurveyMap:
    """A survey of the scenario's world, degraded per `degradation`, seeded by `seed` alone."""
    world = world_only(scenario)
    terrain = terrain or build_terrain(world)
    rng = np.random.default_rng([seed, 0x9A1])
    origin, cell, shape = survey_grid(scenario.world, degradation.cell_m)
    heights = block_mean_heights(terrain, origin, cell, shape)
    if degradation.height_sigma_m > 0:
        heights = heights + rng.normal(0.0, degradation.height_sigma_m, shape)
    structures = degrade_structures(build_structures(world, terrain), scenario.world, degradation, rng)
    built = rasterise_built(structures, origin, cell, shape)
    return SurveyMap(heights, built, origin, cell, scenario.world.size_m, degradation.age_years,
                     degradation.height_sigma_m, structures,
                     source=f"a survey of {scenario.source} (seed {seed}, {cell:.2f} m cells, "
                            f"{degradation.height_sigma_m:g} m height noise, {degradation.age_years:g} years old)")


def survey_from_file(path: str | Path, world: WorldConfig, age_years: float, height_sigma_m: float,
                     relief_m: float | None = None) -> SurveyMap:
    """A surface model covering the map: .npy in metres, or a grey .png scaled 0..max -> 0..relief_m.

    Row 0 is the map's north edge (as `world.heightmap`); cells are square, the
    file's shape giving their size. Built cells stand BUILT_HEIGHT_M above the
    local ground (a grey opening over GROUND_WINDOW_M); their height is not ground.
    """
    path = Path(path)
    if path.suffix == ".npy":
        try:
            dsm = np.load(path, allow_pickle=False).astype(float)
        except (OSError, ValueError) as exc:
            raise SurveyError(f"{path}: cannot read as a numpy array ({exc})") from None
    elif path.suffix == ".png":
        if relief_m is None:
            raise SurveyError(f"{path}: a .png prior needs --prior-relief-m (metres of its largest grey level)")
        import cv2

        dsm = cv2.imread(str(path), cv2.IMREAD_ANYDEPTH | cv2.IMREAD_GRAYSCALE)
        if dsm is None:
            raise SurveyError(f"{path}: cannot read image")
        dsm = dsm.astype(float)
        dsm = (dsm - dsm.min()) * (relief_m / dsm.max() if dsm.max() > dsm.min() else 0.0)
    else:
        raise SurveyError(f"{path}: expected a .npy or .png surface model")
    if dsm.ndim != 2 or min(dsm.shape) < 4 or not np.all(np.isfinite(dsm)):
        raise SurveyError(f"{path}: must be a finite 2-D grid of at least 4 x 4")
    for name, v in (("age_years", age_years), ("height_sigma_m", height_sigma_m)):
        if not (math.isfinite(v) and v >= 0):
            raise SurveyError(f"{path}: prior {name} must be a finite number >= 0, got {v}")
    ny, nx = dsm.shape
    cell_x, cell_y = world.size_m[0] / nx, world.size_m[1] / ny
    if abs(cell_x - cell_y) > 0.02 * cell_x:
        raise SurveyError(f"{path}: {nx} x {ny} cells over a {world.size_m[0]:g} x {world.size_m[1]:g} m map "
                          f"are not square ({cell_x:.3f} x {cell_y:.3f} m)")
    dsm = dsm[::-1]  # row 0 north -> iy grows northwards, as the proposer's grid
    window = max(3, int(round(GROUND_WINDOW_M / cell_x)) | 1)
    ground = ndimage.grey_opening(dsm, size=(window, window), mode="nearest")
    built = dsm - ground > BUILT_HEIGHT_M
    heights = np.where(built, ground, dsm)
    hx, hy = world.half_extent_m
    return SurveyMap(heights, built, (-hx + 0.5 * cell_x, -hy + 0.5 * cell_y), float(cell_x), world.size_m,
                     float(age_years), float(height_sigma_m), (),
                     source=f"{path} ({nx} x {ny} cells of {cell_x:.2f} m, {age_years:g} years old)")


def plane_fit_moments(heights_m: np.ndarray, cell_m: float, radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares plane over the square window of half width `radius_m` at every cell,
    from moment filters (separable, so the cost does not grow with the window):
    slope (deg) and the RMS residual to the plane (m). Edge cells see the edge repeated."""
    k = max(1, int(math.ceil(radius_m / cell_m)))
    size = 2 * k + 1
    u = cell_m * np.arange(-k, k + 1)
    mean_u2 = float(np.mean(u ** 2))
    z = np.asarray(heights_m, float)
    mean = ndimage.uniform_filter(z, size, mode="nearest")
    mean_sq = ndimage.uniform_filter(z * z, size, mode="nearest")
    # sum of u * z over the window, separably: the u-weight along one axis, the mean along the other
    zu = ndimage.uniform_filter1d(ndimage.correlate1d(z, u / size, axis=1, mode="nearest"), size, axis=0,
                                  mode="nearest")
    zv = ndimage.uniform_filter1d(ndimage.correlate1d(z, u / size, axis=0, mode="nearest"), size, axis=1,
                                  mode="nearest")
    a, b = zu / mean_u2, zv / mean_u2
    residual = mean_sq - mean * mean - (a * a + b * b) * mean_u2
    return np.degrees(np.arctan(np.hypot(a, b))), np.sqrt(np.maximum(residual, 0.0))
