"""Fixtures of the whole suite, and where it writes: every test compiles into one temporary
``PINMPC_CACHE_DIR`` of the session (subprocesses inherit it), never into the user's
``~/.cache/pinmpc``; the tools it runs (matplotlib's font cache, Chromium's and IPython's
profiles) keep their files in a temporary folder too, not in the home folder. Tests that
need an empty cache set their own on top of it."""

import os
import shutil
import tempfile

import numpy as np
import pytest

from toolkit.robot import load_robot

CACHE_ENV = "PINMPC_CACHE_DIR"
#: The other tools' folders under $HOME, moved for the run: XDG's cache and config
#: (matplotlib, Chromium, dconf), matplotlib's own and IPython's (the notebooks' kernels).
TOOL_ENV = ("XDG_CACHE_HOME", "XDG_CONFIG_HOME", "MPLCONFIGDIR", "IPYTHONDIR")
_tools: dict = {}


def _set(values: dict) -> dict:
    """Set the environment variables ``values`` (None: unset); their previous values."""
    before = {name: os.environ.get(name) for name in values}
    for name, value in values.items():
        if value is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = value
    return before


def pytest_configure(config):
    # Before collection: the test modules import matplotlib, which reads its folder once.
    folder = tempfile.mkdtemp(prefix="pinmpc-tests-tools-")
    _tools.update(folder=folder, before=_set({name: os.path.join(folder, name.lower()) for name in TOOL_ENV}))


def pytest_unconfigure(config):
    if _tools:
        _set(_tools.pop("before"))
        shutil.rmtree(_tools.pop("folder"), ignore_errors=True)


@pytest.fixture(scope="session", autouse=True)
def session_cache(tmp_path_factory):
    """The session's compile cache (``$PINMPC_CACHE_DIR``, read at each compilation by
    ``mpc.codegen.cache.configured_cache_dir``), set before the first test and restored
    after the last. One per session: each library is built once, not once per test."""
    folder = tmp_path_factory.mktemp("pinmpc-cache")
    before = _set({CACHE_ENV: str(folder)})
    yield folder
    _set(before)


@pytest.fixture(scope="session")
def tool_folders() -> dict:
    """The tools' folder variables (:data:`TOOL_ENV`) and where the session put them."""
    return {name: os.environ[name] for name in TOOL_ENV}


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
