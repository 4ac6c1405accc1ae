"""Many missions and closed-loop experiments: campaign.py (on a process pool or Dask), perception_suite.py
(generated lidar and assessment cases, real touchdowns), tuning.py (step responses, tracking, gain search, sweeps).
May import every room but sim.cli."""
