"""Dynamics invariants on the planar arm, UR5 and a free-flyer UR5."""

import numpy as np
import pytest

from toolkit import dynamics


@pytest.fixture(params=["planar", "ur5", "ur5_free_flyer"])
def robot(request):
    return request.getfixturevalue(request.param)


def random_state(robot, rng):
    q = robot.random_configuration(rng)
    v = rng.uniform(-2, 2, robot.nv)
    a = rng.uniform(-3, 3, robot.nv)
    return q, v, a


def test_rnea_equals_mass_coriolis_gravity(robot, rng):
    for _ in range(5):
        q, v, a = random_state(robot, rng)
        M = dynamics.mass_matrix(robot, q)
        C = dynamics.coriolis_matrix(robot, q, v)
        G = dynamics.gravity(robot, q)
        np.testing.assert_allclose(dynamics.inverse_dynamics(robot, q, v, a), M @ a + C @ v + G, atol=1e-9)


def test_mass_matrix_symmetric_positive_definite(robot, rng):
    for _ in range(5):
        q = robot.random_configuration(rng)
        M = dynamics.mass_matrix(robot, q)
        np.testing.assert_array_equal(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 0


def test_aba_inverts_mass_matrix(robot, rng):
    for _ in range(5):
        q, v, _ = random_state(robot, rng)
        tau = rng.uniform(-10, 10, robot.nv)
        M = dynamics.mass_matrix(robot, q)
        h = dynamics.nonlinear_effects(robot, q, v)
        np.testing.assert_allclose(dynamics.forward_dynamics(robot, q, v, tau), np.linalg.solve(M, tau - h), atol=1e-8)


def test_coriolis_makes_mdot_minus_2c_skew(robot, rng):
    # Ṁ by central differences along v; Ṁ - 2C is skew-symmetric (passivity).
    q, v, _ = random_state(robot, rng)
    eps = 1e-6
    Mp = dynamics.mass_matrix(robot, dynamics.integrate(robot, q, eps * v))
    Mm = dynamics.mass_matrix(robot, dynamics.integrate(robot, q, -eps * v))
    Mdot = (Mp - Mm) / (2 * eps)
    S = Mdot - 2 * dynamics.coriolis_matrix(robot, q, v)
    np.testing.assert_allclose(S, -S.T, atol=1e-6)


def test_friction_and_wrench_enter_as_torques(ur5, rng):
    q, v, _ = random_state(ur5, rng)
    tau = rng.uniform(-5, 5, 6)
    fr = dynamics.JointFriction(viscous=[1, 2, 3, 4, 5, 6], coulomb=0.5)
    h = np.array([10.0, -5.0, 3.0, 0.1, 0.2, -0.3])
    w = dynamics.ExternalWrench("tool0", h)
    J = dynamics.frame_jacobian(ur5, q, "tool0")
    expected_tau = tau - (np.arange(1, 7) * v + 0.5 * np.sign(v)) + J.T @ h
    np.testing.assert_allclose(
        dynamics.forward_dynamics(ur5, q, v, tau, friction=fr, wrench=w),
        dynamics.forward_dynamics(ur5, q, v, expected_tau),
        atol=1e-10,
    )
    a = dynamics.forward_dynamics(ur5, q, v, tau, friction=fr, wrench=w)
    np.testing.assert_allclose(dynamics.inverse_dynamics(ur5, q, v, a, friction=fr, wrench=w), tau, atol=1e-8)


def test_wrench_jacobian_against_virtual_work(planar):
    # A force at the tip: τ = Jᵀ f equals the virtual work of f along a joint displacement.
    q = np.array([0.4, 0.9])
    f = np.array([3.0, -2.0, 0.0, 0.0, 0.0, 0.0])
    tau = dynamics.ExternalWrench("ee", f).joint_torque(planar, q)
    eps = 1e-7
    for i in range(2):
        dq = np.zeros(2)
        dq[i] = eps
        p1, _ = dynamics.frame_placement(planar, q + dq, "ee")
        p0, _ = dynamics.frame_placement(planar, q - dq, "ee")
        assert tau[i] == pytest.approx(f[:3] @ (p1 - p0) / (2 * eps), abs=1e-6)


def test_every_listed_robot_loads_with_positive_definite_mass_matrix(rng):
    from toolkit.robot import available_robots, load_robot

    names = available_robots()
    assert "planar_2dof" in names["bundled"] and {"ur5", "panda", "double_pendulum"} <= set(names["example-robot-data"])
    for name in names["bundled"] + names["example-robot-data"]:
        robot = load_robot(name)
        M = dynamics.mass_matrix(robot, robot.random_configuration(rng))
        assert np.linalg.eigvalsh(M).min() > 0, name
        if robot.end_effector is not None:
            robot.frame_id()  # exists
