"""What the runs of one campaign instance share, as keys.

A campaign flies each scenario many times: truth draws (other site
contents on the same terrain, structures and site places) times planners.
The world geometry, the prior map, the routes and the rover's start depend
on the scenario without its truths and plans (`truthless_key`); the compiled
world model on the scenario without its plans (`world_key`): the planners
of one truth draw fly the same world. A key is the scenario's own repr with
those fields blanked, so anything else that differs (a [set] override, a
seed on hills) gives another key, never a stale reuse.
"""
from __future__ import annotations

import dataclasses

from sim.world.scenario import PlannerConfig, Scenario

# The fields a truth draw rewrites (sim.campaign.generate.redraw_truths) and their "clear" values.
_TRUTHLESS_SITE = {"truth": "clear", "obstacle": None, "slope_deg": None, "rubble_m": None}


def _planless(scenario: Scenario) -> Scenario:
    # Neither the planner's settings nor the regression expectation reach the world or the routes.
    return dataclasses.replace(scenario, planner=PlannerConfig(), expect=None)


def world_key(scenario: Scenario) -> str:
    """Equal for two scenarios whose worlds compile to the same model (all but the planner's settings)."""
    return repr(_planless(scenario))


def truthless_key(scenario: Scenario) -> str:
    """Equal for two scenarios with the same world geometry, prior map, routes and rover start: all but the
    site contents and the planner's settings."""
    s = _planless(scenario)
    return repr(dataclasses.replace(s, sites=tuple(dataclasses.replace(site, **_TRUTHLESS_SITE)
                                                   for site in s.sites)))
