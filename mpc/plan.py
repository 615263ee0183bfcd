"""The result of an optimal-control solve: trajectories, solver report, replay on the plant."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.results import write_json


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
        replay_x: states reached by the controls on the true dynamics (fine RK4).
        replay_terminal_error: ‖replay_x[-1] − x_f‖₂.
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
            f"{self.replay_terminal_error:.2e} (controls replayed on the plant)"
        )
