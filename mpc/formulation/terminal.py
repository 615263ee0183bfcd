r"""Terminal costs that bound the cost-to-go: the Riccati solution at the target.

With A, B the Jacobians of one shooting interval x⁺ = F(x, u, Δt) at (x_f, u_f), u_f the
input that holds x_f, the stage cost Δt (δxᵀQδx + δuᵀRδu) and V_f = δxᵀPδx with P the
solution of the discrete algebraic Riccati equation bound the infinite-horizon LQR
cost-to-go near x_f (quasi-infinite horizon MPC, docs/design.md, section 'The 2-DoF planar arm').
"""

from __future__ import annotations

import casadi as ca
import numpy as np
from scipy.linalg import solve_discrete_are

from mpc.exceptions import ProblemError
from mpc.formulation.objectives import LQR
from mpc.formulation.problem import OptimalControlProblem
from toolkit.integrators import discrete_dynamics

__all__ = ["riccati_terminal_weight"]


def riccati_terminal_weight(problem: OptimalControlProblem) -> np.ndarray:
    """P (nx, nx) of the discrete algebraic Riccati equation of the linearisation at x_f."""
    if not isinstance(problem.objective, LQR):
        raise ProblemError("riccati_terminal_weight needs an LQR objective (its Q and R)")
    m = problem.model
    dt = problem.dt
    xf = problem.xf
    uf = m.holding_control(xf[: m.nq])
    F = discrete_dynamics(m.f, problem.integrator, problem.substeps)
    sym = ca.SX.sym if F.is_a("SXFunction") else ca.MX.sym
    x, u = sym("x", m.nx), sym("u", m.nu)
    Fx = F(x, u, dt)
    AB = ca.Function("AB", [x, u], [ca.jacobian(Fx, x), ca.jacobian(Fx, u)])
    A, B = (np.array(M) for M in AB(xf, uf))
    Q, R = problem.objective.matrices(m.nx, m.nu)
    try:
        return solve_discrete_are(A, B, dt * Q, dt * R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ProblemError(f"no stabilising Riccati solution at the target of '{m.name}': {exc}") from None
