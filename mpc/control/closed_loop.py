"""Closed-loop MPC runs: toolkit's closed loop plus the MPC's metrics.

The loop is :func:`toolkit.loop.run_loop` (any :class:`~toolkit.protocols.ControllerProtocol`
on any :class:`~toolkit.protocols.PlantProtocol`)::

    y = plant.reset(x0)
    for k in range(n): u = controller.make_step(y); y = plant.make_step(u)

:func:`run_closed_loop` adds what an MPC run reports: the closed-loop cost of the
controller's problem (any objective, :meth:`~mpc.formulation.problem.OptimalControlProblem.stage_costs`),
the final error to the target and the per-step solver reports, the loop's guard and its
count of slow steps:

* **the guard** (:func:`loop_guard`, a :class:`toolkit.guard.DivergenceGuard` from the
  controller's problem): the loop is stopped when the measured state leaves the model's
  bounds by a margin (10 % of a joint's range, 25 % of a velocity limit), when the error to
  the reference (the task's, e.g. a frame's in m, else the state's) grew at every step for
  a second to twice its value and beyond 10 % of its scale (the frame's reach; the state
  bounds' ranges), or when the controller failed N steps in a row (N: its prediction
  horizon's intervals, the plan it falls back on); then the brake (gravity compensated,
  q̈ = −q̇ / T_b, clipped to the torque limits) runs for one prediction horizon. The result
  records the step and the reason (:attr:`ClosedLoopResult.stopped_at_step`,
  :attr:`ClosedLoopResult.stop_reason`);
* **slow steps**: steps after the first (the initial solve, before a real loop's clock
  starts) whose ``make_step`` took longer than the sampling period are counted
  (:attr:`ClosedLoopResult.slow_steps`) and logged as a warning.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from mpc.exceptions import ProblemError
from toolkit.guard import POSITION_MARGIN, VELOCITY_MARGIN, Brake, DivergenceGuard, bound_margins
from toolkit.inverse_kinematics import frame_reach
from toolkit.loop import run_loop
from toolkit.protocols import ControllerProtocol, GuardProtocol, PlantProtocol
from toolkit.results import write_json
from toolkit.validation import as_periods, as_positive

__all__ = ["ERROR_FLOOR", "ClosedLoopResult", "loop_guard", "run_closed_loop"]

logger = logging.getLogger(__name__)

#: The error floor of the guard's growth test, as a fraction of the error's scale: a frame's
#: reach (m) for a task, the norm of the state bounds' finite ranges otherwise.
ERROR_FLOOR = 0.1


@dataclass
class ClosedLoopResult:
    """t (K+1,), true states x (K+1, nx), measurements y (K+1, nx), controls u (K, nu),
    per-step solver report, final state and ‖x_K − x_f‖₂. Controllers with a
    preparation/feedback split (RTI) also report both phase times per step (s).

    Controllers without solver reports (e.g. computed torque) get their wall time per step,
    zero iterations and success; without a problem the cost is NaN and the final error is
    taken to the reference's state at t_K if the controller has one (else NaN).

    A loop its guard stopped has ``stopped_at_step`` k (the controller ran steps 0 … k, the
    brake the rest of ``u``; the per-step reports cover the controller's steps) and
    ``stop_reason``; ``slow_steps`` counts the controller's steps after the first that took
    longer than the sampling period, ``slowest_step_s`` the longest of the controller's steps
    after the first (s)."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    u: np.ndarray
    step_solve_time_s: np.ndarray
    step_iterations: np.ndarray
    step_success: np.ndarray
    step_fallback: np.ndarray
    final_state: np.ndarray
    final_error: float
    cost: float
    build_time_s: float
    settings: dict[str, Any] = field(default_factory=dict)
    preparation_time_s: np.ndarray | None = None
    feedback_time_s: np.ndarray | None = None
    #: per step: the solver's status, and the solver that rescued a failed solve ('' if none)
    step_status: list[str] = field(default_factory=list)
    step_rescued_by: list[str] = field(default_factory=list)
    stopped_at_step: int | None = None
    stop_reason: str = ""
    slow_steps: int = 0
    slowest_step_s: float = 0.0

    @property
    def stopped(self) -> bool:
        """Whether the guard stopped the loop."""
        return self.stopped_at_step is not None

    @property
    def failed_steps(self) -> int:
        return int(np.sum(~self.step_success))

    @property
    def out_of_time_steps(self) -> int:
        """The failed steps that ran out of their time budget (their status says 'time budget')."""
        return sum(not ok and "time budget" in status for ok, status in zip(self.step_success, self.step_status))

    @property
    def median_step_time_s(self) -> float:
        return float(np.median(self.step_solve_time_s))

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        for k, v in d.items():
            if isinstance(v, np.ndarray):
                d[k] = v.tolist()
        d["median_step_time_s"] = self.median_step_time_s
        for k in ("preparation_time_s", "feedback_time_s"):  # only controllers with the two phases
            if d[k] is None:
                del d[k]
        return d

    def save_json(self, path: str | Path) -> Path:
        return write_json(path, self.to_dict())

    def summary(self) -> str:
        st = self.step_solve_time_s
        task = (f" (task; RMS {self.settings['task_rms_error']:.2e}, max {self.settings['task_max_error']:.2e})"
                if "task_rms_error" in self.settings else "")
        text = (f"closed loop {self.t[-1]:.1f} s, {len(st)} steps: final error {self.final_error:.2e}{task}, "
                f"cost {self.cost:.5g}\n"
                f"  step solve time median {np.median(st) * 1e3:.2f} ms, max {np.max(st) * 1e3:.2f} ms; "
                f"{self.failed_steps} failed steps, {int(np.sum(self.step_fallback))} fallbacks"
                + (f", {sum(map(bool, self.step_rescued_by))} rescued by another solver" if any(self.step_rescued_by)
                   else ""))
        if self.feedback_time_s is not None and len(st) > 1:  # step 0 holds the initial solve
            text += (f"\n  feedback median {np.median(self.feedback_time_s[1:]) * 1e6:.0f} us, "
                     f"preparation median {np.median(self.preparation_time_s[1:]) * 1e6:.0f} us")
        if self.slow_steps:
            text += (f"\n  {self.slow_steps} steps slower than the sampling period "
                     f"{self.t[1] - self.t[0]:.3g} s (slowest {self.slowest_step_s:.3g} s)")
        if self.stopped:
            text += f"\n  {self.stop_line()}"
        return text

    def stop_line(self) -> str:
        """One line: when and why the guard stopped the loop ('' if it did not)."""
        if not self.stopped:
            return ""
        dt = self.t[1] - self.t[0]
        settle = len(self.u) - self.stopped_at_step - 1
        line = (f"closed loop stopped at t = {(self.stopped_at_step + 1) * dt:.3g} s: {self.stop_reason}; "
                f"braked for {settle * dt:.3g} s")
        if self.failed_steps and self.out_of_time_steps == self.failed_steps:
            line += (f" (every failed step ran out of its time budget: the controller needs more than "
                     f"{dt:.3g} s per step on this machine; a longer sampling period, the RTI, or no budget "
                     f"(pinmpc: --sampling, --solver rti, --max-wall-time inf))")
        return line


def _target(controller: Any, t_final: float) -> np.ndarray | None:
    """The controller's state reference at t_final (its set point or trajectory), else x_f of
    its problem, else its reference's state at t_final, else None."""
    target_at = getattr(controller, "target_at", None)
    if target_at is not None:
        return np.asarray(target_at(t_final), dtype=np.float64)
    problem = getattr(controller, "problem", None)
    if problem is not None:
        return problem.xf
    reference = getattr(controller, "reference", None)
    if reference is not None:
        sample = reference.sample(t_final)
        return np.concatenate([sample.q, sample.v])
    return None


def _task_error(problem: Any, x: np.ndarray, task_ref: np.ndarray) -> float:
    """‖task residual‖ of the problem's objective at x (e.g. a frame's distance to its target, m)."""
    return float(np.linalg.norm(np.array(problem.objective.task_error(ca.DM(x), ca.DM(task_ref), problem.nq))))


def loop_guard(controller: Any, *, position_margin: float = POSITION_MARGIN, velocity_margin: float = VELOCITY_MARGIN,
               max_failed_steps: int | None = None, growth_time: float = 1.0, error_floor: float | None = None,
               settle_time: float | None = None) -> DivergenceGuard | None:
    """The guard of an MPC controller's closed loop (see the module's docstring), or None
    for a controller without a problem (nothing to take its bounds from).

    Args:
        position_margin, velocity_margin: the margins beyond the model's state bounds, as
            fractions of a joint's range and of a velocity limit (:func:`toolkit.guard.bound_margins`).
        max_failed_steps: K consecutive failed steps that stop the loop; default the
            prediction horizon's intervals N.
        growth_time: how long (s) the error must grow to stop the loop.
        error_floor: the error below which it never counts as growing; default
            :data:`ERROR_FLOOR` times the error's scale.
        settle_time: how long the brake runs (s); default one prediction horizon.
    """
    pb = getattr(controller, "problem", None)
    if pb is None:
        return None
    model = pb.model
    lo, hi = model.state_bounds()
    dt = float(controller.dt)
    settle = float(pb.horizon if settle_time is None else settle_time)
    n = pb.nq

    def inverse_dynamics(q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        return model.input_for_acceleration(np.concatenate([q, v]), a)

    brake = Brake(inverse_dynamics, model.u_max, n, max(settle / 4.0, 2.0 * dt))
    records = getattr(controller, "records", None)
    failed = None if records is None else (lambda: bool(controller.records) and not controller.records[-1].success)
    references = getattr(controller, "references_at", None)
    error, scale = None, np.inf
    if references is not None and pb.objective.task_size:
        frame = getattr(pb.objective, "frame", None)
        robot = model.robot
        scale = frame_reach(robot, frame).radius if robot is not None and frame is not None else np.inf

        def error(t: float, y: np.ndarray) -> float:
            return _task_error(pb, y, references(t)[2])
    elif getattr(controller, "target_at", None) is not None:
        width = hi - lo
        width = width[np.isfinite(width)]
        scale = float(np.linalg.norm(width)) if width.size else np.inf

        def error(t: float, y: np.ndarray) -> float:
            return float(np.linalg.norm(y - controller.target_at(t)))
    robot = model.robot
    names = robot.joint_names if robot is not None and len(robot.joint_names) == n else None
    return DivergenceGuard(lo, hi, bound_margins(lo, hi, n, position_margin=position_margin,
                                                 velocity_margin=velocity_margin), dt, brake,
                           settle_time=settle, error=error,
                           error_floor=ERROR_FLOOR * scale if error_floor is None else error_floor,
                           growth_time=growth_time, failed=failed,
                           max_failed_steps=pb.steps if max_failed_steps is None else max_failed_steps, names=names)


def run_closed_loop(controller: ControllerProtocol, plant: PlantProtocol, x0: np.ndarray, duration: float, *,
                    progress: bool = False, settings: dict[str, Any] | None = None,
                    guard: GuardProtocol | bool | None = True) -> ClosedLoopResult:
    """Run ``controller`` (make_step(y) -> u) on ``plant`` from x0 for ``duration`` s.

    The closed-loop cost is the controller problem's stage cost summed over the sampling
    instants, Σ Δt l(x_k, u_k; r(t_k)), on the true states (any objective), against the
    references the controller tracked at each instant (the brake's steps after a stop
    included).

    ``guard``: True (default) the controller's :func:`loop_guard`, False or None none, or
    any :class:`~toolkit.protocols.GuardProtocol`.
    """
    duration = as_positive(duration, "duration (s)", error=ProblemError)
    dt = float(plant.dt)
    steps = as_periods(duration, dt, "duration", error=ProblemError)
    if guard is True:
        guard = loop_guard(controller)
    trace = run_loop(controller, plant, x0, steps, progress=progress, guard=guard or None)
    x, u = trace.x, trace.u
    ran = len(u)  # the steps run: fewer than asked if the guard stopped the loop
    pb = getattr(controller, "problem", None)
    task_errors: dict[str, float] = {}
    if pb is None:
        cost = float("nan")
    else:
        refs = getattr(controller, "references_at", None)
        if refs is None:
            cost = float(dt * np.sum(pb.stage_costs(x[:-1], u.reshape(ran, pb.nu))))
        else:
            Xr, Ur, Yr = (np.array(a) for a in zip(*(refs(tk) for tk in trace.t)))
            cost = float(dt * np.sum(pb.stage_costs(x[:-1], u.reshape(ran, pb.nu), Xr[:-1], Ur[:-1])))
            if pb.objective.task_size:  # the task's own error (e.g. a frame's, m) along the loop
                task = np.array([_task_error(pb, xk, yk) for xk, yk in zip(x, Yr)])
                task_errors = {"task_error": float(task[-1]), "task_rms_error": float(np.sqrt(np.mean(task**2))),
                               "task_max_error": float(task.max())}
    target = _target(controller, float(trace.t[-1]))
    final_error = float(np.linalg.norm(x[-1] - target)) if target is not None else float("nan")
    if task_errors:  # a task's error is the loop's error, in the task's units (a frame's: m)
        task_errors["joint_space_error"] = final_error
        final_error = task_errors["task_error"]
    ran_controller = ran if trace.stopped_at_step is None else trace.stopped_at_step + 1
    rec = list(getattr(controller, "records", None) or [])
    phases = {}
    if rec and hasattr(rec[0], "solve_time_s"):
        solver = dict(step_solve_time_s=np.array([r.solve_time_s for r in rec]),
                      step_iterations=np.array([r.iterations for r in rec]),
                      step_success=np.array([r.success for r in rec]),
                      step_fallback=np.array([r.fallback for r in rec]),
                      step_status=[str(r.status) for r in rec],
                      step_rescued_by=[str(getattr(r, "rescued_by", "")) for r in rec])
        if hasattr(rec[0], "feedback_time_s"):
            phases = {"preparation_time_s": np.array([r.preparation_time_s for r in rec]),
                      "feedback_time_s": np.array([r.feedback_time_s for r in rec])}
    else:  # no solver: the loop's own timing, nothing can fail
        solver = dict(step_solve_time_s=trace.step_time_s[:ran_controller],
                      step_iterations=np.zeros(ran_controller, dtype=int),
                      step_success=np.ones(ran_controller, dtype=bool),
                      step_fallback=np.zeros(ran_controller, dtype=bool),
                      step_status=["ok"] * ran_controller, step_rescued_by=[""] * ran_controller)
    later = trace.step_time_s[1:ran_controller]  # step 0: the initial solve
    slow = later[later > dt]
    if slow.size:
        logger.warning("%d of %d closed-loop steps took longer than the sampling period %.3g s (slowest %.3g s)",
                       slow.size, later.size, dt, float(slow.max()))
    return ClosedLoopResult(
        t=trace.t,
        x=x,
        y=trace.y,
        u=u,
        **solver,
        final_state=x[-1],
        final_error=final_error,
        cost=cost,
        build_time_s=float(getattr(controller, "build_time_s", 0.0)),
        settings={**(settings or {}), **task_errors},
        **phases,
        stopped_at_step=trace.stopped_at_step,
        stop_reason=trace.stop_reason,
        slow_steps=int(slow.size),
        slowest_step_s=float(later.max()) if later.size else 0.0,
    )
