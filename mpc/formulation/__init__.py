"""What to solve, as data: the dynamic model ẋ = f(x, u) and its limits, objectives, Cartesian
tasks, the references and weights that are run-time parameters, terminal costs, and the
optimal-control problem that holds them (:class:`OptimalControlProblem`).

Nothing here builds an NLP or runs a solver: :mod:`mpc.transcription` reads these
descriptions, :mod:`mpc.nlp` and :mod:`mpc.rti` solve them.
"""

from mpc.formulation.feasibility import check_problem
from mpc.formulation.model import DynamicModel, continuous_dynamics, robot_model
from mpc.formulation.objectives import (
    LQR,
    OBJECTIVES,
    MinTime,
    MinTimeEnergy,
    Objective,
    Tracking,
    objective_from_name,
)
from mpc.formulation.problem import TERMINALS, OptimalControlProblem, PathConstraint
from mpc.formulation.references import (
    HorizonReference,
    ReferenceLayout,
    ReferenceSchedule,
    ReferenceTrajectory,
    ScheduledReferences,
    reference_inputs,
)
from mpc.formulation.tasks import FrameTask, circle_trajectory
from mpc.formulation.terminal import riccati_terminal_weight

__all__ = ["LQR", "OBJECTIVES", "TERMINALS", "DynamicModel", "FrameTask", "HorizonReference", "MinTime",
           "MinTimeEnergy", "Objective", "OptimalControlProblem", "PathConstraint", "ReferenceLayout",
           "ReferenceSchedule", "ReferenceTrajectory", "ScheduledReferences", "Tracking", "check_problem",
           "circle_trajectory", "continuous_dynamics", "objective_from_name", "reference_inputs", "riccati_terminal_weight", "robot_model"]
