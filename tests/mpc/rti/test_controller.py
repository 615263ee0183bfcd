"""Real-time iteration NMPC: agreement with the full NLP, warm start, QP failure
handling, the compiled-function cache, the QP protocol, closed loop and CLI.

The controllers share one compiled object per problem (module-scope fixtures, the user
cache); only the cache test compiles into a temporary ``PINMPC_CACHE_DIR``.
"""

import json
from dataclasses import dataclass

import casadi as ca
import numpy as np
import pytest

from mpc.control.closed_loop import run_closed_loop
from mpc.exceptions import ProblemError
from mpc.formulation.model import DynamicModel
from mpc.formulation.objectives import Objective
from mpc.nlp.nmpc import NMPC
from mpc.nlp.solver import OCPSolver
from mpc.presets import pgk6
from mpc.presets.problems import seed_mpc_problem, seed_problem
from mpc.presets.seed import mismatched_arm
from mpc.rti import (
    CONDENSED_OUTPUTS,
    NumpyCondenser,
    RTIController,
    condensing_function,
    stage_function,
)
from mpc.transcription.guesses import initial_guess
from mpc.transcription.multiple_shooting import MultipleShooting
from toolkit.plant import Plant
from toolkit.robot import load_robot

X_TEST = np.array([-4.0, -3.0, 1.0, 0.5])  # a state away from the target, inside the bounds


@pytest.fixture(scope="module")
def arm():
    return load_robot("planar_2dof")


@pytest.fixture(scope="module")
def problem(arm):
    return seed_mpc_problem(arm)  # N = 10, Δt = 0.1 s, LQR + Riccati terminal cost


@pytest.fixture(scope="module")
def rti(problem):
    return RTIController(problem)


@pytest.fixture(scope="module")
def nlp_solution(problem):
    """The full NLP from X_TEST, solved tightly by IPOPT (on CasADi's VM: no compilation)."""
    plan = OCPSolver(problem, "ipopt", tol=1e-10, compile=False).solve(X_TEST)
    assert plan.success
    return plan


@pytest.fixture(scope="module")
def rti_loop(rti, arm, problem):
    return run_closed_loop(rti, Plant(arm, rti.dt), problem.x0, 10.0)


@pytest.mark.parametrize("qp", ["condensed", "sparse"])
def test_rti_iterated_to_convergence_is_the_full_nlp_solution(problem, rti, nlp_solution, qp):
    ctrl = rti if qp == "condensed" else RTIController(problem, qp="sparse")  # same compiled functions
    info = ctrl.iterate(X_TEST, max_iter=50, tol=1e-10)
    assert info["converged"], info
    X, U = ctrl.plan
    np.testing.assert_allclose(X, nlp_solution.x, atol=1e-6)
    np.testing.assert_allclose(U / problem.u_max, nlp_solution.u / problem.u_max, atol=1e-6)
    # One real-time iteration from the interpolation guess is not yet the solution.
    ctrl.iterate(X_TEST, max_iter=1)
    assert np.max(np.abs(ctrl.plan[1] - nlp_solution.u)) > 1.0
    ctrl.reset()


def test_exact_hessian_converges_to_the_same_point_in_fewer_sqp_iterations(problem, rti, nlp_solution):
    exact = RTIController(problem, hessian="exact", compile=False)  # the VM: no gcc run in the test
    info = exact.iterate(X_TEST, max_iter=50, tol=1e-10)
    gn = rti.iterate(X_TEST, max_iter=50, tol=1e-10)
    rti.reset()
    assert info["converged"] and gn["converged"]
    np.testing.assert_allclose(exact.plan[0], nlp_solution.x, atol=1e-6)
    assert info["iterations"] < gn["iterations"]  # Newton vs Gauss-Newton (residuals are not zero here)


def test_a_problem_with_its_own_dynamics_is_differentiated_by_ad(problem, nlp_solution):
    """ẋ = f(x, u) given as a CasADi Function (as a closed-chain robot brings): here the
    arm's ABA itself, so the RTI must reach the same NLP solution (VM, no compilation)."""
    m = problem.model
    own_model = DynamicModel(name="own", f=m.f, u_max=m.u_max, v_max=m.v_max)  # no RNEA derivatives given
    own = RTIController(problem.with_(model=own_model), compile=False)
    assert own.iterate(X_TEST, max_iter=50, tol=1e-10)["converged"]
    np.testing.assert_allclose(own.plan[0], nlp_solution.x, atol=1e-6)


@pytest.mark.parametrize("terminal", ["cost", "equality"])
def test_numpy_condensing_equals_generated_condensing(problem, terminal):
    """The NumPy condenser (large problems, e.g. UR5) against CasADi's condensing function,
    both evaluated on CasADi's VM at a perturbed iterate."""
    pb = problem.with_(terminal=terminal)
    w = MultipleShooting(pb).initial_guess("interpolation", pb.x0)
    w = w + 0.01 * np.random.default_rng(0).standard_normal(w.size)
    stages = stage_function(pb)
    p = pb.parameters()
    flat = [np.array(o, dtype=float).reshape(-1, order="F") for o in stages(w, p)]
    expected = condensing_function(pb)(*stages(w, p), w, p)
    condenser = NumpyCondenser(pb, flat, w, p)
    condenser()
    for name, got, ref in zip(CONDENSED_OUTPUTS, condenser.outputs, expected):
        ref = np.array(ref, dtype=float).reshape(-1, order="F")
        np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(ref).max(initial=0)),
                                   err_msg=name)


def test_closed_loop_reaches_target_and_matches_full_nlp_mpc(rti_loop, problem, arm):
    assert np.all(rti_loop.step_success) and not np.any(rti_loop.step_fallback)
    assert rti_loop.final_error < 1e-3
    assert np.all(np.abs(rti_loop.u) <= problem.u_max + 1e-9)
    assert rti_loop.feedback_time_s.shape == rti_loop.preparation_time_s.shape == (100,)
    assert np.all(rti_loop.feedback_time_s > 0) and np.all(rti_loop.preparation_time_s > 0)
    np.testing.assert_allclose(rti_loop.feedback_time_s + rti_loop.preparation_time_s,
                               rti_loop.step_solve_time_s, rtol=1e-9)
    nmpc = NMPC(problem, "ipopt", compile=False)
    ref = run_closed_loop(nmpc, Plant(arm, nmpc.dt), problem.x0, 10.0)
    assert ref.cost == pytest.approx(rti_loop.cost, rel=1e-3)  # the goal is 2 %: far inside it


def test_sparse_and_condensed_qp_give_the_same_controls(problem, rti, arm, rti_loop):
    sparse = RTIController(problem, qp="sparse")
    res = run_closed_loop(sparse, Plant(arm, sparse.dt), problem.x0, 2.0)
    np.testing.assert_allclose(res.u, rti_loop.u[: len(res.u)], atol=1e-5 * 1000)


def test_affine_feedback_gives_the_qp_solution(problem, arm):
    """The default feedback (the predicted solution's affine map on its active set) and
    proxqp's solve from the prediction apply the same torques, bounds active or not."""
    affine = RTIController(problem)
    proxqp = RTIController(problem, affine_feedback=False)
    assert affine.affine_feedback and not proxqp.affine_feedback
    res_a = run_closed_loop(affine, Plant(arm, affine.dt), problem.x0, 3.0)
    res_p = run_closed_loop(proxqp, Plant(arm, proxqp.dt), problem.x0, 3.0)
    statuses = [r.qp_status for r in affine.records[1:]]
    assert statuses.count("AFFINE_FEEDBACK") >= len(statuses) // 2
    assert "AFFINE_FEEDBACK" not in [r.qp_status for r in proxqp.records]
    assert np.any(np.abs(res_a.u[1:4]) >= problem.u_max - 1e-6)  # torque bounds active in these steps
    np.testing.assert_allclose(res_a.u, res_p.u, atol=1e-2)  # N m, of 1000 N m bounds


def _qp_iterations(ctrl, arm, problem, duration=3.0):
    res = run_closed_loop(ctrl, Plant(arm, ctrl.dt), problem.x0, duration)
    assert np.all(res.step_success)
    return res.step_iterations[1:]  # step 0 is the initial SQP solve


def test_warm_start_reduces_qp_iterations(problem, arm):
    """Without the prediction solve, so that each step is one QP from its initial guess."""
    warm = _qp_iterations(RTIController(problem, predictor=False), arm, problem)
    cold = _qp_iterations(RTIController(problem, warm_start=False, predictor=False), arm, problem)
    # While torque bounds are active (the first steps) the shifted multipliers save most
    # iterations; near the target no bound is active and both take one iteration.
    assert warm[:4].sum() < 0.7 * cold[:4].sum(), (warm, cold)
    assert warm.sum() < cold.sum(), (warm, cold)


def test_qp_failure_falls_back_to_shifted_previous_plan(problem, arm):
    ctrl = RTIController(problem)
    plant = Plant(arm, ctrl.dt)
    y = plant.reset(problem.x0)
    for _ in range(3):
        y = plant.make_step(ctrl.make_step(y))
    _, U_prepared = ctrl.plan  # the previous plan, shifted: what a fallback applies
    infeasible = y.copy()
    infeasible[2] = 2.0 * problem.v_max[0]  # no torque within 1000 N m brings x_1 back inside |v| <= v_max
    u = ctrl.make_step(infeasible)
    rec = ctrl.records[-1]
    assert not rec.success and rec.fallback
    assert "QP failed" in rec.status and "INFEASIBLE" in rec.status and "shifted previous plan" in rec.status
    np.testing.assert_allclose(u, np.clip(U_prepared[0], -problem.u_max, problem.u_max), rtol=1e-12)
    # The next (feasible) measurement is handled normally again.
    ctrl.make_step(plant.make_step(u))
    assert ctrl.records[-1].success and not ctrl.records[-1].fallback


def test_qp_iteration_limit_is_a_failure(problem, arm):
    ctrl = RTIController(problem, predictor=False)
    y = Plant(arm, ctrl.dt).reset(problem.x0)
    ctrl.make_step(y)
    ctrl.set_qp_options(max_iter=1)
    disturbed = y + np.array([0.0, 0.0, 0.5, -0.5])  # a kick: the warm start is far from the new QP's solution
    ctrl.make_step(disturbed)
    rec = ctrl.records[-1]
    assert not rec.success and rec.fallback and "MAX_ITER" in rec.status
    with pytest.raises(ProblemError, match="proxqp has no setting"):
        ctrl.set_qp_options(no_such_setting=1)


def test_compiled_functions_cache_is_keyed_by_model_and_problem(tmp_path, monkeypatch, arm):
    monkeypatch.setenv("PINMPC_CACHE_DIR", str(tmp_path))
    small = seed_mpc_problem(arm, horizon=0.3, sampling=0.1, integrator="euler")  # N = 3, Euler: quick to compile
    first = RTIController(small).codegen
    assert first["compiled"] and not first["cached"]
    assert sorted(p.name for p in tmp_path.glob("rti_*.so")) == [first["path"].rsplit("/", 1)[-1]]
    again = RTIController(small).codegen
    assert again["cached"] and again["path"] == first["path"]
    other_model = RTIController(seed_mpc_problem(mismatched_arm(robot=arm), horizon=0.3, sampling=0.1,
                                                 integrator="euler")).codegen
    other_problem = RTIController(small.with_(terminal_weight=2.0 * small.terminal_weight)).codegen
    for info in (other_model, other_problem):
        assert not info["cached"] and info["path"] != first["path"]
    assert len(list(tmp_path.glob("rti_*.so"))) == 3


@pytest.mark.parametrize("kwargs, match", [
    ({"qp": "banded"}, "unknown QP form"),
    ({"hessian": "bfgs"}, "unknown hessian"),
    ({"qp_eps_abs": 0.0}, "qp_eps_abs"),
])
def test_bad_options_are_named(problem, kwargs, match):
    with pytest.raises(ProblemError, match=match):
        RTIController(problem, **kwargs)


@dataclass(frozen=True)
class _Quartic(Objective):
    """l = ‖x − x_f‖⁴: not a sum of squares of residuals."""

    name = "quartic"

    def stage_cost(self, x, u, xf, nq):
        return ca.sumsqr(x - xf) ** 2


def test_bad_problems_and_states_are_named(arm, rti):
    with pytest.raises(ProblemError, match="fixed prediction horizon"):
        RTIController(seed_problem("min-time", steps=10))
    with pytest.raises(ProblemError, match="least-squares objective"):
        RTIController(seed_mpc_problem(arm).with_(objective=_Quartic()))  # Gauss-Newton needs ‖r‖²
    with pytest.raises(ProblemError, match="measured state"):
        rti.make_step(np.array([0.0, np.nan, 0.0, 0.0]))
    with pytest.raises(ProblemError, match="measured state"):
        rti.make_step(np.zeros(3))


def test_cli_rti_writes_phase_times(tmp_path, rti):
    from pinmpc.cli import main

    out = tmp_path / "rti.json"
    assert main(["mpc", "rest-to-rest", "--solver", "rti", "--duration", "1", "--no-progress",
                 "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert len(data["feedback_time_s"]) == len(data["preparation_time_s"]) == len(data["step_solve_time_s"]) == 10
    assert data["settings"]["solver"] == "rti (condensed)"
    assert main(["mpc", "rest-to-rest", "--solver", "rti", "--robot", "ur5", "--mismatch"]) == 2
    with pytest.raises(SystemExit) as exc:  # argparse refuses it: one line, exit 2
        main(["mpc", "rest-to-rest", "--solver", "rti", "--sampling", "0"])
    assert exc.value.code == 2



# ---------------------------------------------------------------------------------
# The QP protocol (mpc.rti.qp): both forms driven directly, as the controller does
# ---------------------------------------------------------------------------------
D0 = np.array([0.01, -0.02, 0.05, 0.0])  # a measured offset from the predicted x0 (rad, rad/s)


def _protocol_qp(cls, pb, funs, x=X_TEST):
    w = initial_guess(pb, "interpolation", x)
    w[: pb.nx] = x  # the iterate starts at the measurement (as RTIController.iterate)
    qp = cls(pb, funs, w, np.zeros(pb.nx * pb.steps), pb.parameters(), hessian="gauss-newton", regularization=0.0,
             warm_start=True, eps_abs=1e-10, max_iter=1000)
    qp.linearise()
    qp.load()
    assert qp.solve(False)  # at the predicted state
    return qp, w


@pytest.mark.parametrize("terminal, offset", [("cost", 0.0), ("equality", 1.0)])
def test_both_qp_forms_take_the_same_step_through_the_protocol(problem, terminal, offset):
    """From X_TEST (torque bounds active) with a terminal cost; nearer the target with a
    terminal equality (from X_TEST it cannot be met within the torque bounds)."""
    from mpc.rti import QP_FORMS, CondensedQP, SparseQP, compiled_rti_functions

    assert QP_FORMS[:2] == (CondensedQP.form, SparseQP.form)  # and "riccati" (tests/mpc/rti/test_riccati.py)
    pb = problem.with_(terminal=terminal)
    funs, _ = compiled_rti_functions(pb, compile=False)
    x = X_TEST + offset * (pb.xf - X_TEST) * 0.9
    steps = {}
    for cls in (CondensedQP, SparseQP):
        qp, w = _protocol_qp(cls, pb, funs, x)
        qp.embed(D0)
        assert qp.solve(True), qp.status
        qp.commit(D0, affine=False)
        np.testing.assert_allclose(w[: pb.nx], x + D0, atol=1e-9)  # Δx₀ = δ0
        steps[cls.form] = w
    np.testing.assert_allclose(steps["condensed"], steps["sparse"], atol=1e-7)


def test_affine_map_is_the_qp_solution_at_the_measured_offset(problem):
    from mpc.rti import CondensedQP, SparseQP, compiled_rti_functions

    funs, _ = compiled_rti_functions(problem, compile=False)
    qp, w = _protocol_qp(CondensedQP, problem, funs)
    assert qp.supports_affine and qp.prepare_affine(qp.results.z)
    assert np.any(np.abs(qp.results.z) > 1e-6)  # some bound active: the map is on a non-empty set
    u_affine = qp.affine_feedback(D0).copy()
    qp.embed(D0)
    assert qp.solve(True)
    np.testing.assert_allclose(u_affine, w[problem.nx: problem.nx + problem.nu] + qp.results.x[qp.u0_step],
                               atol=1e-8)
    sparse, _ = _protocol_qp(SparseQP, problem, funs)
    assert not sparse.supports_affine and not sparse.prepare_affine(sparse.results.z)


def test_auto_hessian_is_the_gauss_newton_hessian_for_the_rti(problem):
    assert RTIController(problem, hessian="auto", compile=False).hessian == "gauss-newton"

# ---------------------------------------------------------------------------------
# The 6-PGK parallel robot: reduced dynamics and a path constraint (stroke / speed / rod)
# ---------------------------------------------------------------------------------
# Slider speed bound (m/s) low enough to be active in the first half of the motion (the
# default 2 m/s of the URDF never is on this scenario); a terminal cost keeps the
# prediction feasible under it.
PGK6_SPEED = 0.3


@pytest.fixture(scope="module")
def pgk6_mpc():
    return pgk6.pgk6_mpc_problem(velocity_limit=PGK6_SPEED, terminal="cost", terminal_weight=100.0)  # N = 10, 0.05 s


@pytest.fixture(scope="module")
def pgk6_nlp(pgk6_mpc):
    """The full NLP from home, IPOPT (exact Hessian, the path constraint's curvature included)."""
    plan = OCPSolver(pgk6_mpc, "ipopt", tol=1e-10, compile=False, hessian="exact").solve(pgk6_mpc.x0)
    assert plan.success
    return plan


def _slider_speeds(problem, X):
    return np.array([np.array(problem.path_constraint.function(x)).ravel()[6:12] for x in X])


@pytest.mark.parametrize("qp", ["condensed", "sparse"])
@pytest.mark.slow
def test_rti_with_a_path_constraint_converges_to_the_full_nlp_solution(pgk6_mpc, pgk6_nlp, qp):
    ctrl = RTIController(pgk6_mpc, qp=qp, compile=False)  # the VM: the pgk6 C source takes minutes to compile
    assert ctrl._n_pc == 10 * 18  # 18 bounded components (strokes, speeds, rods) on nodes 1..N
    info = ctrl.iterate(pgk6_mpc.x0, max_iter=50, tol=1e-10)
    assert info["converged"], info
    X, U = ctrl.plan
    assert np.abs(_slider_speeds(pgk6_mpc, pgk6_nlp.x)).max() == pytest.approx(PGK6_SPEED, abs=1e-6)  # active
    np.testing.assert_allclose(X, pgk6_nlp.x, atol=1e-6)
    np.testing.assert_allclose(U / pgk6_mpc.u_max, pgk6_nlp.u / pgk6_mpc.u_max, atol=1e-6)
    if qp == "sparse":
        return
    # Without the path constraint the same RTI runs faster than the bound: the rows matter.
    free = RTIController(pgk6_mpc.with_(path_constraint=None), compile=False)
    assert free.iterate(pgk6_mpc.x0, max_iter=50, tol=1e-10)["converged"]
    assert np.abs(_slider_speeds(pgk6_mpc, free.plan[0])).max() > 1.5 * PGK6_SPEED


@pytest.fixture(scope="module")
def pgk6_loops(pgk6_mpc):
    """2 s closed loops of the condensed (affine feedback) and sparse RTI on the reduced dynamics."""
    from toolkit.pgk6.plant import ReducedPlant

    runs = {}
    for qp in ("condensed", "sparse"):
        ctrl = RTIController(pgk6_mpc, qp=qp)  # compiled: the RTI code calls the dynamics' own C
        runs[qp] = (ctrl, run_closed_loop(ctrl, ReducedPlant(pgk6_mpc.model.source, ctrl.dt), pgk6_mpc.x0, 2.0))
    return runs


@pytest.mark.slow
def test_rti_closed_loop_on_pgk6_respects_the_stroke_and_speed_limits(pgk6_mpc, pgk6_loops):
    pc = pgk6_mpc.path_constraint
    ctrl, res = pgk6_loops["condensed"]
    assert np.all(res.step_success) and not np.any(res.step_fallback)
    assert max(pc.violation(x) for x in res.x) < 1e-6  # every applied node (m, m/s)
    assert np.abs(_slider_speeds(pgk6_mpc, res.x)).max() > PGK6_SPEED - 1e-3  # the bound was active
    assert np.all(np.abs(res.u) <= pgk6_mpc.u_max + 1e-9)
    e0 = np.linalg.norm(pgk6_mpc.x0 - pgk6_mpc.xf)
    assert res.final_error < 0.05 * e0  # moved to the target (0.23 -> 4e-3 measured)
    # The affine feedback held with path rows active (the active-set check includes them).
    assert [r.qp_status for r in ctrl.records[1:12]].count("AFFINE_FEEDBACK") >= 6
    _, sparse = pgk6_loops["sparse"]
    np.testing.assert_allclose(sparse.u, res.u, atol=1e-3)  # N, of 60 N bounds


@pytest.mark.slow
def test_compiled_rti_calls_the_compiled_dynamics_and_matches_the_vm(pgk6_mpc):
    """Large custom dynamics: f and its Jacobian are one shared object (the NLP solver's), the
    RTI code links to it instead of inlining f into every RK4 stage's sensitivity."""
    compiled = RTIController(pgk6_mpc)
    cg = compiled.codegen
    assert cg["compiled"] and cg["dynamics"]["path"].endswith(".so")
    assert cg["source_bytes"] < 1_000_000  # inlined, the sensitivities alone were 7.5 MB
    vm = RTIController(pgk6_mpc, compile=False)
    for ctrl in (compiled, vm):
        assert ctrl.iterate(pgk6_mpc.x0, max_iter=50, tol=1e-10)["converged"]
    np.testing.assert_allclose(compiled.w, vm.w, atol=1e-9)
    again = RTIController(pgk6_mpc).codegen
    assert again["cached"] and again["path"] == cg["path"]


@pytest.mark.slow
def test_path_constraint_with_the_exact_hessian_is_refused(pgk6_mpc):
    with pytest.raises(ProblemError, match="path_constraint"):
        RTIController(pgk6_mpc, hessian="exact", compile=False)


@pytest.mark.slow
def test_numpy_condensing_with_path_rows_and_terminal_equality(pgk6_mpc, monkeypatch):
    """The NumPy condenser (large problems) with the path rows inserted and a terminal
    equality (speed bound 0.8 m/s: active, still feasible in 0.5 s) reaches the same
    point as the generated condensing."""
    import mpc.rti.condensing as rti_module  # where the threshold is read

    pb = pgk6_mpc.with_(terminal="equality",
                        path_constraint=pgk6.actuator_constraint(
                            pgk6_mpc.model.source, velocity_limit=0.8))
    monkeypatch.setattr(rti_module, "NUMPY_CONDENSING_OPS", 10**9)
    generated = RTIController(pb, compile=False)
    monkeypatch.setattr(rti_module, "NUMPY_CONDENSING_OPS", 0)
    numpy_ = RTIController(pb, compile=False)
    assert numpy_.numpy_condensing and not generated.numpy_condensing
    for ctrl in (generated, numpy_):
        assert ctrl.iterate(pb.x0, max_iter=50, tol=1e-10)["converged"]
    np.testing.assert_allclose(numpy_.w, generated.w, atol=1e-9)
    assert np.abs(_slider_speeds(pb, generated.plan[0])).max() == pytest.approx(0.8, abs=1e-6)
    np.testing.assert_allclose(generated.plan[0][-1], pb.xf, atol=1e-9)


@pytest.mark.parametrize("qp", ["condensed", "sparse", "riccati"])
def test_the_arm_goes_around_an_obstacle_on_its_path(ur5, qp):
    """UR5 turning its base by 1.5 rad, a ball where the tool passes half way: without the
    collision rows the tool goes through it; with them every state of the closed loop keeps
    the primitives at least the margin apart (by the distances on numbers, not the QP)."""
    import pinocchio as pin

    from mpc.presets.problems import joint_space_mpc_problem
    from mpc.world import Scene, Sphere, robot_collision_model
    from mpc.world.constraint import CollisionConstraint

    q0 = np.array([0.0, -1.2, 1.2, -1.57, -1.57, 0.0])
    qf, mid = q0.copy(), q0.copy()
    qf[0], mid[0] = 1.5, 0.75
    data = ur5.model.createData()
    pin.framesForwardKinematics(ur5.model, data, mid)
    scene = Scene((Sphere("ball", radius=0.08, position=data.oMf[ur5.model.getFrameId("tool0")].translation),))
    cc = CollisionConstraint(robot_collision_model(ur5), scene, self_collision=False, margin=0.01)
    x0, xf = np.r_[q0, np.zeros(6)], np.r_[qf, np.zeros(6)]
    closest = {}
    for name, collision in (("free", None), ("rows", cc)):
        pb = joint_space_mpc_problem(ur5, horizon=0.5, sampling=0.05, x0=x0, xf=xf, collision=collision)
        res = run_closed_loop(RTIController(pb, qp=qp, compile=False), Plant(ur5, pb.dt, substeps=20), x0,
                              duration=1.5)
        assert res.step_success.all()
        closest[name] = min(cc.distances(x[:6], scene.parameters()).min() for x in res.x)
        progress = np.abs(res.x[-1, 0] - q0[0])
        assert progress > 1.0  # well past the ball, on its way to qf
    assert closest["free"] < -0.05
    assert closest["rows"] >= 0.01 - 1e-3


def test_the_initial_sqp_damps_the_full_steps_that_cycle(ur5, monkeypatch):
    """UR5 reaching far in a 0.5 s horizon: full SQP steps swing a velocity between its bounds
    (±3.2 rad/s) from one linearisation to the next and never converge; the damped steps do."""
    import mpc.rti.controller as controller_module
    from mpc.presets.problems import reach_mpc_problem

    pb = reach_mpc_problem(ur5, [0.4, 0.2, 0.4])
    ctrl = RTIController(pb, compile=False)
    info = ctrl.iterate(pb.x0, 100, 1e-9)
    assert info["converged"] and not info["qp_failed"]
    x, _ = ctrl.plan
    assert np.all(np.abs(x[1:, 6:]) <= pb.v_max + 1e-6)  # the plan keeps its bounds
    monkeypatch.setattr(controller_module, "MIN_STEP_LENGTH", 1.0)  # no damping: the full steps
    cycling = ctrl.iterate(pb.x0, 100, 1e-9)
    assert not cycling["converged"] and cycling["step_norm"] > 1.0
