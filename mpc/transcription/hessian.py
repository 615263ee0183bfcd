"""The Hessian and compilation policy, one place for the NLP solver and the RTI.

Dynamics ẋ = f(x, u) with more CasADi instructions than :data:`LARGE_DYNAMICS_INSTRUCTIONS`
are "large": the exact Hessian of RK4 ∘ f is then too big to compile and slow on CasADi's
virtual machine, so under ``hessian='auto'`` they get the Gauss-Newton Hessian with f
compiled once, with its Jacobian (:func:`~mpc.codegen.build.compiled_function`), and called at
every node. Small dynamics (a 2-DoF arm's ABA) keep the exact Hessian, whose NLP compiles.
An External (already compiled) f has first derivatives at most: it is called as it is and
refuses the exact Hessian. ``benchmarks/hessian.py`` measures the choice.
"""

from __future__ import annotations

import logging
from typing import Any

import casadi as ca

from mpc.codegen.build import compiled_function
from mpc.exceptions import ProblemError
from mpc.formulation.model import DynamicModel

__all__ = ["HESSIANS", "LARGE_DYNAMICS_INSTRUCTIONS", "large_dynamics", "nlp_dynamics", "resolve_hessian",
           "rti_dynamics", "state_jacobian"]

logger = logging.getLogger(__name__)

HESSIANS = ("auto", "exact", "gauss-newton")

#: Above this many instructions f counts as large (the arm's ABA has 92, UR5's 1362, the
#: 6-PGK's reduced dynamics about 9000).
LARGE_DYNAMICS_INSTRUCTIONS = 1000


def large_dynamics(f: ca.Function) -> bool:
    """Whether f is too large for exact-Hessian C code, or is already compiled (an External)."""
    return f.is_a("External") or f.n_instructions() > LARGE_DYNAMICS_INSTRUCTIONS


def resolve_hessian(hessian: str, f: ca.Function, *, solver: str | None = None) -> str:
    """'exact' or 'gauss-newton' for ``hessian`` ('auto' decides by the size of f; FATROP,
    which computes its own exact Hessian, gets 'exact' and refuses 'gauss-newton'; the RTI,
    ``solver='rti'``, gets 'gauss-newton': its one QP per sample is convex without
    regularisation and its compiled code stays small)."""
    if hessian not in HESSIANS:
        raise ProblemError(f"unknown hessian '{hessian}': choose one of {', '.join(HESSIANS)}")
    if solver == "fatrop":
        if hessian == "gauss-newton":
            raise ProblemError("fatrop takes only the exact Hessian; use hessian='exact' or the ipopt or sqp solver")
        hessian = "exact"
    if solver == "rti" and hessian == "auto":
        hessian = "gauss-newton"
    if hessian == "exact" and f.is_a("External"):
        raise ProblemError(f"hessian='exact' needs second derivatives of the dynamics; '{f.name()}' is an External "
                           "(compiled) function without them: use hessian='gauss-newton'")
    if hessian != "auto":
        return hessian
    return "gauss-newton" if large_dynamics(f) else "exact"


def state_jacobian(model: DynamicModel) -> ca.Function | None:
    r"""f's Jacobian from the model's own acceleration derivatives (a robot's: Pinocchio's
    analytic ABA derivatives), with the signature of ``f.jacobian()``; None for a model
    without them (then CasADi differentiates f).

    For ẋ = (v, a(q, v, u)): ∂ẋ/∂x = [[0, I], [∂a/∂q, ∂a/∂v]], ∂ẋ/∂u = [[0], [∂a/∂u]]. Its C is
    several times smaller than the AD of f through ABA (panda: ``benchmarks/first_solve.py``).
    """
    der = model.acceleration_derivatives
    f = model.f
    if der is None or f.is_a("External") or f.n_in() != 2 or f.n_out() != 1:
        return None
    n, nu = model.nq, model.nu
    x, u = ca.SX.sym("x", 2 * n), ca.SX.sym("u", nu)
    nominal = ca.SX.sym("out", ca.Sparsity(f.size1_out(0), f.size2_out(0)))
    _, Jqv, Ju = der(x[:n], x[n:], u)
    jx = ca.vertcat(ca.horzcat(ca.SX(n, n), ca.SX.eye(n)), Jqv)
    ju = ca.vertcat(ca.SX(n, nu), Ju)
    return ca.Function(f"jac_{f.name()}", [x, u, nominal], [jx, ju])


def nlp_dynamics(model: DynamicModel, hessian: str, compile: bool) -> tuple[ca.Function, dict[str, Any], bool]:
    """How the NLP evaluates f: (implementation, codegen info, whether to compile the NLP).

    Gauss-Newton: f compiled once with its Jacobian (for large dynamics the model's own,
    :func:`state_jacobian`, when it has them; unless f is an External already), the NLP on
    the VM around it. Exact: the NLP's C holds the dynamics, unless they are large
    (their exact-Hessian C would be too large to compile): then the NLP runs on the VM.
    """
    f = model.f
    if hessian == "gauss-newton":
        if compile and not f.is_a("External"):
            impl, info = compiled_function(f, state_jacobian(model) if large_dynamics(f) else None)
            return impl, {"compiled": False, "dynamics": info}, False
        return f, {}, False
    if compile and large_dynamics(f):
        logger.info("exact Hessian of %d-instruction dynamics: the NLP runs on CasADi's virtual machine",
                    f.n_instructions())
        return f, {"compiled": False, "reason": "dynamics too large for the exact-Hessian C code"}, False
    return f, {}, compile


def rti_dynamics(model: DynamicModel, hessian: str, compile: bool) -> tuple[ca.Function | None, dict | None, bool]:
    """How the RTI's generated code gets f: (implementation to call or None to inline it,
    info of its compiled object or None, whether the RTI functions can be compiled).

    A model with its own acceleration derivatives (a robot: Pinocchio's analytic ABA
    derivatives) is inlined: its sensitivities evaluate fastest so, and the C is split into
    translation units compiled at once (:func:`~mpc.codegen.build.generated_units`). Large
    dynamics without them are compiled once with their Jacobian and linked (inlining them
    into every RK4 sensitivity makes megabytes of C); an External is called as it is and
    keeps the RTI functions on the VM (its object cannot be linked).
    """
    f = model.f
    if f.is_a("External"):
        if hessian == "exact":
            resolve_hessian("exact", f)  # refuses it: no second derivatives
        logger.info("dynamics '%s' are an External: the RTI functions run on CasADi's virtual machine", f.name())
        return f, None, False
    if compile and hessian == "gauss-newton" and model.acceleration_derivatives is None and large_dynamics(f):
        impl, info = compiled_function(f)
        return impl, info, info["compiled"]  # not compiled (cache unwritable): nothing to link, all on the VM
    return None, None, compile
