r"""The world around the robot: obstacles, the robot's collision model, and the distances
between them, symbolic (for constraints) and exact (for the check).

The flow::

    Scene (scene.py)                obstacles with poses, static or moving; load_scene(TOML)
    CollisionModel (collision_model.py)
                                    the URDF's collision geometry on the robot's model, each
                                    link inside a sphere or capsule; self-collision link pairs
          │
          ▼
    CollisionDistances (distances.py)
                                    d(q, p): the pairs' signed distances as one CasADi
                                    Function of q and the obstacles' poses p, its Jacobian,
                                    the same formulas on numbers (geometry.py)
    ExactDistances (exact.py)       coal's distances between the URDF's meshes and the
                                    obstacles, along a trajectory: ClosestApproach
    world_shapes (drawing.py)       the obstacles and the primitives as shapes for MeshCat
                                    (toolkit.visualization's Viewer and animate)
    MujocoPlant (mujoco_plant.py)   the robot and the scene in MuJoCo, a plant of the closed
                                    loop that counts its contacts (plant.contacts)
          │
          ▼
    CollisionConstraint (constraint.py)
                                    d(q_k, s_k) ≥ margin on a problem's nodes (its
                                    ``collision``), the exact check of the meshes

Example::

    from toolkit.robot import load_robot
    from mpc.world import CollisionDistances, ExactDistances, load_scene, robot_collision_model
    robot = load_robot("panda")
    model = robot_collision_model(robot)
    scene = load_scene("scenes/table_box.toml")
    d = CollisionDistances(model, scene)          # d.function(q, p), d.jacobian(q, p)
    print(d(robot.neutral()).min(), ExactDistances(model, scene).distances(robot.neutral()).min())
"""

from mpc.world.collision_model import (
    CollisionModel,
    LinkCapsule,
    LinkSphere,
    collision_geometry,
    robot_collision_model,
    enclosing_capsule,
    enclosing_sphere,
    find_srdf,
)
from mpc.world.constraint import DEFAULT_MARGIN, CollisionConstraint
from mpc.world.distances import DEFAULT_SMOOTHING, CollisionDistances, DistancePair
from mpc.world.drawing import collision_shapes, scene_shapes, world_shapes
from mpc.world.exact import ClosestApproach, ExactDistances
from mpc.world.mujoco_plant import Contact, MujocoPlant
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
    bundled_scene_dir,
    load_scene,
    parse_scene,
)

__all__ = ["DEFAULT_MARGIN", "DEFAULT_SMOOTHING", "SHAPES", "Box", "Capsule", "ClosestApproach", "CollisionConstraint",
           "CollisionDistances", "CollisionModel", "ConstantVelocity", "Contact", "Cylinder", "DistancePair",
           "ExactDistances", "HalfSpace", "LinkCapsule", "LinkSphere", "MujocoPlant", "Obstacle", "Scene", "Sphere",
           "Waypoints", "bundled_scene_dir", "collision_geometry", "collision_shapes", "enclosing_capsule",
           "enclosing_sphere", "find_srdf", "load_scene", "parse_scene", "robot_collision_model", "scene_shapes",
           "world_shapes"]
