r"""The world around the robot: obstacles with poses, static or moving, from Python or a
scene file (:mod:`mpc.world.scene`), and the robot's collision model: its links inside
spheres and capsules, its self-collision pairs (:mod:`mpc.world.collision_model`).
"""

from mpc.world.collision_model import (
    CollisionModel,
    LinkCapsule,
    LinkSphere,
    collision_geometry,
    enclosing_capsule,
    enclosing_sphere,
    find_srdf,
    robot_collision_model,
)
from mpc.world.scene import (
    SHAPES,
    Box,
    Capsule,
    ConstantVelocity,
    Cylinder,
    HalfSpace,
    Obstacle,
    Scene,
    Sphere,
    Waypoints,
    load_scene,
    parse_scene,
)

__all__ = ["SHAPES", "Box", "Capsule", "CollisionModel", "ConstantVelocity", "Cylinder", "HalfSpace", "LinkCapsule",
           "LinkSphere", "Obstacle", "Scene", "Sphere", "Waypoints", "collision_geometry", "enclosing_capsule",
           "enclosing_sphere", "find_srdf", "load_scene", "parse_scene", "robot_collision_model"]
