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

The implementations: :class:`~mpc.rti.condensed.CondensedQP` (states eliminated, proxqp's
dense solver) and :class:`~mpc.rti.sparse.SparseQP` (stage-wise, proxqp's sparse solver).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np
import proxsuite

from ..exceptions import ProblemError
from ..problem import OptimalControlProblem

_SOLVED = proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
_FROM_PREVIOUS = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
_WARM = proxsuite.proxqp.InitialGuess.WARM_START
_COLD = proxsuite.proxqp.InitialGuess.EQUALITY_CONSTRAINED_INITIAL_GUESS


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
            :meth:`solve`.
    """

    form: str = ""
    numpy_condensing: bool = False
    supports_affine: bool = False

    def __init__(self, problem: OptimalControlProblem, w: np.ndarray, Y: np.ndarray, *, hessian: str,
                 warm_start: bool, eps_abs: float, max_iter: int):
        self.problem = problem
        self.nx, self.nu, self.N = problem.nx, problem.nu, problem.steps
        self.nz = self.nx + self.nu
        self.w, self.Y = w, Y
        self.hessian, self.warm_start = hessian, bool(warm_start)
        self.eps_abs, self.max_iter = float(eps_abs), int(max_iter)
        self.terminal_eq = problem.terminal == "equality"
        self.u0_step = slice(0, self.nu)
        self.iterations, self.status = 0, None
        self._qp_initialised = False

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
        guess (exact when none is active, one iteration instead of two).
        """
        qp = self._qp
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
        return info.status == _SOLVED

    @property
    def results(self) -> Any:
        """proxqp's results of the last solve (x, y, z, info)."""
        return self._qp.results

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
        """Forget the warm start (the next solve without prediction starts cold)."""
        self.warm_x[:] = 0.0
        self.warm_y[:] = 0.0
        self.warm_z[:] = 0.0

    def set_options(self, **settings: Any) -> None:
        """Change proxqp settings (e.g. ``max_iter=1``, ``eps_abs=1e-6``) of the live solver."""
        for key, value in settings.items():
            if not hasattr(self._qp.settings, key):
                raise ProblemError(f"proxqp has no setting '{key}'")
            setattr(self._qp.settings, key, value)

    # -- for the implementations ---------------------------------------------------------
    def _configure(self, qp: Any) -> Any:
        """proxqp's settings of the RTI: absolute tolerance only, quiet, no timings."""
        s = qp.settings
        s.eps_abs = self.eps_abs
        s.eps_rel = 0.0
        s.max_iter = self.max_iter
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
