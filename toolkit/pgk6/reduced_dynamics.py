r"""Reduced dynamics of the 6-PGK in platform coordinates q_p, and in actuator coordinates.

From Pinocchio's CRBA and non-linear effects on the tree at q = φ(q_p), v = S q̇_p
(:mod:`.kinematics`):

.. math::
    M_p = S^T M(q) S, \quad h_p = S^T\big(M(q)\,\dot S \dot q_p + \mathrm{nle}(q, S\dot q_p)\big),
    \quad M_p \ddot q_p + h_p = J_a^T \tau_a

with G_p = Sᵀ G(q) and C_p = Sᵀ M Ṡ + Sᵀ C(q, v) S (Ṁ_p − 2 C_p skew). In actuator
coordinates q̇_a = J_a q̇_p:
M_a = J_a⁻ᵀ M_p J_a⁻¹, C_a = J_a⁻ᵀ (C_p − M_p J_a⁻¹ J̇_a) J_a⁻¹, G_a = J_a⁻ᵀ G_p,
so that M_a q̈_a + C_a q̇_a + G_a = τ_a. See docs/design.md, section 'The 6-PGK parallel robot'.

Like :mod:`toolkit.dynamics`, each method returns arrays for numbers, CasADi expressions
for CasADi symbols (through the bridge's SX functions), and the CasADi Function itself
when called without a state. Units: SI (m, rad, s, kg, N, N m).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from .. import dynamics
from ..exceptions import ParameterError
from ..robot import Robot
from ..validation import as_vector
from .kinematics import PlatformKinematics, is_symbolic

__all__ = ["ActuatorDynamics", "ReducedDynamics"]


@dataclass
class ActuatorDynamics:
    """Dynamics in actuator coordinates q_a (slider positions, m): M_a q̈_a + C_a q̇_a + G_a = τ_a.

    Attributes:
        M_a: inertia (kg), (6, 6).  C_a: Coriolis/centrifugal matrix (kg/s), (6, 6).
        G_a: gravity force (N), (6,).  J_a: ∂q_a/∂q_p, (6, 6).  J_a_dot: its time derivative.
        dq_a: actuator velocities J_a q̇_p (m/s), (6,).
    """

    M_a: Any
    C_a: Any
    G_a: Any
    J_a: Any
    J_a_dot: Any
    dq_a: Any


def _solve_spd(A: Any, b: Any) -> Any:
    """A⁻¹ b for a symmetric positive-definite A (Cholesky: the smallest CasADi graph)."""
    if is_symbolic(A, b):
        R = ca.chol(A)  # Rᵀ R = A, R upper triangular
        return ca.solve(R, ca.solve(R.T, b))
    return np.linalg.solve(A, b)


def _solve(A: Any, b: Any) -> Any:
    """A⁻¹ b for a square A (numeric or CasADi)."""
    return ca.solve(A, b) if is_symbolic(A, b) else np.linalg.solve(A, b)


class ReducedDynamics(PlatformKinematics):
    """The dynamics of :class:`~.model.PGK6` in platform coordinates (a mixin over the
    tree ``tree``, set by the model's constructor)."""

    tree: Robot

    def mass_matrix(self, q_p: Any = None) -> Any:
        """M_p(q_p) = Sᵀ M(φ(q_p)) S, (6, 6) (kg, kg m, kg m²)."""
        if q_p is None:
            return self._function("mass_matrix")
        q, S, _ = self._kinematics(q_p)
        return S.T @ dynamics.mass_matrix(self.tree, q) @ S

    def nonlinear_effects(self, q_p: Any = None, dq_p: Any = None) -> Any:
        """h_p = C_p q̇_p + G_p = Sᵀ (M Ṡ q̇_p + nle(q, S q̇_p)), (6,) (N, N m)."""
        if q_p is None:
            return self._function("nonlinear_effects")
        return self.dynamics_terms(q_p, dq_p)[1]

    def gravity(self, q_p: Any = None) -> Any:
        """G_p(q_p) = Sᵀ G(φ(q_p)), (6,) (N, N m)."""
        if q_p is None:
            return self._function("gravity")
        q, S, _ = self._kinematics(q_p)
        return S.T @ dynamics.gravity(self.tree, q)

    def coriolis_matrix(self, q_p: Any = None, dq_p: Any = None) -> Any:
        """C_p = Sᵀ M Ṡ + Sᵀ C(q, v) S with C Pinocchio's Coriolis matrix of the tree, (6, 6)."""
        if q_p is None:
            return self._function("coriolis_matrix")
        q, S, Sdot = self._kinematics(q_p, dq_p, full=True)
        v = S @ dq_p if is_symbolic(q_p, dq_p) else S @ as_vector(dq_p, 6, "dq_p")
        M = dynamics.mass_matrix(self.tree, q)
        return S.T @ M @ Sdot + S.T @ dynamics.coriolis_matrix(self.tree, q, v) @ S

    def dynamics_terms(self, q_p: Any, dq_p: Any, *, with_gravity: bool = True) -> tuple[Any, Any, Any, Any]:
        """(M_p, h_p, G_p, J_a) from one kinematics evaluation (the controllers' hot path);
        G_p is None without ``with_gravity``."""
        q, S, Sdot_dq = self._kinematics(q_p, dq_p)
        sym = is_symbolic(q_p, dq_p)
        dq_p = dq_p if sym else as_vector(dq_p, 6, "dq_p")
        v = S @ dq_p
        M = dynamics.mass_matrix(self.tree, q)
        # h_p = Sᵀ (M Ṡ q̇_p + nle(q, v)) as one RNEA pass: Sᵀ RNEA(q, v, Ṡ q̇_p).
        h = S.T @ dynamics.inverse_dynamics(self.tree, q, v, Sdot_dq)
        G = S.T @ dynamics.gravity(self.tree, q) if with_gravity else None
        J = S[self.rail_q.tolist(), :] if sym else S[self.rail_q]
        return S.T @ M @ S, h, G, J

    def forward_dynamics(self, q_p: Any = None, dq_p: Any = None, tau_a: Any = None) -> Any:
        """q̈_p = M_p⁻¹ (J_aᵀ τ_a − h_p) (m/s², rad/s²) for actuator forces τ_a (N)."""
        if q_p is None:
            return self._function("forward_dynamics")
        M, h, _, J = self.dynamics_terms(q_p, dq_p, with_gravity=False)
        tau_a = tau_a if is_symbolic(tau_a, q_p) else as_vector(tau_a, 6, "tau_a")
        return _solve_spd(M, J.T @ tau_a - h)

    def inverse_dynamics(self, q_p: Any = None, dq_p: Any = None, ddq_p: Any = None) -> Any:
        """τ_a = J_a⁻ᵀ (M_p q̈_p + h_p) (N): the actuator forces that produce q̈_p."""
        if q_p is None:
            return self._function("inverse_dynamics")
        M, h, _, J = self.dynamics_terms(q_p, dq_p, with_gravity=False)
        ddq_p = ddq_p if is_symbolic(ddq_p, q_p) else as_vector(ddq_p, 6, "ddq_p")
        return _solve(J.T, M @ ddq_p + h)

    def inverse_dynamics_rnea(self, q_p: Any, dq_p: Any, ddq_p: Any) -> Any:
        """τ_a = J_a⁻ᵀ Sᵀ RNEA(φ(q_p), S q̇_p, S q̈_p + Ṡ q̇_p) (N): the recursive Newton-Euler
        form of :meth:`inverse_dynamics` (one O(n) pass on the tree instead of M and h)."""
        q, S, Sdot_dq = self._kinematics(q_p, dq_p)
        sym = is_symbolic(q_p, dq_p, ddq_p)
        if not sym:
            dq_p, ddq_p = as_vector(dq_p, 6, "dq_p"), as_vector(ddq_p, 6, "ddq_p")
        tau_p = S.T @ dynamics.inverse_dynamics(self.tree, q, S @ dq_p, S @ ddq_p + Sdot_dq)
        J = S[self.rail_q.tolist(), :] if sym else S[self.rail_q]
        return _solve(J.T, tau_p)

    def actuator_forces(self, q_p: Any, tau_p: Any) -> Any:
        """τ_a = J_a⁻ᵀ τ_p: actuator forces (N) that exert the generalized platform force τ_p."""
        if is_symbolic(q_p, tau_p):
            return ca.solve(self.actuator_jacobian(q_p).T, tau_p)
        return np.linalg.solve(self.actuator_jacobian(q_p).T, as_vector(tau_p, 6, "tau_p"))

    def actuator_dynamics(self, q_p: Any, dq_p: Any) -> ActuatorDynamics:
        """M_a, C_a, G_a (and J_a, J̇_a, q̇_a) at a platform state; numeric or CasADi."""
        q, S, Sdot = self._kinematics(q_p, dq_p, full=True)
        sym = is_symbolic(q_p, dq_p)
        dq = dq_p if sym else as_vector(dq_p, 6, "dq_p")
        rows = self.rail_q.tolist() if sym else self.rail_q
        J, Jdot = S[rows, :], Sdot[rows, :]
        M = dynamics.mass_matrix(self.tree, q)
        v = S @ dq
        Mp = S.T @ M @ S
        Cp = S.T @ M @ Sdot + S.T @ dynamics.coriolis_matrix(self.tree, q, v) @ S
        Gp = S.T @ dynamics.gravity(self.tree, q)
        if sym:
            Jinv = ca.inv(J)
        else:
            Jinv = np.linalg.inv(J)
            self._warn_if_singular(J, q_p)
        Ma = Jinv.T @ Mp @ Jinv
        Ca = Jinv.T @ (Cp - Mp @ Jinv @ Jdot) @ Jinv
        return ActuatorDynamics(M_a=Ma, C_a=Ca, G_a=Jinv.T @ Gp, J_a=J, J_a_dot=Jdot, dq_a=J @ dq)

    def state_derivative(self, x: Any, tau_a: Any) -> Any:
        """ẋ = (q̇_p, q̈_p) for x = (q_p, q̇_p) (12,)."""
        if is_symbolic(x, tau_a):
            return ca.vertcat(x[6:], self.forward_dynamics(x[:6], x[6:], tau_a))
        x = as_vector(x, 12, "x")
        return np.concatenate([x[6:], self.forward_dynamics(x[:6], x[6:], tau_a)])

    def energy(self, q_p: Any, dq_p: Any) -> tuple[float, float]:
        """(kinetic T = ½ q̇_pᵀ M_p q̇_p, potential U) of the whole mechanism (J)."""
        q, v = self.tree_state(q_p, dq_p)
        return dynamics.kinetic_energy(self.tree, q, v), dynamics.potential_energy(self.tree, q)

    # -- CasADi Functions ------------------------------------------------------------------------------
    def _function(self, which: str) -> ca.Function:
        cache = self.__dict__.setdefault("_functions", {})
        if which in cache:
            return cache[which]
        qp, dqp, u = ca.SX.sym("q_p", 6), ca.SX.sym("dq_p", 6), ca.SX.sym("tau_a", 6)
        if which == "mass_matrix":
            f = ca.Function("pgk6_M_p", [qp], [self.mass_matrix(qp)], ["q_p"], ["M_p"])
        elif which == "gravity":
            f = ca.Function("pgk6_G_p", [qp], [self.gravity(qp)], ["q_p"], ["G_p"])
        elif which == "nonlinear_effects":
            f = ca.Function("pgk6_h_p", [qp, dqp], [self.nonlinear_effects(qp, dqp)], ["q_p", "dq_p"], ["h_p"])
        elif which == "coriolis_matrix":
            f = ca.Function("pgk6_C_p", [qp, dqp], [self.coriolis_matrix(qp, dqp)], ["q_p", "dq_p"], ["C_p"])
        elif which == "forward_dynamics":
            f = ca.Function("pgk6_fd", [qp, dqp, u], [self.forward_dynamics(qp, dqp, u)], ["q_p", "dq_p", "tau_a"],
                            ["ddq_p"])
        elif which == "inverse_dynamics":
            a = ca.SX.sym("ddq_p", 6)
            f = ca.Function("pgk6_id", [qp, dqp, a], [self.inverse_dynamics(qp, dqp, a)], ["q_p", "dq_p", "ddq_p"],
                            ["tau_a"])
        elif which == "state_derivative":
            x = ca.SX.sym("x", 12)
            f = ca.Function("pgk6_f", [x, u], [self.state_derivative(x, u)], ["x", "u"], ["xdot"])
        elif which == "terms":
            M, h, G, J = self.dynamics_terms(qp, dqp)
            f = ca.Function("pgk6_terms", [qp, dqp], [M, h, G, J], ["q_p", "dq_p"], ["M_p", "h_p", "G_p", "J_a"])
        else:  # pragma: no cover - internal
            raise ParameterError(f"unknown function '{which}'")
        cache[which] = f
        return f

    def state_derivative_function(self) -> ca.Function:
        """ẋ = f(x, u), x = (q_p, q̇_p) (12,), u = τ_a (6,): an SX Function for transcription."""
        return self._function("state_derivative")

    def terms_function(self) -> ca.Function:
        """(q_p, q̇_p) → (M_p, h_p, G_p, J_a) as one SX Function."""
        return self._function("terms")
