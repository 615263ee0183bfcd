r"""The RTI's recovery from a failed QP: re-linearise at the measured state, solve the soft QP.

:class:`Recovery` is the part of :class:`~mpc.rti.controller.RTIController` that runs only
when a QP fails: :meth:`Recovery._recover` (a failed feedback QP), :meth:`Recovery._soft_step`
(a failed SQP iteration of the initial solve) and :meth:`Recovery._reinitialise` (the
iterate moved to the measurement). It reads and writes the controller's iterate, QP and
records; it is not used on its own.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np

from mpc.transcription import guesses

__all__ = ["Recovery"]

logger = logging.getLogger("mpc.rti.controller")


class Recovery:
    """The recovery methods of the RTI controller (a mixin: the controller's attributes
    ``w``, ``Y``, ``qp``, ``problem``, ``budget``, ``recovery``, ``soft_penalty``, ... are
    its state)."""

    w: np.ndarray
    Y: np.ndarray
    qp: Any
    problem: Any
    budget: Any
    recovery: str
    soft_penalty: float
    t: float

    def _recover(self, y: np.ndarray, u_plan: np.ndarray) -> tuple[np.ndarray, bool, str, int]:
        r"""A failed feedback QP: re-linearise at the measured state, solve the softened QP.

        The QP was linearised along the previous plan, whose states start at the predicted
        x̄₀; after a jump (or a wild measurement) δ0 = y − x̄₀ is far outside the region where
        that linearisation holds, and its constraints are infeasible although the NLP at y
        is not. So the iterate is re-initialised at the measurement: x̄₀ = y and
        x̄_{k+1} = F(x̄_k, ū_k) (the plan's torques simulated from y, zero defects), the QP is
        linearised there (δ0 = 0) and solved with its state rows softened by the exact L1
        penalty (:meth:`~mpc.rti.qp.RTIQP.solve_soft`): that is the re-linearised QP's own
        solution when it is feasible, and the least-violating torques when not.

        If even the re-linearised QP is infeasible (no admissible torque keeps the predicted
        states inside their bounds: the measured state is outside the feasible set), the
        first such sample is treated as a possible measurement outlier: the shifted
        previous plan's torque is applied and the iterate is kept. A second consecutive one
        is a real state: the soft QP's torque is applied. So at most one sample of the
        previous plan is applied in a row, and no torque is held while the QPs fail. The
        one exception: proxqp fails on the soft QP (always feasible; only its iteration
        limit, or a linearisation outside the model's domain, i.e. non-finite data,
        stops it); then the shifted previous plan is applied and the iterate is kept.

        Returns (torque (N m), success, status, QP iterations); success is False only when
        the shifted previous plan was applied.
        """
        base = f"QP failed ({self.last_qp_status})"
        if self.recovery == "none":
            logger.warning("t = %.2f s: %s; applying the shifted previous plan", self.t, base)
            return u_plan, False, base + ": applied the shifted previous plan", 0
        np.copyto(self._w_saved, self.w)
        np.copyto(self._Y_saved, self.Y)
        self._reinitialise(y)
        self._d0[:] = 0.0  # the QP's δ0 = y − x̄₀ is now zero
        self.qp.linearise()
        self.qp.load()
        self.qp.embed(self._d0)
        self._prepared = self._predicted = self._affine_ready = False
        self._loaded = True
        solved = self._solve_soft()
        iters = self.qp.iterations
        viol = self.qp.soft_violation
        feasible = solved and viol <= self._feas_tol
        if solved and (feasible or self._infeasible_samples >= 1):
            self._infeasible_samples = 0 if feasible else self._infeasible_samples + 1
            u = np.add(self._w_u0, self.qp.results.x[self.qp.u0_step], out=self._u_new)
            self._pending, self._pending_affine = True, False
            if feasible:  # the recovery worked as designed: the record says so, the log only informs
                status = f"{base}: recovered by the QP re-linearised at the measured state"
                logger.info("t = %.2f s: %s", self.t, status)
            else:
                status = (f"{base}: the measured state is outside the re-linearised QP's feasible set; "
                          f"applied the soft-constrained QP (largest violation {viol:.2g})")
                logger.warning("t = %.2f s: %s", self.t, status)
            return self._torque(u), True, status, iters
        # The first infeasible sample in a row: one sample of the previous plan, and the
        # previous iterate back (an outlier must not move it). Later ones get here only if
        # the soft QP failed (it is always feasible: only proxqp's iteration limit or a
        # linearisation outside the model's domain, i.e. non-finite data, stop it): the
        # previous iterate back too, a non-finite one must not reach the next QP.
        np.copyto(self.w, self._w_saved)
        np.copyto(self.Y, self._Y_saved)
        self._infeasible_samples += 1
        self._pending = False
        self._loaded = False
        why = (f"the measured state is outside the re-linearised QP's feasible set (largest violation {viol:.2g})"
               if solved else f"the soft-constrained QP failed too ({self.qp.status})")
        status = f"{base}: applied the shifted previous plan; {why}"
        logger.warning("t = %.2f s: %s", self.t, status)
        return u_plan, False, status, iters

    def _soft_step(self) -> bool:
        """The loaded QP solved with its state rows softened (:meth:`~mpc.rti.qp.RTIQP.solve_soft`),
        as the step of an SQP iteration whose hard QP failed; True if proxqp solved it."""
        self.qp.load()
        self.qp.embed(self._d0)
        self._loaded = True
        if not self._solve_soft():
            return False
        self._pending, self._pending_affine = True, False
        return True

    def _reinitialise(self, y: np.ndarray) -> None:
        """The iterate's states replaced by its torques simulated from the measured state y
        (x̄₀ = y, x̄_{k+1} = F(x̄_k, ū_k)); the warm start is dropped. If that simulation
        leaves the model's domain (non-finite states, e.g. a parallel robot driven out of
        its workspace), the states are the problem's interpolation guess from y instead."""
        self._pending = False
        self.w[: self.nx] = y
        self._rollout()
        X = self._rollout.outputs[0]
        if math.isfinite(X.sum()):
            self.w[self._w_x1N] = X
        else:
            logger.info("t = %.2f s: the plan's torques from the measured state leave the model's domain; "
                        "re-initialising the states by interpolation", self.t)
            guess = guesses.initial_guess(self.problem, "interpolation", y)
            self.w[self._w_x1N] = guess[self._w_x1N]
        self.qp.clear_warm_start()

    def _solve_soft(self) -> bool:
        """The loaded QP's soft solve (:meth:`~mpc.rti.qp.RTIQP.solve_soft`), within the budget."""
        return self.budget.solve(self.qp, lambda: self.qp.solve_soft(self.soft_penalty), "soft")
