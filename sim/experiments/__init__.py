"""Many missions and closed-loop experiments: campaign.py (a process pool or Dask), regression.py (the [expect] suite),
perception_suite.py (generated sites, real touchdowns), tuning.py (steps, tracking, gain search, sweeps), bench.py.
May import every room but sim.cli."""
