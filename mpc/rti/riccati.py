r"""The Riccati QP: the stage-wise RTI QP on HPIPM's Riccati-based interior-point solver.

The QP of :mod:`mpc.rti.qp` in HPIPM's optimal-control form (:mod:`mpc.rti.hpipm`), stage
by stage from the :class:`~mpc.rti.stages.LinearisedStages` outputs, nothing condensed:

* dynamics Δx_{k+1} = A_k Δx_k + B_k Δũ_k + c_k with [A_k B_k] = JT[k]ᵀ;
* cost ½ [Δũ; Δx]ᵀ [R S; Sᵀ Q] [Δũ; Δx] + rᵀ Δũ + qᵀ Δx from the stage Hessian blocks
  (over [x; u]) and gradients, Q_N, q_N the terminal block;
* x₀ fixed by its bounds, lbx₀ = ubx₀ = δ0 (the feedback writes δ0 = y − x̄₀ there);
* the bounded entries of x_1..x_N and of ũ_0..ũ_{N-1} as HPIPM's boxes, w_lo − w̄ ≤ Δw ≤ w_hi − w̄;
* the path rows h(x̄_k) + D_k Δx_k ∈ [lower, upper] (k = 1..N) and, for a terminal
  equality, Δx_N = x_ref,N − x̄_N as general rows of the last stage.

The Riccati recursion factorises the KKT system stage by stage: its cost grows as
N (nx + nu)³ instead of the condensed form's (N nu)³, at the price of an interior-point
method's iterations (each a Riccati sweep; many fewer when warm- or hot-started in a
closed loop) where the condensed form's active set often gives the
solution in one KKT solve. The recovery's soft QP is a second HPIPM
solver of the same stages with the state boxes of nodes 1..N and the path rows softened
by HPIPM's slacks (exact L1 penalty: Zl = Zu = 0, zl = zu = ρ), allocated with the first.

Warm start (``warm_start``): the feedback solve after a prediction solve (``predictor``)
starts from the prediction's solution (HPIPM's hot start: its primal point, multipliers
and slacks; the QP differs only in x₀'s bounds, moved by δ0), any other solve from the
shifted previous multipliers and slacks (each stage's from the next stage, the last
kept) and a zero step when the previous QP was solved, else cold. A hot start that has
not converged after :data:`HOT_START_MAX_ITER` iterations restarts cold (an interior
point started near the boundary where the new QP's solution is not can crawl to the
iteration limit). Not supported: the affine feedback (no active set: an interior-point
method's iterate is never on one).
"""

from __future__ import annotations

import math
from typing import Any

import casadi as ca
import numpy as np

from mpc.exceptions import ProblemError
from mpc.formulation.problem import OptimalControlProblem
from mpc.rti.hpipm import (
    FLOAT_OPTIONS,
    INT_OPTIONS,
    MODES,
    STATUS_TEXT,
    SUCCESS,
    OcpQpSolver,
)
from mpc.rti.qp import RTIQP
from mpc.rti.stages import LinearisedStages
from mpc.transcription.guesses import decision_bounds, nlp_layout

__all__ = ["DEFAULT_MODE", "HOT_START_MAX_ITER", "IPM_MAX_ITER", "RiccatiQP"]

#: HPIPM's iterations per QP at most: an interior-point method converges in 10-30
#: iterations or not at all (an infeasible QP), so the RTI's proxqp-sized limit (1000)
#: is capped here: a failed QP is recovered after at most this many Riccati sweeps.
IPM_MAX_ITER = 100
#: Iterations a hot start may take before the solve restarts cold: a hot start from a
#: nearby solution converges in a few; one that does not was a bad guess (its slacks at
#: zero where the new QP needs them large) and may otherwise crawl to the iteration limit.
HOT_START_MAX_ITER = 5
#: HPIPM's preset for the RTI's QPs: the relative formulation with iterative refinement,
#: which converges to the RTI's tolerance (1e-8) where 'speed' can stall above it.
DEFAULT_MODE = "balance"


class RiccatiQP(RTIQP):
    """The stage-wise RTI QP on HPIPM (arguments as :class:`~mpc.rti.sparse.SparseQP`).

    ``eps_abs`` is HPIPM's tolerance on all four residuals (stationarity, equalities,
    inequalities, complementarity); ``max_iter`` its iteration limit, at most
    :data:`IPM_MAX_ITER`. :meth:`set_options` takes HPIPM's options (and ``mode``,
    ``eps_abs``, ``max_iter``).
    """

    form = "riccati"

    def __init__(self, problem: OptimalControlProblem, funs: dict[str, ca.Function], w: np.ndarray,
                 Y: np.ndarray, p: np.ndarray, *, hessian: str, regularization: float, warm_start: bool,
                 eps_abs: float, max_iter: int):
        super().__init__(problem, w, Y, p, hessian=hessian, warm_start=warm_start, eps_abs=eps_abs,
                         max_iter=max_iter)
        nx, nu, N, nz = self.nx, self.nu, self.N, self.nz
        self.u0_step = slice(nx, nx + nu)
        self.stages = st = LinearisedStages(problem, funs, w, Y, p, hessian=hessian, regularization=regularization,
                                            evaluate_stages=True)
        lbw, ubw = decision_bounds(problem)
        bounded = np.isfinite(lbw) | np.isfinite(ubw)
        idxbx = [list(range(nx))] + [np.flatnonzero(bounded[k * nz: k * nz + nx]).tolist() for k in range(1, N + 1)]
        idxbu = [np.flatnonzero(bounded[k * nz + nx: (k + 1) * nz]).tolist() for k in range(N)]
        self._bx_w = np.concatenate([k * nz + np.asarray(idxbx[k], dtype=np.int64) for k in range(1, N + 1)])
        self._bu_w = np.concatenate([k * nz + nx + np.asarray(idxbu[k], dtype=np.int64) for k in range(N)])
        self._lbx_w, self._ubx_w = lbw[self._bx_w], ubw[self._bx_w]
        self._lbu_w, self._ubu_w = lbw[self._bu_w], ubw[self._bu_w]
        nh, n_eq = st.n_h, (nx if self.terminal_eq else 0)
        ng = [0] + [nh] * (N - 1) + [nh + n_eq]
        self._x_ref_N = problem.reference_layout.nodes(p)[N, :nx]  # a view: the parameters change
        # Soft rows of the recovery: state boxes of nodes 1..N and the path rows (not the
        # torque boxes, x₀ or the terminal equality), as indices into each node's
        # [input boxes, state boxes, general rows].
        idxs = [[]] + [[(len(idxbu[k]) if k < N else 0) + j for j in range(len(idxbx[k]) + nh)]
                       for k in range(1, N + 1)]
        kwargs = {"idxbx": idxbx, "idxbu": idxbu, "ng": ng, "mode": DEFAULT_MODE}
        self.hot_start_max_iter = HOT_START_MAX_ITER
        self._ipm = OcpQpSolver(nx, nu, N, **kwargs)
        self._soft = OcpQpSolver(nx, nu, N, idxs=idxs, **kwargs)
        self.set_options(eps_abs=eps_abs, max_iter=max_iter)
        # The QP's fields: views of the stage outputs (updated in place by each
        # linearisation) and buffers filled by :meth:`load`.
        self._Q, self._q = np.zeros((N + 1, nx, nx)), np.zeros((N + 1, nx))
        n_bx = nx + self._bx_w.size
        self._lbx, self._ubx = np.zeros(n_bx), np.zeros(n_bx)
        self._lbu, self._ubu = np.zeros(self._bu_w.size), np.zeros(self._bu_w.size)
        self._fields: dict[str, np.ndarray] = {
            "A": st.A, "B": st.JT[:, nx:, :].transpose(0, 2, 1), "b": st.c, "Q": self._Q,
            "S": st.hess[:, nx:, :nx], "R": st.hess[:, nx:, nx:], "q": self._q, "r": st.grad[:, nx:],
            "lbx": self._lbx, "ubx": self._ubx, "lbu": self._lbu, "ubu": self._ubu}
        n_g = sum(ng)
        self._n_pc, self._n_g = st.n_pc, n_g
        if nh:  # the node rows' bounds on nodes 1..N: views (the linearisation updates them)
            self._lo_N, self._hi_N = st.lo_nodes.reshape(-1), st.hi_nodes.reshape(-1)
        if n_g:
            self._C, self._lg, self._ug = np.zeros((n_g, nx)), np.zeros(n_g), np.zeros(n_g)
            self._C[st.n_pc:] = np.eye(nx)[:n_eq]  # the terminal rows Δx_N = x_ref,N − x̄_N
            self._fields.update({"C": self._C, "lg": self._lg, "ug": self._ug})
            D = np.zeros((sum(ng[:N]), nu))  # no input in any general row
            self._ipm.set(D=D)
            self._soft.set(D=D)
        ns = int(self._soft.ns.sum())
        self._soft.set(Zl=np.zeros(ns), Zu=np.zeros(ns))
        self._soft_penalty = np.zeros(ns)
        # The solutions of both solvers in the protocol's terms (:class:`_Solution`).
        self._x, self._u, self._pi = np.zeros((N + 1, nx)), np.zeros((N, nu)), np.zeros((N, nx))
        self._x_w = np.concatenate([k * nz + np.arange(nx) for k in range(N + 1)])
        self._u_w = np.concatenate([k * nz + nx + np.arange(nu) for k in range(N)])
        self._res = _Solution(nlp_layout(problem).n_w, N * nx, self._ipm, nh)
        self._soft_res = _Solution(nlp_layout(problem).n_w, N * nx, self._soft, nh)
        n_bx, n_bu = self._bx_w.size, self._bu_w.size
        self.soft_rows = np.concatenate([np.arange(n_bx), n_bx + n_bu + np.arange(st.n_pc)]).astype(np.int64)
        # Warm start: HPIPM's stage-wise multipliers and slacks "lam", "t" shifted one stage.
        off = self._ipm.constraint_offsets
        self._lam_all, self._t_all = np.zeros(off[-1]), np.zeros(off[-1])
        self._c_shift = _block_shift(off)
        self._has_warm = False
        self._finite = True

    # -- preparation ---------------------------------------------------------------------
    def linearise(self) -> None:
        """The stage functions and the path rows at w̄ (written into HPIPM by :meth:`load`)."""
        self.stages()

    def load(self) -> None:
        """Write the stage outputs and the bounds at w̄ into HPIPM (δ0 = 0: the predicted state)."""
        st, nx, N = self.stages, self.nx, self.N
        self._Q[:N] = st.hess[:, :nx, :nx]
        self._Q[N] = st.HN
        self._q[:N] = st.grad[:, :nx]
        self._q[N] = st.gN
        w = self.w
        self._lbx[:nx] = 0.0
        self._ubx[:nx] = 0.0
        wb = w[self._bx_w]
        np.subtract(self._lbx_w, wb, out=self._lbx[nx:])
        np.subtract(self._ubx_w, wb, out=self._ubx[nx:])
        wu = w[self._bu_w]
        np.subtract(self._lbu_w, wu, out=self._lbu)
        np.subtract(self._ubu_w, wu, out=self._ubu)
        if self._n_g:
            n_pc = self._n_pc
            if n_pc:  # h(x̄_k) + D_k Δx_k ∈ [lo, hi], k = 1..N
                self._C[:n_pc] = st.D.reshape(n_pc, nx)
                h = st.h.reshape(-1)
                np.subtract(self._lo_N, h, out=self._lg[:n_pc])
                np.subtract(self._hi_N, h, out=self._ug[:n_pc])
            if self.terminal_eq:
                np.subtract(self._x_ref_N, w[N * self.nz:], out=self._lg[n_pc:])
                self._ug[n_pc:] = self._lg[n_pc:]
        self._ipm.set(**self._fields)
        total = st.JT.sum() + st.hess.sum() + st.grad.sum() + st.c.sum() + st.HN.sum() + st.gN.sum()
        if st.n_pc:
            total += st.path.outputs[0].sum() + st.path.outputs[1].sum()
        self._finite = math.isfinite(total)

    def _data_finite(self) -> bool:
        return self._finite

    def _data(self) -> tuple[Any, np.ndarray, Any, np.ndarray, Any, np.ndarray, np.ndarray]:
        raise NotImplementedError("the Riccati QP is held by HPIPM stage-wise; solve_soft uses HPIPM's slacks")

    # -- feedback ------------------------------------------------------------------------
    def embed(self, d0: np.ndarray) -> None:
        """x₀'s bounds to δ0 = y − x̄₀ (the only change of the loaded QP)."""
        nx = self.nx
        self._lbx[:nx] = d0
        self._ubx[:nx] = d0
        self._ipm.set(lbx=self._lbx, ubx=self._ubx)

    def solve(self, predicted: bool) -> bool:
        """Solve the loaded QP with HPIPM: whether it converged (:attr:`iterations`, :attr:`status`).

        ``predicted``: the feedback after a prediction solve, hot-started from its
        solution; else from the shifted previous multipliers (``warm_start``, when the
        previous QP was solved) or cold. Non-finite data is not given to HPIPM (status
        'NON_FINITE_QP_DATA')."""
        self._soft_results, self.soft_violation = None, 0.0
        if not self._finite:
            self.iterations, self.status = 0, "NON_FINITE_QP_DATA"
            return False
        ipm, raw = self._ipm, self._ipm._qp
        if not self.warm_start:
            start = 0
        elif predicted:
            start = 3  # HPIPM's hot start: the prediction's solution is still in its memory
        elif self._has_warm:
            start = 3
            ipm.set_warm_start(lam=self._lam_all, t=self._t_all, x=self._x_zero(), u=self._u_zero())
        else:
            start = 0
        iterations = 0
        if start:  # a hot start that does not converge quickly was a bad guess: then cold
            raw.set_int_option("warm_start", start)
            raw.set_int_option("iter_max", min(self.hot_start_max_iter, self._iter_max))
            status, iterations = raw.solve()
            raw.set_int_option("iter_max", self._iter_max)
            if status != SUCCESS:
                start = 0
        if not start:
            raw.set_int_option("warm_start", 0)
            status, more = raw.solve()
            iterations += more
        self.iterations, self.status = iterations, "HPIPM_" + STATUS_TEXT.get(status, str(status))
        ok = status == SUCCESS and self._read(ipm, self._res)
        if ok and self.warm_start:
            np.copyto(self._lam_all, self._res.lam)
            ipm.get("t", self._t_all)
        self._has_warm = ok
        return ok

    def solve_soft(self, penalty: float) -> bool:
        r"""The loaded (embedded) QP with the state boxes of nodes 1..N and the path rows
        softened by HPIPM's slacks, lower − s_l ≤ row ≤ upper + s_u, s ≥ 0, at the exact L1
        cost ρ (s_l + s_u), ρ = ``penalty``: whether HPIPM solved it. The solution is then
        :attr:`results` until the next :meth:`solve`; :attr:`soft_violation` its largest slack."""
        self._soft_results, self.soft_violation = None, 0.0
        if not self._finite:
            self.iterations, self.status = 0, "NON_FINITE_QP_DATA"
            return False
        soft = self._soft
        self._soft_penalty[:] = float(penalty)
        soft.set(**self._fields)
        soft.set(zl=self._soft_penalty, zu=self._soft_penalty)
        res = soft.solve()
        self.iterations, self.status = res.iterations, "HPIPM_" + res.status_text
        if not (res.success and self._read(soft, self._soft_res)):
            return False
        self._soft_results = self._soft_res
        self.soft_violation = float(max(np.abs(soft.get("sl")).max(initial=0.0),
                                        np.abs(soft.get("su")).max(initial=0.0)))
        self._has_warm = False
        return True

    def _read(self, solver: OcpQpSolver, out: _Solution) -> bool:
        """The solver's solution into ``out``: whether it is finite."""
        solver.get("x", self._x)
        solver.get("u", self._u)
        if not math.isfinite(self._x.sum() + self._u.sum()):
            return False
        out.x[self._x_w] = self._x.reshape(-1)
        out.x[self._u_w] = self._u.reshape(-1)
        solver.get("pi", self._pi)
        np.negative(self._pi.reshape(-1), out=out.y)
        solver.get("lam", out.lam)
        return True

    def _x_zero(self) -> np.ndarray:  # the shifted previous solution is Δw = 0
        self._x[:] = 0.0
        return self._x

    def _u_zero(self) -> np.ndarray:
        self._u[:] = 0.0
        return self._u

    @property
    def results(self) -> Any:
        """The last solve's (x = Δw, y, z): HPIPM's, or :meth:`solve_soft`'s."""
        return self._res if self._soft_results is None else self._soft_results

    # -- after the feedback --------------------------------------------------------------
    def commit(self, d0: np.ndarray, affine: bool) -> None:
        """New iterate w̄ + Δw (and the dynamics multipliers for the exact Hessian)."""
        res = self.results
        self.w += res.x
        if self.hessian == "exact":
            self.Y[:] = res.y

    def shift(self) -> None:
        """Each stage's multipliers and slacks from the next stage (the last kept): the
        warm start of the next QP, whose zero step is the shifted previous solution."""
        if self.warm_start and self._has_warm:
            self._lam_all[:] = self._lam_all[self._c_shift]
            self._t_all[:] = self._t_all[self._c_shift]

    def clear_warm_start(self) -> None:
        """The next solve starts cold."""
        self._has_warm = False

    def budget(self, iterations: float | None) -> None:
        """Nothing: HPIPM's own iteration limit (at most 100 interior-point iterations of one
        Riccati recursion each) bounds its solves."""

    def set_options(self, **settings: Any) -> None:
        """HPIPM's options of both solvers (:data:`~mpc.rti.hpipm.INT_OPTIONS`,
        :data:`~mpc.rti.hpipm.FLOAT_OPTIONS`), ``mode`` (one of :data:`~mpc.rti.hpipm.MODES`),
        ``eps_abs`` (all four tolerances) and ``max_iter`` (the iteration limit)."""
        options: dict[str, Any] = {}
        for key, value in settings.items():
            if key == "eps_abs":
                options.update({name: float(value) for name in FLOAT_OPTIONS[:4]})
                self.eps_abs = float(value)
            elif key == "max_iter":
                self._iter_max = options["iter_max"] = min(int(value), IPM_MAX_ITER)
                self.max_iter = int(value)
            elif key == "mode":
                if value not in MODES:
                    raise ProblemError(f"unknown HPIPM mode '{value}': choose one of {', '.join(MODES)}")
                self._ipm.mode = self._soft.mode = value
            elif key in INT_OPTIONS or key in FLOAT_OPTIONS:
                options[key] = value
            else:
                raise ProblemError(f"HPIPM has no setting '{key}'")
        for solver in (self._ipm, self._soft):
            solver.set_options(**options)


def _block_shift(offsets: np.ndarray) -> np.ndarray:
    """Shift map of HPIPM's stage-wise vectors (stage k's block starts at offsets[k]):
    stages 1..N-2 take the next stage's block (the same constraints), stage 0 (x₀'s
    bounds), N-1 and N (the terminal rows) keep theirs."""
    idx = np.arange(offsets[-1])
    N = offsets.size - 2
    for k in range(1, N - 1):
        a, b, c = offsets[k], offsets[k + 1], offsets[k + 2]
        if c - b == b - a:
            idx[a:b] = np.arange(b, c)
    return idx


class _Solution:
    """One solver's solution in the protocol's terms: x = Δw (stage-wise, as w), y the
    dynamics multipliers with proxqp's sign (y_k = −π_k), lam HPIPM's stage-wise
    multipliers and z = λ_ub − λ_lb of the rows [state boxes of nodes 1..N; torque boxes;
    path rows] (proxqp's sign: > 0 at the upper bound), computed when read."""

    def __init__(self, n_w: int, n_y: int, solver: OcpQpSolver, n_h: int):
        self.x, self.y = np.zeros(n_w), np.zeros(n_y)
        self.lam = np.zeros(int(solver.constraint_offsets[-1]))
        self.info = None
        off, N = solver.constraint_offsets, solver.N
        nbu = np.append(solver.nbu, 0)
        parts: list[list[tuple[np.ndarray, np.ndarray]]] = [[], [], []]
        for k in range(N + 1):
            nb, ng = int(nbu[k] + solver.nbx[k]), int(solver.ng[k])
            up = off[k] + nb + ng  # the upper sides' block
            if k > 0:
                j = nbu[k] + np.arange(solver.nbx[k])
                parts[0].append((off[k] + j, up + j))
                i = np.arange(n_h)
                parts[2].append((off[k] + nb + i, up + nb + i))
            if k < N:
                j = np.arange(nbu[k])
                parts[1].append((off[k] + j, up + j))
        pairs = [pair for part in parts for pair in part]
        self._lb = np.concatenate([lb for lb, _ in pairs]).astype(np.int64)
        self._ub = np.concatenate([ub for _, ub in pairs]).astype(np.int64)

    @property
    def z(self) -> np.ndarray:
        return self.lam[self._ub] - self.lam[self._lb]
