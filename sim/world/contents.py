"""Site contents as MjSpec builders, and their ground-truth landing label.

Each `add_*` builder puts one kind of site content into an `MjSpec` at a
site centre (x, y) on ground height `ground_z` and returns a `Feature`: the
exact geometry it built (convex solids, vertical cylinders, the base surface
of a slope, flat tops a vehicle could stand on). Obstacle geoms are in
geomgroup 0 and collide, so the lidar sees them and the vehicle hits them.
Meshes get a body of their own (MuJoCo 4.0.1's `mj_multiRay` misses a mesh
that shares its body with other geoms).

`ground_truth_label` decides landable / not landable from those Features
and the vehicle's limits alone (the footprint read from the vehicle model by
`vehicle_footprint`, the thresholds of `AssessConfig`), on a 1 cm raster of
the true surface; it never looks at lidar data or at the assessor.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import mujoco
import numpy as np
import trimesh
from numba import njit
from scipy.spatial import ConvexHull

from perception.assess import AssessConfig, Footprint
from perception.landable import TOUCHDOWN_ALLOWANCE_M
from perception.pose import quat_from_rotvec, quat_from_yaw, quat_multiply, quat_to_matrix

OBSTACLE_GROUP = 0
# Where geometry alone cannot say which verdict is right: a 2 cm shift of the footprint flips the label,
# or the limit usage is within 10 % of 1. The perception suite accepts either verdict there; a scenario's
# declared bad site must lie outside it (`decisively_unlandable`).
INDETERMINATE_SHIFT_M = 0.02
INDETERMINATE_USAGE = 0.1
# A declared bad site must stay bad with every height limit raised by this: the assessor reads a marginal
# rubble step up to 6.6 mm low at 1-2 cm of range noise, 3.5 mm without noise (a peak between returns, the
# least of many candidates' readings); docs/perception.md, "Declared-bad sites in missions".
SENSED_HEIGHT_ALLOWANCE_M = 0.015
TRUTH_RASTER_M = 0.01       # surface samples: zone edges are placed to half of it
TRUTH_TOUCHDOWN_STRIDE = 2   # touchdown points every 2 samples (2 cm)
_COLOURS = {"crate": (0.55, 0.4, 0.22, 1), "rock": (0.5, 0.48, 0.45, 1), "slope": (0.45, 0.5, 0.35, 1),
            "ledge": (0.6, 0.6, 0.58, 1), "quad_frame": (0.2, 0.2, 0.22, 1), "quad_prop": (0.8, 0.8, 0.82, 1),
            "wall": (0.5, 0.45, 0.4, 1)}


# --------------------------------------------------------------------------
# Exact geometry of what was built
# --------------------------------------------------------------------------


# Hulls of the point sets seen lately, by their bytes: a site's contents are drawn once to be judged (a
# decisive draw) and again, from the same seed, into the world, so each rock and block is the same points
# twice. qhull and trimesh's hull are pure functions of them (same options), so their results are reused.
_SOLIDS: dict = {}
_ROCK_HULLS: dict = {}
MAX_HULLS = 512


def _remember(cache: dict, key, value) -> None:
    if len(cache) >= MAX_HULLS:
        cache.pop(next(iter(cache)))
    cache[key] = value


@dataclass(frozen=True)
class ConvexSolid:
    """Convex polytope {p : normals @ p + offsets <= 0} in world coordinates."""

    normals: np.ndarray
    offsets: np.ndarray
    # (x min, x max, y min, y max) of the vertices, a micrometre wider: no point outside it is under the solid
    xy_box: tuple[float, float, float, float] | None = field(default=None, compare=False)

    @classmethod
    def from_vertices(cls, vertices: np.ndarray) -> "ConvexSolid":
        vertices = np.ascontiguousarray(vertices, dtype=np.float64)
        key = (vertices.shape, vertices.tobytes())
        found = _SOLIDS.get(key)
        if found is None:
            eq = ConvexHull(vertices).equations
            lo, hi = vertices[:, :2].min(axis=0) - 1e-6, vertices[:, :2].max(axis=0) + 1e-6
            normals, offsets = eq[:, :3].copy(), eq[:, 3].copy()
            normals.flags.writeable = offsets.flags.writeable = False  # shared (`_SOLIDS`)
            found = cls(normals, offsets, (float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])))
            _remember(_SOLIDS, key, found)
        return found

    def top(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Height of the upper surface above (x, y); -inf outside the solid's shadow."""
        if self.xy_box is not None:
            # The points over the solid's box alone (the raster spans the whole site, a rubble block a few
            # cm): each point's height is the same arithmetic on that point whichever others are computed.
            x0, x1, y0, y1 = self.xy_box
            box = (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
            out = np.full(x.shape, -np.inf)
            if box.any():
                out[box] = self._top(x[box], y[box])
            return out
        return self._top(x, y)

    def _top(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        n, d = self.normals, self.offsets
        lhs = -(d[:, None] + n[:, :1] * x.ravel()[None, :] + n[:, 1:2] * y.ravel()[None, :])  # n_z z <= lhs
        up, down = n[:, 2] > 1e-9, n[:, 2] < -1e-9
        z_hi = np.min(lhs[up] / n[up, 2:3], axis=0)
        z_lo = np.max(lhs[down] / n[down, 2:3], axis=0) if down.any() else np.full(z_hi.shape, -np.inf)
        inside = np.all(lhs[~(up | down)] >= -1e-12, axis=0) & (z_hi >= z_lo)
        return np.where(inside, z_hi, -np.inf).reshape(x.shape)


@dataclass(frozen=True)
class VerticalCylinder:
    center: np.ndarray
    radius_m: float
    half_height_m: float

    def top(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        inside = np.hypot(x - self.center[0], y - self.center[1]) <= self.radius_m
        return np.where(inside, self.center[2] + self.half_height_m, -np.inf)


@dataclass(frozen=True)
class SlopeSurface:
    """The ground replaced by a plane through (center, z0) rising along `direction_rad`."""

    center_xy: np.ndarray
    z0: float
    slope_rad: float
    direction_rad: float

    @property
    def gradient(self) -> np.ndarray:
        """(dz/dx, dz/dy)."""
        return math.tan(self.slope_rad) * np.array([math.cos(self.direction_rad), math.sin(self.direction_rad)])

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        u = (x - self.center_xy[0]) * math.cos(self.direction_rad) + (y - self.center_xy[1]) * math.sin(self.direction_rad)
        return self.z0 + math.tan(self.slope_rad) * u


@dataclass(frozen=True)
class Feature:
    """What one builder put into the world."""

    kind: str
    solids: tuple = ()
    surface: SlopeSurface | None = None
    standing_tops_z: tuple[float, ...] = ()   # flat horizontal tops a vehicle could stand on
    params: dict = field(default_factory=dict)


# --------------------------------------------------------------------------
# Builders
# --------------------------------------------------------------------------


def add_crate(spec: mujoco.MjSpec, center_xy, ground_z: float, rng: np.random.Generator, *,
              size_m: tuple[float, float] = (0.4, 0.3), height_m: float = 0.3, offset_xy=(0.0, 0.0),
              yaw_rad: float | None = None) -> Feature:
    """A box (crate, case, block) standing on the ground; random yaw unless given."""
    yaw = rng.uniform(0.0, math.pi) if yaw_rad is None else yaw_rad
    pos = np.array([center_xy[0] + offset_xy[0], center_xy[1] + offset_xy[1], ground_z + 0.5 * height_m])
    half = np.array([0.5 * size_m[0], 0.5 * size_m[1], 0.5 * height_m])
    quat = quat_from_yaw(yaw)
    _box(spec.worldbody, pos, half, quat, "crate")
    return Feature("crate", (_box_solid(pos, half, quat),), standing_tops_z=(ground_z + height_m,),
                   params={"size_m": tuple(size_m), "height_m": height_m, "yaw_rad": yaw,
                           "offset_xy": tuple(offset_xy)})


def add_rocks(spec: mujoco.MjSpec, center_xy, ground_z: float, rng: np.random.Generator, *,
              count: int = 1, height_m: float = 0.2, width_factor: tuple[float, float] = (1.2, 2.5),
              max_width_m: float = 0.5, spread_m: float = 0.0, offset_xy=(0.0, 0.0), name: str = "rock") -> Feature:
    """`count` convex rocks (trimesh-generated) of top height `height_m` above the ground.

    Rocks are scattered uniformly within `spread_m` of the site centre plus
    `offset_xy`; each is a perturbed icosphere's convex hull, `width_factor`
    times as wide as high (at most `max_width_m`), sunk 15 % of its height
    into the ground.
    """
    solids = []
    for _ in range(count):
        width = min(rng.uniform(*width_factor) * height_m, max_width_m)
        rho, phi = spread_m * math.sqrt(rng.uniform()), rng.uniform(0.0, 2.0 * math.pi)
        xy = (center_xy[0] + offset_xy[0] + rho * math.cos(phi), center_xy[1] + offset_xy[1] + rho * math.sin(phi))
        solids.append(_add_rock(spec, xy, ground_z, rng, height_m, width / height_m, name))
    return Feature("rocks", tuple(solids), params={"count": count, "height_m": height_m,
                                                   "spread_m": spread_m, "offset_xy": tuple(offset_xy)})


def add_parked_quadrotor(spec: mujoco.MjSpec, center_xy, ground_z: float, rng: np.random.Generator, *,
                         offset_xy=(0.0, 0.0), yaw_rad: float | None = None, scale: float = 1.0) -> Feature:
    """A parked quad-X of primitives (the landsite airframe's shape, 450 mm class).

    Static, geomgroup 0: a copy of models/quadrotor.xml would carry geomgroup 3,
    which the lidar masks as its own vehicle.
    """
    yaw = rng.uniform(0.0, 2.0 * math.pi) if yaw_rad is None else yaw_rad
    origin = np.array([center_xy[0] + offset_xy[0], center_xy[1] + offset_xy[1], ground_z + 0.21 * scale])
    body = spec.worldbody.add_body(pos=origin, quat=quat_from_yaw(yaw))
    r_body = quat_to_matrix(quat_from_yaw(yaw))
    solids = []

    def box(center_local, half, local_yaw, colour):
        q = quat_from_yaw(local_yaw)
        c, h = np.asarray(center_local, float) * scale, np.asarray(half, float) * scale
        _box(body, c, h, q, colour)
        solids.append(_box_solid(origin + r_body @ c, h, quat_multiply(quat_from_yaw(yaw), q)))

    box((0, 0, 0), (0.08, 0.06, 0.03), 0.0, "quad_frame")
    box((0.1, 0, -0.065), (0.03, 0.03, 0.035), 0.0, "quad_frame")  # lidar housing
    arm = 0.225
    for k, angle in enumerate(np.radians([-45.0, 135.0, 45.0, -135.0])):
        tip = arm * np.array([math.cos(angle), math.sin(angle)])
        box((0.5 * tip[0], 0.5 * tip[1], 0.015), (0.5 * arm, 0.012, 0.012), angle, "quad_frame")
        prop = np.array([tip[0], tip[1], 0.035]) * scale
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.127 * scale, 0.004 * scale, 0], pos=prop,
                      rgba=_COLOURS["quad_prop"], group=OBSTACLE_GROUP)
        solids.append(VerticalCylinder(origin + r_body @ prop, 0.127 * scale, 0.004 * scale))
        foot = np.array([0.15 * np.sign(tip[0]), 0.15 * np.sign(tip[1]), -0.19]) * scale
        hip = np.array([0.07 * np.sign(tip[0]), 0.05 * np.sign(tip[1]), -0.03]) * scale
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[0.008 * scale, 0, 0], fromto=np.r_[hip, foot],
                      rgba=_COLOURS["quad_frame"], group=OBSTACLE_GROUP)
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.02 * scale, 0, 0], pos=foot,
                      rgba=_COLOURS["quad_frame"], group=OBSTACLE_GROUP)
        solids.append(VerticalCylinder(origin + r_body @ foot, 0.02 * scale, 0.02 * scale))
    return Feature("parked_quadrotor", tuple(solids),
                   params={"yaw_rad": yaw, "offset_xy": tuple(offset_xy), "scale": scale})


def add_slope_patch(spec: mujoco.MjSpec, center_xy, ground_z: float, rng: np.random.Generator, *,
                    slope_deg: float, direction_rad: float | None = None, half_size_m: float = 1.2) -> Feature:
    """A square ramp of `slope_deg`, rising along `direction_rad` (random unless given).

    Its top plane passes 1 cm above the ground at the patch's low edge, so
    the whole patch is above the pad; the site centre is at the patch centre.
    """
    direction = rng.uniform(0.0, 2.0 * math.pi) if direction_rad is None else direction_rad
    theta = math.radians(slope_deg)
    lift = half_size_m * math.tan(theta) + 0.01
    thickness = 0.2 + 2.0 * half_size_m * math.tan(theta)
    quat = quat_multiply(quat_from_yaw(direction), quat_from_rotvec(np.array([0.0, -theta, 0.0])))
    normal = quat_to_matrix(quat)[:, 2]
    top = np.array([center_xy[0], center_xy[1], ground_z + lift])
    half = np.array([half_size_m / math.cos(theta), half_size_m, 0.5 * thickness])
    _box(spec.worldbody, top - 0.5 * thickness * normal, half, quat, "slope")
    surface = SlopeSurface(np.asarray(center_xy, float), ground_z + lift, theta, direction)
    return Feature("slope", surface=surface,
                   params={"slope_deg": slope_deg, "direction_rad": direction, "half_size_m": half_size_m})


def add_rubble(spec: mujoco.MjSpec, center_xy, ground_z: float, rng: np.random.Generator, *,
               height_m: float, half_size_m: float = 0.8, cover_fraction: float = 0.3) -> Feature:
    """Rough rubble: tilted blocks and rocks of top height 0.4-1 x `height_m`.

    Pieces are 1.5-3 x as wide as high (at least 6 cm) and scattered
    uniformly over the square patch until they cover about `cover_fraction`.
    """
    solids, covered, area = [], 0.0, (2.0 * half_size_m) ** 2
    while covered < cover_fraction * area:
        h = rng.uniform(0.4, 1.0) * height_m
        w = max(0.06, rng.uniform(1.5, 3.0) * h)
        xy = np.asarray(center_xy) + rng.uniform(-half_size_m, half_size_m, 2)
        if len(solids) % 4 == 3:
            solids.append(_add_rock(spec, xy, ground_z, rng, h, w / h, "rubble"))
        else:
            half = np.array([0.5 * w, 0.5 * w * rng.uniform(0.5, 1.0), 0.5 * h])
            quat = quat_multiply(quat_from_yaw(rng.uniform(0, math.pi)),
                                 quat_from_rotvec(np.r_[rng.normal(0.0, 0.15, 2), 0.0]))
            corners = _box_corners(np.zeros(3), half, quat)
            # Lift the tilted block so its highest corner is at the drawn height; the rest sinks.
            pos = np.array([xy[0], xy[1], ground_z + h - corners[:, 2].max()])
            _box(spec.worldbody, pos, half, quat, "rock")
            solids.append(_box_solid(pos, half, quat))
        covered += w * w * 0.6
    return Feature("rubble", tuple(solids), params={"height_m": height_m, "half_size_m": half_size_m,
                                                    "pieces": len(solids)})


def add_ledge(spec: mujoco.MjSpec, center_xy, ground_z: float, rng: np.random.Generator, *,
              height_m: float, edge_offset_m: float = 0.0, direction_rad: float | None = None,
              size_m: float = 2.0) -> Feature:
    """A raised flat platform of `height_m`; its edge runs `edge_offset_m` from the site
    centre, perpendicular to `direction_rad` (random unless given), the platform beyond it."""
    direction = rng.uniform(0.0, 2.0 * math.pi) if direction_rad is None else direction_rad
    u = np.array([math.cos(direction), math.sin(direction)])
    c = np.asarray(center_xy, float) + (edge_offset_m + 0.5 * size_m) * u
    pos = np.array([c[0], c[1], ground_z + 0.5 * height_m])
    half = np.array([0.5 * size_m, 0.5 * size_m, 0.5 * height_m])
    quat = quat_from_yaw(direction)
    _box(spec.worldbody, pos, half, quat, "ledge")
    return Feature("ledge", (_box_solid(pos, half, quat),), standing_tops_z=(ground_z + height_m,),
                   params={"height_m": height_m, "edge_offset_m": edge_offset_m, "direction_rad": direction})


def add_wall(spec: mujoco.MjSpec, center_xy, ground_z: float, rng: np.random.Generator, *,
             distance_m: float, height_m: float, width_m: float = 2.0, thickness_m: float = 0.1,
             direction_rad: float | None = None) -> Feature:
    """A wall `distance_m` from the site centre (its near face), facing the centre: an occluder."""
    direction = rng.uniform(0.0, 2.0 * math.pi) if direction_rad is None else direction_rad
    c = np.asarray(center_xy, float) + (distance_m + 0.5 * thickness_m) * np.array([math.cos(direction), math.sin(direction)])
    pos = np.array([c[0], c[1], ground_z + 0.5 * height_m])
    half = np.array([0.5 * thickness_m, 0.5 * width_m, 0.5 * height_m])
    quat = quat_from_yaw(direction)
    _box(spec.worldbody, pos, half, quat, "wall")
    return Feature("wall", (_box_solid(pos, half, quat),),
                   params={"distance_m": distance_m, "height_m": height_m, "direction_rad": direction})


def _box(body, pos, half, quat, colour: str) -> None:
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=np.asarray(half, float), pos=np.asarray(pos, float),
                  quat=np.asarray(quat, float), rgba=_COLOURS[colour], group=OBSTACLE_GROUP)


def _box_corners(pos, half, quat) -> np.ndarray:
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    return np.asarray(pos, float) + (signs * half) @ quat_to_matrix(quat).T


def _box_solid(pos, half, quat) -> ConvexSolid:
    return ConvexSolid.from_vertices(_box_corners(pos, half, quat))


def _rock_hull(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """trimesh's convex hull of `vertices`: (its vertices, its faces), read-only (shared, `_ROCK_HULLS`)."""
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    key = (vertices.shape, vertices.tobytes())
    found = _ROCK_HULLS.get(key)
    if found is None:
        hull = trimesh.convex.convex_hull(vertices)
        found = (np.array(hull.vertices, dtype=np.float64), np.array(hull.faces))
        for a in found:
            a.flags.writeable = False
        _remember(_ROCK_HULLS, key, found)
    return found


def _add_rock(spec: mujoco.MjSpec, xy, ground_z: float, rng: np.random.Generator, height_m: float,
              width_factor: float, name: str) -> ConvexSolid:
    """One convex rock in its own body; returns its exact solid."""
    sphere = trimesh.creation.icosphere(subdivisions=1)
    vertices = sphere.vertices * rng.uniform(0.75, 1.0, (len(sphere.vertices), 1))
    vertices = vertices * np.array([width_factor, width_factor * rng.uniform(0.6, 1.0), 1.0])
    hull_vertices, hull_faces = _rock_hull(vertices)
    v = hull_vertices @ quat_to_matrix(quat_from_yaw(rng.uniform(0.0, math.pi))).T
    v *= height_m / (v[:, 2].max() - v[:, 2].min()) / 0.85  # 15 % of the rock is buried
    v[:, 2] -= v[:, 2].max() - height_m
    mesh_name = f"{name}{len(spec.meshes)}"
    spec.add_mesh(name=mesh_name, uservert=v.ravel(), userface=hull_faces.ravel())
    body = spec.worldbody.add_body(pos=[xy[0], xy[1], ground_z])
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh_name, rgba=_COLOURS["rock"],
                  group=OBSTACLE_GROUP)
    return ConvexSolid.from_vertices(v + np.array([xy[0], xy[1], ground_z]))


# --------------------------------------------------------------------------
# Vehicle limits and the ground-truth label
# --------------------------------------------------------------------------


def vehicle_footprint(model: mujoco.MjModel, margin_m: float = TOUCHDOWN_ALLOWANCE_M, root: str = "quadrotor",
                      feet: tuple[str, ...] = ("foot0", "foot1", "foot2", "foot3")) -> Footprint:
    """The vehicle's landing footprint from its feet and airframe geoms in `model`.

    Heights are taken relative to the plane through the feet bottoms with the
    vehicle level; every non-foot geom is sampled (boxes on their bottom
    face, capsules along their axis, cylinders on their rim) and sorted into
    inside / outside the feet ring by horizontal distance from the feet centre.
    """
    root_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, root)
    if root_id < 0:
        raise ValueError(f"vehicle_footprint: no body named {root!r}")
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    body_pos, body_rot = data.xpos[root_id], data.xmat[root_id].reshape(3, 3)
    foot_ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f) for f in feet]
    if min(foot_ids) < 0:
        raise ValueError(f"vehicle_footprint: the model lacks one of the feet geoms {feet}")

    def local(points):
        return (np.asarray(points) - body_pos) @ body_rot

    foot_centres = local(data.geom_xpos[foot_ids])
    foot_radius = float(np.max(model.geom_size[foot_ids, 0]))
    centre = foot_centres[:, :2].mean(axis=0)
    feet_radius = float(np.max(np.hypot(*(foot_centres[:, :2] - centre).T)))
    foot_bottom = float(np.min(foot_centres[:, 2])) - foot_radius

    # Parts over the feet annulus (the legs) are covered by the foot-step check.
    zones = Footprint(feet_radius, foot_radius, 1.0, feet_radius, 1.0, margin_m)
    inner, outer, extent = [], [], feet_radius + foot_radius
    vehicle = [g for g in range(model.ngeom)
               if model.body_rootid[model.geom_bodyid[g]] == root_id and g not in foot_ids]
    for g in vehicle:
        xy_r, bottom = _geom_samples(model, data, g, local)
        rho = np.hypot(xy_r[:, 0] - centre[0], xy_r[:, 1] - centre[1])
        extent = max(extent, float(np.max(rho + xy_r[:, 2])))
        clearance = bottom - foot_bottom
        inner.extend(clearance[rho < zones.belly_radius_m])
        outer.extend(clearance[rho > zones.feet_outer_radius_m])
    return Footprint(feet_radius_m=feet_radius, foot_radius_m=foot_radius,
                     belly_clearance_m=float(min(inner)) if inner else 1.0,
                     rotor_radius_m=extent, rotor_clearance_m=float(min(outer)) if outer else 1.0,
                     margin_m=margin_m)


def _geom_samples(model, data, g, local) -> tuple[np.ndarray, np.ndarray]:
    """Sample points of geom g in the vehicle frame: (k, 3) of x, y, horizontal radius; and bottom z (k,)."""
    size = model.geom_size[g]
    pos = data.geom_xpos[g]
    rot = data.geom_xmat[g].reshape(3, 3)
    kind = model.geom_type[g]
    t = np.linspace(-1.0, 1.0, 5)
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        gx, gy = np.meshgrid(t, t)
        pts = np.stack([gx.ravel() * size[0], gy.ravel() * size[1], -np.full(gx.size, size[2])], axis=1)
        pts = np.concatenate([pts, pts * np.array([1, 1, -1])])
        world, reach = pos + pts @ rot.T, np.zeros(len(pts))
    elif kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        axis = np.outer(np.linspace(-1.0, 1.0, 9) * size[1], rot[:, 2])
        world, reach = pos + axis, np.full(9, size[0])
    elif kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        a = np.linspace(0.0, 2.0 * np.pi, 48, endpoint=False)
        rim = np.stack([size[0] * np.cos(a), size[0] * np.sin(a), -np.full(48, size[1])], axis=1)
        world, reach = pos + rim @ rot.T, np.zeros(48)
    else:  # spheres, ellipsoids, meshes: their bounding sphere
        world, reach = pos[None, :], np.full(1, model.geom_rbound[g])
    p = local(world)
    return np.column_stack([p[:, 0], p[:, 1], reach]), p[:, 2] - reach


@dataclass(frozen=True)
class TruthLabel:
    landable: bool
    reason: str
    slope_deg: float
    max_height_m: float     # highest true surface above the base within the footprint reach
    limit_usage: float      # at the best touchdown point, the largest metric as a fraction of its limit
                            # (slope included): < 1 landable, > 1 not; near 1 the site sits on a limit


def ground_truth_label(features: list[Feature] | tuple[Feature, ...], center_xy, ground_z: float,
                       footprint: Footprint, config: AssessConfig = AssessConfig(),
                       height_allowance_m: float = 0.0) -> TruthLabel:
    """Landable iff some touchdown point within `shift_radius_m` of the centre (2 cm raster), standing on
    the base surface, a flat top or the top face of a solid big enough to hold the feet, passes the one
    definition of landable (`perception.landable.judge`, the assessor's own checks: feet, belly, rotors,
    drop-offs and pedestals, roughness, slope, the settled attitude) on the exact surface sampled every 1 cm, every height
    limit raised by `height_allowance_m` (`decisively_unlandable`)."""
    from perception.landable import judge, slope_deg_of

    t = _Touchdowns(features, center_xy, ground_z, footprint, config, height_allowance_m)
    names = {"max_step_m": "step under a foot", "max_drop_m": "drop under the footprint",
             "max_belly_height_m": "obstacle under the belly", "max_rotor_height_m": "obstacle under the rotors",
             "roughness_m": "roughness"}
    best = (math.inf, "", t.base_slope_deg)
    limits = t.limits
    for res, gradient in t.planes():
        slope_deg = float(slope_deg_of(gradient))
        verdict = judge(t.dx, t.dy, res, res, res, gradient, footprint, limits)
        # The slope is the plane's, the same for every touchdown on it: the reason names the rest first.
        others = np.max(np.stack([verdict.usage[c] for c in names]), axis=0)
        i = int(np.argmin(verdict.worst_usage))
        if verdict.worst_usage[i] < best[0]:
            worst = max(names, key=lambda c: verdict.usage[c][i])
            tilt = max(("slope_deg", "settled_tilt_deg"), key=lambda c: verdict.usage[c][i])
            if others[i] >= verdict.usage[tilt][i]:
                text = f"{names[worst]} {verdict.values[worst][i]:.3f} m > {getattr(limits, worst):.3f} m"
            elif tilt == "slope_deg":
                text = f"slope {slope_deg:.1f} deg > {config.max_slope_deg:.1f} deg"
            else:
                text = (f"settled tilt {verdict.values[tilt][i]:.1f} deg > {config.max_slope_deg:.1f} deg "
                        f"(slope {slope_deg:.1f} deg)")
            best = (float(verdict.worst_usage[i]), text, slope_deg)
    return TruthLabel(best[0] <= 1.0, "" if best[0] <= 1.0 else best[1], best[2], t.max_height_m, best[0])


class _Touchdowns:
    """The true surface around a site on the 1 cm raster and, per standing plane, the surface under every
    touchdown point (rows) as heights above that plane (`ground_truth_label`)."""

    def __init__(self, features, center_xy, ground_z: float, footprint: Footprint, config: AssessConfig,
                 height_allowance_m: float) -> None:
        from perception.assess import landable_limits

        center = np.asarray(center_xy, float)
        step = TRUTH_RASTER_M
        reach = footprint.radius_m + config.shift_radius_m
        g = np.arange(-math.ceil(reach / step), math.ceil(reach / step) + 1) * step
        gx, gy = np.meshgrid(center[0] + g, center[1] + g)
        surfaces = [f.surface for f in features if f.surface is not None]
        base = surfaces[0].height(gx, gy) if surfaces else np.full(gx.shape, float(ground_z))
        self.base_slope_deg = math.degrees(surfaces[0].slope_rad) if surfaces else 0.0
        flat = np.zeros(2)
        base_gradient = surfaces[0].gradient if surfaces else flat
        top = base.copy()
        for f in features:
            for solid in f.solids:
                top = np.maximum(top, solid.top(gx, gy))
        self.above = top - base
        # Standing planes, as heights above the base on the raster, with their gradients: the base itself, flat
        # tops, and (on flat ground) the top face of any solid wide enough to hold the feet ring (a big rubble
        # block): the assessor fits its plane to whatever surface is largest there, so the truth must ask too.
        self._levels = [(np.zeros_like(self.above), base_gradient)]
        if not surfaces:
            self._levels += [(np.full_like(self.above, z - ground_z), flat)
                             for z in sorted({z for f in features for z in f.standing_tops_z})]
            self._levels += _top_face_planes(features, gx, gy, top, ground_z, footprint, config)

        (self._keep, self.dx, self.dy, self._n, self._index, self._base,
         self._offsets) = _touchdown_layout(footprint, config.shift_radius_m, self.above.shape)
        self.limits = landable_limits(footprint, config).loosened(height_allowance_m, footprint)
        self.max_height_m = float(np.max(self.above))

    def planes(self):
        """(heights above the plane (touchdowns, samples), the plane's gradient (dz/dx, dz/dy)), plane by
        plane."""
        for level, gradient in self._levels:
            yield np.take((self.above - level).ravel(), self._index), gradient

    def plane_rows(self):
        """`planes` as `RasterRows` (the same numbers, read from the raster as they are needed)."""
        from perception.landable import RasterRows

        for level, gradient in self._levels:
            yield RasterRows(np.ascontiguousarray((self.above - level).ravel()), self._base, self._offsets), gradient


@functools.lru_cache(maxsize=8)
def _touchdown_layout(footprint: Footprint, shift_radius_m: float, raster_shape: tuple[int, int]):
    """(kept samples of the footprint's window, their dx, dy, the window's side, the samples of every touchdown
    as flat raster indices, and those as each touchdown's first index plus each sample's offset) of
    `_Touchdowns`: geometry alone, the same for every site and draw judged with
    this footprint and shift radius (a decisive draw builds two rasters a draw, of the 10 MB index each), so
    made once; read-only, as it is shared."""
    step = TRUTH_RASTER_M
    k = math.ceil(footprint.radius_m / step)
    s = np.arange(-k, k + 1) * step
    sx, sy = np.meshgrid(s, s)
    rho = np.hypot(sx, sy).ravel()
    keep = rho <= footprint.radius_m
    dx, dy = sx.ravel()[keep], sy.ravel()[keep]
    # Every touchdown point on the coarser touchdown raster within the shift radius, all at once.
    n = 2 * k + 1
    size = raster_shape[0] - n + 1
    offset = (size - 1) // 2
    o = (np.arange(size) - offset) * step
    on_stride = (np.arange(size) - offset) % TRUTH_TOUCHDOWN_STRIDE == 0
    allowed = ((np.hypot(*np.meshgrid(o, o)) <= shift_radius_m + 1e-9)
               & np.outer(on_stride, on_stride))
    # Each touchdown's samples as flat raster indices, in the order of its sliding window's kept samples
    # (touchdowns row-major): one gather per plane instead of the windows' copy and then the kept ones'.
    width = raster_shape[1]
    r0, c0 = np.nonzero(allowed)
    dr, dc = np.divmod(np.flatnonzero(keep), n)
    base, offsets = (r0 * width + c0).astype(np.int64), (dr * width + dc).astype(np.int64)
    index = base[:, None] + offsets[None, :]
    for a in (keep, dx, dy, index, base, offsets):
        a.flags.writeable = False
    return keep, dx, dy, n, index, base, offsets


def _top_face_planes(features, gx, gy, top, ground_z: float, footprint: Footprint, config: AssessConfig) -> list:
    """(height above the ground on the raster, gradient) of the top face of every solid whose top face is
    no steeper than 1.5 slope limits and holds a disc of the feet ring's inner radius."""
    from scipy import ndimage

    planes = []
    need = max(footprint.feet_radius_m - footprint.foot_radius_m, TRUTH_RASTER_M) / TRUTH_RASTER_M
    for f in features:
        if f.kind not in ("rubble", "rocks"):
            continue  # crates and ledges have flat tops (standing_tops_z); walls, quadrotors hold no feet
        for solid in f.solids:
            i = int(np.argmax(solid.normals[:, 2]))
            nx, ny, nz = solid.normals[i]
            slope_deg = math.degrees(math.acos(min(1.0, nz)))
            if nz <= 0.0 or slope_deg > 1.5 * config.max_slope_deg:
                continue
            plane = -(solid.offsets[i] + nx * gx + ny * gy) / nz
            face = np.isfinite(top) & (np.abs(top - plane) < 0.005)
            if face.any() and _inner_distance_reaches(face, need, ndimage):
                planes.append((plane - ground_z, np.array([-nx / nz, -ny / nz])))
    return planes


def _inner_distance_reaches(face: np.ndarray, need: float, ndimage) -> bool:
    """`_largest_inner_distance(face) >= need`, without the distance transform where the face's bounding box
    is too narrow for it: with a ring of empty cells on both sides along an axis (the box not cut by the
    raster's edge there), no cell is farther than (side - 1) / 2 of the ring from an empty cell (most rubble
    tops are smaller than the feet ring)."""
    rows, cols = np.flatnonzero(face.any(axis=1)), np.flatnonzero(face.any(axis=0))
    bound = math.inf
    for lo, hi, size in ((rows[0], rows[-1], face.shape[0]), (cols[0], cols[-1], face.shape[1])):
        if lo >= 1 and hi + 2 <= size:
            bound = min(bound, 0.5 * (hi - lo + 2))  # the ring's two rows or columns are hi - lo + 2 apart
    if bound < need:
        return False
    # A tilted block's plane also meets the ground along a strip, which widens the box to the raster: then
    # the distance to the nearest empty cell along each cell's own row and column bounds it (`_axis_bound`).
    r0, r1 = max(rows[0] - 1, 0), min(rows[-1] + 2, face.shape[0])
    c0, c1 = max(cols[0] - 1, 0), min(cols[-1] + 2, face.shape[1])
    if _axis_bound(np.ascontiguousarray(face[r0:r1, c0:c1])) < need:
        return False
    return _largest_inner_distance(face, ndimage) >= need


@njit(cache=True)
def _axis_bound(face):
    """The largest over the face's cells of the distance (cells) to the nearest empty cell in the same row or
    column, whichever is nearer (inf where neither has one): at least each cell's Euclidean distance to the
    nearest empty cell, so at least the distance transform's largest value."""
    rows, cols = face.shape
    along = np.full((rows, cols), np.inf)
    for i in range(rows):
        last = -np.inf
        for j in range(cols):
            if not face[i, j]:
                last = j
            along[i, j] = j - last
        last = np.inf
        for j in range(cols - 1, -1, -1):
            if not face[i, j]:
                last = j
            along[i, j] = min(along[i, j], last - j)
    best = 0.0
    for j in range(cols):
        last = -np.inf
        up = np.empty(rows)
        for i in range(rows):
            if not face[i, j]:
                last = i
            up[i] = i - last
        last = np.inf
        for i in range(rows - 1, -1, -1):
            if not face[i, j]:
                last = i
            if face[i, j]:
                best = max(best, min(along[i, j], up[i], last - i))
    return best


def _largest_inner_distance(face: np.ndarray, ndimage) -> float:
    """`distance_transform_edt(face).max()` on the face's bounding box and a ring of one cell (within the
    raster): every cell beyond that ring is farther from a face cell than the ring cell nearest it, so the
    same distances."""
    rows, cols = np.flatnonzero(face.any(axis=1)), np.flatnonzero(face.any(axis=0))
    r0, r1 = max(rows[0] - 1, 0), min(rows[-1] + 2, face.shape[0])
    c0, c1 = max(cols[0] - 1, 0), min(cols[-1] + 2, face.shape[1])
    return float(ndimage.distance_transform_edt(face[r0:r1, c0:c1]).max())


def decisively_unlandable(features, center_xy, ground_z: float, footprint: Footprint,
                          config: AssessConfig = AssessConfig()) -> bool:
    """Not landable by the assessor's own rules (`perception.landable`) for the bare airframe, its limit
    usage at least 1 + `INDETERMINATE_USAGE`, and no spot even the footprint's touchdown allowance
    (`footprint.margin_m`, at least 2 cm) beyond the shift circle with every height limit raised by
    `SENSED_HEIGHT_ALLOWANCE_M`: bad by more than noise, a touchdown error, the map's offset or the lidar's
    sampling of a peak can decide, so no sweep may find a landable spot there with margin."""
    import dataclasses

    bare = dataclasses.replace(footprint, margin_m=0.0)
    if _slope_alone_decides(features, bare, config):
        return True
    # As `ground_truth_label` would say (not landable, limit usage at least 1.1; then not landable wider and
    # with the allowance), asked only as far as the verdict needs: a touchdown point past the threshold by
    # one check is not judged by the rest, and a plane that has a point below it ends the question.
    if not _every_touchdown_exceeds(_Touchdowns(features, center_xy, ground_z, bare, config, 0.0), bare,
                                    1.0 + INDETERMINATE_USAGE, strict=False):
        return False
    beyond = max(INDETERMINATE_SHIFT_M, footprint.margin_m)
    wider = dataclasses.replace(config, shift_radius_m=config.shift_radius_m + beyond)
    return _every_touchdown_exceeds(_Touchdowns(features, center_xy, ground_z, bare, wider,
                                                SENSED_HEIGHT_ALLOWANCE_M), bare, 1.0, strict=True)


def _every_touchdown_exceeds(t: _Touchdowns, footprint: Footprint, threshold: float, strict: bool) -> bool:
    from perception.landable import all_exceed

    return all(all_exceed(t.dx, t.dy, res, res, res, gradient, footprint, t.limits, threshold, strict)
               for res, gradient in t.plane_rows())


def _slope_alone_decides(features, footprint: Footprint, config: AssessConfig) -> bool:
    """True when a ramp's slope alone makes both checks of `decisively_unlandable` fail the site, so the two
    rasters need not be judged: with a surface, `ground_truth_label` stands every touchdown on that one
    plane, each touchdown's worst usage is at least the slope's (`judge` takes the maximum over the checks,
    the slope's usage being the same number for all), and the height allowance leaves the slope limit as
    it is. The same division as `judge`, so the same verdict bit for bit."""
    from perception.assess import landable_limits
    from perception.landable import slope_deg_of

    surfaces = [f.surface for f in features if f.surface is not None]
    if not surfaces:
        return False
    limit = landable_limits(footprint, config).slope_deg
    if not limit > 0:
        return False
    usage = float(slope_deg_of(surfaces[0].gradient) / limit)
    return usage >= 1.0 + INDETERMINATE_USAGE
