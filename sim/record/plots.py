"""PNG plots of a finished (or interrupted) run, into its output folder.

- `top_view.png`: terrain heights, the structures (footprints shaded by top
  height), base, goal, sites coloured by perceived outcome, the planned path of
  each flown leg (dashed) beside the flown path, and the policy tree.
- `timeseries.png`: altitude, speed, tilt and motor thrusts over time, with
  the mission phases as background bands.
- `assessment_<site>.png`: each sensed site's elevation map and verdict, by
  `perception.assess.plot_assessment`.

Inputs are the run's own files (`summary.json`, `telemetry.npz`) plus the
scenario and its world geometry (`sim.world.geometry.MapGeometry`: terrain and structures). Matplotlib runs headless (Agg figures, no
pyplot state), so plotting is safe from any thread.
"""
from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from controller.state import tilt_rad
from sim.record.recorder import SUMMARY_FILE, OutputWriteError
from sim.record.runfolder import load_telemetry, read_summary

OUTCOME_COLORS = {"good": "#2ca02c", "bad": "#d62728", "unknown": "#9e9e9e"}
PLANNED_PATH_COLOR = "#e03ce6"   # the video's planned-path magenta; the flown path is blue
# Structure footprints take this part of the grey colormap (low = light), so the
# lowest stays visible on the terrain and the tallest does not hide its label.
STRUCTURE_SHADES = (0.3, 0.85)
PHASE_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
                "#7f7f7f", "#bcbd22", "#17becf")


def _figure(width_in: float, height_in: float):
    from matplotlib.figure import Figure

    return Figure(figsize=(width_in, height_in), dpi=100, layout="constrained")


def tilt_deg(attitude_quat: np.ndarray) -> np.ndarray:
    """Angle between body z and world z, from [w, x, y, z] quaternions (n, 4)."""
    return np.degrees(tilt_rad(attitude_quat))


def phase_spans(time_s: np.ndarray, phase: np.ndarray) -> list[tuple[str, float, float]]:
    """(phase, start, end) for each run of equal phase labels."""
    if len(time_s) == 0:
        return []
    change = np.flatnonzero(phase[1:] != phase[:-1]) + 1
    starts = np.r_[0, change]
    ends = np.r_[change, len(phase)]
    return [(str(phase[a]), float(time_s[a]), float(time_s[min(b, len(time_s) - 1)])) for a, b in zip(starts, ends)]


def _policy_dict(policy: Any) -> dict | None:
    if policy is None or isinstance(policy, dict):
        return policy
    from planner.policy import policy_to_dict

    return policy_to_dict(policy)


def _draw_policy(ax, policy: dict, points: np.ndarray) -> None:
    """Arrows of the policy tree over the map: points[0] is the base, points[i + 1] site i.
    Solid after a good outcome, dashed after a bad one; green arrows end in a landing."""

    def draw(node: dict, loc: int, depth: int, after_good: bool) -> None:
        if "fly_to" in node:
            target, landing = node["fly_to"] + 1, False
        elif "land" in node:
            target, landing = node["land"] + 1, True
        else:
            target, landing = 0, False
        if target != loc:
            ax.annotate("", points[target], points[loc], zorder=2,
                        arrowprops=dict(arrowstyle="->", linestyle="-" if after_good else "--",
                                        color="#2ca02c" if landing else "#444444",
                                        lw=max(0.6, 1.8 - 0.25 * depth), alpha=0.75, shrinkA=6, shrinkB=6))
        if landing:
            ax.scatter(*points[target], marker="v", s=70, c="#2ca02c", edgecolors="k", zorder=5)
        if "fly_to" in node:
            draw(node["if_good"], target, depth + 1, True)
            draw(node["if_bad"], target, depth + 1, False)

    draw(policy, 0, 0, True)


def _draw_structures(fig, ax, structures) -> None:
    """Footprints filled by top height (grey: darker is taller), each labelled with it;
    cylinders as circles. The patches carry gid "structure_<name>"."""
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import ListedColormap, Normalize
    from matplotlib.patches import Circle, Polygon

    tops = np.array([s.top_z_m for s in structures])
    cmap = ListedColormap(colormaps["Greys"](np.linspace(*STRUCTURE_SHADES, 256)))
    norm = Normalize(tops.min(), max(tops.max(), tops.min() + 1.0))
    for s in structures:
        style = dict(facecolor=cmap(norm(s.top_z_m)), edgecolor="k", lw=0.8, zorder=3, gid=f"structure_{s.name}")
        if s.shape == "cylinder":
            ax.add_patch(Circle(s.center_xy_m, s.half_xy_m[0], **style))
        else:
            ax.add_patch(Polygon(s.footprint_outline_xy(), closed=True, **style))
        ax.annotate(f"{s.name}\n{s.top_z_m:.1f} m", s.center_xy_m, ha="center", va="center", fontsize=6,
                    color="w" if norm(s.top_z_m) > 0.5 else "k", zorder=3)
    fig.colorbar(ScalarMappable(norm, cmap), ax=ax, label="structure top [m]", location="bottom", shrink=0.6,
                 aspect=40)


def _draw_planned_paths(ax, legs) -> None:
    """The planned path of each flown leg (`summary["legs"][i]["waypoints_m"]`), dashed and
    over the flown path: where the vehicle followed the plan, both show."""
    label = "planned paths"
    for leg in legs:
        waypoints = np.asarray(leg.get("waypoints_m", ()), float).reshape(-1, 3)
        if len(waypoints) >= 2:
            ax.plot(waypoints[:, 0], waypoints[:, 1], "--", color=PLANNED_PATH_COLOR, lw=1.4, label=label,
                    zorder=4.5, gid="planned_path")
            label = None


def top_view_figure(scenario, geometry, summary: Mapping[str, Any], telemetry: Mapping[str, np.ndarray] | None):
    """The top view as a matplotlib Figure (what `plot_top_view` saves)."""
    fig = _figure(7.5, 6.5)
    ax = fig.add_subplot()
    terrain = geometry.terrain
    h = terrain.heights_m
    ny, nx = h.shape
    x0, y0 = terrain.origin_xy_m
    extent = (x0, x0 + (nx - 1) * terrain.resolution_m, y0, y0 + (ny - 1) * terrain.resolution_m)
    image = ax.imshow(h, origin="lower", extent=extent, cmap="terrain", alpha=0.85)
    fig.colorbar(image, ax=ax, label="terrain height [m]", shrink=0.8)
    if np.ptp(h) > 1e-6:
        ax.contour(h, levels=10, origin="lower", extent=extent, colors="k", linewidths=0.3, alpha=0.4)

    sensed = summary.get("sensed") or {}
    landed = summary.get("landed_site")
    site_xy = np.array([s.xy for s in scenario.sites], float).reshape(-1, 2)
    points = np.vstack([np.asarray(scenario.base_xy, float), site_xy])
    policy = _policy_dict((summary.get("plan") or {}).get("policy"))
    if policy:
        _draw_policy(ax, policy, points)
    if geometry.structures:
        _draw_structures(fig, ax, geometry.structures)
    _draw_planned_paths(ax, summary.get("legs") or ())
    if telemetry is not None and len(telemetry.get("position_m", ())):
        path = telemetry["position_m"]
        ax.plot(path[:, 0], path[:, 1], color="#1f3cff", lw=1.6, label="flown path", zorder=4)
    for site, (x, y) in zip(scenario.sites, site_xy):
        outcome = sensed.get(site.name, "unknown")
        ax.scatter(x, y, s=160, c=OUTCOME_COLORS[outcome], edgecolors="k",
                   linewidths=2.5 if site.name == landed else 0.8, zorder=6)
        ax.annotate(f"{site.name}\np={site.p_good:.2f}", (x, y), textcoords="offset points", xytext=(8, 6),
                    fontsize=8, zorder=7)
    ax.scatter(*scenario.base_xy, marker="s", s=120, c="#1f77b4", edgecolors="k", label="base", zorder=6)
    ax.scatter(*scenario.goal_xy, marker="*", s=260, c="gold", edgecolors="k", label="goal", zorder=6)
    for outcome, colour in OUTCOME_COLORS.items():
        ax.scatter([], [], s=80, c=colour, edgecolors="k", label=f"site: {outcome}")
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    outcome = summary.get("outcome", "?") + (f" at {landed}" if landed else "")
    ax.set_title(f"{scenario.name}: {outcome}   (policy: solid after good, dashed after bad)", fontsize=10)
    ax.legend(loc="lower right", fontsize=7, framealpha=0.85)
    return fig


def plot_top_view(path_png: Path, scenario, geometry, summary: Mapping[str, Any],
                  telemetry: Mapping[str, np.ndarray] | None) -> Path:
    top_view_figure(scenario, geometry, summary, telemetry).savefig(path_png)
    return path_png


def plot_timeseries(path_png: Path, telemetry: Mapping[str, np.ndarray], title: str = "") -> Path:
    t = telemetry["time_s"]
    fig = _figure(9.0, 8.0)
    axes = fig.subplots(4, 1, sharex=True)
    pos = telemetry["position_m"]
    axes[0].plot(t, pos[:, 2], label="z")
    if "setpoint_position_m" in telemetry:
        axes[0].plot(t, telemetry["setpoint_position_m"][:, 2], "--", lw=0.9, label="z setpoint")
    axes[0].set_ylabel("altitude [m]")
    if "velocity_mps" in telemetry:
        vel = telemetry["velocity_mps"]
        axes[1].plot(t, np.linalg.norm(vel, axis=1), label="|v|")
        axes[1].plot(t, vel[:, 2], lw=0.8, label="v_z")
    if "setpoint_velocity_mps" in telemetry:
        axes[1].plot(t, np.linalg.norm(telemetry["setpoint_velocity_mps"], axis=1), "--", lw=0.9, label="|v| setpoint")
    axes[1].set_ylabel("speed [m/s]")
    if "attitude_quat" in telemetry:
        axes[2].plot(t, tilt_deg(telemetry["attitude_quat"]), label="tilt")
    axes[2].set_ylabel("tilt [deg]")
    if "motor_thrust_n" in telemetry:
        thrust = telemetry["motor_thrust_n"]
        for i in range(thrust.shape[1]):
            axes[3].plot(t, thrust[:, i], lw=0.7, label=f"rotor{i}")
    axes[3].set_ylabel("motor thrust [N]")
    axes[3].set_xlabel("sim time [s]")
    if "phase" in telemetry:
        spans = phase_spans(t, telemetry["phase"])
        colours = {name: PHASE_COLORS[i % len(PHASE_COLORS)]
                   for i, name in enumerate(dict.fromkeys(name for name, _, _ in spans))}
        for ax in axes:
            for name, start, end in spans:
                ax.axvspan(start, end, color=colours[name], alpha=0.12, lw=0)
        for name, colour in colours.items():
            axes[0].axvspan(np.nan, np.nan, color=colour, alpha=0.3, label=name)
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=7, ncol=4)
    axes[0].set_title(title, fontsize=10)
    fig.savefig(path_png)
    return path_png


def plot_assessments(out_dir: Path, assessments: Mapping[str, tuple[Any, Any]]) -> list[Path]:
    """`assessments`: site name -> (ElevationMap, Assessment). Replaces a previous run's maps."""
    from perception.assess import plot_assessment

    for stale in Path(out_dir).glob("assessment_*.png"):
        stale.unlink()
    paths = []
    for name, (elevation_map, assessment) in assessments.items():
        path = Path(out_dir) / f"assessment_{name}.png"
        paths.append(_whole(path, lambda p, e=elevation_map, a=assessment: plot_assessment(e, a, p)))
    return paths


def plot_run(out_dir: str | Path, scenario, geometry, summary: Mapping[str, Any] | None = None,
             assessments: Mapping[str, tuple[Any, Any]] | None = None) -> list[Path]:
    """All plots of one run; reads summary.json (unless given) and telemetry.npz from out_dir.
    `geometry` is the run's world geometry (`sim.world.geometry.MapGeometry`: terrain and structures)."""
    out_dir = Path(out_dir)
    if summary is None:
        summary = read_summary(out_dir / SUMMARY_FILE) or {}
    telemetry = load_telemetry(out_dir)
    paths = [_whole(out_dir / "top_view.png", lambda p: plot_top_view(p, scenario, geometry, summary, telemetry))]
    if telemetry is not None and len(telemetry["time_s"]):
        paths.append(_whole(out_dir / "timeseries.png", lambda p: plot_timeseries(p, telemetry, title=scenario.name)))
    else:
        (out_dir / "timeseries.png").unlink(missing_ok=True)
    paths += plot_assessments(out_dir, assessments or {})
    return paths


def _whole(path: Path, plot) -> Path:
    """`plot(png path)` into `<name>.tmp.png`, then renamed: a full disk leaves no half-written PNG
    (the temporary file is removed) and raises `OutputWriteError`."""
    tmp = path.with_name(path.stem + ".tmp.png")
    try:
        plot(tmp)
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OutputWriteError(f"{path}: cannot write ({exc.strerror or exc}); the run's other files are whole") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path
