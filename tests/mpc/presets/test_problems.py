"""mpc.presets.problems: limits taken from the URDF joint by joint, substeps from the stiffness
for every preset, continuous joints the short way."""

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


def test_a_continuous_joint_takes_the_short_way(kinova, caplog):
    """A target 6 rad from the start on a continuous joint is the posture 2π - 6 = 0.283 rad
    the other way: the problem's target is that angle, and a warning says so."""
    pb = joint_space_problem(kinova)
    joint = kinova.continuous_joints[0]
    i = kinova.model.idx_qs[kinova.model.getJointId(joint)]
    xf = pb.xf.copy()
    xf[i] = pb.x0[i] + 6.0
    with caplog.at_level(logging.WARNING, logger="mpc.presets"):
        turned = joint_space_problem(kinova, xf=xf)
    assert turned.xf[i] - pb.x0[i] == pytest.approx(6.0 - 2 * np.pi)
    np.testing.assert_array_equal(np.delete(turned.xf, i), np.delete(xf, i))  # the other joints as given
    assert f"continuous joint '{joint}'" in caplog.text and "short way" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="mpc.presets"):
        near = joint_space_problem(kinova, xf=pb.xf)
    np.testing.assert_array_equal(near.xf, pb.xf)
    assert "short way" not in caplog.text


WHEEL = """<?xml version="1.0"?>
<robot name="wheel">
  <link name="base"/>
  <joint name="spin" type="continuous"><parent link="base"/><child link="disc"/>
    <axis xyz="0 0 1"/><limit effort="5" velocity="4"/></joint>
  <link name="disc"><inertial><origin xyz="0.05 0 0"/><mass value="1"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.02"/></inertial></link>
  <joint name="arm" type="revolute"><parent link="disc"/><child link="link"/>
    <origin xyz="0.1 0 0"/><axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="5" velocity="4"/></joint>
  <link name="link"><inertial><origin xyz="0.1 0 0"/><mass value="0.5"/>
    <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.002"/></inertial></link>
</robot>
"""


def test_a_plan_to_a_continuous_joint_target_six_radians_away_turns_0_28_rad(tmp_path):
    from mpc.nlp.solver import solve

    path = tmp_path / "wheel.urdf"
    path.write_text(WHEEL)
    robot = load_robot(path)
    assert robot.continuous_joints == ("spin",)
    x0 = np.zeros(4)
    xf = np.array([6.0, 0.3, 0.0, 0.0])
    plan = solve(joint_space_problem(robot, x0=x0, xf=xf, steps=20))
    assert plan.success
    assert plan.x[-1, 0] == pytest.approx(6.0 - 2 * np.pi, abs=1e-6)
    assert np.max(np.abs(plan.x[:, 0])) < 0.3  # never further than the short way
