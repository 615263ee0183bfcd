"""Ready-made problems: the seeds' (the 2-DoF arm's rest-to-rest problems and MPC, the
6-PGK platform's), any fixed-base robot's joint-space, reach and circle problems, the
catalogue that says, as data, how each named problem is posed on each system, and the
factory of the MPC controllers that run the MPC presets (:func:`make_mpc_controller`).

Every MPC preset takes ``horizon`` (s) and ``sampling`` (s) as keyword arguments, with
horizon / sampling a whole number of intervals."""

from mpc.presets.catalogue import CATALOGUE, ProblemEntry, Setup, problem_entry
from mpc.presets.controllers import MPC_KINDS, make_mpc_controller
from mpc.presets.pgk6 import pgk6_mpc_problem, pgk6_problem, platform_model
from mpc.presets.problems import (
    circle_problem,
    joint_space_mpc_problem,
    joint_space_problem,
    reach_mpc_problem,
    reach_problem,
    seed_mpc_problem,
    seed_problem,
)
from mpc.presets.seed import lumped_parameters, mismatched_arm

__all__ = ["CATALOGUE", "MPC_KINDS", "ProblemEntry", "Setup", "circle_problem", "joint_space_mpc_problem",
           "joint_space_problem", "lumped_parameters", "make_mpc_controller", "mismatched_arm", "pgk6_mpc_problem",
           "pgk6_problem", "platform_model", "problem_entry", "reach_mpc_problem", "reach_problem", "seed_mpc_problem",
           "seed_problem"]
