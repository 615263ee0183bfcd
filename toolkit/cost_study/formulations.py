r"""The formulations of the inverse dynamics τ(q, q̇, q̈) the cost study compares.

``lagrange``, ``lagrange_jtimes``, ``lagrange_uk``
    the Euler-Lagrange equations written in CasADi (:mod:`.lagrange`).
``dalembert``
    the matrix form, M by the bridge's CRBA, C by its Coriolis matrix, G by its gravity:

    .. math::  \tau = M(q)\,\ddot q + C(q, \dot q)\,\dot q + G(q)

``newton_euler``
    Pinocchio's recursive Newton-Euler algorithm through the bridge.

Every builder takes a Pinocchio model and returns an SX Function ``tau(q, v, a)``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import casadi as ca
import pinocchio as pin

from ..symbolic import symbolic_dynamics
from .joints import state_symbols
from .lagrange import lagrange_function, uicker_kahn_function

__all__ = ["FORMULATIONS", "dalembert_function", "dalembert_torque", "newton_euler_function"]


def dalembert_torque(M: Any, C: Any, G: Any, v: Any, a: Any) -> Any:
    """τ = M q̈ + C q̇ + G (N m), on numpy arrays or CasADi expressions alike."""
    return M @ a + C @ v + G


def dalembert_function(model: pin.Model) -> ca.Function:
    """τ = M(q) q̈ + C(q, q̇) q̇ + G(q) with M, C, G from the bridge (CRBA, Coriolis, gravity)."""
    sym = symbolic_dynamics(model)
    q, v, a = state_symbols(model.nv)
    if model.nq != model.nv:
        q = ca.SX.sym("q", model.nq)
    tau = dalembert_torque(sym.crba()(q), sym.coriolis()(q, v), sym.gravity()(q), v, a)
    return ca.Function("dalembert", [q, v, a], [tau], ["q", "v", "a"], ["tau"])


def newton_euler_function(model: pin.Model) -> ca.Function:
    """τ = RNEA(q, q̇, q̈): Pinocchio's recursive Newton-Euler through the bridge."""
    return symbolic_dynamics(model).rnea()


#: name -> (builder(model) -> casadi.Function tau(q, v, a), the seed's family).
FORMULATIONS: dict[str, tuple[Callable[[pin.Model], ca.Function], str]] = {
    "lagrange": (lambda m: lagrange_function(m, "jacobian"), "lagrange"),
    "lagrange_jtimes": (lambda m: lagrange_function(m, "jtimes"), "lagrange"),
    "lagrange_uk": (uicker_kahn_function, "lagrange"),
    "dalembert": (dalembert_function, "dalembert"),
    "newton_euler": (newton_euler_function, "newton_euler"),
}
