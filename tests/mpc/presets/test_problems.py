"""mpc.presets.problems: limits taken from the URDF joint by joint."""

import logging

import numpy as np
import pytest

from mpc.presets.problems import joint_space_problem
from toolkit.robot import load_robot


@pytest.mark.parametrize("bad", [0.0, np.inf, np.nan])
def test_one_joint_without_a_velocity_limit_leaves_the_others_bounded(bad, caplog):
    robot = load_robot("ur5")
    v = np.array(robot.model.velocityLimit, dtype=np.float64)
    changed = v.copy()
    changed[2] = bad
    robot.model.velocityLimit = changed
    with caplog.at_level(logging.WARNING, logger="mpc.presets"):
        problem = joint_space_problem(robot, "tracking", steps=5)
    expected = v.copy()
    expected[2] = np.inf
    np.testing.assert_array_equal(problem.v_max, expected)  # the other five keep the URDF's limits
    assert robot.model.names[3] in caplog.text and "unbounded in velocity" in caplog.text


def test_no_velocity_limit_at_all_is_no_velocity_bound():
    robot = load_robot("ur5")
    robot.model.velocityLimit = np.zeros(robot.nv)
    assert joint_space_problem(robot, "tracking", steps=5).v_max is None
