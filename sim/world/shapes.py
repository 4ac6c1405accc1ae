"""Plan-view shapes of structures: a box (with yaw) or a vertical cylinder's footprint.

The one place their 2-D geometry is computed: the scenario reader checks a
structure's footprint against the map edge and the landing areas with it
(`sim/world/scenario.py`), and `sim.world.geometry.Structure` measures and
draws with it. Pure numpy on plain numbers; imports nothing of `sim`.
"""
from __future__ import annotations

import math

import numpy as np


def local_xy(center_xy_m, yaw_rad: float, xy) -> np.ndarray:
    """Points (..., 2) in the shape's own frame (its x along its length)."""
    d = np.asarray(xy, float)[..., :2] - center_xy_m
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)


def footprint_distance_m(shape: str, center_xy_m, half_xy_m, yaw_rad: float, xy) -> np.ndarray:
    """Signed 2-D distance from points (..., 2) to the footprint (negative inside). Box: `half_xy_m` =
    half length along its own x, half width along its own y; cylinder: (radius, radius)."""
    local = local_xy(center_xy_m, yaw_rad, xy)
    if shape == "cylinder":
        return np.linalg.norm(local, axis=-1) - half_xy_m[0]
    q = np.abs(local) - half_xy_m
    return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)


def footprint_outline_xy(shape: str, center_xy_m, half_xy_m, yaw_rad: float, segments: int = 32) -> np.ndarray:
    """Closed outline (m, 2) of the footprint, for checks, plots and the video overview."""
    if shape == "cylinder":
        a = np.linspace(0.0, 2 * math.pi, segments + 1)
        r = half_xy_m[0]
        return np.column_stack([center_xy_m[0] + r * np.cos(a), center_xy_m[1] + r * np.sin(a)])
    hx, hy = half_xy_m
    local = np.array([(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy), (-hx, -hy)])
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return local @ np.array([[c, s], [-s, c]]) + center_xy_m
