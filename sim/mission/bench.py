"""`landsite bench mission`: simulated seconds per wall second of a whole mission.

Measured in the same run: the mission as `landsite run` flies it (recorder
writing events and telemetry, no video) against the issue's target of 20x
real time, with the bare physics of the same world (`mj_step` only, motors
at hover) as the ceiling; a second, timed flight splits the wall time into
phases (docs/recording.md); with video, the same mission again rendering
and encoding the video, beside the run without.
"""
from __future__ import annotations

from pathlib import Path
from typing import Iterator

TARGET_REALTIME_FACTOR = 20.0
DEFAULT_SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "regression" / "paper_blocked_first.toml"
PHASES = ("physics", "estimate", "control", "monitors", "lidar", "assessment", "recording")
FAILED_OUTCOMES = ("crashed", "timeout", "aborted", "landing_aborted")


def _fly(scenario, out: Path, video, timed: bool = False) -> tuple[dict, dict | None, dict | None]:
    """One mission as `landsite run` flies it; with `timed`, also the wall seconds per phase."""
    from sim.mission.executive import Mission, plan_mission
    from sim.record.recorder import Recorder
    from sim.world.build import build_world

    world = build_world(scenario, markers=video is not None)
    problem, plan, routes = plan_mission(scenario, world)
    phases = dict.fromkeys(PHASES, 0.0) if timed else None
    with Recorder(out, world.model, video=video, run_info={"scenario": scenario.name}) as rec:
        mission = Mission(scenario, world, problem, plan, routes, recorder=rec)
        restore = _time_phases(mission, rec, phases) if timed else []
        try:
            summary = mission.run()
        finally:
            for obj, name, original in restore:
                setattr(obj, name, original)
        stats = rec.stats().to_dict()
        rec.finish(summary)
    if timed:
        looped = mission.flight.phase_times_s
        # the compiled loop's share of the per-tick monitoring and logging (its `TickWatch`)
        phases["monitors"] += looped.pop("watch")
        phases.update(looped)
        phases["other"] = summary["wall_time_s"] - sum(phases.values())
    return summary, stats, phases


def _time_phases(mission, recorder, phases: dict) -> list:
    """Wrap the mission's parts in clocks; returns what to put back. The flight loop
    times physics, estimate, control and its share of the monitors itself (`Flight.time_phases`)."""
    import time

    import perception.assess
    from perception.elevation import ElevationMap

    def timed(fn, key):
        def wrapper(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                phases[key] += time.perf_counter() - t0
        return wrapper

    # Class and module attributes are put back afterwards; instance ones die with the mission.
    restore = [(perception.assess, "assess_site", perception.assess.assess_site),
               (ElevationMap, "add_scan", ElevationMap.add_scan)]
    perception.assess.assess_site = timed(perception.assess.assess_site, "assessment")
    ElevationMap.add_scan = timed(ElevationMap.add_scan, "assessment")
    mission._monitor = timed(mission._monitor, "monitors")
    mission.lidar.scan = timed(mission.lidar.scan, "lidar")
    for name in ("telemetry", "event", "frame", "sweep"):
        if hasattr(recorder, name):
            setattr(recorder, name, timed(getattr(recorder, name), "recording"))
    mission.flight.time_phases()
    return restore


def _bare_physics_realtime_factor(scenario, sim_s: float = 10.0, rover_on_terrain: bool = False) -> float:
    """`mj_step` alone, vehicle on the base pad at hover thrust; the rover parked (as while the
    vehicle flies) or standing on the terrain with its wheel contacts (as while it drives)."""
    import time

    import mujoco

    from sim.physics.vehicle import Vehicle
    from sim.world.build import build_world

    world = build_world(scenario, markers=False)  # the world a mission without video flies
    world.rover_parked(not rover_on_terrain)
    vehicle = Vehicle(world.model, world.data)
    vehicle.write_thrusts(world.data, vehicle.airframe.hover_thrusts_n)
    m, d = world.model, world.data
    steps = int(sim_s / m.opt.timestep)
    start = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(m, d)
    return steps * m.opt.timestep / (time.perf_counter() - start)


def _bench_one(scenario, tmp: Path, repeat: int) -> tuple[dict, dict]:
    """Rounds interleave the plain mission, the timed one and bare physics, so a burst of
    load from other processes hits them alike; each figure is the best of its rounds."""
    best_wall, best_bare, best_bare_drive, phases, summary = float("inf"), 0.0, 0.0, None, None
    for r in range(repeat):
        summary, _, _ = _fly(scenario, tmp / f"plain{r}", None)
        best_wall = min(best_wall, summary["wall_time_s"])
        timed_summary, _, timed_phases = _fly(scenario, tmp / f"timed{r}", None, timed=True)
        if phases is None or timed_summary["wall_time_s"] < phases["wall_time_s"]:
            phases = timed_phases | {"wall_time_s": timed_summary["wall_time_s"]}
        best_bare = max(best_bare, _bare_physics_realtime_factor(scenario))
        if (summary.get("land2goal") or {}).get("drive_time_s"):
            best_bare_drive = max(best_bare_drive, _bare_physics_realtime_factor(scenario, rover_on_terrain=True))
    rtf = summary["sim_time_s"] / best_wall
    # The same world in the configuration of each part of the mission, weighted by its simulated time:
    # while the rover drives, its wheel contacts on the height field cost as much again as the flight.
    drive_s = (summary.get("land2goal") or {}).get("drive_time_s") or 0.0
    bare_phased = summary["sim_time_s"] / ((summary["sim_time_s"] - drive_s) / best_bare
                                           + (drive_s / best_bare_drive if drive_s else 0.0))
    timed_wall = phases.pop("wall_time_s")
    result = {"scenario": scenario.name, "outcome": summary["outcome"], "sim_time_s": summary["sim_time_s"],
              "wall_time_s": best_wall, "realtime_factor": rtf, "ratio_to_target": rtf / TARGET_REALTIME_FACTOR,
              "bare_physics_realtime_factor": best_bare, "ratio_to_bare_physics": rtf / best_bare,
              "bare_physics_rover_driving_realtime_factor": best_bare_drive or None,
              "bare_physics_mission_phases_realtime_factor": bare_phased,
              "ratio_to_bare_physics_mission_phases": rtf / bare_phased,
              "phase_wall_s": phases, "phase_fraction": {k: v / timed_wall for k, v in phases.items()},
              "timed_wall_time_s": timed_wall,
              # the rover's drive after touchdown is part of the mission and of its realtime factor
              "rover": summary.get("land2goal")}
    return result, summary


def bench_missions(scenarios, repeat: int, video: bool = False,
                   video_size: str | None = None) -> Iterator[tuple[dict, dict]]:
    """(result, summary) per scenario as each is measured (`repeat` rounds; with `video` also flown once
    rendering the video at `video_size`), the run folders in a temporary folder."""
    import tempfile

    with tempfile.TemporaryDirectory(prefix="landsite_bench_") as tmp:
        for i, scenario in enumerate(scenarios):
            one, summary = _bench_one(scenario, Path(tmp) / str(i), repeat)
            if video:
                from sim.record.video import VideoConfig

                config = VideoConfig.from_options(size=video_size)
                vsummary, stats, _ = _fly(scenario, Path(tmp) / f"video{i}", config)
                rtf_v = vsummary["sim_time_s"] / vsummary["wall_time_s"]
                one.update(realtime_factor_video=rtf_v, wall_time_video_s=vsummary["wall_time_s"],
                           video_vs_no_video=rtf_v / one["realtime_factor"],
                           video_size_px=[config.width_px, config.height_px], video_fps=config.fps, recorder=stats)
            yield one, summary


def combine(results: list[dict]) -> dict:
    """One scenario: its figures at the top level; several: the worst ratio to bare physics there, and all."""
    worst = min(results, key=lambda r: r["ratio_to_bare_physics"])
    out = {**worst, "target_realtime_factor": TARGET_REALTIME_FACTOR}
    if len(results) > 1:
        out.update(scenarios=results, min_ratio_to_bare_physics=worst["ratio_to_bare_physics"],
                   min_ratio_to_bare_physics_mission_phases=min(r["ratio_to_bare_physics_mission_phases"]
                                                                for r in results),
                   total_sim_time_s=sum(r["sim_time_s"] for r in results),
                   total_wall_time_s=sum(r["wall_time_s"] for r in results))
    return out
