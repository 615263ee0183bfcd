"""A plan's clearance: coal along the fine feedback replay (between the nodes too), at the
nodes without gains, none without a collision constraint; a closed loop's along its samples."""

import numpy as np
import pytest

from mpc.analysis.clearance import plan_clearance, trajectory_clearance
from mpc.exceptions import ProblemError
from mpc.presets.problems import joint_space_problem
from mpc.world.constraint import CollisionConstraint
from mpc.world.scene import Scene, Sphere
from toolkit.robot import load_robot


@pytest.fixture(scope="module")
def problem():
    robot = load_robot("ur5")
    scene = Scene((Sphere("ball", radius=0.05, position=(0.4, 0.4, 0.6)),))
    return joint_space_problem(robot, steps=4, collision=CollisionConstraint(robot, scene, self_collision=False))


def _straight_plan(pb):
    X = np.linspace(pb.x0, pb.xf, pb.steps + 1)
    return X, np.zeros((pb.steps, pb.nu)), float(pb.horizon)


def test_without_gains_the_nodes_are_checked(problem):
    X, U, T = _straight_plan(problem)
    c = plan_clearance(problem, X, U, T, None, x_init=problem.x0, plant=problem.model, substeps=3)
    assert c.samples == problem.steps + 1 and c.along.startswith("nodes")
    direct = problem.collision.closest_approach(X[:, :problem.nq], np.linspace(0, T, problem.steps + 1))
    assert c.min_distance == pytest.approx(direct.min_distance) and c.approach.pair == direct.pair
    record = c.record()
    assert record["samples"] == c.samples and record["pair"] == [direct.pair.first, direct.pair.second]
    assert "obstacle 'ball'" in c.phrase() and "t = " in c.phrase()


def test_with_gains_every_substep_of_the_feedback_replay_is_checked(problem):
    X, U, _ = _straight_plan(problem)
    K = np.zeros((problem.steps, problem.nu, problem.nx))
    c = plan_clearance(problem, X, U, 0.2, K, x_init=problem.x0, plant=problem.model, substeps=3)
    assert c.samples == 3 * problem.steps + 1 and "3 RK4 steps per interval" in c.along


def test_no_collision_constraint_or_a_plan_not_finite_gives_none(problem):
    X, U, T = _straight_plan(problem)
    free = problem.with_(collision=None)
    assert plan_clearance(free, X, U, T, None, x_init=free.x0, plant=free.model, substeps=3) is None
    X[2, 0] = np.nan
    assert plan_clearance(problem, X, U, T, None, x_init=problem.x0, plant=problem.model, substeps=3) is None


def test_a_closed_loop_is_checked_along_its_samples(problem):
    X, _, T = _straight_plan(problem)
    t = np.linspace(0.0, T, X.shape[0])
    c = trajectory_clearance(problem.collision, t, X)
    assert c.samples == X.shape[0] and c.along == "closed loop's samples"
    assert c.min_distance == pytest.approx(problem.collision.closest_approach(X[:, :problem.nq], t).min_distance)
    with pytest.raises(ProblemError, match="one row per sample"):
        trajectory_clearance(problem.collision, t[:-1], X)
