"""Why a solve stopped, in one line, and what to try.

The solvers' statuses (IPOPT's and the SQP method's strings, FATROP's return flag) are
classified into one of :data:`STOP_CAUSES`; a solve that did not converge is then explained
by :func:`solver_stop`: the cause with the figures of the point it stopped at (iterations,
time per iteration, constraint violation, dual infeasibility ‖∇f + Jᵀλ_g + λ_x‖∞ of the NLP
the solver sees) and what to try, the options named as in the library and in ``pinmpc``.
When the start or, for x_N = x_f, the target lies outside the state bounds, that is named
as the cause (the joint and the bound). :func:`slow_solve` says why a solve that did
converge took long.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from mpc.formulation.problem import OptimalControlProblem

__all__ = ["CHECKED_CAUSES", "FATROP_STATUSES", "SLOW_ITERATIONS", "SLOW_SOLVE_S", "STOP_CAUSES", "SolverStop",
           "classify_status", "dual_infeasibility", "fatrop_status", "outside_bounds", "slow_solve", "solver_stop"]

#: Why a solver stopped.
STOP_CAUSES = ("converged", "iteration limit", "time limit", "acceptable level", "infeasible start",
               "infeasible target", "local infeasibility", "restoration failure", "tiny step", "diverging",
               "invalid number", "step computation", "other")
#: Stops at which the plan may still be good: its checks decide (:attr:`mpc.nlp.plan.Plan.verdict`).
CHECKED_CAUSES = ("iteration limit", "time limit", "acceptable level")

#: FATROP's return flags (its IpSolverReturnFlag), in order.
FATROP_STATUSES = ("Solve_Succeeded", "MaxIterExceeded", "StopAtTinyStep", "StopAtAcceptablePoint",
                   "LocalInfeasibility", "FeasiblePointFound", "DivergingIterates", "ErrorInStepComputation",
                   "InvalidOption", "InternalError", "Unknown")

_CAUSES = {
    "Solve_Succeeded": "converged",
    "Solved_To_Acceptable_Level": "acceptable level", "StopAtAcceptablePoint": "acceptable level",
    "Maximum_Iterations_Exceeded": "iteration limit", "MaxIterExceeded": "iteration limit",
    "Maximum_WallTime_Exceeded": "time limit", "Maximum_CpuTime_Exceeded": "time limit",
    "Infeasible_Problem_Detected": "local infeasibility", "LocalInfeasibility": "local infeasibility",
    "Restoration_Failed": "restoration failure",
    "Search_Direction_Becomes_Too_Small": "tiny step", "StopAtTinyStep": "tiny step",
    "Diverging_Iterates": "diverging", "DivergingIterates": "diverging",
    "Invalid_Number_Detected": "invalid number",
    "Error_In_Step_Computation": "step computation", "ErrorInStepComputation": "step computation",
}

#: A converged solve slower than this (s) is explained (:func:`slow_solve`).
SLOW_SOLVE_S = 10.0
#: ... and called one of many iterations above this count.
SLOW_ITERATIONS = 200


#: Per cause: what happened and what to try, formatted with the solver, its status, the
#: iterations counted ("N iterations in T s"), the figures (violation, dual infeasibility),
#: the limits and, for a frame task, that its target may be out of reach.
_EXPLANATIONS = {
    "iteration limit": (
        "{solver} stopped at its iteration limit ({max_iter}; {counted}) with {figures}",
        "the constraints do not hold yet: another initial guess (pinmpc: --guess), a longer horizon (--horizon), "
        "or more iterations (max_iter, --max-iter)"),
    "iteration limit, feasible": (
        "{solver} stopped at its iteration limit ({max_iter}; {counted}) with {figures}",
        "the plan is feasible but not yet optimal: more iterations (max_iter, pinmpc: --max-iter)"),
    "time limit": (
        "{solver} stopped at its wall-time limit ({limit}; {counted}{budget_note}) with {figures}",
        "allow more time (max_wall_time, pinmpc: --max-wall-time) or fewer steps (--steps)"),
    "acceptable level": (
        "{solver} stopped at an acceptable level, not its tolerance ({counted}), with {figures}",
        "a tighter acceptable tolerance or more iterations (max_iter, pinmpc: --max-iter)"),
    "local infeasibility": (
        "{solver} found the constraints locally infeasible ({status}, {counted}; {figures})",
        "{reach}the limits do not allow the motion: a longer horizon (pinmpc: --horizon), larger torque bounds "
        "(--u-max), another start or target"),
    "restoration failure": (
        "{solver}'s restoration phase found no feasible point ({status}, {counted}; {figures})",
        "{reach}the constraints may not hold together: another initial guess (pinmpc: --guess), a longer horizon "
        "(--horizon), or another solver (--solver)"),
    "tiny step": (
        "{solver}'s search direction became too small to go on ({status}, {counted}; {figures})",
        "the problem is degenerate or badly scaled near this point: another solver (pinmpc: --solver ipopt)"),
    "diverging": (
        "{solver}'s iterates diverged ({status}, {counted}; {figures})",
        "bound the states (v_max, the joint limits) or start from another initial guess (pinmpc: --guess)"),
    "invalid number": (
        "a function of the NLP returned NaN or inf at an iterate of {solver} ({status}, {counted})",
        "the iterates left the range where the dynamics are finite: bound the states or check the model"),
    "step computation": (
        "{solver} could not compute a step ({status}, {counted}; {figures})",
        "the KKT system is singular here: another solver (pinmpc: --solver ipopt) or initial guess"),
    "other": (
        "{solver} stopped with status {status} ({counted}; {figures})",
        "another solver (pinmpc: --solver) or initial guess (--guess)"),
}


def fatrop_status(flag: Any) -> str:
    """FATROP's name for its return flag (an int)."""
    try:
        return FATROP_STATUSES[int(flag)]
    except (IndexError, TypeError, ValueError):
        return f"fatrop_return_flag_{flag}"


def classify_status(status: str, success: bool) -> str:
    """The cause (:data:`STOP_CAUSES`) of a solver status."""
    if success:
        return "converged" if _CAUSES.get(status, "converged") == "converged" else _CAUSES[status]
    cause = _CAUSES.get(status, "other")
    return "other" if cause == "converged" else cause  # a 'success' status on a non-finite plan


def dual_infeasibility(solver: ca.Function, sol: dict[str, Any], p: np.ndarray) -> float | None:
    """‖∇f + Jᵀλ_g + λ_x‖∞ at a solver's last point ``sol`` (its NLP's Lagrangian gradient,
    ``nlp_grad``, at the parameters p); None when it cannot be evaluated or is not finite."""
    try:
        out = solver.get_function("nlp_grad")(sol["x"], p, 1.0, sol["lam_g"])
    except RuntimeError:
        return None
    residual = np.array(out[2]).reshape(-1) + np.array(sol["lam_x"]).reshape(-1)
    value = float(np.max(np.abs(residual))) if residual.size else 0.0
    return value if np.isfinite(value) else None


@dataclass(frozen=True)
class SolverStop:
    """Why a solver stopped and where (a plan's :attr:`~mpc.nlp.plan.Plan.stop`).

    Attributes:
        cause: one of :data:`STOP_CAUSES`.
        reason: one line: why, with the figures ('' when it converged).
        advice: what to try ('' when it converged).
        max_iter, max_wall_time: the limits of the solve (s; None: no time limit).
        constraint_violation: max violation of the NLP's constraints g (the defects
            x_{k+1} − F(x_k, u_k), the start, the terminal condition, the path constraint).
        bound_violation: max violation of the decision variables' bounds (u, v, q, T).
        dual_infeasibility: ‖∇f + Jᵀλ_g + λ_x‖∞ of the NLP the solver sees (its cost
            scaled to about 1 at the initial guess); None when it converged.
    """

    cause: str
    reason: str = ""
    advice: str = ""
    max_iter: int | None = None
    max_wall_time: float | None = None
    constraint_violation: float = 0.0
    bound_violation: float = 0.0
    dual_infeasibility: float | None = None

    def line(self) -> str:
        """The reason and the advice in one line ('' when it converged)."""
        return f"{self.reason}; {self.advice}" if self.advice else self.reason


def _component(problem: OptimalControlProblem, i: int) -> tuple[str, str]:
    """(what state component i is, its unit) for a message: a joint's position or velocity."""
    n = problem.nq
    kind = "position" if i < n else "velocity"
    j = i % n
    robot = problem.model.robot
    model = None if robot is None else robot.model
    joint = None if model is None else next((k for k in range(1, model.njoints)
                                             if model.idx_vs[k] <= j < model.idx_vs[k] + model.nvs[k]), None)
    if joint is None:
        return f"x[{i}] ({kind} {j})", ""
    unit = ("m" if model.joints[joint].shortname().startswith("JointModelP") else "rad") + ("" if i < n else "/s")
    return f"joint '{model.names[joint]}' {kind}", unit


def outside_bounds(problem: OptimalControlProblem, x: np.ndarray, what: str, *, rtol: float = 1e-8) -> str | None:
    """Where the state x (nx,) lies furthest outside the state bounds, as a phrase naming
    ``what``, the joint and the bound ("the start's joint 'elbow' position, 2.3 rad, is above
    its upper limit 1.9 rad"); None when x is inside them (to ``rtol`` · max(1, |bound|))."""
    lo, hi = problem.model.state_bounds()
    x = np.asarray(x, dtype=np.float64).reshape(-1)
    if x.size != lo.size or not np.all(np.isfinite(x)):
        return None
    below, above = np.full(x.size, -np.inf), np.full(x.size, -np.inf)
    has_lo, has_hi = np.isfinite(lo), np.isfinite(hi)
    below[has_lo] = (lo[has_lo] - x[has_lo]) / np.maximum(1.0, np.abs(lo[has_lo]))
    above[has_hi] = (x[has_hi] - hi[has_hi]) / np.maximum(1.0, np.abs(hi[has_hi]))
    excess = np.maximum(below, above)
    i = int(np.argmax(excess))
    if not excess[i] > rtol:
        return None
    name, unit = _component(problem, i)
    side, bound = ("below its lower", lo[i]) if below[i] >= above[i] else ("above its upper", hi[i])
    unit = f" {unit}" if unit else ""
    return f"{what}'s {name}, {x[i]:.4g}{unit}, is {side} limit {bound:.4g}{unit}"


def _figures(constraint_violation: float, dual_infeasibility: float | None) -> str:
    du = "" if dual_infeasibility is None else f" and dual infeasibility {dual_infeasibility:.1e}"
    return f"constraint violation {constraint_violation:.1e}{du}"


def _iterations(iterations: int, solve_time_s: float) -> str:
    each = f", {solve_time_s / iterations:.2g} s each" if iterations > 1 else ""
    return f"{iterations} iteration{'' if iterations == 1 else 's'} in {solve_time_s:.3g} s{each}"


def solver_stop(cause: str, *, problem: OptimalControlProblem, solver: str, status: str, iterations: int,
                solve_time_s: float, max_iter: int, max_wall_time: float | None, x_init: np.ndarray,
                x_target: np.ndarray, constraint_violation: float, bound_violation: float,
                dual_infeasibility: float | None, budget_note: str = "") -> SolverStop:
    """The :class:`SolverStop` of a solve: for one that did not converge, why and what to
    try. A start or (for x_N = x_f) a target outside the state bounds is named as the cause
    of any stop but a time limit: the plan must bring the start inside within one interval,
    and end at the target."""
    limits = dict(max_iter=max_iter, max_wall_time=max_wall_time, constraint_violation=constraint_violation,
                  bound_violation=bound_violation, dual_infeasibility=dual_infeasibility)
    if cause == "converged":
        return SolverStop(cause, **limits)
    figures = _figures(constraint_violation, dual_infeasibility)
    start = outside_bounds(problem, x_init, "the start")
    target = outside_bounds(problem, x_target, "the target") if problem.terminal == "equality" else None
    counted = _iterations(iterations, solve_time_s)
    if cause not in ("time limit", "acceptable level") and (start or target):
        cause = "infeasible start" if start else "infeasible target"
        reason = f"{solver} stopped ({status}, {counted}): {start or target}, and the plan must "
        reason += ("leave it within one interval" if start else "end there (x_N = x_f)")
        advice = ("start inside the bounds (pinmpc: --q0) or widen them (u_max, v_max, the joint limits)" if start
                  else "choose a target inside the bounds (pinmpc: --qf)")
        return SolverStop(cause, reason, advice, **limits)
    reach = "the frame's target may be out of reach, or " if problem.terminal == "task" else ""
    limit = "n/a" if max_wall_time is None else f"{max_wall_time:g} s"
    key = cause if cause != "iteration limit" or constraint_violation > 1e-6 else "iteration limit, feasible"
    reason, advice = _EXPLANATIONS.get(key, _EXPLANATIONS["other"])
    words = dict(solver=solver, status=status, counted=counted, figures=figures, max_iter=max_iter, limit=limit,
                 budget_note=budget_note, reach=reach)
    reason, advice = reason.format(**words), advice.format(**words)
    if start or target:
        reason += f" ({start or target})"
    return SolverStop(cause, reason, advice, **limits)


def slow_solve(*, solver: str, iterations: int, solve_time_s: float, hessian: str, codegen: dict[str, Any],
               fallback: dict[str, Any] | None = None) -> str:
    """Why a converged solve took long (over :data:`SLOW_SOLVE_S`), and what to try; '' otherwise."""
    if not solve_time_s > SLOW_SOLVE_S:
        return ""
    parts = [f"the solve took {solve_time_s:.3g} s: {_iterations(iterations, solve_time_s)}"]
    advice = []
    if fallback:
        parts.append(f"after {fallback.get('solver', 'the first solver')} failed "
                     f"({fallback.get('status')}, {fallback.get('iterations')} iterations in "
                     f"{fallback.get('solve_time_s', 0.0):.3g} s)")
    if not codegen.get("compiled", False):
        parts.append(f"the NLP runs on CasADi's virtual machine ({codegen.get('reason', 'not compiled')})")
        if hessian == "exact":
            advice.append("hessian='gauss-newton' (pinmpc: --hessian gauss-newton) compiles the dynamics once")
    if iterations > SLOW_ITERATIONS:
        parts.append("many iterations" + (" (the Gauss-Newton Hessian converges linearly)"
                                          if hessian == "gauss-newton" else ""))
        advice.append("a warm start or another initial guess (pinmpc: --guess)")
    line = ", ".join(parts[:1]) + ("; " + "; ".join(parts[1:]) if parts[1:] else "")
    return line + (f"; try {' or '.join(advice)}" if advice else "")
