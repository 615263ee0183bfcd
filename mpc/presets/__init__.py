"""Ready-made problems: the seeds' (the 2-DoF arm's rest-to-rest problems and MPC, the
6-PGK platform's), any fixed-base robot's joint-space, reach and circle problems, and the
catalogue that says, as data, how each named problem is posed on each system."""

from mpc.presets.catalogue import CATALOGUE, ProblemEntry, Setup, problem_entry
from mpc.presets.pgk6 import pgk6_problem, platform_model
from mpc.presets.problems import (
    circle_problem,
    joint_space_mpc_problem,
    joint_space_problem,
    reach_problem,
    seed_mpc_problem,
    seed_problem,
)
from mpc.presets.seed import lumped_parameters, mismatched_arm

__all__ = ["CATALOGUE", "ProblemEntry", "Setup", "circle_problem", "joint_space_mpc_problem", "joint_space_problem",
           "lumped_parameters", "mismatched_arm", "pgk6_problem", "platform_model", "problem_entry", "reach_problem",
           "seed_mpc_problem", "seed_problem"]
