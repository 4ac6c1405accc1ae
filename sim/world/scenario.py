"""Scenario files: TOML in, validated frozen dataclasses out.

A scenario holds three kinds of facts that must never mix downstream:
the prior knowledge the planner gets (site positions, `p_good`, costs, the
prior terrain map), the ground truth the world is built from (`truth`,
`obstacle`, `slope_deg`, `rubble_m`), and settings of the run (wind,
controller and lidar overrides, mission limits, `[expect]`). Only
`sim/world/build.py` reads the truth; `sim.mission.routes.landing_problem` uses priors and
geometry only. Terrain and structure geometry live in `sim/world/geometry.py`.

Every key is documented in `docs/scenarios.md`. Every error names the file
and the key (`ScenarioError`, an input error: the CLI exits 2).
"""
from __future__ import annotations

import copy
import dataclasses
import json
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from planner import ALGORITHMS
from sim.faults.kinds import KINDS, PARAMETERS, Fault
from sim.world.shapes import footprint_distance_m, footprint_outline_xy

TERRAINS = ("flat", "hills", "heightmap")
SHAPES = ("box", "cylinder")
TRUTHS = ("clear", "blocked", "slope", "rough")
OBSTACLES = ("parked_quadrotor", "crate", "rocks")
COST_MODELS = ("length", "time")
# emergency_landed: a controlled descent where the vehicle was, because a fault left it unable to go on
# (CONTRACTS.md section 12).
OUTCOMES = ("landed", "returned_to_base", "crashed", "timeout", "aborted", "landing_aborted", "emergency_landed")
# The most one cost (and one land2goal factor) may be: the planner refuses problems whose costs add up to more
# than planner.problem.MAX_TOTAL_COST (1e15), because it sums them; this leaves room for a thousand sites.
MAX_COST = 1e12
MAX_FACTOR = 1e6
# Landed, but the rover did not bring the payload to the goal (sim/physics/rover.py).
ROVER_OUTCOMES = ("rover_timeout", "rover_stuck", "rover_error")


class ScenarioError(ValueError):
    """A scenario file (or a --set override) that cannot be used."""

    input_error = True


_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


def shown(text: str) -> str:
    """Text typed by the user as a message quotes it: as typed, unless it holds a line break or another
    character that does not print (then quoted, escapes and all), so the message stays one line."""
    return text if text.isprintable() else json.dumps(text)


def option_text(key: str, text: str) -> str:
    """`KEY=VALUE` of a --set option as a message names it (`shown`)."""
    return shown(f"{key}={text}")


def key_text(key: object) -> str:
    """A key as an error message names it: bare when it is a plain word, else quoted as TOML and JSON quote
    it (so a key holding a line break or a colon cannot break the message's one line or its shape)."""
    text = str(key)
    return text if _BARE_KEY.fullmatch(text) else json.dumps(text)


# --------------------------------------------------------------------------
# Dataclasses
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class WorldConfig:
    size_m: tuple[float, float] = (160.0, 160.0)
    terrain: str = "flat"
    relief_m: float = 3.0
    hill_wavelength_m: float = 40.0
    heightmap: Path | None = None
    resolution_m: float = 0.5
    tile_m: float = 40.0
    pad_radius_m: float = 3.0
    pad_blend_m: float = 4.0
    ceiling_m: float | None = None
    path_cell_m: float | None = None  # None: sim.mission.routes picks (finer indoors)

    @property
    def half_extent_m(self) -> tuple[float, float]:
        return (0.5 * self.size_m[0], 0.5 * self.size_m[1])

    def contains(self, xy: tuple[float, float], margin_m: float = 0.0) -> bool:
        hx, hy = self.half_extent_m
        return abs(xy[0]) <= hx - margin_m and abs(xy[1]) <= hy - margin_m


@dataclass(frozen=True)
class PlannerConfig:
    algorithm: str = "ppcp"
    memory_slots: int = 0
    land2goal_factor: float = 5.0
    cost_model: str = "length"
    return2base_penalty: float = 0.0
    time_limit_s: float | None = None


@dataclass(frozen=True)
class SiteConfig:
    name: str
    xy: tuple[float, float]
    p_good: float
    sense_cost: float
    land_cost: float
    quicksense_cost: float = 0.0
    land2goal_cost: float | None = None
    truth: str = "clear"
    obstacle: str | None = None
    slope_deg: float | None = None
    rubble_m: float | None = None


@dataclass(frozen=True)
class StructureConfig:
    """A box (`size_m` = length along x, width along y, height, before `yaw_deg`)
    or a vertical cylinder (`radius_m`, `height_m`), centred at `xy` on the map."""

    name: str
    shape: str
    xy: tuple[float, float]
    size_m: tuple[float, float, float] | None = None
    yaw_deg: float = 0.0
    radius_m: float | None = None
    height_m: float | None = None
    # A wrong prior map (CONTRACTS.md section 11): False = standing in the world but missing from the
    # prior map the routes and the planner start from; in_world False = on the prior map only (torn down).
    in_prior: bool = True
    in_world: bool = True


@dataclass(frozen=True)
class WindConfig:
    mean_mps: tuple[float, float] = (0.0, 0.0)
    gust_mps: float = 0.0
    gust_time_s: float = 2.0


@dataclass(frozen=True)
class MissionConfig:
    cruise_height_m: float = 8.0
    cruise_speed_mps: float = 6.0
    climb_speed_mps: float = 2.0  # within the default descent limit, controller.position.z_vel_max_down_mps
    max_accel_mps2: float = 3.0
    scan_height_m: float = 5.0
    sweep_deg: float = 180.0
    sweep_time_s: float = 3.0
    settle_time_s: float = 1.0
    max_rescans: int = 1
    time_limit_s: float = 300.0
    tilt_limit_deg: float = 60.0
    clearance_m: float = 0.6
    # The airspace's top (m above z = 0): the vehicle's centre stays at or under it, so a taller
    # structure is flown around, not over. None: no limit but the ceiling or the sky margin.
    max_altitude_m: float | None = None


@dataclass(frozen=True)
class RoverConfig:
    """`[rover]`: the ground robot that drives from the goal to the touchdown point."""

    enabled: bool = True
    speed_mps: float = 1.5
    max_slope_deg: float = 20.0  # models/rover.xml climbs 20 deg at 1.3 m/s (tests/unit/models)
    clearance_m: float = 0.2
    path_cell_m: float = 0.5
    stop_distance_m: float = 1.0
    unreachable_penalty: float | None = None
    timeout_margin_s: float = 30.0


@dataclass(frozen=True)
class ExpectConfig:
    outcome: str
    landed_site: str | None = None
    visited: tuple[str, ...] | None = None
    max_touchdown_error_m: float = 0.5
    cost_rel_tol: float = 0.15
    perceived_equals_truth: bool = True
    min_clearance_m: float = 0.3
    min_detour_m: float | None = None
    # every injected fault detected within this of its start_s (summary.json `faults`); None: not checked
    max_detection_delay_s: float | None = None


@dataclass(frozen=True)
class Scenario:
    name: str
    source: str
    seed: int
    world: WorldConfig
    base_xy: tuple[float, float]
    goal_xy: tuple[float, float]
    planner: PlannerConfig
    sites: tuple[SiteConfig, ...]
    structures: tuple[StructureConfig, ...] = ()
    wind: WindConfig = field(default_factory=WindConfig)
    mission: MissionConfig = field(default_factory=MissionConfig)
    controller_overrides: tuple[tuple[str, Any], ...] = ()
    lidar_overrides: tuple[tuple[str, Any], ...] = ()
    assess_overrides: tuple[tuple[str, Any], ...] = ()
    estimator_noise: tuple[tuple[str, float], ...] = ()
    expect: ExpectConfig | None = None
    description: str = ""
    rover: RoverConfig = field(default_factory=RoverConfig)
    # `[flight_lidar]`: the in-flight scanners (perception/flight_scan.py), as ("horizontal.max_range_m", 20.0)
    flight_lidar_overrides: tuple[tuple[str, Any], ...] = ()
    # `[[faults]]`: injected into the simulation (sim/faults/), never told to the mission
    faults: tuple[Fault, ...] = ()

    @property
    def site_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.sites)


# --------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------


def read_toml(path: Path, what: str, error: type[Exception]) -> dict:
    """The TOML document at `path`, or `error` with one line naming the file and what is wrong with it."""
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise error(f"{path}: no such {what}") from None
    except OSError as exc:
        raise error(f"{path}: cannot read {what} ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not UTF-8 text (byte {exc.start})") from None
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: not valid TOML: {exc}") from None


def load_scenario(path: str | Path, overrides: dict[str, str] | None = None,
                  seed: int | None = None) -> Scenario:
    """Read and validate a scenario file.

    `overrides` maps dotted keys to TOML value text (the CLI's `--set`),
    e.g. `{"planner.memory_slots": "1", "sites.site1.truth": "'clear'"}`;
    `seed` replaces the file's seed.
    """
    path = Path(path)
    raw = read_toml(path, "scenario file", ScenarioError)
    original = copy.deepcopy(raw) if overrides else raw
    for key, text in (overrides or {}).items():
        _apply_override(raw, key, text, str(path))
    if seed is not None:
        raw["seed"] = seed
    try:
        return parse_scenario(raw, source=str(path), base_dir=path.parent)
    except Exception as exc:  # noqa: BLE001 - only input errors ([lidar] and [assess] raise their own class)
        if not getattr(exc, "input_error", False):
            raise
        # A bad value given with --set is not the file's fault: name the option the user typed.
        raise _blame_set_option(exc, str(path), path.parent, original, raw, overrides or {}) from None


def _blame_set_option(exc: Exception, source: str, base_dir: Path, original: dict, raw: dict,
                      overrides: dict[str, str]) -> Exception:
    """`exc` reworded to start with `--set KEY=VALUE` when an override causes it: the message names the key
    it is about, or (an unknown key, a misspelt gain) the file alone parses and that override alone fails."""
    msg = str(exc)
    named = _blame_by_message(msg, source, raw, overrides)
    if named is not None or not overrides:
        return named or exc
    try:
        parse_scenario(original, source=source, base_dir=base_dir)
    except Exception:  # noqa: BLE001 - the file fails on its own: its fault, as reported
        return exc
    for key, text in overrides.items():
        alone = copy.deepcopy(original)
        _apply_override(alone, key, text, source)
        try:
            parse_scenario(alone, source=source, base_dir=base_dir)
        except Exception as one:  # noqa: BLE001
            if getattr(one, "input_error", False):
                detail = str(one)[len(source):].lstrip(" :") if str(one).startswith(source) else str(one)
                return ScenarioError(f"--set {option_text(key, text)}: {detail}")
    return exc


def _blame_by_message(msg: str, source: str, raw: dict, overrides: dict[str, str]) -> ScenarioError | None:
    for key, text in overrides.items():
        parts = key.split(".")
        paths = [key]
        if parts[0] == "sites" and len(parts) > 2:
            sites = raw.get("sites")  # another override may have made it anything
            names = [t.get("name") for t in sites if isinstance(t, dict)] if isinstance(sites, list) else []
            if parts[1] in names:
                paths.append(f"sites[{names.index(parts[1])}].{'.'.join(parts[2:])}")
        prefixes = [f"{source}: {p}: " for p in paths]
        if len(parts) > 1:  # [lidar] / [assess]: checked by their config class
            prefixes.append(f"{source} [{parts[0]}]: {'.'.join(parts[1:])}: ")
        if parts[0] == "controller" and f"{key} =" in msg:
            prefixes.append(f"{source}: [controller]: ")
        for prefix in prefixes:
            if msg.startswith(prefix):
                return ScenarioError(f"--set {option_text(key, text)}: {msg[len(prefix):]}")
    return None


def parse_scenario(raw: dict[str, Any], source: str = "<scenario>",
                   base_dir: Path | None = None) -> Scenario:
    """Validate a scenario already parsed from TOML."""
    r = _Reader(raw, source, "")
    name = r.string("name", default=Path(source).stem)
    seed = r.integer("seed", default=0, lo=0)
    description = r.string("description", default=None) or ""
    world = _world(r.table("world", required=False), base_dir or Path("."))
    base_xy = r.table("base").done_with(lambda t: t.xy("xy"))
    goal_xy = r.table("goal").done_with(lambda t: t.xy("xy"))
    planner = _planner(r.table("planner", required=False))
    sites = tuple(_site(t) for t in r.array_of_tables("sites"))
    structures = tuple(_structure(t, i) for i, t in enumerate(r.array_of_tables("structures", required=False)))
    wind = _wind(r.table("wind", required=False))
    mission = _mission(r.table("mission", required=False))
    controller = _controller_overrides(r.table("controller", required=False))
    lidar = _perception_overrides(r.table("lidar", required=False), "perception.lidar", "LidarConfig")
    assess = _perception_overrides(r.table("assess", required=False), "perception.assess", "AssessConfig")
    flight_lidar = _flight_lidar_overrides(r.table("flight_lidar", required=False))
    noise = _estimator_noise(r.table("estimator", required=False))
    rover = _rover(r.table("rover", required=False))
    faults = tuple(_fault(t, mission) for t in r.array_of_tables("faults", required=False))
    expect_table = r.table("expect", required=False)
    expect = _expect(expect_table) if expect_table.present else None
    r.finish()

    _check_geometry(source, world, base_xy, goal_xy, sites, planner)
    _check_structures(source, world, base_xy, sites, structures)
    _check_mission_limits(source, mission, controller)
    _check_wind(source, wind, mission, controller)
    _check_slopes(source, sites, assess)
    if expect is not None:
        if expect.max_detection_delay_s is not None and not faults:
            raise ScenarioError(f"{source}: expect.max_detection_delay_s: the scenario has no [[faults]] to detect")
        names = {s.name for s in sites}
        if expect.landed_site is not None and expect.landed_site not in names:
            raise ScenarioError(f"{source}: expect.landed_site: no site named {expect.landed_site!r}")
        for v in expect.visited or ():
            if v not in names:
                raise ScenarioError(f"{source}: expect.visited: no site named {v!r}")
    return Scenario(name=name, source=source, seed=seed, world=world, base_xy=base_xy,
                    goal_xy=goal_xy, planner=planner, sites=sites, structures=structures, wind=wind,
                    mission=mission, controller_overrides=controller,
                    lidar_overrides=lidar, assess_overrides=assess, estimator_noise=noise, expect=expect,
                    description=description, rover=rover, flight_lidar_overrides=flight_lidar, faults=faults)


def _world(t: "_Reader", base_dir: Path) -> WorldConfig:
    d = WorldConfig()
    size = t.pair("size_m", default=d.size_m, lo=10.0, hi=2000.0)
    terrain = t.choice("terrain", TERRAINS, default=d.terrain)
    heightmap = t.string("heightmap", default=None)
    if terrain == "heightmap" and heightmap is None:
        raise ScenarioError(f"{t.source}: world.heightmap: required when terrain = 'heightmap'")
    if terrain != "heightmap" and heightmap is not None:
        raise ScenarioError(f"{t.source}: world.heightmap: only for terrain = 'heightmap'")
    heightmap_path = None
    if heightmap is not None:
        heightmap_path = (base_dir / heightmap).resolve()
        if heightmap_path.suffix not in (".npy", ".png"):
            raise ScenarioError(f"{t.source}: world.heightmap: expected a .npy or .png file, got {heightmap!r}")
        if not heightmap_path.is_file():
            raise ScenarioError(f"{t.source}: world.heightmap: no such file {heightmap_path}")
        # Read now, not when the world is built: a bad file is an input error before any output folder.
        read_heightmap(heightmap_path, t.source)
    cfg = WorldConfig(
        size_m=size,
        terrain=terrain,
        relief_m=t.number("relief_m", default=d.relief_m, lo=0.0, hi=200.0),
        hill_wavelength_m=t.number("hill_wavelength_m", default=d.hill_wavelength_m, lo=5.0, hi=2000.0),
        heightmap=heightmap_path,
        resolution_m=t.number("resolution_m", default=d.resolution_m, lo=0.05, hi=5.0),
        tile_m=t.number("tile_m", default=d.tile_m, lo=5.0, hi=500.0),
        pad_radius_m=t.number("pad_radius_m", default=d.pad_radius_m, lo=1.0, hi=20.0),
        pad_blend_m=t.number("pad_blend_m", default=d.pad_blend_m, lo=0.5, hi=50.0),
        ceiling_m=t.number("ceiling_m", default=None, lo=2.0, hi=200.0),
        path_cell_m=t.number("path_cell_m", default=None, lo=0.1, hi=5.0),
    )
    t.finish()
    return cfg


def read_heightmap(path: Path, source: str):
    """The grid of a heightmap file (.npy: a 2-D array of real numbers; .png: a grey image, 8 or 16 bit),
    as floats, checked: at least 2 x 2, finite, with a finite span. Anything else is a ScenarioError naming
    world.heightmap. A PNG's chunks are checked (lengths, CRCs) before OpenCV decodes it, because libpng
    prints its complaints about a damaged file straight to stderr, lines the one-line error cannot hide."""
    import numpy as np

    def bad(why: str) -> ScenarioError:
        return ScenarioError(f"{source}: world.heightmap: {path}: {why}")

    if path.suffix == ".npy":
        try:
            grid = np.load(path, allow_pickle=False)
        except Exception as exc:  # noqa: BLE001 - numpy raises ValueError, OSError, EOFError, ... for a bad file
            raise bad(f"cannot read as a numpy array ({type(exc).__name__}: {shown(str(exc))})") from None
        if not isinstance(grid, np.ndarray):  # a .npz archive under a .npy name
            raise bad("not a single numpy array (an .npz archive?)")
        if grid.dtype.kind not in "biuf":
            raise bad(f"expected real numbers, got dtype {grid.dtype}")
    else:
        import cv2

        try:
            data = path.read_bytes()
        except OSError as exc:
            raise bad(f"cannot read ({exc.strerror})") from None
        why = _png_damage(data)
        if why:
            raise bad(f"not a readable PNG ({why})")
        grid = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_ANYDEPTH | cv2.IMREAD_GRAYSCALE)
        if grid is None:
            raise bad("cannot decode the image")
    if grid.ndim != 2 or min(grid.shape) < 2:
        raise bad(f"expected a 2-D grid of at least 2 x 2, got shape {list(grid.shape)}")
    grid = grid.astype(float)
    with np.errstate(over="ignore", invalid="ignore"):
        span = float(grid.max() - grid.min()) if np.isfinite(grid).all() else math.nan
    if not math.isfinite(span):
        raise bad("heights must be finite, and so must their span (max - min)")
    return grid


PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _png_damage(data: bytes) -> str | None:
    """What is wrong with a PNG's framing (signature, chunk lengths and CRCs, IHDR first, IEND last), or None."""
    import zlib

    if not data.startswith(PNG_SIGNATURE):
        return "no PNG signature"
    pos, first = len(PNG_SIGNATURE), True
    while True:
        if pos + 12 > len(data):
            return "cut short"
        length = int.from_bytes(data[pos:pos + 4], "big")
        kind = data[pos + 4:pos + 8]
        end = pos + 12 + length
        if length > 2**31 - 1 or end > len(data):
            return f"chunk {kind!r} runs past the end"
        if zlib.crc32(data[pos + 4:end - 4]) != int.from_bytes(data[end - 4:end], "big"):
            return f"chunk {kind!r}: CRC mismatch"
        if first and kind != b"IHDR":
            return "IHDR is not the first chunk"
        first = False
        if kind == b"IEND":
            return None
        pos = end


def _planner(t: "_Reader") -> PlannerConfig:
    d = PlannerConfig()
    cfg = PlannerConfig(
        algorithm=t.choice("algorithm", ALGORITHMS, default=d.algorithm),
        memory_slots=t.integer("memory_slots", default=d.memory_slots, lo=0, hi=4),
        land2goal_factor=t.number("land2goal_factor", default=d.land2goal_factor, lo=0.0, hi=MAX_FACTOR),
        cost_model=t.choice("cost_model", COST_MODELS, default=d.cost_model),
        return2base_penalty=t.number("return2base_penalty", default=d.return2base_penalty, lo=0.0, hi=MAX_COST),
        time_limit_s=t.number("time_limit_s", default=None, lo=1e-3),
    )
    t.finish()
    return cfg


def _site(t: "_Reader") -> SiteConfig:
    name = t.string("name")
    truth = t.choice("truth", TRUTHS)
    obstacle = t.choice("obstacle", OBSTACLES, default=None)
    slope_deg = t.number("slope_deg", default=None, lo=1.0, hi=60.0)
    rubble_m = t.number("rubble_m", default=None, lo=0.02, hi=1.0)
    needs = {"blocked": ("obstacle", obstacle), "slope": ("slope_deg", slope_deg),
             "rough": ("rubble_m", rubble_m)}
    for kind, (key, value) in needs.items():
        if truth == kind and value is None:
            raise ScenarioError(f"{t.source}: {t.where}{key}: required when truth = {kind!r}")
        if truth != kind and value is not None:
            raise ScenarioError(f"{t.source}: {t.where}{key}: only for truth = {kind!r} (truth is {truth!r})")
    cfg = SiteConfig(
        name=name,
        xy=t.xy("xy"),
        p_good=t.number("p_good", lo=0.0, hi=1.0),
        sense_cost=t.number("sense_cost", lo=0.0, hi=MAX_COST),
        land_cost=t.number("land_cost", lo=0.0, hi=MAX_COST),
        quicksense_cost=t.number("quicksense_cost", default=0.0, lo=0.0, hi=MAX_COST),
        land2goal_cost=t.number("land2goal_cost", default=None, lo=0.0, hi=MAX_COST),
        truth=truth, obstacle=obstacle, slope_deg=slope_deg, rubble_m=rubble_m,
    )
    if cfg.quicksense_cost > cfg.sense_cost:
        # The planner refuses it (a quick check dearer than a full sweep); say so now, not after the world
        # is built and the output folder made.
        t._fail("quicksense_cost", f"{cfg.quicksense_cost:g} is above sense_cost {cfg.sense_cost:g} (a quick "
                                   f"check of a site remembered good costs at most a full sense)")
    t.finish()
    return cfg


def _structure(t: "_Reader", index: int) -> StructureConfig:
    shape = t.choice("shape", SHAPES)
    needs = {"box": ("size_m",), "cylinder": ("radius_m", "height_m")}
    for key in ("size_m", "yaw_deg", "radius_m", "height_m"):
        owner = "box" if key in ("size_m", "yaw_deg") else "cylinder"
        if owner != shape and key in t.keys():
            t._fail(key, f"only for shape = {owner!r} (shape is {shape!r})")
    for key in needs[shape]:
        if key not in t.keys():
            t._fail(key, f"required when shape = {shape!r}")
    size = None
    if shape == "box":
        size = t.numbers("size_m", 3, lo=0.05, hi=2000.0)
    cfg = StructureConfig(
        name=t.string("name", default=f"structure{index}"),
        shape=shape,
        xy=t.xy("xy"),
        size_m=size,
        yaw_deg=t.number("yaw_deg", default=0.0, lo=-360.0, hi=360.0) if shape == "box" else 0.0,
        radius_m=t.number("radius_m", lo=0.02, hi=500.0) if shape == "cylinder" else None,
        height_m=t.number("height_m", lo=0.05, hi=500.0) if shape == "cylinder" else None,
        in_prior=t.boolean("in_prior", default=True),
        in_world=t.boolean("in_world", default=True),
    )
    if not (cfg.in_prior or cfg.in_world):
        t._fail("in_world", "false together with in_prior = false: the structure would be nowhere")
    t.finish()
    return cfg


def _wind(t: "_Reader") -> WindConfig:
    d = WindConfig()
    cfg = WindConfig(
        mean_mps=t.pair("mean_mps", default=d.mean_mps, lo=-15.0, hi=15.0),
        gust_mps=t.number("gust_mps", default=d.gust_mps, lo=0.0, hi=10.0),
        gust_time_s=t.number("gust_time_s", default=d.gust_time_s, lo=0.1, hi=60.0),
    )
    t.finish()
    return cfg


def _mission(t: "_Reader") -> MissionConfig:
    d = MissionConfig()
    values = {}
    for f in dataclasses.fields(MissionConfig):
        default = getattr(d, f.name)
        if f.name == "max_rescans":
            values[f.name] = t.integer(f.name, default=default, lo=0, hi=5)
        elif f.name == "max_altitude_m":
            values[f.name] = t.number(f.name, default=None, lo=1.0, hi=10000.0)
        else:
            lo, hi = _MISSION_RANGES[f.name]
            values[f.name] = t.number(f.name, default=default, lo=lo, hi=hi)
    t.finish()
    return MissionConfig(**values)


_MISSION_RANGES = {
    "cruise_height_m": (1.5, 100.0),
    "cruise_speed_mps": (0.5, 20.0),
    "climb_speed_mps": (0.3, 10.0),
    "max_accel_mps2": (0.5, 10.0),
    "scan_height_m": (1.5, 25.0),
    "sweep_deg": (30.0, 360.0),
    "sweep_time_s": (0.5, 30.0),
    "settle_time_s": (0.0, 10.0),
    "time_limit_s": (1.0, 7200.0),
    "tilt_limit_deg": (2.0, 90.0),
    "clearance_m": (0.1, 20.0),
}


def _rover(t: "_Reader") -> RoverConfig:
    d = RoverConfig()
    cfg = RoverConfig(
        enabled=t.boolean("enabled", default=d.enabled),
        speed_mps=t.number("speed_mps", default=d.speed_mps, lo=0.1, hi=2.0),  # 2 m/s: the wheels' top speed
        max_slope_deg=t.number("max_slope_deg", default=d.max_slope_deg, lo=1.0, hi=25.0),
        clearance_m=t.number("clearance_m", default=d.clearance_m, lo=0.0, hi=5.0),
        path_cell_m=t.number("path_cell_m", default=d.path_cell_m, lo=0.1, hi=2.0),
        stop_distance_m=t.number("stop_distance_m", default=d.stop_distance_m, lo=0.8, hi=10.0),
        unreachable_penalty=t.number("unreachable_penalty", default=None, lo=0.0, hi=MAX_COST),
        timeout_margin_s=t.number("timeout_margin_s", default=d.timeout_margin_s, lo=1.0, hi=3600.0),
    )
    t.finish()
    return cfg


def _fault(t: "_Reader", mission: MissionConfig) -> Fault:
    """One `[[faults]]` table: `kind`, `start_s`, optional `end_s`, and the kind's own keys
    (`sim.faults.kinds.PARAMETERS`); a key of another kind is named as such."""
    kind = t.choice("kind", tuple(KINDS))
    limit = mission.time_limit_s
    start = t.number("start_s", lo=0.0, hi=limit)
    end = t.number("end_s", default=None, lo=0.0, hi=limit)
    if end is not None and end <= start:
        t._fail("end_s", f"{end:g} is not after start_s {start:g}")
    values: dict[str, Any] = {}
    for p in PARAMETERS[kind]:
        default = t._REQUIRED if p.default is None else p.default
        if p.shape == "number":
            values[p.name] = t.number(p.name, default=default, lo=p.lo, hi=p.hi)
        elif p.shape == "integer":
            values[p.name] = t.integer(p.name, default=default, lo=int(p.lo), hi=int(p.hi))
        else:
            values[p.name] = t.numbers(p.name, p.shape, lo=p.lo, hi=p.hi)
    others = {p.name: k for k, ps in PARAMETERS.items() if k != kind for p in ps}
    for key in sorted(set(t.keys()) - {"kind", "start_s", "end_s"} - set(values)):
        if key in others:
            t._fail(key, f"only for kind = {others[key]!r} (kind is {kind!r})")
    t.finish()
    return KINDS[kind](start_s=start, end_s=end, **values)


def _controller_overrides(t: "_Reader") -> tuple[tuple[str, Any], ...]:
    """`[controller]` (nested tables or dotted keys) -> `controller.<loop>.<gain>` overrides,
    checked against `controller/gains.toml` now so a typo fails at load time."""
    flat = t.flatten("controller")
    if not flat:
        return ()
    from controller.gains import load_gains

    try:
        load_gains(overrides=dict(flat))
    except ValueError as exc:
        raise ScenarioError(f"{t.source}: [controller]: {exc}") from None
    return tuple(sorted(flat.items()))


def _perception_overrides(t: "_Reader", module: str, cls_name: str) -> tuple[tuple[str, Any], ...]:
    """`[lidar]` / `[assess]`: field overrides of a perception config dataclass,
    checked now by building it (unknown keys and bad values name the file)."""
    if not t.present:
        return ()
    import importlib

    from perception.config import config_from_mapping

    values = t.flatten_plain()
    config_from_mapping(getattr(importlib.import_module(module), cls_name), values,
                        f"{t.source} [{t.where[:-1]}]")
    return tuple(sorted(values.items()))


def _flight_lidar_overrides(t: "_Reader") -> tuple[tuple[str, Any], ...]:
    """`[flight_lidar]` (`rate_hz`, tables `horizontal` and `vertical` of lidar keys), checked now by building
    the config (unknown keys and bad values name the file and the key)."""
    if not t.present:
        return ()
    flat = {k.split(".", 1)[1]: tuple(v) if isinstance(v, list) else v for k, v in t.flatten("flight_lidar").items()}
    flight_lidar_config_of(flat, t.source)
    return tuple(sorted(flat.items()))


def flight_lidar_config_of(overrides, source: str, seed: int = 0):
    """The in-flight scanners' `perception.flight_scan.FlightLidarConfig` from flattened overrides."""
    from perception.flight_scan import FlightLidarConfig

    nested: dict[str, Any] = {}
    for key, value in dict(overrides).items():
        head, _, rest = key.partition(".")
        if rest:
            if not isinstance(nested.setdefault(head, {}), dict):
                raise ScenarioError(f"{source} [flight_lidar]: {head}: expected a table of lidar keys")
            nested[head][rest] = value
        else:
            nested[head] = value
    return FlightLidarConfig.from_mapping(nested, source, seed=seed)


def flight_lidar_config(scenario: "Scenario"):
    """The scenario's in-flight scanners (defaults: perception/flight_scan.py), seeded by the scenario."""
    return flight_lidar_config_of(scenario.flight_lidar_overrides, scenario.source, seed=scenario.seed + 1)


def _estimator_noise(t: "_Reader") -> tuple[tuple[str, float], ...]:
    """`[estimator]`: state-estimate noise and biases (`sim.physics.vehicle.SensorNoise` fields)."""
    if not t.present:
        return ()
    from sim.physics.vehicle import SensorNoise

    names = {f.name for f in dataclasses.fields(SensorNoise)}
    values = {}
    for key in list(t.keys()):
        if key not in names:
            raise ScenarioError(f"{t.source}: {t.where}{key_text(key)}: unknown key "
                                f"(known: {', '.join(sorted(names))})")
        values[key] = t.number(key, lo=0.0, hi=10.0)
    SensorNoise(**values)
    return tuple(sorted(values.items()))


def _expect(t: "_Reader") -> ExpectConfig:
    d = ExpectConfig(outcome="landed")
    cfg = ExpectConfig(
        outcome=t.choice("outcome", OUTCOMES + ROVER_OUTCOMES),
        landed_site=t.string("landed_site", default=None),
        visited=t.strings("visited", default=None),
        max_touchdown_error_m=t.number("max_touchdown_error_m", default=d.max_touchdown_error_m, lo=0.0),
        cost_rel_tol=t.number("cost_rel_tol", default=d.cost_rel_tol, lo=0.0, hi=10.0),
        perceived_equals_truth=t.boolean("perceived_equals_truth", default=d.perceived_equals_truth),
        min_clearance_m=t.number("min_clearance_m", default=d.min_clearance_m, lo=0.0),
        min_detour_m=t.number("min_detour_m", default=None, lo=0.0),
        max_detection_delay_s=t.number("max_detection_delay_s", default=None, lo=0.0, hi=7200.0),
    )
    t.finish()
    if cfg.landed_site is not None and cfg.outcome not in ("landed",) + ROVER_OUTCOMES:
        raise ScenarioError(f"{t.source}: expect.landed_site: only with outcome = 'landed' (or a rover outcome)")
    return cfg


def _check_geometry(source, world, base_xy, goal_xy, sites, planner) -> None:
    if not sites:
        raise ScenarioError(f"{source}: sites: at least one [[sites]] table is required")
    margin = world.pad_radius_m
    if not world.contains(base_xy, margin):
        raise ScenarioError(f"{source}: base.xy: {list(base_xy)} is off the map "
                            f"(size_m {list(world.size_m)}, centred at 0, margin {margin} m)")
    if not world.contains(goal_xy):
        raise ScenarioError(f"{source}: goal.xy: {list(goal_xy)} is off the map (size_m {list(world.size_m)})")
    seen: dict[str, tuple[float, float]] = {"base": base_xy}
    for i, s in enumerate(sites):
        key = f"sites[{i}]"
        if s.name in seen:
            raise ScenarioError(f"{source}: {key}.name: duplicate name {s.name!r}")
        if not world.contains(s.xy, margin):
            raise ScenarioError(f"{source}: {key}.xy: site {s.name!r} at {list(s.xy)} is off the map "
                                f"(size_m {list(world.size_m)}, centred at 0, margin {margin} m)")
        for other, xy in seen.items():
            if math.dist(xy, s.xy) < 2.0 * world.pad_radius_m:
                raise ScenarioError(f"{source}: {key}.xy: site {s.name!r} is {math.dist(xy, s.xy):.1f} m from "
                                    f"{other!r}; landing areas (pad_radius_m {world.pad_radius_m}) need "
                                    f"{2 * world.pad_radius_m:.1f} m")
        seen[s.name] = s.xy
    # memory_slots above the site count is not an error: the planner caps it at n, as `plan --memory` does.


def _check_slopes(source, sites, assess_overrides) -> None:
    """A `truth = "slope"` ramp the assessor may land on is not a bad site: say which limit."""
    from perception.assess import AssessConfig

    max_slope_deg = AssessConfig(**dict(assess_overrides)).max_slope_deg
    for i, s in enumerate(sites):
        if s.truth == "slope" and s.slope_deg <= max_slope_deg:
            raise ScenarioError(f"{source}: sites[{i}].slope_deg: {s.slope_deg:g} deg is not steeper than the "
                                f"assessor's assess.max_slope_deg {max_slope_deg:g} deg, so site {s.name!r} "
                                f"would be landable; make it steeper or lower assess.max_slope_deg")


def _check_mission_limits(source: str, mission: MissionConfig, controller: tuple[tuple[str, Any], ...]) -> None:
    """Route speeds the cascade cannot fly are input errors naming both keys: the position loop clips its
    velocity setpoint at these limits, so a faster trajectory leaves the vehicle metres behind its
    reference, braking at the tilt limit."""
    from controller.gains import load_gains

    gains = load_gains(overrides=dict(controller))
    p, tilt = gains.position, gains.velocity.tilt_max_deg
    rows = (
        ("mission.cruise_speed_mps", mission.cruise_speed_mps, "controller.position.xy_vel_max_mps", p.xy_vel_max_mps, "m/s"),
        ("mission.climb_speed_mps", mission.climb_speed_mps, "controller.position.z_vel_max_up_mps", p.z_vel_max_up_mps, "m/s"),
        # Routes descend at the climb speed too.
        ("mission.climb_speed_mps", mission.climb_speed_mps, "controller.position.z_vel_max_down_mps", p.z_vel_max_down_mps, "m/s"),
        # A horizontal acceleration a needs a tilt of atan(a / g).
        ("mission.max_accel_mps2", mission.max_accel_mps2, "controller.velocity.tilt_max_deg",
         9.81 * math.tan(math.radians(min(tilt, 89.0))), "m/s^2"),
    )
    for key, asked, limit_key, limit, unit in rows:
        if asked > limit + 1e-9:
            what = (f"{limit:.3g} {unit} (g tan {tilt:g} deg)" if limit_key.endswith("tilt_max_deg")
                    else f"{limit:g} {unit}")
            raise ScenarioError(f"{source}: {key} = {asked:g} {unit} is above {limit_key}, which allows {what}"
                                f" (with the scenario's [controller] overrides); lower the first or raise the second")


def wind_authority_of(wind: WindConfig, mission: MissionConfig, controller: tuple[tuple[str, Any], ...]):
    """The scenario's wind against the vehicle's authority (`sim.physics.flight.WindAuthority`): the
    airframe of models/quadrotor.xml, the cascade's limits with the scenario's [controller] overrides."""
    from controller.gains import load_gains
    from sim.physics.flight import WindConfig as DragWind
    from sim.physics.flight import wind_authority
    from sim.physics.vehicle import vehicle_airframe

    v = load_gains(overrides=dict(controller)).velocity
    return wind_authority(vehicle_airframe(), v.tilt_max_deg, v.thrust_max_fraction,
                          DragWind(mean_mps=wind.mean_mps, gust_mps=wind.gust_mps, gust_time_constant_s=wind.gust_time_s),
                          cruise_speed_mps=mission.cruise_speed_mps)


def describe_wind_need(wind: WindConfig, a) -> str:
    """The numbers of a wind check (`a`, a WindAuthority), for its error or warning line."""
    from sim.physics.flight import AUTHORITY_GUST_SIGMAS

    mean = f"wind.mean_mps [{wind.mean_mps[0]:g}, {wind.mean_mps[1]:g}] ({a.mean_mps:.1f} m/s)"
    gust = (f" plus {AUTHORITY_GUST_SIGMAS:g} x wind.gust_mps {wind.gust_mps:g} = {a.design_airspeed_mps:.1f} m/s"
            if wind.gust_mps > 0 else "")
    return (f"{mean}{gust} needs a {a.hold_tilt_deg:.1f} deg tilt and {a.hold_thrust_n:.1f} N of thrust to hold "
            f"position (drag {a.drag_n:.1f} N on a {a.weight_n:.1f} N vehicle); the vehicle has "
            f"{a.tilt_max_deg:g} deg (controller.velocity.tilt_max_deg) and {a.thrust_max_n:.1f} N "
            f"(thrust-to-weight {a.thrust_max_n / a.weight_n:.2f} with controller.velocity.thrust_max_fraction, "
            f"{a.thrust_tilt_max_deg:.0f} deg at hover thrust): at most {a.max_airspeed_mps:.1f} m/s of mean wind "
            f"plus gusts")


def _check_wind(source: str, wind: WindConfig, mission: MissionConfig, controller: tuple[tuple[str, Any], ...]) -> None:
    """A wind whose mean plus gusts needs more tilt or thrust than the vehicle has is an input error: the tilt
    pins at its limit, the vehicle drifts downwind, sites go undecidable and landings end off the pad. (Near the
    limit is a warning: `sim.mission.run.preflight_warnings`.)"""
    if wind.gust_mps == 0 and not any(wind.mean_mps):
        return
    a = wind_authority_of(wind, mission, controller)
    if not a.within:
        key = "wind.mean_mps" if a.mean_mps > a.max_airspeed_mps or wind.gust_mps == 0 else "wind.gust_mps"
        raise ScenarioError(f"{source}: {key}: beyond the vehicle's authority: {describe_wind_need(wind, a)}")


def _check_structures(source, world, base_xy, sites, structures) -> None:
    """Structures stay on the map and off the base and every site's landing area."""
    hx, hy = world.half_extent_m
    areas = [("base", base_xy)] + [(f"site {s.name!r}", s.xy) for s in sites]
    seen: set[str] = set()
    for i, cfg in enumerate(structures):
        key = f"structures[{i}]"
        if cfg.name in seen:
            raise ScenarioError(f"{source}: {key}.name: duplicate structure name {cfg.name!r}")
        seen.add(cfg.name)
        half = (0.5 * cfg.size_m[0], 0.5 * cfg.size_m[1]) if cfg.shape == "box" else (cfg.radius_m, cfg.radius_m)
        yaw = math.radians(cfg.yaw_deg)
        outline = footprint_outline_xy(cfg.shape, cfg.xy, half, yaw)
        if (abs(outline[:, 0]) > hx).any() or (abs(outline[:, 1]) > hy).any():
            raise ScenarioError(f"{source}: {key}: structure {cfg.name!r} reaches off the map "
                                f"(size_m {list(world.size_m)}, centred at 0)")
        for what, xy in areas:
            gap = float(footprint_distance_m(cfg.shape, cfg.xy, half, yaw, xy))
            if gap < world.pad_radius_m:
                raise ScenarioError(f"{source}: {key}: structure {cfg.name!r} covers the landing area of {what} "
                                    f"(its footprint is {max(gap, 0.0):.1f} m from the centre, "
                                    f"pad_radius_m {world.pad_radius_m})")


# --------------------------------------------------------------------------
# --set overrides
# --------------------------------------------------------------------------


def parse_set_options(items: list[str]) -> dict[str, str]:
    """`["planner.memory_slots=1", ...]` -> `{"planner.memory_slots": "1"}`."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ScenarioError(f"--set {item!r}: expected KEY=VALUE")
        out[key.strip()] = value.strip()
    return out


def _parse_value(text: str) -> Any:
    """TOML value syntax; a bare word that is not TOML is taken as a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _apply_override(raw: dict, key: str, text: str, source: str) -> None:
    parts = key.split(".")
    node: Any = raw
    for i, part in enumerate(parts[:-1]):
        if isinstance(node, list):
            matches = [t for t in node if isinstance(t, dict) and t.get("name") == part]
            if not matches:
                raise ScenarioError(f"{source}: --set {shown(key)}: no site named {part!r}")
            node = matches[0]
            continue
        nxt = node.get(part)
        if nxt is None:
            nxt = node[part] = {}
        if not isinstance(nxt, (dict, list)):
            raise ScenarioError(f"{source}: --set {shown(key)}: {'.'.join(parts[:i + 1])} is not a table")
        node = nxt
    if isinstance(node, list):
        if node and all(isinstance(t, dict) for t in node):
            raise ScenarioError(f"{source}: --set {shown(key)}: name a site, e.g. sites.<name>.<key>")
        raise ScenarioError(f"{source}: --set {shown(key)}: {'.'.join(parts[:-1])} is not a table")
    node[parts[-1]] = _parse_value(text)


# --------------------------------------------------------------------------
# A strict reader over one TOML table
# --------------------------------------------------------------------------


class _Reader:
    """Reads keys from one table, checking type and range, and remembers which
    keys were read so `finish()` can reject any unknown key."""

    def __init__(self, table: dict | None, source: str, where: str):
        self.present = table is not None
        self._t = table or {}
        self.source = source
        self.where = where  # "planner." etc, "" at top level
        self._used: set[str] = set()

    def keys(self):
        return self._t.keys()

    def _get(self, key: str, default: Any, required: bool):
        self._used.add(key)
        if key in self._t:
            return self._t[key]
        if required:
            raise ScenarioError(f"{self.source}: {self.where}{key}: required key is missing")
        return default

    def _fail(self, key: str, msg: str):
        raise ScenarioError(f"{self.source}: {self.where}{key_text(key)}: {msg}")

    _REQUIRED = object()

    def _float(self, key: str, v: int | float) -> float:
        try:
            return float(v)
        except OverflowError:  # a TOML integer has no size limit in tomllib; a float has
            self._fail(key, f"must be finite, got an integer of {len(str(abs(v)))} digits")

    def number(self, key, default: Any = _REQUIRED, lo: float | None = None, hi: float | None = None):
        v = self._get(key, None if default is self._REQUIRED else default, default is self._REQUIRED)
        if v is None:
            return None
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self._fail(key, f"expected a number, got {type(v).__name__} {v!r}")
        v = self._float(key, v)
        if not math.isfinite(v):
            self._fail(key, f"must be finite, got {v}")
        if lo is not None and v < lo:
            self._fail(key, f"{v} is below the minimum {lo}")
        if hi is not None and v > hi:
            self._fail(key, f"{v} is above the maximum {hi}")
        return v

    def integer(self, key, default: Any = _REQUIRED, lo: int | None = None, hi: int | None = None):
        v = self._get(key, None if default is self._REQUIRED else default, default is self._REQUIRED)
        if isinstance(v, bool) or not isinstance(v, int):
            self._fail(key, f"expected an integer, got {type(v).__name__} {v!r}")
        if lo is not None and v < lo:
            self._fail(key, f"{v} is below the minimum {lo}")
        if hi is not None and v > hi:
            self._fail(key, f"{v} is above the maximum {hi}")
        return v

    def boolean(self, key, default: Any = _REQUIRED):
        v = self._get(key, None if default is self._REQUIRED else default, default is self._REQUIRED)
        if not isinstance(v, bool):
            self._fail(key, f"expected true or false, got {v!r}")
        return v

    def string(self, key, default: Any = _REQUIRED):
        v = self._get(key, None if default is self._REQUIRED else default, default is self._REQUIRED)
        if v is None:
            return None
        if not isinstance(v, str) or not v:
            self._fail(key, f"expected a non-empty string, got {v!r}")
        return v

    def strings(self, key, default: Any = _REQUIRED):
        v = self._get(key, None if default is self._REQUIRED else default, default is self._REQUIRED)
        if v is None:
            return None
        if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
            self._fail(key, f"expected a list of strings, got {v!r}")
        return tuple(v)

    def choice(self, key, options: tuple[str, ...], default: Any = _REQUIRED):
        v = self.string(key, default)
        if v is not None and v not in options:
            self._fail(key, f"{v!r} is not one of {', '.join(options)}")
        return v

    def pair(self, key, default: Any = _REQUIRED, lo: float | None = None, hi: float | None = None):
        v = self._get(key, None if default is self._REQUIRED else default, default is self._REQUIRED)
        if (not isinstance(v, (list, tuple)) or len(v) != 2
                or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in v)):
            self._fail(key, f"expected two numbers [x, y], got {v!r}")
        out = (self._float(key, v[0]), self._float(key, v[1]))
        for x in out:
            if not math.isfinite(x):
                self._fail(key, f"must be finite, got {list(v)}")
            if (lo is not None and x < lo) or (hi is not None and x > hi):
                self._fail(key, f"{list(v)} outside [{lo}, {hi}]")
        return out

    def xy(self, key):
        return self.pair(key)

    def numbers(self, key, n: int, lo: float | None = None, hi: float | None = None) -> tuple[float, ...]:
        v = self._get(key, None, True)
        if (not isinstance(v, list) or len(v) != n
                or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in v)):
            self._fail(key, f"expected {n} numbers, got {v!r}")
        out = tuple(self._float(key, x) for x in v)
        for x in out:
            if not math.isfinite(x) or (lo is not None and x < lo) or (hi is not None and x > hi):
                self._fail(key, f"{list(v)}: each must be finite and in [{lo}, {hi}]")
        return out

    def table(self, key, required: bool = True) -> "_Reader":
        v = self._get(key, None, required)
        if v is not None and not isinstance(v, dict):
            self._fail(key, f"expected a table [{self.where}{key}], got {type(v).__name__}")
        return _Reader(v, self.source, f"{self.where}{key}.")

    def array_of_tables(self, key, required: bool = True) -> list["_Reader"]:
        v = self._get(key, None, required)
        if v is None:
            return []
        if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
            self._fail(key, f"expected an array of tables [[{key}]]")
        return [_Reader(x, self.source, f"{self.where}{key}[{i}].") for i, x in enumerate(v)]

    def flatten(self, prefix: str) -> dict[str, Any]:
        """Nested tables -> {"prefix.a.b": value}; marks everything as read."""
        out: dict[str, Any] = {}

        def walk(node: dict, path: str):
            for k, v in node.items():
                if isinstance(v, dict):
                    walk(v, f"{path}.{k}")
                else:
                    out[f"{path}.{k}"] = v

        walk(self._t, prefix)
        self._used.update(self._t.keys())
        return out

    def flatten_plain(self) -> dict[str, Any]:
        """The table's own keys and values, all marked as read (lists become tuples)."""
        self._used.update(self._t.keys())
        return {k: tuple(v) if isinstance(v, list) else v for k, v in self._t.items()}

    def done_with(self, fn: Callable[["_Reader"], Any]) -> Any:
        value = fn(self)
        self.finish()
        return value

    def finish(self) -> None:
        unknown = sorted(set(self._t) - self._used)
        if unknown:
            self._fail(unknown[0], "unknown key")
