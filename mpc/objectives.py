r"""Objectives of rest-to-rest optimal control, as integrands l(x, u) of J = ∫ l dt.

Each objective is data; :class:`~mpc.transcription.MultipleShooting` integrates it with
the rectangle rule over the shooting intervals. ``x`` = (q, v) is the state, ``u`` the
joint torque (N m), ``xf`` the target state.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from .exceptions import ProblemError


@dataclass(frozen=True)
class Objective:
    """Base class: ``stage_cost(x, u, xf)`` is the integrand; ``needs_free_time`` says whether
    the horizon must be a decision variable."""

    needs_free_time = False
    name = "objective"

    def stage_cost(self, x: Any, u: Any, xf: Any, nq: int) -> Any:
        raise NotImplementedError


@dataclass(frozen=True)
class Tracking(Objective):
    """l = w ‖q − q_f‖² (rad² s⁻¹ after integration: J = ∫ w ‖q − q_f‖² dt)."""

    weight: float = 1.0
    name = "tracking"

    def stage_cost(self, x, u, xf, nq):
        return self.weight * ca.sumsqr(x[:nq] - xf[:nq])


@dataclass(frozen=True)
class LQR(Objective):
    """l = δxᵀ Q δx + uᵀ R u with δx = x − x_f (seed: Q = I₄, R = I₂, u in N m)."""

    Q: Any = None
    R: Any = None
    name = "lqr"

    def matrices(self, nx: int, nu: int) -> tuple[np.ndarray, np.ndarray]:
        Q = np.eye(nx) if self.Q is None else np.atleast_2d(np.asarray(self.Q, dtype=np.float64))
        R = np.eye(nu) if self.R is None else np.atleast_2d(np.asarray(self.R, dtype=np.float64))
        if Q.shape == (1, nx):
            Q = np.diag(Q[0])
        if R.shape == (1, nu):
            R = np.diag(R[0])
        if Q.shape != (nx, nx) or R.shape != (nu, nu):
            raise ProblemError(f"LQR needs Q of shape ({nx}, {nx}) and R of shape ({nu}, {nu}), got {Q.shape}, {R.shape}")
        if np.linalg.eigvalsh(0.5 * (Q + Q.T)).min() < 0 or np.linalg.eigvalsh(0.5 * (R + R.T)).min() <= 0:
            raise ProblemError("LQR needs Q positive semi-definite and R positive definite")
        return Q, R

    def stage_cost(self, x, u, xf, nq):
        Q, R = self.matrices(x.shape[0], u.shape[0])
        dx = x - xf
        return ca.bilin(ca.DM(Q), dx, dx) + ca.bilin(ca.DM(R), u, u)


@dataclass(frozen=True)
class MinTime(Objective):
    """l = 1: J = T, the horizon is free (time scaling t = τ T)."""

    needs_free_time = True
    name = "min-time"

    def stage_cost(self, x, u, xf, nq):
        return ca.DM(1.0)


@dataclass(frozen=True)
class MinTimeEnergy(Objective):
    """l = 1 + w uᵀu: J = T + w ∫ uᵀu dt, free horizon (seed: w = 1, u in N m)."""

    energy_weight: float = 1.0
    needs_free_time = True
    name = "min-time-energy"

    def stage_cost(self, x, u, xf, nq):
        return 1.0 + self.energy_weight * ca.sumsqr(u)


OBJECTIVES = {"tracking": Tracking, "lqr": LQR, "min-time": MinTime, "min-time-energy": MinTimeEnergy}


def objective_from_name(name: str, **weights: Any) -> Objective:
    """Objective by its CLI name ('tracking', 'lqr', 'min-time', 'min-time-energy')."""
    try:
        cls = OBJECTIVES[name]
    except KeyError:
        raise ProblemError(f"unknown objective '{name}': choose one of {', '.join(OBJECTIVES)}") from None
    return cls(**weights)
