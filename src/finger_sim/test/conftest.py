import pytest

from finger_sim import FingerModel
from finger_sim.config import linear_finger


@pytest.fixture(scope="session")
def default_model():
    """The default finger (about 500 nodes), built once for the whole session."""
    return FingerModel(linear_finger())


@pytest.fixture(scope="session")
def coarse_model():
    return FingerModel(linear_finger().replace(mesh_nodes=200))


@pytest.fixture(scope="session", params=[1, 2], ids=["linear", "quadratic+contact"])
def any_order_model(request):
    """A coarse finger of each element order (the quadratic one with wall contact): the behaviour
    tests that hold for both run on both."""
    if request.param == 1:
        return FingerModel(linear_finger().replace(mesh_nodes=200))
    return FingerModel(linear_finger().replace(**{"mesh_order": 2, "mesh_nodes": 1100, "contact.enabled": True}))
