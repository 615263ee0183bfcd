import numpy as np
import pytest

from toolkit.robot import load_robot


@pytest.fixture(scope="session")
def planar():
    return load_robot("planar_2dof")


@pytest.fixture(scope="session")
def ur5():
    return load_robot("ur5")


@pytest.fixture(scope="session")
def ur5_free_flyer():
    return load_robot("ur5", free_flyer=True)


@pytest.fixture
def rng():
    return np.random.default_rng(1234)
