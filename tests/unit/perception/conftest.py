"""Fixtures of the perception tests."""
import mujoco
import pytest

from tests.unit.perception.worlds import MODELS


@pytest.fixture(scope="session")
def footprint():
    from sim.world.contents import vehicle_footprint

    return vehicle_footprint(mujoco.MjModel.from_xml_path(str(MODELS / "quadrotor.xml")))
