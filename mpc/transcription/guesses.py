"""The multiple-shooting decision vector of a problem: its layout, its bounds and its
initial guesses (the transcription's business, not the problem description's)."""

from __future__ import annotations

import numpy as np

from mpc.exceptions import ProblemError
from mpc.formulation.problem import OptimalControlProblem
from mpc.transcription.layout import NLPLayout
from toolkit.validation import as_vector

__all__ = ["GUESSES", "decision_bounds", "initial_guess", "nlp_layout"]

#: Initial-guess strategies of :func:`initial_guess`.
GUESSES = ("interpolation", "constant", "gravity")


def nlp_layout(problem: OptimalControlProblem) -> NLPLayout:
    """Where x_k, ũ_k (and a free horizon T) sit in the problem's decision vector."""
    return NLPLayout(problem.nx, problem.nu, problem.steps, problem.free_time)


def decision_bounds(problem: OptimalControlProblem) -> tuple[np.ndarray, np.ndarray]:
    """(lbw, ubw) of the decision vector: state bounds on nodes 1..N, |ũ| ≤ 1, T bounds.

    Node 0 is the given start (x_0 = x_init): a bound there could only make the NLP
    infeasible when a measured state lies a hair outside it (a plant that overshoots
    the predicted velocity at the bound), never restrict anything."""
    x_lo, x_hi = problem.model.state_bounds()
    N, nu = problem.steps, problem.nu
    free = np.full(problem.nx, np.inf)
    lo = [-free, -np.ones(nu), np.tile(np.concatenate([x_lo, -np.ones(nu)]), N - 1), x_lo]
    hi = [free, np.ones(nu), np.tile(np.concatenate([x_hi, np.ones(nu)]), N - 1), x_hi]
    if problem.free_time:
        lo.append([problem.time_bounds[0]])
        hi.append([problem.time_bounds[1]])
    return np.concatenate(lo), np.concatenate(hi)


def initial_guess(problem: OptimalControlProblem, strategy: str = "interpolation", x_init: np.ndarray | None = None,
                  x_target: np.ndarray | None = None) -> np.ndarray:
    """A decision vector from x_init (default x0) towards x_target (default x_f):
    'interpolation' (linear in q, matching constant v, u = 0), 'constant' (x = x0,
    u = 0) or 'gravity' (interpolation with the holding input)."""
    if strategy not in GUESSES:
        raise ProblemError(f"unknown initial guess '{strategy}': choose one of {', '.join(GUESSES)}")
    pb = problem
    n, N = pb.nq, pb.steps
    x0 = pb.x0 if x_init is None else as_vector(x_init, pb.nx, "x_init", error=ProblemError)
    xf = pb.xf if x_target is None else as_vector(x_target, pb.nx, "x_target", error=ProblemError)
    T = pb.nominal_horizon(x0, xf)
    if strategy == "constant":
        X = np.tile(x0, (N + 1, 1))
    else:
        s = np.linspace(0.0, 1.0, N + 1)[:, None]
        q = (1 - s) * x0[:n] + s * xf[:n]
        v = np.tile((xf[:n] - x0[:n]) / T, (N + 1, 1))
        if pb.v_max is not None:
            v = np.clip(v, -pb.v_max, pb.v_max)
        X = np.hstack([q, v])
    U = np.zeros((N, pb.nu))
    if strategy == "gravity":
        U = np.clip(np.array([pb.model.holding_control(X[k, :n]) for k in range(N)]) / pb.u_max, -1.0, 1.0)
    return nlp_layout(pb).pack(X, U, T if pb.free_time else None)
