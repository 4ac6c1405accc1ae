"""Quadrotor flight control in pure numpy (no MuJoCo): state estimate in, rotor thrusts out.

- `state`: `Airframe`, `StateEstimate`, `Setpoint` (the data at the boundary)
- `gains`: typed gains from `gains.toml` (unit, range, default per gain)
- `cascade`: PX4-structured multi-rate cascade (compiled control laws); `mixer`: control allocation
- `trajectory`: minimum-jerk references and test paths; `landing`: descent and touchdown detector
- `tuning`: step, tracking and frequency-response metrics, path feasibility, plots, gain search

Import from the submodules: the package itself stays light, so loading the
gains (a scenario check) does not pull in the numba-compiled loops.
"""
