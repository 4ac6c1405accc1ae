"""Scenario documents for the fuzz tests: the repository's own scenarios and generated ones of the same
structure, before mutation; and the second validation an accepted scenario must pass."""
from __future__ import annotations

import math
import tomllib
from pathlib import Path

from hypothesis import strategies as st

from fuzzing import REPO, finite_everywhere

SCENARIO_FILES = sorted([*REPO.glob("scenarios/*.toml"), *REPO.glob("scenarios/regression/*.toml")])


def _repo_doc(path: Path) -> dict:
    raw = tomllib.loads(path.read_text())
    world = raw.get("world", {})
    if "heightmap" in world:  # the fuzzed copy is written elsewhere: keep its heightmap found
        world["heightmap"] = str((path.parent / world["heightmap"]).resolve())
    return raw


REPO_DOCS = {p.name: _repo_doc(p) for p in SCENARIO_FILES}

coord = st.floats(-60, 60, allow_nan=False).map(lambda v: round(v, 2))


@st.composite
def generated_docs(draw) -> dict:
    """A scenario of the documented structure with plausible values: many are valid, some break a rule that
    involves several keys (a site off the map, a structure over a pad), which is the reader's job to say."""
    size = draw(st.sampled_from([60, 120, 160]))
    doc: dict = {"name": draw(st.from_regex(r"[a-z][a-z0-9_]{0,10}", fullmatch=True)),
                 "seed": draw(st.integers(0, 2**32)),
                 "world": {"size_m": [size, size], "terrain": draw(st.sampled_from(["flat", "hills"]))},
                 "base": {"xy": [draw(coord), draw(coord)]}, "goal": {"xy": [draw(coord), draw(coord)]}}
    if draw(st.booleans()):
        doc["world"]["relief_m"] = draw(st.floats(0, 10))
    if draw(st.booleans()):
        doc["planner"] = {"memory_slots": draw(st.integers(0, 4)),
                          "algorithm": draw(st.sampled_from(["ppcp", "exact", "assumptive"])),
                          "land2goal_factor": draw(st.floats(0, 10))}
    sites = []
    for i in range(draw(st.integers(1, 4))):
        truth = draw(st.sampled_from(["clear", "blocked", "slope", "rough"]))
        site = {"name": f"s{i}", "xy": [draw(coord), draw(coord)], "p_good": draw(st.floats(0, 1)),
                "sense_cost": draw(st.floats(0, 100)), "land_cost": draw(st.floats(0, 100)), "truth": truth}
        if draw(st.booleans()):
            site["quicksense_cost"] = draw(st.floats(0, 30))
        if truth == "blocked":
            site["obstacle"] = draw(st.sampled_from(["parked_quadrotor", "crate", "rocks"]))
        elif truth == "slope":
            site["slope_deg"] = draw(st.floats(11, 40))
        elif truth == "rough":
            site["rubble_m"] = draw(st.floats(0.05, 0.5))
        sites.append(site)
    doc["sites"] = sites
    if draw(st.booleans()):
        doc["structures"] = [draw(st.one_of(
            st.fixed_dictionaries({"shape": st.just("box"), "xy": st.tuples(coord, coord).map(list),
                                   "size_m": st.tuples(st.floats(0.5, 20), st.floats(0.5, 20),
                                                       st.floats(0.5, 20)).map(list)},
                                  optional={"yaw_deg": st.floats(-90, 90)}),
            st.fixed_dictionaries({"shape": st.just("cylinder"), "xy": st.tuples(coord, coord).map(list),
                                   "radius_m": st.floats(0.1, 5), "height_m": st.floats(1, 20)})))
            for _ in range(draw(st.integers(1, 2)))]
    if draw(st.booleans()):
        doc["wind"] = {"mean_mps": [draw(st.floats(-4, 4)), draw(st.floats(-4, 4))], "gust_mps": draw(st.floats(0, 2))}
    if draw(st.booleans()):
        doc["mission"] = {"cruise_speed_mps": draw(st.floats(1, 10)), "cruise_height_m": draw(st.floats(2, 20))}
    if draw(st.booleans()):
        doc["controller"] = {"position": {"xy_p": draw(st.floats(0.1, 3))}}
    if draw(st.booleans()):
        doc["faults"] = [draw(fault_tables()) for _ in range(draw(st.integers(1, 3)))]
    if draw(st.booleans()):
        doc["expect"] = {"outcome": "landed", "landed_site": "s0"}
    return doc


@st.composite
def fault_tables(draw) -> dict:
    """One `[[faults]]` table of any kind with its keys in range (some with an end before the start)."""
    kind = draw(st.sampled_from(["lidar_dropout", "lidar_bias", "motor_degraded", "estimate_drift", "gust_burst"]))
    table: dict = {"kind": kind, "start_s": draw(st.floats(0, 100))}
    if draw(st.booleans()):
        table["end_s"] = draw(st.floats(0, 200))
    if kind == "lidar_dropout" and draw(st.booleans()):
        table["fraction"] = draw(st.floats(0, 1))
    elif kind == "lidar_bias":
        table["bias_m"] = draw(st.floats(-2, 2))
    elif kind == "motor_degraded":
        table.update(motor=draw(st.integers(0, 3)), efficiency=draw(st.floats(0, 1)))
    elif kind == "estimate_drift":
        table["drift_mps"] = [draw(st.floats(-1, 1)) for _ in range(3)]
    elif kind == "gust_burst":
        table["speed_mps"] = [draw(st.floats(-10, 10)) for _ in range(2)]
    return table


def base_docs() -> st.SearchStrategy:
    return st.one_of(st.sampled_from(sorted(REPO_DOCS)).map(lambda name: REPO_DOCS[name]), generated_docs())


def revalidate(scenario, raw: dict, source: str, base_dir: Path) -> None:
    """An accepted scenario validates again: the same document gives the same Scenario, every number in it
    is finite, and its priors make a problem the planner's own validator accepts (with straight-line fly
    costs standing in for the routes, which take a second each to plan)."""
    import numpy as np

    from planner.problem import LandingProblem
    from sim.world.scenario import parse_scenario

    finite_everywhere(scenario)
    assert parse_scenario(raw, source=source, base_dir=base_dir) == scenario
    points = np.array([scenario.base_xy] + [s.xy for s in scenario.sites])
    fly = np.linalg.norm(points[:, None] - points[None, :], axis=2)
    l2g = [s.land2goal_cost if s.land2goal_cost is not None
           else scenario.planner.land2goal_factor * math.dist(s.xy, scenario.goal_xy) for s in scenario.sites]
    LandingProblem.from_matrix(
        names=scenario.site_names, p_good=[s.p_good for s in scenario.sites],
        sense_cost=[s.sense_cost for s in scenario.sites], land_cost=[s.land_cost for s in scenario.sites],
        land2goal_cost=l2g, quicksense_cost=[s.quicksense_cost for s in scenario.sites],
        return2base_cost=fly[1:, 0] + scenario.planner.return2base_penalty, fly_cost=fly, source=source)
