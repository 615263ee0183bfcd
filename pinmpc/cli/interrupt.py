"""Ctrl-C that always works: exit 130 with one line, even inside a solver's C code.

CasADi's solvers catch SIGINT and turn it into a status (``mpc.nlp.solver`` raises it again as
KeyboardInterrupt), and long C calls (a solver's initialisation, waiting for gcc) may not
return to Python for minutes. The command therefore installs a C signal handler
(``pinmpc._sigint``, built with the bridge): SIGINT raises KeyboardInterrupt in Python at
the next instruction and arms a :data:`GRACE_S` alarm; if the command has not ended by
then, the process writes one line and exits with code 130 itself. Outputs are written
atomically (:func:`toolkit.results.atomic_write`), so neither path leaves a partial file.
Only the command does this: the libraries keep Python's default handling.
"""

from __future__ import annotations

import logging
import signal

from pinmpc.exits import INTERRUPTED_MESSAGE as MESSAGE
from toolkit import interrupts

__all__ = ["GRACE_S", "MESSAGE", "finished", "install"]

logger = logging.getLogger(__name__)

GRACE_S = 2  # s: how long the command gets to stop on its own after Ctrl-C


def install() -> None:
    """Take over SIGINT for this process (unless SIGINT is ignored, as in a background job)."""
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        return
    try:
        from pinmpc import _sigint
    except ImportError:  # a source tree that was never built: Python's own handling
        logger.debug("pinmpc._sigint is not built: Ctrl-C inside C code waits for it to return")
        return
    # Python's handler first (the C handler below hands SIGINT to it), then the C one.
    signal.signal(signal.SIGINT, _python_handler)
    _sigint.install(GRACE_S)
    interrupts.register(_sigint.interrupted)


def _python_handler(signum: int, frame: object) -> None:
    # Inside a C solver that catches the interrupt (and prints it) the request is only
    # noted; mpc raises it when the solver returns (toolkit.interrupts.check).
    if not interrupts.deferring():
        raise KeyboardInterrupt


def finished() -> None:
    """The command ended on its own (normally or by the KeyboardInterrupt): no forced exit."""
    try:
        from pinmpc import _sigint
    except ImportError:
        return
    _sigint.disarm()
