"""What every subcommand shares: the parser class, common and output options, argument
types, deprecated spellings, refusal of options that do not apply, exit codes."""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.exceptions import ParameterError

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130

#: File types of the output options.
PLOT_SUFFIXES = (".png", ".pdf", ".svg")


class Parser(argparse.ArgumentParser):
    def __init__(self, *args: Any, **kwargs: Any) -> None:
        # No abbreviations: '--v' (a velocity) must not be taken for '--verbose' or '--version'.
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> None:  # one line, exit code 2
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def common_options(root: bool = False) -> argparse.ArgumentParser:
    """-v/--verbose and --version, accepted before and after the subcommand. On the
    subcommands the defaults are suppressed so that they do not reset the root's value."""
    from pinmpc import __version__

    p = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    default = False if root else argparse.SUPPRESS
    p.add_argument("-v", "--verbose", action="store_true", default=default, help="log progress details")
    p.add_argument("--version", action="version", version=f"pinmpc {__version__}")
    return p


def add_command(sub: argparse._SubParsersAction, name: str, **kwargs: Any) -> argparse.ArgumentParser:
    """A subcommand parser with the common options."""
    return sub.add_parser(name, parents=[common_options()], **kwargs)


def add_problem(p: argparse.ArgumentParser) -> None:
    """The PROBLEM of the catalogue and --robot (default: the problem's own)."""
    from mpc.catalogue import CATALOGUE

    p.add_argument("problem", choices=list(CATALOGUE),
                   help="; ".join(f"{e.name}: {e.description}" for e in CATALOGUE.values()))
    p.add_argument("--robot", default=None, help="robot name or URDF path (default: the problem's)")


def add_outputs(p: argparse.ArgumentParser, what: str = "the result", *, html: bool = True) -> None:
    """--json FILE, --plot FILE.png and (3-D) --html FILE.html."""
    p.add_argument("--json", metavar="FILE", help=f"write {what} as JSON")
    p.add_argument("--plot", metavar="FILE.png", help=f"plot {what} (PNG, PDF or SVG)")
    if html:
        p.add_argument("--html", metavar="FILE.html", help=f"write a standalone meshcat animation of {what}")


def check_outputs(args: argparse.Namespace) -> None:
    """Refuse output paths that cannot be written, before any work is done."""
    for option, suffixes in (("json", None), ("plot", PLOT_SUFFIXES), ("html", (".html", ".htm"))):
        path = getattr(args, option, None)
        if path is None:
            continue
        p = Path(path)
        if suffixes and p.suffix.lower() not in suffixes:
            raise ParameterError(f"--{option} {path}: expected a file ending in {' or '.join(suffixes)}")
        parent = p.parent if str(p.parent) else Path(".")
        if p.is_dir():
            raise ParameterError(f"--{option} {path}: is a directory")
        existing = next((a for a in (parent, *parent.parents) if a.exists()), Path("."))
        if not existing.is_dir():
            raise ParameterError(f"--{option} {path}: {existing} is not a directory")


def wrote(path: str | Path) -> None:
    print(f"wrote {path}")


def refuse(args: argparse.Namespace, options: Iterable[str], reason: str) -> None:
    """Exit 2 (ParameterError) if any of ``options`` (dest names) was given: it does not apply."""
    given = [f"--{o.replace('_', '-')}" for o in options if getattr(args, o, None) not in (None, False)]
    if given:
        raise ParameterError(f"{', '.join(given)} {'does' if len(given) == 1 else 'do'} not apply: {reason}")


def floats(text: str) -> list[float]:
    try:
        return [float(t) for t in text.replace(",", " ").split()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers separated by spaces or commas, got '{text}'") from None


def _number(kind: type, positive: bool) -> Callable[[str], Any]:
    """An argparse type: a finite int or float, > 0 (``positive``) or >= 0."""
    noun = "an integer" if kind is int else "a number"
    rule = {(int, True): ">= 1", (int, False): ">= 0", (float, True): "a positive finite number",
            (float, False): "a finite number >= 0"}[(kind, positive)]

    def parse(text: str) -> Any:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {noun}, got '{text}'") from None
        if not (np.isfinite(value) and (value > 0 if positive else value >= 0)):
            raise argparse.ArgumentTypeError(f"must be {rule}, got {text}")
        return value

    parse.__name__ = f"{'positive' if positive else 'nonnegative'}_{kind.__name__}"
    return parse


positive_int = _number(int, positive=True)
nonnegative_int = _number(int, positive=False)
positive_float = _number(float, positive=True)
nonnegative_float = _number(float, positive=False)


def mismatch_spec(text: str) -> str | float:
    """A controller-model error: a relative factor F (e.g. 0.2) or a preset name ('seed')."""
    try:
        value = float(text)
    except ValueError:
        return text
    if not (np.isfinite(value) and value > -1):
        raise argparse.ArgumentTypeError(f"a relative factor must be finite and > -1, got {text}")
    return value


def add_mismatch(p: argparse.ArgumentParser, presets: str) -> None:
    """--mismatch [F|NAME]: the controller's model differs from the plant, by a relative
    factor on masses and inertias or by a named preset; alone it means the preset 'seed'."""
    p.add_argument("--mismatch", type=mismatch_spec, nargs="?", const="seed", default=None, metavar="F|NAME",
                   help=f"the controller's model differs from the plant: masses and inertias x (1 + F), or a "
                        f"preset ({presets}); alone: 'seed'")


class DeprecatedAlias(argparse.Action):
    """An old option spelling: stores ``convert(value)`` into the new option's dest and warns once."""

    def __init__(self, option_strings, dest, *, new: str, convert: Callable[[str], Any] = str, note: str = "",
                 **kwargs):
        self.new, self.convert, self.note = new, convert, note
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        warnings.warn(f"{option_string} is deprecated: use {self.new}{self.note}", DeprecationWarning, stacklevel=2)
        try:
            setattr(namespace, self.dest, self.convert(values))
        except (ValueError, argparse.ArgumentTypeError) as exc:
            parser.error(f"argument {option_string}: {exc}")


def variance_to_std(text: str) -> float:
    """--noise-var V (rad²) as a standard deviation (rad)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a variance (rad²), got '{text}'") from None
    if not (np.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"must be a variance >= 0 (rad²), got {text}")
    return float(np.sqrt(value))


def failure(message: str) -> int:
    print(f"pinmpc: error: {message}", file=sys.stderr)
    return EXIT_FAILED
