"""Closed-loop MPC runs: toolkit's closed loop plus the MPC's metrics.

The loop is :func:`toolkit.loop.run_loop` (any :class:`~toolkit.protocols.ControllerProtocol`
on any :class:`~toolkit.protocols.PlantProtocol`)::

    y = plant.reset(x0)
    for k in range(n): u = controller.make_step(y); y = plant.make_step(u)

:func:`run_closed_loop` adds what an MPC run reports: the closed-loop cost of the
controller's problem (any objective, :meth:`~mpc.formulation.problem.OptimalControlProblem.stage_costs`),
the final error to the target and the per-step solver reports.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from mpc.exceptions import ProblemError
from toolkit.loop import run_loop
from toolkit.protocols import ControllerProtocol, PlantProtocol
from toolkit.results import write_json
from toolkit.validation import as_periods, as_positive

__all__ = ["ClosedLoopResult", "run_closed_loop"]


@dataclass
class ClosedLoopResult:
    """t (K+1,), true states x (K+1, nx), measurements y (K+1, nx), controls u (K, nu),
    per-step solver report, final state and ‖x_K − x_f‖₂. Controllers with a
    preparation/feedback split (RTI) also report both phase times per step (s).

    Controllers without solver reports (e.g. computed torque) get their wall time per step,
    zero iterations and success; without a problem the cost is NaN and the final error is
    taken to the reference's state at t_K if the controller has one (else NaN)."""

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

    @property
    def failed_steps(self) -> int:
        return int(np.sum(~self.step_success))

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
        return text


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


def run_closed_loop(controller: ControllerProtocol, plant: PlantProtocol, x0: np.ndarray, duration: float, *,
                    progress: bool = False, settings: dict[str, Any] | None = None) -> ClosedLoopResult:
    """Run ``controller`` (make_step(y) -> u) on ``plant`` from x0 for ``duration`` s.

    The closed-loop cost is the controller problem's stage cost summed over the sampling
    instants, Σ Δt l(x_k, u_k; r(t_k)), on the true states (any objective), against the
    references the controller tracked at each instant.
    """
    duration = as_positive(duration, "duration (s)", error=ProblemError)
    dt = float(plant.dt)
    steps = as_periods(duration, dt, "duration", error=ProblemError)
    trace = run_loop(controller, plant, x0, steps, progress=progress)
    x, u = trace.x, trace.u
    pb = getattr(controller, "problem", None)
    task_errors: dict[str, float] = {}
    if pb is None:
        cost = float("nan")
    else:
        refs = getattr(controller, "references_at", None)
        if refs is None:
            cost = float(dt * np.sum(pb.stage_costs(x[:-1], u.reshape(steps, pb.nu))))
        else:
            Xr, Ur, Yr = (np.array(a) for a in zip(*(refs(tk) for tk in trace.t)))
            cost = float(dt * np.sum(pb.stage_costs(x[:-1], u.reshape(steps, pb.nu), Xr[:-1], Ur[:-1])))
            if pb.objective.task_size:  # the task's own error (e.g. a frame's, m) along the loop
                task = np.array([np.linalg.norm(np.array(pb.objective.task_error(ca.DM(xk), ca.DM(yk), pb.nq)))
                                 for xk, yk in zip(x, Yr)])
                task_errors = {"task_error": float(task[-1]), "task_rms_error": float(np.sqrt(np.mean(task**2))),
                               "task_max_error": float(task.max())}
    target = _target(controller, float(trace.t[-1]))
    final_error = float(np.linalg.norm(x[-1] - target)) if target is not None else float("nan")
    if task_errors:  # a task's error is the loop's error, in the task's units (a frame's: m)
        task_errors["joint_space_error"] = final_error
        final_error = task_errors["task_error"]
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
        solver = dict(step_solve_time_s=trace.step_time_s, step_iterations=np.zeros(steps, dtype=int),
                      step_success=np.ones(steps, dtype=bool), step_fallback=np.zeros(steps, dtype=bool),
                      step_status=["ok"] * steps, step_rescued_by=[""] * steps)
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
    )
