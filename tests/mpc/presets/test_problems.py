"""mpc.presets.problems: limits taken from the URDF joint by joint, substeps from the stiffness
for every preset."""

import logging

import numpy as np
import pytest

from mpc.presets.problems import joint_space_mpc_problem, joint_space_problem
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


@pytest.fixture(scope="module")
def kinova():
    return load_robot("kinova")


def test_every_mpc_preset_takes_its_substeps_from_the_stiffness(kinova):
    """kinova's light wrist is stiff: one RK4 step per 0.05 s interval leaves RK4's stability
    region, so the MPC, reach-MPC and circle presets take their substeps from the stiffness
    as the plans do; given substeps stay."""
    from mpc.analysis.discretisation import stiffness_substeps
    from mpc.presets.problems import circle_problem, reach_mpc_problem, seed_mpc_problem
    from toolkit.dynamics import frame_placement

    target, _ = frame_placement(kinova, joint_space_problem(kinova).xf[: kinova.nv], None)
    presets = {"mpc": lambda **o: joint_space_mpc_problem(kinova, **o),
               "reach-mpc": lambda **o: reach_mpc_problem(kinova, target, **o),
               "circle": lambda **o: circle_problem(kinova, **o)[0]}
    for name, preset in presets.items():
        one = preset(substeps=1)
        assert one.substeps == 1, name
        assert preset().substeps == stiffness_substeps(one) > 1, name
    planar = load_robot("planar_2dof")
    assert seed_mpc_problem(planar, seed_settings=True).substeps == 1  # the seed's own settings
