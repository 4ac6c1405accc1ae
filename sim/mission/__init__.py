"""One mission: routes.py (flight routes on the prior map, the planner's problem), rover.py (the rover's drives),
executive.py (flies the policy tree on live outcomes), clearance.py, coverage.py, warmup.py (its numba kernels).
May import planner, controller, perception, sim.physics, sim.world, sim.record and sim.sites; never later rooms."""
