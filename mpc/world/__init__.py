r"""The world around the robot: obstacles with poses, static or moving, from Python or a
scene file (:mod:`mpc.world.scene`).
"""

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

__all__ = ["SHAPES", "Box", "Capsule", "ConstantVelocity", "Cylinder", "HalfSpace", "Obstacle", "Scene", "Sphere",
           "Waypoints", "load_scene", "parse_scene"]
