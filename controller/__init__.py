"""Quadrotor flight control in pure numpy (no MuJoCo): state estimate in, rotor thrusts out.

- `state`: `Airframe`, `StateEstimate`, `Setpoint` (the data at the boundary)
- `gains`: typed gains from `gains.toml` (unit, range, default per gain)
- `cascade`: PX4-structured multi-rate cascade; `mixer`: control allocation
- `trajectory`: minimum-jerk references and test paths; `landing`: descent and touchdown detector
- `tuning`: step-response and tracking metrics, plots, gain search
"""
from controller.cascade import Cascade
from controller.gains import Gains, GainsError, load_gains
from controller.state import Airframe, Setpoint, StateEstimate

__all__ = ["Airframe", "Cascade", "Gains", "GainsError", "Setpoint", "StateEstimate", "load_gains"]
