r"""Offset-free MPC: an input-disturbance estimate for the prediction model.

A model that is wrong (a heavier link, an unmodelled friction, a biased torque) leaves a
set-point MPC with a steady error: at rest its prediction says the target is held, the
plant says otherwise. The standard remedy is a disturbance model: the prediction model
becomes ẋ = f(x, u + d) with d (N m) a constant input disturbance, estimated from what
the prediction got wrong, and every horizon is solved with the current estimate (a
parameter of the compiled functions, :mod:`mpc.formulation.references`). At a steady state the
estimate makes prediction and plant agree, so the controller's own fixed point is the
target: no steady error (for a constant disturbance that the input can reproduce).

The estimator is a deadbeat-type observer on the one-step prediction error of the
velocities: with x̂⁺ = F(y_{k−1}, u_{k−1} + d̂) and e = y_k − x̂⁺,

.. math::  \hat d \leftarrow \hat d + \kappa\, B_v^{+} e_v,\qquad
           B_v = \Delta t\, \partial \dot v / \partial u \approx \Delta t\, M(q)^{-1}

(κ ∈ (0, 1] the gain, B_v⁺ the pseudo-inverse), clipped to the torque bounds.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from mpc.exceptions import ProblemError
from toolkit.integrators import discrete_dynamics
from toolkit.validation import as_positive, as_vector

__all__ = ["DisturbanceEstimator"]


class DisturbanceEstimator:
    """Input-disturbance estimate d̂ (nu,) from the measured states of a closed loop.

    Args:
        problem: the controller's :class:`~mpc.formulation.problem.OptimalControlProblem` (its model,
            integrator, substeps and Δt give the one-step prediction).
        gain: κ ∈ (0, 1]: 1 corrects the whole prediction error at once (fast, passes
            measurement noise on), smaller values filter it.
        dynamics: an implementation of the model's f to predict with (e.g. the compiled one).
        predict: one interval and its Jacobian, (x, ũ = u / u_max, d) -> (x⁺, [∂x⁺/∂x ∂x⁺/∂ũ])
            (the RTI's compiled ``rti_predict``): used instead of ``dynamics`` and the
            model's derivatives when given.

    Usage per sampling instant: ``d = est.update(y)`` before the controller solves,
    ``est.record(y, u)`` after it returned u.
    """

    def __init__(self, problem, gain: float = 0.5, dynamics: ca.Function | None = None,
                 predict: ca.Function | None = None):
        gain = as_positive(gain, "disturbance gain", error=ProblemError)
        if gain > 1.0:
            raise ProblemError(f"the disturbance gain must be in (0, 1], got {gain}")
        self.gain = gain
        self.nu, self.nq, self.dt = problem.nu, problem.nq, problem.dt
        self.u_max = problem.u_max
        f = problem.model.f if dynamics is None else dynamics
        x, u = ca.MX.sym("x", problem.nx), ca.MX.sym("u", problem.nu)
        F = discrete_dynamics(f, problem.integrator, problem.substeps)
        self._F = ca.Function("predict", [x, u], [F(x, u, self.dt)])
        self._derivatives = problem.model.derivatives()
        self._predict = predict
        self.d = np.zeros(self.nu)
        self._last: tuple[np.ndarray, np.ndarray] | None = None

    def reset(self) -> None:
        self.d[:] = 0.0
        self._last = None

    def record(self, y: np.ndarray, u: np.ndarray) -> None:
        """The state measured and the input applied at this instant (for the next update)."""
        self._last = (np.array(y, dtype=np.float64), np.array(u, dtype=np.float64))

    def update(self, y: np.ndarray) -> np.ndarray:
        """d̂ after the measurement y (nx,) of the state reached from the last recorded one."""
        y = as_vector(y, 2 * self.nq, "the measured state y", error=ProblemError)
        if self._last is None:
            return self.d
        x_prev, u_prev = self._last
        n = self.nq
        if self._predict is not None:
            x_next, jac = self._predict(x_prev, u_prev / self.u_max, self.d)
            x_pred = np.array(x_next).reshape(-1)
            Bv = np.array(jac)[n:, 2 * n:] / self.u_max
        else:
            ud = u_prev + self.d
            x_pred = np.array(self._F(x_prev, ud)).reshape(-1)
            Bv = self.dt * np.array(self._derivatives(x_prev[:n], x_prev[n:], ud)[2])
        e_v = y[n:] - x_pred[n:]
        step = np.linalg.lstsq(Bv, e_v, rcond=None)[0]
        if np.all(np.isfinite(step)):
            self.d = np.clip(self.d + self.gain * step, -self.u_max, self.u_max)
        return self.d
