"""The suite compiles into its session's temporary cache (tests/conftest.py), never into the
user's ``~/.cache/pinmpc``: in this process and in the commands it starts; the tools' folders
are temporary too."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from mpc import codegen
from mpc.codegen.build import compiled_function
from mpc.codegen.cache import configured_cache_dir

pytestmark = pytest.mark.skipif(not codegen.compiler_available(), reason="needs a C compiler")

REPO = Path(__file__).resolve().parents[2]
USER_CACHE = Path.home() / ".cache" / "pinmpc"

CHILD = textwrap.dedent("""
    import casadi as ca
    from mpc.codegen.build import compiled_function
    x = ca.SX.sym("x", 2)
    fc, info = compiled_function(ca.Function("isolation_child", [x], [ca.cos(x) * x[1]]))
    print(info["path"], info["cached"])
""")


def test_the_session_cache_is_a_temporary_folder_outside_the_users(session_cache, tool_folders):
    assert os.environ["PINMPC_CACHE_DIR"] == str(session_cache) and configured_cache_dir() == session_cache
    assert not session_cache.resolve().is_relative_to(USER_CACHE.resolve())
    # matplotlib's, Chromium's and IPython's folders: not the home's either
    assert tool_folders and all(not Path(v).resolve().is_relative_to(Path.home().resolve())
                                for v in tool_folders.values())


def test_a_compilation_here_lands_in_the_session_cache(session_cache):
    x = ca.SX.sym("x", 2)
    fc, info = compiled_function(ca.Function("isolation_here", [x], [ca.sin(x) * x[0]]))
    np.testing.assert_allclose(fc([1.0, 2.0]).full().ravel(), [np.sin(1.0), np.sin(2.0)])  # x[0] = 1
    lib = Path(info["path"])
    assert not info["cached"] and lib.parent == session_cache and lib.is_file()
    assert codegen.sidecar_path(lib).is_file()


def test_a_command_compiles_into_the_session_cache_and_nothing_into_home(session_cache, tmp_path):
    """A child process (as the ``pinmpc`` command, a notebook's kernel) inherits the cache; with
    ``$HOME`` elsewhere, nothing of its compilation reaches the home folder."""
    home = tmp_path / "home"
    home.mkdir()
    env = dict(os.environ, HOME=str(home), PYTHONPATH=str(REPO), OPENBLAS_NUM_THREADS="1")
    child = subprocess.run([sys.executable, "-c", CHILD], env=env, cwd=tmp_path, capture_output=True, text=True,
                           timeout=900)
    assert child.returncode == 0, child.stderr[-2000:]
    path, cached = child.stdout.split()
    assert Path(path).parent == session_cache and Path(path).is_file() and cached == "False"
    assert not [str(p.relative_to(home)) for p in home.rglob("*")]
