r"""The RTI controller: one SQP step per sampling instant, split into preparation and feedback.

Per call of :meth:`RTIController.make_step`:

* **feedback** (the measurement y has arrived): δ0 = y − x̄₀; ũ₀ from the prepared affine
  map if its active set holds, else the prepared QP moved to δ0 and solved by proxqp
  (from the prediction's solution with its factorisation, or from the shifted
  multipliers); u₀ = u_max ũ₀ is returned;
* **preparation** (for the next instant): fold the QP step into the iterate, shift it by
  one interval, linearise, load the QP and (``predictor``) solve it at δ0 = 0.

**Recovery** (``recovery='relinearise'``): when the feedback QP fails (infeasible after a
state jump or a wild measurement, or proxqp's iteration limit), the iterate is
re-initialised at the measurement (the plan's torques simulated from y), the QP is
linearised there and solved with its state rows softened by an exact L1 penalty; the
step's record says so (``fallback``, ``status``). See :mod:`mpc.rti.recovery`.

**Time budget** (``step_budget_s``, default the sampling period Δt; the first step's
initial SQP: ``init_budget_s``, default the prediction horizon T): each QP solve of a step
is capped at the proxqp iterations the rest of the budget allows at the controller's
measured time per iteration (:meth:`~mpc.rti.qp.RTIQP.budget`); a feedback QP that fails
once the budget is spent is not recovered (the shifted previous plan's torque is applied),
the preparation's prediction solve is skipped when nothing is left, and the initial SQP
stops between iterations. The step's record says so (``over_budget``). An initial SQP
whose QP failed applies the torque that holds the measured posture (gravity compensation,
clipped to the torque limits), not its untried iterate.

The QP form (condensed, sparse or riccati) is the :class:`~mpc.rti.qp.RTIQP` object's
business; the controller only drives its protocol.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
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
from mpc.rti.budget import StepBudget, time_budget
from mpc.rti.condensed import CondensedQP
from mpc.rti.functions import BufferedFunction, compiled_rti_functions
from mpc.rti.qp import RTIQP
from mpc.rti.recovery import Recovery
from mpc.rti.riccati import RiccatiQP
from mpc.rti.sparse import SparseQP
from mpc.transcription import guesses
from mpc.transcription.guesses import nlp_layout
from mpc.transcription.hessian import resolve_hessian
from toolkit import threads

__all__ = ["CONDENSED_MAX_CONTROLS", "QP_FORMS", "RECOVERIES", "RTIController", "RTIStepRecord", "resolve_qp_form"]

logger = logging.getLogger(__name__)

_QP_CLASSES: dict[str, type[RTIQP]] = {"condensed": CondensedQP, "sparse": SparseQP, "riccati": RiccatiQP}
#: The QP forms of :class:`RTIController` (``qp=``); 'auto' picks one (:func:`resolve_qp_form`).
QP_FORMS = (*_QP_CLASSES, "auto")
#: Under ``qp='auto'``, horizons with at most this many torque unknowns (N nu) get the
#: condensed QP, longer ones the Riccati QP. The condensed QP's dense factorisation grows as
#: (N nu)³, the Riccati recursion as N (nx + nu)³; the threshold is where
#: ``benchmarks/realtime_mpc.py`` finds the two step times equal.
CONDENSED_MAX_CONTROLS = 60


def resolve_qp_form(qp: str, steps: int, nu: int) -> str:
    """The QP form for ``qp`` on a horizon of ``steps`` intervals with ``nu`` controls: itself,
    or for 'auto' 'condensed' up to :data:`CONDENSED_MAX_CONTROLS` unknowns (its affine
    feedback makes the shortest feedback), else 'riccati'."""
    if qp not in QP_FORMS:
        raise ProblemError(f"unknown QP form '{qp}': choose one of {', '.join(QP_FORMS)}")
    if qp != "auto":
        return qp
    return "condensed" if steps * nu <= CONDENSED_MAX_CONTROLS else "riccati"


#: What :class:`RTIController` does when the QP fails (``recovery=``).
RECOVERIES = ("relinearise", "none")


@dataclass
class RTIStepRecord(StepRecord):
    """A :class:`~mpc.nlp.nmpc.StepRecord` plus the RTI's phase times.

    ``iterations`` counts proxqp (or HPIPM) iterations of this step's QP (its prediction solve in the
    previous preparation plus the feedback solve; 0 when the previous active set gave the
    solution and the affine feedback held); ``solve_time_s`` is the whole step (feedback
    + preparation). ``feedback_time_s`` runs from the measurement's arrival to u₀;
    ``preparation_time_s`` is the preparation run in this call after the feedback, i.e.
    for the next sampling instant. Step 0 is the initial SQP to convergence (all in
    ``feedback_time_s``). ``qp_status``: proxqp's status of the feedback solve, or
    'AFFINE_FEEDBACK'.

    A step whose feedback QP failed has ``fallback`` True and its ``status`` says what was
    applied: the re-linearised QP's torque ('recovered by the QP re-linearised at the
    measured state'), the soft-constrained QP's ('... outside the re-linearised QP's
    feasible set; applied the soft-constrained QP (largest violation v)'), both with
    ``success`` True, or one sample of the shifted previous plan (``success`` False).
    Its ``feedback_time_s`` includes the recovery (u₀ waits for it), ``iterations`` the
    recovery's proxqp iterations. ``over_budget``: the step's time budget ran out (a
    recovery or a prediction skipped, an initial SQP stopped; the status says which).
    """

    preparation_time_s: float = 0.0
    feedback_time_s: float = 0.0
    sqp_iterations: int = 1
    qp_status: str = ""
    over_budget: bool = False


class RTIController(Recovery, ScheduledReferences):
    """Real-time iteration NMPC with ``make_step(y) -> u`` (drop-in for :class:`~mpc.nlp.nmpc.NMPC`).

    Args:
        problem: fixed-horizon :class:`OptimalControlProblem` (its x0 is ignored: each step
            starts at the measurement); sampling period Δt = horizon / steps. Its own
            dynamics, its ``path_constraint`` and its ``collision`` constraint (obstacle and
            self-collision distances ≥ the margin, the obstacles' poses at each node's time)
            are supported: linearised rows on nodes 1..N, with the Gauss-Newton Hessian only
            (the constraints' curvature is not modelled). Every pair of the collision
            constraint has a row on every node: the QP's size is fixed when it is built, and
            which pairs come close changes along a motion (a pair that starts inside its
            margin is held to its starting distance instead).
        hessian: 'gauss-newton' (least-squares objectives; also what 'auto' gives, see
            :func:`mpc.transcription.hessian.resolve_hessian`) or 'exact' (Hessian of the Lagrangian,
            each stage block's eigenvalues clipped at ``regularization``).
        qp: 'condensed' (dense proxqp on the torque steps), 'sparse' (sparse proxqp on
            the stage-wise QP), 'riccati' (HPIPM's Riccati interior point on the
            stage-wise QP, :mod:`mpc.rti.riccati`; no affine feedback) or 'auto'
            (condensed for short horizons of few controls, else riccati:
            :func:`resolve_qp_form`); :attr:`qp_form` is the form chosen.
        warm_start: start each QP from the shifted previous multipliers (and a zero
            primal step, i.e. the shifted previous primal solution); False starts proxqp
            cold (its equality-constrained initial guess).
        predictor: in the preparation phase, also solve the QP at the predicted state
            (Δx₀ = 0, i.e. x₀ = the shifted plan's x₁); the feedback then only updates the
            vectors that depend on y and restarts proxqp from that solution with its
            factorisation reused (a shorter feedback, a longer preparation).
        affine_feedback: (condensed QP with ``predictor``) in the preparation, also
            differentiate the predicted QP solution with respect to Δx₀ on its active set
            (one KKT solve); the feedback then evaluates that affine map and checks that
            the active set still holds (primal feasibility, multiplier signs), which
            makes the result the QP's exact solution; if it does not hold, proxqp solves.
        regularization: added to the Gauss-Newton Hessian's diagonal / eigenvalue floor
            of the exact Hessian's stage blocks.
        qp_eps_abs, qp_max_iter: proxqp's absolute tolerance and iteration limit (HPIPM's
            tolerance and iteration limit, capped at 100, for ``qp='riccati'``).
        init_max_iter, init_tol: SQP iterations on the first state (from the
            interpolation guess) until ‖Δw‖∞ ≤ init_tol.
        compile: run the generated functions as compiled C (cached on disk).
        recovery: what a failed feedback QP does. 'relinearise': re-initialise the iterate
            at the measured state (its torques simulated from y), linearise there and
            solve that QP with its state and path rows softened by the exact L1 penalty
            ``soft_penalty`` (:meth:`~mpc.rti.qp.RTIQP.solve_soft`); see
            :meth:`_recover`. Normal steps are untouched. 'none': apply the shifted
            previous plan's torque and keep the iterate (which, after a state jump, fails
            again at every later step and ends holding one torque).
        soft_penalty: ρ of the L1 penalty, in the cost's units per unit of state-bound
            violation (rad, rad/s); exact (the soft QP's solution is the hard QP's whenever
            that one is feasible) once ρ exceeds the hard QP's largest multiplier. The
            seed arm's multipliers stay below 10 even under measurement noise: the default
            1e4 leaves three orders of magnitude; 1e2 is already too small there (the soft
            solution of an infeasible QP then trades violation for cost).
        offset_free, disturbance_gain, reference: as for :class:`~mpc.nlp.nmpc.NMPC`
            (the disturbance estimate and the references are parameters of the compiled
            functions: a new target or reference never recompiles). The estimate updated
            at a measurement enters the QP prepared after it (one sample later).
        step_budget_s: the time budget of a step (s; see the module's docstring); None: the
            sampling period Δt; ``math.inf``: none.
        init_budget_s: the time budget of the first step's initial SQP (s); None: the
            prediction horizon T; ``math.inf``: none.
        blas_threads: BLAS/OpenMP threads inside :meth:`make_step` (default 1, or the
            ``PINMPC_BLAS_THREADS`` environment variable; None leaves them alone): see
            :mod:`toolkit.threads`. Calls of :meth:`preparation`, :meth:`feedback` or
            :meth:`iterate` from outside can be wrapped in ``with controller.threads:``.

    Attributes:
        problem, dt, build_time_s, records (list of :class:`RTIStepRecord`),
        layout (:class:`~mpc.transcription.layout.NLPLayout` of the iterate), codegen (build info),
        w (current iterate, stage-wise), Y (dynamics multipliers, exact Hessian),
        t (time of the next step), qp (the :class:`~mpc.rti.qp.RTIQP`), recovery,
        soft_penalty, step_budget_s, init_budget_s (s).
    """

    def __init__(
        self,
        problem: OptimalControlProblem,
        *,
        hessian: str = "gauss-newton",
        qp: str = "auto",
        warm_start: bool = True,
        predictor: bool = True,
        affine_feedback: bool = True,
        regularization: float | None = None,
        qp_eps_abs: float = 1e-8,
        qp_max_iter: int = 1000,
        init_max_iter: int = 100,
        init_tol: float = 1e-9,
        compile: bool = True,
        recovery: str = "relinearise",
        soft_penalty: float = 1e4,
        offset_free: bool = False,
        disturbance_gain: float = 0.5,
        reference: ReferenceTrajectory | None = None,
        step_budget_s: float | None = None,
        init_budget_s: float | None = None,
        blas_threads: Any = threads.DEFAULT,
    ):
        start = time.perf_counter()
        # Small dense algebra: BLAS threads cost more than they give (toolkit.threads).
        self.threads = threads.blas_threads(blas_threads)
        if problem.free_time:
            raise ProblemError("the RTI controller needs a fixed prediction horizon (horizon=None given)")
        if problem.terminal == "task":
            raise ProblemError("the RTI controller takes terminal='equality' or 'cost', not 'task': use "
                               "terminal='cost' (the objective's task residual is in the terminal cost)")
        hessian = resolve_hessian(hessian, problem.model.f, solver="rti")
        qp = resolve_qp_form(qp, problem.steps, problem.nu)
        for name, given in (("path_constraint", problem.path_constraint), ("collision", problem.collision)):
            if given is not None and hessian == "exact":
                raise ProblemError(f"hessian='exact' does not include the {name}'s curvature: "
                                   f"use hessian='gauss-newton' for a problem with a {name}")
        if not (qp_eps_abs > 0 and qp_max_iter >= 1 and init_max_iter >= 1):
            raise ProblemError("qp_eps_abs must be > 0, qp_max_iter and init_max_iter >= 1")
        if recovery not in RECOVERIES:
            raise ProblemError(f"unknown recovery '{recovery}': choose one of {', '.join(RECOVERIES)}")
        if not (math.isfinite(soft_penalty) and soft_penalty > 0):
            raise ProblemError(f"soft_penalty must be a positive finite number, got {soft_penalty}")
        self.recovery, self.soft_penalty = recovery, float(soft_penalty)
        self.problem = pb = problem
        self.hessian, self.qp_form, self.warm_start = hessian, qp, bool(warm_start)
        self.predictor = bool(predictor)
        self.regularization = float(regularization if regularization is not None
                                    else (0.0 if hessian == "gauss-newton" else 1e-6))
        self.init_max_iter, self.init_tol = int(init_max_iter), float(init_tol)
        self.dt = float(pb.horizon) / pb.steps
        self.step_budget_s = time_budget(step_budget_s, self.dt, "step_budget_s")
        self.init_budget_s = time_budget(init_budget_s, float(pb.horizon), "init_budget_s")
        self.budget = StepBudget()
        self.layout = nlp_layout(pb)
        nx, nu, N = pb.nx, pb.nu, pb.steps
        self.nx, self.nu, self.N = nx, nu, N

        funs, self.codegen = compiled_rti_functions(pb, hessian, compile=compile)
        self.schedule = ReferenceSchedule(pb)
        if reference is not None:
            self.schedule.set_trajectory(reference)
        self.estimator = (DisturbanceEstimator(pb, disturbance_gain, predict=funs["rti_predict"]) if offset_free
                          else None)
        self.p = self.schedule.p  # the parameters the compiled functions read (references, d)
        self.w = np.zeros(self.layout.n_w)
        self.Y = np.zeros(nx * N)  # dynamics multipliers (column k: constraint x_{k+1} = F(x_k, u_k))
        self.qp = _QP_CLASSES[qp](pb, funs, self.w, self.Y, self.p, hessian=hessian,
                                  regularization=self.regularization,
                                  warm_start=self.warm_start, eps_abs=qp_eps_abs, max_iter=qp_max_iter)
        self.numpy_condensing = self.qp.numpy_condensing
        self.affine_feedback = bool(affine_feedback) and self.predictor and self.qp.supports_affine
        self._n_pc = self.qp.stages.n_pc  # path rows in all (N per bounded component)
        self._w_shift = self.layout.shift(np.arange(self.layout.n_w, dtype=np.float64)).astype(np.int64)
        self._w_tmp = np.zeros(self.layout.n_w)
        self._d0, self._u_new = np.zeros(nx), np.zeros(nu)
        self._w_x0, self._w_u0 = self.w[:nx], self.w[nx: nx + nu]  # views of x̄₀ and ū₀
        self._u_max, self._neg_u_max = pb.u_max.copy(), -pb.u_max
        self._rollout = BufferedFunction(funs["rti_rollout"], [self.w, self.p])
        nz = nx + nu
        self._w_x1N = np.concatenate([k * nz + np.arange(nx) for k in range(1, N + 1)])
        self._w_u = np.concatenate([k * nz + nx + np.arange(nu) for k in range(N)])  # the scaled torques ũ_k
        self._w_saved, self._Y_saved = np.zeros_like(self.w), np.zeros_like(self.Y)
        self._feas_tol = max(1e-6, 100.0 * qp_eps_abs)  # a soft solution with |t| below it is feasible
        self.reset()
        self.build_time_s = time.perf_counter() - start

    # -- public API --------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the iterate, the multipliers and the records (next step starts cold)."""
        self.records: list[RTIStepRecord] = []
        self.t = 0.0
        self._initialised = False
        self._prepared = False   # the QP of the current iterate is linearised
        self._loaded = False     # ... and loaded in proxqp
        self._predicted = False  # ... and solved at the predicted state (proxqp holds its factorisation)
        self._affine_ready = False  # ... or its affine map on the predicted active set is ready
        self._pending = False    # a feedback solution not yet folded into the iterate
        self._pending_affine = False  # ... and it is the affine map's
        self._prep_iterations = 0
        self._infeasible_samples = 0  # consecutive samples whose re-linearised QP was infeasible
        self.w[:] = 0.0
        self.Y[:] = 0.0
        self.qp.clear_warm_start()
        self.last_qp_iterations = 0
        self._last_status: Any = None
        if self.estimator is not None:
            self.estimator.reset()
        self.schedule.parameters(0.0)

    def _parameters_changed(self) -> None:
        """New parameters for the sampling instant the iterate is prepared for: re-prepare."""
        self.schedule.parameters(self.t, None if self.estimator is None else self.estimator.d)
        self._prepared = self._predicted = self._affine_ready = self._loaded = False

    @property
    def last_qp_status(self) -> str:
        """proxqp's status of the last QP solve, e.g. 'PROXQP_SOLVED' ('' before any)."""
        return "" if self._last_status is None else str(self._last_status).rsplit(".", 1)[-1]

    @property
    def plan(self) -> tuple[np.ndarray, np.ndarray]:
        """The current iterate as (X (N+1, nx), U (N, nu) in N m)."""
        self.commit()
        X, Ut, _ = self.layout.unpack(self.w)
        return X, Ut * self.problem.u_max

    def make_step(self, y: np.ndarray) -> np.ndarray:
        """The torque to apply now (N m), given the measured state y.

        First call: SQP iterations to convergence from the interpolation guess. Then per
        call: feedback (embed y, solve the prepared QP, u₀ is ready), then the
        preparation of the next sampling instant (fold the QP step into the iterate,
        shift, linearise, load and predict the next QP). BLAS threads: :attr:`threads`.
        """
        with self.threads:
            return self._make_step(y)

    def _make_step(self, y: np.ndarray) -> np.ndarray:
        t0, cpu0 = time.perf_counter(), time.process_time()
        y = self._check_state(y)
        try:
            if not self._initialised:
                self.budget.start(self.init_budget_s, cpu0)
                u, success, fallback, status, qp_iters, sqp_iters = self._initialise(y)
                t1 = time.perf_counter()
            else:
                self.budget.start(self.step_budget_s, cpu0)
                qp_iters = self._prep_iterations
                u, ok = self.feedback(y)
                qp_iters += self.last_qp_iterations
                success, fallback, sqp_iters = ok, not ok, 1
                status = "solved"
                if ok:
                    self._infeasible_samples = 0
                elif self.budget.spent():  # no time left to recover: the shifted plan's torque
                    self.budget.over = True
                    status = (f"QP failed ({self.last_qp_status}); the step's time budget of "
                              f"{self.step_budget_s:.3g} s is spent: applied the shifted previous plan")
                    logger.warning("t = %.2f s: %s", self.t, status)
                    success = False
                else:  # the recovery is on the feedback's path: u waits for it
                    failed_status = self._last_status
                    u, success, status, extra = self._recover(y, u)
                    qp_iters += extra
                    self._last_status = failed_status
                t1 = time.perf_counter()
            qp_status = self.last_qp_status  # the feedback's (the preparation below solves the next QP)
            d = None
            if self.estimator is not None:  # after the feedback: its estimate enters the next QP only
                d = self.estimator.update(y)
                self.estimator.record(y, u)
            self.commit()
            self._shift()
            self.schedule.parameters(self.t + self.dt, d)
            self.preparation()
        finally:
            self.budget.stop()
        t2 = time.perf_counter()
        self.records.append(RTIStepRecord(self.t, bool(success), status, int(qp_iters), t2 - t0, bool(fallback),
                                          preparation_time_s=t2 - t1, feedback_time_s=t1 - t0,
                                          sqp_iterations=int(sqp_iters), qp_status=qp_status,
                                          over_budget=self.budget.over))
        self.t += self.dt
        return u

    def _initialise(self, y: np.ndarray) -> tuple[np.ndarray, bool, bool, str, int, int]:
        """The first step: SQP iterations from the interpolation guess within the initial
        budget. (u, success, fallback, status, QP iterations, SQP iterations); a first QP
        that failed leaves the untried guess: its torques are replaced by the one that holds
        the measured posture, which is applied (fallback)."""
        info = self.iterate(y, self.init_max_iter, self.init_tol, budget=True)
        self._initialised = True
        fallback = info["qp_failed"] and info["iterations"] == 1  # no step taken from the guess
        if fallback:  # the hold is the plan a failed next step falls back on, too
            hold = self.problem.model.holding_control(y[: self.problem.nq]) / self._u_max
            self.w[self._w_u] = np.tile(np.clip(hold, -1.0, 1.0), self.N)
            u = self._torque(self.w[self.nx: self.nx + self.nu])
        else:
            u = np.clip(self.w[self.nx: self.nx + self.nu], -1.0, 1.0) * self.problem.u_max
        if info["converged"]:
            status = f"initialised by {info['iterations']} SQP iterations"
        else:
            status = (f"initial SQP not converged after {info['iterations']} iterations "
                      f"(|dw| = {info['step_norm']:.1e})")
            if info["over_budget"]:
                self.budget.over = True
                status += f"; its time budget of {self.init_budget_s:.3g} s is spent"
            if fallback:
                status += ": applied the torque that holds the measured posture"
        return u, bool(info["converged"]), fallback, status, info["qp_iterations"], info["iterations"]

    def preparation(self) -> None:
        """Everything that does not need the new state: fold the last QP step into the
        iterate, linearise around it, load the QP into proxqp and (``predictor``) solve
        it at the predicted state Δx₀ = 0, so that the feedback starts from that solution
        and reuses proxqp's factorisation.

        With ``affine_feedback`` the previous QP's active set is tried first: if the KKT
        point on it is feasible with multipliers of the right sign, it is the predicted
        QP's solution and proxqp is loaded only if the feedback needs it."""
        self.commit()
        qp = self.qp
        qp.linearise()
        self._prepared = True
        self._predicted = False
        self._prep_iterations = 0
        self._loaded = False
        if self.affine_feedback:
            # The shifted multipliers of the previous QP (warm start) or zeros.
            self._affine_ready = qp.prepare_affine(qp.warm_z)
            if self._affine_ready:
                return
        self._load()
        if self.predictor and self.budget.spent():  # no time left in this step: the feedback solves it
            self.budget.over = True
        elif self.predictor:
            self._predicted = self._solve(False)
            self._prep_iterations = self.last_qp_iterations
            if self._predicted and self.affine_feedback:
                self._affine_ready = qp.prepare_affine(qp.results.z)

    def feedback(self, y: np.ndarray) -> tuple[np.ndarray, bool]:
        """Embed the measured state, solve the prepared QP: u₀ (N m) and whether the QP was solved.

        Only what the control waits for: the QP solution is folded into the iterate by
        :meth:`commit` (called by the next preparation). On a QP failure the iterate is
        kept, its first control (the shifted previous plan's) is returned and the warm
        start is dropped.
        """
        if not self._prepared:
            self.preparation()
        self._prepared = False
        d0 = np.subtract(y, self._w_x0, out=self._d0)
        u = self.qp.affine_feedback(d0) if self._affine_ready else None
        if u is not None:
            self.last_qp_iterations, self._last_status = 0, "AFFINE_FEEDBACK"
            self._pending = self._pending_affine = True
            return self._torque(u), True
        if not self._loaded:
            self._load()
        self.qp.embed(d0)
        ok = self._solve(self._predicted)
        if ok:
            u = np.add(self._w_u0, self.qp.results.x[self.qp.u0_step], out=self._u_new)
            ok = math.isfinite(u.sum())
        if ok:
            self._pending, self._pending_affine = True, False
        else:
            logger.debug("t = %.2f s: proxqp failed (%s)", self.t, self.last_qp_status)
            u = self._w_u0
            self.qp.clear_warm_start()
        return self._torque(u), ok

    def commit(self) -> None:
        """Fold the last feedback QP solution into the iterate w (and the multipliers)."""
        if not self._pending:
            return
        self._pending = False
        self.qp.commit(self._d0, self._pending_affine)

    def iterate(self, y: np.ndarray, max_iter: int = 100, tol: float = 1e-9,
                initial_guess: str | np.ndarray | None = "interpolation", budget: bool = False) -> dict[str, Any]:
        """Full SQP on a fixed state: preparation + feedback until ‖Δw‖∞ ≤ tol.

        ``initial_guess``: a MultipleShooting strategy name, a decision vector, or None
        (continue from the current iterate). ``budget``: stop between iterations when the
        current step's time budget is spent (the first step's, from :meth:`make_step`).
        Returns {converged, iterations, qp_iterations, step_norm, over_budget (stopped by the
        budget), qp_failed (stopped by a QP that failed, soft one included)}.
        """
        y = self._check_state(y)
        self._pending = False
        if isinstance(initial_guess, str):
            self.w[:] = guesses.initial_guess(self.problem, initial_guess, y)
        elif initial_guess is not None:
            self.w[:] = np.asarray(initial_guess, dtype=np.float64).reshape(-1)
        self.w[: self.nx] = y
        if initial_guess is not None:
            self.Y[:] = 0.0
            self.qp.clear_warm_start()
        qp_iters, step = 0, np.inf
        for it in range(1, int(max_iter) + 1):
            if budget and it > 1 and self.budget.spent():
                return {"converged": False, "iterations": it - 1, "qp_iterations": qp_iters, "step_norm": step,
                        "over_budget": True, "qp_failed": False}
            w_old = self.w.copy()
            self.preparation()
            qp_iters += self._prep_iterations
            _, ok = self.feedback(y)
            qp_iters += self.last_qp_iterations
            if not ok and self.recovery != "none":  # e.g. bounds the full step left infeasible
                ok = self._soft_step()
                qp_iters += self.qp.iterations
            self.commit()
            if not ok:
                return {"converged": False, "iterations": it, "qp_iterations": qp_iters, "step_norm": step,
                        "over_budget": False, "qp_failed": True}
            step = float(np.max(np.abs(self.w - w_old)))
            if step <= tol:
                return {"converged": True, "iterations": it, "qp_iterations": qp_iters, "step_norm": step,
                        "over_budget": False, "qp_failed": False}
        return {"converged": False, "iterations": int(max_iter), "qp_iterations": qp_iters, "step_norm": step,
                "over_budget": False, "qp_failed": False}

    def set_qp_options(self, **settings: Any) -> None:
        """Change proxqp settings (e.g. ``max_iter=1``, ``eps_abs=1e-6``) of the live solver."""
        self.qp.set_options(**settings)

    # -- helpers -----------------------------------------------------------------------
    def _check_state(self, y: np.ndarray) -> np.ndarray:
        if type(y) is not np.ndarray or y.dtype != np.float64 or y.shape != (self.nx,):
            try:
                y = np.asarray(y, dtype=np.float64).reshape(-1)
            except (TypeError, ValueError):
                raise ProblemError(f"the measured state must be a finite vector of length {self.nx}, "
                                   f"got {y!r}") from None
        if y.shape != (self.nx,) or not math.isfinite(y.sum()):
            raise ProblemError(f"the measured state must be a finite vector of length {self.nx}, got {y}")
        return check_state_magnitude(y, "the measured state y")

    def _torque(self, u_scaled: np.ndarray) -> np.ndarray:
        """u = u_max ũ clipped to the bounds (N m), a new array: the caller keeps it."""
        u = u_scaled * self._u_max
        np.minimum(u, self._u_max, out=u)
        return np.maximum(u, self._neg_u_max, out=u)

    def _load(self) -> None:
        self.qp.load()
        self._loaded = True

    def _solve(self, predicted: bool) -> bool:
        """proxqp solve of the loaded QP (records its iterations and status), within the budget."""
        ok = self.budget.solve(self.qp, lambda: self.qp.solve(predicted))
        self.last_qp_iterations, self._last_status = self.qp.iterations, self.qp.status
        return ok

    def _shift(self) -> None:
        """Move the iterate and the multipliers one interval forward (last stage repeated)."""
        np.take(self.w, self._w_shift, out=self._w_tmp)
        self.w[:] = self._w_tmp
        Y = self.Y.reshape(self.N, self.nx)
        Y[:-1] = Y[1:].copy()
        self.qp.shift()
