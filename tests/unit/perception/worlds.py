"""Small real MuJoCo worlds for the perception tests."""
from pathlib import Path

import mujoco
import numpy as np

MODELS = Path(__file__).resolve().parents[3] / "models"


def plane_world(ground_z: float = 0.0, build=None, with_vehicle: bool = True, seed: int = 0):
    """Ground plane at `ground_z`, optionally the quadrotor (prefix 'vehicle/'), and
    whatever `build(spec, rng)` adds; returns (model, data, build's result)."""
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05], pos=[0, 0, ground_z])
    result = build(spec, np.random.default_rng(seed)) if build else None
    if with_vehicle:
        vehicle = mujoco.MjSpec.from_file(str(MODELS / "quadrotor.xml"))
        spec.option.integrator = vehicle.option.integrator
        spec.worldbody.add_frame(pos=[0, 0, ground_z + 5.0]).attach_body(vehicle.body("quadrotor"), "vehicle/", "")
    else:
        sensor = spec.worldbody.add_body(name="sensor", mocap=True)
        sensor.add_site(name="lidar")
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data, result
