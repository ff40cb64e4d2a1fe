import pytest

from engine_plant_node.core import load_engine_params


@pytest.fixture(scope="session")
def params():
    return load_engine_params()
