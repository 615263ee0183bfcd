"""The Hessian and compilation policy, one place for the NLP solver and the RTI.

:func:`choose_hessian` decides 'auto' for a problem from what it measures:

* an objective that is not a sum of squares (minimum time, energy) keeps the exact
  Hessian: the Gauss-Newton one (the cost's alone) lacks the curvature its optimum needs;
* already compiled dynamics (an External) have no second derivatives: Gauss-Newton;
* otherwise the C code of the exact-Hessian NLP is generated and measured: it is chosen
  when it compiles optimised at once (at most :data:`EXACT_MAX_SOURCE_BYTES`); a larger
  one would be built at -O0 or run on CasADi's virtual machine, and the Gauss-Newton
  Hessian, with f compiled once with its Jacobian
  (:func:`~mpc.codegen.build.compiled_function`) and called at every node, is chosen. The
  size grows with f's instructions and with the substeps (the RK4 map of one interval is
  unrolled in SX). An estimate from the interval map's instructions skips the measurement
  where the C is sure to be far larger (:data:`SOURCE_BYTES_PER_INSTRUCTION`);
* without a compiler (or ``compile=False``) both run on the virtual machine: a short trial
  evaluates, at the initial guess, the second derivatives each needs per iteration (the
  Lagrangian's Hessian and the constraints' Jacobian, or the cost's Hessian and that
  Jacobian) and keeps the exact Hessian when it costs at most
  :data:`GAUSS_NEWTON_ITERATION_FACTOR` times the Gauss-Newton iteration.

The choice carries its reason and its measurements (:class:`HessianChoice`).
:func:`resolve_hessian` is the same decision from f alone (its instruction count against
:data:`LARGE_DYNAMICS_INSTRUCTIONS`), for callers without a problem.
An External (already compiled) f has first derivatives at most: it is called as it is and
refuses the exact Hessian. ``benchmarks/hessian.py`` measures the choice.
"""

from __future__ import annotations

import hashlib
import logging
import time
from dataclasses import asdict, dataclass
from typing import Any

import casadi as ca
import numpy as np

from mpc.codegen.build import BACKGROUND_MIN_BYTES, compiled_function, nlp_source
from mpc.exceptions import ProblemError
from mpc.formulation.model import DynamicModel
from mpc.formulation.problem import OptimalControlProblem
from mpc.transcription.multiple_shooting import MultipleShooting

__all__ = ["EXACT_MAX_SOURCE_BYTES", "GAUSS_NEWTON_ITERATION_FACTOR", "HESSIANS", "LARGE_DYNAMICS_INSTRUCTIONS",
           "MEASURED_BAND", "SOURCE_BYTES_PER_INSTRUCTION", "HessianChoice", "choose_hessian", "large_dynamics",
           "nlp_dynamics", "resolve_hessian", "rti_dynamics", "state_jacobian"]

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


#: The exact-Hessian NLP is chosen when its C is at most this size: gcc then builds it
#: optimised at once (larger sources are built at -O0 first,
#: :data:`~mpc.codegen.build.BACKGROUND_MIN_BYTES`).
EXACT_MAX_SOURCE_BYTES = BACKGROUND_MIN_BYTES
#: Bytes of exact-Hessian NLP C per instruction of one interval's map F times its Hessian's
#: columns nx + nu: a lower estimate (the C also grows with N), for skipping the measurement.
SOURCE_BYTES_PER_INSTRUCTION = 200
#: The C is generated and measured when the estimate is at most this multiple of
#: :data:`EXACT_MAX_SOURCE_BYTES` (beyond it, generating takes seconds and says no).
MEASURED_BAND = 2
#: On the virtual machine, how many times the exact Hessian's iteration may cost the
#: Gauss-Newton one's and still be chosen (Gauss-Newton converges linearly: more iterations).
GAUSS_NEWTON_ITERATION_FACTOR = 1.5


@dataclass(frozen=True)
class HessianChoice:
    """The Hessian an :class:`~mpc.nlp.solver.OCPSolver` uses, and why.

    Attributes:
        hessian: 'exact' or 'gauss-newton'.
        reason: one line: what decided it.
        requested: what was asked ('auto', 'exact', 'gauss-newton').
        source_bytes: measured size of the exact-Hessian NLP's C (None: not generated).
        estimated_bytes: the estimate from the interval map's instructions (None: not made).
        trial_s: the short trial on the virtual machine, seconds per evaluation of what an
            iteration of each needs ({'exact': ..., 'gauss-newton': ...}; None: no trial).
    """

    hessian: str
    reason: str
    requested: str = "auto"
    source_bytes: int | None = None
    estimated_bytes: int | None = None
    trial_s: dict[str, float] | None = None

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def _estimate(ms: MultipleShooting) -> int:
    """A lower estimate of the exact-Hessian NLP's C (bytes): :data:`SOURCE_BYTES_PER_INSTRUCTION`
    times (nx + nu) times the instructions of one interval's map F (``substeps`` integrator
    steps of f, unrolled)."""
    return int(SOURCE_BYTES_PER_INSTRUCTION * (ms.problem.nx + ms.problem.nu) * ms.F.n_instructions())


# Measured sizes by the NLP's serialised graph: a problem built again is not generated again.
_measured: dict[str, int] = {}


def _exact_source_bytes(ms: MultipleShooting) -> int | None:
    """Size of the exact-Hessian NLP's C (None: the temporary folder cannot take it)."""
    nlp = ms.nlp
    key = hashlib.sha256(ca.Function("nlp", [nlp["x"], nlp["p"]], [nlp["f"], nlp["g"]]).serialize().encode()
                         ).hexdigest()
    if key not in _measured:
        solver = ca.nlpsol("measure", "ipopt", nlp, {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes"})
        try:
            _measured[key] = len(nlp_source(solver, "measure_nlp"))
        except OSError:
            return None
    return _measured[key]


def _evaluation_time(fn: ca.Function, *args: Any) -> float:
    """Seconds of one evaluation (the faster of two: the first allocates)."""
    best = np.inf
    for _ in range(2):
        start = time.perf_counter()
        fn(*args)
        best = min(best, time.perf_counter() - start)
    return float(best)


def _trial(ms: MultipleShooting) -> dict[str, float]:
    """Seconds per evaluation, on the virtual machine at the initial guess, of what one
    iteration needs beyond the functions both share: exact, the Lagrangian's Hessian and the
    constraints' Jacobian; Gauss-Newton, the cost's Hessian and that Jacobian."""
    pb = ms.problem
    w, p, f, g = ms.nlp["x"], ms.nlp["p"], ms.nlp["f"], ms.nlp["g"]
    lam = ca.MX.sym("lam_g", g.shape[0])
    w0 = ms.initial_guess("interpolation", pb.x0, pb.xf)
    p0 = ms.parameters(pb.x0, pb.xf, 1.0)
    J = ca.Function("jac_g", [w, p], [ca.jacobian(g, w)])
    H = ca.Function("hess_l", [w, p, lam], [ca.triu(ca.hessian(f + ca.dot(lam, g), w)[0])])
    Hf = ca.Function("hess_f", [w, p], [ca.triu(ca.hessian(f, w)[0])])
    jac = _evaluation_time(J, w0, p0)
    return {"exact": _evaluation_time(H, w0, p0, np.ones(g.shape[0])) + jac,
            "gauss-newton": _evaluation_time(Hf, w0, p0) + jac}


def choose_hessian(problem: OptimalControlProblem, hessian: str = "auto", *, solver: str | None = None,
                   compile: bool = True) -> HessianChoice:
    """The Hessian for ``problem`` and why (see the module doc): ``hessian`` as asked, checked
    (:func:`resolve_hessian`), or for 'auto' measured: the objective, the dynamics' kind, the
    size of the exact-Hessian NLP's C when it would be compiled (``compile``: a compiler is
    there and compiling is allowed), a short trial on the virtual machine when it would not."""
    f = problem.model.f
    if hessian != "auto" or solver in ("fatrop", "rti") or f.is_a("External"):
        fixed = resolve_hessian(hessian, f, solver=solver)
        if hessian != "auto":
            reason = f"asked: hessian='{hessian}'"
        elif solver == "fatrop":
            reason = "fatrop computes its own exact Hessian"
        elif solver == "rti":
            reason = "the RTI's QP is convex under Gauss-Newton without regularisation"
        else:
            reason = f"the dynamics '{f.name()}' are compiled already (an External): no second derivatives"
        return _logged(HessianChoice(fixed, reason, hessian))
    if not problem.objective.least_squares:
        return _logged(HessianChoice("exact", f"the {problem.objective.name} objective is not a sum of squares: the "
                                              "Gauss-Newton Hessian lacks its curvature"))
    ms = MultipleShooting(problem)
    estimate = _estimate(ms)
    if estimate > MEASURED_BAND * EXACT_MAX_SOURCE_BYTES:
        return _logged(HessianChoice(
            "gauss-newton", f"the exact-Hessian NLP would be over {estimate / 1e6:.0f} MB of C (estimated, "
                            f"{problem.substeps} substep(s)): too large to compile, slow on the virtual machine",
            estimated_bytes=estimate))
    size = _exact_source_bytes(ms) if compile else None
    if size is not None and size <= EXACT_MAX_SOURCE_BYTES:
        return _logged(HessianChoice("exact", f"the exact-Hessian NLP compiles optimised at once ({size / 1e6:.2f} MB "
                                              "of C)", source_bytes=size, estimated_bytes=estimate))
    if size is not None:
        return _logged(HessianChoice(
            "gauss-newton", f"the exact-Hessian NLP is {size / 1e6:.1f} MB of C (above "
                            f"{EXACT_MAX_SOURCE_BYTES / 1e6:.1f} MB: built at -O0 or not compiled, {problem.substeps} "
                            "substep(s)); f compiled once instead", source_bytes=size, estimated_bytes=estimate))
    trial = _trial(ms)  # not compiled: both on the virtual machine
    exact = trial["exact"] <= GAUSS_NEWTON_ITERATION_FACTOR * trial["gauss-newton"]
    return _logged(HessianChoice(
        "exact" if exact else "gauss-newton",
        f"not compiled: on the virtual machine an exact-Hessian iteration costs {1e3 * trial['exact']:.1f} ms of "
        f"derivatives, a Gauss-Newton one {1e3 * trial['gauss-newton']:.1f} ms", estimated_bytes=estimate,
        trial_s=trial))


def _logged(choice: HessianChoice) -> HessianChoice:
    logger.info("%s Hessian: %s", "exact" if choice.hessian == "exact" else "Gauss-Newton", choice.reason)
    return choice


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
