"""notebooks/your_robot.ipynb's two tasks on other arms, through the notebook's library calls.

Reach: a frame (the robot's default end effector) to a position (m), at rest, solved once;
the plan's discretisation check is followed as the notebook does (solve again with the
substeps it names). Circle: RTI MPC on a 0.1 m horizontal circle in 4 s, closed loop on the
RK4 plant. The notebook runs panda; here UR5 and kinova (6 DoF each, quick).
"""

import numpy as np
import pytest

from mpc.control.closed_loop import run_closed_loop
from mpc.nlp.solver import solve
from mpc.presets.problems import circle_problem, reach_problem
from mpc.rti import RTIController
from toolkit.plant import Plant
from toolkit.robot import load_robot

#: Reachable targets (m), away from each arm's start position.
TARGETS = {"ur5": [0.4, 0.3, 0.3], "kinova": [-0.4, 0.3, 0.5]}
END_EFFECTORS = {"ur5": "tool0", "kinova": "j2s6s200_end_effector"}


def reach(robot, target):
    """The notebook's reach: solve, and again with the substeps the discretisation check names."""
    problem = reach_problem(robot, target)
    plan = solve(problem)
    if plan.substeps_needed is not None and plan.substeps_needed > problem.substeps:
        problem = reach_problem(robot, target, substeps=plan.substeps_needed)
        plan = solve(problem)
    return problem, plan


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(TARGETS))
def test_reach_ends_on_the_target_at_rest(name):
    robot = load_robot(name)
    target = np.array(TARGETS[name])
    problem, plan = reach(robot, target)
    assert problem.objective.frame == END_EFFECTORS[name]
    assert plan.success, plan.summary()
    assert not plan.discretisation_too_coarse, plan.summary()
    q_N, v_N = plan.x[-1, : robot.nq], plan.x[-1, robot.nq:]
    assert np.linalg.norm(problem.objective.frame_position(q_N) - target) < 1e-6
    assert np.abs(v_N).max() < 1e-6
    assert plan.feedback_replay_terminal_error < 1e-3, plan.summary()


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(TARGETS))
def test_rti_follows_the_circle(name):
    robot = load_robot(name)
    problem, reference = circle_problem(robot, radius=0.1, period=4.0)
    controller = RTIController(problem, reference=reference)
    result = run_closed_loop(controller, Plant(robot, problem.dt, substeps=20), problem.x0, 4.0)
    assert np.all(result.step_success), result.summary()
    assert result.settings["task_rms_error"] < 5e-3, result.summary()
