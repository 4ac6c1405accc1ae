"""The in-flight map (issue 29): scan_hook.py (the scans and map updates inside the compiled loop), mapping.py (the
occupancy map against the prior, threats to the leg, replans of the leg and the policy, the speed cap's trust).
May import planner, controller, perception, sim.physics and sim.world; not sim.record or sim.sites (the same stage)."""
