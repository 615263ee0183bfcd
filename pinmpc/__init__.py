"""pinmpc, the application: the ``pinmpc`` command on top of the ``toolkit`` and ``mpc`` libraries."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("pinmpc")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"
