"""Explicit one-step integrators (numeric or CasADi) and a tight-tolerance ODE simulation.

``f(x, u)`` is a state derivative; the steps work on NumPy arrays and on CasADi
expressions alike, so the same code transcribes an OCP and replays its controls.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from .exceptions import ParameterError, PinmpcError
from .validation import as_int, check_count

__all__ = ["BYTES_PER_INSTRUCTION", "INTEGRATORS", "MAX_GRAPH_INSTRUCTIONS", "MAX_SUBSTEPS", "SimulatedTrajectory",
           "discrete_dynamics", "euler_step", "integrator_step", "rk4_step", "simulate"]

#: Most integrator steps per interval or sampling period: steps of a ten-thousandth of the
#: period resolve far more than a rigid robot's fastest motion at any period a controller
#: samples; beyond it the count is a typo, and the steps' cost grows without a gain.
MAX_SUBSTEPS = 10_000
#: Largest expression graph :func:`discrete_dynamics` unrolls (the instructions of f times
#: its evaluations, ``substeps`` times the integrator's stages): beyond it the graph takes
#: gigabytes and minutes to build, and its generated C more to compile.
MAX_GRAPH_INSTRUCTIONS = 5_000_000
#: Memory of one instruction of a CasADi expression graph (bytes), for the estimate in the
#: refusal's message.
BYTES_PER_INSTRUCTION = 100.0
#: Evaluations of f per step of each integrator.
_STAGES = {"euler": 1, "rk4": 4}

Dynamics = Callable[[Any, Any], Any]


def euler_step(f: Dynamics, x: Any, u: Any, dt: float) -> Any:
    """Explicit Euler: x⁺ = x + dt f(x, u)."""
    return x + dt * f(x, u)


def rk4_step(f: Dynamics, x: Any, u: Any, dt: float) -> Any:
    """Classical 4th-order Runge-Kutta with u held constant over the step."""
    k1 = f(x, u)
    k2 = f(x + 0.5 * dt * k1, u)
    k3 = f(x + 0.5 * dt * k2, u)
    k4 = f(x + dt * k3, u)
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


INTEGRATORS: dict[str, Callable[[Dynamics, Any, Any, float], Any]] = {
    "euler": euler_step,
    "rk4": rk4_step,
}


def integrator_step(name: str) -> Callable[[Dynamics, Any, Any, float], Any]:
    """The step function called ``name`` ('euler' or 'rk4')."""
    try:
        return INTEGRATORS[name]
    except KeyError:
        raise ParameterError(f"unknown integrator '{name}': choose one of {sorted(INTEGRATORS)}") from None


def discrete_dynamics(f: ca.Function, integrator: str, substeps: int) -> ca.Function:
    """x⁺ = F(x, u, dt): ``substeps`` steps of the named integrator with u held.

    F is an SX Function when f is one, else an MX Function calling f (e.g. compiled C
    loaded with ``casadi.external``, which SX cannot call).
    """
    step = integrator_step(integrator)
    substeps = as_int(substeps, "substeps", minimum=1)
    check_count(substeps, MAX_SUBSTEPS, f"{integrator} substeps per interval", advice="more intervals instead")
    # An external (compiled) f is one call in the graph however large its C.
    each = f.n_instructions() if f.is_a("SXFunction") or f.is_a("MXFunction") else 1
    size = max(1, each) * _STAGES[integrator] * substeps
    check_count(size, MAX_GRAPH_INSTRUCTIONS, f"the graph of {substeps} {integrator} substeps of "
                f"'{f.name()}' ({each} instructions each evaluation) in instructions",
                bytes_each=BYTES_PER_INSTRUCTION, advice="fewer substeps, with more intervals (pinmpc: --steps)")
    sym = ca.SX.sym if f.is_a("SXFunction") else ca.MX.sym
    x = sym("x", f.size1_in(0))
    u = sym("u", f.size1_in(1))
    dt = sym("dt")
    h = dt / substeps
    xn = x
    for _ in range(substeps):
        xn = step(lambda xx, uu: f(xx, uu), xn, u, h)
    return ca.Function("F", [x, u, dt], [xn], ["x", "u", "dt"], ["x_next"])


@dataclass
class SimulatedTrajectory:
    """A simulated trajectory: times t (N,), states x (N, nx)."""

    t: np.ndarray
    x: np.ndarray


def simulate(
    f: Callable[[float, np.ndarray], np.ndarray],
    x0: np.ndarray,
    t_final: float,
    *,
    t_eval: np.ndarray | None = None,
    rtol: float = 1e-11,
    atol: float = 1e-11,
    method: str = "DOP853",
) -> SimulatedTrajectory:
    """Integrate ẋ = f(t, x) from x0 over [0, t_final] with an adaptive high-order method."""
    if not t_final > 0:
        raise ParameterError(f"t_final must be positive, got {t_final}")
    sol = solve_ivp(f, (0.0, float(t_final)), np.asarray(x0, dtype=np.float64), method=method,
                    t_eval=t_eval, rtol=rtol, atol=atol)
    if not sol.success:
        raise PinmpcError(f"simulation failed: {sol.message}")
    return SimulatedTrajectory(t=sol.t, x=sol.y.T)
