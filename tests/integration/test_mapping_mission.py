"""Issue 29 end to end with the physics: wrong prior maps flown by the mission (scan, map, brake, replan)."""
import json
from pathlib import Path

import numpy as np
import pytest

from sim.mission.executive import run_scenario
from sim.world.scenario import load_scenario
from tests.integration.declared_bad import declared_bad_scenario

pytestmark = pytest.mark.slow

SUITE = Path(__file__).resolve().parents[2] / "scenarios" / "regression"
WALL = SUITE / "unmapped_wall.toml"
SWITCH = SUITE / "unmapped_block_switch.toml"


def test_an_unmapped_wall_is_seen_braked_for_and_flown_around():
    summary = run_scenario(load_scenario(WALL))
    assert summary["outcome"] == "landed" and summary["landed_site"] == "site1"
    assert summary["replans"] >= 1
    assert 0.0 < summary["max_replan_time_s"] < 1.0
    (wall,) = summary["unmapped"]
    assert wall["name"] == "new_wall" and wall["first_seen_s"] is not None
    assert wall["min_clearance_m"] >= 0.3 and summary["min_clearance_m"] >= 0.3
    # the prior's route went through the wall: the flown leg is longer than the planned one
    (leg,) = summary["legs"]
    assert leg["flown_length_m"] > leg["planned_length_m"] + 3.0


def test_the_replan_events_carry_the_contracts_keys(tmp_path):
    from sim.mission.run import fly_to_folder

    fly_to_folder(load_scenario(WALL), tmp_path)
    events = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    replans = [e for e in events if e["kind"] == "replan"]
    assert replans
    for e in replans:  # CONTRACTS.md section 11
        assert {"t", "scope", "old_length_m", "new_length_m", "planning_time_s"} <= e.keys()
        assert e["scope"] in ("leg", "policy") and 0.0 < e["t"] <= e["t_s"]


def test_the_same_world_with_a_correct_prior_replans_nothing():
    summary = run_scenario(load_scenario(WALL, overrides={"structures.new_wall.in_prior": "true"}))
    assert summary["outcome"] == "landed"
    assert summary["replans"] == 0 and summary["policy_replans"] == 0 and summary["unmapped"] == []


def test_an_unmapped_block_switches_the_policy_to_the_other_site():
    sc = load_scenario(SWITCH)
    summary = run_scenario(sc)
    assert summary["plan"]["policy"]["fly_to"] == sc.site_names.index("site1")  # the prior's first choice
    assert summary["outcome"] == "landed" and summary["landed_site"] == "site2"
    assert summary["visited"] == ["site2"]
    assert summary["policy_replans"] >= 1
    assert all(u["min_clearance_m"] >= 0.3 for u in summary["unmapped"])
    given_up = [leg for leg in summary["legs"] if leg.get("given_up")]
    assert len(given_up) == 1 and given_up[0]["to"] == "site1"
    assert np.isfinite(summary["model_cost"])


MEMORY = SUITE / "memory_slot_route.toml"
# memory_slot_route (A sensed good and remembered, B blocked, back to A) with a wall the prior lacks along
# the line from A to B: seen from afar on the way to A, in the way of the prior's routes A -> B and B -> A.
WALL_BETWEEN = """
[[structures]]
name = "new_wall"
shape = "box"
xy = [14, 14]
size_m = [2, 24, 14]
yaw_deg = -45
in_prior = false
"""


def test_legs_planned_on_the_prior_are_replanned_around_a_structure_seen_earlier(tmp_path):
    text = MEMORY.read_text().replace('name = "memory_slot_route"', 'name = "memory_wall_between"')
    path = tmp_path / "memory_wall_between.toml"
    path.write_text(text + WALL_BETWEEN + "\n[rover]\nenabled = false\n")
    summary = run_scenario(load_scenario(path))
    assert summary["outcome"] == "landed" and summary["landed_site"] == "A"
    assert summary["visited"][:2] == ["A", "B"] and set(summary["visited"]) == {"A", "B"}
    (wall,) = summary["unmapped"]
    assert wall["first_seen_s"] < 20.0  # seen on the way to A, before the legs through it were flown
    assert wall["min_clearance_m"] >= 0.3 and summary["min_clearance_m"] >= 0.3
    # the way back to the remembered site is a Land leg: its replans plan the policy again too
    back = [leg for leg in summary["legs"] if leg["from"] == "B"]
    assert back and back[-1]["to"] == "A"


def test_the_rover_drives_round_a_structure_the_flight_learned(tmp_path):
    # The same world with the rover on: its ground path of the prior map from the goal to A crosses the wall
    # the prior lacks. Planned round what the flight learned stands on the ground, it arrives (on the prior's
    # grid it drove into the wall and timed out).
    text = MEMORY.read_text().replace('name = "memory_slot_route"', 'name = "memory_wall_between_rover"')
    path = tmp_path / "memory_wall_between_rover.toml"
    path.write_text(text + WALL_BETWEEN)
    summary = run_scenario(load_scenario(path))
    assert summary["outcome"] == "landed" and summary["landed_site"] == "A"
    assert summary["land2goal"]["outcome"] == "arrived"
    assert summary["min_clearance_m"] >= 0.3


def test_a_site_whose_hover_point_the_flight_finds_blocked_is_bad_and_the_policy_goes_on(tmp_path):
    # A 60 deg ramp 4 m tall: the flight maps it on the way, and the site's hover point 5 m up is within the
    # trajectories' clearance of what it learned. No safe path reaches it; the mission counted that a timeout
    # (this draw of test_declared_bad_sites, seed 7). Unreachable is bad: the policy's other branch lands.
    from sim.mission.run import fly_to_folder

    path = tmp_path / "tall_ramp_site.toml"
    path.write_text(declared_bad_scenario("slope", "slope_deg = 60.0", "flat", 7))
    summary = fly_to_folder(load_scenario(path), tmp_path / "out").summary
    assert summary["outcome"] == "landed" and summary["landed_site"] == "clear", summary["reason"]
    assert summary["sensed"]["bad"] == "bad" and summary["visited"] == ["clear"]
    assert summary["sense_reasons"]["bad"].startswith("unreachable: no safe path")
    events = [json.loads(line) for line in (tmp_path / "out" / "events.jsonl").read_text().splitlines()]
    assert [e["site"] for e in events if e["kind"] == "site_unreachable"] == ["bad"]


# An unmapped wall (taller than the airspace) across both the flight from the base to A and the rover's
# straight drive from the goal to A. On the prior map A is the better site (cheaper drive); once the flight
# has seen the wall, A's drive goes round the wall's north end (about 42 m instead of 24, land2goal x 5).
# The flight's own detour alone does not change the choice (landing at A after it was the outcome before
# the replan priced land2goal on the updated map); the dearer drive does: B is landed at.
WALL_ACROSS_THE_DRIVE = """
name = "unmapped_wall_rover"
seed = 11
[world]
size_m = [160, 120]
terrain = "flat"
[base]
xy = [-60, 0]
[goal]
xy = [-5, 0]
[planner]
land2goal_factor = 5.0
return2base_penalty = 300.0
[[structures]]
name = "new_wall"
shape = "box"
xy = [5, -22.5]
size_m = [2, 75, 20]
in_prior = false
[[sites]]
name = "A"
xy = [20, 0]
p_good = 0.9
sense_cost = 10.0
land_cost = 20.0
truth = "clear"
[[sites]]
name = "B"
xy = [-15, 30]
p_good = 0.85
sense_cost = 10.0
land_cost = 20.0
truth = "clear"
[mission]
max_altitude_m = 15.0
"""


def test_a_learned_wall_across_a_sites_drive_prices_its_land2goal_and_the_policy_lands_elsewhere(tmp_path):
    from sim.mission.run import fly_to_folder

    path = tmp_path / "unmapped_wall_rover.toml"
    path.write_text(WALL_ACROSS_THE_DRIVE)
    sc = load_scenario(path)
    summary = fly_to_folder(sc, tmp_path / "out").summary
    a, b = sc.site_names.index("A"), sc.site_names.index("B")
    assert summary["plan"]["policy"]["fly_to"] == a  # the prior's first choice
    events = [json.loads(line) for line in (tmp_path / "out" / "events.jsonl").read_text().splitlines()]
    problem = next(e for e in events if e["kind"] == "plan")["problem"]
    l2g_planned = {s["name"]: s["land2goal_cost"] for s in problem["sites"]}
    policy = [e for e in events if e["kind"] == "replan" and e["scope"] == "policy"]
    priced = [e for e in policy if "land2goal" in e]
    assert priced, "no policy replan priced land2goal on the updated map"
    before, now = priced[0]["land2goal"]["A"]
    assert before == pytest.approx(l2g_planned["A"])
    assert now > before + 5.0 * 10.0  # the drive round the wall's end: 10 m and more longer, x 5
    assert "B" not in priced[0]["land2goal"]  # B's drive is nowhere near the wall
    assert priced[0]["policy"]["fly_to"] == b
    assert summary["outcome"] == "landed" and summary["landed_site"] == "B" and summary["visited"] == ["B"]
    assert summary["land2goal"]["outcome"] == "arrived"
    assert summary["min_clearance_m"] >= 0.3


def test_with_a_short_lidar_the_speed_cap_binds_and_the_wall_is_seen_while_there_is_room_to_stop(tmp_path):
    # unmapped_wall with both flight lidars at 8 m: braking from the 6 m/s cruise (9 m at 3 m/s^2) does not
    # fit in what they can have seen free. The cruise must be capped so that, when the wall is first seen
    # (about 8 m out, the only thing the flight finds wrong, so nothing before it slows the vehicle), it can
    # still stop short of its clearance. Without the cap it flew into the wall at 5.9 m/s.
    from sim.mission.routes import PATH_MARGIN_M, trajectory_clearance_m
    from sim.mission.run import fly_to_folder
    from sim.world.geometry import build_world_geometry
    from sim.world.scenario import flight_lidar_config

    range_m = 8.0
    sc = load_scenario(WALL, overrides={"flight_lidar.horizontal.max_range_m": str(range_m),
                                        "flight_lidar.vertical.max_range_m": str(range_m)})
    summary = fly_to_folder(sc, tmp_path).summary
    assert summary["outcome"] == "landed" and summary["landed_site"] == "site1"
    m = sc.mission
    a, period = m.max_accel_mps2, flight_lidar_config(sc).period_s
    keep = trajectory_clearance_m(sc)
    # the fastest speed whose brake (0.75 v^2 / a, after a scan period of latency) fits in the range less the
    # planner's inflation: k v^2 + T v = room
    room, k = range_m - (keep + PATH_MARGIN_M), 0.75 / a
    cap = (-period + np.sqrt(period ** 2 + 4.0 * k * room)) / (2.0 * k)
    assert cap < m.cruise_speed_mps - 0.5  # the cap binds
    tel = np.load(tmp_path / "telemetry.npz")
    t, p, v = tel["time_s"], tel["position_m"], tel["velocity_mps"]
    speed = np.linalg.norm(v, axis=1)
    assert speed.max() <= cap + 0.15  # tracking the capped reference
    assert speed.max() >= cap - 0.5  # and it flies near the cap: the cap is what bounds it
    (wall,) = summary["unmapped"]
    i = int(np.searchsorted(t, wall["first_seen_s"]))
    (structure,) = [s for s in build_world_geometry(sc).structures if s.name == "new_wall"]
    gap = float(structure.signed_distance_m(p[i][None])[0])
    # seen while the brake from there still ends short of the clearance the trajectories keep
    assert gap - 0.75 * speed[i] ** 2 / a >= keep - 0.05, (gap, speed[i])
    assert wall["min_clearance_m"] >= 0.3 and summary["min_clearance_m"] >= 0.3


def test_the_block_is_given_up_at_its_first_policy_replan_and_flown_near_its_oracle(tmp_path):
    # Round the seen end of the block the way to site1 runs where no ray has looked (the lidars' 30 m end
    # short of the block's 140 m): priced as unseen (sim/inflight/mapping.py UNSEEN_PREMIUM), site2 wins at
    # the first replan. Priced as free, the vehicle flew along the block's face, north then south, each
    # newly seen stretch moving the way round further, until the fourth replan gave site1 up: 44 % more
    # flown than the oracle (which knew the block and flew straight to site2); now 25 %.
    from sim.mission.run import fly_to_folder

    sc = load_scenario(SWITCH)
    summary = fly_to_folder(sc, tmp_path / "run").summary
    events = [json.loads(line) for line in (tmp_path / "run" / "events.jsonl").read_text().splitlines()]
    policy = [e for e in events if e["kind"] == "replan" and e["scope"] == "policy"]
    assert policy[0].get("policy", {}).get("fly_to") == sc.site_names.index("site2")  # no "policy": unchanged
    assert summary["landed_site"] == "site2" and summary["visited"] == ["site2"]
    oracle = run_scenario(load_scenario(SWITCH, overrides={"structures.new_block.in_prior": "true"}))
    assert oracle["landed_site"] == "site2" and oracle["replans"] == 0
    assert summary["distance_m"] <= 1.3 * oracle["distance_m"]
    assert all(u["min_clearance_m"] >= 0.3 for u in summary["unmapped"]) and summary["min_clearance_m"] >= 0.3
