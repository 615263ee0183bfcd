"""pinmpc: robot dynamics and model predictive control on Pinocchio and CasADi.

``import pinmpc`` gives the names a user needs from both libraries: :mod:`toolkit` (robots,
dynamics, controllers, plants, the closed loop) and :mod:`mpc` (problems, transcription,
solvers and plans, NMPC, RTI, campaigns); their package docstrings draw the flow. The
``pinmpc`` command (:mod:`pinmpc.cli`, started by :mod:`pinmpc.console`) is the application
on top of both. The names are loaded on first use, so that the command starts (and takes
Ctrl-C) before the libraries are imported.

Example::

    import pinmpc
    arm = pinmpc.load_robot("planar_2dof")
    plan = pinmpc.solve(pinmpc.seed_problem("tracking", robot=arm))
    print(plan.summary())
"""

from __future__ import annotations  # nothing else here: the command's Ctrl-C handling starts after this import


def _libraries() -> tuple:
    import mpc
    import toolkit

    return toolkit, mpc


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("pinmpc")
    except PackageNotFoundError:  # running from a source tree that was never installed
        return "0+unknown"


def __getattr__(name: str) -> object:
    # The public names (``__all__``): the version and both libraries' own ``__all__``.
    if name == "__all__":
        toolkit, mpc = _libraries()
        return ["__version__", *toolkit.__all__, *mpc.__all__]
    if name == "__version__":
        value = _version()
    else:
        library = next((lib for lib in _libraries() if name in lib.__all__), None)
        if library is None:
            raise AttributeError(f"module 'pinmpc' has no attribute '{name}'")
        value = getattr(library, name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__getattr__("__all__")})
