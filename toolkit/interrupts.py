"""Whether the user asked to stop, for code that C libraries keep from seeing it.

CasADi's solvers catch Ctrl-C while they run: IPOPT ends with an exception status, FATROP
goes on to the end, and the KeyboardInterrupt is gone. An application that tracks SIGINT
itself (the ``pinmpc`` command does) registers a check here; :func:`check` raises
KeyboardInterrupt when any says the user asked to stop, so that a loop of solves ends
instead of treating the stop as a failed step. Without a registered check nothing changes.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager

__all__ = ["check", "deferred", "deferring", "register", "requested"]

_checks: list[Callable[[], bool]] = []
_deferring = 0


@contextmanager
def deferred() -> Iterator[None]:
    """Run a C library call that catches Ctrl-C itself: an application's handler may then
    note the request instead of raising into it (see :func:`deferring`); :func:`check`
    afterwards raises it."""
    global _deferring
    _deferring += 1
    try:
        yield
    finally:
        _deferring -= 1


def deferring() -> bool:
    """Whether a :func:`deferred` call is running (a KeyboardInterrupt raised now would be
    caught, printed and dropped by the C library)."""
    return _deferring > 0


def register(requested: Callable[[], bool]) -> None:
    """Add a check: ``requested()`` is True once the user asked to stop."""
    _checks.append(requested)


def requested() -> bool:
    return any(check() for check in _checks)


def check() -> None:
    """Raise KeyboardInterrupt if the user asked to stop."""
    if requested():
        raise KeyboardInterrupt("interrupted")
