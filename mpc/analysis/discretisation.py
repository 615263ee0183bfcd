r"""Is the transcription fine enough? Each interval of a plan against fine RK4 from the same point.

:func:`discretisation_check` compares the problem's one-interval map F (its integrator and
substeps) with fine RK4 from the same (x_k, u_k) over the same Δt: this, not the open-loop
replay (which an unstable plant makes diverge however fine the transcription), says whether
the transcription is too coarse. It measures the defects per interval and by their
first-order effect on the end of the feedback replay (through the closed loop A_k + B_k K_k
of :mod:`mpc.analysis.feedback`; an estimate that holds while the feedback stays inside the
input bounds), and estimates the substeps that meet both tolerances from the integrator's
order, then verifies them. :func:`stiffness_substeps` is the a-priori choice made before a
solve. The checks run without the input disturbance of a prediction model (the plant is
the model's own f).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from mpc.formulation.problem import OptimalControlProblem
from toolkit.integrators import discrete_dynamics

__all__ = ["DISCRETISATION_RTOL", "DISCRETISATION_TERMINAL_TOL", "FINE_SUBSTEPS", "MAX_SUBSTEPS", "ORDERS",
           "DiscretisationCheck", "discretisation_check", "stiffness_substeps", "terminal_sensitivities"]

#: A plan's interval is "too coarse" when its end differs from fine RK4's by more than
#: DISCRETISATION_RTOL · max(1, max_k ‖x_k‖∞) (∞-norm, the state's units): then the plan's
#: states are not those the plant goes through, even where the feedback still brings it to x_f.
DISCRETISATION_RTOL = 1e-4
#: A plan is also "too coarse" when its defects move the end of the feedback replay by more
#: than this (‖δx_N‖₂, first order): a tenth of the replay tolerance 1e-3 of ``pinmpc solve``,
#: so that the transcription alone never explains a miss.
DISCRETISATION_TERMINAL_TOL = 1e-4
#: RK4 steps per interval of the reference ("the plant") when none is given.
FINE_SUBSTEPS = 50
#: Convergence order p of each integrator: the interval error with s substeps ∝ s^-p.
ORDERS = {"euler": 1, "rk4": 4}
#: Largest substep count suggested (and verified); beyond it the suggestion is another integrator.
MAX_SUBSTEPS = 1000


@dataclass(frozen=True)
class DiscretisationCheck:
    """How far the problem's one-interval map F is from fine RK4 along a plan.

    The defects e_k = F_fine(x_k, u_k) − F(x_k, u_k) (same x_k, u_k, Δt) measure it twice:
    per interval, and by what they do to the end of the feedback replay, to first order
    δx_N = Σ_k Φ(N, k+1) e_k with Φ the closed loop's transition matrices (A_j + B_j K_j).

    Attributes:
        error: max_k ‖e_k‖∞ (state units).
        tolerance: :data:`DISCRETISATION_RTOL` · max(1, max_k ‖x_k‖∞).
        terminal_effect: ‖δx_N‖₂ (None: no closed loop given).
        terminal_tolerance: :data:`DISCRETISATION_TERMINAL_TOL`.
        integrator, substeps: the problem's.
        substeps_needed: substeps of ``integrator`` that meet both tolerances, estimated
            from the order (e ∝ s^-p) and verified by recomputing (= substeps when met;
            None: more than :data:`MAX_SUBSTEPS`).
        verified_error, verified_terminal_effect: both measures recomputed with ``substeps_needed``.
        rk4_substeps_needed, rk4_verified_error: the same for RK4 when an Euler plan is too coarse.
    """

    error: float
    tolerance: float
    terminal_effect: float | None
    terminal_tolerance: float
    integrator: str
    substeps: int
    substeps_needed: int | None
    verified_error: float | None = None
    verified_terminal_effect: float | None = None
    rk4_substeps_needed: int | None = None
    rk4_verified_error: float | None = None

    @property
    def too_coarse(self) -> bool:
        return _excess(self.error, self.terminal_effect, self.tolerance, self.terminal_tolerance) > 1.0

    def advice(self) -> str:
        """'' when fine, else which substeps (or integrator) meet the tolerances."""
        if not self.too_coarse:
            return ""
        options = []
        if self.substeps_needed is not None:
            options.append(_with_substeps(self.integrator, self.substeps_needed))
        if self.rk4_substeps_needed is not None:
            options.append(_with_substeps("rk4", self.rk4_substeps_needed))
        return " or ".join(options) if options else f"more than {MAX_SUBSTEPS} substeps, or more steps"


def _with_substeps(integrator: str, substeps: int) -> str:
    return f"{integrator} with {substeps} substep{'s' if substeps > 1 else ''}"


def _excess(error: float, effect: float | None, tolerance: float, terminal_tolerance: float) -> float:
    """max(error / tolerance, effect / terminal tolerance): above 1 the plan is too coarse."""
    ratio = error / tolerance
    return ratio if effect is None else max(ratio, effect / terminal_tolerance)


def _interval_map(f: ca.Function, integrator: str, substeps: int) -> ca.Function:
    """(x, u, dt) -> x(dt) after ``substeps`` steps of the integrator (a loop, not unrolled)."""
    nx, nu = f.size1_in(0), f.size1_in(1)
    step = discrete_dynamics(f, integrator, 1)
    x, u, dt = ca.MX.sym("x", nx), ca.MX.sym("u", nu), ca.MX.sym("dt")
    xs = step.mapaccum(substeps)(x, ca.repmat(u, 1, substeps), ca.repmat(dt / substeps, 1, substeps))
    return ca.Function("interval", [x, u, dt], [xs[:, -1]])


def terminal_sensitivities(A_cl: np.ndarray) -> np.ndarray:
    """Φ(N, k+1) (N, nx, nx) of the closed loop x_{k+1} = A_cl[k] x_k: Φ(N, N) = I,
    Φ(N, k+1) = Φ(N, k+2) A_cl[k+1] (how a defect after interval k reaches x_N)."""
    N, nx, _ = A_cl.shape
    M = np.empty((N, nx, nx))
    M[N - 1] = np.eye(nx)
    for k in range(N - 2, -1, -1):
        M[k] = M[k + 1] @ A_cl[k + 1]
    return M


class _Defects:
    """Measures (max ‖e_k‖∞, ‖Σ Φ(N, k+1) e_k‖₂) of one integrator and substep count along a plan."""

    def __init__(self, f: ca.Function, X: np.ndarray, U: np.ndarray, dt: float, fine: int,
                 sensitivities: np.ndarray | None):
        self.f, self.X, self.U, self.dt, self.fine, self.M = f, X, U, dt, fine, sensitivities
        self._references: dict[int, np.ndarray] = {}

    def _run(self, integrator: str, substeps: int) -> np.ndarray:
        fn = _interval_map(self.f, integrator, substeps).map(self.U.shape[0], "serial")
        return np.array(fn(self.X.T, self.U.T, self.dt)).T

    def __call__(self, integrator: str, substeps: int) -> tuple[float, float | None]:
        # The reference must stay much finer than the candidate (RK4's error falls as s^-4).
        n = max(self.fine, 4 * substeps) if integrator == "rk4" else self.fine
        if n not in self._references:
            self._references[n] = self._run("rk4", n)
        e = self._references[n] - self._run(integrator, substeps)
        effect = None if self.M is None else float(np.linalg.norm(np.einsum("kij,kj->i", self.M, e)))
        return float(np.max(np.abs(e))), effect


def _substeps_for(measure: _Defects, integrator: str, substeps: int, excess: float, tolerances: tuple[float, float]
                  ) -> tuple[int | None, float | None, float | None]:
    """(substeps, error, effect) from e ∝ s^-p, recomputed (and raised) until both tolerances are met."""
    p = ORDERS[integrator]
    s = substeps
    for _ in range(4):
        s = max(s + 1, math.ceil(s * excess ** (1.0 / p)))
        if s > MAX_SUBSTEPS:
            return None, None, None
        error, effect = measure(integrator, s)
        excess = _excess(error, effect, *tolerances)
        if excess <= 1.0:
            return s, error, effect
    return None, None, None


def discretisation_check(problem: OptimalControlProblem, x: np.ndarray, u: np.ndarray, T: float, *,
                         fine_substeps: int = FINE_SUBSTEPS, dynamics: ca.Function | None = None,
                         closed_loop: np.ndarray | None = None, rtol: float = DISCRETISATION_RTOL,
                         terminal_tol: float = DISCRETISATION_TERMINAL_TOL) -> DiscretisationCheck:
    """Each interval of the plan by the problem's integrator vs ``fine_substeps`` RK4 steps.

    Same (x_k, u_k), same Δt = T/N. ``closed_loop``: A_k + B_k K_k (N, nx, nx) of the plan's
    feedback, to measure the defects' effect on the feedback replay's end too. When either
    measure exceeds its tolerance, the substeps needed are estimated from the order p (e ∝
    s^-p: Euler 1, RK4 4) and verified by recomputing (for Euler, RK4's too). ``dynamics``:
    an implementation of the model's f to call (e.g. the compiled one), default the model's.
    """
    pb = problem
    N, nx, nu = pb.steps, pb.nx, pb.nu
    X = np.asarray(x, dtype=np.float64).reshape(N + 1, nx)
    U = np.asarray(u, dtype=np.float64).reshape(N, nu)
    M = None if closed_loop is None else terminal_sensitivities(np.asarray(closed_loop, dtype=np.float64))
    measure = _Defects(pb.model.f if dynamics is None else dynamics, X[:N], U, float(T) / N, fine_substeps, M)
    tolerances = (rtol * max(1.0, float(np.max(np.abs(X)))), terminal_tol)
    error, effect = measure(pb.integrator, pb.substeps)
    excess = _excess(error, effect, *tolerances)
    fields = dict(error=error, tolerance=tolerances[0], terminal_effect=effect, terminal_tolerance=terminal_tol,
                  integrator=pb.integrator, substeps=pb.substeps)
    if not np.isfinite(excess):
        return DiscretisationCheck(**fields, substeps_needed=None)
    if excess <= 1.0:
        return DiscretisationCheck(**fields, substeps_needed=pb.substeps)
    s, s_error, s_effect = _substeps_for(measure, pb.integrator, pb.substeps, excess, tolerances)
    rk4_s = rk4_error = None
    if pb.integrator != "rk4":
        rk4_error, rk4_effect = measure("rk4", 1)
        rk4_excess = _excess(rk4_error, rk4_effect, *tolerances)
        if rk4_excess <= 1.0:
            rk4_s = 1
        else:
            rk4_s, rk4_error, _ = _substeps_for(measure, "rk4", 1, rk4_excess, tolerances)
    return DiscretisationCheck(**fields, substeps_needed=s, verified_error=s_error, verified_terminal_effect=s_effect,
                               rk4_substeps_needed=rk4_s, rk4_verified_error=rk4_error)


def stiffness_substeps(problem: OptimalControlProblem, samples: int = 8, seed: int = 0) -> int:
    r"""Substeps per interval that keep h ρ ≤ 1 for the problem's integrator step h = Δt/s,
    ρ the largest |eigenvalue| of ∂f/∂x at the start and the target, under the holding
    input and ``samples`` random admissible inputs around it: an a-priori choice (a
    stiff arm, e.g. kinova's wrist of 8e-4 kg m² under 20 N m, needs many), refined after
    the solve by :func:`discretisation_check`. 1 for a free horizon (Δt unknown)."""
    pb = problem
    if pb.free_time:
        return 1
    m, n = pb.model, pb.nq
    x, u = ca.SX.sym("x", m.nx), ca.SX.sym("u", m.nu)
    J = ca.Function("df_dx", [x, u], [ca.jacobian(m.f(x, u), x)])
    rng = np.random.default_rng(seed)
    rho = 0.0
    for xs in (pb.x0, pb.xf):
        u_hold = m.holding_control(xs[:n])
        for k in range(samples + 1):
            uk = u_hold if k == 0 else np.clip(u_hold + m.u_max * rng.uniform(-1, 1, m.nu), -m.u_max, m.u_max)
            ev = np.linalg.eigvals(np.array(J(xs, uk), dtype=np.float64))
            if np.all(np.isfinite(ev)):
                rho = max(rho, float(np.max(np.abs(ev))))
    return int(min(MAX_SUBSTEPS, max(1, np.ceil(pb.dt * rho))))
