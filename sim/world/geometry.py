"""Map geometry: terrain heights, the structures standing on them, an indoor world's ceiling.

Two maps are made of it, and each has its own name:

- the world geometry (`build_world_geometry`, `World.geometry`): exactly what
  the world builder composes and MuJoCo simulates;
- the prior map (`build_prior_map`): what the vehicle and the planner know
  beforehand; flight routes and the rover's drives are planned on it. It holds
  the structures with `in_prior` (the world holds those with `in_world`), so a
  prior map may lack a new structure or still show a torn-down one
  (CONTRACTS.md section 11); when every structure is on both it is the world
  geometry itself.

The site proposer's coarse, outdated survey is another thing again
(`sim/sites/survey.py`). Everything here is a pure function of the scenario
and its seed.

- `Terrain`: a height grid, with level pads at the base and the sites where
  the ground is not already level there (overlapping pads levelled together).
- `Structure`: a box (buildings, walls, with yaw) or a vertical cylinder
  (trees, masts, silos) from its lowest ground point to its top, with its
  signed distance for clearance checks (footprints: `sim/world/shapes.py`).
- `MapGeometry`: terrain + structures + the ceiling, with distances to the
  solids; `flight_space` and `ground_grid` rasterise a map for
  `planner.paths` (flight in 3D) and `planner.ground` (the rover in 2D).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planner.ground import GroundGrid, steep_cells
from planner.paths import FlightSpace
from sim.world.scenario import Scenario, StructureConfig, WorldConfig, read_heightmap
from sim.world.shapes import footprint_distance_m, footprint_outline_xy

# A pad is levelled when the terrain under it varies by more than this.
PAD_LEVEL_TOLERANCE_M = 1e-3
# Thickness of the indoor ceiling slab (collides and reflects lidar beams).
CEILING_THICKNESS_M = 0.2
# Above the highest thing to fly over, the flight space ends this much higher.
SKY_MARGIN_M = 4.0


@dataclass(frozen=True)
class Terrain:
    """Height grid z[iy, ix] at x = x0 + ix * res, y = y0 + iy * res."""

    heights_m: np.ndarray
    origin_xy_m: tuple[float, float]
    resolution_m: float

    def heights_at(self, xy: np.ndarray) -> np.ndarray:
        """Bilinear heights at points (k, 2) (the grid is what the world's height field holds)."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        if self._all_zero:
            # Flat ground (every generated instance): the interpolation's result without its arithmetic,
            # NaN where a coordinate is NaN as the weights make it, 0.0 everywhere else.
            return np.where(np.isnan(xy).any(axis=1), np.nan, 0.0)
        ny, nx = self.heights_m.shape
        f = (xy - self.origin_xy_m) / self.resolution_m
        i = np.clip(np.floor(f).astype(int), 0, [nx - 2, ny - 2])
        a = np.clip(f - i, 0.0, 1.0)
        h = self.heights_m
        ix, iy, ax, ay = i[:, 0], i[:, 1], a[:, 0], a[:, 1]
        return ((1 - ay) * ((1 - ax) * h[iy, ix] + ax * h[iy, ix + 1])
                + ay * ((1 - ax) * h[iy + 1, ix] + ax * h[iy + 1, ix + 1]))

    def height_at(self, xy) -> float:
        return float(self.heights_at(np.asarray(xy[:2], float))[0])

    @functools.cached_property
    def _all_zero(self) -> bool:
        return not np.any(self.heights_m)

    def grid_xy_m(self) -> tuple[np.ndarray, np.ndarray]:
        ny, nx = self.heights_m.shape
        x0, y0 = self.origin_xy_m
        return x0 + self.resolution_m * np.arange(nx), y0 + self.resolution_m * np.arange(ny)

    def resampled(self, cell_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cell-centre coordinates X, Y and heights (ny, nx) on a `cell_m` grid over the same map."""
        xs, ys = self.grid_xy_m()
        X, Y = np.meshgrid(np.arange(xs[0], xs[-1] + 1e-9, cell_m), np.arange(ys[0], ys[-1] + 1e-9, cell_m))
        return X, Y, self.heights_at(np.column_stack([X.ravel(), Y.ravel()])).reshape(X.shape)


def build_terrain(scenario: Scenario) -> Terrain:
    w = scenario.world
    hx, hy = w.half_extent_m
    nx = int(round(w.size_m[0] / w.resolution_m)) + 1
    ny = int(round(w.size_m[1] / w.resolution_m)) + 1
    xs = np.linspace(-hx, hx, nx)
    ys = np.linspace(-hy, hy, ny)
    X, Y = np.meshgrid(xs, ys)
    if w.terrain == "flat":
        z = np.zeros_like(X)
    elif w.terrain == "hills":
        z = _hills(X, Y, w.relief_m, w.hill_wavelength_m, np.random.default_rng([scenario.seed, 0x7E44]))
    else:
        z = _heightmap(w.heightmap, X, Y, w, scenario.source)
    res = (xs[1] - xs[0]) if nx > 1 else w.resolution_m
    raw = Terrain(z, (float(xs[0]), float(ys[0])), float(res))
    z = _level_pads(raw, X, Y, [scenario.base_xy] + [s.xy for s in scenario.sites], w)
    z -= z.min()
    return Terrain(np.ascontiguousarray(z), (float(xs[0]), float(ys[0])), float(res))


def _level_pads(raw: Terrain, X, Y, pads_xy, w: WorldConfig) -> np.ndarray:
    """Level the ground under each pad that is not level already, blending
    smoothly into the terrain; pads whose blends overlap are one cluster levelled
    to one height, so two close sites on a hill share a terrace."""
    reach = w.pad_radius_m + w.pad_blend_m
    needs = []
    for xy in pads_xy:
        under = np.hypot(X - xy[0], Y - xy[1]) <= w.pad_radius_m + raw.resolution_m
        needs.append(bool(np.ptp(raw.heights_m[under]) > PAD_LEVEL_TOLERANCE_M) if under.any() else False)
    # Union-find over overlapping pads that need levelling (or touch one that does).
    parent = list(range(len(pads_xy)))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i in range(len(pads_xy)):
        for j in range(i + 1, len(pads_xy)):
            if (needs[i] or needs[j]) and math.dist(pads_xy[i], pads_xy[j]) < 2.0 * reach:
                parent[root(i)] = root(j)
    clusters: dict[int, list[int]] = {}
    for i in range(len(pads_xy)):
        clusters.setdefault(root(i), []).append(i)
    z = raw.heights_m.copy()
    for members in clusters.values():
        if not any(needs[i] for i in members):
            continue
        level_z = float(np.mean([raw.height_at(pads_xy[i]) for i in members]))
        weight = np.zeros_like(X)
        for i in members:
            d = np.hypot(X - pads_xy[i][0], Y - pads_xy[i][1])
            # smoothstep from the pad (weight 1) to the untouched terrain (weight 0)
            s = np.clip((d - w.pad_radius_m) / w.pad_blend_m, 0.0, 1.0)
            np.maximum(weight, 1.0 - s * s * (3.0 - 2.0 * s), out=weight)
        z = weight * level_z + (1.0 - weight) * z
    return z


def _hills(X, Y, relief_m, wavelength_m, rng) -> np.ndarray:
    """A sum of seeded Gaussian bumps of about `wavelength_m` size, scaled to
    `relief_m` peak to peak."""
    area = (X.max() - X.min() + wavelength_m) * (Y.max() - Y.min() + wavelength_m)
    n = max(3, int(2.0 * area / wavelength_m ** 2))
    cx = rng.uniform(X.min() - wavelength_m / 2, X.max() + wavelength_m / 2, n)
    cy = rng.uniform(Y.min() - wavelength_m / 2, Y.max() + wavelength_m / 2, n)
    sigma = rng.uniform(0.25, 0.5, n) * wavelength_m
    amp = rng.uniform(-1.0, 1.0, n)
    z = np.zeros_like(X)
    for i in range(n):
        z += amp[i] * np.exp(-((X - cx[i]) ** 2 + (Y - cy[i]) ** 2) / (2 * sigma[i] ** 2))
    span = z.max() - z.min()
    return (z - z.min()) * (relief_m / span) if span > 0 else z


def _heightmap(path: Path, X, Y, w: WorldConfig, source: str) -> np.ndarray:
    """A grey image or .npy array stretched over the map; 0..max -> 0..relief_m."""
    grid = read_heightmap(path, source)  # checked as the scenario was read; read again, it may have changed
    grid = grid - grid.min()
    if grid.max() > 0:
        grid *= w.relief_m / grid.max()
    from scipy.ndimage import map_coordinates

    hx, hy = w.half_extent_m
    # row 0 of the image is the map's north (+y) edge
    rows = (hy - Y) / (2 * hy) * (grid.shape[0] - 1)
    cols = (X + hx) / (2 * hx) * (grid.shape[1] - 1)
    return map_coordinates(grid, [rows, cols], order=1, mode="nearest")


# --------------------------------------------------------------------------
# Structures
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class Structure:
    """A box or vertical cylinder standing on the terrain: from the lowest ground
    point under its footprint (so no gap opens on a slope) to `top_z_m`.

    Box: `half_xy_m` = half length along its own x, half width along its own y,
    rotated by `yaw_rad`. Cylinder: `half_xy_m` = (radius, radius).
    """

    name: str
    shape: str
    center_xy_m: tuple[float, float]
    half_xy_m: tuple[float, float]
    yaw_rad: float
    bottom_z_m: float
    top_z_m: float

    @property
    def center_m(self) -> np.ndarray:
        return np.array([*self.center_xy_m, 0.5 * (self.bottom_z_m + self.top_z_m)])

    @property
    def half_height_m(self) -> float:
        return 0.5 * (self.top_z_m - self.bottom_z_m)

    def footprint_distance_m(self, xy) -> np.ndarray:
        """Signed 2-D distance from points (..., 2) to the footprint (negative inside)."""
        return footprint_distance_m(self.shape, self.center_xy_m, self.half_xy_m, self.yaw_rad, xy)

    def signed_distance_m(self, points) -> np.ndarray:
        """Signed 3-D distance from points (..., 3) to the solid (negative inside)."""
        p = np.asarray(points, float)
        horizontal = self.footprint_distance_m(p)
        vertical = np.abs(p[..., 2] - self.center_m[2]) - self.half_height_m
        outside = np.hypot(np.maximum(horizontal, 0.0), np.maximum(vertical, 0.0))
        return outside + np.minimum(np.maximum(horizontal, vertical), 0.0)

    def footprint_outline_xy(self, segments: int = 32) -> np.ndarray:
        """Closed outline (m, 2) of the footprint, for plots and the video overview."""
        return footprint_outline_xy(self.shape, self.center_xy_m, self.half_xy_m, self.yaw_rad, segments)


STRUCTURE_MAPS = ("world", "prior")


def build_structures(scenario: Scenario, terrain: Terrain, on: str = "world") -> tuple[Structure, ...]:
    """The structures standing in the world (`on="world"`: `in_world`) or drawn on the prior map
    (`on="prior"`: `in_prior`), in the scenario's order."""
    if on not in STRUCTURE_MAPS:
        raise ValueError(f"on: one of {STRUCTURE_MAPS}, got {on!r}")
    keep = (lambda cfg: cfg.in_world) if on == "world" else (lambda cfg: cfg.in_prior)
    return tuple(_structure(cfg, terrain) for cfg in scenario.structures if keep(cfg))


def _structure(cfg: StructureConfig, terrain: Terrain) -> Structure:
    if cfg.shape == "box":
        half = (0.5 * cfg.size_m[0], 0.5 * cfg.size_m[1])
        height = cfg.size_m[2]
    else:
        half = (cfg.radius_m, cfg.radius_m)
        height = cfg.height_m
    probe = Structure(cfg.name, cfg.shape, cfg.xy, half, math.radians(cfg.yaw_deg), 0.0, height)
    outline = probe.footprint_outline_xy()
    xs, ys = terrain.grid_xy_m()
    X, Y = np.meshgrid(xs, ys)
    under = probe.footprint_distance_m(np.stack([X, Y], axis=-1)) <= terrain.resolution_m
    ground = np.concatenate([terrain.heights_m[under], terrain.heights_at(outline)])
    bottom = float(ground.min())
    return Structure(cfg.name, cfg.shape, cfg.xy, half, probe.yaw_rad, bottom, bottom + height)


# --------------------------------------------------------------------------
# A map's geometry: the world's, and the prior map
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class MapGeometry:
    """Terrain, structures and ceiling of one map (the world geometry or the prior map)."""

    terrain: Terrain
    structures: tuple[Structure, ...]
    ceiling_m: float | None

    @functools.cached_property
    def _solids(self) -> dict[str, np.ndarray]:
        """Every structure's parameters as arrays, for distances to all of them at once."""
        s = self.structures
        return {
            "centre_xy": np.array([x.center_xy_m for x in s], float).reshape(-1, 2),
            "half_xy": np.array([x.half_xy_m for x in s], float).reshape(-1, 2),
            "cos": np.cos([x.yaw_rad for x in s]), "sin": np.sin([x.yaw_rad for x in s]),
            "centre_z": np.array([x.center_m[2] for x in s], float),
            "half_z": np.array([x.half_height_m for x in s], float),
            "cylinder": np.array([x.shape == "cylinder" for x in s], bool),
        }

    def structure_distances_m(self, points) -> np.ndarray:
        """Signed distance (k, n_structures) from points (k, 3) to each structure (negative inside)."""
        p = np.asarray(points, float).reshape(-1, 3)
        a = self._solids
        d = p[:, None, :2] - a["centre_xy"][None]
        local = np.stack([a["cos"] * d[..., 0] + a["sin"] * d[..., 1],
                          -a["sin"] * d[..., 0] + a["cos"] * d[..., 1]], axis=-1)
        q = np.abs(local) - a["half_xy"]
        box = np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)
        horizontal = np.where(a["cylinder"], np.linalg.norm(local, axis=-1) - a["half_xy"][:, 0], box)
        vertical = np.abs(p[:, 2:3] - a["centre_z"]) - a["half_z"]
        outside = np.hypot(np.maximum(horizontal, 0.0), np.maximum(vertical, 0.0))
        return outside + np.minimum(np.maximum(horizontal, vertical), 0.0)

    def structure_clearance_m(self, points) -> np.ndarray:
        """Distance (m) from points (k, 3) to the nearest structure or the ceiling (inf without either)."""
        p = np.asarray(points, float).reshape(-1, 3)
        d = np.full(len(p), np.inf)
        if self.structures:
            d = self.structure_distances_m(p).min(axis=1)
        if self.ceiling_m is not None:
            np.minimum(d, self.ceiling_m - p[:, 2], out=d)
        return d


def build_world_geometry(scenario: Scenario, terrain: Terrain | None = None) -> MapGeometry:
    """The world geometry: exactly what the world builder composes and MuJoCo simulates."""
    terrain = terrain or build_terrain(scenario)
    return MapGeometry(terrain, build_structures(scenario, terrain), scenario.world.ceiling_m)


def prior_map_is_world(scenario: Scenario) -> bool:
    """Every structure is both in the world and on the prior map: the prior map is exact."""
    return all(cfg.in_prior and cfg.in_world for cfg in scenario.structures)


def build_prior_map(scenario: Scenario, world_geometry: MapGeometry | None = None) -> MapGeometry:
    """The prior map the vehicle and the planner start from (routes, the rover's drives): the world's
    terrain and ceiling with the structures that have `in_prior` (CONTRACTS.md section 11). When the
    prior is exact it is the world geometry itself (`world_geometry` when given, else built), so such
    a scenario plans exactly as before the keys existed."""
    if prior_map_is_world(scenario):
        return world_geometry or build_world_geometry(scenario)
    terrain = world_geometry.terrain if world_geometry is not None else build_terrain(scenario)
    return MapGeometry(terrain, build_structures(scenario, terrain, on="prior"), scenario.world.ceiling_m)


def flight_space(geometry: MapGeometry, cell_m: float, floor_height_m: float, inflation_m: float,
                 max_altitude_m: float | None = None) -> FlightSpace:
    """A map on a voxel grid over the whole map (the planner's flight space): terrain and structures
    occupied, the cruise floor `floor_height_m` above the terrain, the top at the
    ceiling (less the inflation) or above the tallest structure, and never above `max_altitude_m`
    (`mission.max_altitude_m`, the airspace's top: a structure reaching past it is flown around)."""
    X, Y, ground = geometry.terrain.resampled(cell_m)
    floor = ground + floor_height_m
    if geometry.ceiling_m is not None:
        top = geometry.ceiling_m - inflation_m
        if max_altitude_m is not None:
            top = min(top, max_altitude_m)
        z_max = geometry.ceiling_m
    else:
        tallest = max((s.top_z_m for s in geometry.structures), default=0.0)
        top = max(float(floor.max()), tallest + inflation_m) + SKY_MARGIN_M
        if max_altitude_m is not None:
            top = min(top, max_altitude_m)
        z_max = top + inflation_m
    z = np.arange(0.0, z_max + cell_m, cell_m)
    occupied = z[:, None, None] < ground[None]
    points = np.stack(np.broadcast_arrays(X[None], Y[None], z[:, None, None]), axis=-1)
    # A cell is occupied when the solid comes within half a cell of its centre, so a
    # wall thinner than a cell still closes the cells it passes through.
    reach = 0.5 * cell_m
    for s in geometry.structures:
        near = s.footprint_distance_m(np.stack([X, Y], axis=-1)) <= reach
        if not near.any():
            continue
        iy, ix = np.nonzero(near)
        occupied[:, iy, ix] |= s.signed_distance_m(points[:, iy, ix]) <= reach
    return FlightSpace(occupied=occupied, origin_m=(float(X[0, 0]), float(Y[0, 0]), 0.0), cell_m=float(cell_m),
                       floor_m=floor, top_m=float(top), inflation_m=float(inflation_m))


def ground_grid(geometry: MapGeometry, cell_m: float, max_slope_deg: float) -> GroundGrid:
    """A map as the rover sees it (its 2-D grid): structures (cells within half a cell of a footprint, so a thin
    wall closes its cells), terrain too steep to climb, and the map's border.

    The outermost ring of cells is blocked: past the edge there is no terrain to stand on (the height field
    ends there), and the path planner's clearance counts only blocked cells, so without the ring a rover
    could wait or drive with its wheels over the edge and fall off the world. Blocking the ring keeps
    its centre its radius plus `rover.clearance_m` inside the ring's inner edge: fully on the map."""
    X, Y, heights = geometry.terrain.resampled(cell_m)
    blocked = steep_cells(heights, cell_m, max_slope_deg)
    blocked[0, :] = blocked[-1, :] = blocked[:, 0] = blocked[:, -1] = True
    xy = np.stack([X, Y], axis=-1)
    for s in geometry.structures:
        blocked |= s.footprint_distance_m(xy) <= 0.5 * cell_m
    return GroundGrid(blocked, heights, (float(X[0, 0]), float(Y[0, 0])), float(cell_m))


def blocked_pads(grid: GroundGrid, centres_xy, radius_m: float) -> GroundGrid:
    """The grid with these landing pads blocked (sites the vehicle sensed bad)."""
    ny, nx = grid.blocked.shape
    xs = grid.origin_xy_m[0] + grid.cell_m * np.arange(nx)
    ys = grid.origin_xy_m[1] + grid.cell_m * np.arange(ny)
    blocked = grid.blocked.copy()
    for c in centres_xy:
        # Only the cells of the pad's bounding square (a cell beyond it on every side) can be within the
        # radius: the same distances, computed there alone.
        ix = np.searchsorted(xs, [c[0] - radius_m, c[0] + radius_m])
        iy = np.searchsorted(ys, [c[1] - radius_m, c[1] + radius_m])
        cols = slice(max(int(ix[0]) - 1, 0), min(int(ix[1]) + 1, nx))
        rows = slice(max(int(iy[0]) - 1, 0), min(int(iy[1]) + 1, ny))
        X, Y = np.meshgrid(xs[cols], ys[rows])
        blocked[rows, cols] |= np.hypot(X - c[0], Y - c[1]) <= radius_m
    return GroundGrid(blocked, grid.heights_m, grid.origin_xy_m, grid.cell_m)
