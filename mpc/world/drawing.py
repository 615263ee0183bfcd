r"""The world as a viewer draws it: a scene's obstacles and a robot's collision primitives as
:class:`toolkit.shapes.Shape` solids, for :class:`toolkit.visualization.Viewer` and
:func:`toolkit.visualization.animate`.

Obstacles go to the group ``"obstacles"`` (a moving one follows its motion in time), the
collision model's spheres and capsules to ``"collision"`` (each carried by its link's
frame, drawn translucent over the link it contains); MeshCat's controls show or hide
either group. A half-space is drawn as a square slab whose top face is its plane.

Example::

    from toolkit.visualization import animate
    from mpc.world import load_scene, robot_collision_model, world_shapes
    shapes = world_shapes(load_scene("scenes/table_box.toml"), robot_collision_model(robot))
    animate(robot, plan.t, plan.X[:, :robot.nq], "reach.html", shapes=shapes, hidden=["collision"])
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from mpc.world.collision_model import CollisionModel, LinkCapsule
from mpc.world.scene import Box, Capsule, Cylinder, HalfSpace, Obstacle, Scene, Sphere
from toolkit.shapes import Shape

__all__ = ["COLLISION_COLOR", "OBSTACLE_COLOR", "PLANE_SIDE", "collision_shapes", "scene_shapes", "world_shapes"]

#: Colours (RGB in [0, 1]) of the obstacles and of the collision primitives.
OBSTACLE_COLOR = (0.85, 0.45, 0.2)
COLLISION_COLOR = (0.2, 0.5, 0.9)
#: Side (m) of the slab that stands for a half-space.
PLANE_SIDE = 2.0


def _pose(position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = rotation, position
    return M


def _obstacle_shape(o: Obstacle) -> Shape:
    if isinstance(o, Sphere):
        kind, size = "sphere", [o.radius]
    elif isinstance(o, Box):
        kind, size = "box", np.asarray(o.size, dtype=np.float64)
    elif isinstance(o, (Capsule, Cylinder)):
        kind, size = o.shape, [o.radius, o.length]
    elif isinstance(o, HalfSpace):
        kind, size = "plane", [PLANE_SIDE]
    else:  # a new shape must say how it is drawn
        raise TypeError(f"obstacle '{o.name}': no drawing for a {type(o).__name__}")
    path = (lambda t, o=o: o.positions(t)) if o.moving else None
    return Shape(o.name, "obstacles", kind, size, placement=_pose(o.position, o.rotation), path=path,
                 color=OBSTACLE_COLOR, opacity=0.6 if kind == "plane" else 0.9)


def scene_shapes(scene: Scene) -> list[Shape]:
    """The scene's obstacles as shapes of the group ``"obstacles"``, in the scene's order."""
    return [_obstacle_shape(o) for o in scene]


def _axis_rotation(axis: np.ndarray) -> np.ndarray:
    """A rotation whose z column is the unit vector ``axis``."""
    z = axis / np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def collision_shapes(model: CollisionModel, *, opacity: float = 0.35) -> list[Shape]:
    """The collision model's primitives as shapes of the group ``"collision"``, each carried
    by its link's frame; several on one link are numbered."""
    counts: dict[str, int] = {}
    shapes = []
    for p in model.primitives:
        k = counts[p.link] = counts.get(p.link, 0) + 1
        name = p.link if k == 1 else f"{p.link}#{k}"
        if isinstance(p, LinkCapsule):
            axis = p.b - p.a
            shape = Shape(name, "collision", "capsule", [p.radius, float(np.linalg.norm(axis))],
                          placement=_pose((p.a + p.b) / 2.0, _axis_rotation(axis)), frame=p.link,
                          color=COLLISION_COLOR, opacity=opacity)
        else:
            shape = Shape(name, "collision", "sphere", [p.radius], placement=_pose(p.center, np.eye(3)),
                          frame=p.link, color=COLLISION_COLOR, opacity=opacity)
        shapes.append(shape)
    return shapes


def world_shapes(scene: Scene | None = None, model: CollisionModel | None = None) -> list[Shape]:
    """The obstacles of ``scene`` and the primitives of ``model`` (either may be None)."""
    out: Sequence[Shape] = []
    if scene is not None:
        out = [*out, *scene_shapes(scene)]
    if model is not None:
        out = [*out, *collision_shapes(model)]
    return list(out)
