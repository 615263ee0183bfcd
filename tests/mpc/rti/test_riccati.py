"""The RTI's Riccati QP form (HPIPM, mpc.rti.riccati): the same solutions as the other forms.

Iterated to convergence on a fixed state it reaches the full NLP's optimum (IPOPT), one
step through the QP protocol equals the sparse form's, its closed loops on the seed arm
and on UR5 end where the condensed form's do, and it recovers from a state jump with
HPIPM's soft constraints.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from mpc.control.closed_loop import run_closed_loop
from mpc.exceptions import ProblemError
from mpc.nlp.nmpc import NMPC
from mpc.nlp.solver import OCPSolver
from mpc.presets import pgk6
from mpc.presets.problems import joint_space_mpc_problem
from mpc.rti import QP_FORMS, RiccatiQP, RTIController, SparseQP, compiled_rti_functions
from mpc.rti.riccati import IPM_MAX_ITER
from mpc.transcription.guesses import initial_guess
from toolkit.plant import Plant
from toolkit.robot import load_robot



def _sibling(name: str):
    """A test module of this folder, loaded by its path (the suite imports test files by path)."""
    spec = importlib.util.spec_from_file_location(f"rti_tests_{name}", Path(__file__).with_name(f"{name}.py"))
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


base, recovery = _sibling("test_controller"), _sibling("test_recovery")
X_TEST, D0 = base.X_TEST, base.D0
# The seed arm's fixtures (N = 10, Δt = 0.1 s), shared with the other forms' tests.
arm, problem, nlp_solution = base.arm, base.problem, base.nlp_solution


@pytest.fixture(scope="module")
def riccati(problem):
    return RTIController(problem, qp="riccati")


@pytest.fixture(scope="module")
def nmpc(problem):
    return NMPC(problem)


def test_riccati_is_a_qp_form_of_the_controller(riccati):
    assert "riccati" in QP_FORMS and RiccatiQP.form == "riccati"
    assert riccati.qp_form == "riccati" and isinstance(riccati.qp, RiccatiQP)
    assert not riccati.affine_feedback  # an interior point has no active set to map


def test_the_default_qp_form_is_condensed_for_few_torque_unknowns_and_riccati_beyond(problem):
    from mpc.rti import resolve_qp_form
    from mpc.rti.controller import CONDENSED_MAX_CONTROLS

    assert RTIController(problem).qp_form == "condensed"  # the arm: N nu = 20
    assert resolve_qp_form("auto", 20, 7) == "riccati"  # panda: 140
    assert resolve_qp_form("auto", CONDENSED_MAX_CONTROLS, 1) == "condensed"
    assert resolve_qp_form("auto", CONDENSED_MAX_CONTROLS + 1, 1) == "riccati"
    assert resolve_qp_form("sparse", 20, 7) == "sparse"  # a named form is kept
    with pytest.raises(ProblemError, match="unknown QP form 'dense': choose one of condensed, sparse, riccati, auto"):
        RTIController(problem, qp="dense")


def test_riccati_rti_iterated_to_convergence_is_the_full_nlp_solution(problem, riccati, nlp_solution):
    info = riccati.iterate(X_TEST, max_iter=50, tol=1e-10)
    assert info["converged"], info
    X, U = riccati.plan
    np.testing.assert_allclose(X, nlp_solution.x, atol=1e-6)
    np.testing.assert_allclose(U / problem.u_max, nlp_solution.u / problem.u_max, atol=1e-6)
    assert np.abs(U).max() == pytest.approx(problem.u_max.max(), abs=1e-6)  # a torque bound is active
    riccati.iterate(X_TEST, max_iter=1)
    assert np.max(np.abs(riccati.plan[1] - nlp_solution.u)) > 1.0  # one iteration is not yet the solution
    riccati.reset()


def test_exact_hessian_multipliers_reach_the_same_point(problem, nlp_solution):
    """The exact Hessian needs the dynamics multipliers: HPIPM's π with proxqp's sign."""
    exact = RTIController(problem, qp="riccati", hessian="exact", compile=False)
    info = exact.iterate(X_TEST, max_iter=50, tol=1e-10)
    assert info["converged"], info
    np.testing.assert_allclose(exact.plan[0], nlp_solution.x, atol=1e-6)
    assert info["iterations"] < 13  # Gauss-Newton takes 13 here: Newton's multipliers are right


@pytest.mark.parametrize("terminal, offset", [("cost", 0.0), ("equality", 1.0)])
def test_riccati_takes_the_sparse_qps_step_through_the_protocol(problem, terminal, offset):
    """One QP step from X_TEST (torque bounds active) with a terminal cost, and nearer the
    target with a terminal equality (HPIPM's general rows on the last stage)."""
    pb = problem.with_(terminal=terminal)
    funs, _ = compiled_rti_functions(pb, compile=False)
    x = X_TEST + offset * (pb.xf - X_TEST) * 0.9
    steps, multipliers = {}, {}
    for cls in (SparseQP, RiccatiQP):
        w = initial_guess(pb, "interpolation", x)
        w[: pb.nx] = x
        qp = cls(pb, funs, w, np.zeros(pb.nx * pb.steps), pb.parameters(), hessian="gauss-newton",
                 regularization=0.0, warm_start=True, eps_abs=1e-10, max_iter=1000)
        qp.linearise()
        qp.load()
        assert qp.solve(False), qp.status
        qp.embed(D0)
        assert qp.solve(True), qp.status
        multipliers[cls.form] = qp.results.y[pb.nx: pb.nx * (pb.steps + 1)] if cls is SparseQP else qp.results.y
        qp.commit(D0, affine=False)
        np.testing.assert_allclose(w[: pb.nx], x + D0, atol=1e-9)  # Δx₀ = δ0
        steps[cls.form] = w
    np.testing.assert_allclose(steps["riccati"], steps["sparse"], atol=1e-7)
    np.testing.assert_allclose(multipliers["riccati"], multipliers["sparse"], atol=1e-5)
    if terminal == "equality":
        np.testing.assert_allclose(steps["riccati"][-pb.nx:], pb.xf, atol=1e-8)


@pytest.fixture(scope="module")
def arm_loops(problem, arm, riccati):
    condensed = RTIController(problem)
    return {name: run_closed_loop(c, Plant(arm, c.dt), problem.x0, 10.0)
            for name, c in (("condensed", condensed), ("riccati", riccati))}


def test_closed_loop_on_the_arm_matches_the_condensed_form(arm_loops, problem, riccati):
    ref, res = arm_loops["condensed"], arm_loops["riccati"]
    assert res.step_success.all() and not res.step_fallback.any()
    assert ref.final_error < 1e-3
    assert res.final_error == pytest.approx(ref.final_error, rel=1e-3)
    assert res.cost == pytest.approx(ref.cost, rel=1e-6)
    np.testing.assert_allclose(res.u, ref.u, atol=1e-3)  # N m, of 1000 N m bounds active at the start
    assert np.any(np.abs(res.u[:3]) >= problem.u_max - 1e-6)
    assert all(r.qp_status == "HPIPM_SUCCESS" for r in riccati.records[1:])


def test_hot_start_from_the_prediction_saves_iterations(problem, arm):
    def iterations(**kwargs):
        ctrl = RTIController(problem, qp="riccati", **kwargs)
        res = run_closed_loop(ctrl, Plant(arm, ctrl.dt), problem.x0, 3.0)
        assert res.step_success.all()
        return res.step_iterations[1:]

    warm, cold = iterations(), iterations(warm_start=False)
    assert warm.sum() < 0.7 * cold.sum(), (warm, cold)


@pytest.mark.slow
def test_closed_loop_on_ur5_matches_the_condensed_form():
    ur5 = load_robot("ur5")
    pb = joint_space_mpc_problem(ur5)  # N = 20, 0.05 s, the URDF's limits
    runs = {}
    for form in ("condensed", "riccati"):
        ctrl = RTIController(pb, qp=form)
        runs[form] = run_closed_loop(ctrl, Plant(ur5, ctrl.dt), pb.x0, 3.0)
    ref, res = runs["condensed"], runs["riccati"]
    assert res.step_success.all() and not res.step_fallback.any()
    assert res.final_error == pytest.approx(ref.final_error, rel=1e-3, abs=1e-6)
    np.testing.assert_allclose(res.u, ref.u, atol=1e-3 * np.abs(ref.u).max())


@pytest.mark.slow
def test_rti_with_a_path_constraint_converges_to_the_full_nlp_solution():
    pb = pgk6.pgk6_mpc_problem(velocity_limit=0.3, terminal="cost", terminal_weight=100.0)
    nlp = OCPSolver(pb, "ipopt", tol=1e-10, compile=False, hessian="exact").solve(pb.x0)
    assert nlp.success
    ctrl = RTIController(pb, qp="riccati", compile=False)  # the path rows are HPIPM's general rows
    assert ctrl.iterate(pb.x0, max_iter=50, tol=1e-10)["converged"]
    X, U = ctrl.plan
    speeds = np.array([np.array(pb.path_constraint.function(x)).ravel()[6:12] for x in nlp.x])
    assert np.abs(speeds).max() == pytest.approx(0.3, abs=1e-6)  # the bound is active
    np.testing.assert_allclose(X, nlp.x, atol=1e-6)
    np.testing.assert_allclose(U / pb.u_max, nlp.u / pb.u_max, atol=1e-6)


# -- recovery: HPIPM's slacks (the recovery tests of the condensed form, on this one) ------
@pytest.mark.parametrize("name", list(recovery.JUMPS))
def test_riccati_rti_recovers_from_a_state_jump_like_the_nmpc(name, arm, problem, riccati, nmpc):
    recovery.test_rti_recovers_from_a_state_jump_like_the_nmpc(name, arm, problem, riccati, nmpc)
    assert "HPIPM_" in riccati.records[recovery.JUMP_STEP].status  # the failed QP's status is HPIPM's


def test_soft_qp_is_the_hard_qp_when_that_is_feasible(problem, arm):
    recovery.test_soft_qp_is_the_hard_qp_when_that_is_feasible(problem, arm, "riccati")


def test_state_outside_the_feasible_set_brakes_with_the_soft_qp(arm, problem, riccati):
    recovery.test_state_outside_the_feasible_set_brakes_with_the_soft_qp(arm, problem, riccati)


# -- options -----------------------------------------------------------------------------
def test_hpipm_options_through_the_controller(problem, arm):
    ctrl = RTIController(problem, qp="riccati", qp_max_iter=1000, predictor=False)
    assert ctrl.qp._ipm.options["iter_max"] == IPM_MAX_ITER  # capped
    y = Plant(arm, ctrl.dt).reset(problem.x0)
    ctrl.make_step(y)
    ctrl.set_qp_options(mode="robust", max_iter=1)  # the mode's preset, then the limit on top
    assert ctrl.qp._ipm.mode == "robust"
    ctrl.make_step(y + np.array([0.0, 0.0, 0.5, -0.5]))
    rec = ctrl.records[-1]
    assert not rec.success and rec.fallback and "HPIPM_MAX_ITER" in rec.status
    with pytest.raises(ProblemError, match="HPIPM has no setting 'eps_rel'"):
        ctrl.set_qp_options(eps_rel=1e-6)
    with pytest.raises(ProblemError, match="unknown HPIPM mode 'fast'"):
        ctrl.set_qp_options(mode="fast")
