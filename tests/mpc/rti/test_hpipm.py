"""HPIPM's OCP QP solver (mpc.rti.hpipm) against proxsuite's dense solution of the same QP.

Random OCP QPs with state and input boxes, general rows and x0 fixed by its bounds are
made feasible by construction (a trajectory strictly inside every bound); the same QP in
the stacked variables w = [x_0, u_0, …, x_N] goes to proxqp's dense solver.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import proxsuite
import pytest

from mpc.exceptions import SolverError
from mpc.rti.hpipm import MODES, OcpQpSolver
from toolkit.exceptions import DimensionError, ParameterError


@dataclass
class RandomOcpQp:
    """A random feasible OCP QP: data in HPIPM's fields and the layout of its boxes and rows."""

    nx: int
    nu: int
    N: int
    seed: int
    data: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self):
        nx, nu, N = self.nx, self.nu, self.N
        rng = np.random.default_rng(self.seed)
        self.idxbx = [list(range(nx))] + [sorted(rng.choice(nx, size=2, replace=False).tolist())
                                          for _ in range(N)]
        self.idxbu = [list(range(nu)) for _ in range(N)]
        self.ng = [0] + [2] * N
        A = np.eye(nx) + 0.1 * rng.standard_normal((N, nx, nx))
        B = rng.standard_normal((N, nx, nu))
        b = 0.1 * rng.standard_normal((N, nx))
        X, U = np.zeros((N + 1, nx)), rng.uniform(-0.5, 0.5, (N, nu))  # a feasible trajectory
        X[0] = rng.standard_normal(nx)
        for k in range(N):
            X[k + 1] = A[k] @ X[k] + B[k] @ U[k] + b[k]
        H = []
        for k in range(N + 1):
            n = nx + nu if k < N else nx
            M = rng.standard_normal((n, n))
            H.append(M @ M.T + 0.1 * np.eye(n))  # over [u; x] (HPIPM's order)
        C = rng.standard_normal((2 * N, nx))
        D = rng.standard_normal((2 * N, nu))
        rows = np.array([C[2 * (k - 1): 2 * k] @ X[k] + (D[2 * (k - 1): 2 * k] @ U[k] if k < N else 0.0)
                         for k in range(1, N + 1)]).reshape(-1)
        xb = np.concatenate([X[k, self.idxbx[k]] for k in range(N + 1)])
        margin_x = np.concatenate([np.zeros(nx), rng.uniform(0.05, 0.3, xb.size - nx)])
        margin_g = rng.uniform(0.05, 0.3, rows.size)
        self.data = {
            "A": A, "B": B, "b": b,
            "Q": np.array([h[-nx:, -nx:] for h in H]), "S": np.array([h[:nu, nu:] for h in H[:N]]),
            "R": np.array([h[:nu, :nu] for h in H[:N]]),
            "q": 3.0 * rng.standard_normal((N + 1, nx)), "r": 3.0 * rng.standard_normal((N, nu)),
            "lbx": xb - margin_x, "ubx": xb + margin_x, "lbu": np.full(N * nu, -1.0), "ubu": np.full(N * nu, 1.0),
            "C": C, "D": D[: 2 * (N - 1)], "lg": rows - margin_g, "ug": rows + margin_g,
        }
        self.X = X

    def solver(self, **kwargs) -> OcpQpSolver:
        s = OcpQpSolver(self.nx, self.nu, self.N, idxbx=self.idxbx, idxbu=self.idxbu, ng=self.ng, **kwargs)
        s.set(**self.data)
        return s

    # -- the same QP, stacked: w = [x_0, u_0, x_1, u_1, …, x_N] --------------------------
    def x_index(self, k: int) -> np.ndarray:
        return k * (self.nx + self.nu) + np.arange(self.nx)

    def u_index(self, k: int) -> np.ndarray:
        return k * (self.nx + self.nu) + self.nx + np.arange(self.nu)

    def dense(self) -> tuple[np.ndarray, ...]:
        """(H, g, A_eq, b_eq, C, l, u) of the stacked QP."""
        d, nx, nu, N = self.data, self.nx, self.nu, self.N
        n = N * (nx + nu) + nx
        H, g = np.zeros((n, n)), np.zeros(n)
        for k in range(N + 1):
            ix = self.x_index(k)
            H[np.ix_(ix, ix)] = d["Q"][k]
            g[ix] = d["q"][k]
            if k < N:
                iu = self.u_index(k)
                H[np.ix_(iu, iu)] = d["R"][k]
                H[np.ix_(iu, ix)] = d["S"][k]
                H[np.ix_(ix, iu)] = d["S"][k].T
                g[iu] = d["r"][k]
        A_eq, b_eq = np.zeros((N * nx, n)), d["b"].reshape(-1).copy()
        for k in range(N):
            rows = slice(k * nx, (k + 1) * nx)
            A_eq[rows, self.x_index(k + 1)] = np.eye(nx)
            A_eq[rows, self.x_index(k)] = -d["A"][k]
            A_eq[rows, self.u_index(k)] = -d["B"][k]
        C, lo, hi = [], [], []
        ob = 0
        for k in range(N + 1):
            for j in self.idxbx[k]:
                row = np.zeros(n)
                row[self.x_index(k)[j]] = 1.0
                C.append(row)
            lo.append(d["lbx"][ob: ob + len(self.idxbx[k])])
            hi.append(d["ubx"][ob: ob + len(self.idxbx[k])])
            ob += len(self.idxbx[k])
        C.extend(np.eye(n)[np.concatenate([self.u_index(k) for k in range(N)])])
        lo.append(d["lbu"])
        hi.append(d["ubu"])
        for k in range(1, N + 1):
            for i in range(2):
                row = np.zeros(n)
                row[self.x_index(k)] = d["C"][2 * (k - 1) + i]
                if k < N:
                    row[self.u_index(k)] = d["D"][2 * (k - 1) + i]
                C.append(row)
        lo.append(d["lg"])
        hi.append(d["ug"])
        return H, g, A_eq, b_eq, np.array(C), np.concatenate(lo), np.concatenate(hi)

    def objective(self, w: np.ndarray) -> float:
        H, g = self.dense()[:2]
        return float(0.5 * w @ H @ w + g @ w)

    def stack(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        w = np.zeros(self.N * (self.nx + self.nu) + self.nx)
        for k in range(self.N + 1):
            w[self.x_index(k)] = x[k]
            if k < self.N:
                w[self.u_index(k)] = u[k]
        return w


def _proxqp(H, g, A, b, C, l, u, eps=1e-11):
    qp = proxsuite.proxqp.dense.QP(H.shape[0], A.shape[0], C.shape[0])
    qp.settings.eps_abs, qp.settings.eps_rel, qp.settings.verbose = eps, 0.0, False
    qp.init(H, g, A, b, C, l, u)
    qp.solve()
    assert qp.results.info.status == proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
    return qp.results


def _hpipm_w(qp: RandomOcpQp, s: OcpQpSolver) -> np.ndarray:
    return qp.stack(s.get("x"), s.get("u"))


@pytest.mark.parametrize("seed", range(5))
def test_random_feasible_qps_match_proxqp(seed):
    qp = RandomOcpQp(nx=4, nu=2, N=8, seed=seed)
    s = qp.solver(tol=1e-10, iter_max=100)
    res = s.solve()
    assert res.success and res.status_text == "SUCCESS", res
    ref = _proxqp(*qp.dense())
    w = _hpipm_w(qp, s)
    np.testing.assert_allclose(w, ref.x, atol=1e-6)
    assert qp.objective(w) == pytest.approx(qp.objective(ref.x), rel=1e-9, abs=1e-9)
    # x0 is fixed by its bounds; some inequality is active at the solution (else the test is weak).
    np.testing.assert_allclose(s.get("x")[0], qp.data["lbx"][: qp.nx], atol=1e-9)
    assert np.abs(ref.z[qp.nx:]).max() > 1e-3
    assert max(res.residuals) < 1e-8


def test_multipliers_satisfy_stationarity_with_hpipm_signs():
    """∇f + Σ λ_ub ∂row − Σ λ_lb ∂row + dynamics terms = 0, with every λ ≥ 0 and π_k the
    multiplier of x_{k+1} = A_k x_k + B_k u_k + b_k (HPIPM's: ∂L/∂x_{k+1} has −π_k)."""
    qp = RandomOcpQp(nx=3, nu=2, N=5, seed=11)
    s = qp.solver(tol=1e-11, iter_max=100)
    assert s.solve().success
    H, g, A_eq, _, C, _, _ = qp.dense()
    w = _hpipm_w(qp, s)
    lam_lb = np.concatenate([s.get("lam_lbx"), s.get("lam_lbu"), s.get("lam_lg")])
    lam_ub = np.concatenate([s.get("lam_ubx"), s.get("lam_ubu"), s.get("lam_ug")])
    assert lam_lb.min() >= -1e-12 and lam_ub.min() >= -1e-12
    pi = s.get("pi").reshape(-1)
    grad_L = H @ w + g - A_eq.T @ pi + C.T @ (lam_ub - lam_lb)
    assert np.abs(grad_L).max() < 1e-7
    assert np.abs(pi).max() > 1e-3


def test_an_infeasible_qp_gives_a_failure_status_not_an_exception():
    qp = RandomOcpQp(nx=4, nu=2, N=8, seed=3)
    data = dict(qp.data)
    nb1 = len(qp.idxbx[1])
    lbx, ubx = data["lbx"].copy(), data["ubx"].copy()
    lbx[qp.nx: qp.nx + nb1] = ubx[qp.nx: qp.nx + nb1] + 1.0  # empty box at node 1
    s = qp.solver(iter_max=50)
    s.set(lbx=lbx)
    res = s.solve()
    assert not res.success
    assert res.status_text in ("MAX_ITER", "MIN_STEP", "NAN_SOL"), res.status_text
    # A following feasible QP is solved again by the same solver.
    s.set(lbx=qp.data["lbx"])
    assert s.solve().success


@pytest.mark.parametrize("mode", MODES)
def test_every_mode_solves_the_qp(mode):
    qp = RandomOcpQp(nx=4, nu=2, N=8, seed=1)
    ref = _proxqp(*qp.dense())
    s = qp.solver(mode=mode, iter_max=100, tol=1e-9)
    assert s.mode == mode and s.options["iter_max"] == 100
    assert s.solve().success
    np.testing.assert_allclose(_hpipm_w(qp, s), ref.x, atol=1e-5)


def test_a_new_mode_keeps_the_options_set_before():
    qp = RandomOcpQp(nx=4, nu=2, N=8, seed=1)
    s = qp.solver(mode="speed", iter_max=2)
    assert s.solve().status_text == "MAX_ITER"
    s.mode = "robust"  # its preset allows 100 iterations; the 2 set above stay
    res = s.solve()
    assert res.status_text == "MAX_ITER" and res.iterations == 2


def test_hot_start_from_the_solution_takes_fewer_iterations():
    qp = RandomOcpQp(nx=4, nu=2, N=8, seed=2)
    s = qp.solver(tol=1e-8, iter_max=100)
    cold = s.solve()
    fields = {name: s.get(name) for name in ("x", "u", "pi", "lam", "t")}
    s.set_options(warm_start=3)
    s.set_warm_start(**fields)
    hot = s.solve()
    assert cold.success and hot.success
    assert hot.iterations < cold.iterations, (hot.iterations, cold.iterations)
    np.testing.assert_allclose(s.get("x"), fields["x"], atol=1e-6)


def test_l1_soft_bounds_are_exact_and_soften_an_infeasible_box():
    """Soft state boxes with Zl = Zu = 0, zl = zu = ρ: the hard solution when that one is
    feasible (ρ above its multipliers), and against proxqp with explicit slacks when not."""
    qp = RandomOcpQp(nx=4, nu=2, N=8, seed=4)
    N, nx = qp.N, qp.nx
    # Soften every state box of nodes 1..N (indices nbu_k .. nbu_k + nbx_k − 1 of the node).
    idxs = [[]] + [[qp.nu * (k < N) + j for j in range(len(qp.idxbx[k]))] for k in range(1, N + 1)]
    ns = sum(len(i) for i in idxs)
    rho = 1e3
    s = qp.solver(idxs=idxs, tol=1e-10, iter_max=200)
    s.set(Zl=np.zeros(ns), Zu=np.zeros(ns), zl=np.full(ns, rho), zu=np.full(ns, rho))
    hard = qp.solver(tol=1e-10, iter_max=200)
    assert s.solve().success and hard.solve().success
    np.testing.assert_allclose(_hpipm_w(qp, s), _hpipm_w(qp, hard), atol=1e-6)
    assert np.abs(np.concatenate([s.get("sl"), s.get("su")])).max() < 1e-7
    # Now a box of node 2 that the dynamics cannot reach: slacks take the violation.
    lbx = qp.data["lbx"].copy()
    start = nx + len(qp.idxbx[1])
    lbx[start] = qp.data["ubx"][start] + 5.0
    ubx = qp.data["ubx"].copy()
    ubx[start] = lbx[start] + 0.1
    s.set(lbx=lbx, ubx=ubx)
    assert s.solve().success
    # proxqp: variables [w; s_l; s_u] ≥ 0, rows l − s_l ≤ C w ≤ u + s_u on the soft rows.
    H, g, A, b, C, l, u = qp.dense()
    n, m = H.shape[0], C.shape[0]
    ob = np.cumsum([0] + [len(i) for i in qp.idxbx])
    soft_rows = np.arange(ob[1], ob[-1])  # the state-box rows of nodes 1..N, in the order of idxs
    P = np.zeros((m, ns))
    P[soft_rows, np.arange(ns)] = 1.0
    l, u = l.copy(), u.copy()
    l[: ob[-1]], u[: ob[-1]] = lbx, ubx
    Hs = np.zeros((n + 2 * ns, n + 2 * ns))
    Hs[:n, :n] = H
    gs = np.concatenate([g, np.full(2 * ns, rho)])
    As = np.hstack([A, np.zeros((A.shape[0], 2 * ns))])
    big = 1e20
    Cs = np.block([[C, P, np.zeros((m, ns))], [C, np.zeros((m, ns)), -P],
                   [np.zeros((2 * ns, n)), np.eye(2 * ns)]])
    ls = np.concatenate([l, np.full(m, -big), np.zeros(2 * ns)])
    us = np.concatenate([np.full(m, big), u, np.full(2 * ns, big)])
    ref = _proxqp(Hs, gs, As, b, Cs, ls, us, eps=1e-10)
    np.testing.assert_allclose(_hpipm_w(qp, s), ref.x[:n], atol=1e-5)
    np.testing.assert_allclose(s.get("sl"), ref.x[n: n + ns], atol=1e-5)
    assert s.get("sl").max() > 1.0  # the box really was violated


def test_infinite_bounds_are_no_constraint():
    qp = RandomOcpQp(nx=4, nu=2, N=6, seed=5)
    s = qp.solver(tol=1e-10, iter_max=100)
    s.set(lg=np.full(qp.data["lg"].size, -np.inf), ug=np.full(qp.data["ug"].size, np.inf))
    assert s.solve().success
    H, g, A, b, C, l, u = qp.dense()
    keep = np.arange(C.shape[0] - qp.data["lg"].size)  # the boxes only
    ref = _proxqp(H, g, A, b, C[keep], l[keep], u[keep])
    np.testing.assert_allclose(_hpipm_w(qp, s), ref.x, atol=1e-6)


def test_strided_views_are_read_as_their_values():
    """Views (transposes, slices of stacked arrays) give the same QP as contiguous copies."""
    qp = RandomOcpQp(nx=4, nu=2, N=6, seed=6)
    a = qp.solver(tol=1e-10, iter_max=100)
    b = qp.solver(tol=1e-10, iter_max=100)
    AT = np.ascontiguousarray(qp.data["A"].transpose(0, 2, 1))
    big = np.zeros((qp.N, qp.nx, 3 * qp.nx))
    big[:, :, ::3] = qp.data["A"]
    b.set(A=AT.transpose(0, 2, 1), b=np.repeat(qp.data["b"], 2, axis=1)[:, ::2])
    a.set(A=big[:, :, ::3])
    assert a.solve().success and b.solve().success
    np.testing.assert_allclose(a.get("x"), b.get("x"), atol=1e-10)


@pytest.mark.parametrize("fields, match", [
    ({"A": np.zeros((6, 4, 3))}, r"'A' must have shape \(6, 4, 4\), got \(6, 4, 3\)"),
    ({"Q": np.zeros((6, 4, 4))}, r"'Q' must have shape \(7, 4, 4\)"),
    ({"lbx": np.zeros(3)}, "'lbx' must have shape"),
    ({"C": np.zeros((12, 3))}, "'C' must have shape"),
    ({"r": [[1.0, 2.0, 3.0]]}, "'r' must have shape"),
])
def test_wrong_shapes_name_the_field(fields, match):
    s = RandomOcpQp(nx=4, nu=2, N=6, seed=0).solver()
    with pytest.raises(DimensionError, match=match):
        s.set(**fields)


def test_bad_dimensions_fields_and_options_are_named():
    with pytest.raises(DimensionError, match="idxbx needs 4 index lists"):
        OcpQpSolver(2, 1, 3, idxbx=[[0]])
    with pytest.raises(DimensionError, match=r"idxbu\[1\].*outside 0..0"):
        OcpQpSolver(2, 1, 3, idxbu=[[0], [1], [0]])
    with pytest.raises(DimensionError, match=r"idxs\[0\]"):
        OcpQpSolver(2, 1, 3, idxs=[[0], [], [], []])
    with pytest.raises(ParameterError, match="unknown HPIPM mode 'fast'"):
        OcpQpSolver(2, 1, 3, mode="fast")
    s = OcpQpSolver(2, 1, 3)
    with pytest.raises(ParameterError, match="unknown HPIPM option 'tolerance'"):
        s.set_options(tolerance=1e-6)
    with pytest.raises(ParameterError, match="unknown QP field 'K'"):
        s.set(K=[1.0])
    with pytest.raises(DimensionError, match="solution field 'x'"):
        s.get("x", np.zeros(3))
    with pytest.raises(ParameterError, match="unknown solution field 'y'"):
        s.get("y", np.zeros(3))


def test_missing_extension_is_a_solver_error(monkeypatch):
    from mpc.rti import hpipm

    hpipm._extension.cache_clear()
    monkeypatch.setattr(hpipm.ctypes, "CDLL", lambda path: (_ for _ in ()).throw(OSError("no " + path)))
    try:
        with pytest.raises(SolverError, match="mpc.rti._hpipm"):
            OcpQpSolver(2, 1, 3)
    finally:
        monkeypatch.undo()
        hpipm._extension.cache_clear()
