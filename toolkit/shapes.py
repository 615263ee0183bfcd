"""Solids drawn beside a robot (obstacles, its collision primitives): what they are and where
they are, for MeshCat (:mod:`toolkit.visualization`'s viewer and HTML animation).

A :class:`Shape` is fixed in the world, carried by a robot frame, or moving along a path of
time. Each sits in MeshCat's tree under ``pinmpc/<group>/<name>``, so MeshCat's controls
show or hide a group. meshcat is imported only by :func:`draw_shapes`. Units: m, s.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from .exceptions import ParameterError
from .robot import Robot
from .validation import as_matrix, as_vector

__all__ = ["SHAPE_KINDS", "Shape", "check_shapes", "draw_shapes", "shape_placements"]

#: The solids a :class:`Shape` can be, with the meaning of its ``size``.
SHAPE_KINDS = {"sphere": 1, "box": 3, "capsule": 2, "cylinder": 2, "plane": 1}
# Thickness (m) of the slab that stands for a plane (its top face is the plane).
_PLANE_THICKNESS = 0.01
# MeshCat's tree folder of every shape.
_SHAPES_ROOT = "pinmpc"


@dataclass(frozen=True)
class Shape:
    """A solid drawn beside the robot, at ``pinmpc/<group>/<name>`` in MeshCat's tree.

    Attributes:
        name: its node name (unique within its group).
        group: its folder, e.g. ``"obstacles"`` or ``"collision"`` (one switch in MeshCat's
            controls shows or hides it).
        kind: one of :data:`SHAPE_KINDS`: ``"sphere"`` (size (r,)), ``"box"`` (edge lengths
            (l_x, l_y, l_z)), ``"capsule"`` or ``"cylinder"`` ((r, l), the axis segment of
            length l along the shape frame's z, centred at its origin), ``"plane"`` (a square
            slab of side size[0] whose top face is the frame's xy plane: z is the free side).
            Sizes in m.
        size: as ``kind`` says.
        placement: (4, 4) homogeneous transform of the shape's frame in ``frame``'s (the
            world's when ``frame`` is None), m.
        frame: the robot frame that carries the shape, or None.
        path: for a shape moving in the world: t (K,) s -> positions (K, 3) m of its origin
            (its rotation stays the placement's); None for a fixed one.
        color: RGB in [0, 1].
        opacity: in (0, 1].
    """

    name: str
    group: str
    kind: str
    size: Any
    placement: Any = None
    frame: str | None = None
    path: Callable[[np.ndarray], np.ndarray] | None = None
    color: Any = (0.8, 0.3, 0.2)
    opacity: float = 1.0

    def __post_init__(self) -> None:
        for label in ("name", "group"):
            value = getattr(self, label)
            if not isinstance(value, str) or not value or "/" in value:
                raise ParameterError(f"a shape's {label} must be a non-empty name without '/', got {value!r}")
        if self.kind not in SHAPE_KINDS:
            raise ParameterError(f"shape '{self.name}': kind must be one of {', '.join(SHAPE_KINDS)}, got {self.kind!r}")
        size = as_vector(self.size, SHAPE_KINDS[self.kind], f"shape '{self.name}': size (m)")
        if not np.all(size > 0.0):
            raise ParameterError(f"shape '{self.name}': size must be > 0 m, got {size.tolist()}")
        object.__setattr__(self, "size", size)
        placement = np.eye(4) if self.placement is None else as_matrix(self.placement, (4, 4),
                                                                           f"shape '{self.name}': placement")
        object.__setattr__(self, "placement", placement)
        if self.frame is not None and self.path is not None:
            raise ParameterError(f"shape '{self.name}': a shape moves with a robot frame or along a path, not both")
        color = as_vector(self.color, 3, f"shape '{self.name}': color")
        if not np.all((color >= 0.0) & (color <= 1.0)):
            raise ParameterError(f"shape '{self.name}': color must be RGB in [0, 1], got {color.tolist()}")
        object.__setattr__(self, "color", color)
        if not (isinstance(self.opacity, (int, float)) and 0.0 < self.opacity <= 1.0):
            raise ParameterError(f"shape '{self.name}': opacity must be in (0, 1], got {self.opacity!r}")

    @property
    def node(self) -> str:
        """Its path in MeshCat's tree."""
        return f"{_SHAPES_ROOT}/{self.group}/{self.name}"

    @property
    def moving(self) -> bool:
        """Whether it moves (with the robot or along its path)."""
        return self.frame is not None or self.path is not None


def check_shapes(robot: Robot, shapes: Sequence[Shape], hidden: Sequence[str]) -> tuple[list[Shape], list[str]]:
    """The shapes as a list and the hidden groups, checked: Shapes with unique nodes, frames of
    ``robot``, hidden groups that some shape is in."""
    shapes = list(shapes)
    seen = set()
    for shape in shapes:
        if not isinstance(shape, Shape):
            raise ParameterError(f"shapes must be toolkit.visualization.Shape, got {type(shape).__name__}")
        if shape.node in seen:
            raise ParameterError(f"two shapes are named '{shape.node}'")
        seen.add(shape.node)
        if shape.frame is not None and not robot.model.existFrame(shape.frame):
            raise ParameterError(f"shape '{shape.name}': '{shape.frame}' is not a frame of {robot.name}")
    groups = {shape.group for shape in shapes}
    hidden = [hidden] if isinstance(hidden, str) else list(hidden)
    for group in hidden:
        if group not in groups:
            raise ParameterError(f"hidden: no shape is in group {group!r} (groups: {', '.join(sorted(groups)) or 'none'})")
    return shapes, hidden


def _parts(shape: Shape) -> list[tuple[str, Any, np.ndarray]]:
    """(sub-path, MeshCat geometry, transform in the shape's frame) of each part of a shape
    (a capsule is a cylinder and two balls; MeshCat's cylinders lie along y)."""
    import meshcat.geometry as g

    upright = np.eye(4)
    upright[:3, :3] = [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]  # y onto z
    size = shape.size
    if shape.kind == "sphere":
        return [("", g.Sphere(float(size[0])), np.eye(4))]
    if shape.kind == "box":
        return [("", g.Box(size.tolist()), np.eye(4))]
    if shape.kind == "plane":
        slab = np.eye(4)
        slab[2, 3] = -_PLANE_THICKNESS / 2.0
        return [("", g.Box([float(size[0]), float(size[0]), _PLANE_THICKNESS]), slab)]
    r, length = float(size[0]), float(size[1])
    parts = [("body", g.Cylinder(length, r), upright)]
    if shape.kind == "capsule":
        for end, z in (("a", -length / 2.0), ("b", length / 2.0)):
            cap = np.eye(4)
            cap[2, 3] = z
            parts.append((end, g.Sphere(r), cap))
    return parts


def draw_shapes(viewer: Any, shapes: Sequence[Shape], hidden: Sequence[str]) -> None:
    """Create every shape in ``viewer`` (a meshcat.Visualizer), hide the ``hidden`` groups."""
    import meshcat.geometry as g

    for shape in shapes:
        color = int(sum(int(round(255 * c)) << s for c, s in zip(shape.color, (16, 8, 0))))
        material = g.MeshLambertMaterial(color=color, opacity=float(shape.opacity),
                                         transparent=bool(shape.opacity < 1.0))
        for part, geometry, transform in _parts(shape):
            node = viewer[shape.node][part] if part else viewer[shape.node]["solid"]
            node.set_object(geometry, material)
            node.set_transform(np.asarray(transform, dtype=np.float64))
    for group in hidden:
        viewer[_SHAPES_ROOT][group].set_property("visible", False)


def shape_placements(robot: Robot, shapes: Sequence[Shape], q: np.ndarray, t: np.ndarray) -> np.ndarray:
    """World placements (K, S, 4, 4) of the shapes at configurations q (K, nq) and times t (K,)."""
    out = np.empty((len(q), len(shapes), 4, 4))
    data = robot.model.createData()
    frames = {s.frame: robot.frame_id(s.frame) for s in shapes if s.frame is not None}
    paths = {i: np.asarray(s.path(np.asarray(t, dtype=np.float64)), dtype=np.float64)
             for i, s in enumerate(shapes) if s.path is not None}
    for i, positions in paths.items():
        if positions.shape != (len(t), 3) or not np.all(np.isfinite(positions)):
            raise ParameterError(f"shape '{shapes[i].name}': its path must give finite positions ({len(t)}, 3) m, "
                                 f"got shape {positions.shape}")
    for k, qk in enumerate(q):
        if frames:
            pin.framesForwardKinematics(robot.model, data, qk)
        for i, shape in enumerate(shapes):
            M = shape.placement
            if shape.frame is not None:
                M = np.asarray(data.oMf[frames[shape.frame]].homogeneous) @ M
            elif i in paths:
                M = M.copy()
                M[:3, 3] = paths[i][k]
            out[k, i] = M
    return out
