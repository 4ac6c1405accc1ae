import numpy as np
import pytest

from controller.state import Airframe

ARM_M = 0.159
YAW_MOMENT_M = 0.016


@pytest.fixture
def airframe() -> Airframe:
    """The quad-X of models/quadrotor.xml, written out (the controller tests run without MuJoCo)."""
    allocation = np.array([
        [1.0, 1.0, 1.0, 1.0],
        [-ARM_M, ARM_M, ARM_M, -ARM_M],
        [-ARM_M, ARM_M, -ARM_M, ARM_M],
        [-YAW_MOMENT_M, -YAW_MOMENT_M, YAW_MOMENT_M, YAW_MOMENT_M],
    ])
    return Airframe(1.5, np.array([0.0155, 0.0185, 0.028]), allocation, 9.0, 0.03)
