r"""The world around the robot: obstacles with poses, static or moving, from Python or a TOML file.

An obstacle is a solid shape in its own frame, placed by a pose (position p, m, and
rotation R, world from obstacle) in the world frame:

- :class:`Sphere` (radius r): |x − p| ≤ r.
- :class:`Box` (``size``: edge lengths along the frame's axes).
- :class:`Capsule` (radius, ``length`` of its axis segment along the frame's z, centred at
  p; the round caps extend ``radius`` beyond it).
- :class:`Cylinder` (radius, ``length`` along z, centred at p, flat ends).
- :class:`HalfSpace` (a table top, a wall, a floor): {x : n·(x − p) ≤ 0}, the solid on the
  side opposite its unit ``normal`` n; its frame's z axis is n.

A moving obstacle keeps its rotation and moves its position along a ``motion``:
:class:`ConstantVelocity` (p(t) = p₀ + v t) or :class:`Waypoints` (piecewise linear
through (t_k, p_k), held before the first time and after the last). Poses are run-time
parameters of the distance expressions: :meth:`Scene.parameters` gives the 12 numbers per
obstacle (p, then R column by column) at a time t, :meth:`Scene.parameter_trajectory` a
row per time, so a new pose or a moving obstacle never needs new code.

A scene file (TOML, SI units, angles in rad)::

    description = "a table and a box in front of the robot"

    [obstacles.table]
    shape = "halfspace"
    position = [0.0, 0.0, 0.0]      # a point of the plane
    normal = [0.0, 0.0, 1.0]         # the free side

    [obstacles.box1]
    shape = "box"
    size = [0.1, 0.2, 0.3]
    position = [0.5, 0.0, 0.15]
    rpy = [0.0, 0.0, 0.3]            # roll, pitch, yaw: R = Rz(yaw) Ry(pitch) Rx(roll)

    [obstacles.ball]
    shape = "sphere"
    radius = 0.05
    motion = { times = [0.0, 2.0], positions = [[0.4, -0.4, 0.3], [0.4, 0.4, 0.3]] }

Each obstacle's table is checked by its shape's schema (:func:`load_scene`):
``scenes/x.toml: obstacle 'box1': size[0]: must be > 0 (got -0.1)``.
"""

from __future__ import annotations

import tomllib
from collections.abc import Iterator, Sequence
from dataclasses import KW_ONLY, dataclass
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

import numpy as np
import pinocchio as pin
from pydantic import Field, model_validator

from mpc.exceptions import ProblemError
from toolkit.side_data import NonNegative, Positive, Schema, Vector3, validate
from toolkit.validation import as_matrix, as_positive, as_rows, as_vector

__all__ = ["POSE_SIZE", "SHAPES", "Box", "Capsule", "ConstantVelocity", "Cylinder", "HalfSpace", "Obstacle", "Scene",
           "Sphere", "Waypoints", "bundled_scene_dir", "load_scene", "parse_scene", "rotation_about_normal"]

#: Run-time parameters per obstacle: its position (3) and its rotation matrix, column-major (9).
POSE_SIZE = 12


def _rotation(value: Any, name: str) -> np.ndarray:
    R = as_matrix(value, (3, 3), name, error=ProblemError)
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
        raise ProblemError(f"{name} must be a rotation matrix (Rᵀ R = I, det R = 1), got {R.tolist()}")
    return R


def rotation_about_normal(normal: Any, name: str = "normal") -> np.ndarray:
    """A rotation whose z axis is the unit vector along ``normal`` (3,): a half-space's frame."""
    n = as_vector(normal, 3, name, error=ProblemError)
    length = float(np.linalg.norm(n))
    if length < 1e-12:
        raise ProblemError(f"{name} must be a non-zero vector, got {n.tolist()}")
    z = n / length
    x = np.cross([0.0, 1.0, 0.0] if abs(z[1]) < 0.9 else [1.0, 0.0, 0.0], z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


# -- motions ---------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class ConstantVelocity:
    """p(t) = p₀ + v t: the obstacle's position at t = 0 moving at ``velocity`` (3,), m/s."""

    velocity: Any

    def __post_init__(self) -> None:
        object.__setattr__(self, "velocity", as_vector(self.velocity, 3, "motion velocity (m/s)", error=ProblemError))

    def path(self, start: np.ndarray, times: np.ndarray) -> np.ndarray:
        """Positions (N, 3) at ``times`` (N,), s, from ``start`` (3,), the position at t = 0."""
        return start + np.outer(times, self.velocity)


@dataclass(frozen=True, eq=False)
class Waypoints:
    """Piecewise-linear motion through positions (K, 3), m, at increasing ``times`` (K,), s;
    the first position before the first time, the last after the last."""

    times: Any
    positions: Any

    def __post_init__(self) -> None:
        t = as_rows(self.times, 1, "motion times (s)", error=ProblemError).reshape(-1)
        if np.any(np.diff(t) <= 0):
            raise ProblemError(f"motion times must increase strictly, got {t.tolist()}")
        P = as_rows(self.positions, 3, "motion positions (m)", error=ProblemError)
        if P.shape[0] != t.size:
            raise ProblemError(f"motion positions must have one row per time ({t.size}), got {P.shape[0]}")
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "positions", P)

    def path(self, start: np.ndarray | None, times: np.ndarray) -> np.ndarray:  # noqa: ARG002 (absolute)
        """Positions (N, 3) at ``times`` (N,), s: the waypoints' own (``start`` is their t = 0 value)."""
        return np.column_stack([np.interp(times, self.times, self.positions[:, i]) for i in range(3)])


Motion = ConstantVelocity | Waypoints


# -- obstacles --------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Obstacle:
    """A named solid in the world: a pose (``position`` (3,), m, at t = 0; ``rotation`` (3, 3),
    world from obstacle, default the identity) and an optional ``motion``. With
    :class:`Waypoints` the position defaults to the waypoints' at t = 0 (and must equal it)."""

    name: str
    _: KW_ONLY
    position: Any = None
    rotation: Any = None
    motion: Motion | None = None
    shape: ClassVar[str] = ""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise ProblemError(f"an obstacle's name must be a non-empty string, got {self.name!r}")
        where = f"obstacle '{self.name}'"
        if self.motion is not None and not isinstance(self.motion, (ConstantVelocity, Waypoints)):
            raise ProblemError(f"{where}: motion must be a ConstantVelocity or Waypoints, got "
                               f"{type(self.motion).__name__}")
        at_zero = self.motion.path(None, np.zeros(1))[0] if isinstance(self.motion, Waypoints) else None
        if self.position is None:
            position = at_zero if at_zero is not None else np.zeros(3)
        else:
            position = as_vector(self.position, 3, f"{where}: position (m)", error=ProblemError)
            if at_zero is not None and not np.allclose(position, at_zero, atol=1e-12):
                raise ProblemError(f"{where}: position {position.tolist()} must equal the waypoints' position at "
                                   f"t = 0, {at_zero.tolist()} (or be left out)")
        object.__setattr__(self, "position", position)
        rotation = np.eye(3) if self.rotation is None else _rotation(self.rotation, f"{where}: rotation")
        object.__setattr__(self, "rotation", rotation)
        self._check_size(where)

    def _check_size(self, where: str) -> None:
        """Check and convert the shape's dimensions (each subclass its own)."""

    @property
    def moving(self) -> bool:
        """Whether the obstacle's position changes with time."""
        return self.motion is not None

    def positions(self, times: Any) -> np.ndarray:
        """Positions (N, 3), m, at ``times`` (N,), s."""
        t = np.atleast_1d(np.asarray(times, dtype=np.float64))
        if self.motion is None:
            return np.tile(self.position, (t.size, 1))
        return self.motion.path(self.position, t)

    def parameters(self, times: Any = 0.0) -> np.ndarray:
        """The pose parameters (N, 12): position, then the rotation column-major, per time."""
        P = self.positions(times)
        return np.hstack([P, np.tile(self.rotation.reshape(-1, order="F"), (P.shape[0], 1))])


def _size(value: Any, name: str) -> float:
    return as_positive(value, name, error=ProblemError)


@dataclass(frozen=True, eq=False, kw_only=True)
class Sphere(Obstacle):
    """A ball of ``radius`` (m) about its position."""

    radius: float
    shape: ClassVar[str] = "sphere"

    def _check_size(self, where: str) -> None:
        object.__setattr__(self, "radius", _size(self.radius, f"{where}: radius (m)"))


@dataclass(frozen=True, eq=False, kw_only=True)
class Box(Obstacle):
    """A box of edge lengths ``size`` (3,), m, along its frame's axes, centred at its position."""

    size: Any
    shape: ClassVar[str] = "box"

    def _check_size(self, where: str) -> None:
        size = as_vector(self.size, 3, f"{where}: size (m)", error=ProblemError)
        if np.any(size <= 0):
            raise ProblemError(f"{where}: size (m) must be > 0 along every axis, got {size.tolist()}")
        object.__setattr__(self, "size", size)

    @property
    def half_size(self) -> np.ndarray:
        """Half the edge lengths (3,), m."""
        return 0.5 * self.size


@dataclass(frozen=True, eq=False, kw_only=True)
class _Round(Obstacle):
    radius: float
    length: float

    def _check_size(self, where: str) -> None:
        object.__setattr__(self, "radius", _size(self.radius, f"{where}: radius (m)"))
        object.__setattr__(self, "length", _size(self.length, f"{where}: length (m)"))


@dataclass(frozen=True, eq=False)
class Capsule(_Round):
    """All points within ``radius`` (m) of the axis segment of ``length`` (m) along its frame's z."""

    shape: ClassVar[str] = "capsule"


@dataclass(frozen=True, eq=False)
class Cylinder(_Round):
    """A solid cylinder of ``radius`` and ``length`` (m) about its frame's z axis."""

    shape: ClassVar[str] = "cylinder"


@dataclass(frozen=True, eq=False, kw_only=True)
class HalfSpace(Obstacle):
    """The solid {x : n·(x − p) ≤ 0} below the plane through its position with unit ``normal``
    n (3,) (default +z: a table top or a floor at the position's height); its rotation is
    derived from the normal (:func:`rotation_about_normal`) and cannot be given."""

    normal: Any = (0.0, 0.0, 1.0)
    shape: ClassVar[str] = "halfspace"

    def __post_init__(self) -> None:
        if self.rotation is not None:
            raise ProblemError(f"obstacle '{self.name}': a half-space's orientation is its normal; give normal=, "
                               "not rotation=")
        object.__setattr__(self, "rotation", rotation_about_normal(self.normal, f"obstacle '{self.name}': normal"))
        super().__post_init__()
        object.__setattr__(self, "normal", self.rotation[:, 2].copy())


#: The obstacle classes by the ``shape`` a scene file names.
SHAPES: dict[str, type[Obstacle]] = {cls.shape: cls for cls in (Sphere, Box, Capsule, Cylinder, HalfSpace)}


# -- the scene --------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Scene:
    """Named obstacles (unique names), in order: the order of their pose parameters."""

    obstacles: tuple[Obstacle, ...] = ()
    description: str = ""
    source: str | None = None

    def __post_init__(self) -> None:
        obstacles = tuple(self.obstacles)
        for o in obstacles:
            if not isinstance(o, Obstacle):
                raise ProblemError(f"a scene holds obstacles (Sphere, Box, ...), got {type(o).__name__}")
        names = [o.name for o in obstacles]
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice:
            raise ProblemError(f"obstacle names must be unique in a scene: {', '.join(twice)} used twice")
        object.__setattr__(self, "obstacles", obstacles)

    def __len__(self) -> int:
        return len(self.obstacles)

    def __iter__(self) -> Iterator[Obstacle]:
        return iter(self.obstacles)

    def __getitem__(self, name: str) -> Obstacle:
        for o in self.obstacles:
            if o.name == name:
                return o
        raise ProblemError(f"the scene has no obstacle '{name}' (obstacles: {', '.join(self.names) or 'none'})")

    @property
    def names(self) -> list[str]:
        return [o.name for o in self.obstacles]

    @property
    def moving(self) -> bool:
        """Whether any obstacle moves."""
        return any(o.moving for o in self.obstacles)

    @property
    def parameter_size(self) -> int:
        """Number of pose parameters: :data:`POSE_SIZE` per obstacle."""
        return POSE_SIZE * len(self.obstacles)

    def parameters(self, t: float = 0.0) -> np.ndarray:
        """Every obstacle's pose parameters at time ``t`` (s), (parameter_size,)."""
        return self.parameter_trajectory([t])[0]

    def parameter_trajectory(self, times: Sequence[float] | np.ndarray) -> np.ndarray:
        """The pose parameters at each time (N, parameter_size)."""
        t = np.atleast_1d(np.asarray(times, dtype=np.float64))
        if not self.obstacles:
            return np.zeros((t.size, 0))
        return np.hstack([o.parameters(t) for o in self.obstacles])


# -- the scene file ---------------------------------------------------------------------
class _MotionFile(Schema):
    velocity: Vector3 | None = None
    times: Annotated[list[NonNegative], Field(min_length=1)] | None = None
    positions: Annotated[list[Vector3], Field(min_length=1)] | None = None

    @model_validator(mode="after")
    def _one_kind(self) -> "_MotionFile":
        if (self.velocity is None) == (self.times is None and self.positions is None):
            raise ValueError("give either velocity = [vx, vy, vz] or times = [...] with positions = [[x, y, z], ...]")
        if self.velocity is None and (self.times is None or self.positions is None):
            raise ValueError("waypoints need both times and positions")
        return self

    def motion(self) -> Motion:
        return ConstantVelocity(self.velocity) if self.velocity is not None else Waypoints(self.times, self.positions)


class _ObstacleFile(Schema):
    position: Vector3 | None = None
    rpy: Vector3 | None = None
    motion: _MotionFile | None = None


class _SphereFile(_ObstacleFile):
    shape: Literal["sphere"]
    radius: Positive


class _BoxFile(_ObstacleFile):
    shape: Literal["box"]
    size: Annotated[list[Positive], Field(min_length=3, max_length=3)]


class _CapsuleFile(_ObstacleFile):
    shape: Literal["capsule", "cylinder"]
    radius: Positive
    length: Positive


class _HalfSpaceFile(Schema):
    shape: Literal["halfspace"]
    position: Vector3 = [0.0, 0.0, 0.0]
    normal: Vector3 = [0.0, 0.0, 1.0]
    motion: _MotionFile | None = None


_FILE_SCHEMAS = {"sphere": _SphereFile, "box": _BoxFile, "capsule": _CapsuleFile, "cylinder": _CapsuleFile,
                 "halfspace": _HalfSpaceFile}


class _SceneFile(Schema):
    description: str = ""
    obstacles: dict[str, dict[str, Any]] = {}


def _obstacle(name: str, data: Any, source: str) -> Obstacle:
    where = f"{source}: obstacle '{name}'"
    if not isinstance(data, dict):
        raise ProblemError(f"{where}: must be a table, got {data!r}")
    shape = data.get("shape")
    if shape not in SHAPES:
        got = "missing" if shape is None else f"got {shape!r}"
        raise ProblemError(f"{where}: shape must be one of {', '.join(SHAPES)} ({got})")
    entry = validate(_FILE_SCHEMAS[shape], data, where, ProblemError)
    fields = {k: v for k, v in entry.model_dump().items() if k not in ("shape", "rpy", "motion")}
    if getattr(entry, "rpy", None) is not None:
        fields["rotation"] = pin.rpy.rpyToMatrix(*entry.rpy)
    if entry.motion is not None:
        try:
            fields["motion"] = entry.motion.motion()
        except ProblemError as exc:
            raise ProblemError(f"{where}: {exc}") from None
    try:
        return SHAPES[shape](name, **fields)
    except ProblemError as exc:  # the motion and pose checks name the obstacle, not the file
        raise ProblemError(f"{source}: {exc}") from None


def parse_scene(data: Any, source: str | Path = "scene") -> Scene:
    """The :class:`Scene` of a TOML document already read; :class:`ProblemError` names
    ``source``, the obstacle and the field."""
    source = str(source)
    scene = validate(_SceneFile, data, source, ProblemError)
    for name in scene.obstacles:
        if not name.strip():
            raise ProblemError(f"{source}: obstacle names must be non-empty")
    obstacles = tuple(_obstacle(name, entry, source) for name, entry in scene.obstacles.items())
    return Scene(obstacles, scene.description, source)


def bundled_scene_dir() -> Path:
    """Folder of the example scenes (``scenes/``): the installed copy, else the source tree's."""
    installed = Path(__file__).resolve().parents[1] / "scenes"
    if installed.is_dir():
        return installed
    return Path(__file__).resolve().parents[2] / "scenes"


def load_scene(path: str | Path) -> Scene:
    """Read and check a scene file (TOML); :class:`ProblemError` names the file, the obstacle
    and the field, e.g. ``scenes/x.toml: obstacle 'ball': radius: must be > 0 (got -0.1)``."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ProblemError(f"{path}: no such scene file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ProblemError(f"{path}: cannot read the scene file ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ProblemError(f"{path}: not valid TOML ({exc})") from None
    return parse_scene(data, path)

