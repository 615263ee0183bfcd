"""The ``pinmpc`` console script: Ctrl-C is one line and exit 130 from the first instant,
while the libraries are still being imported too (:mod:`pinmpc.cli.interrupt` takes over
once they are)."""

from __future__ import annotations

import sys

from pinmpc.exits import EXIT_INTERRUPTED, INTERRUPTED_MESSAGE

__all__ = ["main"]


def main() -> int:
    """Import the command (Pinocchio, CasADi, the libraries) and run it."""
    try:
        from pinmpc.cli import console_main
    except KeyboardInterrupt:
        print(INTERRUPTED_MESSAGE, file=sys.stderr)
        return EXIT_INTERRUPTED
    return console_main()
