"""Multiple-shooting transcription and integrators on small hand-checkable cases (the solvers on
it: tests/mpc/nlp/test_solver.py)."""

import numpy as np
import pytest

from mpc.exceptions import ProblemError
from mpc.formulation.model import robot_model
from mpc.formulation.objectives import LQR, Tracking
from mpc.formulation.problem import OptimalControlProblem
from mpc.presets.problems import seed_problem
from mpc.transcription.guesses import nlp_layout
from mpc.transcription.multiple_shooting import MultipleShooting
from toolkit.exceptions import PinmpcError
from toolkit.integrators import euler_step, rk4_step


def test_euler_and_rk4_on_exponential():
    f = lambda x, u: -2.0 * x + u  # noqa: E731
    x, dt = np.array([1.0]), 0.1
    assert euler_step(f, x, 0.0, dt)[0] == pytest.approx(0.8)
    # RK4 on a linear ODE is the 4th-order Taylor polynomial of exp(-2 dt).
    z = -2.0 * dt
    assert rk4_step(f, x, 0.0, dt)[0] == pytest.approx(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24, rel=1e-14)
    # Convergence order: halving dt divides the RK4 error by ~16.
    def err(h, n):
        y = np.array([1.0])
        for _ in range(n):
            y = rk4_step(f, y, 0.0, h)
        return abs(y[0] - np.exp(-2.0))
    assert 15 < err(0.1, 10) / err(0.05, 20) < 18


def test_discrete_dynamics_substeps_match_manual_steps(planar):
    ms = MultipleShooting(seed_problem("tracking", steps=10, substeps=3))
    x = np.array([0.2, -0.4, 0.5, 0.1])
    u = np.array([100.0, -50.0])
    f = lambda xx, uu: np.array(ms.f(xx, uu)).ravel()  # noqa: E731
    manual = x
    for _ in range(3):
        manual = rk4_step(f, manual, u, 0.1 / 3)
    np.testing.assert_allclose(np.array(ms.F(x, u, 0.1)).ravel(), manual, atol=1e-12)


def test_layout_and_constraints_on_hand_computed_case(planar):
    pb = seed_problem("tracking", steps=2, integrator="euler", horizon=1.0)
    ms = MultipleShooting(pb)
    assert ms.layout.n_w == 4 * 3 + 2 * 2
    X = np.arange(12, dtype=float).reshape(3, 4) / 10
    U = np.array([[0.1, -0.2], [0.3, 0.0]])
    w = ms.layout.pack(X, U, None)
    X2, U2, _ = ms.layout.unpack(w)
    np.testing.assert_array_equal(X, X2)
    np.testing.assert_array_equal(U, U2)
    p = ms.parameters(pb.x0, pb.xf, 1.0)
    g = np.array(ms.defects_fn(w, p)).ravel()
    f = lambda x, u: np.array(ms.f(x, u)).ravel()  # noqa: E731
    np.testing.assert_allclose(g[:4], X[0] - pb.x0)
    np.testing.assert_allclose(g[4:8], X[1] - (X[0] + 0.5 * f(X[0], 1000 * U[0])), atol=1e-12)
    np.testing.assert_allclose(g[8:12], X[2] - (X[1] + 0.5 * f(X[1], 1000 * U[1])), atol=1e-12)
    np.testing.assert_allclose(g[12:], X[2] - pb.xf)
    # Tracking cost: sum_k dt * ||q_k - q_f||^2 over k < N.
    J = float(ms.cost_fn(w, p))
    assert J == pytest.approx(0.5 * sum(np.sum((X[k, :2] - pb.xf[:2]) ** 2) for k in range(2)))
    # Bounds: |v| <= 3π/2 on nodes 1..N (node 0 is the given start), |ũ| <= 1.
    assert ms.ubw[6 + 2] == pytest.approx(1.5 * np.pi) and ms.ubw[4] == 1.0 and np.isinf(ms.ubw[2])


@pytest.mark.parametrize(
    "kwargs, needle",
    [
        (dict(steps=0), "steps must be an integer >= 1"),
        (dict(integrator="midpoint"), "unknown integrator 'midpoint'"),
        (dict(x0=[np.nan, 0, 0, 0]), "x0 contains NaN"),
        (dict(x0=[0, 0, 0]), r"x0 must have shape \(4,\)"),
        (dict(v_max=1.0, x0=[0, 0, 2.0, 0]), "x0 violates the velocity bound"),
        (dict(u_max=-1.0), "u_max must be positive"),
        (dict(q_min=[1, 1], q_max=[0, 0]), "below q_min|q_min must be below"),
        (dict(horizon=-1.0), "horizon must be a positive"),
    ],
)
def test_bad_problems_raise(planar, kwargs, needle):
    limits = {k: kwargs.pop(k) for k in list(kwargs) if k in ("u_max", "v_max", "q_min", "q_max")}
    base = dict(x0=[-5, -4, 0, 0], xf=[np.pi / 2, 0, 0, 0], objective=Tracking())
    base.update(kwargs)
    with pytest.raises(PinmpcError, match=needle):
        OptimalControlProblem(model=robot_model(planar, **{"u_max": 1000.0, **limits}), **base)


def test_unknown_objective_and_free_time_rules(planar):
    with pytest.raises(ProblemError, match="unknown objective 'fastest'"):
        seed_problem("fastest")
    with pytest.raises(ProblemError, match="optimises the horizon"):
        seed_problem("min-time", horizon=2.0)
    with pytest.raises(ProblemError, match="LQR needs Q of shape"):
        MultipleShooting(seed_problem(LQR(Q=np.eye(3)), steps=5, horizon=1.0))


def test_the_stagewise_time_layout_round_trips_and_holds_t_on_every_node():
    from mpc.transcription.layout import StagewiseTimeLayout

    pb = seed_problem("min-time", steps=3)
    lay = StagewiseTimeLayout(nlp_layout(pb))
    w = np.arange(nlp_layout(pb).n_w, dtype=float) + 1.0  # T = the last entry
    wt = lay.from_standard(w)
    assert wt.size == nlp_layout(pb).n_w + pb.steps
    np.testing.assert_array_equal(lay.to_standard(wt), w)
    blocks = wt[: 3 * (4 + 1 + 2)].reshape(3, 7)  # [x_k, T_k, ũ_k] per stage
    np.testing.assert_array_equal(blocks[:, 4], w[-1])
    np.testing.assert_array_equal(blocks[:, :4], w[:18].reshape(3, 6)[:, :4])
    lam = lay.multipliers_from_standard(w)
    assert lam[blocks.shape[1] * 3 + 4] == w[-1] and lay.to_standard(lam, multipliers=True)[-1] == w[-1]


def test_the_stagewise_time_nlp_has_the_same_defects_and_cost_as_the_plain_one():
    pb = seed_problem("min-time", steps=4, integrator="rk4")
    plain, staged = MultipleShooting(pb), MultipleShooting(pb, stagewise_time=True)
    rng = np.random.default_rng(3)
    w = rng.uniform(-1, 1, nlp_layout(pb).n_w)
    w[-1] = 1.7
    p = plain.parameters(pb.x0, pb.xf)
    wt = staged.to_nlp(w)
    assert float(staged.cost_fn(wt, p)) == pytest.approx(float(plain.cost_fn(w, p)), rel=1e-12)
    g, gt = (np.array(ms.defects_fn(v, p)).ravel() for ms, v in ((plain, w), (staged, wt)))
    np.testing.assert_allclose(staged.constraint_multipliers_from_nlp(gt), g, atol=1e-12)
    assert np.all(np.delete(gt, staged._plan_rows) == 0.0)  # T_{k+1} - T_k on a consistent w̃
    wt[4 + 7] += 0.1  # T_1 off: its two rows see it
    assert np.count_nonzero(np.delete(np.array(staged.defects_fn(wt, p)).ravel(), staged._plan_rows)) == 2




# -- the configuration constraint (collision) --------------------------------------------
@pytest.fixture(scope="module")
def collision_problem():
    from mpc.presets.problems import joint_space_problem
    from mpc.world.constraint import CollisionConstraint
    from mpc.world.scene import Box, HalfSpace, Scene
    from toolkit.robot import load_robot

    robot = load_robot("panda")
    scene = Scene((HalfSpace("table", position=(0, 0, -0.05)), Box("box", size=(0.1, 0.1, 0.2), position=(0.5, 0.3, 0.3))))
    return joint_space_problem(robot, steps=3, collision=CollisionConstraint(robot, scene, margin=0.02))


@pytest.mark.parametrize("stagewise_time", [False, True])
def test_collision_rows_hold_the_distances_of_nodes_1_to_n_and_their_gradients(collision_problem, stagewise_time, rng):
    import casadi as ca

    from mpc.presets.problems import joint_space_problem

    pb = collision_problem
    if stagewise_time:  # FATROP's layout of a free horizon: T on every node, its rows between the stages'
        pb = joint_space_problem(pb.collision.model.robot, "min-time", steps=3, collision=pb.collision)
        assert pb.free_time
    ms = MultipleShooting(pb, stagewise_time=stagewise_time)
    c, nq, N = pb.collision, pb.nq, pb.steps
    assert ms.collision_rows.shape == (N, c.size)
    assert np.all(ms.lbg[ms.collision_rows] == c.margin) and np.all(ms.ubg[ms.collision_rows] == np.inf)
    others = np.setdiff1d(np.arange(ms.lbg.size), ms.collision_rows.reshape(-1))
    assert np.all(ms.lbg[others] == ms.ubg[others])  # everything else: equalities
    w = ms.initial_guess("interpolation", pb.x0, pb.xf)
    w = w + 0.05 * rng.standard_normal(w.size)
    p = ms.parameters(pb.x0)
    rows = ms.collision_rows.reshape(-1)
    g_rows = ms.nlp["g"][rows.tolist()]
    g_fn = ca.Function("g", [ms.nlp["x"], ms.nlp["p"]], [ms.nlp["g"]])
    c_fn = ca.Function("c", [ms.nlp["x"], ms.nlp["p"]], [g_rows])
    J_fn = ca.Function("J", [ms.nlp["x"], ms.nlp["p"]], [ca.jacobian(g_rows, ms.nlp["x"])])
    wn = ms.to_nlp(w)
    g = np.asarray(g_fn(wn, p)).reshape(-1)
    J = np.asarray(J_fn(wn, p))
    X = ms.layout.unpack(w)[0]
    S = pb.scene_parameters()
    for k in range(1, N + 1):
        assert np.allclose(g[ms.collision_rows[k - 1]], c.distances(X[k, :nq], S[k]), atol=1e-12)
    h = 1e-6
    for i in rng.choice(wn.size, 16, replace=False):
        e = np.zeros(wn.size)
        e[i] = h
        fd = (np.asarray(c_fn(wn + e, p)).reshape(-1) - np.asarray(c_fn(wn - e, p)).reshape(-1)) / (2 * h)
        assert np.max(np.abs(J[:, i] - fd)) < 1e-6


def test_a_start_closer_than_the_margin_bounds_its_pairs_by_their_distance_at_the_start(collision_problem):
    from mpc.world.constraint import CollisionConstraint

    c = collision_problem.collision
    pb = collision_problem.with_(collision=CollisionConstraint(c.model, c.scene, margin=0.3))
    ms = MultipleShooting(pb)
    S = pb.scene_parameters()
    d0 = pb.collision.distances(pb.x0[:pb.nq], S[0])
    assert pb.terminal == "equality"  # the fixed target's pairs keep at least their distance there too
    lower = np.minimum(np.minimum(pb.collision.margin, d0), pb.collision.distances(pb.xf[:pb.nq], S[-1]))
    lbg, ubg = ms.constraint_bounds(pb.x0, ms.parameters(pb.x0))
    assert np.array_equal(lbg[ms.collision_rows], np.broadcast_to(lower, ms.collision_rows.shape))
    assert np.any(d0 < pb.collision.margin) and np.any(d0 > pb.collision.margin)
    others = np.setdiff1d(np.arange(lbg.size), ms.collision_rows.reshape(-1))
    assert np.array_equal(lbg[others], ms.lbg[others]) and ubg is ms.ubg


def test_the_collision_rows_own_jacobian_and_curvature_equal_casadis_ad(collision_problem, rng):
    import casadi as ca

    pb = collision_problem
    x, u = ca.SX.sym("x", pb.nx), ca.SX.sym("u", pb.nu)  # a double integrator: quick to differentiate
    ms = MultipleShooting(pb, dynamics=ca.Function("f", [x, u], [ca.vertcat(x[pb.nq:], u)]))
    w, p, g = ms.nlp["x"], ms.nlp["p"], ms.nlp["g"]
    wn = ms.initial_guess("interpolation", pb.x0, pb.xf) + 0.05 * rng.standard_normal(w.shape[0])
    pn = ms.parameters(pb.x0)
    rows = ms.collision_rows.reshape(-1).tolist()
    g_own, J_own = ms.constraint_jacobian()(wn, pn)
    np.testing.assert_allclose(np.asarray(g_own), np.asarray(ca.Function("g", [w, p], [g])(wn, pn)), atol=1e-12)
    J_ad = ca.Function("J", [w, p], [ca.jacobian(g[rows], w)])(wn, pn)
    J_own = np.asarray(ca.densify(J_own))
    np.testing.assert_allclose(J_own[rows], np.asarray(ca.densify(J_ad)), atol=1e-9)
    assert np.any(J_own[rows] != 0) and np.any(np.delete(J_own, rows, axis=0) != 0)
    lam_g = ca.MX.sym("lam_g", g.shape[0])
    H_ad = ca.Function("H", [w, p, lam_g], [ca.triu(ca.hessian(ca.dot(lam_g[rows], ca.vec(ms._collision)), w)[0])])
    ln = rng.standard_normal(g.shape[0])
    H_own = ms.gauss_newton_hessian()(wn, pn, 0.0, ln)  # σ = 0: the constraint's curvature alone
    np.testing.assert_allclose(np.asarray(ca.densify(H_own)), np.asarray(ca.densify(H_ad(wn, pn, ln))), atol=1e-9)
    assert np.any(np.asarray(ca.densify(H_own)) != 0)
    assert MultipleShooting(pb.with_(collision=None)).constraint_jacobian() is None
