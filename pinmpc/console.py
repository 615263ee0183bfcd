"""The ``pinmpc`` console script: Ctrl-C is one line and exit 130 from the first instant,
while the libraries are still being imported too (:mod:`pinmpc.cli.interrupt` takes over
once they are).

During the imports a Ctrl-C is also remembered, not only raised: a library whose import
catches every exception (KeyboardInterrupt included) would otherwise swallow it, and the
command would run on as if nothing had been asked. A KeyboardInterrupt that Python cannot
raise (the signal arrived inside a callback, e.g. one of the import system's) is not printed
as an "Exception ignored" traceback: it is remembered the same way, and once the command's
own handler is installed its grace alarm ends the command (:mod:`pinmpc.cli.interrupt`)."""

from __future__ import annotations

import signal
import sys

from pinmpc.exits import EXIT_INTERRUPTED, INTERRUPTED_MESSAGE

__all__ = ["main"]


def main() -> int:
    """Import the command (Pinocchio, CasADi, the libraries) and run it."""
    requested: list[bool] = []

    def on_interrupt(signum: int, frame: object) -> None:
        requested.append(True)
        raise KeyboardInterrupt

    def on_unraisable(unraisable: object) -> None:
        if issubclass(getattr(unraisable, "exc_type", type(None)), KeyboardInterrupt):
            requested.append(True)
        else:
            sys.__unraisablehook__(unraisable)

    sys.unraisablehook = on_unraisable
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:  # not ignored (a background job)
        signal.signal(signal.SIGINT, on_interrupt)
    try:
        from pinmpc.cli import console_main

        if requested:  # asked during the imports, and swallowed there
            raise KeyboardInterrupt
        return console_main()
    except KeyboardInterrupt:
        print(INTERRUPTED_MESSAGE, file=sys.stderr)
        return EXIT_INTERRUPTED
