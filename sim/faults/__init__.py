"""Injected faults (`[[faults]]`, docs/faults.md): kinds.py (each kind and its keys), inject.py (into the lidar and the
compiled loop), detect.py (monitors on the signals an autopilot has; they never see the injected faults),
respond.py (the mission's side: feeding the monitors, what to do about a fault). May import perception and sim.physics."""
