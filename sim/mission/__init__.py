"""One mission: routes.py (flight routes on the prior map, the planner's problem), rover.py (the rover's drives),
executive.py (flies the policy tree), clearance.py, coverage.py, run.py (into a run folder), warmup.py, bench.py.
May import planner, controller, perception and every earlier room of sim."""
