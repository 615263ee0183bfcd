"""Fixtures of the whole suite, and its compile cache: every test compiles into one
temporary ``PINMPC_CACHE_DIR`` of the session (subprocesses inherit it), never into the
user's ``~/.cache/pinmpc``. Tests that need an empty cache set their own on top of it."""

import os

import numpy as np
import pytest

from toolkit.robot import load_robot

CACHE_ENV = "PINMPC_CACHE_DIR"


@pytest.fixture(scope="session", autouse=True)
def session_cache(tmp_path_factory):
    """The session's compile cache (``$PINMPC_CACHE_DIR``, read at each compilation by
    ``mpc.codegen.cache.configured_cache_dir``): set before the first test, restored after the
    last. One per session: each library is built once, not once per test."""
    folder = tmp_path_factory.mktemp("pinmpc-cache")
    before = os.environ.get(CACHE_ENV)
    os.environ[CACHE_ENV] = str(folder)
    yield folder
    if before is None:
        os.environ.pop(CACHE_ENV, None)
    else:
        os.environ[CACHE_ENV] = before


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
