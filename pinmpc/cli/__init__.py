"""The ``pinmpc`` command: every subcommand, above the toolkit and mpc libraries.

Exit codes: 0 success, 1 solver or closed-loop failure, 2 bad input (one line on stderr
naming it), 130 interrupted (Ctrl-C). ``-v`` and ``--version`` work before or after the
subcommand.
"""

from __future__ import annotations

import argparse
import logging
import sys
import warnings

from pinmpc.exits import EXIT_INTERRUPTED
from toolkit.exceptions import PinmpcError

from . import (
    campaign_commands,
    dynamics_commands,
    interrupt,
    mpc_commands,
    pgk6_commands,
    solve_commands,
    track_commands,
)
from .common import (
    EXIT_BAD_INPUT,
    Parser,
    common_options,
    install_build_progress,
    remove_build_progress,
)

__all__ = ["build_parser", "console_main", "main"]


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="pinmpc", description="Robot dynamics and MPC on Pinocchio and CasADi",
                    parents=[common_options(root=True)])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for module in (dynamics_commands, track_commands, pgk6_commands, solve_commands, mpc_commands):
        module.register(sub)
    campaign_commands.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command; returns its exit code (argparse's own refusals exit 2).

    Warnings are one line each; floating-point ones (NumPy's overflow, invalid value...)
    are held until the command ends: printed after its output, dropped when it ends in an
    error, whose one line says what went wrong."""
    held: list[str] = []

    def show(message, category, filename, lineno, file=None, line=None) -> None:
        if issubclass(category, RuntimeWarning):
            held.append(str(message))
        else:
            _one_line_warning(message, category, filename, lineno, file, line)

    with warnings.catch_warnings():
        # A deprecated option or API says so once, in one line.
        warnings.simplefilter("default", DeprecationWarning)
        warnings.showwarning = show
        args = build_parser().parse_args(argv)
        logging.basicConfig(level=logging.INFO if getattr(args, "verbose", False) else logging.WARNING,
                            format="%(message)s")
        install_build_progress(verbose=getattr(args, "verbose", False))
        try:
            code = int(args.func(args))
        except (PinmpcError, OSError) as exc:  # one line, whatever the message (a solver's spans several)
            print(f"pinmpc: error: {' '.join(str(exc).split())}", file=sys.stderr)
            return EXIT_BAD_INPUT
        except KeyboardInterrupt:
            interrupt.finished()
            print(interrupt.MESSAGE, file=sys.stderr)
            return EXIT_INTERRUPTED
        finally:
            interrupt.finished()
            remove_build_progress()
        for message in dict.fromkeys(held):
            print(f"pinmpc: warning: {message}", file=sys.stderr)
        return code


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    print(f"pinmpc: warning: {message}", file=sys.stderr)


def console_main() -> int:
    """The ``pinmpc`` command (:func:`main`) with Ctrl-C that always stops it, in one line:
    parsing the arguments included (:mod:`pinmpc.console` covers the imports before)."""
    interrupt.install()
    try:
        return main()
    except KeyboardInterrupt:
        interrupt.finished()
        print(interrupt.MESSAGE, file=sys.stderr)
        return EXIT_INTERRUPTED
