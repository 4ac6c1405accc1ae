"""Compile (or load from the cache) every numba kernel a mission uses, once.

`make setup` runs `python -m sim.warmup`, so a newcomer's first `landsite run`
does not spend 20-30 s compiling inside what it reports as planning time. In a
process, `warm_up_kernels()` returns the seconds spent per part; the run
reports them apart from planning (`kernel_load_s` in summary.json).
"""
from __future__ import annotations

import sys
import time


def warm_up_planner(algorithm: str = "ppcp") -> float:
    """Load the planner's kernels for `algorithm` and the route planner's; seconds spent."""
    from planner import warm_up
    from planner.paths import warm_up as warm_paths

    t0 = time.perf_counter()
    warm_up(algorithm)
    warm_paths()
    return time.perf_counter() - t0


def warm_up_controller() -> float:
    """Fly the bare quadrotor for a few control ticks: the cascade, mixer and trajectory kernels."""
    import mujoco
    import numpy as np

    from sim.flight import Flight
    from sim.vehicle import VEHICLE_XML, Vehicle

    t0 = time.perf_counter()
    model = mujoco.MjModel.from_xml_path(str(VEHICLE_XML))
    data = mujoco.MjData(model)
    Vehicle(model, data).place(data, [0.0, 0.0, 2.0])
    Flight.build(model, data).hover(np.array([0.0, 0.0, 2.0]), 0.05, yaw_rad=0.0, yaw_to_rad=0.1)
    return time.perf_counter() - t0


def warm_up_kernels() -> dict[str, float]:
    return {"planner_s": warm_up_planner("ppcp") + warm_up_planner("exact"), "controller_s": warm_up_controller()}


def main() -> int:
    times = warm_up_kernels()
    print("numba kernels ready: " + ", ".join(f"{k[:-2]} {v:.1f} s" for k, v in times.items()), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
