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

The plan's check (:func:`check_plan`, what a :class:`~mpc.nlp.plan.Plan` computes when
asked, from its :class:`PlanContext`): the gains, the plan replayed on the plant under them,
and the discretisation check of :mod:`mpc.analysis.discretisation` through the closed loop.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass, replace
from typing import Any

import casadi as ca
import numpy as np

from mpc.analysis.discretisation import FINE_SUBSTEPS, DiscretisationCheck, discretisation_check
from mpc.exceptions import ProblemError
from mpc.formulation.model import DynamicModel
from mpc.formulation.objectives import StageReference, Tracking
from mpc.formulation.problem import OptimalControlProblem
from mpc.transcription.sensitivities import sensitivity_dynamics
from toolkit.integrators import discrete_dynamics

__all__ = ["EQUALITY_TERMINAL_WEIGHT", "PlanCheck", "PlanContext", "check_plan", "default_weights", "feedback_gains",
           "feedback_weights", "linear_feedback", "linearised_dynamics", "replay_with_feedback", "riccati_gains",
           "saturated_intervals"]

logger = logging.getLogger(__name__)

#: P = EQUALITY_TERMINAL_WEIGHT · max(diag Q) · I stands for the terminal equality x_N = x_f
#: (the seed's MPC uses the same β = 1e4 for its terminal cost with Q = I).
EQUALITY_TERMINAL_WEIGHT = 1e4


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
    since a compiled Jacobian is cheaper to call than the inlined RK4 sensitivities of large
    dynamics; else None (the model's own acceleration derivatives, inlined in SX)."""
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


def linear_feedback(problem: OptimalControlProblem, x: np.ndarray, u: np.ndarray, T: float,
                     dynamics: ca.Function | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A (N, nx, nx), B (N, nx, nu), K (N, nu, nx)) along the plan: the linearised
    discrete dynamics (:func:`linearised_dynamics`) and their Riccati gains with
    :func:`feedback_weights` (:func:`riccati_gains`, Δt = T/N)."""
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
    return linear_feedback(problem, x, u, T, dynamics)[2]


# -- replays --------------------------------------------------------------------------
def replay_with_feedback(model: DynamicModel, plan_x: np.ndarray, plan_u: np.ndarray, K: np.ndarray,
                         dt: float, substeps: int = FINE_SUBSTEPS, x0: np.ndarray | None = None, *,
                         every_substep: bool = False) -> np.ndarray:
    """States (N+1, nx) of the model's ẋ = f(x, u) under the plan's feedback, from x0 (default plan_x[0]).

    Each interval holds u = clip(u_k + K_k (x(t_k) − x_k), ±u_max) (zero-order hold, the
    feedback evaluated at the interval's start, like the plan) for dt s, integrated with
    ``substeps`` RK4 steps; all N intervals in one CasADi call (mapaccum).
    ``every_substep``: the states after every RK4 step instead, (N·substeps + 1, nx) at
    t = j dt / substeps (the same steps: every substeps-th row is a node's).
    """
    nx, nu = model.nx, model.nu
    U = np.asarray(plan_u, dtype=np.float64).reshape(-1, nu)
    N = U.shape[0]
    X = np.asarray(plan_x, dtype=np.float64).reshape(N + 1, nx)
    K = np.asarray(K, dtype=np.float64).reshape(N, nu, nx)
    start = X[0] if x0 is None else np.asarray(x0, dtype=np.float64).reshape(nx)
    x, xk, uk, Kk = ca.MX.sym("x", nx), ca.MX.sym("xk", nx), ca.MX.sym("uk", nu), ca.MX.sym("K", nu * nx)
    umax = ca.DM(model.u_max)
    ufb = ca.fmin(ca.fmax(uk + ca.mtimes(ca.reshape(Kk, nu, nx), x - xk), -umax), umax)
    if every_substep:
        F1, h, states = discrete_dynamics(model.f, "rk4", 1), float(dt) / substeps, [x]
        for _ in range(substeps):
            states.append(F1(states[-1], ufb, h))
        outputs = [states[-1], ca.horzcat(*states[1:])]
    else:
        outputs = [discrete_dynamics(model.f, "rk4", substeps)(x, ufb, float(dt))]
    step = ca.Function("closed_loop_step", [x, xk, uk, Kk], outputs)
    Kvec = K.transpose(0, 2, 1).reshape(N, nu * nx).T  # column k = vec(K_k), column-major like ca.reshape
    out = step.mapaccum(N)(start, X[:N].T, U.T, Kvec)
    out = np.array(out[1] if every_substep else out).T
    return np.vstack([start, out])


# -- the plan's check ---------------------------------------------------------------
@dataclass(frozen=True)
class PlanCheck:
    """A plan's analysis (:func:`check_plan`): gains, feedback replay, discretisation.

    Attributes:
        K: gains (N, nu, nx), N m per state unit (None: the plan is not finite, or its
            linearisation or Riccati recursion failed).
        feedback_replay_x: the plant's states (N+1, nx) under the plan's feedback.
        feedback_replay_terminal_error: ‖feedback_replay_x[-1] − x_target‖₂ (NaN without gains).
        discretisation: :func:`~mpc.analysis.discretisation.discretisation_check` through the closed loop.
        saturated_intervals: intervals of the feedback replay whose feedback was clipped at ±u_max.
    """

    K: np.ndarray | None
    feedback_replay_x: np.ndarray | None
    feedback_replay_terminal_error: float
    discretisation: DiscretisationCheck | None
    saturated_intervals: int | None = None

    def discretisation_record(self) -> dict[str, Any] | None:
        """The discretisation check as a JSON-ready dict (its fields, ``too_coarse``, ``advice``)."""
        d = self.discretisation
        return None if d is None else {**asdict(d), "too_coarse": d.too_coarse, "advice": d.advice()}

    def plan_fields(self) -> dict[str, Any]:
        """The analysis fields of a :class:`~mpc.nlp.plan.Plan`'s dictionary that this check fills."""
        d = self.discretisation
        return dict(K=self.K, feedback_replay_x=self.feedback_replay_x,
                    feedback_replay_terminal_error=self.feedback_replay_terminal_error,
                    feedback_saturated_intervals=self.saturated_intervals,
                    discretisation_error=None if d is None else d.error,
                    substeps_needed=None if d is None else d.substeps_needed,
                    rk4_substeps_needed=None if d is None else d.rk4_substeps_needed,
                    discretisation=self.discretisation_record())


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
        A, B, K = linear_feedback(pb, x, u, T, dynamics)
    except (ProblemError, np.linalg.LinAlgError, RuntimeError) as exc:  # RuntimeError: CasADi (e.g. no Jacobian)
        logger.warning("no feedback gains along the plan of '%s': %s", pb.model.name, exc)
        return PlanCheck(None, None, float("nan"), None)
    xr = replay_with_feedback(plant, x, u, K, float(T) / pb.steps, substeps, x0=x_init)
    disc = discretisation_check(pb, x, u, T, fine_substeps=substeps, dynamics=dynamics, closed_loop=A + B @ K)
    return PlanCheck(K, xr, problem.terminal_error(xr[-1], x_target), disc,
                     saturated_intervals(x, u, K, xr, plant.u_max))


@dataclass(frozen=True, eq=False)
class PlanContext:
    """What a plan's analysis needs besides the plan itself; a solver hands it to its plans
    (:class:`~mpc.nlp.plan.Plan` keeps it privately and computes the analysis from it when asked).

    Attributes:
        problem: the problem the plan solves (its integrator, substeps and weights).
        x_init: the plan's start (nx,).  x_target: its terminal target (nx,).
        plant: the model replayed ("the plant": its f with ``substeps`` RK4 steps per interval).
        substeps: RK4 steps per interval of the replays and of the discretisation check's reference.
        dynamics: an implementation of the model's f to linearise and integrate (e.g. the
            NLP's compiled one), default the model's.
    """

    problem: OptimalControlProblem
    x_init: np.ndarray
    x_target: np.ndarray
    plant: DynamicModel
    substeps: int = FINE_SUBSTEPS
    dynamics: ca.Function | None = None

    def open_loop_replay(self, u: np.ndarray, T: float) -> np.ndarray:
        """States (N+1, nx) reached by the controls u (N, nu) alone on the plant from x_init,
        each held T/N s (all NaN for a plan that is not finite)."""
        u = np.asarray(u, dtype=np.float64)
        if not (np.all(np.isfinite(u)) and np.isfinite(T) and T > 0):
            return np.full((u.shape[0] + 1, self.problem.nx), np.nan)
        return self.plant.replay(self.x_init, u, float(T) / self.problem.steps, self.substeps)

    def terminal_error(self, x_end: np.ndarray) -> float:
        """The problem's terminal error of a final state against x_target (NaN if not finite)."""
        x_end = np.asarray(x_end, dtype=np.float64)
        return self.problem.terminal_error(x_end, self.x_target) if np.all(np.isfinite(x_end)) else float("nan")

    def check(self, x: np.ndarray, u: np.ndarray, T: float) -> PlanCheck:
        """:func:`check_plan` of the plan (x, u, T) in this context."""
        return check_plan(self.problem, x, u, T, x_init=self.x_init, x_target=self.x_target, plant=self.plant,
                          substeps=self.substeps, dynamics=self.dynamics)


def saturated_intervals(plan_x: np.ndarray, plan_u: np.ndarray, K: np.ndarray, replay_x: np.ndarray,
                        u_max: np.ndarray) -> int:
    """On how many intervals the feedback u_k + K_k (x − x_k) of a replay was clipped at ±u_max."""
    N = K.shape[0]
    u_fb = np.asarray(plan_u)[:N] + np.einsum("kij,kj->ki", K, np.asarray(replay_x)[:N] - np.asarray(plan_x)[:N])
    return int(np.count_nonzero(np.any(np.abs(u_fb) > np.asarray(u_max) * (1 + 1e-9), axis=1)))
