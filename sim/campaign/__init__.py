"""Campaigns' machinery: executors.py (a process pool of one lane per worker, or Dask; tasks handed out by instance),
reuse.py (per worker, what the runs of one instance share), generate.py (the seed paper's instances), errors.py.
May import planner, controller, perception and every sim room before sim.experiments; never later rooms."""
