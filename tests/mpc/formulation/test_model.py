"""mpc.formulation.model: the dynamic model a problem is posed on (f, limits, derivatives, replay)."""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest

from mpc.exceptions import ProblemError
from mpc.formulation.model import DynamicModel, robot_model
from toolkit import dynamics
from toolkit.plant import replay_on_robot


@pytest.fixture(scope="module")
def arm_model(planar):
    return robot_model(planar, u_max=1000.0, v_max=3.0)


def test_dimensions_and_limits(arm_model, ur5):
    assert (arm_model.nx, arm_model.nu, arm_model.nq) == (4, 2, 2)
    np.testing.assert_array_equal(arm_model.u_max, [1000.0, 1000.0])
    lo, hi = arm_model.state_bounds()
    np.testing.assert_array_equal(hi, [np.inf, np.inf, 3.0, 3.0])
    m = robot_model(ur5)  # u_max defaults to the URDF's effort limits
    np.testing.assert_array_equal(m.u_max, np.asarray(ur5.model.effortLimit))
    assert m.robot is ur5 and arm_model.with_limits(v_max=None).v_max is None


@pytest.mark.parametrize("change, needle", [
    (dict(u_max=-1.0), "u_max must be positive"),
    (dict(u_max=np.nan), "u_max must not contain NaN"),
    (dict(u_max=[1.0, 2.0, 3.0]), r"u_max must be a scalar or have shape \(2,\)"),
    (dict(v_max=0.0), "v_max must be positive"),
    (dict(q_min=[1.0, 1.0], q_max=[0.0, 0.0]), "q_min must be below q_max"),
    (dict(q_min="low"), "q_min must be a number"),
])
def test_bad_limits_are_refused_by_name(arm_model, change, needle):
    with pytest.raises(ProblemError, match=needle):
        dataclasses.replace(arm_model, **change)


def test_bad_f_is_refused(arm_model):
    x = ca.SX.sym("x", 3)
    with pytest.raises(ProblemError, match="f must map x"):
        dataclasses.replace(arm_model, f=ca.Function("f", [x, ca.SX.sym("u", 1)], [x]))
    with pytest.raises(ProblemError, match="f must be a CasADi Function"):
        dataclasses.replace(arm_model, f=lambda x, u: x)
    with pytest.raises(ProblemError, match="unknown limit"):
        arm_model.with_limits(w_max=1.0)


def test_holding_control_is_gravity_for_a_robot(arm_model, planar, rng):
    for _ in range(5):
        q = rng.uniform(-np.pi, np.pi, 2)
        np.testing.assert_allclose(arm_model.holding_control(q), dynamics.gravity(planar, q), atol=1e-9)


def test_replay_on_f_equals_the_numeric_plant(arm_model, planar, rng):
    x0 = np.array([-5.0, -4.0, 0.5, -0.3])
    u = rng.uniform(-200.0, 200.0, (8, 2))
    ours = arm_model.replay(x0, u, 0.05, substeps=10)
    np.testing.assert_allclose(ours, replay_on_robot(planar, x0, u, 0.05, substeps=10), atol=1e-9)
    assert ours.shape == (9, 4) and arm_model.replay(x0, np.zeros((0, 2)), 0.1).shape == (1, 4)


def _finite_difference(f, z, eps=1e-6):
    return np.column_stack([(f(z + eps * e) - f(z - eps * e)) / (2 * eps) for e in np.eye(z.size)])


@pytest.mark.parametrize("robot_name", ["planar", "ur5"])
def test_acceleration_derivatives_match_finite_differences(robot_name, request, rng):
    """The RNEA-derivative identity of robot_model and the AD default of DynamicModel, both
    against central differences of Pinocchio's numeric ABA."""
    robot = request.getfixturevalue(robot_name)
    m = robot_model(robot)
    generic = DynamicModel(name="ad", f=m.f, u_max=m.u_max)  # no derivatives given: AD of f
    n = robot.nv
    for _ in range(3):
        q, v, tau = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), rng.uniform(-5, 5, n)
        aba = lambda z: dynamics.forward_dynamics(robot, z[:n], z[n:2 * n], z[2 * n:])  # noqa: E731
        J = _finite_difference(aba, np.concatenate([q, v, tau]))
        for model in (m, generic):
            a, dqv, du = (np.array(o) for o in model.derivatives()(q, v, tau))
            np.testing.assert_allclose(a.ravel(), aba(np.concatenate([q, v, tau])), atol=1e-9)
            np.testing.assert_allclose(dqv, J[:, :2 * n], rtol=1e-5, atol=1e-5)
            np.testing.assert_allclose(du, J[:, 2 * n:], rtol=1e-5, atol=1e-6)


def test_a_robot_with_nq_different_from_nv_is_refused_by_name(ur5_free_flyer):
    with pytest.raises(ProblemError, match="nq = 13 != nv = 12"):
        robot_model(ur5_free_flyer)


@pytest.mark.parametrize("field", ["x0", "xf"])
def test_a_state_beyond_anything_physical_is_refused_by_the_problem(planar, field):
    from mpc.formulation.model import MAX_STATE_MAGNITUDE
    from mpc.presets.problems import seed_problem

    with pytest.raises(ProblemError, match=rf"{field}\[0\] = 1e\+308 is beyond any physical state"):
        seed_problem("tracking", **{field: [1e308, 0.0, 0.0, 0.0]}, steps=5)
    seed_problem("tracking", **{field: [0.9 * MAX_STATE_MAGNITUDE, 0.0, 0.0, 0.0]}, steps=5)  # big, not absurd


def test_a_measurement_beyond_anything_physical_never_reaches_a_solver(planar):
    from mpc.nlp.nmpc import NMPC
    from mpc.nlp.solver import OCPSolver
    from mpc.presets.problems import seed_mpc_problem, seed_problem
    from mpc.rti import RTIController

    problem = seed_mpc_problem(planar)
    for controller in (NMPC(problem, compile=False), RTIController(problem, compile=False)):
        with pytest.raises(ProblemError, match=r"measured state y\[0\] = 1e\+300"):
            controller.make_step(np.array([1e300, 0.0, 0.0, 0.0]))
        assert not controller.records
    with pytest.raises(ProblemError, match="measured state must be a finite vector of length 4"):
        RTIController(problem, compile=False).make_step("abcd")
    solver = OCPSolver(seed_problem("tracking", steps=5), "ipopt", compile=False)
    with pytest.raises(ProblemError, match=r"x_init\[1\] = -1e\+200"):
        solver.solve(np.array([0.0, -1e200, 0.0, 0.0]))
    with pytest.raises(ProblemError, match=r"x_target\[0\]"):
        solver.solve(x_target=np.array([1e10, 0.0, 0.0, 0.0]))
