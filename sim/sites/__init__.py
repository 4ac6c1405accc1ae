"""Landing sites from a surveyed map: survey.py (the coarse, outdated survey), proposal.py (sites, p_good, its model),
truth.py (what a proposed site holds), calibration.py (is p_good calibrated?), scenario.py (`sites propose`), bench.py.
May import planner, controller, perception, sim.physics and sim.world; never sim.record (the same stage)."""
