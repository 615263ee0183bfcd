"""The ``pinmpc`` command's exit codes and its one line on Ctrl-C (here, not in
:mod:`pinmpc.cli`, so that :mod:`pinmpc.console` has them before the heavy imports)."""

__all__ = ["EXIT_BAD_INPUT", "EXIT_FAILED", "EXIT_INTERRUPTED", "EXIT_OK", "INTERRUPTED_MESSAGE"]

#: Success; a solver or a check failed; bad input (one line naming it); Ctrl-C.
EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130
INTERRUPTED_MESSAGE = "pinmpc: interrupted"
