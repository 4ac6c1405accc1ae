"""Compiled ray casting of a model's geoms, with `mj_multiRay`'s results (MuJoCo 4.2), and
the exact ones where MuJoCo's height-field rays are wrong.

Why not MuJoCo for the terrain: MuJoCo's ray against a height field
(`mj_rayHfield`, engine_ray.c) tests every triangle in the bounding rectangle
of the ray's segment through the field's top box and has no early exit at
the first hit. When the sensor is inside the top box (hills higher than the
vehicle) that segment runs to the far edge of the tile, so one grazing beam
tests thousands of triangles. Here the ray's xy projection is marched cell
by cell in order along the ray (2-D DDA, over the same rectangle of cells),
skipping cells and 8 x 8 blocks of cells whose height range the ray passes
over or under, and the march stops as soon as no later cell can give a
closer hit. Each cell's two triangles are MuJoCo's own triangulation and
winding, with the distance and normal in `ray_triangle`'s floating-point
operations, and the field's base box (size[3] under the surface) and the side
walls of its top box under the edge profile are handled as `mj_rayHfield`
does; the normal is the triangle's (up), the box face's or the wall's.

The other geom types (plane, sphere, capsule, ellipsoid, cylinder, box, mesh
through its bounding volume hierarchy) are ports of engine_ray.c as well, so
all rays of a scan are cast in one compiled call. The geom poses are read
from `MjData` at every call, as `mj_multiRay` does, so geoms on moving bodies
are cast right too. Which geoms are seen follows `mj_multiRay`: geom group,
transparent colour or material, and its cutoff elimination (a geom farther
than the cutoff plus its bounding radius is out, a plane never); the result
per ray is the nearest hit, the lowest geom id on an exact tie. A model with a
visible geom of another type (SDF) is not supported: `RayCaster.supported` is
False and the caller keeps `mj_multiRay`.

Differences from `mj_multiRay`, by design: a hit farther than `cutoff` is
reported as a miss (`mj_multiRay` may report it; the lidar discards it), and
a few sums are formed in another order, so distances and normals agree to
rounding (measured <= 1e-13 m, most bit for bit), and on a tie between two
geoms (a ray from inside a wall leaving through its face on the floor) the
other geom may be named. Two are corrections, where MuJoCo 4.1 and 4.2 miss a
height field's surface that a ray truly meets (docs/perception.md, "The caster
and MuJoCo"): a height-field triangle is tested watertight (the signs of its
edge functions, so a ray on an edge two triangles share is taken by one of
them, never rounded out of both), and the ray's segment through the field's
top box comes from the box's slabs (a ray through the box's vertical edge
keeps the cells beyond it). Checked against MuJoCo 4.2, and where they differ
against the exact intersection in rational arithmetic, in
tests/unit/perception/test_lidar_raycast.py.

The hot functions are compiled with `_nrt=False`: they allocate nothing, and
without it numba counts references to their array arguments on every call
(atomic operations, a large share of a ray's time).
"""
from __future__ import annotations

import math

import mujoco
import numpy as np
from numba import carray, cfunc, njit, types

from perception.native import voidptr

MINVAL = 1e-15          # mjMINVAL
MAX_TREE_DEPTH = 50     # mjMAXTREEDEPTH
NGROUP = 6              # mjNGROUP
# Slack of the march and of the culling, far above the rounding of a hit's position.
SLACK_M = 1e-9
# Cells per side of the blocks whose height range lets the march skip them whole.
BLOCK = 8

PLANE = int(mujoco.mjtGeom.mjGEOM_PLANE)
HFIELD = int(mujoco.mjtGeom.mjGEOM_HFIELD)
SPHERE = int(mujoco.mjtGeom.mjGEOM_SPHERE)
CAPSULE = int(mujoco.mjtGeom.mjGEOM_CAPSULE)
ELLIPSOID = int(mujoco.mjtGeom.mjGEOM_ELLIPSOID)
CYLINDER = int(mujoco.mjtGeom.mjGEOM_CYLINDER)
BOX = int(mujoco.mjtGeom.mjGEOM_BOX)
MESH = int(mujoco.mjtGeom.mjGEOM_MESH)
SUPPORTED_TYPES = (PLANE, HFIELD, SPHERE, CAPSULE, ELLIPSOID, CYLINDER, BOX, MESH)

# Kinds of the units the culling works on: one height field, one plane, or the other geoms of a body.
_ITEM_HFIELD, _ITEM_PLANE, _ITEM_GROUP = 0, 1, 2


# --------------------------------------------------------------------------
# Ports of engine_ray.c (MuJoCo 4.1); frames and formulas as there
# --------------------------------------------------------------------------


@njit(cache=True, error_model="numpy", inline="always")
def _normalize(x, y, z):
    """mju_normalize3."""
    n = math.sqrt(x * x + y * y + z * z)
    if n < MINVAL:
        return 1.0, 0.0, 0.0
    inv = 1.0 / n
    return x * inv, y * inv, z * inv


@njit(cache=True, error_model="numpy", inline="always")
def _local(mat, x, y, z):
    """mat' * (x, y, z) (ray_map's rotation)."""
    return (mat[0] * x + mat[3] * y + mat[6] * z,
            mat[1] * x + mat[4] * y + mat[7] * z,
            mat[2] * x + mat[5] * y + mat[8] * z)


@njit(cache=True, error_model="numpy", inline="always")
def _world(mat, x, y, z):
    """mat * (x, y, z) (mju_mulMatVec3)."""
    return (mat[0] * x + mat[1] * y + mat[2] * z,
            mat[3] * x + mat[4] * y + mat[5] * z,
            mat[6] * x + mat[7] * y + mat[8] * z)


@njit(cache=True, error_model="numpy", inline="always")
def _quad(a, b, c):
    """ray_quad: (smallest non-negative root or -1, root 0, root 1) of a x^2 + 2 b x + c."""
    det = b * b - a * c
    if det < 0 or a < MINVAL:
        return -1.0, -1.0, -1.0
    det = math.sqrt(det)
    x0 = (-b - det) / a
    x1 = (-b + det) / a
    if x0 >= 0:
        return x0, x0, x1
    if x1 >= 0:
        return x1, x0, x1
    return -1.0, x0, x1


@njit(cache=True, error_model="numpy", inline="always")
def _sphere_dist(d0, d1, d2, v0, v1, v2, dist_sqr):
    """ray_sphere's distance; (d0, d1, d2) = pnt - centre."""
    a = v0 * v0 + v1 * v1 + v2 * v2
    b = v0 * d0 + v1 * d1 + v2 * d2
    c = d0 * d0 + d1 * d1 + d2 * d2 - dist_sqr
    return _quad(a, b, c)[0]


@njit(cache=True, error_model="numpy", inline="always")
def _basis(l0, l1, l2):
    """The basis (b0, b1) of the plane normal to the local ray, as ray_triangle's callers build it."""
    b00, b01, b02 = 1.0, 1.0, 1.0
    if abs(l0) >= abs(l1) and abs(l0) >= abs(l2):
        b00 = 0.0
    elif abs(l1) >= abs(l2):
        b01 = 0.0
    else:
        b02 = 0.0
    s = -(l0 * b00 + l1 * b01 + l2 * b02) / (l0 * l0 + l1 * l1 + l2 * l2)
    b10, b11, b12 = _normalize(b00 + s * l0, b01 + s * l1, b02 + s * l2)
    b00, b01, b02 = _normalize(b11 * l2 - b12 * l1, b12 * l0 - b10 * l2, b10 * l1 - b11 * l0)
    return b00, b01, b02, b10, b11, b12


@njit(cache=True, error_model="numpy", inline="always")
def _plane_hit(v00, v01, v02, v10, v11, v12, v20, v21, v22, p0, p1, p2, l0, l1, l2):
    """The ray's distance to the plane of a triangle it was found inside, as ray_triangle forms it, and
    the normal (v0 - v2) x (v1 - v2), not normalised; -1 when the plane is edge-on or behind."""
    e00, e01, e02 = v00 - v20, v01 - v21, v02 - v22
    e10, e11, e12 = v10 - v20, v11 - v21, v12 - v22
    n0 = e01 * e12 - e02 * e11
    n1 = e02 * e10 - e00 * e12
    n2 = e00 * e11 - e01 * e10
    denom = l0 * n0 + l1 * n1 + l2 * n2
    if abs(denom) < MINVAL:
        return -1.0, 0.0, 0.0, 0.0
    num = -((p0 - v20) * n0 + (p1 - v21) * n1 + (p2 - v22) * n2)
    if num != 0 and (num < 0) != (denom < 0):
        return -1.0, 0.0, 0.0, 0.0  # behind the ray's point
    return num / denom, n0, n1, n2


@njit(cache=True, error_model="numpy", inline="always")
def _triangle(v00, v01, v02, v10, v11, v12, v20, v21, v22, p0, p1, p2, l0, l1, l2,
              b00, b01, b02, b10, b11, b12):
    """ray_triangle: (distance or -1, normal (v0 - v2) x (v1 - v2) NOT normalised: the caller
    normalises the nearest one, as MuJoCo normalises each). A division is done only when its
    sign test has passed, with the same outcome as MuJoCo's divide-then-test."""
    d00, d01, d02 = v00 - p0, v01 - p1, v02 - p2
    d10, d11, d12 = v10 - p0, v11 - p1, v12 - p2
    d20, d21, d22 = v20 - p0, v21 - p1, v22 - p2
    q00 = b00 * d00 + b01 * d01 + b02 * d02
    q01 = b10 * d00 + b11 * d01 + b12 * d02
    q10 = b00 * d10 + b01 * d11 + b02 * d12
    q11 = b10 * d10 + b11 * d11 + b12 * d12
    q20 = b00 * d20 + b01 * d21 + b02 * d22
    q21 = b10 * d20 + b11 * d21 + b12 * d22
    if ((q00 > 0 and q10 > 0 and q20 > 0) or (q00 < 0 and q10 < 0 and q20 < 0)
            or (q01 > 0 and q11 > 0 and q21 > 0) or (q01 < 0 and q11 < 0 and q21 < 0)):
        return -1.0, 0.0, 0.0, 0.0
    a0, a1, a2, a3 = q00 - q20, q10 - q20, q01 - q21, q11 - q21
    r0, r1 = -q20, -q21
    det = a0 * a3 - a1 * a2
    if abs(det) < MINVAL:
        return -1.0, 0.0, 0.0, 0.0
    u0 = a3 * r0 - a1 * r1
    u1 = -a2 * r0 + a0 * r1
    if (u0 != 0 and (u0 < 0) != (det < 0)) or (u1 != 0 and (u1 < 0) != (det < 0)):
        return -1.0, 0.0, 0.0, 0.0  # t0 < 0 or t1 < 0
    t0 = u0 / det
    t1 = u1 / det
    if t0 < 0 or t1 < 0 or t0 + t1 > 1:
        return -1.0, 0.0, 0.0, 0.0
    return _plane_hit(v00, v01, v02, v10, v11, v12, v20, v21, v22, p0, p1, p2, l0, l1, l2)


@njit(cache=True, error_model="numpy", inline="always")
def _hfield_triangle(v00, v01, v02, v10, v11, v12, v20, v21, v22, p0, p1, p2, l0, l1, l2,
                     b00, b01, b02, b10, b11, b12):
    """A height-field triangle: like `_triangle`, but watertight. Inside is decided by the
    signs of the three edge functions of the vertices projected on the plane normal to
    the ray, and an edge two triangles share gives the same product difference in both,
    negated, so a ray on a shared edge is taken by one triangle (by both when exactly
    on it) and never slips between them. The barycentric test `_triangle` ports
    (MuJoCo 4.1 and 4.2) can round both away on such a ray."""
    q00 = b00 * (v00 - p0) + b01 * (v01 - p1) + b02 * (v02 - p2)
    q01 = b10 * (v00 - p0) + b11 * (v01 - p1) + b12 * (v02 - p2)
    q10 = b00 * (v10 - p0) + b01 * (v11 - p1) + b02 * (v12 - p2)
    q11 = b10 * (v10 - p0) + b11 * (v11 - p1) + b12 * (v12 - p2)
    q20 = b00 * (v20 - p0) + b01 * (v21 - p1) + b02 * (v22 - p2)
    q21 = b10 * (v20 - p0) + b11 * (v21 - p1) + b12 * (v22 - p2)
    e0 = q10 * q21 - q11 * q20
    e1 = q20 * q01 - q21 * q00
    e2 = q00 * q11 - q01 * q10
    if (e0 < 0 or e1 < 0 or e2 < 0) and (e0 > 0 or e1 > 0 or e2 > 0):
        return -1.0, 0.0, 0.0, 0.0
    if e0 == 0 and e1 == 0 and e2 == 0:
        return -1.0, 0.0, 0.0, 0.0   # the triangle seen edge-on
    return _plane_hit(v00, v01, v02, v10, v11, v12, v20, v21, v22, p0, p1, p2, l0, l1, l2)


@njit(cache=True, error_model="numpy", inline="always")
def _face(side, s, p, l, pa, la, sa, pb, lb, sb):
    """One face of ray_box: the distance to face `side` * s of an axis if inside its rectangle,
    else -1 (as MuJoCo divides, without dividing for a face behind)."""
    if abs(l) > MINVAL:
        num = side * s - p
        if num != 0 and (num > 0) != (l > 0):
            return -1.0  # behind
        sol = num / l
        if abs(pa + sol * la) <= sa and abs(pb + sol * lb) <= sb:
            return sol
    return -1.0


@njit(cache=True, error_model="numpy", inline="always")
def _box_faces(p0, p1, p2, l0, l1, l2, s0, s1, s2):
    """ray_box in the box frame, without its bounding-sphere test: (distance or -1, face index
    2 * axis + (side + 1) / 2 of it, and the six face distances, ray_box's `all`)."""
    f0 = _face(-1.0, s0, p0, l0, p1, l1, s1, p2, l2, s2)
    f1 = _face(1.0, s0, p0, l0, p1, l1, s1, p2, l2, s2)
    f2 = _face(-1.0, s1, p1, l1, p0, l0, s0, p2, l2, s2)
    f3 = _face(1.0, s1, p1, l1, p0, l0, s0, p2, l2, s2)
    f4 = _face(-1.0, s2, p2, l2, p0, l0, s0, p1, l1, s1)
    f5 = _face(1.0, s2, p2, l2, p0, l0, s0, p1, l1, s1)
    x, best = f0, 0 if f0 >= 0 else -1
    if f1 >= 0 and (x < 0 or f1 < x):
        x, best = f1, 1
    if f2 >= 0 and (x < 0 or f2 < x):
        x, best = f2, 2
    if f3 >= 0 and (x < 0 or f3 < x):
        x, best = f3, 3
    if f4 >= 0 and (x < 0 or f4 < x):
        x, best = f4, 4
    if f5 >= 0 and (x < 0 or f5 < x):
        x, best = f5, 5
    return x, best, f0, f1, f2, f3, f4, f5


@njit(cache=True, error_model="numpy", inline="always")
def _box(p0, p1, p2, l0, l1, l2, s0, s1, s2):
    """ray_box in the box frame, without its bounding-sphere test: (distance or -1, face index)."""
    r = _box_faces(p0, p1, p2, l0, l1, l2, s0, s1, s2)
    return r[0], r[1]


@njit(cache=True, error_model="numpy", _nrt=False)
def _ray_primitive(kind, mat, size, d0, d1, d2, p0, p1, p2, v0, v1, v2, l0, l1, l2):
    """mju_rayGeom for the primitive types: (distance or -1, world normal).

    (d0, d1, d2) = pnt - geom centre (world), (p*) and (l*) the ray's point and
    direction in the geom frame, (v*) its direction in the world.
    """
    if kind == PLANE:
        if l2 > -MINVAL:
            return -1.0, 0.0, 0.0, 0.0
        x = -p2 / l2
        if x < 0:
            return -1.0, 0.0, 0.0, 0.0
        if ((size[0] <= 0 or abs(p0 + x * l0) <= size[0])
                and (size[1] <= 0 or abs(p1 + x * l1) <= size[1])):
            return x, mat[2], mat[5], mat[8]
        return -1.0, 0.0, 0.0, 0.0
    if kind == SPHERE:
        x = _sphere_dist(d0, d1, d2, v0, v1, v2, size[0] * size[0])
        if x < 0:
            return -1.0, 0.0, 0.0, 0.0
        # the point pnt + x vec minus the centre, as ray_sphere forms it
        n0, n1, n2 = _normalize(d0 + x * v0, d1 + x * v1, d2 + x * v2)
        return x, n0, n1, n2
    if kind == CAPSULE:
        ssz = size[0] + size[1]
        if _sphere_dist(d0, d1, d2, v0, v1, v2, ssz * ssz) < 0:
            return -1.0, 0.0, 0.0, 0.0
        x, part = -1.0, 0
        a = l0 * l0 + l1 * l1
        b = l0 * p0 + l1 * p1
        c = p0 * p0 + p1 * p1 - size[0] * size[0]
        sol = _quad(a, b, c)[0]
        if sol >= 0 and abs(p2 + sol * l2) <= size[1]:
            x, part = sol, 0
        a = l0 * l0 + l1 * l1 + l2 * l2
        for cap in (1, -1):
            q2 = p2 - size[1] if cap == 1 else p2 + size[1]
            b = l0 * p0 + l1 * p1 + l2 * q2
            c = p0 * p0 + p1 * p1 + q2 * q2 - size[0] * size[0]
            _, xx0, xx1 = _quad(a, b, c)
            for xx in (xx0, xx1):
                z = p2 + xx * l2
                if xx >= 0 and ((cap == 1 and z >= size[1]) or (cap == -1 and z <= -size[1])):
                    if x < 0 or xx < x:
                        x, part = xx, cap
        if x < 0:
            return -1.0, 0.0, 0.0, 0.0
        nz = 0.0 if part == 0 else p2 + l2 * x - size[1] * part
        n0, n1, n2 = _normalize(p0 + l0 * x, p1 + l1 * x, nz)
        n0, n1, n2 = _world(mat, n0, n1, n2)
        return x, n0, n1, n2
    if kind == ELLIPSOID:
        s0, s1, s2 = 1 / (size[0] * size[0]), 1 / (size[1] * size[1]), 1 / (size[2] * size[2])
        a = s0 * l0 * l0 + s1 * l1 * l1 + s2 * l2 * l2
        b = s0 * l0 * p0 + s1 * l1 * p1 + s2 * l2 * p2
        c = s0 * p0 * p0 + s1 * p1 * p1 + s2 * p2 * p2 - 1
        x = _quad(a, b, c)[0]
        if x < 0:
            return -1.0, 0.0, 0.0, 0.0
        n0, n1, n2 = _normalize(s0 * (p0 + x * l0), s1 * (p1 + x * l1), s2 * (p2 + x * l2))
        n0, n1, n2 = _world(mat, n0, n1, n2)
        return x, n0, n1, n2
    if kind == CYLINDER:
        if _sphere_dist(d0, d1, d2, v0, v1, v2, size[0] * size[0] + size[1] * size[1]) < 0:
            return -1.0, 0.0, 0.0, 0.0
        x, part = -1.0, 0
        if abs(l2) > MINVAL:
            for side in (-1, 1):
                sol = (side * size[1] - p2) / l2
                if sol >= 0:
                    q0, q1 = p0 + sol * l0, p1 + sol * l1
                    if q0 * q0 + q1 * q1 <= size[0] * size[0]:
                        if x < 0 or sol < x:
                            x, part = sol, side
        a = l0 * l0 + l1 * l1
        b = l0 * p0 + l1 * p1
        c = p0 * p0 + p1 * p1 - size[0] * size[0]
        sol = _quad(a, b, c)[0]
        if sol >= 0 and abs(p2 + sol * l2) <= size[1]:
            if x < 0 or sol < x:
                x, part = sol, 0
        if x < 0:
            return -1.0, 0.0, 0.0, 0.0
        if part == 0:
            n0, n1, n2 = _normalize(p0 + l0 * x, p1 + l1 * x, 0.0)
        else:
            n0, n1, n2 = 0.0, 0.0, float(part)
        n0, n1, n2 = _world(mat, n0, n1, n2)
        return x, n0, n1, n2
    if kind == BOX:
        if _sphere_dist(d0, d1, d2, v0, v1, v2, size[0] * size[0] + size[1] * size[1] + size[2] * size[2]) < 0:
            return -1.0, 0.0, 0.0, 0.0
        x, k = _box(p0, p1, p2, l0, l1, l2, size[0], size[1], size[2])
        if x < 0:
            return -1.0, 0.0, 0.0, 0.0
        axis, side = k // 2, -1.0 if k % 2 == 0 else 1.0
        return x, side * mat[axis], side * mat[3 + axis], side * mat[6 + axis]
    return -1.0, 0.0, 0.0, 0.0


@njit(cache=True, error_model="numpy", _nrt=False)
def _ray_mesh(mat, size, d0, d1, d2, p0, p1, p2, v0, v1, v2, l0, l1, l2, bvhadr, faceadr, vertadr,
              mesh_vert, mesh_face, bvh_aabb, bvh_child, bvh_nodeid, stack):
    """mj_rayMesh: the geom's bounding box, then mju_rayTree (BVH of the mesh faces)."""
    if _sphere_dist(d0, d1, d2, v0, v1, v2, size[0] * size[0] + size[1] * size[1] + size[2] * size[2]) < 0:
        return -1.0, 0.0, 0.0, 0.0
    i0, i1, i2 = 1.0 / l0, 1.0 / l1, 1.0 / l2
    if _box(p0, p1, p2, l0, l1, l2, size[0], size[1], size[2])[0] < 0:
        return -1.0, 0.0, 0.0, 0.0
    b00, b01, b02, b10, b11, b12 = _basis(l0, l1, l2)
    x, n0, n1, n2 = -1.0, 0.0, 0.0, 0.0
    stack[0] = 0
    nstack = 1
    while nstack:
        nstack -= 1
        node = stack[nstack]
        bv = bvh_aabb[bvhadr + node]
        # mju_raySlab
        tmin, tmax = 0.0, math.inf
        for axis in range(3):
            src = p0 if axis == 0 else (p1 if axis == 1 else p2)
            inv = i0 if axis == 0 else (i1 if axis == 1 else i2)
            t1 = (bv[axis] - bv[3 + axis] - src) * inv
            t2 = (bv[axis] + bv[3 + axis] - src) * inv
            lo = t1 if t1 < t2 else t2
            hi = t2 if t1 < t2 else t1
            tmin = tmin if tmin > lo else lo
            tmax = tmax if tmax < hi else hi
        if not tmin < tmax:
            continue
        leaf = bvh_nodeid[bvhadr + node]
        if leaf != -1:
            f = faceadr + leaf
            a, b, c = vertadr + mesh_face[f, 0], vertadr + mesh_face[f, 1], vertadr + mesh_face[f, 2]
            # float vertices in double, as MuJoCo converts them (numba's float() keeps float32)
            sol, m0, m1, m2 = _triangle(
                np.float64(mesh_vert[a, 0]), np.float64(mesh_vert[a, 1]), np.float64(mesh_vert[a, 2]),
                np.float64(mesh_vert[b, 0]), np.float64(mesh_vert[b, 1]), np.float64(mesh_vert[b, 2]),
                np.float64(mesh_vert[c, 0]), np.float64(mesh_vert[c, 1]), np.float64(mesh_vert[c, 2]),
                p0, p1, p2, l0, l1, l2, b00, b01, b02, b10, b11, b12)
            if sol >= 0 and (x < 0 or sol < x):
                x, n0, n1, n2 = sol, m0, m1, m2
            continue
        for i in range(2):
            child = bvh_child[bvhadr + node, i]
            if child != -1:
                if nstack >= MAX_TREE_DEPTH:
                    return -1.0, 0.0, 0.0, 0.0  # MuJoCo stops with an error here
                stack[nstack] = child
                nstack += 1
    if x < 0:
        return -1.0, 0.0, 0.0, 0.0
    n0, n1, n2 = _normalize(n0, n1, n2)
    n0, n1, n2 = _world(mat, n0, n1, n2)
    return x, n0, n1, n2


@njit(cache=True, error_model="numpy", inline="always")
def _cell_hit(r, c, ncol, dx, dy, s0, s1, z00, z01, z10, z11, p0, p1, p2, l0, l1, l2, basis,
              best, key, bn0, bn1, bn2):
    """The two triangles of cell (r, c) with corner heights z (row, column), MuJoCo's
    triangulation and winding, against the best so far (distance, key, normal not
    normalised). On an exact tie the triangle MuJoCo tests first wins (lower key:
    rows, then columns, then the first triangle), as there."""
    b00, b01, b02, b10, b11, b12 = basis
    xa, xb = dx * c - s0, dx * (c + 1) - s0
    ya, yb = dy * r - s1, dy * (r + 1) - s1
    k = 2 * (r * ncol + c)
    # first triangle: (c, r), (c + 1, r), (c + 1, r + 1)
    sol, n0, n1, n2 = _hfield_triangle(xa, ya, z00, xb, ya, z01, xb, yb, z11, p0, p1, p2, l0, l1, l2,
                                b00, b01, b02, b10, b11, b12)
    if sol >= 0 and (best < 0 or sol < best or (sol == best and k < key)):
        best, key, bn0, bn1, bn2 = sol, k, n0, n1, n2
    # second triangle: (c, r), (c + 1, r + 1), (c, r + 1)
    sol, n0, n1, n2 = _hfield_triangle(xa, ya, z00, xb, yb, z11, xa, yb, z10, p0, p1, p2, l0, l1, l2,
                                b00, b01, b02, b10, b11, b12)
    if sol >= 0 and (best < 0 or sol < best or (sol == best and k + 1 < key)):
        best, key, bn0, bn1, bn2 = sol, k + 1, n0, n1, n2
    return best, key, bn0, bn1, bn2


@njit(cache=True, error_model="numpy", _nrt=False)
def _march(seg0, seg1, limit, nrow, ncol, s2, data, adr, blocks, badr, hf, j, p0, p1, p2, l0, l1, l2, il0, il1,
           slack_t):
    """The nearest triangle hit of a height field, nearer than about `limit`, as mj_rayHfield
    finds it among the triangles of the cells in the rectangle around the ray's segment
    [seg0, seg1] through the top box (one cell of padding), but visiting the cells under
    the ray in order along it (2-D DDA) and stopping when no later cell can hold a nearer
    hit. A cell is skipped when the ray's heights over it miss the cell's height range, and
    a block of BLOCK x BLOCK cells likewise (`blocks[badr:]`: the height range of each
    block's vertices and of those one cell around); a cell the ray passes within SLACK_M
    of is tested too, so a hit on an edge two cells share is found whichever triangle takes
    it. `hf[j]`: the field's per-scan constants."""
    dx, dy, s0, s1 = hf[j, _HF_DX], hf[j, _HF_DY], hf[j, _HF_S0], hf[j, _HF_S1]
    gx0, gy0, mx, my = hf[j, _HF_GX], hf[j, _HF_GY], hf[j, _HF_MX], hf[j, _HF_MY]
    # mj_rayHfield's rectangle of cells: columns cmin <= c < cmax, rows rmin <= r < rmax
    sx0, sx1 = (p0 + seg0 * l0 + s0) / dx, (p0 + seg1 * l0 + s0) / dx
    sy0, sy1 = (p1 + seg0 * l1 + s1) / dy, (p1 + seg1 * l1 + s1) / dy
    cmin = max(0, int(math.floor(min(sx0, sx1))) - 1)
    cmax = min(ncol - 1, int(math.ceil(max(sx0, sx1))) + 1) - 1   # inclusive from here on
    rmin = max(0, int(math.floor(min(sy0, sy1))) - 1)
    rmax = min(nrow - 1, int(math.ceil(max(sy0, sy1))) + 1) - 1
    if cmax < cmin or rmax < rmin:
        return -1.0, 0.0, 0.0, 0.0
    gvx, gvy = l0 * hf[j, _HF_IDX], l1 * hf[j, _HF_IDY]   # the ray in cells per unit of distance
    ta, tb = seg0 - slack_t, limit + slack_t
    c = min(max(int(math.floor(gx0 + ta * gvx)), cmin), cmax)
    r = min(max(int(math.floor(gy0 + ta * gvy)), rmin), rmax)
    # the distances at which the ray crosses the next cell boundary in x and in y,
    # and those less the slack (a nearer hit can lie up to SLACK_M inside the boundary)
    ivx = ivy = 0.0
    if gvx != 0:
        ivx = dx * il0
        step_c, dtx = (1, ivx) if gvx > 0 else (-1, -ivx)
        tx = ((c + 1 if gvx > 0 else c) - gx0) * ivx
        tx_early = tx - mx * dtx
    else:
        step_c, dtx, tx, tx_early = 0, math.inf, math.inf, math.inf
    if gvy != 0:
        ivy = dy * il1
        step_r, dty = (1, ivy) if gvy > 0 else (-1, -ivy)
        ty = ((r + 1 if gvy > 0 else r) - gy0) * ivy
        ty_early = ty - my * dty
    else:
        step_r, dty, ty, ty_early = 0, math.inf, math.inf, math.inf
    best, key, bn0, bn1, bn2 = -1.0, 0, 0.0, 0.0, 0.0
    have_basis = False
    basis = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    edge_x = edge_y = False
    nbc = (ncol - 2) // BLOCK + 1
    block = -1
    t_in = ta
    while True:
        # Entering another block: if the ray's heights while in it miss the block's height
        # range, go on from the first cell after it.
        b = (r // BLOCK) * nbc + c // BLOCK
        if b != block and not (edge_x or edge_y):
            block = b
            bx = (c // BLOCK + (1 if step_c > 0 else 0)) * BLOCK
            by = (r // BLOCK + (1 if step_r > 0 else 0)) * BLOCK
            tbx = (bx - gx0) * ivx if step_c != 0 else math.inf
            tby = (by - gy0) * ivy if step_r != 0 else math.inf
            t_exit = min(tbx, tby)
            t_lo, t_hi = max(t_in - slack_t, ta), min(t_exit + slack_t, tb)
            za, zb = p2 + t_lo * l2, p2 + t_hi * l2
            if t_exit > t_in and (max(za, zb) + SLACK_M < blocks[badr + b, 0] * s2
                                  or min(za, zb) - SLACK_M > blocks[badr + b, 1] * s2):
                if t_exit >= tb:
                    break
                # the cell there, never back against the march (so the march always ends)
                if tbx < tby:
                    cn = bx if step_c > 0 else bx - 1
                    rn = min(max(int(math.floor(gy0 + t_exit * gvy)), rmin), rmax)
                    rn = r if step_r == 0 else (max(rn, r) if step_r > 0 else min(rn, r))
                else:
                    rn = by if step_r > 0 else by - 1
                    cn = min(max(int(math.floor(gx0 + t_exit * gvx)), cmin), cmax)
                    cn = c if step_c == 0 else (max(cn, c) if step_c > 0 else min(cn, c))
                if cmin <= cn <= cmax and rmin <= rn <= rmax:
                    c, r, t_in = cn, rn, t_exit
                    if step_c != 0:
                        tx = ((c + 1 if step_c > 0 else c) - gx0) * ivx
                        tx_early = tx - mx * dtx
                    if step_r != 0:
                        ty = ((r + 1 if step_r > 0 else r) - gy0) * ivy
                        ty_early = ty - my * dty
                    continue
        t_out = min(tx, ty)
        t_lo, t_hi = max(t_in - slack_t, ta), min(t_out + slack_t, tb)
        za, zb = p2 + t_lo * l2, p2 + t_hi * l2
        z_lo, z_hi = min(za, zb) - SLACK_M, max(za, zb) + SLACK_M
        # this cell and those whose boundary the ray passes within the slack of
        xa, xb = gx0 + t_lo * gvx, gx0 + t_hi * gvx
        ya, yb = gy0 + t_lo * gvy, gy0 + t_hi * gvy
        c_lo = c - 1 if c > cmin and min(xa, xb) < c + mx else c
        c_hi = c + 1 if c < cmax and max(xa, xb) > c + 1 - mx else c
        r_lo = r - 1 if r > rmin and min(ya, yb) < r + my else r
        r_hi = r + 1 if r < rmax and max(ya, yb) > r + 1 - my else r
        for rr in range(r_lo, r_hi + 1):
            for cc in range(c_lo, c_hi + 1):
                i = adr + rr * ncol + cc
                z00, z01 = data[i] * s2, data[i + 1] * s2
                z10, z11 = data[i + ncol] * s2, data[i + ncol + 1] * s2
                if (z_hi < min(min(z00, z01), min(z10, z11))
                        or z_lo > max(max(z00, z01), max(z10, z11))):
                    continue
                if not have_basis:
                    basis = _basis(l0, l1, l2)
                    have_basis = True
                best, key, bn0, bn1, bn2 = _cell_hit(rr, cc, ncol, dx, dy, s0, s1, z00, z01, z10, z11,
                                                     p0, p1, p2, l0, l1, l2, basis, best, key, bn0, bn1, bn2)
        if best >= 0 and best < min(tx_early, ty_early):
            break
        if t_out >= tb:
            break
        # Next cell. At the rectangle's edge the march stays in the edge cells while the
        # ray is within the slack outside it (a ray along the edge of the field, which
        # MuJoCo's triangles still take), then ends.
        if tx < ty:
            t_in = tx
            if cmin <= c + step_c <= cmax:
                c += step_c
                tx += dtx
                tx_early += dtx
            elif edge_x:
                break
            else:
                edge_x = True
                tx = tx_early = ((cmin - mx if step_c < 0 else cmax + 1 + mx) - gx0) * ivx
        else:
            t_in = ty
            if rmin <= r + step_r <= rmax:
                r += step_r
                ty += dty
                ty_early += dty
            elif edge_y:
                break
            else:
                edge_y = True
                ty = ty_early = ((rmin - my if step_r < 0 else rmax + 1 + my) - gy0) * ivy
    if best >= 0:
        bn0, bn1, bn2 = _normalize(bn0, bn1, bn2)
    return best, bn0, bn1, bn2


# Per-scan constants of a height field (rows of `_cast`'s table `hf`).
_HF_DX, _HF_DY, _HF_IDX, _HF_IDY, _HF_GX, _HF_GY, _HF_MX, _HF_MY, _HF_S0, _HF_S1 = range(10)
_HF_P, _HF_BASE, _HF_TOP = 10, 13, 16   # the ray's point in the field's, base box's and top box's frame
_HF_N = 19


@njit(cache=True, error_model="numpy")
def _hfield_constants(pnt, pos, mat, size, nrow, ncol, hf):
    """The per-scan constants of a height field for rays from `pnt` (see `_ray_hfield`)."""
    s0, s1, s2, s3 = size[0], size[1], size[2], size[3]
    hf[_HF_DX] = (2.0 * s0) / (ncol - 1)
    hf[_HF_DY] = (2.0 * s1) / (nrow - 1)
    hf[_HF_IDX], hf[_HF_IDY] = 1.0 / hf[_HF_DX], 1.0 / hf[_HF_DY]
    hf[_HF_S0], hf[_HF_S1] = s0, s1
    p0, p1, p2 = _local(mat, pnt[0] - pos[0], pnt[1] - pos[1], pnt[2] - pos[2])
    hf[_HF_P], hf[_HF_P + 1], hf[_HF_P + 2] = p0, p1, p2
    hf[_HF_GX], hf[_HF_GY] = (p0 + s0) * hf[_HF_IDX], (p1 + s1) * hf[_HF_IDY]
    hf[_HF_MX], hf[_HF_MY] = SLACK_M * hf[_HF_IDX], SLACK_M * hf[_HF_IDY]
    # base and top box centres as mj_rayHfield forms them
    b0, b1, b2 = _local(mat, pnt[0] - (pos[0] - mat[2] * s3 * 0.5), pnt[1] - (pos[1] - mat[5] * s3 * 0.5),
                        pnt[2] - (pos[2] - mat[8] * s3 * 0.5))
    hf[_HF_BASE], hf[_HF_BASE + 1], hf[_HF_BASE + 2] = b0, b1, b2
    t0, t1, t2 = _local(mat, pnt[0] - (pos[0] + mat[2] * s2 * 0.5), pnt[1] - (pos[1] + mat[5] * s2 * 0.5),
                        pnt[2] - (pos[2] + mat[8] * s2 * 0.5))
    hf[_HF_TOP], hf[_HF_TOP + 1], hf[_HF_TOP + 2] = t0, t1, t2


@njit(cache=True, error_model="numpy", _nrt=False)
def _ray_hfield(mat, size, nrow, ncol, data, adr, blocks, badr, hf, j, l0, l1, l2, il0, il1, slack_t, limit):
    """mj_rayHfield with the marched triangles: exact for hits nearer than `limit`.

    `hf[j]`: the per-scan constants of the field (`_hfield_constants`), (l*) the ray's
    direction in the field's frame, il0 = 1 / l0, il1 = 1 / l1.
    """
    s0, s1, s2, s3 = size[0], size[1], size[2], size[3]
    hp0, hp1, hp2 = hf[j, _HF_P], hf[j, _HF_P + 1], hf[j, _HF_P + 2]
    _, _, f0, f1, f2, f3, _, _ = _box_faces(hf[j, _HF_TOP], hf[j, _HF_TOP + 1], hf[j, _HF_TOP + 2],
                                            l0, l1, l2, s0, s1, 0.5 * s2)
    # The ray's segment through the top box, from its slabs padded by the slack. MuJoCo
    # takes it from the faces' rectangles, where a ray through the box's edge can round
    # out of both faces there and lose the cells beyond (a true hit missed).
    seg0, seg1 = _box_segment(hf[j, _HF_TOP], hf[j, _HF_TOP + 1], hf[j, _HF_TOP + 2], l0, l1, l2,
                              s0 + SLACK_M, s1 + SLACK_M, 0.5 * s2 + SLACK_M)
    if seg0 > seg1:
        x, k = _box(hf[j, _HF_BASE], hf[j, _HF_BASE + 1], hf[j, _HF_BASE + 2], l0, l1, l2, s0, s1, 0.5 * s3)
        if x < 0:
            return -1.0, 0.0, 0.0, 0.0
        axis, side = k // 2, -1.0 if k % 2 == 0 else 1.0
        return x, side * mat[axis], side * mat[3 + axis], side * mat[6 + axis]
    x, n0, n1, n2 = -1.0, 0.0, 0.0, 0.0
    if seg0 <= limit:
        x, n0, n1, n2 = _march(seg0, seg1, limit, nrow, ncol, s2, data, adr, blocks, badr, hf, j, hp0, hp1, hp2,
                               l0, l1, l2, il0, il1, slack_t)
    # The base box lies under the surface: from a point over the field (inside its
    # footprint, above the base) a ray reaches it only after crossing the surface,
    # so it is needed only if no triangle was hit.
    if x < 0 or not (abs(hp0) <= s0 and abs(hp1) <= s1 and hp2 >= 0):
        xb, k = _box(hf[j, _HF_BASE], hf[j, _HF_BASE + 1], hf[j, _HF_BASE + 2], l0, l1, l2, s0, s1, 0.5 * s3)
        if xb >= 0 and (x < 0 or not x < xb):  # MuJoCo starts from the base box: it wins a tie
            x, n0, n1, n2 = xb, 0.0, 0.0, 0.0
            side = -1.0 if k % 2 == 0 else 1.0
            if k // 2 == 0:
                n0 = side
            elif k // 2 == 1:
                n1 = side
            else:
                n2 = side
    # the side walls of the top box, under the edge profile
    for i in range(4):
        a = f0 if i == 0 else (f1 if i == 1 else (f2 if i == 2 else f3))
        if a >= 0 and (a < x or x < 0):
            z = (hp2 + a * l2) / s2
            if i < 2:
                y = (hp1 + a * l1 + s1) / hf[j, _HF_DY]
                y0 = max(0.0, min(nrow - 2.0, math.floor(y)))
                col = ncol - 1 if i == 1 else 0
                z0 = data[adr + int(round(y0)) * ncol + col]
                z1 = data[adr + int(round(y0 + 1)) * ncol + col]
            else:
                y = (hp0 + a * l0 + s0) / hf[j, _HF_DX]
                y0 = max(0.0, min(ncol - 2.0, math.floor(y)))
                row = (nrow - 1) * ncol if i == 3 else 0
                z0 = data[adr + int(round(y0)) + row]
                z1 = data[adr + int(round(y0 + 1)) + row]
            if z < z0 * (y0 + 1 - y) + z1 * (y - y0):
                x = a
                n0, n1, n2 = 0.0, 0.0, 0.0
                if i == 0:
                    n0 = -1.0
                elif i == 1:
                    n0 = 1.0
                elif i == 2:
                    n1 = -1.0
                else:
                    n1 = 1.0
    if x < 0:
        return -1.0, 0.0, 0.0, 0.0
    n0, n1, n2 = _world(mat, n0, n1, n2)
    return x, n0, n1, n2


@njit(cache=True, error_model="numpy", inline="always")
def _misses_sphere(d0, d1, d2, v0, v1, v2, vv, r2):
    """True if the ray pnt + t v, t >= 0, misses the sphere of radius^2 r2 (d = pnt - centre)."""
    c = d0 * d0 + d1 * d1 + d2 * d2 - r2
    if c <= 0:
        return False
    b = v0 * d0 + v1 * d1 + v2 * d2
    return b >= 0 or b * b < vv * c


@njit(cache=True, error_model="numpy", inline="always")
def _slab(lo, hi, p, l, il, t0, t1):
    """The part of [t0, t1] where p + t l lies in [lo, hi] (empty: t0 > t1); il = 1 / l."""
    if l == 0:
        return (t0, t1) if lo <= p <= hi else (1.0, 0.0)
    a, b = (lo - p) * il, (hi - p) * il
    if a > b:
        a, b = b, a
    return max(t0, a), min(t1, b)


@njit(cache=True, error_model="numpy", inline="always")
def _box_segment(p0, p1, p2, l0, l1, l2, s0, s1, s2):
    """The part of the ray p + t l, t >= 0, inside the box |x| <= s0, |y| <= s1, |z| <= s2
    (empty: first > second)."""
    t0, t1 = _slab(-s2, s2, p2, l2, 1.0 / l2 if l2 != 0 else 0.0, 0.0, math.inf)
    t0, t1 = _slab(-s0, s0, p0, l0, 1.0 / l0 if l0 != 0 else 0.0, t0, t1)
    return _slab(-s1, s1, p1, l1, 1.0 / l1 if l1 != 0 else 0.0, t0, t1)


@njit(cache=True, error_model="numpy", inline="always")
def _misses_box(p0, p1, p2, l0, l1, l2, il0, il1, il2, length, s0, s1, z_lo, z_hi):
    """True if the segment p + t l, 0 <= t <= length, misses the box |x| <= s0, |y| <= s1,
    z_lo <= z <= z_hi (slabs; the caller pads the box by the slack)."""
    t0, t1 = _slab(z_lo, z_hi, p2, l2, il2, 0.0, length)
    if t0 > t1:
        return True
    t0, t1 = _slab(-s0, s0, p0, l0, il0, t0, t1)
    if t0 > t1:
        return True
    t0, t1 = _slab(-s1, s1, p1, l1, il1, t0, t1)
    return t0 > t1


# --------------------------------------------------------------------------
# All rays of one origin against all visible geoms
# --------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def _cast(pnt, vec, cutoff, geoms, sizes, items, hdata, blocks, mesh_vert, mesh_face, bvh_aabb, bvh_child,
          bvh_nodeid, xpos, xmat, out_geom, out_dist, out_normal):
    """`mj_multiRay` from `pnt` along the rows of `vec`, nearest hit within `cutoff`.

    geoms[j] = (geom id, type, cutoff test, a, b, c, d) of the visible geoms (a, b, c, d: rows,
    columns, data and block address of a height field; BVH, face and vertex address of a mesh),
    sizes[j] = (size 0..3, bounding radius); items[i] = (kind, first geom j, count): the
    units culled together, a height field, a plane, or the other geoms of one body.
    Per ray the items are visited nearest first, until the next one is farther than
    the nearest hit so far.
    """
    ng, ni, n = geoms.shape[0], items.shape[0], vec.shape[0]
    stack = np.empty(MAX_TREE_DEPTH, dtype=np.int64)
    # Per geom: pnt - centre, pnt in the geom's frame, MuJoCo's cutoff elimination, and for
    # a height field its per-scan constants.
    dif = np.empty((ng, 3))
    lp = np.empty((ng, 3))
    live = np.empty(ng, dtype=np.bool_)
    hf = np.zeros((ng, _HF_N))
    for j in range(ng):
        g = geoms[j, 0]
        pos, mat = xpos[g], xmat[g]
        d0, d1, d2 = pnt[0] - pos[0], pnt[1] - pos[1], pnt[2] - pos[2]
        dif[j, 0], dif[j, 1], dif[j, 2] = d0, d1, d2
        # as mj_multiRay 4.1: a geom farther than the cutoff plus its bounding radius is out,
        # but not a plane (radius 0), whatever its distance
        live[j] = not (geoms[j, 2] and sizes[j, 4] > 0
                       and math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) > cutoff + sizes[j, 4])
        lp[j, 0], lp[j, 1], lp[j, 2] = _local(mat, d0, d1, d2)
        if geoms[j, 1] == HFIELD:
            _hfield_constants(pnt, pos, mat, sizes[j], geoms[j, 3], geoms[j, 4], hf[j])
    # Per item: a lower bound of its distance from pnt, and a group's bounding sphere
    # (pnt - centre, radius^2).
    near = np.full(ni, np.inf)
    sphere = np.zeros((ni, 4))
    for i in range(ni):
        kind, j0, count = items[i, 0], items[i, 1], items[i, 2]
        if kind == _ITEM_HFIELD:
            if live[j0]:
                e0 = max(abs(lp[j0, 0]) - sizes[j0, 0], 0.0)
                e1 = max(abs(lp[j0, 1]) - sizes[j0, 1], 0.0)
                e2 = max(lp[j0, 2] - sizes[j0, 2], -sizes[j0, 3] - lp[j0, 2], 0.0)
                near[i] = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        elif kind == _ITEM_PLANE:
            if live[j0]:
                near[i] = 0.0
        else:
            m, c0, c1, c2 = 0, 0.0, 0.0, 0.0
            for j in range(j0, j0 + count):
                if live[j]:
                    c0 += dif[j, 0]
                    c1 += dif[j, 1]
                    c2 += dif[j, 2]
                    m += 1
            if m == 0:
                continue
            c0, c1, c2 = c0 / m, c1 / m, c2 / m
            radius, dmin = 0.0, np.inf
            for j in range(j0, j0 + count):
                if live[j]:
                    e0, e1, e2 = dif[j, 0] - c0, dif[j, 1] - c1, dif[j, 2] - c2
                    radius = max(radius, math.sqrt(e0 * e0 + e1 * e1 + e2 * e2) + sizes[j, 4])
                    dj = math.sqrt(dif[j, 0] ** 2 + dif[j, 1] ** 2 + dif[j, 2] ** 2) - sizes[j, 4]
                    dmin = min(dmin, max(dj, 0.0))
            radius += SLACK_M
            sphere[i, 0], sphere[i, 1], sphere[i, 2], sphere[i, 3] = c0, c1, c2, radius * radius
            near[i] = max(dmin - SLACK_M, 0.0)
    order = np.argsort(near)
    for k in range(n):
        v0, v1, v2 = vec[k, 0], vec[k, 1], vec[k, 2]
        vv = v0 * v0 + v1 * v1 + v2 * v2
        best, best_g, bn0, bn1, bn2 = np.inf, -1, 0.0, 0.0, 0.0
        if vv >= MINVAL:
            speed = math.sqrt(vv)
            slack_t = SLACK_M / speed
            for i in order:
                if near[i] == np.inf:
                    break
                limit = min(best, cutoff)
                if near[i] > limit * speed * (1.0 + 1e-12) + SLACK_M:
                    break
                kind, j0, count = items[i, 0], items[i, 1], items[i, 2]
                if kind == _ITEM_GROUP and _misses_sphere(sphere[i, 0], sphere[i, 1], sphere[i, 2],
                                                          v0, v1, v2, vv, sphere[i, 3]):
                    continue
                for j in range(j0, j0 + count):
                    if not live[j]:
                        continue
                    g, kind_g = geoms[j, 0], geoms[j, 1]
                    mat = (xmat[g, 0], xmat[g, 1], xmat[g, 2], xmat[g, 3], xmat[g, 4], xmat[g, 5],
                           xmat[g, 6], xmat[g, 7], xmat[g, 8])
                    size = (sizes[j, 0], sizes[j, 1], sizes[j, 2], sizes[j, 3], sizes[j, 4])
                    d0, d1, d2 = dif[j, 0], dif[j, 1], dif[j, 2]
                    if kind_g == HFIELD:
                        l0, l1, l2 = _local(mat, v0, v1, v2)
                        il0, il1, il2 = 1.0 / l0, 1.0 / l1, 1.0 / l2
                        if _misses_box(lp[j, 0], lp[j, 1], lp[j, 2], l0, l1, l2, il0, il1, il2, limit + slack_t,
                                       size[0] + SLACK_M, size[1] + SLACK_M, -size[3] - SLACK_M, size[2] + SLACK_M):
                            continue
                        x, n0, n1, n2 = _ray_hfield(mat, size, geoms[j, 3], geoms[j, 4], hdata, geoms[j, 5],
                                                    blocks, geoms[j, 6], hf, j,
                                                    l0, l1, l2, il0, il1, slack_t, limit)
                    elif kind_g == PLANE:
                        l0, l1, l2 = _local(mat, v0, v1, v2)
                        x, n0, n1, n2 = _ray_primitive(kind_g, mat, size, d0, d1, d2, lp[j, 0], lp[j, 1],
                                                       lp[j, 2], v0, v1, v2, l0, l1, l2)
                    else:
                        if _misses_sphere(d0, d1, d2, v0, v1, v2, vv, (size[4] + SLACK_M) ** 2):
                            continue
                        l0, l1, l2 = _local(mat, v0, v1, v2)
                        if kind_g == MESH:
                            x, n0, n1, n2 = _ray_mesh(mat, size, d0, d1, d2, lp[j, 0], lp[j, 1], lp[j, 2],
                                                      v0, v1, v2, l0, l1, l2, geoms[j, 3], geoms[j, 4],
                                                      geoms[j, 5], mesh_vert, mesh_face, bvh_aabb, bvh_child,
                                                      bvh_nodeid, stack)
                        else:
                            x, n0, n1, n2 = _ray_primitive(kind_g, mat, size, d0, d1, d2, lp[j, 0], lp[j, 1],
                                                           lp[j, 2], v0, v1, v2, l0, l1, l2)
                    if x >= 0 and x <= cutoff and (x < best or (x == best and g < best_g)):
                        best, best_g, bn0, bn1, bn2 = x, g, n0, n1, n2
        if best_g >= 0:
            out_geom[k], out_dist[k] = best_g, best
            out_normal[k, 0], out_normal[k, 1], out_normal[k, 2] = bn0, bn1, bn2
        else:
            out_geom[k], out_dist[k] = -1, -1.0
            out_normal[k, 0], out_normal[k, 1], out_normal[k, 2] = 0.0, 0.0, 0.0


# --------------------------------------------------------------------------
# The lidar's scan: poses, beams, rays, returns (perception/lidar.py)
# --------------------------------------------------------------------------


@njit(cache=True, error_model="numpy", inline="always")
def _quat_multiply(a0, a1, a2, a3, b0, b1, b2, b3):
    return (a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
            a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
            a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
            a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0)


@njit(cache=True, error_model="numpy", inline="always")
def _quat_matrix(w, x, y, z):
    """perception.pose.quat_to_matrix, row-major."""
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y))


@njit(cache=True, error_model="numpy", inline="always")
def _compose(pos, quat, mount_pos, mount_quat):
    """Pose.compose: the mount in the world, as (position (3), quaternion (4)) tuples."""
    r = _quat_matrix(quat[0], quat[1], quat[2], quat[3])
    p = (pos[0] + (r[0] * mount_pos[0] + r[1] * mount_pos[1] + r[2] * mount_pos[2]),
         pos[1] + (r[3] * mount_pos[0] + r[4] * mount_pos[1] + r[5] * mount_pos[2]),
         pos[2] + (r[6] * mount_pos[0] + r[7] * mount_pos[1] + r[8] * mount_pos[2]))
    q = _quat_multiply(quat[0], quat[1], quat[2], quat[3],
                       mount_quat[0], mount_quat[1], mount_quat[2], mount_quat[3])
    return p, q


@njit(cache=True, error_model="numpy")
def twist_poses(position, quat, velocity, angular_velocity, dt0, dt1, body_rates, out):
    """perception.lidar.ConstantTwist at dt0 and dt1 after its reference time, as rows
    (position (3), quaternion (4)) of `out` (2, 7): one call for a scan's two ends."""
    for row in range(2):
        dt = dt0 if row == 0 else dt1
        for i in range(3):
            out[row, i] = position[i] + velocity[i] * dt
        # pose.quat_from_rotvec(w dt)
        x, y, z = angular_velocity[0] * dt, angular_velocity[1] * dt, angular_velocity[2] * dt
        angle = math.sqrt(x * x + y * y + z * z)
        s = math.sin(0.5 * angle) / angle if angle > 1e-12 else 0.5
        t0, t1, t2, t3 = math.cos(0.5 * angle), x * s, y * s, z * s
        if body_rates:
            q = _quat_multiply(quat[0], quat[1], quat[2], quat[3], t0, t1, t2, t3)
        else:
            q = _quat_multiply(t0, t1, t2, t3, quat[0], quat[1], quat[2], quat[3])
        out[row, 3], out[row, 4], out[row, 5], out[row, 6] = q


@njit(cache=True, error_model="numpy", inline="always")
def _mat_mul(a, b):
    """3x3 row-major product a b."""
    return (a[0] * b[0] + a[1] * b[3] + a[2] * b[6], a[0] * b[1] + a[1] * b[4] + a[2] * b[7],
            a[0] * b[2] + a[1] * b[5] + a[2] * b[8],
            a[3] * b[0] + a[4] * b[3] + a[5] * b[6], a[3] * b[1] + a[4] * b[4] + a[5] * b[7],
            a[3] * b[2] + a[4] * b[5] + a[5] * b[8],
            a[6] * b[0] + a[7] * b[3] + a[8] * b[6], a[6] * b[1] + a[7] * b[4] + a[8] * b[7],
            a[6] * b[2] + a[7] * b[5] + a[8] * b[8])


@njit(cache=True, error_model="numpy", inline="always")
def _slerp_frame(q_start, q_end):
    """perception.pose.interpolate's rotation: (angle, r0, r0 [k]x, r0 k k^T), 3x3 row-major each."""
    w, x, y, z = _quat_multiply(q_start[0], -q_start[1], -q_start[2], -q_start[3],
                                q_end[0], q_end[1], q_end[2], q_end[3])
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    scale = 2.0 * math.atan2(s, w) / s if s > 1e-12 else 2.0
    rx, ry, rz = x * scale, y * scale, z * scale
    angle = math.sqrt(rx * rx + ry * ry + rz * rz)
    r0 = _quat_matrix(q_start[0], q_start[1], q_start[2], q_start[3])
    m1 = m2 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    if angle > 1e-12:
        kx, ky, kz = rx / angle, ry / angle, rz / angle
        m1 = _mat_mul(r0, (0.0, -kz, ky, kz, 0.0, -kx, -ky, kx, 0.0))
        m2 = _mat_mul(r0, (kx * kx, kx * ky, kx * kz, ky * kx, ky * ky, ky * kz, kz * kx, kz * ky, kz * kz))
    return angle, r0, m1, m2


@njit(cache=True, error_model="numpy", inline="always")
def _cos_sin(theta):
    """cos and sin; for |theta| <= 0.5 (a scan turns by far less) their Taylor series to
    theta^16, exact to rounding and cheaper than two libm calls."""
    if abs(theta) > 0.5:
        return math.cos(theta), math.sin(theta)
    t2 = theta * theta
    c = 1.0 - t2 / 2 * (1.0 - t2 / 12 * (1.0 - t2 / 30 * (1.0 - t2 / 56 * (1.0 - t2 / 90 * (
        1.0 - t2 / 132 * (1.0 - t2 / 182 * (1.0 - t2 / 240)))))))
    s = theta * (1.0 - t2 / 6 * (1.0 - t2 / 20 * (1.0 - t2 / 42 * (1.0 - t2 / 72 * (1.0 - t2 / 110 * (
        1.0 - t2 / 156 * (1.0 - t2 / 210 * (1.0 - t2 / 272))))))))
    return c, s


@njit(cache=True, error_model="numpy", inline="always")
def _beam(a, b, c, f, angle, r0, m1, m2):
    """A sensor-frame direction (a, b, c) at scan fraction f in the world (interpolate's
    Rodrigues form)."""
    if angle <= 1e-12:
        return (a * r0[0] + b * r0[1] + c * r0[2], a * r0[3] + b * r0[4] + c * r0[5],
                a * r0[6] + b * r0[7] + c * r0[8])
    cos, sin = _cos_sin(f * angle)
    u = 1.0 - cos
    return (cos * (a * r0[0] + b * r0[1] + c * r0[2]) + sin * (a * m1[0] + b * m1[1] + c * m1[2])
            + u * (a * m2[0] + b * m2[1] + c * m2[2]),
            cos * (a * r0[3] + b * r0[4] + c * r0[5]) + sin * (a * m1[3] + b * m1[4] + c * m1[5])
            + u * (a * m2[3] + b * m2[4] + c * m2[5]),
            cos * (a * r0[6] + b * r0[7] + c * r0[8]) + sin * (a * m1[6] + b * m1[7] + c * m1[8])
            + u * (a * m2[6] + b * m2[7] + c * m2[8]))


@njit(cache=True, error_model="numpy")
def lidar_rays(start_pos, start_quat, end_pos, end_quat, mount_pos, mount_quat, sensor_dirs, fraction,
               uniform, min_range, max_range, cos_max_incidence, dropout_prob, grazing_dropout_prob,
               geoms, sizes, items, hdata, blocks, mesh_vert, mesh_face, bvh_aabb, bvh_child, bvh_nodeid,
               xpos, xmat, directions, out_geom, out_dist, out_normal, hit):
    """The true beams of one scan (the root body's true pose at its start and end), cast,
    and which give a return (`uniform`: the dropout draws); returns the number of returns."""
    n = sensor_dirs.shape[0]
    p0, q0 = _compose(start_pos, start_quat, mount_pos, mount_quat)
    p1, q1 = _compose(end_pos, end_quat, mount_pos, mount_quat)
    angle, r0, m1, m2 = _slerp_frame(q0, q1)
    for k in range(n):
        directions[k, 0], directions[k, 1], directions[k, 2] = _beam(
            sensor_dirs[k, 0], sensor_dirs[k, 1], sensor_dirs[k, 2], fraction[k], angle, r0, m1, m2)
    f = fraction[n // 2]
    origin = np.empty(3)
    for i in range(3):
        origin[i] = p0[i] + f * (p1[i] - p0[i])
    _cast(origin, directions, max_range, geoms, sizes, items, hdata, blocks, mesh_vert, mesh_face, bvh_aabb,
          bvh_child, bvh_nodeid, xpos, xmat, out_geom, out_dist, out_normal)
    returns = 0
    for k in range(n):
        cos = abs(out_normal[k, 0] * directions[k, 0] + out_normal[k, 1] * directions[k, 1]
                  + out_normal[k, 2] * directions[k, 2])
        h = out_geom[k] >= 0 and out_dist[k] >= min_range and out_dist[k] <= max_range
        h = h and cos >= cos_max_incidence
        g = 1.0 - cos
        h = h and uniform[k] >= dropout_prob + grazing_dropout_prob * (g * g)
        hit[k] = h
        returns += h
    return returns


@njit(cache=True, error_model="numpy")
def lidar_points(start_pos, start_quat, end_pos, end_quat, mount_pos, mount_quat, sensor_dirs, fraction,
                 hit, dist, noise):
    """Ranges (NaN: no return) and the returns placed with the estimated pose (at the scan's
    start and end), and the estimated sensor position at mid-scan."""
    n = sensor_dirs.shape[0]
    p0, q0 = _compose(start_pos, start_quat, mount_pos, mount_quat)
    p1, q1 = _compose(end_pos, end_quat, mount_pos, mount_quat)
    angle, r0, m1, m2 = _slerp_frame(q0, q1)
    ranges = np.full(n, np.nan)
    points = np.empty((noise.shape[0], 3))
    m = 0
    for k in range(n):
        if not hit[k]:
            continue
        r = dist[k] + noise[m]
        ranges[k] = r
        f = fraction[k]
        b0, b1, b2 = _beam(sensor_dirs[k, 0], sensor_dirs[k, 1], sensor_dirs[k, 2], f, angle, r0, m1, m2)
        points[m, 0] = (p0[0] + f * (p1[0] - p0[0])) + r * b0
        points[m, 1] = (p0[1] + f * (p1[1] - p0[1])) + r * b1
        points[m, 2] = (p0[2] + f * (p1[2] - p0[2])) + r * b2
        m += 1
    origin = np.empty(3)
    for i in range(3):
        origin[i] = 0.5 * (p0[i] + p1[i])
    return ranges, points, origin


@njit(cache=True, error_model="numpy")
def lidar_ray_ends(start_pos, start_quat, end_pos, end_quat, mount_pos, mount_quat, sensor_dirs, fraction,
                   ranges, max_range, origins, ends):
    """Every beam as a ray in the estimated frame (the scan's estimated start and end poses): its origin
    at its own firing time and its end at the measured range, or at `max_range` where it gave no return
    (`ranges` NaN), for the occupancy map to clear."""
    n = sensor_dirs.shape[0]
    p0, q0 = _compose(start_pos, start_quat, mount_pos, mount_quat)
    p1, q1 = _compose(end_pos, end_quat, mount_pos, mount_quat)
    angle, r0, m1, m2 = _slerp_frame(q0, q1)
    for k in range(n):
        f = fraction[k]
        r = ranges[k]
        if r != r:  # NaN: no return
            r = max_range
        b0, b1, b2 = _beam(sensor_dirs[k, 0], sensor_dirs[k, 1], sensor_dirs[k, 2], f, angle, r0, m1, m2)
        for i in range(3):
            origins[k, i] = p0[i] + f * (p1[i] - p0[i])
        ends[k, 0] = origins[k, 0] + r * b0
        ends[k, 1] = origins[k, 1] + r * b1
        ends[k, 2] = origins[k, 2] + r * b2


@njit(cache=True, error_model="numpy")
def flight_rays(motion, poses, mount, sensor_dirs, fraction, prm, uniform, normal, geoms, sizes, items, hdata, blocks,
                mesh_vert, mesh_face, bvh_aabb, bvh_child, bvh_nodeid, xpos, xmat, directions, out_geom, out_dist,
                out_normal, hit, origins, ends):
    """One in-flight scan as rays for the occupancy map, in one call. `motion` (MOTION_SIZE) holds the root
    body's true pose and world twist and its estimated pose, velocity and body rates, and the scan's start
    and end after each one's reference time; their poses at the scan's ends go to `poses` (rows: true start,
    true end, estimated start, estimated end), as `Lidar` builds them with `ConstantTwist`s. Then
    `lidar_rays` on the true poses, the range noise (`normal`: one standard draw per beam, used by the
    returns) and `lidar_ray_ends` on the estimated ones. `mount` = (position (3), quaternion (4)) of the
    scanner in the root body. prm = [min_range, max_range, cos_max_incidence, dropout_prob,
    grazing_dropout_prob, range_noise_sigma]. Returns the number of returns."""
    m = motion
    twist_poses(m[0:3], m[3:7], m[7:10], m[10:13], m[26], m[27], False, poses[0:2])
    twist_poses(m[13:16], m[16:20], m[20:23], m[23:26], m[28], m[29], True, poses[2:4])
    returns = lidar_rays(poses[0, :3], poses[0, 3:], poses[1, :3], poses[1, 3:], mount[:3], mount[3:], sensor_dirs,
                         fraction, uniform, prm[0], prm[1], prm[2], prm[3], prm[4], geoms, sizes, items, hdata, blocks,
                         mesh_vert, mesh_face, bvh_aabb, bvh_child, bvh_nodeid, xpos, xmat, directions, out_geom,
                         out_dist, out_normal, hit)
    n = sensor_dirs.shape[0]
    for k in range(n):
        out_dist[k] = out_dist[k] + prm[5] * normal[k] if hit[k] else np.nan
    lidar_ray_ends(poses[2, :3], poses[2, 3:], poses[3, :3], poses[3, 3:], mount[:3], mount[3:], sensor_dirs,
                   fraction, out_dist, prm[1], origins, ends)
    return returns


# `flight_rays`' motion: true position (3), quaternion (4), linear and angular velocity (world, 3 + 3);
# estimated position, quaternion, velocity, body rates; true start and end, estimated start and end (s after
# each one's reference time).
MOTION_SIZE = 30


# `flight_rays_c`'s descriptor (int64): addresses, and the row counts of the tables.
(FR_MOTION, FR_POSES, FR_MOUNT, FR_DIRS, FR_FRACTION, FR_PRM, FR_UNIFORM, FR_NORMAL, FR_GEOMS, FR_SIZES, FR_ITEMS, FR_HDATA,
 FR_BLOCKS, FR_MESH_VERT, FR_MESH_FACE, FR_BVH_AABB, FR_BVH_CHILD, FR_BVH_NODEID, FR_XPOS, FR_XMAT, FR_DIRECTIONS,
 FR_OUT_GEOM, FR_OUT_DIST, FR_OUT_NORMAL, FR_HIT, FR_ORIGINS, FR_ENDS, FR_RETURNS,
 FR_N_BEAMS, FR_N_GEOMS, FR_N_ITEMS, FR_N_HDATA, FR_N_BLOCKS, FR_N_VERT, FR_N_FACE, FR_N_BVH, FR_N_MODEL_GEOMS) = range(37)
FLIGHT_RAYS_SIZE = 37


@cfunc(types.void(types.intp), cache=True)
def _flight_rays_c(descriptor):
    """`flight_rays` by address (sim/inflight/scan_hook.py calls it inside the compiled flight loop)."""
    d = carray(voidptr(descriptor), FLIGHT_RAYS_SIZE, np.int64)
    n, ng, ni, mg = d[FR_N_BEAMS], d[FR_N_GEOMS], d[FR_N_ITEMS], d[FR_N_MODEL_GEOMS]
    f = np.float64
    out = carray(voidptr(d[FR_RETURNS]), 1, f)
    out[0] = flight_rays(
        carray(voidptr(d[FR_MOTION]), MOTION_SIZE, f), carray(voidptr(d[FR_POSES]), (4, 7), f),
        carray(voidptr(d[FR_MOUNT]), 7, f), carray(voidptr(d[FR_DIRS]), (n, 3), f),
        carray(voidptr(d[FR_FRACTION]), n, f), carray(voidptr(d[FR_PRM]), 6, f), carray(voidptr(d[FR_UNIFORM]), n, f),
        carray(voidptr(d[FR_NORMAL]), n, f), carray(voidptr(d[FR_GEOMS]), (ng, 7), np.int64),
        carray(voidptr(d[FR_SIZES]), (ng, 5), f), carray(voidptr(d[FR_ITEMS]), (ni, 3), np.int64),
        carray(voidptr(d[FR_HDATA]), d[FR_N_HDATA], np.float32), carray(voidptr(d[FR_BLOCKS]), (d[FR_N_BLOCKS], 2), np.float32),
        carray(voidptr(d[FR_MESH_VERT]), (d[FR_N_VERT], 3), np.float32),
        carray(voidptr(d[FR_MESH_FACE]), (d[FR_N_FACE], 3), np.int32),
        carray(voidptr(d[FR_BVH_AABB]), (d[FR_N_BVH], 6), f), carray(voidptr(d[FR_BVH_CHILD]), (d[FR_N_BVH], 2), np.int32),
        carray(voidptr(d[FR_BVH_NODEID]), d[FR_N_BVH], np.int32), carray(voidptr(d[FR_XPOS]), (mg, 3), f),
        carray(voidptr(d[FR_XMAT]), (mg, 9), f), carray(voidptr(d[FR_DIRECTIONS]), (n, 3), f),
        carray(voidptr(d[FR_OUT_GEOM]), n, np.int32), carray(voidptr(d[FR_OUT_DIST]), n, f),
        carray(voidptr(d[FR_OUT_NORMAL]), (n, 3), f), carray(voidptr(d[FR_HIT]), n, np.bool_),
        carray(voidptr(d[FR_ORIGINS]), (n, 3), f), carray(voidptr(d[FR_ENDS]), (n, 3), f))


FLIGHT_RAYS_ADDRESS = _flight_rays_c.address


# --------------------------------------------------------------------------
# The tables of a model
# --------------------------------------------------------------------------


def ray_visible(model: mujoco.MjModel, geomgroup) -> np.ndarray:
    """Geoms `mj_multiRay` considers with `geomgroup` (flg_static set, no body excluded):
    not transparent (colour, or material if any) and in an included group."""
    g = np.arange(model.ngeom)
    matid = model.geom_matid
    alpha = model.geom_rgba[:, 3].copy()
    alpha[matid >= 0] = model.mat_rgba[matid[matid >= 0], 3]
    group = np.clip(model.geom_group, 0, NGROUP - 1)
    return g[(alpha != 0) & (np.asarray(geomgroup)[group] != 0)]


# Block tables of the height fields seen lately, by their data: the worlds of one campaign instance share
# their terrain tiles, and every lidar of every run reads them. A pure function of the data, so reused as is.
_BLOCK_TABLES: dict[tuple, np.ndarray] = {}
MAX_BLOCK_TABLES = 1024


def _add_blocks(blocks: list[np.ndarray], data: np.ndarray, adr: int) -> int:
    """Append a height field's block height ranges (min, max of the normalised heights of
    each BLOCK x BLOCK cells' vertices and of those one cell around), row-major, at `adr` (the
    rows of `blocks` so far: a world of 64 terrain tiles would otherwise sum them 2000 times);
    returns `adr` past them."""
    import hashlib

    key = (data.shape, data.dtype.str, hashlib.blake2b(np.ascontiguousarray(data).tobytes(), digest_size=16).digest())
    table = _BLOCK_TABLES.get(key)
    if table is None:
        table = _block_table(data)
        if len(_BLOCK_TABLES) >= MAX_BLOCK_TABLES:
            _BLOCK_TABLES.pop(next(iter(_BLOCK_TABLES)))
        _BLOCK_TABLES[key] = table
    blocks.append(table)
    return adr + len(table)


def _block_table(data: np.ndarray) -> np.ndarray:
    nrow, ncol = data.shape
    nbr, nbc = (nrow - 2) // BLOCK + 1, (ncol - 2) // BLOCK + 1
    table = np.empty((nbr * nbc, 2), dtype=np.float32)
    for br in range(nbr):
        rows = slice(max(br * BLOCK - 1, 0), min((br + 1) * BLOCK + 2, nrow))
        for bc in range(nbc):
            part = data[rows, max(bc * BLOCK - 1, 0):min((bc + 1) * BLOCK + 2, ncol)]
            table[br * nbc + bc] = part.min(), part.max()
    table.flags.writeable = False  # shared between casters
    return table


# The casters of the models seen lately: a run's three lidars (the sweep's and the two in-flight scanners)
# look at one model, so it is read once. Reused only while everything the caster copied or derived from
# the model reads the same (`_caster_inputs`): a test, or a caller, that edits the model gets a new one.
_CASTERS: dict[tuple[int, bytes], tuple] = {}
MAX_CASTERS = 2


def shared_caster(model: mujoco.MjModel, geomgroup) -> "RayCaster":
    """`RayCaster(model, geomgroup)`, made once per model (the same object) while its geometry is unchanged."""
    key = (id(model), np.asarray(geomgroup, np.uint8).tobytes())
    inputs = _caster_inputs(model)
    found = _CASTERS.get(key)
    if found is not None and found[0] is model and _same_inputs(found[1], inputs):
        return found[2]
    caster = RayCaster(model, geomgroup)
    _CASTERS.pop(key, None)
    while len(_CASTERS) >= MAX_CASTERS:
        _CASTERS.pop(next(iter(_CASTERS)))
    _CASTERS[key] = (model, inputs, caster)  # the model held: its id is not reused while the entry lives
    return caster


def _caster_inputs(model: mujoco.MjModel) -> tuple:
    """What `RayCaster.__init__` reads from the model by value (the mesh and BVH tables it keeps are views
    of the model's own arrays, read at each cast)."""
    return tuple(np.array(getattr(model, name), copy=True) for name in (
        "geom_type", "geom_size", "geom_rbound", "geom_dataid", "geom_bodyid", "geom_group", "geom_rgba",
        "geom_matid", "mat_rgba", "body_bvhadr", "hfield_nrow", "hfield_ncol", "hfield_adr", "hfield_size",
        "hfield_data", "mesh_bvhadr", "mesh_faceadr", "mesh_vertadr"))


def _same_inputs(a: tuple, b: tuple) -> bool:
    return all(x.shape == y.shape and x.tobytes() == y.tobytes() for x, y in zip(a, b))


class RayCaster:
    """`mj_multiRay` for one model and geom-group mask, compiled, with an early exit on height fields.

    The model's geometry (sizes, height field and mesh data) and which geoms are
    visible are read once here (a height field changed later is not seen); the geom
    poses at every `cast` from `MjData`.
    `supported` is False if a visible geom has a type this caster does not
    handle (SDF); the caller then keeps `mj_multiRay`.
    """

    def __init__(self, model: mujoco.MjModel, geomgroup):
        self.model = model
        visible = ray_visible(model, geomgroup)
        types = model.geom_type[visible]
        self.supported = bool(np.isin(types, SUPPORTED_TYPES).all())
        # Height fields, planes and the world body's geoms (spread over the map) each alone;
        # the geoms of another body as one group (a body's geoms sit together: an obstacle).
        rows = []
        has_bvh = model.body_bvhadr[model.geom_bodyid] != -1
        hdata = model.hfield_data.copy()   # float32 as MuJoCo stores it (it converts each to double)
        blocks: list[np.ndarray] = []
        block_adr: dict[int, int] = {}
        block_rows = 0
        for g in visible:
            t = int(model.geom_type[g])
            a = b = c = 0
            size = np.zeros(5)
            size[:3] = model.geom_size[g]
            size[4] = model.geom_rbound[g]
            d = 0
            if t == HFIELD:
                h = int(model.geom_dataid[g])
                a, b, c = int(model.hfield_nrow[h]), int(model.hfield_ncol[h]), int(model.hfield_adr[h])
                if h not in block_adr:
                    block_adr[h] = block_rows
                    block_rows = _add_blocks(blocks, hdata[c:c + a * b].reshape(a, b), block_rows)
                d = block_adr[h]
                size[:4] = model.hfield_size[h]
            elif t == MESH:
                mesh = int(model.geom_dataid[g])
                a, b, c = int(model.mesh_bvhadr[mesh]), int(model.mesh_faceadr[mesh]), int(model.mesh_vertadr[mesh])
            body = int(model.geom_bodyid[g])
            group = -1 if t in (HFIELD, PLANE) or body == 0 else body
            rows.append((group, int(g), t, int(has_bvh[g]), a, b, c, d, size))
        rows.sort(key=lambda r: (r[0], r[1]))
        items: list[list[int]] = []
        for j, r in enumerate(rows):
            if r[0] >= 0 and items and items[-1][0] == _ITEM_GROUP and rows[items[-1][1]][0] == r[0]:
                items[-1][2] += 1
            else:
                items.append([_ITEM_HFIELD if r[2] == HFIELD else _ITEM_PLANE if r[2] == PLANE else _ITEM_GROUP,
                              j, 1])
        self.geom_ids = np.array([r[1] for r in rows], dtype=np.int64)
        self._geoms = np.array([r[1:8] for r in rows], dtype=np.int64).reshape(-1, 7)
        self._sizes = np.array([r[8] for r in rows], dtype=np.float64).reshape(-1, 5)
        self._items = np.array(items, dtype=np.int64).reshape(-1, 3)
        self.tables = (self._geoms, self._sizes, self._items, hdata,
                       np.concatenate(blocks) if blocks else np.zeros((0, 2), dtype=np.float32),
                       np.ascontiguousarray(model.mesh_vert, dtype=np.float32).reshape(-1, 3),
                       np.ascontiguousarray(model.mesh_face, dtype=np.int32).reshape(-1, 3),
                       np.ascontiguousarray(model.bvh_aabb, dtype=np.float64).reshape(-1, 6),
                       np.ascontiguousarray(model.bvh_child, dtype=np.int32).reshape(-1, 2),
                       np.ascontiguousarray(model.bvh_nodeid, dtype=np.int32).reshape(-1))

    def cast(self, data: mujoco.MjData, pnt, vec, cutoff: float,
             geomid: np.ndarray | None = None, dist: np.ndarray | None = None,
             normal: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rays from `pnt` along the rows of `vec` (n, 3): geom ids (-1: no hit within
        `cutoff`), distances in units of |vec| (-1) and unit surface normals (0)."""
        vec = np.ascontiguousarray(vec, dtype=np.float64).reshape(-1, 3)
        n = vec.shape[0]
        geomid = np.empty(n, dtype=np.int32) if geomid is None else geomid
        dist = np.empty(n) if dist is None else dist
        normal = np.empty((n, 3)) if normal is None else normal.reshape(n, 3)
        _cast(np.ascontiguousarray(pnt, dtype=np.float64), vec, float(cutoff), *self.tables, data.geom_xpos,
              data.geom_xmat, geomid, dist, normal)
        return geomid, dist, normal
