"""The 6-PGK (6-PSU) parallel robot of seed 000: geometry, URDF generator, closed-form
kinematics, closed-chain dynamics in platform and actuator coordinates, and the seed's
computed-torque controllers in platform coordinates.

Modules: :mod:`.geometry` (design parameters, their TOML file), :mod:`.schema` (the files'
schemas), :mod:`.urdf` (URDF and side-data generator), :mod:`.legs` (the tree's
structure), :mod:`.kinematics` (IK, φ, S, J_a), :mod:`.forward_kinematics` (Newton FK),
:mod:`.loops` (loop closures, tree constraint dynamics), :mod:`.reduced_dynamics`
(M_p, h_p, dynamics in q_p), :mod:`.model` (:class:`PGK6`, :func:`load_pgk6`).

::

    from toolkit.pgk6 import load_pgk6
    robot = load_pgk6()                      # urdf/pgk6.urdf + pgk6.toml (24-DoF tree, 6 loops)
    q_a = robot.ik(robot.home)               # slider positions (m)
    M_p = robot.mass_matrix(robot.home)      # (6, 6) platform-coordinate inertia
    ddq = robot.forward_dynamics(q_p, dq_p, tau_a)
    plant = TreePlant(robot, dt=1e-3)        # 24-DoF tree under Pinocchio's constraint dynamics

Regenerate the bundled robot from ``urdf/pgk6_geometry.toml`` with
``pinmpc pgk6 generate``.
"""

from .geometry import (
    PLATFORM_JOINTS,
    Geometry,
    load_geometry,
    robot_geometry,
    rotation_ypr,
)
from .model import (
    PGK6,
    ActuatorDynamics,
    FKResult,
    Leg,
    SingularityWarning,
    WorkspaceError,
    load_pgk6,
)
from .plant import ReducedPlant, TreePlant
from .urdf import generate

__all__ = [
    "PGK6",
    "PLATFORM_JOINTS",
    "ActuatorDynamics",
    "FKResult",
    "Geometry",
    "Leg",
    "ReducedPlant",
    "SingularityWarning",
    "TreePlant",
    "WorkspaceError",
    "generate",
    "load_geometry",
    "load_pgk6",
    "robot_geometry",
    "rotation_ypr",
]
