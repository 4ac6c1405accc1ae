"""The world as simulated, made from a scenario: scenario.py (TOML in, validated dataclasses out), shapes.py,
geometry.py (the world geometry and the prior map), texture.py, contents.py (site contents and their truth), build.py
(MjSpec -> World), generate.py, coverage.py (can the sweeps decide a site?). May import the libraries, sim.physics, sim.faults."""
