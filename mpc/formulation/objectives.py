r"""Objectives of optimal control, as integrands l(x, u) of J = ∫ l dt.

Each objective is data and owns its facts: the integrand (:meth:`Objective.stage_cost`,
symbolic or numeric), its least-squares residual r with l = ‖r‖² where it has one
(:meth:`Objective.residual`; Gauss-Newton Hessians and the RTI use it), and whether the
horizon must be free. :class:`~mpc.transcription.multiple_shooting.MultipleShooting` integrates l with the
rectangle rule over the shooting intervals. ``x`` = (q, v) is the state, ``u`` the input
(N m), ``ref`` the node's references (:class:`StageReference`: the state reference, the
input reference, the task reference; a bare vector is the state reference with u_ref = 0),
``nq`` the number of positions.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import casadi as ca
import numpy as np

from mpc.exceptions import ProblemError

__all__ = ["LQR", "OBJECTIVES", "MinTime", "MinTimeEnergy", "Objective", "StageReference", "Tracking",
           "objective_from_name", "psd_sqrt", "stage_reference"]


def psd_sqrt(M: np.ndarray, name: str) -> np.ndarray:
    """S with SᵀS = M for a symmetric positive semi-definite M (ProblemError otherwise)."""
    M = 0.5 * (M + M.T)
    lam, V = np.linalg.eigh(M)
    if lam.min() < -1e-10 * max(1.0, abs(lam.max())):
        raise ProblemError(f"{name} must be positive semi-definite, its smallest eigenvalue is {lam.min():.3g}")
    return (V * np.sqrt(np.clip(lam, 0.0, None))) @ V.T


class StageReference(NamedTuple):
    """The references an objective reads at one node (CasADi expressions or numbers):
    x the state reference (nx), u the input reference (nu, N m), task the task
    reference (:attr:`Objective.task_size`)."""

    x: Any
    u: Any
    task: Any


def stage_reference(ref: Any, nu: int) -> StageReference:
    """A :class:`StageReference`; a bare vector is a state reference with u_ref = 0."""
    if isinstance(ref, StageReference):
        return ref
    return StageReference(ref, ca.DM.zeros(nu), ca.DM.zeros(0))


@dataclass(frozen=True)
class Objective:
    """Base class: ``stage_cost(x, u, ref, nq)`` is the integrand; ``residual`` its
    least-squares form (None: it has none); ``needs_free_time`` says whether the horizon
    must be a decision variable; ``task_size`` the length of its task reference (0: it
    tracks the state reference only)."""

    needs_free_time = False
    #: Whether l = ‖r‖² with r = :meth:`residual` (the Gauss-Newton Hessian 2 J_rᵀ J_r applies).
    least_squares = False
    task_size = 0
    name = "objective"

    def stage_cost(self, x: Any, u: Any, ref: Any, nq: int) -> Any:
        raise NotImplementedError

    def residual(self, x: Any, u: Any, ref: Any, nq: int) -> Any | None:
        """r(x, u) with l(x, u) = ‖r‖² (CasADi expression), or None when l is not a sum of squares."""
        return None

    def weighted_stage_cost(self, x: Any, u: Any, ref: Any, nq: int, weights: Any = None) -> Any:
        """l with the least-squares rows weighted, Σ_i w_i r_i² (w: run-time parameters,
        :mod:`mpc.formulation.references`); the plain :meth:`stage_cost` without weights or residual."""
        r = self.residual(x, u, ref, nq) if weights is not None and self.least_squares else None
        if r is None or weights.shape[0] == 0:
            return self.stage_cost(x, u, ref, nq)
        return ca.sumsqr(ca.sqrt(weights) * r)

    def residual_size(self, nx: int, nu: int, nq: int) -> int:
        """Rows of :meth:`residual` (0 without one)."""
        if not self.least_squares:
            return 0
        x, u = ca.SX.sym("x", nx), ca.SX.sym("u", nu)
        ref = StageReference(ca.SX.sym("xr", nx), ca.SX.sym("ur", nu), ca.SX.sym("yr", self.task_size))
        r = self.residual(x, u, ref, nq)
        return 0 if r is None else int(r.shape[0])

    def task_reference(self) -> np.ndarray:
        """The task reference the objective was given (task_size,), e.g. a frame target."""
        return np.zeros(self.task_size)

    def task_error(self, x: Any, task_ref: Any, nq: int) -> Any | None:
        """The task's residual at a state (zero on the task), or None without a task."""
        return None

    def terminal_residual(self, x: Any, ref: Any, nq: int) -> Any | None:
        """The objective's own part of the terminal cost's residual (None: none)."""
        return None

    def stage_cost_values(self, X: np.ndarray, U: np.ndarray, xf: np.ndarray, nq: int,
                          u_ref: np.ndarray | None = None, task: np.ndarray | None = None) -> np.ndarray:
        """l(x_k, u_k) for states X (K, nx) and inputs U (K, nu), as a float64 (K,) array;
        references xf (nx,) or (K, nx), u_ref (nu,) or (K, nu) (default 0), task likewise."""
        X, U = np.atleast_2d(np.asarray(X, dtype=np.float64)), np.atleast_2d(np.asarray(U, dtype=np.float64))
        K, nx, nu = X.shape[0], X.shape[1], U.shape[1]
        if U.shape[0] != K:
            raise ProblemError(f"stage_cost_values needs as many states as inputs, got {K} and {U.shape[0]}")
        if K == 0:
            return np.zeros(0)
        rows = [np.broadcast_to(np.asarray(a, dtype=np.float64), (K, n)).T
                for a, n in ((xf, nx), (np.zeros(nu) if u_ref is None else u_ref, nu),
                             (self.task_reference() if task is None else task, self.task_size))]
        x, u = ca.SX.sym("x", nx), ca.SX.sym("u", nu)
        xr, ur, yr = ca.SX.sym("xr", nx), ca.SX.sym("ur", nu), ca.SX.sym("yr", self.task_size)
        ell = ca.Function("l", [x, u, xr, ur, yr], [self.stage_cost(x, u, StageReference(xr, ur, yr), nq)])
        return np.array(ell.map(K)(X.T, U.T, *rows), dtype=np.float64).reshape(-1)


@dataclass(frozen=True)
class Tracking(Objective):
    """l = w ‖q − q_f‖² + Σ_i r_i (u_i − u_ref,i)² (J = ∫ l dt; rad² s after integration).

    ``torque_weight`` r (N⁻² m⁻², a number or one per input; the seed's: 0) regularises
    the torques: without it, torques that do not change q's cost (a redundant arm's, or
    any once the motion is saturated) are not determined and interior-point solvers
    crawl; the any-robot presets give a small Bryson-scaled one."""

    weight: float = 1.0
    torque_weight: Any = 0.0
    name = "tracking"
    least_squares = True

    def __post_init__(self) -> None:
        if not (np.isfinite(self.weight) and self.weight >= 0):
            raise ProblemError(f"tracking weight must be finite and >= 0, got {self.weight}")
        r = np.atleast_1d(np.asarray(self.torque_weight, dtype=np.float64))
        if not (np.all(np.isfinite(r)) and np.all(r >= 0)):
            raise ProblemError(f"tracking torque_weight must be finite and >= 0, got {self.torque_weight}")

    def _torque_scale(self, nu: int) -> np.ndarray:
        return np.sqrt(np.broadcast_to(np.asarray(self.torque_weight, dtype=np.float64), (nu,)))

    def stage_cost(self, x, u, ref, nq):
        return ca.sumsqr(self.residual(x, u, ref, nq))

    def residual(self, x, u, ref, nq):
        ref = stage_reference(ref, u.shape[0])
        r = float(np.sqrt(self.weight)) * (x[:nq] - ref.x[:nq])
        s = self._torque_scale(u.shape[0])
        return r if not np.any(s) else ca.vertcat(r, ca.DM(s) * (u - ref.u))


@dataclass(frozen=True)
class LQR(Objective):
    """l = δxᵀ Q δx + δuᵀ R δu with δx = x − x_ref, δu = u − u_ref (seed: Q = I₄, R = I₂,
    u_ref = 0, u in N m)."""

    Q: Any = None
    R: Any = None
    name = "lqr"
    least_squares = True

    def matrices(self, nx: int, nu: int) -> tuple[np.ndarray, np.ndarray]:
        Q = np.eye(nx) if self.Q is None else np.atleast_2d(np.asarray(self.Q, dtype=np.float64))
        R = np.eye(nu) if self.R is None else np.atleast_2d(np.asarray(self.R, dtype=np.float64))
        if Q.shape == (1, nx):
            Q = np.diag(Q[0])
        if R.shape == (1, nu):
            R = np.diag(R[0])
        if Q.shape != (nx, nx) or R.shape != (nu, nu):
            raise ProblemError(f"LQR needs Q of shape ({nx}, {nx}) and R of shape ({nu}, {nu}), got {Q.shape}, {R.shape}")
        if not (np.all(np.isfinite(Q)) and np.all(np.isfinite(R))):
            raise ProblemError("LQR needs finite Q and R")
        if np.linalg.eigvalsh(0.5 * (Q + Q.T)).min() < 0 or np.linalg.eigvalsh(0.5 * (R + R.T)).min() <= 0:
            raise ProblemError("LQR needs Q positive semi-definite and R positive definite")
        return Q, R

    def stage_cost(self, x, u, ref, nq):
        Q, R = self.matrices(x.shape[0], u.shape[0])
        ref = stage_reference(ref, u.shape[0])
        dx, du = x - ref.x, u - ref.u
        return ca.bilin(ca.DM(Q), dx, dx) + ca.bilin(ca.DM(R), du, du)

    def residual(self, x, u, ref, nq):
        Q, R = self.matrices(x.shape[0], u.shape[0])
        ref = stage_reference(ref, u.shape[0])
        return ca.vertcat(ca.mtimes(ca.DM(psd_sqrt(Q, "Q")), x - ref.x),
                          ca.mtimes(ca.DM(psd_sqrt(R, "R")), u - ref.u))


@dataclass(frozen=True)
class MinTime(Objective):
    """l = 1: J = T, the horizon is free (time scaling t = τ T)."""

    needs_free_time = True
    name = "min-time"

    def stage_cost(self, x, u, ref, nq):
        return ca.DM(1.0)


@dataclass(frozen=True)
class MinTimeEnergy(Objective):
    """l = 1 + w uᵀu: J = T + w ∫ uᵀu dt, free horizon (seed: w = 1, u in N m)."""

    energy_weight: float = 1.0
    needs_free_time = True
    name = "min-time-energy"

    def __post_init__(self) -> None:
        if not (np.isfinite(self.energy_weight) and self.energy_weight >= 0):
            raise ProblemError(f"energy_weight must be finite and >= 0, got {self.energy_weight}")

    def stage_cost(self, x, u, ref, nq):
        return 1.0 + self.energy_weight * ca.sumsqr(u)


OBJECTIVES = {"tracking": Tracking, "lqr": LQR, "min-time": MinTime, "min-time-energy": MinTimeEnergy}


def objective_from_name(name: str, **weights: Any) -> Objective:
    """Objective by its CLI name ('tracking', 'lqr', 'min-time', 'min-time-energy')."""
    try:
        cls = OBJECTIVES[name]
    except KeyError:
        raise ProblemError(f"unknown objective '{name}': choose one of {', '.join(OBJECTIVES)}") from None
    return cls(**weights)
