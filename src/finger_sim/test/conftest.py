import pytest

from finger_sim import FingerConfig, FingerModel


@pytest.fixture(scope="session")
def default_model():
    """The default finger (about 500 nodes), built once for the whole session."""
    return FingerModel(FingerConfig())


@pytest.fixture(scope="session")
def coarse_model():
    return FingerModel(FingerConfig().replace(mesh_nodes=200))
