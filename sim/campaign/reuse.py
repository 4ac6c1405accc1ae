"""Per worker, per instance: what the runs of one campaign instance share is made once and reused.

The runs of an instance (truth draws x planners x memory slots) fly the same
terrain, structures and site places, so the world geometry, the prior map,
the routes (geometry only, never truth: `sim.mission.routes`) and the rover's
start are made for its first run and reused by the next (keyed by
`sim.world.instance.truthless_key`); the planners of one truth draw fly the
same compiled model, each in its own copy (`world_key`); the decisive draw of
a site's contents is remembered by what decides it (`sim.world.build.BuildMemo`).
Everything reused is a pure function of its key, so every run's line equals
that of a run without reuse (tests/integration/test_campaign_reuse.py).
A worker keeps the last few instances: runs reach it grouped by instance
(`sim.experiments.campaign.instance_chunks`).
"""
from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any

# Instances and compiled worlds a worker keeps (least recently used dropped): a worker may get the tasks of
# two instances interleaved; a world serves the planners of one truth draw, flown one after the other.
MAX_INSTANCES = 3
MAX_WORLDS = 2


@dataclass
class Instance:
    """What the runs of one instance share (all built from its first run's scenario)."""

    geometry: Any  # sim.world.geometry.MapGeometry: the world geometry
    routes: Any  # sim.mission.routes.RouteTable on the prior map
    memo: Any  # sim.world.build.BuildMemo


@dataclass
class InstanceCache:
    instances: OrderedDict = field(default_factory=OrderedDict)
    worlds: OrderedDict = field(default_factory=OrderedDict)
    built: int = 0  # instances prepared (for the bench: reuse pays when this stays near the instance count)

    def instance(self, scenario) -> Instance:
        from sim.mission.routes import plan_routes
        from sim.world.build import BuildMemo
        from sim.world.geometry import build_prior_map, build_world_geometry
        from sim.world.instance import truthless_key

        key = truthless_key(scenario)
        if key in self.instances:
            self.instances.move_to_end(key)
            return self.instances[key]
        geometry = build_world_geometry(scenario)
        found = Instance(geometry, plan_routes(scenario, build_prior_map(scenario, geometry)), BuildMemo())
        self.built += 1
        self.instances[key] = found
        while len(self.instances) > MAX_INSTANCES:
            self.instances.popitem(last=False)
        return found

    def world(self, scenario, instance: Instance):
        """The scenario's World, its model a copy of the one compiled for the same world key."""
        from sim.world.build import compile_world, world_from
        from sim.world.instance import world_key

        key = world_key(scenario)
        compiled = self.worlds.get(key)
        if compiled is None:
            # A campaign's runs are never drawn (--keep-runs writes no video): no markers.
            compiled = compile_world(scenario, instance.geometry, instance.memo, markers=False)
            self.worlds[key] = compiled
            while len(self.worlds) > MAX_WORLDS:
                self.worlds.popitem(last=False)
        else:
            self.worlds.move_to_end(key)
        return world_from(scenario, instance.geometry, compiled, copy_model=True)


# One per worker process (a pool worker or a Dask worker runs one task at a time).
WORKER_CACHE = InstanceCache()


def prepare(scenario, cache: InstanceCache = WORKER_CACHE):
    """(world, problem, plan, routes) of `scenario` as `sim.mission.executive.run_scenario` makes them, with
    the instance's shared parts from `cache`."""
    from sim.mission.executive import plan_mission

    instance = cache.instance(scenario)
    world = cache.world(scenario, instance)
    problem, plan, routes = plan_mission(scenario, world, instance.routes)
    return world, problem, plan, routes


def fly_reusing(scenario, cache: InstanceCache = WORKER_CACHE) -> dict:
    """The summary of `scenario`'s mission, flown as `run_scenario` flies it (no recorder)."""
    from sim.mission.executive import Mission

    world, problem, plan, routes = prepare(scenario, cache)
    return Mission(scenario, world, problem, plan, routes).run()
