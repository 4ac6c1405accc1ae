"""A run folder as a Rerun recording (`landsite export DIR --rerun [FILE.rrd]`).

The `.rrd` is rebuilt from the canonical logs every time (telemetry.npz,
events.jsonl, summary.json, map.npz, sweeps/): Rerun reads its files only one
version forward, so an `.rrd` is never the only copy of anything. Works on
interrupted runs too (whatever was written before the kill).

Entities (CONTRACTS.md section 8), all on the `sim` timeline (a duration):

- `world/terrain` (static Mesh3D), `world/structures/<name>` (static Mesh3D),
  `world/base`, `world/goal` (static Points3D)
- `world/sites/<name>` (static Points3D + `.../pad` ring); at the assessment:
  `world/sites/<name>/elevation` (Points3D, cell means) and
  `world/sites/<name>/assessment` (TextDocument: verdict, reason, metrics)
- `world/vehicle` (Transform3D per telemetry sample) with `world/vehicle/body` (static box)
- `world/trajectory` (LineStrips3D, the flown track so far), `world/plan/legs` (planned routes)
- `world/lidar/points` (Points3D, one row per scan of every saved sweep)
- `world/rover` (Transform3D: where it waits from the `mission_start` event, then every sample of the
  drive's track in telemetry.npz) with `world/rover/body` (static box), `world/rover/track`
  (LineStrips3D, the driven track so far) and `world/rover/path` (its planned path, at `rover_start`)
- `plots/<name>` (Scalars: altitude, speed, tilt, motor thrusts)
- `events` (TextLog, one row per event)
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from sim.record.recorder import EVENTS_FILE, MAP_FILE, SUMMARY_FILE, SWEEPS_DIR, TELEMETRY_FILE
from sim.record.runfolder import RunFolderError, load_npz, read_events, read_summary

# The flown track is re-logged at this many sim seconds apart (a growing strip per row).
TRACK_STEP_S = 1.0
# The rover's chassis (models/rover.xml: box 0.25 x 0.17 x 0.07 half sizes, 4 cm above the body origin).
ROVER_HALF_SIZE_M = (0.25, 0.17, 0.07)
ROVER_CENTRE_M = (0.0, 0.0, 0.04)
# Elevation map cells for the per-site map: the assessor's own cell size.
ELEVATION_CELL_M = 0.05


class ExportError(RunFolderError):
    """The folder cannot be exported (not a run folder), or no format was asked for."""


# Issue 29: structures the prior map lacked, and the cells the flight learned (as on the video).
UNMAPPED_RGB = [242, 140, 25]
LEARNED_RGB = [25, 217, 242]


def world_map_arrays(scenario, world) -> dict[str, np.ndarray]:
    """What `map.npz` holds: terrain heights, structure outlines, base, goal and site geometry."""
    terrain = world.geometry.terrain
    outlines = [s.footprint_outline_xy() for s in world.geometry.structures]
    unmapped = {cfg.name for cfg in scenario.structures if not cfg.in_prior}
    return {
        "terrain_heights_m": np.asarray(terrain.heights_m, np.float32),
        "terrain_origin_xy_m": np.asarray(terrain.origin_xy_m, float),
        "terrain_resolution_m": np.float64(terrain.resolution_m),
        "structure_names": np.array([s.name for s in world.geometry.structures], dtype=str),
        # false: missing from the prior map (issue 29), drawn in its own colour
        "structure_in_prior": np.array([s.name not in unmapped for s in world.geometry.structures], bool),
        "structure_z_m": np.array([[s.bottom_z_m, s.top_z_m] for s in world.geometry.structures], float).reshape(-1, 2),
        "structure_outline_sizes": np.array([len(o) for o in outlines], np.int32),
        "structure_outlines_xy_m": (np.concatenate(outlines) if outlines else np.zeros((0, 2))).astype(float),
        "site_names": np.array([s.name for s in scenario.sites], dtype=str),
        "site_ground_m": np.asarray(world.site_ground_m, float).reshape(-1, 3),
        "pad_radius_m": np.float64(scenario.world.pad_radius_m),
        "base_m": np.asarray(world.base_ground_m, float),
        "goal_xy_m": np.asarray(scenario.goal_xy, float),
    }


def _height_colors(z: np.ndarray) -> np.ndarray:
    """Blue (low) to yellow (high) over the 5th-95th percentile."""
    if len(z) == 0:
        return np.zeros((0, 3), np.uint8)
    lo, hi = np.percentile(z, [5, 95])
    u = np.clip((z - lo) / max(hi - lo, 1e-6), 0.0, 1.0)[:, None]
    return (np.array([40, 80, 230]) * (1 - u) + np.array([250, 220, 40]) * u).astype(np.uint8)


def _terrain_mesh(heights: np.ndarray, origin: np.ndarray, res: float, max_cells: int = 160):
    step = max(1, int(np.ceil(max(heights.shape) / max_cells)))
    h = heights[::step, ::step]
    ny, nx = h.shape
    xs = origin[0] + np.arange(nx) * res * step
    ys = origin[1] + np.arange(ny) * res * step
    X, Y = np.meshgrid(xs, ys)
    vertices = np.stack([X.ravel(), Y.ravel(), h.ravel()], axis=1)
    idx = np.arange(nx * ny).reshape(ny, nx)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    triangles = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])
    return vertices, triangles


def _prism_mesh(outline: np.ndarray, z0: float, z1: float):
    """A vertical prism over a convex footprint outline (boxes and cylinders both are)."""
    k = len(outline)
    bottom = np.column_stack([outline, np.full(k, z0)])
    top = np.column_stack([outline, np.full(k, z1)])
    vertices = np.concatenate([bottom, top])
    i = np.arange(k)
    j = (i + 1) % k
    sides = np.concatenate([np.stack([i, j, k + j], 1), np.stack([i, k + j, k + i], 1)])
    caps = np.concatenate([np.stack([np.zeros(k - 2, int), i[1:-1], i[2:]], 1),
                           np.stack([np.full(k - 2, k), k + i[2:], k + i[1:-1]], 1)])
    return vertices, np.concatenate([sides, caps])


def _ring(center: np.ndarray, radius: float, n: int = 48) -> np.ndarray:
    a = np.linspace(0, 2 * np.pi, n + 1)
    return np.column_stack([center[0] + radius * np.cos(a), center[1] + radius * np.sin(a),
                            np.full(n + 1, center[2] + 0.05)])


def export_rerun(run_dir: str | Path, out_path: str | Path | None = None) -> dict[str, Any]:
    """Write the recording; returns what went in (entity -> rows logged) and the path."""
    import rerun as rr

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise ExportError(f"{run_dir}: no such folder")
    telemetry = load_npz(run_dir / TELEMETRY_FILE)
    events = read_events(run_dir / EVENTS_FILE)
    if telemetry is None and not events:
        raise ExportError(f"{run_dir}: not a run folder (no {TELEMETRY_FILE} or {EVENTS_FILE})")
    summary = read_summary(run_dir / SUMMARY_FILE) or {}
    world_map = load_npz(run_dir / MAP_FILE)
    out_path = Path(out_path) if out_path else run_dir / "run.rrd"
    out_path.parent.mkdir(parents=True, exist_ok=True)
    counts: dict[str, int] = {}

    rec = rr.RecordingStream("landsite", recording_id=f"{summary.get('scenario', run_dir.name)}-{run_dir.resolve()}")
    rec.save(str(out_path))

    def log(entity: str, archetype, t_s: float | None = None, static: bool = False) -> None:
        if t_s is not None:
            rec.set_time("sim", duration=float(t_s))
        rec.log(entity, archetype, static=static)
        counts[entity] = counts.get(entity, 0) + 1

    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    # ---------------------------------------------------------------- static world
    site_ground: dict[str, np.ndarray] = {}
    if world_map is not None:
        v, f = _terrain_mesh(world_map["terrain_heights_m"].astype(float), world_map["terrain_origin_xy_m"],
                             float(world_map["terrain_resolution_m"]))
        log("world/terrain", rr.Mesh3D(vertex_positions=v, triangle_indices=f,
                                       vertex_colors=_height_colors(v[:, 2]) // 2 + 60), static=True)
        start = 0
        names = world_map["structure_names"]
        in_prior = world_map["structure_in_prior"] if "structure_in_prior" in world_map else np.ones(len(names), bool)
        for name, (z0, z1), size, mapped in zip(names, world_map["structure_z_m"],
                                                world_map["structure_outline_sizes"], in_prior):
            outline = world_map["structure_outlines_xy_m"][start:start + size]
            start += size
            v, f = _prism_mesh(outline, float(z0), float(z1))
            log(f"world/structures/{name}", rr.Mesh3D(vertex_positions=v, triangle_indices=f,
                                                      albedo_factor=[150, 150, 160] if mapped else UNMAPPED_RGB),
                static=True)
        log("world/base", rr.Points3D([world_map["base_m"]], radii=0.6, colors=[[80, 200, 255]], labels=["base"]),
            static=True)
        goal_xy = world_map["goal_xy_m"]
        log("world/goal", rr.Points3D([[goal_xy[0], goal_xy[1], float(world_map["base_m"][2])]], radii=0.6,
                                      colors=[[255, 120, 200]], labels=["goal"]), static=True)
        site_ground = {str(n): g for n, g in zip(world_map["site_names"], world_map["site_ground_m"])}
        pad_radius = float(world_map["pad_radius_m"])
    else:
        start_event = next((e for e in events if e.get("kind") == "mission_start"), {})
        site_ground = {k: np.asarray(v, float) for k, v in (start_event.get("site_ground_m") or {}).items()}
        pad_radius = 3.0
    for name, ground in site_ground.items():
        log(f"world/sites/{name}", rr.Points3D([ground], radii=0.3, labels=[name], colors=[[200, 200, 200]]),
            static=True)
        log(f"world/sites/{name}/pad", rr.LineStrips3D([_ring(ground, pad_radius)], radii=0.05,
                                                       colors=[[200, 200, 200]]), static=True)
    log("world/vehicle/body", rr.Boxes3D(half_sizes=[[0.25, 0.25, 0.06]], colors=[[255, 140, 40]]), static=True)

    # ---------------------------------------------------------------- telemetry
    if telemetry is not None and len(telemetry.get("time_s", ())):
        from sim.record.plots import tilt_deg

        t = telemetry["time_s"]
        times = [rr.TimeColumn("sim", duration=t)]
        pos = telemetry["position_m"]
        quat = telemetry["attitude_quat"][:, [1, 2, 3, 0]]  # MuJoCo wxyz -> Rerun xyzw
        rec.send_columns("world/vehicle", indexes=times,
                         columns=rr.Transform3D.columns(translation=pos, quaternion=quat))
        counts["world/vehicle"] = len(t)
        series = {"plots/altitude_m": pos[:, 2], "plots/speed_mps": np.linalg.norm(telemetry["velocity_mps"], axis=1),
                  "plots/tilt_deg": tilt_deg(telemetry["attitude_quat"])}
        if "setpoint_position_m" in telemetry:
            series["plots/altitude_setpoint_m"] = telemetry["setpoint_position_m"][:, 2]
        for k in range(telemetry["motor_thrust_n"].shape[1] if "motor_thrust_n" in telemetry else 0):
            series[f"plots/motor_thrust_n/{k}"] = telemetry["motor_thrust_n"][:, k]
        for entity, values in series.items():
            rec.send_columns(entity, indexes=times, columns=rr.Scalars.columns(scalars=np.asarray(values, float)))
            counts[entity] = len(t)
        for t_end in np.arange(t[0], t[-1] + TRACK_STEP_S, TRACK_STEP_S):
            upto = pos[t <= t_end]
            if len(upto) > 1:
                log("world/trajectory", rr.LineStrips3D([upto[::5]], radii=0.05, colors=[[60, 120, 255]]), t_end)

    _log_rover(rec, log, counts, telemetry, events, world_map)

    legs = [np.asarray(leg["waypoints_m"], float) for leg in summary.get("legs") or [] if leg.get("waypoints_m")]
    if legs:
        log("world/plan/legs", rr.LineStrips3D(legs, radii=0.08, colors=[[230, 60, 230]]), static=True)

    # ---------------------------------------------------------------- sweeps
    for path in sorted((run_dir / SWEEPS_DIR).glob("sweep_*.npz")):
        sweep = load_npz(path)
        points, sizes = sweep["points_m"].astype(float), sweep["scan_sizes"]
        offsets = np.concatenate([[0], np.cumsum(sizes)])
        for k, t_scan in enumerate(sweep["scan_t_s"]):
            p = points[offsets[k]:offsets[k + 1]]
            log("world/lidar/points", rr.Points3D(p, radii=0.02, colors=_height_colors(p[:, 2])), t_scan)

    # ---------------------------------------------------------------- events and assessments
    learned: list = []
    for event in events:
        kind, t_s = event.get("kind", "?"), event.get("t_s", 0.0)
        if kind == "map_learned" and event.get("cells_m"):
            # the cells the flight mapped occupied that the prior map lacked, as they are learned
            learned.extend(event["cells_m"])
            log("world/map/learned", rr.Points3D(np.asarray(learned, float), radii=float(event.get("cell_m", 1.0)) / 2,
                                                 colors=[LEARNED_RGB]), t_s)
            continue
        details = {k: v for k, v in event.items() if k not in ("t_s", "kind", "plan", "problem", "metrics")}
        level = "WARN" if kind in ("safety_stop", "recorder_closed", "rescan", "fault_detected", "fault_response") else "INFO"
        log("events", rr.TextLog(f"{kind}: " + json.dumps(details)[:300], level=level), t_s)
        if kind == "site_assessed" and not event.get("quick"):
            name = event.get("site")
            verdict = "landable" if event.get("landable") else "not landable"
            metrics = event.get("metrics") or {}
            lines = [f"# {name}: {verdict}", "", f"reason: {event.get('reason')}", f"truth: {event.get('truth')}",
                     f"sweeps: {event.get('sweeps')}, scans: {event.get('scans')}", ""]
            lines += [f"- {k}: {v}" for k, v in metrics.items() if not isinstance(v, (dict, list))]
            log(f"world/sites/{name}/assessment", rr.TextDocument("\n".join(lines), media_type="text/markdown"), t_s)
            cells = _site_elevation(run_dir, name, site_ground.get(name), pad_radius)
            if cells is not None:
                log(f"world/sites/{name}/elevation",
                    rr.Points3D(cells, radii=ELEVATION_CELL_M / 2, colors=_height_colors(cells[:, 2])), t_s)
    rec.flush()
    rec.disconnect()
    return {"path": str(out_path), "entities": counts}


def _terrain_z(world_map, xy: np.ndarray) -> np.ndarray | None:
    """The map's terrain height at each point (nearest grid node), or None without map.npz."""
    if world_map is None:
        return None
    heights = world_map["terrain_heights_m"].astype(float)
    ij = np.round((np.asarray(xy, float) - world_map["terrain_origin_xy_m"])
                  / float(world_map["terrain_resolution_m"])).astype(int)
    ix = np.clip(ij[:, 0], 0, heights.shape[1] - 1)
    iy = np.clip(ij[:, 1], 0, heights.shape[0] - 1)
    return heights[iy, ix]


def _log_rover(rec, log, counts: dict[str, int], telemetry, events, world_map) -> None:
    """The rover: its pose where it waits (the `mission_start` event), then its drive (telemetry.npz's
    `rover_*` series), the driven track so far, and the planned path (the `rover_start` event)."""
    import rerun as rr

    start = next((e for e in events if e.get("kind") == "mission_start"), {})
    track_t = None if telemetry is None else telemetry.get("rover_time_s")
    if start.get("rover_m") is None and (track_t is None or not len(track_t)):
        return  # the rover off, or a run folder from before it was recorded
    log("world/rover/body", rr.Boxes3D(half_sizes=[ROVER_HALF_SIZE_M], centers=[ROVER_CENTRE_M],
                                       colors=[[230, 200, 40]]), static=True)
    if start.get("rover_m") is not None:
        w, x, y, z = start["rover_quat"]
        log("world/rover", rr.Transform3D(translation=start["rover_m"], quaternion=[x, y, z, w]), start.get("t_s", 0.0))
    for event in events:
        if event.get("kind") == "rover_start" and event.get("path_m"):
            xy = np.asarray(event["path_m"], float).reshape(-1, 2)
            z = _terrain_z(world_map, xy)
            z = np.full(len(xy), float((start.get("rover_m") or [0, 0, 0])[2])) if z is None else z + 0.05
            log("world/rover/path", rr.LineStrips3D([np.column_stack([xy, z])], radii=0.04, colors=[[255, 230, 60]]),
                event["t_s"])
    if track_t is not None and len(track_t):
        pos, quat = telemetry["rover_position_m"], telemetry["rover_attitude_quat"][:, [1, 2, 3, 0]]  # wxyz -> xyzw
        rec.send_columns("world/rover", indexes=[rr.TimeColumn("sim", duration=track_t)],
                         columns=rr.Transform3D.columns(translation=pos, quaternion=quat))
        counts["world/rover"] = counts.get("world/rover", 0) + len(track_t)
        for t_end in np.arange(track_t[0], track_t[-1] + TRACK_STEP_S, TRACK_STEP_S):
            upto = pos[track_t <= t_end]
            if len(upto) > 1:
                log("world/rover/track", rr.LineStrips3D([upto], radii=0.04, colors=[[240, 170, 30]]), t_end)


def _site_elevation(run_dir: Path, site: str, ground: np.ndarray | None, pad_radius_m: float) -> np.ndarray | None:
    """Cell means of every point the sweeps of `site` saw (the assessor's map), as (k, 3) points."""
    from perception.elevation import ElevationMap

    paths = sorted((run_dir / SWEEPS_DIR).glob(f"sweep_*_{site}.npz"))
    if ground is None or not paths:
        return None
    emap = ElevationMap(tuple(ground[:2]), half_size_m=pad_radius_m, cell_m=ELEVATION_CELL_M)
    for path in paths:
        sweep = load_npz(path)
        if str(sweep["site"]) == site:
            pts = sweep["points_m"].astype(float)
            emap.add_points(pts[pts[:, 2] < ground[2] + 3.0])  # not the ceiling or an overhang
    x, y = emap.cell_centers()
    z = emap.mean
    known = emap.count > 0
    return np.column_stack([x[known], y[known], z[known]])
