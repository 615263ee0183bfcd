"""Fixtures of the whole suite, and where it writes: every test compiles into one temporary
``PINMPC_CACHE_DIR`` of the session (subprocesses inherit it), never into the user's
``~/.cache/pinmpc``; the tools it runs (matplotlib's font cache, Chromium's and IPython's
profiles) keep their files in the session's folder too, not in the home folder. Tests that
need an empty cache set their own on top of it."""

import os

import numpy as np
import pytest

from toolkit.robot import load_robot

CACHE_ENV = "PINMPC_CACHE_DIR"
#: The other tools' folders under $HOME, moved for the session: XDG's cache and config
#: (matplotlib, Chromium, dconf) and IPython's (the notebooks' kernels).
TOOL_ENV = ("XDG_CACHE_HOME", "XDG_CONFIG_HOME", "IPYTHONDIR")


@pytest.fixture(scope="session", autouse=True)
def session_cache(tmp_path_factory):
    """The session's compile cache (``$PINMPC_CACHE_DIR``, read at each compilation by
    ``mpc.codegen.cache.configured_cache_dir``), set before the first test and restored
    after the last, with the tools' folders of :data:`TOOL_ENV`. One per session: each
    library is built once, not once per test."""
    folder = tmp_path_factory.mktemp("pinmpc-cache")
    tools = tmp_path_factory.mktemp("tool-home")
    values = {CACHE_ENV: str(folder), **{name: str(tools / name.lower()) for name in TOOL_ENV}}
    before = {name: os.environ.get(name) for name in values}
    os.environ.update(values)
    yield folder
    for name, value in before.items():
        if value is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = value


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
