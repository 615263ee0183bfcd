"""The ``pinmpc`` command: toolkit's commands plus the optimal-control ones.

Exit codes: 0 success, 1 solver failure, 2 bad input (one line on stderr naming it).
"""

from __future__ import annotations

import argparse
import logging
import sys

from toolkit import cli as toolkit_cli
from toolkit.exceptions import PinmpcError


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit code 2
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="pinmpc", description="Robot dynamics and MPC on Pinocchio and CasADi")
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress details")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    toolkit_cli.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(message)s")
    try:
        return int(args.func(args))
    except PinmpcError as exc:
        print(f"pinmpc: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"pinmpc: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
