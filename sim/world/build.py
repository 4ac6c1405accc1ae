"""The mission world, composed with `mujoco.MjSpec` from a scenario.

Terrain: the world geometry's height grid (`sim/world/geometry.py`) as
height-field tiles (a tile's ray cost grows with its own z range, so the map
is cut into tiles), level pads at the base and the sites; on hills and
heightmap worlds each tile wears its piece of a texture baked from the
heights (`sim/world/texture.py`: hillshade, height tint, contours), flat
worlds a checker. Structures of the world geometry: boxes and cylinders in geomgroup `STRUCTURE_GROUP`, named `structure_<name>`;
an indoor ceiling is a slab in `CEILING_GROUP`, which collides and reflects
the lidar but which the video's cameras do not draw (it would hide the
vehicle). The vehicle: `models/quadrotor.xml`
as the root of the spec (names unprefixed). Site contents per the scenario's truth:
`sim/world/contents.py`. The ground robot (`sim/physics/rover.py`) waits at
the goal, or the free point nearest it (`start_xy`). Markers (site rings, base pad, goal flag) are visual
only: geomgroup 4, contype = conaffinity = 0, so they neither collide nor
return lidar hits; only a world to be drawn carries them (`markers`): their
246 geoms at 10 sites cost `mj_kinematics` a fifth of every step. Cameras: `chase` (tracks the vehicle) and `overview`.

Everything is a pure function of the scenario and its seed, so the same
scenario compiles to the same model, byte for byte.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from planner.ground import GroundGrid
from sim.physics.vehicle import FEET, ROOT_BODY, VEHICLE_XML, Vehicle
from sim.world.geometry import (CEILING_THICKNESS_M, MapGeometry, Structure, Terrain, blocked_pads,
                                build_world_geometry, ground_grid)
from sim.world.instance import truthless_key
from sim.world.scenario import Scenario, ScenarioError
from sim.world.texture import TerrainTexture, bake_terrain_texture

MARKER_GROUP = 4
STRUCTURE_GROUP = 1
# The lidar sees geomgroup 5 (its ray-only group); renderers leave it off.
CEILING_GROUP = 5
STRUCTURE_PREFIX = "structure_"
CEILING_NAME = "ceiling"

_SITE_COLOURS = ((0.95, 0.75, 0.1), (0.2, 0.6, 0.95), (0.85, 0.3, 0.85),
                 (0.3, 0.85, 0.5), (0.95, 0.45, 0.2), (0.6, 0.6, 0.95))


@dataclass
class World:
    """A compiled mission world: `geometry` is what it was built from (the world geometry).
    `site_ground_m[i]` is the centre of site i's pad on the ground."""

    scenario: Scenario
    geometry: MapGeometry
    model: mujoco.MjModel
    data: mujoco.MjData
    base_ground_m: np.ndarray
    site_ground_m: np.ndarray
    foot_geom_ids: frozenset[int]
    vehicle_geom_ids: frozenset[int]
    vehicle_body_id: int
    rest_height_m: float  # CoM height above flat ground when standing on the feet
    rotor_disc_area_m2: float  # one propeller disc (geom prop0)
    structure_geom_ids: frozenset[int]  # structures and the ceiling
    rover_body_id: int = -1  # the ground robot waiting at the goal (-1: rover off)
    _rover_collision: tuple[np.ndarray, np.ndarray] | None = None  # its geoms' contype, conaffinity

    @property
    def terrain(self) -> Terrain:
        return self.geometry.terrain

    def height_at(self, xy) -> float:
        return self.terrain.height_at(xy)

    def rover_parked(self, parked: bool) -> None:
        """Park the rover (no contacts, its weight carried) or release it onto the terrain.

        A rover standing on a height field costs as much collision work per
        physics step as the flight itself; parked until its drive begins, it
        costs nothing and stays exactly where it stands (no force, no motion).
        """
        if self.rover_body_id < 0:
            return
        m = self.model
        bodies = np.flatnonzero(m.body_rootid == self.rover_body_id)
        geoms = np.flatnonzero(np.isin(m.geom_bodyid, bodies))
        if self._rover_collision is None:
            self._rover_collision = (m.geom_contype[geoms].copy(), m.geom_conaffinity[geoms].copy())
        contype, conaffinity = self._rover_collision
        m.geom_contype[geoms] = 0 if parked else contype
        m.geom_conaffinity[geoms] = 0 if parked else conaffinity
        m.body_gravcomp[bodies] = 1.0 if parked else 0.0

    def reset(self) -> None:
        """Vehicle standing on the base pad, motors off, facing the goal; the rover parked at its start."""
        self.rover_parked(True)
        mujoco.mj_resetData(self.model, self.data)
        goal = np.asarray(self.scenario.goal_xy) - self.base_ground_m[:2]
        # 2 mm above the pad: the feet settle onto it instead of starting in penetration.
        standing = self.base_ground_m + [0.0, 0.0, self.rest_height_m + 0.002]
        Vehicle(self.model, self.data).place(self.data, standing, yaw_rad=math.atan2(goal[1], goal[0]),
                                             motors_hover=False)

    def footprint(self, margin_m: float | None = None):
        """The vehicle's landing geometry for the assessor (margin: the touchdown allowance unless given)."""
        from perception.landable import TOUCHDOWN_ALLOWANCE_M
        from sim.world.contents import vehicle_footprint

        return vehicle_footprint(self.model, margin_m=TOUCHDOWN_ALLOWANCE_M if margin_m is None else margin_m)

    def model_bytes(self) -> bytes:
        buf = np.zeros(mujoco.mj_sizeModel(self.model), dtype=np.uint8)
        mujoco.mj_saveModel(self.model, None, buf)
        return buf.tobytes()


@dataclass(frozen=True)
class CompiledWorld:
    """A compiled world model before a World is made of it: `world_from` gives each flight its own copy."""

    model: mujoco.MjModel
    base_ground_m: np.ndarray
    site_ground_m: np.ndarray


def build_world(scenario: Scenario, geometry: MapGeometry | None = None, memo: "BuildMemo | None" = None,
                markers: bool = True) -> World:
    """The scenario's World. `memo` (`BuildMemo`) keeps what a builder may reuse for the next world of the same
    instance (campaigns, `sim/campaign/reuse.py`); the world is the same bit for bit with or without it.
    `markers`: with the visual-only markers a video draws (a world flown undrawn leaves them out; nothing
    simulated or sensed differs)."""
    geometry = geometry or build_world_geometry(scenario)
    return world_from(scenario, geometry, compile_world(scenario, geometry, memo, markers))


def compile_world(scenario: Scenario, geometry: MapGeometry, memo: "BuildMemo | None" = None,
                  markers: bool = True) -> CompiledWorld:
    terrain = geometry.terrain
    # The vehicle file is the root of the spec, so every vehicle name, default
    # class, option and keyframe stays exactly as authored (what attaching
    # with an empty prefix would give, without its save-ambiguity warning).
    if not VEHICLE_XML.is_file():
        raise FileNotFoundError(f"vehicle model {VEHICLE_XML} is missing")
    spec = mujoco.MjSpec.from_file(str(VEHICLE_XML))
    spec.modelname = f"landsite_{scenario.name}"
    _set_options(spec, scenario)
    _add_visual_assets(spec)
    _add_atmosphere(spec, scenario)
    _add_terrain(spec, terrain, scenario)
    _add_structures(spec, geometry, scenario)

    base_ground = np.array([*scenario.base_xy, terrain.height_at(scenario.base_xy)])
    site_ground = np.array([[*s.xy, terrain.height_at(s.xy)] for s in scenario.sites])
    _add_site_contents(spec, scenario, site_ground, None if memo is None else memo.decisive_seeds)
    if markers:
        _add_markers(spec, scenario, terrain, base_ground, site_ground)
    _add_rover(spec, scenario, geometry, memo)
    _add_cameras(spec, scenario, geometry)
    return CompiledWorld(spec.compile(), base_ground, site_ground)


def world_from(scenario: Scenario, geometry: MapGeometry, compiled: CompiledWorld, copy_model: bool = False) -> World:
    """A World (fresh MjData, standing on the base pad) of a compiled model; with `copy_model`, of its own
    copy of the model (the mission changes a model's rover collision flags), so `compiled` can serve again."""
    import copy

    model = copy.copy(compiled.model) if copy_model else compiled.model
    data = mujoco.MjData(model)
    body_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, ROOT_BODY)
    vehicle_geoms = frozenset(int(g) for g in np.flatnonzero(model.geom_bodyid == body_id))
    feet = frozenset(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in FEET)
    prop_radius_m = model.geom_size[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "prop0")][0]
    structure_geoms = frozenset(g for g in range(model.ngeom) if model.geom(g).name.startswith(STRUCTURE_PREFIX)
                                or model.geom(g).name == CEILING_NAME)
    world = World(scenario, geometry, model, data, compiled.base_ground_m.copy(), compiled.site_ground_m.copy(),
                  feet, vehicle_geoms, body_id, Vehicle(model, data).rest_height_m,
                  float(math.pi * prop_radius_m ** 2), structure_geoms)
    world.rover_body_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "rover/rover")
    world.reset()
    return world


@dataclass
class BuildMemo:
    """What the world builder may keep between the worlds of one instance (same terrain, structures and site
    places; other truths): each a pure function of its inputs, which are the keys."""

    # (builder, parameters, seed prefix, place, footprint, assess config) -> the first decisive seed (or None)
    decisive_seeds: dict = field(default_factory=dict)
    # (scenario without its truths and plans) -> where the rover waits
    rover_start: dict = field(default_factory=dict)


def _set_options(spec: mujoco.MjSpec, scenario: Scenario) -> None:
    # Wind is a drag force applied by sim/physics/flight.py, so the model has no air of its own.
    extent = float(max(scenario.world.size_m))
    spec.stat.extent = extent
    spec.stat.center = [0.0, 0.0, 0.0]
    spec.visual.map.znear = 0.01
    spec.visual.map.zfar = 4.0
    spec.visual.global_.offwidth = 1920
    spec.visual.global_.offheight = 1080
    spec.visual.quality.shadowsize = 0


def _add_visual_assets(spec: mujoco.MjSpec) -> None:
    spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
                     rgb1=[0.55, 0.7, 0.9], rgb2=[0.95, 0.97, 1.0], width=256, height=256)
    spec.add_texture(name="ground", type=mujoco.mjtTexture.mjTEXTURE_2D,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
                     rgb1=[0.42, 0.5, 0.32], rgb2=[0.38, 0.46, 0.29], width=256, height=256)
    spec.add_material(name="ground", textures=["", "ground"], texrepeat=[8, 8], reflectance=0.0)
    spec.add_material(name="pad", rgba=[0.55, 0.55, 0.58, 1.0])
    spec.add_material(name="structure_box", rgba=[0.72, 0.68, 0.62, 1.0], specular=0.1)
    spec.add_material(name="structure_cylinder", rgba=[0.45, 0.33, 0.22, 1.0], specular=0.05)
    spec.add_material(name="ceiling", rgba=[0.8, 0.8, 0.8, 0.3])
    spec.add_material(name="marker_base", rgba=[0.95, 0.95, 0.95, 0.9])
    spec.add_material(name="marker_goal", rgba=[0.9, 0.1, 0.1, 1.0])
    for i, rgb in enumerate(_SITE_COLOURS):
        spec.add_material(name=f"marker_site{i}", rgba=[*rgb, 0.9])
    # From the baked hillshade's sun (sim/world/texture.py), so structures and terrain agree.
    spec.worldbody.add_light(name="sun", pos=[0, 0, 200], dir=[0.5, -0.5, -0.7071],
                             type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
                             diffuse=[0.7, 0.7, 0.7], ambient=[0.25, 0.25, 0.25], specular=[0.1, 0.1, 0.1],
                             castshadow=False)


def _add_terrain(spec: mujoco.MjSpec, terrain: Terrain, scenario: Scenario) -> None:
    """Height-field tiles sharing their edge rows, so the surface is continuous."""
    z = terrain.heights_m
    ny, nx = z.shape
    res = terrain.resolution_m
    step = max(2, int(round(scenario.world.tile_m / res)))
    x0, y0 = terrain.origin_xy_m
    texture = bake_terrain_texture(terrain, scenario) if scenario.world.terrain != "flat" else None
    for ty, iy0 in enumerate(range(0, ny - 1, step)):
        for tx, ix0 in enumerate(range(0, nx - 1, step)):
            iy1, ix1 = min(iy0 + step, ny - 1), min(ix0 + step, nx - 1)
            tile = z[iy0:iy1 + 1, ix0:ix1 + 1]
            lo, hi = float(tile.min()), float(tile.max())
            span = max(hi - lo, 1e-3)
            name = f"terrain_{tx}_{ty}"
            spec.add_hfield(name=name,
                            size=[0.5 * (ix1 - ix0) * res, 0.5 * (iy1 - iy0) * res, span, 1.0],
                            nrow=tile.shape[0], ncol=tile.shape[1],
                            userdata=((tile - lo) / span).ravel().tolist())
            spec.worldbody.add_geom(
                name=name, type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname=name,
                pos=[x0 + 0.5 * (ix0 + ix1) * res, y0 + 0.5 * (iy0 + iy1) * res, lo],
                material=_add_tile_material(spec, name, texture, ix0, ix1, iy0, iy1), group=0,
                friction=[1.0, 0.01, 0.001])


def _add_tile_material(spec: mujoco.MjSpec, name: str, texture: TerrainTexture | None,
                       ix0: int, ix1: int, iy0: int, iy1: int) -> str:
    """The baked terrain texture over one tile (`sim/world/texture.py`); the
    checker without one (flat worlds). A 2-D texture spans its height-field
    geom once, so each tile gets its own piece of the map's texture."""
    if texture is None:
        return "ground"
    texels = texture.tile(ix0, ix1, iy0, iy1)
    tex = spec.add_texture(name=name, type=mujoco.mjtTexture.mjTEXTURE_2D, width=texels.shape[1],
                           height=texels.shape[0], nchannel=3)
    tex.data = texels.tobytes()
    # No specular: a shine on the ground would wash out the baked shading.
    spec.add_material(name=name, textures=["", name], texrepeat=[1, 1], specular=0.0, shininess=0.0,
                      reflectance=0.0)
    return name


def _add_atmosphere(spec: mujoco.MjSpec, scenario: Scenario) -> None:
    """Fog towards the horizon colour for depth (drawn by the video's 3D views,
    not by the overview map), starting 25 m out and complete at the map's far
    side; the skybox's horizon band (haze) is the same colour, so the far
    terrain fades into the sky instead of ending at an edge. Indoors (a
    ceiling) a hall's few tens of metres show no haze, and a grey-blue wash
    would only dim it: the fog starts beyond the far clip plane."""
    extent = float(max(scenario.world.size_m))
    horizon = [0.80, 0.86, 0.92, 1.0]
    spec.visual.rgba.fog = horizon
    spec.visual.rgba.haze = horizon
    spec.visual.map.haze = 0.3
    if scenario.world.ceiling_m is not None:
        spec.visual.map.fogstart, spec.visual.map.fogend = 2.0 * spec.visual.map.zfar, 3.0 * spec.visual.map.zfar
    else:
        spec.visual.map.fogstart, spec.visual.map.fogend = min(25.0 / extent, 0.5), 1.5


def _add_structures(spec: mujoco.MjSpec, geometry: MapGeometry, scenario: Scenario) -> None:
    unmapped = {cfg.name for cfg in scenario.structures if not cfg.in_prior}
    if unmapped:  # structures the prior map lacks (issue 29) show in their own colour on the video
        spec.add_material(name="structure_unmapped", rgba=[0.95, 0.55, 0.1, 1.0], specular=0.1)
    for s in geometry.structures:
        geom = _structure_geom(spec.worldbody, s)
        if s.name in unmapped:
            geom.material = "structure_unmapped"
    if geometry.ceiling_m is not None:
        hx, hy = scenario.world.half_extent_m
        spec.worldbody.add_geom(name=CEILING_NAME, type=mujoco.mjtGeom.mjGEOM_BOX,
                                pos=[0.0, 0.0, geometry.ceiling_m + 0.5 * CEILING_THICKNESS_M],
                                size=[hx, hy, 0.5 * CEILING_THICKNESS_M], material="ceiling", group=CEILING_GROUP)


def _structure_geom(body, s: Structure):
    quat = np.zeros(4)
    mujoco.mju_axisAngle2Quat(quat, np.array([0.0, 0.0, 1.0]), s.yaw_rad)
    if s.shape == "box":
        kind, size = mujoco.mjtGeom.mjGEOM_BOX, [*s.half_xy_m, s.half_height_m]
    else:
        kind, size = mujoco.mjtGeom.mjGEOM_CYLINDER, [s.half_xy_m[0], s.half_height_m, 0.0]
    return body.add_geom(name=f"{STRUCTURE_PREFIX}{s.name}", type=kind, pos=s.center_m.tolist(), quat=quat.tolist(),
                         size=size, material=f"structure_{s.shape}", group=STRUCTURE_GROUP,
                         friction=[1.0, 0.01, 0.001])


# What a blocked site holds: obstacles clearly too big to land on or beside.
_BLOCKED_PARAMS = {
    "parked_quadrotor": {},
    "crate": {"size_m": (0.6, 0.4), "height_m": 0.4},
    "rocks": {"count": 4, "height_m": 0.25, "spread_m": 0.6},
}
MAX_TRUTH_DRAWS = 20


def _add_site_contents(spec: mujoco.MjSpec, scenario: Scenario, site_ground: np.ndarray,
                       decisive_seeds: dict | None = None) -> None:
    """Obstacles per each site's truth, each site with its own seeded generator.

    A declared bad site must be decisively bad (`contents.decisively_unlandable`): random placement
    can leave a landable spot (a gap in the rubble), and rubble or a slope just over a limit is
    decided by a few mm of noise, so the vehicle would land on a "rough" site about as often as not.
    Each draw is checked with the geometric truth label of `sim/world/contents.py` and redrawn (next seed
    in a fixed sequence) until it is bad by more than that; if no draw is, the scenario is an input
    error naming the smallest value of its key that works. `decisive_seeds` (a dict) remembers the seed
    found for the same contents at the same place: another truth draw of an instance often puts the same
    obstacle on a site again, and the two planners of one draw fly the same world.
    """
    if all(site.truth == "clear" for site in scenario.sites):
        return
    from perception.assess import AssessConfig
    from sim.world import contents

    footprint = _vehicle_footprint()
    assess = AssessConfig(**dict(scenario.assess_overrides))
    for i, (site, ground) in enumerate(zip(scenario.sites, site_ground)):
        if site.truth == "clear":
            continue
        xy, ground_z = (float(ground[0]), float(ground[1])), float(ground[2])
        builder, params, key = _site_builder(site)
        prefix = [scenario.seed, 0x517E, i]
        memo_key = (builder.__name__, repr(sorted(params.items())), tuple(prefix), xy, ground_z, repr(assess))
        if decisive_seeds is not None and memo_key in decisive_seeds:
            seed = decisive_seeds[memo_key]
        else:
            seed = _decisive_draw(builder, params, prefix, xy, ground_z, footprint, assess)
            if decisive_seeds is not None:
                decisive_seeds[memo_key] = seed
        if seed is None:
            why = _too_mild(site, key, builder, params, xy, ground_z, footprint, assess, prefix)
            raise ScenarioError(f"{scenario.source}: sites[{i}].{why}")
        builder(spec, xy, ground_z, np.random.default_rng(seed), **params)


@functools.cache
def _vehicle_footprint():
    """The bare vehicle's footprint (models/quadrotor.xml does not change while a process runs)."""
    from sim.world import contents

    return contents.vehicle_footprint(mujoco.MjModel.from_xml_path(str(VEHICLE_XML)))


def _site_builder(site):
    """The builder, its parameters and the scenario key that sets its severity (None for blocked)."""
    from sim.world import contents

    if site.truth == "blocked":
        return ({"parked_quadrotor": contents.add_parked_quadrotor, "crate": contents.add_crate,
                 "rocks": contents.add_rocks}[site.obstacle], _BLOCKED_PARAMS[site.obstacle], None)
    if site.truth == "slope":
        return contents.add_slope_patch, {"slope_deg": site.slope_deg}, "slope_deg"
    return contents.add_rubble, {"height_m": site.rubble_m}, "rubble_m"


def _decisive_draw(builder, params, seed_prefix, xy, ground_z, footprint, assess):
    """The first seed of the fixed sequence whose draw is decisively unlandable, or None."""
    from sim.world import contents

    for draw in range(MAX_TRUTH_DRAWS):
        seed = [*seed_prefix, draw]
        feature = builder(mujoco.MjSpec(), xy, ground_z, np.random.default_rng(seed), **params)
        if contents.decisively_unlandable([feature], xy, ground_z, footprint, assess):
            return seed
    return None


# The severity keys are searched upward in these steps for the smallest value that works (error text only).
_SEVERITY_STEP = {"rubble_m": 0.01, "slope_deg": 0.5}
_SEVERITY_MAX = {"rubble_m": 1.0, "slope_deg": 60.0}


def _too_mild(site, key, builder, params, xy, ground_z, footprint, assess, seed_prefix) -> str:
    from sim.world.contents import SENSED_HEIGHT_ALLOWANCE_M

    what = (f"{MAX_TRUTH_DRAWS} draws of {site.truth!r} contents are all landable, within 10 % of a limit or "
            f"within {100 * SENSED_HEIGHT_ALLOWANCE_M:g} cm of a height limit")
    if key is None:
        return f"truth: {what}"
    name = "height_m" if key == "rubble_m" else key
    value = params[name]
    if key == "slope_deg":
        # A ramp's usage is its slope over the limit whatever the draw: start the search where it can work.
        from sim.world.contents import INDETERMINATE_USAGE

        step = _SEVERITY_STEP[key]
        value = max(value, math.floor(assess.max_slope_deg * (1.0 + INDETERMINATE_USAGE) / step) * step - step)
    while value < _SEVERITY_MAX[key]:
        value = round(value + _SEVERITY_STEP[key], 6)
        if _decisive_draw(builder, {**params, name: value}, seed_prefix, xy, ground_z, footprint, assess):
            return f"{key}: {params[name]:g} is not decisively bad ({what}); the smallest that works is {value:g}"
    return f"{key}: {what}"


def _add_rover(spec: mujoco.MjSpec, scenario: Scenario, geometry: MapGeometry, memo: BuildMemo | None = None) -> None:
    """models/rover.xml, standing at the goal (or the free point nearest it) facing the map centre,
    names prefixed `rover/`. Its geoms are in the vehicle group 3: the lidar does not see it, the
    video draws it."""
    if not scenario.rover.enabled:
        return
    from sim.physics.rover import ROVER_BODY, ROVER_PREFIX, ROVER_XML, WHEEL_RADIUS_M  # loads its drive's kernel

    rover = mujoco.MjSpec.from_file(str(ROVER_XML))
    terrain = geometry.terrain
    if memo is None:
        goal = rover_start_xy(scenario, geometry)
    else:
        # Where the rover waits depends on the prior ground and the pads, never on what stands on them.
        key = truthless_key(scenario)
        if key not in memo.rover_start:
            memo.rover_start[key] = rover_start_xy(scenario, geometry)
        goal = memo.rover_start[key]
    yaw = math.atan2(-goal[1], -goal[0]) if np.linalg.norm(goal) > 1e-6 else 0.0
    quat = np.zeros(4)
    mujoco.mju_axisAngle2Quat(quat, np.array([0.0, 0.0, 1.0]), yaw)
    # 2 mm up: the wheels settle onto the terrain instead of starting in it.
    frame = spec.worldbody.add_frame(pos=[*goal, terrain.height_at(goal) + WHEEL_RADIUS_M + 0.002],
                                     quat=quat.tolist())
    # Gravity compensation exists in the model only if some body has it at compile
    # time: World.rover_parked switches it on and off.
    for body in rover.bodies[1:]:  # all but the rover file's own world body
        body.gravcomp = 1.0
    frame.attach_body(rover.body(ROVER_BODY), ROVER_PREFIX, "")


# A goal at a building's door or on a wall: the rover waits at the nearest free point, at most this far.
MAX_START_OFFSET_M = 10.0
# Kept beyond the inflation when picking that point (the grid's clearance is approximate there).
START_MARGIN_M = 0.1
# The rover waits this much further from every landing area than its pad radius, so its
# drive can keep clear of the contents of every pad near it (they may spill past the pad).
START_PAD_MARGIN_M = 1.0


def start_xy(scenario: Scenario, grid: GroundGrid, inflation_m: float) -> np.ndarray:
    """The goal where the rover fits there, else the nearest grid cell where it does (a goal at a door).
    It waits off every landing area: a site's contents are on no map of the geometry, and it must not
    start inside them."""
    from scipy import ndimage

    from sim.physics.rover import rover_radius_m

    grid = blocked_pads(grid, [s.xy for s in scenario.sites], scenario.world.pad_radius_m + START_PAD_MARGIN_M)
    goal = np.asarray(scenario.goal_xy, float)
    clearance = (ndimage.distance_transform_edt(~grid.blocked) - 0.5) * grid.cell_m if grid.blocked.any() \
        else np.full(grid.blocked.shape, np.inf)
    ij = np.round((goal - grid.origin_xy_m) / grid.cell_m).astype(int)[::-1]
    ij = np.clip(ij, 0, np.array(grid.blocked.shape) - 1)
    fits = clearance >= inflation_m + START_MARGIN_M
    if fits[tuple(ij)]:
        return goal
    iy, ix = np.nonzero(fits)
    if len(iy) == 0:
        raise ScenarioError(f"{scenario.source}: goal.xy: the rover fits nowhere on the map")
    xy = np.column_stack([ix, iy]) * grid.cell_m + grid.origin_xy_m
    k = int(np.argmin(np.linalg.norm(xy - goal, axis=1)))
    if np.linalg.norm(xy[k] - goal) > MAX_START_OFFSET_M:
        slope_deg = _steepest_around_deg(grid, goal, scenario.rover.max_slope_deg)
        if slope_deg is not None:
            raise ScenarioError(f"{scenario.source}: goal.xy: the ground within {MAX_START_OFFSET_M:g} m of the "
                                f"goal is too steep for the rover to wait on ({slope_deg:.1f} deg at the goal, "
                                f"rover.max_slope_deg {scenario.rover.max_slope_deg:g})")
        raise ScenarioError(f"{scenario.source}: goal.xy: the rover (radius {rover_radius_m():.2f} m + "
                            f"rover.clearance_m) has no room within {MAX_START_OFFSET_M:g} m of the goal")
    return xy[k]


def _steepest_around_deg(grid: GroundGrid, goal: np.ndarray, max_slope_deg: float) -> float | None:
    """The terrain's slope at the goal when slope is what blocks most of the ground near it (else None:
    structures, pads or the map's edge leave no room)."""
    from planner.ground import steep_cells

    steep = steep_cells(grid.heights_m, grid.cell_m, max_slope_deg)
    ny, nx = steep.shape
    x = grid.origin_xy_m[0] + np.arange(nx) * grid.cell_m
    y = grid.origin_xy_m[1] + np.arange(ny) * grid.cell_m
    near = np.hypot(x[None, :] - goal[0], y[:, None] - goal[1]) <= MAX_START_OFFSET_M
    if not near.any() or steep[near].mean() < 0.5:
        return None
    gy, gx = np.gradient(np.asarray(grid.heights_m, float), grid.cell_m)
    i = int(np.clip(round((goal[1] - grid.origin_xy_m[1]) / grid.cell_m), 0, ny - 1))
    j = int(np.clip(round((goal[0] - grid.origin_xy_m[0]) / grid.cell_m), 0, nx - 1))
    return math.degrees(math.atan(math.hypot(gx[i, j], gy[i, j])))


def rover_start_xy(scenario: Scenario, geometry: MapGeometry) -> np.ndarray:
    """Where the world places the rover (`start_xy` on the world geometry's grid)."""
    from sim.physics.rover import rover_radius_m

    rc = scenario.rover
    return start_xy(scenario, ground_grid(geometry, rc.path_cell_m, rc.max_slope_deg), rover_radius_m() + rc.clearance_m)


def _marker_geom(body, **kw):
    return body.add_geom(group=MARKER_GROUP, contype=0, conaffinity=0, density=0.0, **kw)


def _add_markers(spec: mujoco.MjSpec, scenario: Scenario, terrain: Terrain, base_ground, site_ground) -> None:
    wb = spec.worldbody
    r = scenario.world.pad_radius_m
    for i, ground in enumerate(site_ground):
        material = f"marker_site{i % len(_SITE_COLOURS)}"
        segments = 24
        for k in range(segments):
            a0, a1 = 2 * math.pi * k / segments, 2 * math.pi * (k + 1) / segments
            p0 = ground + [r * math.cos(a0), r * math.sin(a0), 0.03]
            p1 = ground + [r * math.cos(a1), r * math.sin(a1), 0.03]
            _marker_geom(wb, name=f"marker_{scenario.sites[i].name}_{k}", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                         fromto=[*p0, *p1], size=[0.1, 0, 0], material=material)
    _marker_geom(wb, name="marker_base", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                 pos=base_ground + [0, 0, 0.005], size=[0.8 * r, 0.005, 0], material="marker_base")
    for k, (dx0, dy0, dx1, dy1) in enumerate(((-0.6, -0.8, -0.6, 0.8), (0.6, -0.8, 0.6, 0.8), (-0.6, 0, 0.6, 0))):
        s = 0.5 * r
        _marker_geom(wb, name=f"marker_base_h{k}", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                     fromto=[*(base_ground + [dx0 * s, dy0 * s, 0.015]), *(base_ground + [dx1 * s, dy1 * s, 0.015])],
                     size=[0.08, 0, 0], material="marker_goal")
    goal = np.array([*scenario.goal_xy, terrain.height_at(scenario.goal_xy)])
    _marker_geom(wb, name="marker_goal_pole", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                 pos=goal + [0, 0, 1.5], size=[0.05, 1.5, 0], material="marker_base")
    _marker_geom(wb, name="marker_goal_flag", type=mujoco.mjtGeom.mjGEOM_BOX,
                 pos=goal + [0.45, 0, 2.7], size=[0.4, 0.02, 0.25], material="marker_goal")


def _look_at_quat(eye, target) -> list[float]:
    """Camera orientation (MuJoCo cameras look along their -z, y up)."""
    forward = np.asarray(target, float) - np.asarray(eye, float)
    z_cam = -forward / np.linalg.norm(forward)
    x_cam = np.cross([0.0, 0.0, 1.0], z_cam)
    if np.linalg.norm(x_cam) < 1e-9:
        x_cam = np.array([1.0, 0.0, 0.0])
    x_cam /= np.linalg.norm(x_cam)
    y_cam = np.cross(z_cam, x_cam)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.column_stack([x_cam, y_cam, z_cam]).ravel())
    return quat.tolist()


def _add_cameras(spec: mujoco.MjSpec, scenario: Scenario, geometry: MapGeometry) -> None:
    heading = np.asarray(scenario.goal_xy, float) - np.asarray(scenario.base_xy, float)
    heading = heading / (np.linalg.norm(heading) or 1.0)
    chase_offset = np.array([-3.5 * heading[0], -3.5 * heading[1], 1.8])
    spec.body(ROOT_BODY).add_camera(name="chase", mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM,
                                       pos=chase_offset.tolist(), quat=_look_at_quat(chase_offset, [0, 0, 0]),
                                       fovy=60.0)
    hx, hy = scenario.world.half_extent_m
    top = max([float(geometry.terrain.heights_m.max())] + [s.top_z_m for s in geometry.structures])
    eye = np.array([0.0, -1.25 * hy, top + 1.1 * max(hx, hy)])
    spec.worldbody.add_camera(name="overview", mode=mujoco.mjtCamLight.mjCAMLIGHT_FIXED,
                              pos=eye.tolist(), quat=_look_at_quat(eye, [0.0, -0.1 * hy, 0.0]), fovy=55.0)
