"""A ray against a height field's triangles in exact rational arithmetic: the judge where the
compiled caster and `mj_multiRay` disagree.

The inputs (the ray's origin and direction, the field's float32 heights, size and position)
are taken exactly as the floats they are; every product and quotient after that is a
`Fraction`, so a ray lying on an edge two triangles share is seen to meet both.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import mujoco
import numpy as np


@dataclass(frozen=True)
class ExactHit:
    distance_m: float
    cell: tuple[int, int]          # (row, column)
    triangle: int                  # 0: (c, r), (c+1, r), (c+1, r+1); 1: (c, r), (c+1, r+1), (c, r+1)
    on_edge: bool                  # the hit lies on one of the triangle's edges
    normal: np.ndarray             # unit, up


def _meet(o, d, a, b, c):
    """(t, u, v) of o + t d in triangle abc (edges included), or None (Moller-Trumbore)."""
    e1 = [b[i] - a[i] for i in range(3)]
    e2 = [c[i] - a[i] for i in range(3)]
    p = [d[1] * e2[2] - d[2] * e2[1], d[2] * e2[0] - d[0] * e2[2], d[0] * e2[1] - d[1] * e2[0]]
    det = sum(e1[i] * p[i] for i in range(3))
    if det == 0:
        return None
    s = [o[i] - a[i] for i in range(3)]
    u = sum(s[i] * p[i] for i in range(3)) / det
    q = [s[1] * e1[2] - s[2] * e1[1], s[2] * e1[0] - s[0] * e1[2], s[0] * e1[1] - s[1] * e1[0]]
    v = sum(d[i] * q[i] for i in range(3)) / det
    t = sum(e2[i] * q[i] for i in range(3)) / det
    if u < 0 or v < 0 or u + v > 1 or t < 0:
        return None
    return t, u, v


def exact_hfield_hits(model: mujoco.MjModel, data: mujoco.MjData, geom: int, origin, direction,
                      max_distance_m: float) -> list[ExactHit]:
    """Every triangle of the height field `geom` (unrotated) that origin + t direction meets
    for 0 <= t <= max_distance_m, nearest first. Only the surface: not the base box or walls."""
    if not np.array_equal(data.geom_xmat[geom], np.eye(3).ravel()):
        raise ValueError("exact_hfield_hits takes unrotated height fields only")
    h = model.geom_dataid[geom]
    nrow, ncol, adr = int(model.hfield_nrow[h]), int(model.hfield_ncol[h]), int(model.hfield_adr[h])
    sx, sy, sz = (float(v) for v in model.hfield_size[h][:3])
    heights = model.hfield_data[adr:adr + nrow * ncol].astype(np.float64).reshape(nrow, ncol)
    pos = data.geom_xpos[geom]
    o = [Fraction(float(origin[i])) - Fraction(float(pos[i])) for i in range(3)]
    d = [Fraction(float(x)) for x in direction]
    dx, dy = Fraction(2 * sx) / (ncol - 1), Fraction(2 * sy) / (nrow - 1)

    def vertex(r, c):
        return (dx * c - Fraction(sx), dy * r - Fraction(sy), Fraction(float(heights[r, c])) * Fraction(sz))

    # the cells under the ray's path, one cell around
    cells = set()
    fx, fy = float(dx), float(dy)
    steps = int(max_distance_m / (0.25 * min(fx, fy))) + 2
    for t in np.linspace(0.0, max_distance_m, steps):
        c = math.floor((float(o[0]) + t * float(d[0]) + sx) / fx)
        r = math.floor((float(o[1]) + t * float(d[1]) + sy) / fy)
        for rr in range(r - 1, r + 2):
            for cc in range(c - 1, c + 2):
                if 0 <= rr < nrow - 1 and 0 <= cc < ncol - 1:
                    cells.add((rr, cc))
    hits = []
    for r, c in sorted(cells):
        for k, tri in enumerate(((vertex(r, c), vertex(r, c + 1), vertex(r + 1, c + 1)),
                                 (vertex(r, c), vertex(r + 1, c + 1), vertex(r + 1, c)))):
            meet = _meet(o, d, *tri)
            if meet is None or meet[0] > max_distance_m:
                continue
            t, u, v = meet
            a, b, cv = (np.array([float(x) for x in p]) for p in tri)
            n = np.cross(b - a, cv - a)
            hits.append(ExactHit(float(t), (r, c), k, u == 0 or v == 0 or u + v == 1,
                                 n / np.linalg.norm(n) * np.sign(n[2])))
    return sorted(hits, key=lambda x: x.distance_m)
