"""Fixtures of the perception tests."""
import mujoco
import pytest

from tests.unit.perception.worlds import MODELS


@pytest.fixture(scope="session")
def footprint():
    from sim.world.contents import vehicle_footprint

    # The unit tests' sites are built around a 5 cm allowance (a spot 1-2 cm off the grid, a cell across
    # the ring's border): pinned here, so they test the assessor's mechanics whatever the allowance is.
    return vehicle_footprint(mujoco.MjModel.from_xml_path(str(MODELS / "quadrotor.xml")), margin_m=0.05)
