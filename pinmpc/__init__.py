"""pinmpc: robot dynamics and model predictive control on Pinocchio and CasADi.

``import pinmpc`` gives the names a user needs from both libraries: :mod:`toolkit` (robots,
dynamics, controllers, plants, the closed loop) and :mod:`mpc` (problems, transcription,
solvers and plans, NMPC, RTI, campaigns); their package docstrings draw the flow. The
``pinmpc`` command (:mod:`pinmpc.cli`) is the application on top of both.

Example::

    import pinmpc
    arm = pinmpc.load_robot("planar_2dof")
    plan = pinmpc.solve(pinmpc.seed_problem("tracking", robot=arm))
    print(plan.summary())
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

import mpc
import toolkit
from mpc import *  # noqa: F403  (the libraries' public names: one list each, in their __all__)
from toolkit import *  # noqa: F403

try:
    __version__ = version("pinmpc")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"

__all__ = ["__version__", *toolkit.__all__, *mpc.__all__]
