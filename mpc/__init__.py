r"""pinmpc's optimal control and model predictive control, on toolkit's dynamics.

The flow, top-down; each layer imports only the ones below it (``tests/repository/test_architecture.py``
keeps it so)::

    presets, catalogue        seed_problem, joint_space_problem, reach_problem, circle_problem, ...
                              MPC presets (..., horizon=T, sampling=Δt): seed_mpc_problem, ...
                              make_mpc_controller(kind, problem) -> NMPC | RTIController
          │
          ▼
    formulation               DynamicModel (ẋ = f(x, u), limits) ── OptimalControlProblem
          │                   objectives, FrameTask, references and weights (run-time parameters)
          ▼
    transcription             MultipleShooting: layout, bounds, guesses, sensitivities, Hessian choice
          │                       (codegen: the generated C, compiled once and cached)
          ├──────────────────────────────┐
          ▼                              ▼
    nlp: OCPSolver.solve() -> Plan     rti: RTIController (one QP per sampling instant)
         NMPC (re-solves each step)
          │                              │
          ▼                              ▼
    analysis (asked for)        control: run_closed_loop(controller, plant, x0, duration)
    plan.K, plan.feedback_replay_x,      -> ClosedLoopResult   (plants: toolkit.Plant, ...)
    plan.discretisation
          │
          ▼
    campaign: many closed loops on Dask, as distributions

Example::

    from mpc import OCPSolver, seed_problem
    plan = OCPSolver(seed_problem("tracking", integrator="rk4", steps=100)).solve()
    print(plan.summary())
"""

from mpc.campaign import load_spec, run_campaign, write_report
from mpc.control import (
    ClosedLoopResult,
    DisturbanceEstimator,
    plot_closed_loop,
    plot_plan,
    plot_trajectory,
    run_closed_loop,
)
from mpc.exceptions import AnalysisUnavailableError, ProblemError, SolverError
from mpc.formulation import (
    LQR,
    DynamicModel,
    FrameTask,
    HorizonReference,
    MinTime,
    MinTimeEnergy,
    Objective,
    OptimalControlProblem,
    PathConstraint,
    ReferenceTrajectory,
    Tracking,
    circle_trajectory,
    riccati_terminal_weight,
    robot_model,
)
from mpc.nlp import NMPC, OCPSolver, Plan, solve
from mpc.presets import (
    CATALOGUE,
    circle_problem,
    joint_space_mpc_problem,
    joint_space_problem,
    make_mpc_controller,
    pgk6_mpc_problem,
    pgk6_problem,
    problem_entry,
    reach_mpc_problem,
    reach_problem,
    seed_mpc_problem,
    seed_problem,
)
from mpc.rti import RTIController
from mpc.transcription import MultipleShooting

__all__ = ["CATALOGUE", "LQR", "NMPC", "AnalysisUnavailableError", "ClosedLoopResult", "DisturbanceEstimator",
           "DynamicModel", "FrameTask",
           "HorizonReference", "MinTime", "MinTimeEnergy", "MultipleShooting", "OCPSolver", "Objective",
           "OptimalControlProblem", "PathConstraint", "Plan", "ProblemError", "RTIController", "ReferenceTrajectory",
           "SolverError", "Tracking", "circle_problem", "circle_trajectory", "joint_space_mpc_problem",
           "joint_space_problem", "load_spec", "make_mpc_controller", "pgk6_mpc_problem", "pgk6_problem", "plot_closed_loop",
           "plot_plan",
           "plot_trajectory", "problem_entry", "reach_mpc_problem", "reach_problem", "riccati_terminal_weight",
           "robot_model", "run_campaign", "run_closed_loop", "seed_mpc_problem", "seed_problem", "solve",
           "write_report"]
