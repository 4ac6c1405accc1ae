"""One mission into its run folder, as `landsite run` flies it.

Build the world, load (or compile) the numba kernels apart from planning
(`kernel_load_s`), plan on the prior map, and fly the policy with the
recorder writing the run folder (`sim/record/recorder.py`, docs/recording.md):
`map.npz` first, for `landsite export --rerun`, then events, telemetry,
video and the summary. Before the world is built and after planning, what
would make the run pointless or what the plan's numbers do not promise is
handed to `warn`, one line each.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable


@dataclass
class FlownRun:
    summary: dict[str, Any]
    world: Any      # sim.world.build.World
    mission: Any    # sim.mission.executive.Mission
    plan: Any       # planner's Plan
    kernel_load_s: float
    progress_shown: bool  # a progress callback was given to the mission


def preflight_warnings(scenario) -> list[str]:
    """Settings that will make the run pointless, found before the world is built."""
    from sim.mission.coverage import predict_coverage

    prediction = predict_coverage(scenario)
    return ([] if prediction.decidable else [prediction.warning(scenario)]) + wind_warnings(scenario)


def wind_warnings(scenario) -> list[str]:
    """A wind within the vehicle's authority but near it (beyond it, the scenario does not load)."""
    from sim.physics.flight import AUTHORITY_WARN_FRACTION
    from sim.world.scenario import describe_wind_need, wind_authority_of

    w = scenario.wind
    if w.gust_mps == 0 and not any(w.mean_mps):
        return []
    a = wind_authority_of(w, scenario.mission, scenario.controller_overrides)
    lines = []
    if a.near_limit:
        lines.append(f"{scenario.source}: wind: near the vehicle's authority ({100 * a.used_fraction:.0f} % of the "
                     f"horizontal force its limits allow, warned above {100 * AUTHORITY_WARN_FRACTION:.0f} %): "
                     f"{describe_wind_need(w, a)}")
    if not a.cruise_within:
        lines.append(f"{scenario.source}: wind: flying upwind at mission.cruise_speed_mps "
                     f"{scenario.mission.cruise_speed_mps:g} meets {a.cruise_airspeed_mps:.1f} m/s of airspeed, "
                     f"more than the {a.max_airspeed_mps:.1f} m/s the vehicle can hold against: upwind legs fall "
                     f"behind their trajectory (lower the cruise speed)")
    return lines


def plan_warnings(scenario, problem, plan) -> list[str]:
    """What the plan's numbers do not promise: PPCP without clear preferences, capped memory."""
    lines = []
    violations = problem.clear_preference_violations()
    if violations:
        j, i = violations[0]
        evaluated = plan.evaluated_cost if plan.evaluated_cost is not None else float("nan")
        lines.append(
            f"{scenario.source}: clear preferences do not hold ({len(violations)} pair(s), e.g. returning to base "
            f"from {problem.names[j]} costs {problem.return2base_cost[j]:.1f}, less than landing at "
            f"{problem.names[i]} instead): PPCP's estimate (expected_cost {plan.expected_cost:.1f}) may differ "
            f"from its tree's exact cost (evaluated_cost {evaluated:.1f}) and its optimality guarantee is void; "
            f"raise planner.return2base_penalty (docs/scenarios.md)")
    if plan.algorithm == "ppcp" and scenario.planner.memory_slots > plan.memory_slots:
        lines.append(f"{scenario.source}: planner.memory_slots {scenario.planner.memory_slots} capped at "
                     f"{plan.memory_slots}, the number of sites")
    return lines


def fly_to_folder(scenario, out: Path, video: bool = False, video_size: str | None = None, fps: int | None = None,
                  warn: Callable[[str], None] = lambda line: None,
                  progress: Callable[[], Callable[[str, float], None] | None] | None = None) -> FlownRun:
    """Fly `scenario` with its run folder written to `out` (made already); `progress()` gives the mission's
    progress callback (or None), asked for once the plan is made."""
    from sim.mission.executive import Mission, plan_mission
    from sim.mission.warmup import (warm_up_controller, warm_up_lidar, warm_up_mission, warm_up_perception,
                                    warm_up_planner)
    from sim.record.recorder import MAP_FILE, Recorder
    from sim.record.rerun_export import world_map_arrays
    from sim.world.build import build_world

    for line in preflight_warnings(scenario):
        warn(line)
    world = build_world(scenario, markers=video)  # the markers are drawn, nothing else reads them
    # Compiling (first run of a checkout) or loading the numba kernels is not planning: timed apart.
    kernel_load_s = (warm_up_planner(scenario.planner.algorithm) + warm_up_controller() + warm_up_lidar()
                     + warm_up_perception() + warm_up_mission())
    problem, plan, routes = plan_mission(scenario, world)
    for line in plan_warnings(scenario, problem, plan):
        warn(line)
    video_config = None
    if video:
        from sim.record.video import VideoConfig

        video_config = VideoConfig.from_options(video_size, fps)
    on_progress = progress() if progress else None
    with Recorder(out, world.model, video=video_config,
                  run_info={"scenario": scenario.name, "seed": scenario.seed, "source": scenario.source,
                            "kernel_load_s": kernel_load_s}) as rec:
        rec.save_arrays(MAP_FILE, **world_map_arrays(scenario, world))  # for `landsite export --rerun`
        mission = Mission(scenario, world, problem, plan, routes, recorder=rec, progress=on_progress)
        summary = mission.run()
        rec.finish(summary)
    return FlownRun(summary, world, mission, plan, kernel_load_s, on_progress is not None)


def plot_flown(out: Path, run: FlownRun) -> None:
    """The run's PNG plots (`sim/record/plots.py`), with the mission's own site assessments."""
    from sim.record.plots import plot_run

    plot_run(out, run.world.scenario, run.world.geometry, run.summary, assessments=run.mission.assessments)
