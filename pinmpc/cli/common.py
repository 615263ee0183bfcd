"""What every subcommand shares: the parser class, common and output options, argument
types, deprecated spellings, refusal of options that do not apply, exit codes, and the
progress display of long compilations."""

from __future__ import annotations

import argparse
import logging
import math
import os
import sys
import threading
import time
import warnings
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from pinmpc.exits import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK
from toolkit.exceptions import ParameterError
from toolkit.results import output_path, written_in_place

__all__ = ["EXIT_BAD_INPUT", "EXIT_FAILED", "EXIT_OK", "PLOT_SUFFIXES", "BuildProgress", "DeprecatedAlias",
           "Parser", "add_command", "add_frame_target", "add_lock_joints", "add_mismatch", "add_motion",
           "add_outputs", "add_problem", "add_scene", "add_solver_limits", "at_most", "check_output_dir",
           "check_outputs", "collision_overrides", "common_options", "failure", "floats", "frame_target_overrides",
           "install_build_progress", "joint_locks", "load_system", "locked_joints", "mismatch_spec",
           "motion_overrides", "refuse", "remove_build_progress", "variance_to_std", "world_drawing", "wrote"]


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
    """The PROBLEM of the catalogue, --robot (default: the problem's own) and --lock-joints."""
    from mpc.presets.catalogue import CATALOGUE

    p.add_argument("problem", choices=list(CATALOGUE),
                   help="; ".join(f"{e.name}: {e.description}" for e in CATALOGUE.values()))
    p.add_argument("--robot", default=None, help="robot name or URDF path (default: the problem's)")
    add_lock_joints(p)


def joint_locks(text: str) -> dict[str, float | None]:
    """--lock-joints: joint names separated by spaces or commas, each NAME (at its neutral
    position) or NAME=POSITION (rad or m)."""
    out: dict[str, float | None] = {}
    for item in text.replace(",", " ").split():
        name, sep, value = item.partition("=")
        if not name:
            raise argparse.ArgumentTypeError(f"expected NAME or NAME=POSITION, got '{item}'")
        if sep:
            try:
                position = float(value)
            except ValueError:
                raise argparse.ArgumentTypeError(f"{name}: expected a position (rad or m), got '{value}'") from None
            if not np.isfinite(position):
                raise argparse.ArgumentTypeError(f"{name}: the position must be finite, got {value}")
            out[name] = position
        else:
            out[name] = None
    if not out:
        raise argparse.ArgumentTypeError("expected joint names (NAME or NAME=POSITION, separated by spaces or commas)")
    return out


def add_lock_joints(p: argparse.ArgumentParser) -> None:
    """--lock-joints NAMES: joints fixed where they are, out of the model and the problem."""
    p.add_argument("--lock-joints", type=joint_locks, default=None, metavar="NAMES",
                   help="joints fixed out of the model (e.g. a head or grippers): names separated by spaces or "
                        "commas, each at its neutral position or NAME=POSITION (rad or m); in addition to the "
                        "robot's own (panda's fingers)")


def locked_joints(args: argparse.Namespace, robot: str) -> dict[str, float | None] | None:
    """The joints to lock for ``robot``: --lock-joints and the robot's own (None: the robot's own only)."""
    from toolkit.robot import EXAMPLE_ROBOTS

    given = getattr(args, "lock_joints", None)
    if not given:
        return None
    own = EXAMPLE_ROBOTS[robot].locked_joints if robot in EXAMPLE_ROBOTS else ()
    return {**dict.fromkeys(own), **given}


def load_system(args: argparse.Namespace, setup: Any, robot: str) -> Any:
    """The setup's system named ``robot``, with --lock-joints where its system has joints to lock."""
    locks = locked_joints(args, robot)
    if locks is None:
        return setup.load(robot)
    if not setup.locks_joints:
        refuse(args, ["lock_joints"], f"the {robot} model has no joints to lock")
    return setup.load(robot, locked_joints=locks)


def add_motion(p: argparse.ArgumentParser) -> None:
    """--q0, --qf (rest configurations) and --u-max (torque bounds) of a problem."""
    p.add_argument("--q0", type=floats, default=None, metavar="Q",
                   help="start configuration, at rest (rad or m, one number per joint; default: the problem's)")
    p.add_argument("--qf", type=floats, default=None, metavar="Q",
                   help="target configuration, at rest (default: the problem's, inside the URDF's limits)")
    p.add_argument("--u-max", type=floats, default=None, metavar="U",
                   help="torque bounds |u| <= U (N m; one number, or one per joint; default: the URDF's "
                        "effort limits)")


def add_frame_target(p: argparse.ArgumentParser) -> None:
    """--position, --orientation, --frame of a Cartesian problem (reach)."""
    p.add_argument("--position", type=floats, default=None, metavar="XYZ",
                   help="reach: the frame's target position in the world frame (m), e.g. \"0.5 0.2 0.4\"")
    p.add_argument("--orientation", type=floats, default=None, metavar="RPY",
                   help="reach: the frame's target orientation as roll, pitch, yaw (rad); default: position only")
    p.add_argument("--frame", default=None,
                   help="reach, circle: the frame of the task (default: the robot's end effector, which the "
                        "side file NAME.toml beside its URDF can name: end_effector = \"FRAME\")")


def frame_target_overrides(args: argparse.Namespace, cartesian: bool, problem: str) -> dict[str, Any]:
    """position / rotation / frame for a Cartesian problem; refused for the others."""
    if not cartesian:
        refuse(args, ["position", "orientation", "frame"], f"{problem} has no frame target")
        return {}
    out: dict[str, Any] = {"frame": args.frame, "position": None}  # the reach problem names a missing target
    if args.position is not None:
        if len(args.position) != 3:
            raise ParameterError(f"--position: expected 3 numbers (x y z, m), got {len(args.position)}")
        out["position"] = np.asarray(args.position, dtype=np.float64)
    if args.orientation is not None:
        import pinocchio as pin

        if len(args.orientation) != 3:
            raise ParameterError(f"--orientation: expected 3 numbers (roll pitch yaw, rad), got {len(args.orientation)}")
        out["rotation"] = pin.rpy.rpyToMatrix(*args.orientation)
    return out


def motion_overrides(args: argparse.Namespace, nq: int) -> dict[str, Any]:
    """The problem fields given by --q0, --qf, --u-max (x0 and xf at rest), checked for size."""
    out: dict[str, Any] = {}
    for option, key in (("q0", "x0"), ("qf", "xf")):
        q = getattr(args, option, None)
        if q is None:
            continue
        if len(q) != nq:
            raise ParameterError(f"--{option}: expected {nq} numbers (one per joint), got {len(q)}")
        out[key] = np.concatenate([np.asarray(q, dtype=np.float64), np.zeros(nq)])
    u = getattr(args, "u_max", None)
    if u is not None:
        if len(u) not in (1, nq) or not all(np.isfinite(u)) or min(u) <= 0:
            raise ParameterError(f"--u-max: expected 1 or {nq} positive numbers (N m), got {' '.join(map(str, u))}")
        out["u_max"] = np.broadcast_to(np.asarray(u, dtype=np.float64), (nq,)).copy()
    return out


def add_scene(p: argparse.ArgumentParser) -> None:
    """--scene FILE, --self-collision / --no-self-collision and --collision-margin M."""
    p.add_argument("--scene", metavar="FILE", default=None,
                   help="obstacles (a TOML scene, e.g. scenes/table_box.toml): the robot's collision primitives "
                        "keep --collision-margin apart from them on every node, and coal checks the meshes along "
                        "the fine replay (a plan in collision fails)")
    p.add_argument("--self-collision", action=argparse.BooleanOptionalAction, default=None,
                   help="keep the robot's own links apart too (default: on where the robot has a collision model "
                        "with self-collision pairs)")
    p.add_argument("--collision-margin", type=nonnegative_float, default=None, metavar="M",
                   help="the primitives' smallest distance on the nodes (m; default 0.01)")


def collision_overrides(args: argparse.Namespace, system: Any, what: str) -> dict[str, Any]:
    """{'collision': the CollisionConstraint} of --scene / --self-collision for a robot
    ``system`` ({} when neither applies); refused for systems that are not a robot."""
    from mpc.world.constraint import DEFAULT_MARGIN, CollisionConstraint
    from mpc.world.collision_model import robot_collision_model
    from mpc.world.scene import load_scene
    from toolkit.robot import Robot

    if not isinstance(system, Robot):
        refuse(args, ["scene", "self_collision", "collision_margin"], f"{what} has no collision model")
        return {}
    scene = None if args.scene is None else load_scene(args.scene)
    if args.self_collision is False and scene is None:
        refuse(args, ["collision_margin"], "there is no collision constraint (no --scene, --no-self-collision)")
        return {}
    try:
        model = robot_collision_model(system)
    except ParameterError:
        if scene is not None or args.self_collision:
            raise
        refuse(args, ["collision_margin"], f"{system.name} has no collision model")
        return {}  # no collision geometry: the default self-collision does not apply
    self_collision = bool(model.self_pairs) if args.self_collision is None else args.self_collision
    if scene is None and not self_collision:
        refuse(args, ["collision_margin"], f"{system.name} has no self-collision pairs and no --scene is given")
        return {}
    margin = DEFAULT_MARGIN if args.collision_margin is None else args.collision_margin
    return {"collision": CollisionConstraint(model, scene, self_collision=self_collision, margin=margin)}


def world_drawing(collision: Any) -> dict[str, Any]:
    """The keyword arguments of :func:`toolkit.visualization.animate` that draw a collision
    constraint's world: the scene's obstacles (moving ones along their motion) and the
    robot's collision primitives, the latter in the group "collision", hidden until shown
    in MeshCat's controls ({} without a constraint)."""
    from mpc.world.constraint import CollisionConstraint
    from mpc.world.drawing import world_shapes

    if not isinstance(collision, CollisionConstraint):
        return {}

    return {"shapes": world_shapes(collision.scene, collision.model), "hidden": ["collision"]}


def add_solver_limits(p: argparse.ArgumentParser, wall_time: str) -> None:
    """--max-iter N and --max-wall-time S of the NLP solver (``wall_time``: the latter's help).
    Both default to None (the library's defaults), so that :func:`refuse` sees them given."""
    from mpc.nlp.limits import DEFAULT_MAX_ITER

    p.add_argument("--max-iter", type=positive_int, default=None, metavar="N",
                   help=f"iteration limit of each NLP solve (default {DEFAULT_MAX_ITER})")
    p.add_argument("--max-wall-time", type=time_limit, default=None, metavar="S", help=f"{wall_time}; inf: none")


def add_outputs(p: argparse.ArgumentParser, what: str = "the result", *, html: bool = True) -> None:
    """--json FILE, --plot FILE.png and (3-D) --html FILE.html."""
    p.add_argument("--json", metavar="FILE", help=f"write {what} as JSON")
    p.add_argument("--plot", metavar="FILE.png", help=f"plot {what} (PNG, PDF or SVG)")
    if html:
        p.add_argument("--html", metavar="FILE.html", help=f"write a standalone meshcat animation of {what}")


def check_outputs(args: argparse.Namespace) -> None:
    """Refuse output paths that cannot be written, before any work is done: a wrong suffix, a
    directory, a folder that cannot take a new file (read-only, no permission: probed by
    creating one), the same file for two options. A device or a FIFO (``/dev/stdout``, ``-``
    for the JSON) is written in place (:func:`toolkit.results.atomic_write`)."""
    seen: dict[str, str] = {}
    for option, suffixes in (("json", None), ("plot", PLOT_SUFFIXES), ("html", (".html", ".htm"))):
        path = getattr(args, option, None)
        if path is None:
            continue
        if not path:
            raise ParameterError(f"--{option}: the file name is empty")
        p = output_path(path)
        special = written_in_place(p)
        if suffixes and not special and p.suffix.lower() not in suffixes:
            raise ParameterError(f"--{option} {path}: expected a file ending in {' or '.join(suffixes)}")
        if p.is_dir():
            raise ParameterError(f"--{option} {path}: is a directory")
        key = str(p.absolute()) if special else os.path.realpath(p)
        if key in seen:
            raise ParameterError(f"--{option} {path}: the same file as --{seen[key]}; give each output its own")
        seen[key] = option
        if special:
            continue
        _check_writable(f"--{option} {path}", p.resolve().parent)


def check_output_dir(label: str, path: str | Path) -> Path:
    """Refuse an output folder (``label``: the option and the path, for the message) that is
    a file or that cannot take a new file, before any work is done; returns the path."""
    p = Path(path).expanduser()
    if p.exists() and not p.is_dir():
        raise ParameterError(f"{label}: exists and is not a directory")
    _check_writable(label, p.resolve())
    return p


def _check_writable(label: str, folder: Path) -> None:
    """``folder``, or its nearest existing ancestor (the folders are created), takes a new file."""
    existing = next((a for a in (folder, *folder.parents) if a.exists()), Path("."))
    if not existing.is_dir():
        raise ParameterError(f"{label}: {existing} is not a directory")
    probe = existing / f".pinmpc-write-probe.{os.getpid()}"
    try:  # what access() cannot tell (a read-only mount, root's permissions): create a file there
        os.close(os.open(probe, os.O_CREAT | os.O_WRONLY, 0o600))
        os.unlink(probe)
    except OSError as exc:
        raise ParameterError(f"{label}: cannot write in {existing} ({exc.strerror})") from None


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


def time_limit(text: str) -> float:
    """An argparse type: a time limit (s), a positive finite number or ``inf`` (none)."""
    if text.strip().lower() in ("inf", "infinity"):
        return math.inf
    return positive_float(text)


def at_most(kind: Callable[[str], Any], maximum: float, what: str) -> Callable[[str], Any]:
    """An argparse type: the value of ``kind`` (e.g. :data:`positive_int`), at most
    ``maximum``; ``what`` says what the bound is about."""
    def parse(text: str) -> Any:
        value = kind(text)
        if value > maximum:
            raise argparse.ArgumentTypeError(f"must be at most {maximum:g} ({what}), got {text}")
        return value

    parse.__name__ = kind.__name__
    return parse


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


class BuildProgress(logging.Handler):
    """The library's compilations on stderr, from the records of ``mpc.codegen.progress``
    (each carries a :class:`mpc.codegen.build.BuildEvent`): a build still running after
    :attr:`DELAY_S` is shown with what it compiles (functions, MB of C, -O level) and its
    elapsed time, as one line updated in place on a terminal, else as a line when shown and
    one when it ends. Quick builds (and cache hits, which log nothing) stay silent. A very
    large source built at -O0 says that its optimised build goes on in the background."""

    DELAY_S = 2.0
    TICK_S = 0.5

    def __init__(self, stream: Any = None, *, verbose: bool = False) -> None:
        super().__init__(logging.INFO)
        self._stream = stream  # None: sys.stderr at the time of writing
        self.verbose = verbose
        self._lock = threading.Lock()
        self._active: dict[str, tuple[Any, float, threading.Event]] = {}
        self._shown: set[str] = set()

    @property
    def stream(self) -> Any:
        return sys.stderr if self._stream is None else self._stream

    @property
    def terminal(self) -> bool:
        try:
            return bool(self.stream.isatty())
        except (AttributeError, OSError, ValueError):  # no such method, or a closed stream
            return False

    def emit(self, record: logging.LogRecord) -> None:
        event = getattr(record, "pinmpc_build", None)
        if event is None:
            self._write(f"{record.getMessage()}\n")
            return
        if event.phase == "start":
            stop = threading.Event()
            with self._lock:
                self._active[event.name] = (event, time.monotonic(), stop)
            threading.Thread(target=self._watch, args=(event, stop), daemon=True,
                             name=f"build-progress-{event.name}").start()
            return
        with self._lock:
            entry = self._active.pop(event.name, None)
            shown = event.name in self._shown
            self._shown.discard(event.name)
        if entry is not None:
            entry[2].set()
        if shown or self.verbose:
            verb = "compiled" if event.phase == "done" else "stopped compiling"
            after = f" (background build: pid {event.background_pid})" if event.background_pid else ""
            self._write(f"{self._clear()}pinmpc: {verb} {event.describe()} in {event.elapsed_s:.1f} s{after}\n")

    def _watch(self, event: Any, stop: threading.Event) -> None:
        if stop.wait(0.0 if self.verbose else self.DELAY_S):
            return
        start = self._active.get(event.name, (None, time.monotonic()))[1]
        with self._lock:
            if stop.is_set():
                return
            self._shown.add(event.name)
        line = f"pinmpc: compiling {event.describe()}, once"
        if not self.terminal:
            self._write(line + "\n")
            return
        while True:
            with self._lock:
                if stop.is_set():
                    return
                self._write(f"\r\033[K{line}: {time.monotonic() - start:.0f} s")
            if stop.wait(self.TICK_S):
                return

    def _clear(self) -> str:
        return "\r\033[K" if self.terminal else ""

    def _write(self, text: str) -> None:
        try:
            self.stream.write(text)
            self.stream.flush()
        except (OSError, ValueError):  # a closed stream: nothing to show
            pass


def install_build_progress(verbose: bool = False) -> BuildProgress:
    """Show the library's long compilations on stderr (:class:`BuildProgress`) until
    :func:`remove_build_progress`: their records go to this handler only."""
    from mpc.codegen import build_logger

    remove_build_progress()
    handler = BuildProgress(verbose=verbose)
    build_logger.addHandler(handler)
    build_logger.setLevel(logging.INFO)
    build_logger.propagate = False
    return handler


def remove_build_progress() -> None:
    """Undo :func:`install_build_progress` (the records go to the application's logging again)."""
    from mpc.codegen import build_logger

    handlers = [h for h in build_logger.handlers if isinstance(h, BuildProgress)]
    for handler in handlers:
        build_logger.removeHandler(handler)
    if handlers:
        build_logger.setLevel(logging.NOTSET)
        build_logger.propagate = True
