r"""Plans carry their feedback: time-varying LQR gains along the plan, and the checks they enable.

A plan (x_k, u_k) of an unstable plant cannot be replayed open loop: the plant amplifies
any error (model, integration, rounding) exponentially, so the open-loop replay says
little about the plan. The plan's own feedback does not have that problem:

.. math::
    u_k(x) = \operatorname{clip}\big(u_k + K_k (x - x_k),\; \pm u_\text{max}\big)

with K_k (nu, nx) from the discrete-time Riccati recursion of the dynamics linearised
along the plan, A_k = ∂F/∂x, B_k = ∂F/∂u of the problem's own one-interval map F (its
integrator and substeps, :func:`~mpc.transcription.sensitivities.sensitivity_dynamics`) at
(x_k, u_k). Sign: u = u_k + K δx (crocoddyl's ``K`` has the opposite sign, u = u_k − K δx).

Weights of the recursion (stage cost Δt (δxᵀQδx + δuᵀRδu), terminal δx_Nᵀ P δx_N):

- least-squares objectives (LQR, tracking): Q, R = the blocks of the objective's own
  Gauss-Newton Hessian J_rᵀ J_r (LQR: its Q and R; tracking: w on the positions, 0 on the
  velocities; a nonlinear residual: at the target node); an R that is not positive
  definite (tracking's 0) gets :func:`default_weights`'s added.
- other objectives (min-time, min-time-energy): :func:`default_weights`, Bryson's rule with a
  unit state scale, Q = I (rad, rad/s) and R = diag(1/u_max²): an error of 1 rad (or 1 rad/s)
  weighs as much as a full-scale input.
- P: the problem's terminal matrix for a terminal cost; for x_N = x_f a large
  :data:`EQUALITY_TERMINAL_WEIGHT` · max(diag Q) · I.

:func:`discretisation_check` compares each interval of the plan with fine RK4 from the same
(x_k, u_k): this, not the open-loop replay, says whether the transcription is too coarse.
It measures the defects per interval and by their first-order effect on the end of the
feedback replay (through the closed loop A_k + B_k K_k; an estimate that holds while the
feedback stays inside the input bounds), and estimates the substeps that meet both
tolerances from the integrator's order. The checks run without the input disturbance
of a prediction model (the plant is the model's own f).
"""

from __future__ import annotations

import logging
import math
from dataclasses import asdict, dataclass, replace
from typing import Any

import casadi as ca
import numpy as np

from mpc.exceptions import ProblemError
from mpc.formulation.model import DynamicModel
from mpc.formulation.objectives import StageReference, Tracking
from mpc.formulation.problem import OptimalControlProblem
from mpc.transcription.sensitivities import sensitivity_dynamics
from toolkit.integrators import discrete_dynamics

__all__ = ["DISCRETISATION_RTOL", "DISCRETISATION_TERMINAL_TOL", "EQUALITY_TERMINAL_WEIGHT", "FINE_SUBSTEPS",
           "DiscretisationCheck", "PlanCheck", "check_plan", "default_weights", "discretisation_check",
           "feedback_gains", "feedback_weights", "linearised_dynamics", "replay_with_feedback", "riccati_gains",
           "saturated_intervals", "terminal_sensitivities"]

logger = logging.getLogger(__name__)

#: P = EQUALITY_TERMINAL_WEIGHT · max(diag Q) · I stands for the terminal equality x_N = x_f
#: (the seed's MPC uses the same β = 1e4 for its terminal cost with Q = I).
EQUALITY_TERMINAL_WEIGHT = 1e4
#: A plan's interval is "too coarse" when its end differs from fine RK4's by more than
#: DISCRETISATION_RTOL · max(1, max_k ‖x_k‖∞) (∞-norm, the state's units): then the plan's
#: states are not those the plant goes through, even where the feedback still brings it to
#: x_f (panda, RK4 with 4 substeps: 9e-4 per interval, the feedback replay ends 7e-7 off).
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


# -- weights ------------------------------------------------------------------------
def default_weights(problem: OptimalControlProblem) -> tuple[np.ndarray, np.ndarray]:
    """(Q, R) by Bryson's rule with unit state scale: Q = I (nx, nx), R = diag(1/u_max²) (N⁻² m⁻²)."""
    return np.eye(problem.nx), np.diag(1.0 / np.asarray(problem.u_max, dtype=np.float64) ** 2)


def feedback_weights(problem: OptimalControlProblem) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Q (nx, nx), R (nu, nu), P (nx, nx)) of the Riccati recursion (module docstring)."""
    pb = problem
    nx, nu = pb.nx, pb.nu
    Q0, R0 = default_weights(pb)
    Q, R = Q0, R0
    if pb.objective.least_squares:
        x, u = ca.SX.sym("x", nx), ca.SX.sym("u", nu)
        ref, x_at, u_at = _target_reference(pb)
        r = pb.objective.residual(x, u, ref, pb.nq)
        if r is not None:
            # l = ‖r‖²: ½∇²l ≈ J_rᵀ J_r (Gauss-Newton), exact for affine residuals (LQR, tracking);
            # a nonlinear residual (a task's) is taken at the target node.
            Jr = np.array(ca.Function("Jr", [x, u], [ca.densify(ca.jacobian(r, ca.vertcat(x, u)))])(x_at, u_at))
            H = Jr.T @ Jr
            Q, R = H[:nx, :nx], H[nx:, nx:]
            if np.linalg.eigvalsh(R).min() <= 1e-12 * max(1.0, np.abs(R).max()):
                R = R + R0
            if not np.any(Q):
                Q = Q0
    if pb.terminal_matrix is not None:
        P = np.array(pb.terminal_matrix, dtype=np.float64)
    else:
        P = EQUALITY_TERMINAL_WEIGHT * max(float(np.max(np.diag(Q))), 1e-12) * np.eye(nx)
    return Q, R, P


def _target_reference(problem: OptimalControlProblem) -> tuple[Any, np.ndarray, np.ndarray]:
    """(the objective's references at the last node, its state and input references)."""
    pb = problem
    if not hasattr(pb, "reference"):  # a problem with x_f as its only reference
        return ca.DM(pb.xf), pb.xf, np.zeros(pb.nu)
    ref = pb.reference()
    return StageReference(ca.DM(ref.x[-1]), ca.DM(ref.u[-1]), ca.DM(ref.task[-1])), ref.x[-1], ref.u[-1]


# -- linearisation and Riccati -----------------------------------------------------
def _at_interval(problem: OptimalControlProblem, T: float) -> OptimalControlProblem:
    """The problem with the plan's horizon T fixed (its objective is irrelevant to the
    dynamics: a free-horizon objective is swapped for a placeholder so that T may be fixed)."""
    if not problem.free_time:
        return problem if float(T) == problem.horizon else replace(problem, horizon=float(T))
    return replace(problem, horizon=float(T), objective=Tracking())


def _sensitivity_implementation(problem: OptimalControlProblem, dynamics: ca.Function | None) -> ca.Function | None:
    """The f implementation :func:`sensitivity_dynamics` should call: a compiled one (an
    External, e.g. the NLP's Gauss-Newton dynamics, with its compiled Jacobian) when at hand,
    about ten times faster for panda than the inlined RK4 sensitivities; else None (the
    model's own acceleration derivatives, inlined in SX)."""
    f = problem.model.f if dynamics is None else dynamics
    return f if f.is_a("External") else None


def linearised_dynamics(problem: OptimalControlProblem, x: np.ndarray, u: np.ndarray, T: float,
                        dynamics: ca.Function | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A_k = ∂F/∂x (N, nx, nx) and B_k = ∂F/∂u (N, nx, nu) (u in N m) at the plan's (x_k, u_k).

    F is the problem's discrete dynamics over one interval Δt = T/N (its integrator and
    substeps); the Jacobians come from :func:`~mpc.transcription.sensitivities.sensitivity_dynamics`
    (exact for an explicit fixed-step scheme), evaluated over the horizon in one mapped call.
    """
    pb = problem
    N, nx, nu = pb.steps, pb.nx, pb.nu
    X = np.asarray(x, dtype=np.float64).reshape(-1, nx)[:N]
    U = np.asarray(u, dtype=np.float64).reshape(N, nu)
    umax = np.asarray(pb.u_max, dtype=np.float64)
    G = sensitivity_dynamics(_at_interval(pb, T), _sensitivity_implementation(pb, dynamics))
    args = [X.T, (U / umax).T]
    if G.n_in() == 3:  # G(x, ũ, d) with an input disturbance d: the plan is checked without one
        args.append(np.zeros((nu, N)))
    J = np.array(G.map(N, "serial")(*args)[1])  # (nx, (nx + nu) N), inputs scaled ũ = u / u_max
    J = J.reshape(nx, nx + nu, N, order="F").transpose(2, 0, 1)  # block k = columns k (nx + nu) …
    return J[:, :, :nx].copy(), J[:, :, nx:] / umax  # ∂F/∂u = ∂F/∂ũ / u_max


def riccati_gains(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, P: np.ndarray,
                  dt: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    r"""Gains K_k (N, nu, nx) and cost-to-go Hessians P_k (N+1, nx, nx) of the time-varying LQR.

    Backward recursion from P_N = P with the stage cost Δt (δxᵀQδx + δuᵀRδu):

    .. math::
        K_k = -(Δt R + B_kᵀ P_{k+1} B_k)^{-1} B_kᵀ P_{k+1} A_k, \quad
        P_k = Δt Q + A_kᵀ P_{k+1} (A_k + B_k K_k)

    so that δu_k = K_k δx_k minimises Σ Δt(δxᵀQδx + δuᵀRδu) + δx_Nᵀ P δx_N.
    """
    A, B = np.asarray(A, dtype=np.float64), np.asarray(B, dtype=np.float64)
    N, nx, nu = B.shape
    Qd, Rd = dt * np.asarray(Q, dtype=np.float64), dt * np.asarray(R, dtype=np.float64)
    K = np.empty((N, nu, nx))
    Ps = np.empty((N + 1, nx, nx))
    Ps[N] = Pk = 0.5 * (P + P.T)
    for k in range(N - 1, -1, -1):
        PB, PA = Pk @ B[k], Pk @ A[k]
        K[k] = -np.linalg.solve(Rd + B[k].T @ PB, B[k].T @ PA)
        Pk = Qd + A[k].T @ PA + PA.T @ B[k] @ K[k]
        Ps[k] = Pk = 0.5 * (Pk + Pk.T)  # keep it symmetric against rounding
    return K, Ps


def _linear_feedback(problem: OptimalControlProblem, x: np.ndarray, u: np.ndarray, T: float,
                     dynamics: ca.Function | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, K) along the plan."""
    pb = problem
    A, B = linearised_dynamics(pb, x, u, T, dynamics)
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        raise ProblemError(f"the dynamics of '{pb.model.name}' linearised along the plan are not finite")
    Q, R, P = feedback_weights(pb)
    return A, B, riccati_gains(A, B, Q, R, P, float(T) / pb.steps)[0]


def feedback_gains(problem: OptimalControlProblem, x: np.ndarray, u: np.ndarray, T: float,
                   dynamics: ca.Function | None = None) -> np.ndarray:
    """K (N, nu, nx) (N m per state unit) along the plan (x (N+1, nx), u (N, nu), horizon T s).

    ``dynamics``: an implementation of the model's f; a compiled one (an External, e.g. the
    NLP's) is differentiated through its own compiled Jacobian, anything else is replaced by
    the model's acceleration derivatives.
    """
    return _linear_feedback(problem, x, u, T, dynamics)[2]


# -- replays --------------------------------------------------------------------------
def replay_with_feedback(model: DynamicModel, plan_x: np.ndarray, plan_u: np.ndarray, K: np.ndarray,
                         dt: float, substeps: int = FINE_SUBSTEPS, x0: np.ndarray | None = None) -> np.ndarray:
    """States (N+1, nx) of the model's ẋ = f(x, u) under the plan's feedback, from x0 (default plan_x[0]).

    Each interval holds u = clip(u_k + K_k (x(t_k) − x_k), ±u_max) (zero-order hold, the
    feedback evaluated at the interval's start, like the plan) for dt s, integrated with
    ``substeps`` RK4 steps; all N intervals in one CasADi call (mapaccum).
    """
    nx, nu = model.nx, model.nu
    U = np.asarray(plan_u, dtype=np.float64).reshape(-1, nu)
    N = U.shape[0]
    X = np.asarray(plan_x, dtype=np.float64).reshape(N + 1, nx)
    K = np.asarray(K, dtype=np.float64).reshape(N, nu, nx)
    start = X[0] if x0 is None else np.asarray(x0, dtype=np.float64).reshape(nx)
    F = discrete_dynamics(model.f, "rk4", substeps)
    x, xk, uk, Kk = ca.MX.sym("x", nx), ca.MX.sym("xk", nx), ca.MX.sym("uk", nu), ca.MX.sym("K", nu * nx)
    umax = ca.DM(model.u_max)
    ufb = ca.fmin(ca.fmax(uk + ca.mtimes(ca.reshape(Kk, nu, nx), x - xk), -umax), umax)
    step = ca.Function("closed_loop_step", [x, xk, uk, Kk], [F(x, ufb, float(dt))])
    Kvec = K.transpose(0, 2, 1).reshape(N, nu * nx).T  # column k = vec(K_k), column-major like ca.reshape
    out = np.array(step.mapaccum(N)(start, X[:N].T, U.T, Kvec)).T
    return np.vstack([start, out])


# -- discretisation -------------------------------------------------------------------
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


# -- the plan's check ---------------------------------------------------------------
@dataclass(frozen=True)
class PlanCheck:
    """What :class:`~mpc.nlp.solver.OCPSolver` stores on a plan: gains, feedback replay, discretisation."""

    K: np.ndarray | None
    feedback_replay_x: np.ndarray | None
    feedback_replay_terminal_error: float
    discretisation: DiscretisationCheck | None
    saturated_intervals: int | None = None

    def plan_fields(self) -> dict[str, Any]:
        """The :class:`~mpc.nlp.plan.Plan` fields this check fills."""
        d = self.discretisation
        record = None if d is None else {**asdict(d), "too_coarse": d.too_coarse, "advice": d.advice()}
        return dict(K=self.K, feedback_replay_x=self.feedback_replay_x,
                    feedback_replay_terminal_error=self.feedback_replay_terminal_error,
                    feedback_saturated_intervals=self.saturated_intervals,
                    discretisation_error=None if d is None else d.error,
                    substeps_needed=None if d is None else d.substeps_needed,
                    rk4_substeps_needed=None if d is None else d.rk4_substeps_needed, discretisation=record)


def check_plan(problem: OptimalControlProblem, x: np.ndarray, u: np.ndarray, T: float, *, x_init: np.ndarray,
               x_target: np.ndarray, plant: DynamicModel, substeps: int = FINE_SUBSTEPS,
               dynamics: ca.Function | None = None) -> PlanCheck:
    """Gains along the plan, its feedback replay on ``plant`` (``substeps`` RK4 steps per
    interval) from x_init, the error ‖x(T) − x_target‖₂, and the discretisation check
    (with the defects' effect through the closed loop A_k + B_k K_k).

    A plan that is not finite gets no gains (NaN error); so does one whose linearisation
    or Riccati recursion fails (logged).
    """
    pb = problem
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u)) and np.isfinite(T)):
        return PlanCheck(None, None, float("nan"), None)
    try:
        A, B, K = _linear_feedback(pb, x, u, T, dynamics)
    except (ProblemError, np.linalg.LinAlgError, RuntimeError) as exc:  # RuntimeError: CasADi (e.g. no Jacobian)
        logger.warning("no feedback gains along the plan of '%s': %s", pb.model.name, exc)
        return PlanCheck(None, None, float("nan"), None)
    xr = replay_with_feedback(plant, x, u, K, float(T) / pb.steps, substeps, x0=x_init)
    disc = discretisation_check(pb, x, u, T, fine_substeps=substeps, dynamics=dynamics, closed_loop=A + B @ K)
    return PlanCheck(K, xr, problem.terminal_error(xr[-1], x_target), disc,
                     saturated_intervals(x, u, K, xr, plant.u_max))


def saturated_intervals(plan_x: np.ndarray, plan_u: np.ndarray, K: np.ndarray, replay_x: np.ndarray,
                        u_max: np.ndarray) -> int:
    """On how many intervals the feedback u_k + K_k (x − x_k) of a replay was clipped at ±u_max."""
    N = K.shape[0]
    u_fb = np.asarray(plan_u)[:N] + np.einsum("kij,kj->ki", K, np.asarray(replay_x)[:N] - np.asarray(plan_x)[:N])
    return int(np.count_nonzero(np.any(np.abs(u_fb) > np.asarray(u_max) * (1 + 1e-9), axis=1)))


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
