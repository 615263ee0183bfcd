"""Nonlinear MPC: re-solve the OCP from each measured state, apply the first control.

:class:`NMPC` has do-mpc's controller shape, ``u = mpc.make_step(y)``, so a closed loop
reads like the block diagram (see :func:`mpc.closed_loop.run_closed_loop`). Each step
is warm-started from the previous plan shifted by one interval; if the solver fails,
the controller applies the shifted previous plan's next control and says so in the
step record.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from scipy.linalg import solve_discrete_are

from toolkit import dynamics
from toolkit.robot import Robot

from .exceptions import ProblemError
from .objectives import LQR
from .plan import Plan
from .problem import SEED_U_MAX, SEED_V_MAX, SEED_XF, RestToRestProblem, joint_space_problem
from .solvers import OCPSolver
from .transcription import MultipleShooting

logger = logging.getLogger(__name__)


@dataclass
class StepRecord:
    """What happened at one sampling instant."""

    t: float
    success: bool
    status: str
    iterations: int
    solve_time_s: float
    fallback: bool = False


def riccati_terminal_weight(problem: RestToRestProblem) -> np.ndarray:
    """P of the discrete algebraic Riccati equation of the linearisation at (x_f, u_f).

    With A, B the Jacobians of one shooting interval x⁺ = F(x, u, Δt) at the target and
    u_f = G(q_f), the stage cost Δt (δxᵀQδx + δuᵀRδu) and V_f = δxᵀPδx bound the
    infinite-horizon LQR cost-to-go near x_f (quasi-infinite horizon MPC).
    """
    if not isinstance(problem.objective, LQR):
        raise ProblemError("riccati_terminal_weight needs an LQR objective")
    ms = MultipleShooting(problem.with_(terminal="cost", terminal_weight=1.0))
    n = problem.robot.nv
    dt = float(problem.horizon) / problem.steps
    xf = problem.xf
    uf = dynamics.gravity(problem.robot, xf[:n])
    x, u = ca.SX.sym("x", problem.nx), ca.SX.sym("u", n)
    Fx = ms.F(x, u, dt)
    A = np.array(ca.Function("A", [x, u], [ca.jacobian(Fx, x)])(xf, uf))
    B = np.array(ca.Function("B", [x, u], [ca.jacobian(Fx, u)])(xf, uf))
    Q, R = problem.objective.matrices(problem.nx, n)
    return solve_discrete_are(A, B, dt * Q, dt * R)


def seed_mpc_problem(robot, *, seed_settings: bool = False, horizon: float = 1.0, sampling: float = 0.1,
                     **overrides) -> RestToRestProblem:
    """The MPC of seed 001 §4: LQR stage cost, prediction ``horizon`` s sampled every ``sampling`` s.

    ``seed_settings=True``: Q = I, R = I (u in N m) and β ‖x_N − x_f‖² with β = 1e4, as the
    seed states it. Default: Bryson-scaled R = I / u_max² (torques relative to their
    bound) and the Riccati terminal cost of the linearisation at x_f.
    """
    steps = int(round(horizon / sampling))
    common = dict(robot=robot, x0=np.array([-5.0, -4.0, 0.0, 0.0]), xf=SEED_XF, horizon=horizon, steps=steps,
                  integrator="rk4", u_max=SEED_U_MAX, v_max=SEED_V_MAX, terminal="cost")
    common.update(overrides)
    if seed_settings:
        return RestToRestProblem(objective=LQR(), terminal_weight=1e4, **common)
    n = robot.nv
    pb = RestToRestProblem(objective=LQR(Q=np.eye(2 * n), R=np.eye(n) / SEED_U_MAX**2), terminal_weight=1.0, **common)
    return pb.with_(terminal_weight=riccati_terminal_weight(pb))


def joint_space_mpc_problem(robot: Robot, *, steps: int = 20, sampling: float = 0.05,
                            **overrides: Any) -> RestToRestProblem:
    """Joint-space rest-to-rest MPC for any fixed-base robot with its URDF limits.

    :func:`~mpc.problem.joint_space_problem` (motion and bounds) with the default MPC
    cost of :func:`seed_mpc_problem`: Q = I, Bryson-scaled R = diag(1/u_max²)
    and the Riccati terminal cost of the linearisation at x_f; horizon = steps · sampling.
    """
    n = robot.nv
    u_max = np.asarray(overrides.get("u_max", robot.model.effortLimit), dtype=np.float64)
    obj = LQR(Q=np.eye(2 * n), R=np.diag(1.0 / np.broadcast_to(u_max, (n,)) ** 2))
    settings = dict(horizon=steps * sampling, steps=steps, integrator="rk4", terminal="cost", terminal_weight=1.0)
    settings.update(overrides)
    pb = joint_space_problem(robot, obj, **settings)
    return pb.with_(terminal_weight=riccati_terminal_weight(pb))


def shift(ms: MultipleShooting, values: np.ndarray) -> np.ndarray:
    """A decision vector moved one interval forward, the last stage repeated."""
    X, U, T = ms.layout.unpack(values)
    X = np.vstack([X[1:], X[-1:]])
    U = np.vstack([U[1:], U[-1:]])
    return ms.layout.pack(X, U, T)


class NMPC:
    """Receding-horizon controller on a :class:`RestToRestProblem` with a fixed horizon.

    Args:
        problem: the prediction problem (its x0 is ignored: each step starts at the
            measurement); sampling period = horizon / steps.
        solver: as for :class:`~mpc.solvers.OCPSolver` ('auto': FATROP).
    """

    def __init__(self, problem: RestToRestProblem, solver: str = "auto", *, compile: bool = True, **options):
        if problem.free_time:
            raise ProblemError("NMPC needs a fixed prediction horizon (horizon=None given)")
        self.problem = problem
        self.ocp = OCPSolver(problem, solver, compile=compile, warm_start=True, **options)
        self.dt = float(problem.horizon) / problem.steps
        self.records: list[StepRecord] = []
        self.plan: Plan | None = None
        self._next_u: list[np.ndarray] = []
        self._cost_scale: float | None = None
        self.t = 0.0

    @property
    def build_time_s(self) -> float:
        return self.ocp.build_time_s

    def reset(self) -> None:
        self.records, self.plan, self._next_u, self.t = [], None, [], 0.0

    def make_step(self, y: np.ndarray) -> np.ndarray:
        """The torque to apply now (N m), given the measured state y."""
        ms = self.ocp.transcription
        y = np.asarray(y, dtype=np.float64)
        if self.plan is None:
            warm = None
        else:
            warm = Plan(**{**self.plan.__dict__})
            warm.w = shift(ms, self.plan.w)
            warm.lam_w = shift(ms, self.plan.lam_w)
        if self._cost_scale is None:
            w0 = ms.initial_guess("interpolation", y)
            self._cost_scale = self.ocp.cost_scale(w0, ms.parameters(y, self.problem.xf, 1.0))
        plan = self.ocp.solve(y, initial_guess="interpolation", warm_start=warm, cost_scale=self._cost_scale,
                              replay_controls=False)
        fallback = False
        if plan.success or not self._next_u:
            self.plan = plan
            self._next_u = list(plan.u)
        else:
            fallback = True
            logger.warning("t = %.2f s: %s failed (%s); applying the previous plan", self.t, plan.solver, plan.status)
        u = self._next_u.pop(0) if self._next_u else np.zeros(self.problem.nu)
        self.records.append(StepRecord(self.t, plan.success, plan.status, plan.iterations, plan.solve_time_s, fallback))
        self.t += self.dt
        return np.asarray(u, dtype=np.float64)
