"""Plans carry their feedback, computed when asked: Riccati gains along the plan, the feedback replay, the
discretisation check."""

import dataclasses
import json

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from mpc.analysis import discretisation as disc
from mpc.analysis import feedback as fb
from mpc.exceptions import AnalysisUnavailableError
from mpc.formulation.objectives import LQR
from mpc.formulation.terminal import riccati_terminal_weight
from mpc.nlp.plan import Plan, WarmStart
from mpc.nlp.solver import OCPSolver
from mpc.presets.problems import joint_space_problem, seed_problem
from mpc.transcription.guesses import initial_guess, nlp_layout
from pinmpc.cli.solve_commands import replay_notes
from toolkit.integrators import discrete_dynamics


def _plan_like(pb, rng):
    """States along the interpolation guess and inputs inside the bounds: any point to linearise at."""
    X, Ut, _ = nlp_layout(pb).unpack(initial_guess(pb, "interpolation"))
    U = rng.uniform(-0.3, 0.3, Ut.shape) * pb.u_max
    return X + 0.05 * rng.standard_normal(X.shape), U


@pytest.mark.parametrize("objective, settings", [("tracking", dict(steps=12, integrator="rk4", substeps=3)),
                                                 ("min-time", dict(steps=10, integrator="euler", substeps=2))])
def test_jacobians_are_those_of_the_problems_own_discrete_dynamics(planar, rng, objective, settings):
    pb = seed_problem(objective, robot=planar, **settings)
    T = 1.7
    X, U = _plan_like(pb, rng)
    A, B = fb.linearised_dynamics(pb, X, U, T)
    F = discrete_dynamics(pb.model.f, pb.integrator, pb.substeps)
    dt = T / pb.steps

    def Fk(x, u):
        return np.array(F(x, u, dt)).ravel()

    for k in (0, pb.steps // 2, pb.steps - 1):
        hx, hu = 1e-6, 1e-3  # rad (rad/s) and N m: central differences, error O(h²)
        A_fd = np.column_stack([(Fk(X[k] + hx * e, U[k]) - Fk(X[k] - hx * e, U[k])) / (2 * hx) for e in np.eye(pb.nx)])
        B_fd = np.column_stack([(Fk(X[k], U[k] + hu * e) - Fk(X[k], U[k] - hu * e)) / (2 * hu) for e in np.eye(pb.nu)])
        np.testing.assert_allclose(A[k], A_fd, rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(B[k], B_fd, rtol=1e-6, atol=1e-10)


def _equilibrium_lqr(planar, terminal, steps):
    pb = seed_problem(LQR(Q=np.eye(4), R=np.eye(2) / 1000.0**2), robot=planar, horizon=0.05 * steps, steps=steps,
                      integrator="rk4", terminal=terminal, terminal_weight=1.0)
    if terminal == "cost":
        pb = pb.with_(terminal_weight=riccati_terminal_weight(pb))
    uf = pb.model.holding_control(pb.xf[:2])
    X, U = np.tile(pb.xf, (steps + 1, 1)), np.tile(uf, (steps, 1))
    A, B = fb.linearised_dynamics(pb, X, U, pb.horizon)
    dt = pb.dt
    P = solve_discrete_are(A[0], B[0], dt * np.eye(4), dt * np.eye(2) / 1000.0**2)
    K_dlqr = -np.linalg.solve(dt * np.eye(2) / 1000.0**2 + B[0].T @ P @ B[0], B[0].T @ P @ A[0])
    return pb, X, U, K_dlqr


def test_riccati_recursion_is_the_discrete_lqr_at_an_equilibrium(planar):
    # Terminal weight = the DARE's solution: the recursion is stationary, every K_k is the dlqr gain.
    pb, X, U, K_dlqr = _equilibrium_lqr(planar, "cost", 30)
    K = fb.feedback_gains(pb, X, U, pb.horizon)
    assert K.shape == (30, 2, 4)
    np.testing.assert_allclose(K, np.broadcast_to(K_dlqr, K.shape), rtol=1e-6, atol=1e-6 * np.abs(K_dlqr).max())
    # A terminal equality (large P) over a long horizon: K_0 has converged to the dlqr gain.
    pb, X, U, K_dlqr = _equilibrium_lqr(planar, "equality", 300)
    K = fb.feedback_gains(pb, X, U, pb.horizon)
    np.testing.assert_allclose(K[0], K_dlqr, rtol=1e-6, atol=1e-6 * np.abs(K_dlqr).max())
    assert not np.allclose(K[-1], K_dlqr, rtol=1e-2)  # ... and the last ones are the terminal's, not dlqr's


def test_riccati_recursion_minimises_the_quadratic_cost(rng):
    # Against the batch least-squares solution of the same time-varying LQR.
    N, nx, nu, dt = 5, 3, 2, 0.1
    A, B = rng.standard_normal((N, nx, nx)), rng.standard_normal((N, nx, nu))
    Q, R, P = np.diag([1.0, 2.0, 0.5]), np.diag([0.3, 0.7]), 10.0 * np.eye(nx)
    K, Ps = fb.riccati_gains(A, B, Q, R, P, dt)
    x0 = rng.standard_normal(nx)
    # x = S x0 + G u stacked; cost ½ x'Hx x + ½ u'Hu u.
    S, G = np.zeros(((N + 1) * nx, nx)), np.zeros(((N + 1) * nx, N * nu))
    S[:nx] = np.eye(nx)
    for k in range(N):
        S[(k + 1) * nx:(k + 2) * nx] = A[k] @ S[k * nx:(k + 1) * nx]
        G[(k + 1) * nx:(k + 2) * nx] = A[k] @ G[k * nx:(k + 1) * nx]
        G[(k + 1) * nx:(k + 2) * nx, k * nu:(k + 1) * nu] = B[k]
    Hx = np.zeros(((N + 1) * nx,) * 2)
    for k in range(N):
        Hx[k * nx:(k + 1) * nx, k * nx:(k + 1) * nx] = dt * Q
    Hx[N * nx:, N * nx:] = P
    Hu = np.kron(np.eye(N), dt * R)
    u_opt = -np.linalg.solve(G.T @ Hx @ G + Hu, G.T @ Hx @ S @ x0)
    x, u_fb = x0, []
    for k in range(N):
        u_fb.append(K[k] @ x)
        x = A[k] @ x + B[k] @ u_fb[-1]
    np.testing.assert_allclose(np.concatenate(u_fb), u_opt, rtol=1e-9, atol=1e-12)
    xs = S @ x0 + G @ u_opt
    assert x0 @ Ps[0] @ x0 == pytest.approx(xs @ Hx @ xs + u_opt @ Hu @ u_opt, rel=1e-9)  # P_0: the optimal cost


@pytest.fixture(scope="module")
def arm_plans(planar):
    """Rest-to-rest plans of the planar arm (seed 001's), solved once."""
    return {name: OCPSolver(pb, compile=False).solve() for name, pb in (
        ("tracking", seed_problem("tracking", robot=planar, steps=40, integrator="rk4", substeps=2)),
        ("euler", seed_problem("tracking", robot=planar, steps=50, integrator="euler")),
        ("min-time-energy", seed_problem("min-time-energy", robot=planar)),  # the seed's RK4 N=50, 1 substep
        ("lqr-euler", seed_problem("lqr", robot=planar, steps=50)),  # the seed's Euler, 1 substep
    )}


def test_arm_plan_with_its_feedback_reaches_the_target(arm_plans):
    plan = arm_plans["tracking"]
    assert plan.success
    assert plan.K.shape == (40, 2, 4) and np.all(np.isfinite(plan.K))
    assert plan.feedback_replay_terminal_error < 1e-3
    assert plan.feedback_replay_x.shape == plan.x.shape
    assert not plan.discretisation_too_coarse and plan.substeps_needed == 2


def test_feedback_replay_without_gains_is_the_open_loop_replay(planar, arm_plans):
    plan = arm_plans["tracking"]
    pb = seed_problem("tracking", robot=planar, steps=40, integrator="rk4", substeps=2)
    xr = fb.replay_with_feedback(pb.model, plan.x, plan.u, np.zeros_like(plan.K), plan.T / pb.steps, 50, x0=pb.x0)
    np.testing.assert_allclose(xr, plan.replay_x, atol=1e-9)


def test_the_replay_at_every_substep_passes_through_the_nodes_replay(planar, arm_plans):
    plan = arm_plans["tracking"]
    pb = seed_problem("tracking", robot=planar, steps=40, integrator="rk4", substeps=2)
    dt = plan.T / pb.steps
    nodes = fb.replay_with_feedback(pb.model, plan.x, plan.u, plan.K, dt, 5, x0=pb.x0)
    fine = fb.replay_with_feedback(pb.model, plan.x, plan.u, plan.K, dt, 5, x0=pb.x0, every_substep=True)
    assert fine.shape == (40 * 5 + 1, 4)
    np.testing.assert_allclose(fine[::5], nodes, atol=1e-12)


def test_feedback_is_clipped_to_the_input_bounds(planar, arm_plans):
    # Huge gains and a start far off the plan: the inputs saturate at ±u_max instead of blowing up.
    plan = arm_plans["tracking"]
    pb = seed_problem("tracking", robot=planar, steps=40)
    K = 1e9 * np.ones_like(plan.K)
    xr = fb.replay_with_feedback(pb.model, plan.x, plan.u, K, plan.T / pb.steps, 10, x0=plan.x[0] + 0.1)
    bang = pb.model.replay(plan.x[0] + 0.1, np.full_like(plan.u, 1000.0)[:1], plan.T / pb.steps, 10)
    np.testing.assert_allclose(xr[1], bang[1], atol=1e-9)  # first interval: u = +u_max on both joints


def test_unstable_open_loop_is_not_blamed_on_the_transcription(arm_plans):
    # The seed's min-time-energy plan: an 8.5 s motion through unstable poses. Its transcription is
    # fine, its controls alone miss the target by metres of radians, its feedback holds it.
    plan = arm_plans["min-time-energy"]
    assert plan.success
    assert plan.replay_terminal_error > 0.1
    assert plan.feedback_replay_terminal_error < 1e-3
    assert not plan.discretisation_too_coarse
    notes = replay_notes(plan)
    assert len(notes) == 1 and "open loop" in notes[0] and "too coarse" not in notes[0]


def test_euler_with_one_substep_is_flagged_and_the_estimate_holds(planar, arm_plans):
    plan = arm_plans["euler"]
    d = plan.discretisation
    assert plan.discretisation_too_coarse and d["error"] > d["tolerance"]
    s, s_rk4 = plan.substeps_needed, plan.rk4_substeps_needed
    assert s_rk4 is not None and s_rk4 <= 4
    notes = replay_notes(plan)
    assert notes and "too coarse" in notes[0] and f"--integrator rk4 --substeps {s_rk4}" in notes[0]
    # The estimate checked independently: unrolled integrators against 200 RK4 steps.
    pb = seed_problem("tracking", robot=planar, steps=50, integrator="euler")
    dt, X, U = plan.T / pb.steps, plan.x[:-1], plan.u

    def interval_error(integrator, substeps):
        F = discrete_dynamics(pb.model.f, integrator, substeps).map(pb.steps)
        fine = discrete_dynamics(pb.model.f, "rk4", 200).map(pb.steps)
        return float(np.max(np.abs(np.array(F(X.T, U.T, dt)) - np.array(fine(X.T, U.T, dt)))))

    assert interval_error("euler", 1) == pytest.approx(d["error"], rel=1e-6)
    assert interval_error("rk4", s_rk4) <= d["tolerance"]
    # Per interval only: Euler's estimate from error ∝ 1/s meets the tolerance, half of it does not.
    per_interval = disc.discretisation_check(pb, plan.x, plan.u, plan.T)
    s1 = per_interval.substeps_needed
    assert per_interval.too_coarse and s1 is not None and per_interval.verified_error <= per_interval.tolerance
    assert interval_error("euler", s1) <= per_interval.tolerance < interval_error("euler", max(1, s1 // 2))
    if s is not None:  # the closed-loop criterion asks for at least as many
        assert s >= s1


def test_linear_prediction_of_the_defects_effect_matches_the_feedback_replay(arm_plans):
    # First order in the defects: the predicted end of the feedback replay is its actual end,
    # as long as the feedback stays inside the bounds (the seed's LQR plan: torques well inside).
    plan = arm_plans["lqr-euler"]
    dx = plan.feedback_replay_x[:-1] - plan.x[:-1]
    assert np.all(np.abs(plan.u + np.einsum("kij,kj->ki", plan.K, dx)) < 1000.0)
    assert plan.feedback_replay_terminal_error > 1e-3 and plan.discretisation_too_coarse
    assert plan.discretisation["terminal_effect"] == pytest.approx(plan.feedback_replay_terminal_error, rel=0.2)


def test_a_feedback_miss_on_a_fine_transcription_is_not_blamed_on_it(arm_plans):
    plan = arm_plans["tracking"]
    assert replay_notes(plan) == []  # reaches x_f with feedback, open loop, and is fine
    missed = dataclasses.replace(plan)  # the analysis as it would be with a miss: given, not computed
    missed.analysis = dataclasses.replace(plan.analysis, feedback_replay_terminal_error=0.05, saturated_intervals=7)
    notes = replay_notes(missed)
    assert len(notes) == 1 and "0.05 from x_f" in notes[0] and "clipped at u_max on 7 of 40" in notes[0]
    assert "too coarse" not in notes[0] and "--substeps" not in notes[0]


def test_plan_json_carries_gains_and_both_replays(arm_plans):
    d = arm_plans["tracking"].to_dict()
    text = json.dumps(d)  # serialisable as it is
    back = json.loads(text)
    assert np.array(back["K"]).shape == (40, 2, 4)
    assert back["replay_terminal_error"] >= 0 and back["feedback_replay_terminal_error"] < 1e-3
    assert isinstance(back["feedback_saturated_intervals"], int)
    assert {"error", "tolerance", "terminal_effect", "too_coarse", "advice"} <= set(back["discretisation"])
    summary = arm_plans["tracking"].summary()
    assert "open-loop replay" in summary and "feedback" in summary and "discretisation error" in summary


def _counting(monkeypatch, module, name):
    """Patch module.name with a wrapper that counts its calls."""
    calls, original = [], getattr(module, name)

    def counted(*args, **kwargs):
        calls.append(1)
        return original(*args, **kwargs)

    monkeypatch.setattr(module, name, counted)
    return calls


def test_a_solve_analyses_nothing_and_the_plan_analyses_once_when_asked(planar, monkeypatch):
    pb = seed_problem("tracking", robot=planar, steps=10, integrator="rk4")
    checks = _counting(monkeypatch, fb, "check_plan")
    replays = _counting(monkeypatch, type(pb.model), "replay")
    plan = OCPSolver(pb, compile=False).solve()
    assert plan.success and checks == [] and replays == []
    assert "analysis" not in plan.__dict__ and "replay_x" not in plan.__dict__
    K = plan.K
    assert plan.K is K and K.shape == (10, 2, 4)  # read twice, computed once
    assert len(checks) == 1 and replays == []  # the feedback check does not need the open-loop replay
    plan.feedback_replay_terminal_error, plan.discretisation, plan.substeps_needed, plan.to_dict(), plan.summary()
    assert len(checks) == 1
    assert plan.replay_x is plan.replay_x and len(replays) == 1


def test_the_analysis_asked_is_the_one_the_solve_used_to_compute(planar):
    # The old eager path, called as OCPSolver.solve called it: the same numbers, bit for bit.
    pb = seed_problem("tracking", robot=planar, steps=40, integrator="rk4", substeps=2)
    ocp = OCPSolver(pb, compile=False)
    plan = ocp.solve()
    plant = dataclasses.replace(pb.model, f=ocp.dynamics)
    eager = fb.check_plan(pb, plan.x, plan.u, plan.T, x_init=pb.x0, x_target=pb.xf, plant=plant,
                          substeps=ocp.replay_substeps, dynamics=ocp.dynamics).plan_fields()
    xr = plant.replay(pb.x0, plan.u, plan.T / pb.steps, ocp.replay_substeps)
    np.testing.assert_array_equal(plan.replay_x, xr)
    assert plan.replay_terminal_error == pb.terminal_error(xr[-1], pb.xf)
    for name in ("K", "feedback_replay_x"):
        np.testing.assert_array_equal(getattr(plan, name), eager[name])
    for name in ("feedback_replay_terminal_error", "feedback_saturated_intervals", "discretisation_error",
                 "substeps_needed", "rk4_substeps_needed", "discretisation"):
        assert getattr(plan, name) == eager[name], name


def test_the_optimum_does_not_depend_on_asking_for_the_analysis(planar):
    pb = seed_problem("tracking", robot=planar, steps=30, integrator="rk4")
    ocp = OCPSolver(pb, compile=False)
    asked = ocp.solve()
    asked.to_dict()  # the whole analysis
    plain = ocp.solve()
    assert (plain.cost, plain.iterations, plain.status) == (asked.cost, asked.iterations, asked.status)
    np.testing.assert_array_equal(plain.w, asked.w)
    # ... and a warm start from a plan is the one from its vectors.
    a = ocp.solve(warm_start=asked)
    b = ocp.solve(warm_start=WarmStart(asked.w, asked.lam_w, asked.lam_g))
    assert (a.cost, a.iterations) == (b.cost, b.iterations)


def test_a_plan_without_its_problem_says_its_analysis_is_unavailable(arm_plans):
    solved = arm_plans["tracking"]
    by_hand = Plan(**{f.name: getattr(solved, f.name) for f in dataclasses.fields(Plan) if f.name != "_context"})
    assert not by_hand.analysis_available
    for name in ("K", "replay_x", "replay_terminal_error", "feedback_replay_x", "discretisation",
                 "discretisation_too_coarse", "substeps_needed"):
        with pytest.raises(AnalysisUnavailableError, match="does not hold the problem"):
            getattr(by_hand, name)
    d = json.loads(json.dumps(by_hand.to_dict()))
    assert d["K"] is None and d["replay_x"] is None and d["discretisation"] is None
    assert d["cost"] == solved.cost and d["iterations"] == solved.iterations
    assert "no analysis" in by_hand.summary()
    by_hand.analysis = solved.analysis  # an analysis given (e.g. read back) is the plan's
    np.testing.assert_array_equal(by_hand.K, solved.K)


def test_a_plan_that_is_not_finite_has_no_gains_and_a_nan_replay(arm_plans):
    broken = dataclasses.replace(arm_plans["tracking"], u=np.full_like(arm_plans["tracking"].u, np.nan))
    assert broken.K is None and broken.discretisation is None and broken.discretisation_too_coarse is None
    assert np.isnan(broken.feedback_replay_terminal_error) and np.isnan(broken.replay_terminal_error)
    assert replay_notes(broken) == []


@pytest.mark.slow
def test_panda_open_loop_diverges_while_its_feedback_holds():
    # Panda (7 DoF, fingers locked) rest to rest inside its joint and torque limits, RK4 with
    # 4 substeps: fine per interval, yet the controls alone end tens of units away from x_f.
    from toolkit.robot import load_robot

    panda = load_robot("panda")
    pb = joint_space_problem(panda, "tracking", substeps=4)
    lo, hi = panda.model.lowerPositionLimit, panda.model.upperPositionLimit
    n = panda.nq
    assert np.all((lo <= pb.x0[:n]) & (pb.x0[:n] <= hi) & (lo <= pb.xf[:n]) & (pb.xf[:n] <= hi))
    plan = OCPSolver(pb).solve()
    assert plan.success
    assert np.all(np.abs(plan.u) <= pb.u_max + 1e-6)
    assert plan.replay_terminal_error > 1.0
    assert plan.feedback_replay_terminal_error < 1e-3
    assert not plan.discretisation_too_coarse
    # With 1 substep the same check says how many are needed, and they meet the tolerance.
    coarse = disc.discretisation_check(pb.with_(substeps=1), plan.x, plan.u, plan.T)
    assert coarse.too_coarse and coarse.substeps_needed is not None and coarse.substeps_needed > 1
    assert coarse.verified_error <= coarse.tolerance
