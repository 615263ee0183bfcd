"""What makes the first solve on a new robot quick: Pinocchio's analytic derivatives through
the bridge (checked against finite differences and CasADi's AD), the Jacobian compiled from
them, and the RTI's C split into translation units that compile a shared part once."""

from __future__ import annotations

import re

import casadi as ca
import numpy as np
import pytest

from mpc import codegen
from mpc.codegen import generated_units, jacobian_like
from mpc.codegen import units as codegen_units
from mpc.formulation.model import robot_model
from mpc.transcription.hessian import state_jacobian
from toolkit import dynamics

ROBOTS = ["planar", "ur5", "panda"]


@pytest.fixture(scope="module")
def panda():
    from toolkit.robot import load_robot

    return load_robot("panda")


@pytest.fixture(scope="module")
def arm_model(planar):
    return robot_model(planar)


def _central(fun, z, eps=1e-6):
    return np.column_stack([(fun(z + eps * e) - fun(z - eps * e)) / (2 * eps) for e in np.eye(z.size)])


def _state(robot, rng):
    n = robot.nv
    return rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), rng.uniform(-5, 5, n)


@pytest.mark.parametrize("algorithm", ["aba", "rnea"])
@pytest.mark.parametrize("robot_name", ROBOTS)
def test_analytic_derivatives_match_finite_differences_and_casadi_ad(robot_name, algorithm, request, rng):
    """ABA's (q, v, τ) -> a and RNEA's (q, v, a) -> τ: value and the three derivatives against
    central differences of Pinocchio's numbers, CasADi's AD of the bridge's function, and
    the numeric Pinocchio call; the last derivative is M⁻¹ (ABA) or M (RNEA), both triangles."""
    robot = request.getfixturevalue(robot_name)
    n = robot.nv
    value, derivatives = {"aba": (dynamics.forward_dynamics, dynamics.forward_dynamics_derivatives),
                          "rnea": (dynamics.inverse_dynamics, dynamics.inverse_dynamics_derivatives)}[algorithm]
    q, v, w = _state(robot, rng)
    z = np.concatenate([q, v, w])
    numeric = lambda z: value(robot, z[:n], z[n:2 * n], z[2 * n:])
    out, d_dq, d_dv, d_dw = (np.array(o) for o in derivatives(robot)(q, v, w))
    J = np.hstack([d_dq, d_dv, d_dw])
    np.testing.assert_allclose(out.ravel(), numeric(z), atol=1e-9)
    np.testing.assert_allclose(J, _central(numeric, z), rtol=1e-5, atol=1e-5)
    qs, vs, ws = ca.SX.sym("q", n), ca.SX.sym("v", n), ca.SX.sym("w", n)
    ad = ca.Function("ad", [qs, vs, ws], [ca.jacobian(value(robot)(qs, vs, ws), ca.vertcat(qs, vs, ws))])
    np.testing.assert_allclose(J, np.array(ad(q, v, w)), rtol=1e-9, atol=1e-9)
    M = dynamics.mass_matrix(robot, q)
    np.testing.assert_allclose(d_dw, np.linalg.inv(M) if algorithm == "aba" else M, rtol=1e-9, atol=1e-10)
    for sym, num in zip((out.ravel(), d_dq, d_dv, d_dw), derivatives(robot, q, v, w)):
        np.testing.assert_allclose(sym, num, rtol=1e-9, atol=1e-9)


def test_the_analytic_graph_is_smaller_than_the_ad_one(panda):
    analytic = dynamics.forward_dynamics_derivatives(panda)
    n = panda.nv
    q, v, t = ca.SX.sym("q", n), ca.SX.sym("v", n), ca.SX.sym("t", n)
    ad = ca.jacobian(dynamics.forward_dynamics(panda)(q, v, t), ca.vertcat(q, v, t))
    assert analytic.n_instructions() < 0.5 * ca.Function("ad", [q, v, t], [ad]).n_instructions()


@pytest.mark.parametrize("robot_name", ["ur5", "panda"])
def test_state_jacobian_is_the_jacobian_of_f(robot_name, request, rng):
    model = robot_model(request.getfixturevalue(robot_name))
    f, n = model.f, model.nq
    jac = jacobian_like(f, state_jacobian(model))
    ref = f.jacobian()
    assert jac.name() == ref.name() == f"jac_{f.name()}" and jac.name_out() == ref.name_out()
    for _ in range(3):
        x, u = rng.uniform(-1, 1, 2 * n), rng.uniform(-5, 5, n)
        for a, b in zip(jac(x, u, 0), ref(x, u, 0)):
            np.testing.assert_allclose(np.array(a), np.array(b), rtol=1e-9, atol=1e-9)
    # and its C is smaller (UR5: 0.55 of the AD one, panda: 0.3)
    assert len(codegen_units.generate_c("a", [jac])) < 0.6 * len(codegen_units.generate_c("b", [ref]))


def test_a_model_without_derivatives_has_no_state_jacobian(arm_model):
    from dataclasses import replace

    assert state_jacobian(replace(arm_model, acceleration_derivatives=None)) is None
    assert state_jacobian(arm_model) is not None


def _static_bodies(unit: str, name: str) -> int:
    """How many full (not forwarded) static copies of ``name`` the unit holds."""
    return len(re.findall(rf"/\* {re.escape(name)}:\([^\n]*\*/\nstatic int casadi_f\d+\([^)]*\) {{\n  casadi_real",
                          unit))


@pytest.mark.slow
def test_rti_units_compile_each_shared_part_once_and_match_one_unit(tmp_path, monkeypatch, ur5):
    from mpc.presets.problems import joint_space_mpc_problem
    from mpc.rti.functions import rti_functions

    monkeypatch.setenv("PINMPC_CACHE_DIR", str(tmp_path))
    pb = joint_space_mpc_problem(ur5)  # N = 20: the condensing runs in NumPy, not in the C
    funs = rti_functions(pb, "gauss-newton")
    units = generated_units("rti_test", funs)
    assert len(units) == 2
    shared = [c.name() for c in codegen_units.large_callees(funs)]
    assert "aba_derivatives" in shared and "G" in shared
    for name in shared:  # compiled in one unit, called from the other by its exported name
        assert sum(_static_bodies(u, name) for u in units) == 1, name
    assert sum(u.count("compiled in another unit") for u in units) >= 1
    split, _ = codegen.load_compiled(units, "rti_test", lambda p: {f.name(): ca.external(f.name(), p) for f in funs})
    whole, _ = codegen.load_compiled([codegen_units.generate_c("rti_one", funs)], "rti_one",
                                     lambda p: {f.name(): ca.external(f.name(), p) for f in funs})
    rng = np.random.default_rng(1)
    for name in ("rti_stages", "rti_predict", "rti_rollout"):
        fun = funs[[f.name() for f in funs].index(name)]
        args = [rng.uniform(0.1, 0.5, fun.nnz_in(i)) for i in range(fun.n_in())]  # weights > 0 in p
        for a, b, c in zip(split[name].call(args), whole[name].call(args), fun.call(args)):
            assert np.array_equal(np.array(a), np.array(b))  # the same C, split: bit for bit
            if name != "rti_rollout":  # (random torques: the rollout diverges, rounding grows)
                np.testing.assert_allclose(np.array(a), np.array(c), rtol=1e-10, atol=1e-10)  # the VM's


def test_forwarding_leaves_an_unknown_layout_alone():
    source = "static int something_else(void) { return 0; }\n"
    assert codegen_units.forward_to_export(source, "aba_derivatives") == source
