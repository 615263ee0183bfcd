"""The result of an optimal-control solve: trajectories, solver report, feedback gains, replays on the plant."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.results import write_json

__all__ = ["Plan"]


@dataclass
class Plan:
    """An optimal-control solution and how it was obtained.

    Attributes:
        t: node times (N+1,), s.  x: states (N+1, nx).  u: torques (N, nu), N m.
        T: horizon (s).  cost: unscaled objective value.
        success, status, iterations: the solver's verdict.
        solve_time_s: time inside the solver call; build_time_s: transcription and
            solver construction (incl. code generation/compilation); wall_time_s: both
            plus the replay.
        constraint_violation: max violation of dynamics, boundary and bound constraints.
        replay_x: states reached by the controls alone on the plant (the model's f, fine
            RK4): the *open-loop* replay. On an unstable plant it diverges however fine
            the transcription, so it is not the plan's check.
        replay_terminal_error: ‖replay_x[-1] − x_f‖₂ of the open-loop replay.
        K: feedback gains (N, nu, nx) along the plan, u_k(x) = clip(u_k + K_k (x − x_k),
            ±u_max) (:mod:`mpc.analysis.feedback`; crocoddyl's K with the opposite sign), N m per
            state unit; None when not computed (``replay_controls=False``).
        feedback_replay_x: states of the plant under that feedback (fine RK4, zero-order
            hold): the plan's check.
        feedback_replay_terminal_error: ‖feedback_replay_x[-1] − x_f‖₂.
        feedback_saturated_intervals: on how many intervals of that replay the feedback
            was clipped at ±u_max (a plan at its bounds leaves its feedback no margin).
        discretisation_error: max over the intervals of ‖F(x_k, u_k) − F_fine(x_k, u_k)‖∞,
            the problem's integrator and substeps against fine RK4 from the same (x_k, u_k).
        substeps_needed: substeps of the plan's integrator that make it fine enough
            (verified; = substeps when it is; None: beyond :data:`mpc.analysis.feedback.MAX_SUBSTEPS`).
        rk4_substeps_needed: the RK4 substeps that do, for a too coarse Euler plan.
        discretisation: the whole :class:`mpc.analysis.feedback.DiscretisationCheck` as a dict:
            tolerances, the defects' effect on the feedback replay's end, the verified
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
    replay_x: np.ndarray
    replay_terminal_error: float
    terminal_error: float
    K: np.ndarray | None = None
    feedback_replay_x: np.ndarray | None = None
    feedback_replay_terminal_error: float | None = None
    feedback_saturated_intervals: int | None = None
    discretisation_error: float | None = None
    substeps_needed: int | None = None
    rk4_substeps_needed: int | None = None
    discretisation: dict[str, Any] | None = None
    initial_guess: str = "interpolation"
    robot: str = ""
    extra: dict[str, Any] = field(default_factory=dict)
    # Raw solver output for warm starts (not serialised).
    w: np.ndarray | None = field(default=None, repr=False)
    lam_w: np.ndarray | None = field(default=None, repr=False)
    lam_g: np.ndarray | None = field(default=None, repr=False)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (arrays as nested lists)."""
        d = asdict(self)
        for key in ("w", "lam_w", "lam_g"):
            d.pop(key)
        for key, value in list(d.items()):
            if isinstance(value, np.ndarray):
                d[key] = value.tolist()
            elif isinstance(value, np.generic):
                d[key] = value.item()
        return d

    def save_json(self, path: str | Path) -> Path:
        return write_json(path, self.to_dict())

    def summary(self) -> str:
        """A few lines for a terminal."""
        verdict = "solved" if self.success else "FAILED"
        hessian = " (Gauss-Newton Hessian)" if self.extra.get("hessian") == "gauss-newton" else ""
        return (
            f"{self.objective} / {self.integrator} N={self.steps} (x{self.substeps}) / {self.solver}{hessian}: "
            f"{verdict} ({self.status})\n"
            f"  iterations {self.iterations}, solver time {self.solve_time_s * 1e3:.1f} ms, "
            f"build {self.build_time_s:.2f} s\n"
            f"  cost {self.cost:.6g}, T = {self.T:.4f} s, constraint violation {self.constraint_violation:.1e}\n"
            f"  terminal error {self.terminal_error:.2e} (transcription), "
            f"{_fmt(self.feedback_replay_terminal_error)} (plan with its feedback on the plant), "
            f"{self.replay_terminal_error:.2e} (open-loop replay)"
            + self._discretisation_line()
        )

    @property
    def discretisation_too_coarse(self) -> bool | None:
        """Whether the discretisation check found the transcription too coarse (None: not checked)."""
        return None if self.discretisation is None else bool(self.discretisation["too_coarse"])

    def _discretisation_line(self) -> str:
        d = self.discretisation
        if d is None:
            return ""
        effect = d["terminal_effect"]
        effect = "" if effect is None else f", moves the feedback replay's end by {effect:.1e}"
        line = (f"\n  discretisation error {d['error']:.1e} per interval vs fine RK4 (tolerance {d['tolerance']:.0e})"
                f"{effect}")
        return line + (f": too coarse, use {d['advice']}" if d["too_coarse"] else "")


def _fmt(value: float | None, spec: str = ".2e") -> str:
    return "n/a" if value is None else format(value, spec)
