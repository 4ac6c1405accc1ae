"""The world as simulated, made from a scenario: scenario.py (TOML in, validated dataclasses out), shapes.py,
geometry.py (the world geometry and the prior map), texture.py, contents.py (site contents and their truth), build.py
(MjSpec -> World), instance.py (keys of what an instance's runs share). May import the libraries, sim.physics and sim.faults."""
