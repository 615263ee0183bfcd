"""mpc.formulation.feasibility: a problem's motion checked against its robot before a loop starts.

Each refusal is an InfeasibleError (a ProblemError: exit 2 from the command line) whose one
line names the point or the joint, the limit and by how much; each feasible case passes.
The numbers of a refusal are checked here against Pinocchio directly (the distance of the
point from the first joint, the gravity torque), not against the module's own helpers.
"""

import numpy as np
import pinocchio as pin
import pytest

from mpc.exceptions import InfeasibleError, ProblemError
from mpc.formulation.feasibility import (
    check_joint_reference,
    check_problem,
    check_rest_state,
    check_task_reference,
)
from mpc.formulation.model import robot_model
from mpc.presets.problems import circle_problem, joint_space_mpc_problem
from toolkit.dynamics import gravity
from toolkit.robot import load_robot


@pytest.fixture(scope="module")
def ur3():
    return load_robot("ur3")


@pytest.fixture(scope="module")
def ur3_circle(ur3):
    return circle_problem(ur3, duration=1.0, check=False)


def test_a_circle_out_of_reach_is_refused_naming_the_point_and_the_reach(ur3, ur3_circle):
    problem, _ = ur3_circle
    big = circle_problem(ur3, radius=2.0, check=False)[1]
    with pytest.raises(InfeasibleError, match=r"leaves the reach of ur3's frame 'tool0'.*m too far") as info:
        check_problem(problem, big, "the circle")
    assert "\n" not in str(info.value)
    # The farthest point really is beyond every configuration: its distance from the first
    # joint exceeds the largest distance any sampled configuration reaches.
    model, data = ur3.model, ur3.model.createData()
    fid = ur3.frame_id(None)
    origin = model.jointPlacements[1].translation
    rng = np.random.default_rng(0)
    reached = 0.0
    for _ in range(2000):
        pin.framesForwardKinematics(model, data, ur3.random_configuration(rng))
        reached = max(reached, np.linalg.norm(data.oMf[fid].translation - origin))
    assert np.linalg.norm(big.task[:, :3] - origin, axis=1).max() > 2 * reached


def test_the_default_circle_passes_and_its_inverse_kinematics_path_follows_it(ur3, ur3_circle):
    problem, reference = ur3_circle
    check_problem(problem, reference, "the circle")
    path = check_task_reference(problem.model, problem.objective, reference, problem.x0[:6])
    model, data = ur3.model, ur3.model.createData()
    fid = ur3.frame_id(None)
    for q, p in zip(path, reference.task[:, :3]):
        pin.framesForwardKinematics(model, data, q)
        assert np.linalg.norm(data.oMf[fid].translation - p) < 1e-3
        assert np.all(q >= model.lowerPositionLimit - 1e-12) and np.all(q <= model.upperPositionLimit + 1e-12)


def test_a_circle_too_fast_for_the_velocity_limits_is_refused(ur3):
    problem, reference = circle_problem(ur3, period=0.3, duration=0.3, check=False)
    with pytest.raises(InfeasibleError, match=r"needs \d+\.\d+x ur3's joint velocity limits at t = .* s \(joint '"):
        check_problem(problem, reference, "the circle")


def test_a_circle_beyond_the_torque_limits_is_refused(ur3):
    # Torque limits that just hold the start: the circle (which needs more at some joint
    # somewhere) is refused for its torques, the start itself passes.
    q0 = circle_problem(ur3, check=False)[0].x0[:6]
    u_max = np.abs(gravity(ur3, q0)) * 1.001 + 1e-3
    problem, reference = circle_problem(ur3, duration=4.0, u_max=u_max, check=False)
    check_rest_state(problem.model, problem.x0)
    with pytest.raises(InfeasibleError, match=r"needs \d+\.\d+x ur3's torque limits at t = .*inverse dynamics"):
        check_problem(problem, reference, "the circle")


def test_a_start_whose_gravity_exceeds_the_torque_limits_is_refused_naming_the_joint():
    ur5 = load_robot("ur5")
    problem = joint_space_mpc_problem(ur5, u_max=np.full(6, 5.0))
    g = gravity(ur5, problem.x0[:6])
    worst = int(np.argmax(np.abs(g)))
    with pytest.raises(InfeasibleError, match=rf"holding the start at rest takes {abs(g[worst]):.4g} N m at joint "
                                              rf"'{ur5.joint_names[worst]}'.*beyond its torque limit 5 N m"):
        check_problem(problem)


def test_a_target_outside_the_bounds_is_refused(ur3):
    model = robot_model(ur3, q_min=-np.ones(6), q_max=np.ones(6))
    with pytest.raises(InfeasibleError, match=r"the target has joint 'elbow_joint' at position 1.5 rad, outside its "
                                              r"bound 1 rad \(by 0.5"):
        check_rest_state(model, np.array([0, 0, 1.5, 0, 0, 0, 0, 0, 0, 0, 0, 0.0]), "the target")


def test_a_joint_reference_is_checked_for_positions_velocities_and_torques(planar):
    model = robot_model(planar, u_max=5000.0, v_max=2.0, q_min=-3.0, q_max=3.0)  # its rotors: 99 kg m²
    dt = 0.01
    t = np.arange(0, 2.0, dt)[:, None]
    slow = 0.5 * np.sin(np.pi * t) * np.ones((1, 2))
    check_joint_reference(model, dt, slow)
    with pytest.raises(InfeasibleError, match=r"joint 'joint1' to velocity .* beyond its bound"):
        check_joint_reference(model, dt, 2.0 * np.sin(3.0 * t) * np.ones((1, 2)))
    with pytest.raises(InfeasibleError, match=r"joint 'joint1' to position 3.5"):
        check_joint_reference(model, dt, 3.5 * np.ones((len(t), 2)))
    # Velocities inside the bound, accelerations the torque limits cannot give.
    fast = 0.01 * np.sin(150.0 * t) * np.ones((1, 2))
    with pytest.raises(InfeasibleError, match=r"inverse dynamics\), beyond its torque limit 5000 N m"):
        check_joint_reference(model, dt, fast)


def test_a_model_without_a_robot_is_checked_through_its_dynamics():
    from mpc.presets.pgk6 import pgk6_mpc_problem
    from toolkit.pgk6 import load_pgk6

    problem = pgk6_mpc_problem(load_pgk6())
    check_problem(problem)
    weak = problem.with_(model=problem.model.with_limits(u_max=np.full(6, 1e-3)))
    with pytest.raises(InfeasibleError, match="holding the start at rest takes"):
        check_problem(weak)


def test_bad_references_are_named(ur3_circle):
    problem, _ = ur3_circle
    with pytest.raises(ProblemError, match=r"expected positions of shape \(K, 6\)"):
        check_joint_reference(problem.model, 0.1, np.zeros((3, 2)))
