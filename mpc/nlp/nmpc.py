"""Nonlinear MPC: re-solve the OCP from each measured state, apply the first control.

:class:`NMPC` has do-mpc's controller shape, ``u = mpc.make_step(y)``, so a closed loop
reads like the block diagram (see :func:`mpc.control.closed_loop.run_closed_loop`). Each step
is warm-started from the previous plan's primal and dual vectors shifted by one interval
(a :class:`~mpc.nlp.plan.WarmStart`) and analyses nothing (the last plan's feedback gains,
replays and discretisation check are computed only if :attr:`NMPC.plan` is asked for them);
if the solver fails, the controller applies the shifted previous plan's next control and
says so in the step record. Each solve but the first has a time budget (default: the
sampling period) of this process's CPU time, so that the other processes of a shared machine
do not cut it short (on a core of its own, CPU and wall time are the same): a solve stopped by
it is cut short (its record's status starts with 'time budget'). A cut solve whose iterate
already satisfies the constraints (violation at most :data:`USABLE_VIOLATION`: the dynamics'
defects, the bounds) is applied and warm-starts the next step, so that the NMPC converges
over the steps as a real-time iteration does; else the step counts as failed and applies the
previous plan. The first solve, with no plan to fall back on, has the solver's ``max_wall_time``. Targets, reference trajectories and the offset-free disturbance estimate
are parameters of the compiled NLP (:mod:`mpc.formulation.references`, :mod:`mpc.control.offset_free`):
:meth:`NMPC.set_target` and :meth:`NMPC.set_reference` never recompile.
"""

from __future__ import annotations

import logging
import math
import time
from typing import Any

import numpy as np

from mpc.control.offset_free import DisturbanceEstimator
from mpc.control.records import StepRecord
from mpc.exceptions import ProblemError
from mpc.formulation.model import check_state_magnitude
from mpc.formulation.problem import OptimalControlProblem
from mpc.formulation.references import (
    ReferenceSchedule,
    ReferenceTrajectory,
    ScheduledReferences,
)
from mpc.nlp.plan import Plan, WarmStart
from mpc.nlp.solver import OCPSolver
from toolkit import threads
from toolkit.validation import as_positive, as_vector

__all__ = ["NMPC", "USABLE_VIOLATION"]

#: Largest constraint violation (state units: rad, m, rad/s, m/s) of a solve cut short by
#: the step budget whose iterate is still applied: its first torque is inside the bounds,
#: and the defects are those a plan's own discretisation check tolerates.
USABLE_VIOLATION = 1e-4

logger = logging.getLogger(__name__)


class NMPC(ScheduledReferences):
    """Receding-horizon controller on an :class:`~mpc.formulation.problem.OptimalControlProblem` with a fixed horizon.

    Args:
        problem: the prediction problem (its x0 is ignored: each step starts at the
            measurement); sampling period = horizon / steps.
        solver: as for :class:`~mpc.nlp.solver.OCPSolver` ('auto': FATROP).
        offset_free: estimate an input disturbance d (:class:`~mpc.control.offset_free.DisturbanceEstimator`)
            and predict with f(x, u + d): no steady error under a constant model error.
        disturbance_gain: the estimator's gain κ ∈ (0, 1].
        reference: a :class:`~mpc.formulation.references.ReferenceTrajectory` to track (default: the problem's set point).
        blas_threads: BLAS/OpenMP threads inside :meth:`make_step` (:mod:`toolkit.threads`;
            default 1 or ``PINMPC_BLAS_THREADS``; None leaves them alone).
        time_budget: CPU-time budget of each solve after the first (s; default None: the
            sampling period; ``math.inf``: the solver's ``max_wall_time``).
        options: :class:`~mpc.nlp.solver.OCPSolver`'s (max_iter, max_wall_time, hessian, ...).
    """

    def __init__(self, problem: OptimalControlProblem, solver: str = "auto", *, compile: bool = True,
                 offset_free: bool = False, disturbance_gain: float = 0.5, reference: ReferenceTrajectory | None = None,
                 blas_threads: Any = threads.DEFAULT, time_budget: float | None = None,
                 **options: Any):
        if not isinstance(problem, OptimalControlProblem):
            raise ProblemError(f"problem must be an mpc.formulation.problem.OptimalControlProblem, got {type(problem).__name__}")
        if problem.free_time:
            raise ProblemError("NMPC needs a fixed prediction horizon (horizon=None given)")
        self.problem = problem
        self.threads = threads.blas_threads(blas_threads)
        # The plans of a closed loop are not checked on the meshes one by one (the loop is).
        self.ocp = OCPSolver(problem, solver, compile=compile, warm_start=True, **{"collision_check": False, **options})
        self.dt = float(problem.horizon) / problem.steps
        #: each solve's budget after the first (s); None: the solver's max_wall_time
        self.time_budget: float | None = (self.dt if time_budget is None else None if time_budget == math.inf
                                          else as_positive(time_budget, "time_budget", error=ProblemError))
        self.schedule = ReferenceSchedule(problem)
        if reference is not None:
            self.schedule.set_trajectory(reference)
        self.estimator = DisturbanceEstimator(problem, disturbance_gain, self.ocp.dynamics) if offset_free else None
        self.records: list[StepRecord] = []
        self.plan: Plan | None = None
        self._next_u: list[np.ndarray] = []
        self._cost_scale: float | None = None
        self.t = 0.0

    @property
    def build_time_s(self) -> float:
        return self.ocp.build_time_s

    def reset(self) -> None:
        """Forget the plan, the records, the cost scale and the disturbance estimate (a
        reused controller then runs as a new one)."""
        self.records, self.plan, self._next_u, self.t = [], None, [], 0.0
        self._cost_scale = None
        if self.estimator is not None:
            self.estimator.reset()

    def make_step(self, y: np.ndarray) -> np.ndarray:
        """The torque to apply now (N m), given the measured state y (BLAS threads: :attr:`threads`)."""
        with self.threads:
            return self._make_step(y)

    def _make_step(self, y: np.ndarray) -> np.ndarray:
        ms = self.ocp.transcription
        y = check_state_magnitude(as_vector(y, self.problem.nx, "the measured state y", error=ProblemError),
                                  "the measured state y")
        last = self.plan
        warm = None if last is None else WarmStart(ms.layout.shift(last.w), ms.layout.shift(last.lam_w), last.lam_g)
        d = None if self.estimator is None else self.estimator.update(y)
        p = self.schedule.parameters(self.t, d)
        if self._cost_scale is None:
            w0 = ms.initial_guess("interpolation", y, self.schedule.layout.unpack(p).x[-1])
            self._cost_scale = self.ocp.cost_scale(w0, ms.parameters(y, problem_parameters=p))
        budget = None if last is None else self.time_budget  # the first solve has nothing to fall back on
        plan = self.ocp.solve(y, initial_guess="interpolation", warm_start=warm, cost_scale=self._cost_scale,
                              parameters=p, max_wall_time=budget, clock=time.process_time)
        fallback = False
        status = plan.status
        success = plan.success
        if budget is not None and plan.stop is not None and plan.stop.cause == "time limit":
            status = f"time budget {budget:.3g} s exceeded after {plan.iterations} iterations ({plan.status})"
            if (plan.iterations >= 1 and np.all(np.isfinite(plan.u))  # 0: the shifted plan itself
                    and plan.constraint_violation <= USABLE_VIOLATION):
                success = True  # a feasible iterate: applied, and the next solve goes on from it
                status += f"; applied its iterate (constraint violation {plan.constraint_violation:.1e})"
        if success or not self._next_u:
            self.plan = plan
            self._next_u = list(plan.u)
        else:
            fallback = True
            cause = "" if plan.stop is None else f", {plan.stop.cause}"
            logger.warning("t = %.2f s: %s failed (%s%s); applying the previous plan", self.t, plan.solver,
                           plan.status, cause)
        u = self._next_u.pop(0) if self._next_u else np.zeros(self.problem.nu)
        if self.estimator is not None:
            self.estimator.record(y, u)
        rescued = plan.solver if "fallback_from" in plan.extra else ""
        self.records.append(StepRecord(self.t, success, status, plan.iterations, plan.solve_time_s, fallback,
                                       rescued))
        self.t += self.dt
        return np.asarray(u, dtype=np.float64)
