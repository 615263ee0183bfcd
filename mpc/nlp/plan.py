"""The result of an optimal-control solve: trajectories and the solver's report, and the plan's
analysis (replays on the plant, feedback gains, discretisation check), computed when asked.

A plan's :attr:`Plan.verdict` is 'solved' (the solver converged), 'acceptable' (it stopped
at an iteration or time limit, or an acceptable level, but the plan meets its checks:
:attr:`Plan.acceptance`) or 'failed'; :attr:`Plan.diagnosis` says why in one line."""

from __future__ import annotations

import copy
from dataclasses import asdict, dataclass, field, fields
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from mpc.analysis.clearance import plan_clearance
from mpc.analysis.discretisation import DISCRETISATION_RTOL
from mpc.analysis.feedback import PlanCheck, PlanContext
from mpc.exceptions import AnalysisUnavailableError
from mpc.nlp.diagnosis import CHECKED_CAUSES, SolverStop, slow_solve
from toolkit.results import write_json

__all__ = ["ACCEPTABLE_ERROR", "ANALYSIS_FIELDS", "COLLISION_STATUS", "VERDICTS", "Acceptance", "Plan", "WarmStart"]

#: The checks of a plan that stopped at a limit: its feedback replay ends within this of the
#: target (the problem's terminal error) and its states leave their bounds by at most this ·
#: max(1, max_k ‖x_k‖∞) (state units); its defects and bounds hold to the discretisation
#: check's tolerance (:data:`mpc.analysis.discretisation.DISCRETISATION_RTOL` · the same scale).
ACCEPTABLE_ERROR = 1e-3
#: What a plan is: the solver converged; it stopped at a limit but the plan meets its checks; neither.
VERDICTS = ("solved", "acceptable", "failed")

#: The status of a plan that the solver solved but whose meshes touch along its fine replay.
COLLISION_STATUS = "Collision_Detected"

#: The names of a plan's analysis, in :meth:`Plan.to_dict`'s order: computed when first read.
ANALYSIS_FIELDS = ("replay_x", "replay_terminal_error", "K", "feedback_replay_x", "feedback_replay_terminal_error",
                   "feedback_saturated_intervals", "discretisation_error", "substeps_needed", "rk4_substeps_needed",
                   "discretisation")
#: Fields that stay out of the dictionary: the solver's raw output and the analysis's context.
_UNSERIALISED = ("w", "lam_w", "lam_g", "_context")


@dataclass(frozen=True)
class WarmStart:
    """A starting point for :meth:`~mpc.nlp.solver.OCPSolver.solve`: the decision vector w
    (n_w,) in a plan's layout and, optionally, the multipliers of its bounds lam_w (n_w,) and
    of its constraints lam_g (n_g,) (e.g. a previous plan's, shifted by one interval in MPC)."""

    w: np.ndarray
    lam_w: np.ndarray | None = None
    lam_g: np.ndarray | None = None


@dataclass(frozen=True)
class Acceptance:
    """Whether a plan meets its checks (:attr:`Plan.acceptance`).

    Attributes:
        passed: all of them hold.
        checks: each check with its figure and tolerance, e.g. "defects 3.0e-04 <= 1.0e-03".
        failed: those that do not hold.
    """

    passed: bool
    checks: tuple[str, ...]
    failed: tuple[str, ...]


@dataclass
class Plan:
    """An optimal-control solution and how it was obtained.

    What the solver produced (fields, serialised):

    Attributes:
        t: node times (N+1,), s.  x: states (N+1, nx).  u: torques (N, nu), N m.
        T: horizon (s).  cost: unscaled objective value.
        success, status, iterations: the solver's verdict.
        solve_time_s: time inside the solver call; build_time_s: transcription and
            solver construction (incl. code generation/compilation); wall_time_s: both
            plus the solve's set-up and read-out (not the analysis).
        constraint_violation: max violation of dynamics, boundary and bound constraints.
        terminal_error: the problem's terminal error of x[-1] (the transcription's).
        stop: why the solver stopped (:class:`~mpc.nlp.diagnosis.SolverStop`: the cause,
            the reason in one line, what to try, the limits, the violations and the dual
            infeasibility); None for a plan built by hand.
        w, lam_w, lam_g: the raw primal and dual solution (warm starts; not serialised).
        min_distance: with a collision constraint, coal's smallest distance (m) between the
            meshes along the plan's fine replay (:meth:`record_clearance`), else None.
        closest_approach: its pair, links, time (s) and sampling, else None.

    The analysis (read-only attributes computed from the problem the first time one is read,
    then cached: :attr:`analysis`; a plan built without its problem, by hand or from a file,
    raises :class:`~mpc.exceptions.AnalysisUnavailableError`):

        replay_x: states reached by the controls alone on the plant (the model's f, fine
            RK4): the *open-loop* replay. On an unstable plant it diverges however fine
            the transcription, so it is not the plan's check.
        replay_terminal_error: ‖replay_x[-1] − x_f‖₂ of the open-loop replay.
        K: feedback gains (N, nu, nx) along the plan, u_k(x) = clip(u_k + K_k (x − x_k),
            ±u_max) (:mod:`mpc.analysis.feedback`; crocoddyl's K with the opposite sign), N m per
            state unit; None for a plan that is not finite.
        feedback_replay_x: states of the plant under that feedback (fine RK4, zero-order
            hold): the plan's check.
        feedback_replay_terminal_error: ‖feedback_replay_x[-1] − x_f‖₂.
        feedback_saturated_intervals: on how many intervals of that replay the feedback
            was clipped at ±u_max (a plan at its bounds leaves its feedback no margin).
        discretisation_error: max over the intervals of ‖F(x_k, u_k) − F_fine(x_k, u_k)‖∞,
            the problem's integrator and substeps against fine RK4 from the same (x_k, u_k).
        substeps_needed: substeps of the plan's integrator that make it fine enough
            (verified; = substeps when it is; None: beyond
            :data:`mpc.analysis.discretisation.MAX_SUBSTEPS`).
        rk4_substeps_needed: the RK4 substeps that do, for a too coarse Euler plan.
        discretisation: the whole :class:`mpc.analysis.discretisation.DiscretisationCheck` as a
            dict: tolerances, the defects' effect on the feedback replay's end, the verified
            errors, ``too_coarse`` and ``advice``.
    """

    objective: str
    integrator: str
    steps: int
    substeps: int
    solver: str
    success: bool
    status: str
    iterations: int
    solve_time_s: float
    build_time_s: float
    wall_time_s: float
    cost: float
    T: float
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    constraint_violation: float
    terminal_error: float
    initial_guess: str = "interpolation"
    robot: str = ""
    stop: SolverStop | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    min_distance: float | None = None
    closest_approach: dict[str, Any] | None = None
    # Raw solver output for warm starts (not serialised).
    w: np.ndarray | None = field(default=None, repr=False)
    lam_w: np.ndarray | None = field(default=None, repr=False)
    lam_g: np.ndarray | None = field(default=None, repr=False)
    # What the analysis needs (the problem, start, target, plant; not serialised).
    _context: PlanContext | None = field(default=None, repr=False, compare=False)

    # -- the analysis, when asked ----------------------------------------------------
    @property
    def analysis_available(self) -> bool:
        """Whether the plan can compute its analysis (it holds its problem) or already has it."""
        return self._context is not None or "analysis" in self.__dict__

    def _require_context(self, what: str) -> PlanContext:
        if self._context is None:
            raise AnalysisUnavailableError(
                f"the plan's {what} is unavailable: this plan does not hold the problem it solves (built by hand "
                "or read from a file); plans returned by OCPSolver.solve compute it when asked")
        return self._context

    @cached_property
    def replay_x(self) -> np.ndarray:
        """The open-loop replay (N+1, nx): the controls alone on the plant (computed once)."""
        return self._require_context("open-loop replay").open_loop_replay(self.u, self.T)

    @cached_property
    def replay_terminal_error(self) -> float:
        """‖replay_x[-1] − x_f‖₂ (the problem's terminal error of the open-loop replay)."""
        return self._require_context("open-loop replay").terminal_error(self.replay_x[-1])

    @cached_property
    def analysis(self) -> PlanCheck:
        """The plan's :class:`~mpc.analysis.feedback.PlanCheck`: gains, feedback replay and
        discretisation check (:func:`mpc.analysis.feedback.check_plan`, computed once)."""
        return self._require_context("analysis (feedback gains, feedback replay, discretisation check)").check(
            self.x, self.u, self.T)

    @property
    def K(self) -> np.ndarray | None:
        return self.analysis.K

    @property
    def feedback_replay_x(self) -> np.ndarray | None:
        return self.analysis.feedback_replay_x

    @property
    def feedback_replay_terminal_error(self) -> float:
        return self.analysis.feedback_replay_terminal_error

    @property
    def feedback_saturated_intervals(self) -> int | None:
        return self.analysis.saturated_intervals

    @property
    def discretisation(self) -> dict[str, Any] | None:
        return self.analysis.discretisation_record()

    def _discretisation(self, name: str) -> Any:
        """One figure of the discretisation check (None: no check, a plan that is not finite)."""
        d = self.analysis.discretisation
        return None if d is None else getattr(d, name)

    @property
    def discretisation_error(self) -> float | None:
        return self._discretisation("error")

    @property
    def substeps_needed(self) -> int | None:
        return self._discretisation("substeps_needed")

    @property
    def rk4_substeps_needed(self) -> int | None:
        return self._discretisation("rk4_substeps_needed")

    @property
    def discretisation_too_coarse(self) -> bool | None:
        """Whether the discretisation check found the transcription too coarse (None: no check,
        a plan that is not finite)."""
        too_coarse = self._discretisation("too_coarse")
        return None if too_coarse is None else bool(too_coarse)

    def analysis_fields(self) -> dict[str, Any]:
        """The analysis by :data:`ANALYSIS_FIELDS` name (computing it); all None when unavailable."""
        replay = self._context is not None or "replay_x" in self.__dict__
        out: dict[str, Any] = {"replay_x": self.replay_x if replay else None,
                               "replay_terminal_error": self.replay_terminal_error if replay else None}
        check = self.analysis.plan_fields() if self.analysis_available else {}
        out.update({name: check.get(name) for name in ANALYSIS_FIELDS[2:]})
        return out

    # -- the verdict ---------------------------------------------------------------------
    @cached_property
    def acceptance(self) -> Acceptance:
        """The checks of a plan that stopped short of convergence (computing its analysis):
        its defects and bounds hold to the discretisation tolerance, its feedback replay
        ends within :data:`ACCEPTABLE_ERROR` of the target and stays inside the state bounds
        (:data:`ACCEPTABLE_ERROR` · max(1, max_k ‖x_k‖∞))."""
        problem = self._require_context("acceptance check").problem
        finite = bool(np.all(np.isfinite(self.x)) and np.all(np.isfinite(self.u)))
        scale = max(1.0, float(np.max(np.abs(self.x)))) if finite else 0.0
        tol, replay_tol = DISCRETISATION_RTOL * scale, ACCEPTABLE_ERROR * scale
        defects = self.constraint_violation if self.stop is None else self.stop.constraint_violation
        bounds = 0.0 if self.stop is None else self.stop.bound_violation
        replay = self.feedback_replay_terminal_error if finite else float("nan")
        xr = self.feedback_replay_x if finite else None
        outside = (max(problem.model.state_violation(x) for x in xr[1:]) if xr is not None and len(xr) > 1
                   else float("nan"))
        def check(text: str, value: float, limit: float) -> tuple[str, bool]:
            ok = bool(value <= limit)
            return text.format(value=value, rel="<=" if ok else ">", limit=limit), ok

        results = [check("defects {value:.1e} {rel} {limit:.1e}", defects, tol),
                   check("bounds held to {value:.1e} ({rel} {limit:.1e})", bounds, tol),
                   check("feedback replay ends {value:.1e} from the target ({rel} {limit:g})", replay,
                         ACCEPTABLE_ERROR),
                   check("the replay's states outside their bounds by {value:.1e} ({rel} {limit:.1e})", outside,
                         replay_tol)]
        if not finite:
            results.insert(0, ("the plan is finite", False))
        failed = tuple(text for text, ok in results if not ok)
        return Acceptance(not failed, tuple(text for text, _ in results), failed)

    @property
    def in_collision(self) -> bool:
        """Whether coal's check of the plan's fine replay found the meshes in contact
        (:meth:`record_clearance`; False when not checked)."""
        return self.min_distance is not None and not self.min_distance > 0 and self.closest_approach is not None

    @property
    def verdict(self) -> str:
        """'solved', 'acceptable' (stopped at a limit, the checks met: :attr:`acceptance`,
        computed now) or 'failed' (:data:`VERDICTS`)."""
        if self.in_collision:
            return "failed"
        if self.success:
            return "solved"
        if self.stop is not None and self.stop.cause in CHECKED_CAUSES and self.analysis_available \
                and self.acceptance.passed:
            return "acceptable"
        return "failed"

    @property
    def diagnosis(self) -> str:
        """One line: why the solve failed and what to try, why a plan is only acceptable
        (which checks it passed), or why a solved plan took long ('' for a quick one)."""
        verdict = self.verdict
        if self.in_collision:
            solver = self.extra.get("solver_status", self.status)
            return (f"the plan collides (coal, the meshes, along the {self.closest_approach['along']}): "
                    f"{self.closest_approach['phrase']}, though {self.solver} stopped with {solver}; raise the "
                    "collision margin, use more --steps, or move the target or the obstacle")
        if verdict == "solved":
            return slow_solve(solver=self.solver, iterations=self.iterations, solve_time_s=self.solve_time_s,
                              hessian=self.extra.get("hessian", ""), codegen=self.extra.get("codegen") or {},
                              fallback=self.extra.get("fallback_from"))
        if self.stop is None:
            return f"{self.solver} did not converge ({self.status})"
        if verdict == "acceptable":
            return f"{self.stop.reason}, but the plan meets its checks: {', '.join(self.acceptance.checks)}"
        checked = self.stop.cause in CHECKED_CAUSES and self.analysis_available
        failed = f"; the plan fails its checks ({', '.join(self.acceptance.failed)})" if checked else ""
        first = self.extra.get("fallback_from")
        first = (f"{first['solver']} failed first ({first['status']}, {first['iterations']} iterations), then "
                 if first else "")
        return f"{first}{self.stop.reason}{failed}" + (f"; {self.stop.advice}" if self.stop.advice else "")

    def record_clearance(self) -> None:
        """coal's smallest distance between the meshes along the plan's fine replay
        (:func:`mpc.analysis.clearance.plan_clearance`) into :attr:`min_distance` and
        :attr:`closest_approach`; a solved plan whose meshes touch fails, with status
        :data:`COLLISION_STATUS` (the solver's in ``extra['solver_status']``)."""
        c = self._require_context("clearance")
        clearance = plan_clearance(c.problem, self.x, self.u, self.T, self.K, x_init=c.x_init, plant=c.plant,
                                   substeps=c.substeps)
        if clearance is None:
            return
        self.min_distance, self.closest_approach = clearance.min_distance, clearance.record()
        self.closest_approach["phrase"] = clearance.phrase()
        if self.success and not clearance.collision_free:
            self.extra["solver_status"], self.status, self.success = self.status, COLLISION_STATUS, False

    # -- output ------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (arrays as nested lists), the analysis included (computed now
        if it was not yet; None when the plan cannot compute it)."""
        d: dict[str, Any] = {}
        for f in fields(self):
            if f.name == "initial_guess":
                d.update(self.analysis_fields())
            if f.name == "stop":
                d["stop"] = None if self.stop is None else asdict(self.stop)
            elif f.name not in _UNSERIALISED:
                d[f.name] = copy.deepcopy(getattr(self, f.name)) if f.name == "extra" else getattr(self, f.name)
        d["verdict"], d["diagnosis"] = self.verdict, self.diagnosis
        for key, value in list(d.items()):
            if isinstance(value, np.ndarray):
                d[key] = value.tolist()
            elif isinstance(value, np.generic):
                d[key] = value.item()
        return d

    def save_json(self, path: str | Path) -> Path:
        return write_json(path, self.to_dict())

    def summary(self, *, diagnosis: bool = True) -> str:
        """A few lines for a terminal (the analysis included, computed now if it was not yet),
        the :attr:`diagnosis` last (``diagnosis=False``: without it)."""
        verdict = self.verdict
        why = self.diagnosis if diagnosis else ""
        why = f"\n  {'why' if verdict == 'failed' else 'note'}: {why}" if why else ""
        verdict = "FAILED" if verdict == "failed" else verdict
        hessian = " (Gauss-Newton Hessian)" if self.extra.get("hessian") == "gauss-newton" else ""
        head = (
            f"{self.objective} / {self.integrator} N={self.steps} (x{self.substeps}) / {self.solver}{hessian}: "
            f"{verdict} ({self.status})\n"
            f"  iterations {self.iterations}, solver time {self.solve_time_s * 1e3:.1f} ms, "
            f"build {self.build_time_s:.2f} s\n"
            f"  cost {self.cost:.6g}, T = {self.T:.4f} s, constraint violation {self.constraint_violation:.1e}\n"
            f"  terminal error {self.terminal_error:.2e} (transcription)"
        )
        clearance = "" if self.closest_approach is None else (
            f"\n  closest approach {self.min_distance:.3g} m (coal, the meshes, along the "
            f"{self.closest_approach['along']}): {self.closest_approach['phrase']}")
        if not self.analysis_available:
            return head + "; no analysis (the plan does not hold its problem)" + clearance + why
        a = self.analysis_fields()
        return (head + f", {_fmt(a['feedback_replay_terminal_error'])} (plan with its feedback on the plant), "
                f"{_fmt(a['replay_terminal_error'])} (open-loop replay)" + clearance
                + _discretisation_line(a["discretisation"]) + why)


def _discretisation_line(d: dict[str, Any] | None) -> str:
    if d is None:
        return ""
    effect = d["terminal_effect"]
    effect = "" if effect is None else f", moves the feedback replay's end by {effect:.1e}"
    line = (f"\n  discretisation error {d['error']:.1e} per interval vs fine RK4 (tolerance {d['tolerance']:.0e})"
            f"{effect}")
    return line + (f": too coarse, use {d['advice']}" if d["too_coarse"] else "")


def _fmt(value: float | None, spec: str = ".2e") -> str:
    return "n/a" if value is None else format(value, spec)
