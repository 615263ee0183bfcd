r"""The QP of one real-time iteration: the protocol both QP forms implement on proxqp.

At the iterate w̄ the RTI's QP is, in the step Δw = w − w̄ (δ0 = y − x̄₀ the measurement's
offset from the predicted initial state),

    min ½ Δwᵀ H Δw + ∇J(w̄)ᵀ Δw   s.t.  Δx₀ = δ0,
        Δx_{k+1} = A_k Δx_k + B_k Δũ_k + c_k,   w_lo ≤ w̄ + Δw ≤ w_hi   [, path rows].

:class:`RTIQP` is what the controller drives, in this order every sampling instant:

* preparation: :meth:`~RTIQP.linearise` (evaluate the QP's data at w̄),
  :meth:`~RTIQP.prepare_affine` (optional: the solution's affine map of δ0 on an active
  set), :meth:`~RTIQP.load` (into proxqp), :meth:`~RTIQP.solve` at the predicted state δ0 = 0;
* feedback: :meth:`~RTIQP.affine_feedback` (optional: ũ₀ from that map if the active set
  holds), else :meth:`~RTIQP.embed` δ0 (only vectors change) and :meth:`~RTIQP.solve`;
  :attr:`~RTIQP.u0_step` locates Δũ₀ in the solution;
* :meth:`~RTIQP.commit` (fold the solution into w̄ and the multipliers), :meth:`~RTIQP.shift`
  (move the warm start one interval forward).

When the QP has no solution (its linearisation at a stale iterate is infeasible after a
state jump, or proxqp hits its limit), :meth:`~RTIQP.solve_soft` solves the same QP with
its state rows softened by an exact L1 penalty (torque bounds stay hard):

    min ½ Δwᵀ H Δw + ∇J(w̄)ᵀ Δw + ρ ‖t‖₁   s.t.  the equalities,
        l_i ≤ C_i Δw + t_i ≤ u_i  (i a state or path row),  the torque rows as before.

It always has a solution (any Δw with the torques inside their bounds is feasible with
t_i = the rows' violations), and for ρ above the hard QP's largest multiplier ‖z*‖∞ its
solution is the hard QP's whenever that one is feasible (an exact penalty: t = 0);
otherwise it trades the cost against the ρ-weighted L1 violation, i.e. for a large ρ it
brings the predicted states back toward their bounds as fast as the torque limits allow.
:meth:`~RTIQP.commit` then folds that solution like any other.

The implementations: :class:`~mpc.rti.condensed.CondensedQP` (states eliminated, proxqp's
dense solver) and :class:`~mpc.rti.sparse.SparseQP` (stage-wise, proxqp's sparse solver).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from types import SimpleNamespace
from typing import Any

import numpy as np
import proxsuite
import scipy.sparse as sp

from mpc.exceptions import ProblemError
from mpc.formulation.problem import OptimalControlProblem

__all__ = ["BUDGET_MIN_INNER_ITERATIONS", "BUDGET_MIN_ITERATIONS", "QP_MAX_INNER_ITERATIONS", "RTIQP",
           "SOFT_QP_MAX_INNER_ITERATIONS", "SOFT_QP_MAX_ITERATIONS", "stage_shift"]

_SOLVED = proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
_FROM_PREVIOUS = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
_WARM = proxsuite.proxqp.InitialGuess.WARM_START
_COLD = proxsuite.proxqp.InitialGuess.EQUALITY_CONSTRAINED_INITIAL_GUESS
#: proxqp's infinite bound (the soft QP's offsets t± have no upper bound).
_INF = 1e20


#: proxqp's inner (Newton) iterations per outer iteration at most, in the RTI's QPs: a QP
#: that needs more is declared failed and recovered (:meth:`RTIController._recover`)
#: instead of stalling the control loop.
QP_MAX_INNER_ITERATIONS = 200
#: The soft QP's (:meth:`RTIQP.solve_soft`) outer and inner iteration limits: it runs
#: on the failure path, once per failed sample, so its work is bounded to a few thousand
#: Newton steps (under the hard QP's limits a soft QP after a large state jump could run
#: for minutes and still not converge).
SOFT_QP_MAX_ITERATIONS = 100
SOFT_QP_MAX_INNER_ITERATIONS = 30
#: The least a step's time budget leaves a solve (:meth:`RTIQP.budget`): outer and inner
#: proxqp iterations. A QP of a healthy step takes a few outer iterations of a few inner ones.
BUDGET_MIN_ITERATIONS = 25
BUDGET_MIN_INNER_ITERATIONS = 10


class RTIQP(ABC):
    """One QP form of the RTI on a proxqp solver (see the module's docstring for the protocol).

    Subclasses build ``self._qp`` (a proxqp solver configured by :meth:`_configure`), the
    warm-start buffers (:meth:`_warm_start_buffers`) and the multiplier shift maps
    ``self._y_shift``, ``self._z_shift``. The iterate ``w`` and the dynamics multipliers
    ``Y`` are the controller's arrays, updated in place by :meth:`commit`.

    Attributes:
        form: 'condensed' or 'sparse'. u0_step: where Δũ₀ sits in the primal solution.
        numpy_condensing: whether the condensing runs in NumPy. supports_affine: whether
            :meth:`prepare_affine` can succeed. iterations, status: proxqp's of the last
            :meth:`solve` or :meth:`solve_soft`. soft_rows: the inequality rows that
            :meth:`solve_soft` softens (state bounds and path rows, not the torque bounds).
            soft_violation: the largest |t_i| of the last soft solve (the rows' units:
            rad, rad/s, h's units), 0 after a hard solve.
    """

    form: str = ""
    numpy_condensing: bool = False
    supports_affine: bool = False

    def __init__(self, problem: OptimalControlProblem, w: np.ndarray, Y: np.ndarray, p: np.ndarray, *,
                 hessian: str, warm_start: bool, eps_abs: float, max_iter: int):
        self.problem = problem
        self.nx, self.nu, self.N = problem.nx, problem.nu, problem.steps
        self.nz = self.nx + self.nu
        self.w, self.Y, self.p = w, Y, p
        self.hessian, self.warm_start = hessian, bool(warm_start)
        self.eps_abs, self.max_iter = float(eps_abs), int(max_iter)
        self.max_iter_in = QP_MAX_INNER_ITERATIONS
        self.terminal_eq = problem.terminal == "equality"
        self.u0_step = slice(0, self.nu)
        self.iterations, self.status = 0, None
        self._qp_initialised = False
        self.soft_rows = np.zeros(0, dtype=np.int64)
        self.soft_violation = 0.0
        self._soft_results: SimpleNamespace | None = None  # set while the soft solution is the current one

    # -- preparation ---------------------------------------------------------------------
    @abstractmethod
    def linearise(self) -> None:
        """Evaluate the QP's data at the current iterate w̄ (nothing is loaded into proxqp)."""

    @abstractmethod
    def load(self) -> None:
        """Load the linearised QP (at the predicted state δ0 = 0) into proxqp."""

    def prepare_affine(self, z: np.ndarray) -> bool:
        """Try the active set of the multipliers ``z`` (proxqp's convention: > 0 at the upper
        bound): True if its KKT point is the QP's solution at δ0 = 0, and its affine map of
        δ0 is then ready for :meth:`affine_feedback`. This form has none: False."""
        return False

    # -- feedback ------------------------------------------------------------------------
    def affine_feedback(self, d0: np.ndarray) -> np.ndarray | None:
        """ũ₀ (scaled) of the QP at δ0 (the state's offset, x's units) from the prepared
        affine map, or None if its active set does not hold at δ0."""
        return None

    @abstractmethod
    def embed(self, d0: np.ndarray) -> None:
        """Move the loaded QP to the measured offset δ0 = y − x̄₀ (vectors only)."""

    def solve(self, predicted: bool) -> bool:
        """Solve the loaded QP: whether proxqp solved it (:attr:`iterations`, :attr:`status`).

        From the prediction's solution and factorisation (``predicted``), else from the
        shifted multipliers (warm start) when some inequality was active in the previous
        QP (a multiplier above eps_abs), or from proxqp's equality-constrained initial
        guess (exact when none is active, one iteration instead of two). A QP with
        non-finite data (a linearisation outside the model's domain, e.g. a parallel robot
        beyond its workspace) is not given to proxqp: status 'NON_FINITE_QP_DATA'.
        """
        qp = self._qp
        if not self._data_finite():  # proxqp would iterate on NaN to its limits (seconds)
            self.iterations, self.status = 0, "NON_FINITE_QP_DATA"
            self._soft_results, self.soft_violation = None, 0.0
            return False
        settings = qp.settings
        if predicted:
            settings.initial_guess = _FROM_PREVIOUS
            qp.solve()
        elif self.warm_start and self.warm_z.size and np.abs(self.warm_z).max() > self.eps_abs:
            settings.initial_guess = _WARM
            qp.solve(self.warm_x, self.warm_y, self.warm_z)
        else:
            settings.initial_guess = _COLD
            qp.solve()
        info = qp.results.info
        self.iterations, self.status = info.iter, info.status
        self._soft_results, self.soft_violation = None, 0.0
        return info.status == _SOLVED

    @abstractmethod
    def _data_finite(self) -> bool:
        """Whether the QP proxqp is about to solve has finite data (a few sums)."""

    @abstractmethod
    def _data(self) -> tuple[Any, np.ndarray, Any, np.ndarray, Any, np.ndarray, np.ndarray]:
        """The loaded QP at the embedded δ0: (H, g, A or None, b, C, l, u), dense arrays or
        CSC matrices as proxqp holds them (read-only views)."""

    def solve_soft(self, penalty: float) -> bool:
        r"""Solve the loaded (embedded) QP with :attr:`soft_rows` softened by the exact L1
        penalty ρ = ``penalty`` (the cost's units per unit of violation): whether proxqp
        solved it. The solution (in the hard QP's variables and multipliers) is then
        :attr:`results`, until the next :meth:`solve`; :attr:`soft_violation` is its largest
        slack.

        Each soft row i gets a free offset t_i = t⁺_i − t⁻_i, t± ≥ 0, with cost ρ (t⁺_i + t⁻_i):
        variables [Δw; t⁺; t⁻], rows [C Δw + P (t⁺ − t⁻) ∈ [l, u]; t± ≥ 0] with P the soft
        rows' selection (the torque rows keep P's row zero: hard). The rows of C keep their
        meaning, so their multipliers are the hard QP's (exactness: if ρ > ‖z*‖∞ and the
        hard QP is feasible, t = 0 and the solutions agree). Built fresh and cold-started at
        each call (the hard QP's multipliers do not fit a softened problem, and proxqp's
        adapted penalties of a previous solve slow this one down); it runs on failures
        only, so no normal step pays for it.
        """
        H, g, A, b, C, l, u = self._data()
        self._soft_results, self.soft_violation = None, 0.0
        if not self._data_finite():
            self.iterations, self.status = 0, "NON_FINITE_QP_DATA"  # proxqp would iterate on NaN to its limits
            return False
        S = self.soft_rows
        n, n_s, n_in = H.shape[0], S.size, C.shape[0]
        n_eq = 0 if A is None else A.shape[0]
        P = sp.csc_matrix((np.ones(n_s), (S, np.arange(n_s))), shape=(n_in, n_s))
        I_s = sp.identity(n_s, format="csc")
        Cs = sp.bmat([[sp.csc_matrix(C), P, -P], [None, I_s, None], [None, None, I_s]], format="csc")
        Hs = sp.block_diag([sp.csc_matrix(H), sp.csc_matrix((2 * n_s, 2 * n_s))], format="csc")
        As = None if A is None else sp.hstack([sp.csc_matrix(A), sp.csc_matrix((n_eq, 2 * n_s))], format="csc")
        gs = np.concatenate([g, np.full(2 * n_s, float(penalty))])
        ls = np.concatenate([l, np.zeros(2 * n_s)])
        us = np.concatenate([u, np.full(2 * n_s, _INF)])
        n_var, n_rows = n + 2 * n_s, n_in + 2 * n_s
        if isinstance(H, np.ndarray):
            qp = proxsuite.proxqp.dense.QP(n_var, n_eq, n_rows, False)
            Hs, Cs = Hs.toarray(), Cs.toarray()
            As = None if As is None else As.toarray()
        else:
            qp = proxsuite.proxqp.sparse.QP(n_var, n_eq, n_rows)
        self._configure(qp)
        # Its own limits, within the live solver's (set_options, a step's budget).
        qp.settings.max_iter = min(self._qp.settings.max_iter, SOFT_QP_MAX_ITERATIONS)
        qp.settings.max_iter_in = min(self._qp.settings.max_iter_in, SOFT_QP_MAX_INNER_ITERATIONS)
        qp.settings.initial_guess = _COLD
        qp.init(Hs, gs, As, None if A is None else b, Cs, ls, us)
        qp.solve()
        res = qp.results
        self.iterations, self.status = res.info.iter, res.info.status
        if res.info.status != _SOLVED or not np.isfinite(res.x).all():
            return False
        self._soft_results = SimpleNamespace(x=res.x[:n].copy(), y=res.y.copy(), z=res.z[:n_in].copy(),
                                             info=res.info)
        t = res.x[n: n + n_s] - res.x[n + n_s:]
        self.soft_violation = float(np.abs(t).max(initial=0.0))
        return True

    @property
    def results(self) -> Any:
        """The last solve's results (x, y, z, info): proxqp's, or :meth:`solve_soft`'s."""
        return self._qp.results if self._soft_results is None else self._soft_results

    # -- after the feedback --------------------------------------------------------------
    @abstractmethod
    def commit(self, d0: np.ndarray, affine: bool) -> None:
        """Fold the feedback's solution at δ0 (the affine map's if ``affine``, else proxqp's)
        into the iterate w (and Y for the exact Hessian, and the warm start)."""

    def shift(self) -> None:
        """Move the warm start one interval forward (with the iterate): a zero primal step,
        each stage's multipliers from the next stage (the last kept)."""
        if not self.warm_start:
            return
        self.warm_x[:] = 0.0
        np.take(self.warm_y, self._y_shift, out=self._y_tmp)
        self.warm_y[:] = self._y_tmp
        np.take(self.warm_z, self._z_shift, out=self._z_tmp)
        self.warm_z[:] = self._z_tmp

    def clear_warm_start(self) -> None:
        """Forget the warm start (the next solve without prediction starts cold) and the
        solver's state: the next :meth:`load` initialises proxqp anew. Its augmented-
        Lagrangian penalties adapt during a solve and persist through ``update``; after a
        failed solve (an infeasible QP drives them to extremes) a later, feasible QP can then
        take hundreds of thousands of inner iterations (seconds) instead of a few."""
        self.warm_x[:] = 0.0
        self.warm_y[:] = 0.0
        self.warm_z[:] = 0.0
        self._qp_initialised = False

    def set_options(self, **settings: Any) -> None:
        """Change proxqp settings (e.g. ``max_iter=1``, ``eps_abs=1e-6``) of the live solver."""
        for key, value in settings.items():
            if not hasattr(self._qp.settings, key):
                raise ProblemError(f"proxqp has no setting '{key}'")
            setattr(self._qp.settings, key, value)
            if key in ("max_iter", "max_iter_in"):  # the limits a budget caps
                setattr(self, key, int(value))

    def budget(self, iterations: float | None) -> None:
        """Cap the next solves (hard and soft) at about ``iterations`` proxqp inner iterations
        (what the rest of a step's time budget allows), or lift the cap (None): outer and
        inner limits of about √iterations each, at least :data:`BUDGET_MIN_ITERATIONS` and
        :data:`BUDGET_MIN_INNER_ITERATIONS`, at most the configured ``max_iter`` and
        ``max_iter_in``. The worst case of a solve is their product: about ``iterations``."""
        if iterations is None:
            outer, inner = self.max_iter, self.max_iter_in
        else:
            inner = int(min(self.max_iter_in, max(BUDGET_MIN_INNER_ITERATIONS, math.sqrt(max(iterations, 0.0)))))
            outer = int(min(self.max_iter, max(BUDGET_MIN_ITERATIONS, iterations / inner)))
        settings = self._qp.settings
        settings.max_iter, settings.max_iter_in = outer, inner

    # -- for the implementations ---------------------------------------------------------
    def _configure(self, qp: Any) -> Any:
        """proxqp's settings of the RTI: absolute tolerance only, quiet, no timings, and a
        bound on the inner iterations (proxqp's default, 1500 per outer iteration, let one
        ill-conditioned QP of panda take 1.5 million iterations and minutes)."""
        s = qp.settings
        s.eps_abs = self.eps_abs
        s.eps_rel = 0.0
        s.max_iter = self.max_iter
        s.max_iter_in = self.max_iter_in
        s.verbose = False
        s.compute_timings = False
        return qp

    def _warm_start_buffers(self, n: int, n_eq: int, n_in: int) -> None:
        """Primal (n), equality (n_eq) and inequality (n_in) warm start, zero."""
        self.warm_x, self.warm_y, self.warm_z = np.zeros(n), np.zeros(n_eq), np.zeros(n_in)
        self._y_tmp, self._z_tmp = np.zeros(n_eq), np.zeros(n_in)

    def _keep_multipliers(self, res: Any) -> None:
        if self.warm_start:
            self.warm_y[:] = res.y
            self.warm_z[:] = res.z


def stage_shift(N: int, per_stage: int) -> np.ndarray:
    """Shift map of N stage blocks of ``per_stage`` rows: block k takes block k + 1, the last is kept."""
    idx = np.arange(N * per_stage) + per_stage
    idx[idx >= N * per_stage] -= per_stage
    return idx
