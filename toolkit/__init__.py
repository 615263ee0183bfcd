"""pinmpc's robot library: robot models, Pinocchio's dynamics (numeric and symbolic),
integrators, the computed-torque family, plants and the closed loop, visualisation.

The flow::

    load_robot("ur5" | "path/to/robot.urdf")  ->  Robot (Pinocchio model + side data)
        │
        ├── dynamics: mass_matrix, coriolis_matrix, gravity, inverse_dynamics, forward_dynamics, ...
        │     on float64 arrays (Pinocchio) or CasADi symbols (SymbolicDynamics, the C++ bridge)
        ▼
    controller.make_step(y) -> u   ◄──►   plant.make_step(u) -> y      (toolkit.protocols)
      ComputedTorque, LowSpeed,            Plant (fine RK4 of ABA, friction, wrench, noise)
      NewtonEuler, PDGravity
        └── run_loop(controller, plant, x0, steps) -> LoopTrace;  replay(plant, x0, u) (open loop)

Example::

    import numpy as np
    from toolkit import load_robot, mass_matrix
    M = mass_matrix(load_robot("planar_2dof"), np.zeros(2))
"""

from toolkit import dynamics
from toolkit.controllers import (
    ComputedTorque,
    Gains,
    LowSpeed,
    NewtonEuler,
    PDGravity,
    make_controller,
)
from toolkit.dynamics import (
    ExternalWrench,
    JointFriction,
    coriolis_matrix,
    forward_dynamics,
    frame_jacobian,
    frame_placement,
    gravity,
    inverse_dynamics,
    kinetic_energy,
    mass_matrix,
    nonlinear_effects,
    potential_energy,
    state_derivative,
)
from toolkit.exceptions import (
    DimensionError,
    ParameterError,
    PinmpcError,
    RobotLoadError,
)
from toolkit.integrators import discrete_dynamics, euler_step, rk4_step, simulate
from toolkit.loop import LoopTrace, replay, run_loop
from toolkit.pgk6 import PGK6, load_pgk6
from toolkit.plant import Plant
from toolkit.robot import Robot, available_robots, load_robot
from toolkit.symbolic import SymbolicDynamics
from toolkit.trajectories import PeriodicTrajectory, QuinticTrajectory
from toolkit.visualization import Viewer, animate

__all__ = ["PGK6", "ComputedTorque", "DimensionError", "ExternalWrench", "Gains", "JointFriction", "LoopTrace",
           "LowSpeed", "NewtonEuler", "PDGravity", "ParameterError", "PeriodicTrajectory", "PinmpcError", "Plant",
           "QuinticTrajectory", "Robot", "RobotLoadError", "SymbolicDynamics", "Viewer", "animate",
           "available_robots", "coriolis_matrix", "discrete_dynamics", "dynamics", "euler_step", "forward_dynamics",
           "frame_jacobian", "frame_placement", "gravity", "inverse_dynamics", "kinetic_energy", "load_pgk6",
           "load_robot", "make_controller", "mass_matrix", "nonlinear_effects", "potential_energy", "replay",
           "rk4_step", "run_loop", "simulate", "state_derivative"]
