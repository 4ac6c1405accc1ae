"""The terrain's look, baked from its height grid when the world is built.

On software GL every per-pixel effect costs every frame, so the relief is
painted into a texture once instead: a hillshade from a fixed sun (north-west,
45 deg up, the cartographers' convention, so the map does not read inverted),
with the slopes exaggerated until the gentlest terrain still shows; a tint by
height (green valleys to pale tops); contour lines (every fifth one darker);
a faint grid for scale; and the level pads at the base and the sites in
gravel grey, so they stand out from the terrain under their marker rings.

Rendering only: the height field the physics and the lidar use is the
terrain's, unchanged (rays do not see textures). A pure function of the
terrain and the scenario, so the world stays byte for byte reproducible.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.world.geometry import Terrain
from sim.world.scenario import Scenario

SUN_AZIMUTH_DEG = 315.0        # compass bearing the sun shines from (north-west)
SUN_ELEVATION_DEG = 45.0
# Texture budget: at most this many texels along the map's longer side, and at
# most this many per height-field cell (the shading is interpolated between the
# cells' nodes; only the lines gain from finer texels, and 12 cm lines not below 1/8).
MAX_TEXELS_PER_SIDE = 1280
MAX_TEXELS_PER_CELL = 8
# Hillshade exaggeration: slopes scaled so that the steeper tenth of the terrain
# reaches about this gradient (25 deg), within 1..5 times the true one (more turns
# the blends around levelled pads into dark rings).
SHADE_TARGET_GRADIENT = 0.45
CONTOURS_PER_RELIEF = 12       # about this many contour intervals over the relief
GRID_LINES_PER_MAP = 12        # about this many grid lines over the map's longer side
LINE_WIDTH_M = 0.12            # contour and grid lines, at least one texel

# Hypsometric tint: (height fraction of the relief, RGB).
_TINT = ((0.0, (0.36, 0.50, 0.27)), (0.45, (0.50, 0.60, 0.32)), (0.75, (0.64, 0.62, 0.41)),
         (0.9, (0.70, 0.60, 0.45)), (1.0, (0.84, 0.81, 0.74)))
_PAD_RGB = (0.72, 0.70, 0.64)


@dataclass(frozen=True)
class TerrainTexture:
    """RGB texels over the whole map, `texels_per_cell` per height-field cell along x and y.

    `rgb[j, i]` is the texel centred at x = x0 + (i + 0.5) * texel_m,
    y = y0 + (j + 0.5) * texel_m (row 0 is the south edge, as in the height grid).
    """

    rgb: np.ndarray
    texels_per_cell: int
    texel_m: float
    contour_interval_m: float
    grid_m: float

    def tile(self, ix0: int, ix1: int, iy0: int, iy1: int) -> np.ndarray:
        """The texels over height-field cells [ix0, ix1) x [iy0, iy1), as a MuJoCo 2-D
        texture maps them onto a height-field geom: row 0 at the north (+y) edge."""
        k = self.texels_per_cell
        return np.ascontiguousarray(self.rgb[iy0 * k:iy1 * k, ix0 * k:ix1 * k][::-1])


def nice_step(span: float, count: int) -> float:
    """The smallest of 1, 2, 2.5, 5 x 10^n that divides `span` into at most `count` steps."""
    raw = max(span, 1e-6) / count
    base = 10.0 ** math.floor(math.log10(raw))
    return next(m * base for m in (1.0, 2.0, 2.5, 5.0, 10.0) if m * base >= raw - 1e-12)


def bake_terrain_texture(terrain: Terrain, scenario: Scenario) -> TerrainTexture:
    z = terrain.heights_m
    ny, nx = z.shape
    res = terrain.resolution_m
    k = max(1, min(MAX_TEXELS_PER_CELL, MAX_TEXELS_PER_SIDE // max(nx - 1, ny - 1, 1)))
    texel_m = res / k
    # Texel centres in grid-index units, for interpolating per-node fields.
    u = (np.arange(k * (nx - 1)) + 0.5) / k
    v = (np.arange(k * (ny - 1)) + 0.5) / k
    iu, iv = np.minimum(u.astype(int), nx - 2), np.minimum(v.astype(int), ny - 2)
    wu, wv = (u - iu)[None, :], (v - iv)[:, None]

    def at_texels(field: np.ndarray) -> np.ndarray:
        """Bilinear, as the height field's surface is, one axis at a time."""
        rows = field[iv] * (1.0 - wv) + field[iv + 1] * wv
        return rows[:, iu] * (1.0 - wu) + rows[:, iu + 1] * wu

    dz_dy, dz_dx = np.gradient(z, res)
    gradient = np.hypot(dz_dx, dz_dy)
    sloped = gradient[gradient > 1e-4]
    exaggeration = 1.0 if sloped.size == 0 else float(
        np.clip(SHADE_TARGET_GRADIENT / max(np.percentile(sloped, 90), 1e-6), 1.0, 5.0))

    az, el = math.radians(SUN_AZIMUTH_DEG), math.radians(SUN_ELEVATION_DEG)
    sun = np.array([math.cos(el) * math.sin(az), math.cos(el) * math.cos(az), math.sin(el)])
    nx_, ny_ = -exaggeration * dz_dx, -exaggeration * dz_dy
    shade = (nx_ * sun[0] + ny_ * sun[1] + sun[2]) / np.sqrt(1.0 + nx_ ** 2 + ny_ ** 2)
    # 1 on level ground, brighter facing the sun, darker away from it; per texel, the
    # product of this and the contour lines scales the colour.
    light = np.clip(at_texels((shade / sun[2]).astype(np.float32)), 0.25, 1.45)

    heights = at_texels(z.astype(np.float32))
    relief = float(z.max() - z.min())
    stops = np.array([s for s, _ in _TINT])
    levels = np.linspace(0.0, 1.0, 256)
    tint = np.stack([np.interp(levels, stops, [c[i] for _, c in _TINT]) for i in range(3)], axis=-1)
    t = (heights - float(z.min())) * (255.0 / relief) if relief > 0 else np.zeros_like(heights)
    rgb = tint.astype(np.float32)[np.clip(t + 0.5, 0, 255).astype(np.uint8)]

    width_texels = max(1.0, LINE_WIDTH_M / texel_m)
    interval = nice_step(relief, CONTOURS_PER_RELIEF)
    if relief > 0:
        g = at_texels(gradient.astype(np.float32))
        level = heights / np.float32(interval)
        index = np.round(level)
        # Distance to the nearest contour in texels; none on level ground, where it is undefined.
        d = np.abs(level - index) * np.float32(interval / texel_m) / np.maximum(g, 1e-9)
        major = np.mod(index, 5) == 0
        alpha = np.clip(np.where(major, 0.8 * width_texels, 0.5 * width_texels) + 0.5 - d, 0.0, 1.0)
        alpha *= np.clip((g - 0.005) * 100.0, 0.0, 1.0)
        light *= 1.0 - np.where(major, np.float32(0.36), np.float32(0.18)) * alpha

    x0, y0 = terrain.origin_xy_m
    xs, ys = x0 + u * res, y0 + v * res
    grid_m = nice_step(max(xs[-1] - xs[0], ys[-1] - ys[0]), GRID_LINES_PER_MAP)

    def grid_alpha(coord: np.ndarray) -> np.ndarray:
        off = np.abs(coord / grid_m - np.round(coord / grid_m)) * grid_m / texel_m
        return np.clip(0.5 * width_texels + 0.5 - off, 0.0, 1.0).astype(np.float32)

    # Lighten towards white along the grid lines: only the few rows and columns they cross.
    for axis, alpha in ((1, grid_alpha(xs)), (0, grid_alpha(ys))):
        on = np.flatnonzero(alpha)
        part = rgb[:, on] if axis == 1 else rgb[on]
        a = (0.12 * alpha[on])[None, :, None] if axis == 1 else (0.12 * alpha[on])[:, None, None]
        part += a * (1.0 - part)
        if axis == 1:
            rgb[:, on] = part
        else:
            rgb[on] = part

    r = scenario.world.pad_radius_m
    pad_rgb = np.array(_PAD_RGB, np.float32)
    for px, py in [scenario.base_xy] + [s.xy for s in scenario.sites]:
        cols = np.flatnonzero(np.abs(xs - px) <= r + texel_m)
        rows = np.flatnonzero(np.abs(ys - py) <= r + texel_m)
        if not cols.size or not rows.size:
            continue
        box = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
        d = np.hypot(xs[box[1]][None, :] - px, ys[box[0]][:, None] - py)
        a = (0.85 * np.clip((r - d) / texel_m + 0.5, 0.0, 1.0)).astype(np.float32)[..., None]
        rgb[box] += a * (pad_rgb - rgb[box])

    rgb *= (255.0 * light)[..., None]
    out = np.clip(rgb + 0.5, 0, 255).astype(np.uint8)
    return TerrainTexture(out, k, texel_m, interval, grid_m)
