"""Closed-loop runs: controller and plant in the loop, as in the block diagram.

    y = plant.reset(x0)
    for k in range(n): u = controller.make_step(y); y = plant.make_step(u)
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.plant import Plant
from toolkit.results import write_json


@dataclass
class ClosedLoopResult:
    """t (K+1,), true states x (K+1, nx), measurements y (K+1, nx), controls u (K, nu),
    per-step solver report, final state and ‖x_K − x_f‖₂. Controllers with a
    preparation/feedback split (RTI) also report both phase times per step (s)."""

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
        text = (f"closed loop {self.t[-1]:.1f} s, {len(st)} steps: final error {self.final_error:.2e}, "
                f"cost {self.cost:.5g}\n"
                f"  step solve time median {np.median(st) * 1e3:.2f} ms, max {np.max(st) * 1e3:.2f} ms; "
                f"{int(np.sum(~self.step_success))} failed steps, {int(np.sum(self.step_fallback))} fallbacks")
        if self.feedback_time_s is not None and len(st) > 1:  # step 0 holds the initial solve
            text += (f"\n  feedback median {np.median(self.feedback_time_s[1:]) * 1e6:.0f} us, "
                     f"preparation median {np.median(self.preparation_time_s[1:]) * 1e6:.0f} us")
        return text


def run_closed_loop(controller, plant: Plant, x0: np.ndarray, duration: float, *, progress: bool = False,
                    settings: dict[str, Any] | None = None) -> ClosedLoopResult:
    """Run ``controller`` (make_step(y) -> u) on ``plant`` from x0 for ``duration`` s.

    The closed-loop cost is the controller problem's LQR stage cost summed over the
    sampling instants (Δt l(x_k, u_k)) on the true states.
    """
    steps = int(round(duration / plant.dt))
    controller.reset()
    y = plant.reset(x0)
    xs, ys, us = [plant.x.copy()], [y], []
    iterator = range(steps)
    if progress:
        from tqdm import tqdm

        iterator = tqdm(iterator, desc="closed loop", unit="step", leave=False)
    for _ in iterator:
        u = controller.make_step(y)
        y = plant.make_step(u)
        xs.append(plant.x.copy())
        ys.append(y)
        us.append(u)
    x, u = np.array(xs), np.array(us)
    pb = controller.problem
    Q, R = pb.objective.matrices(pb.nx, pb.nu)
    dx = x[:-1] - pb.xf
    cost = float(plant.dt * (np.einsum("ki,ij,kj->", dx, Q, dx) + np.einsum("ki,ij,kj->", u, R, u)))
    rec = controller.records
    phases = {}
    if rec and hasattr(rec[0], "feedback_time_s"):
        phases = {"preparation_time_s": np.array([r.preparation_time_s for r in rec]),
                  "feedback_time_s": np.array([r.feedback_time_s for r in rec])}
    return ClosedLoopResult(
        t=np.arange(steps + 1) * plant.dt,
        x=x,
        y=np.array(ys),
        u=u,
        step_solve_time_s=np.array([r.solve_time_s for r in rec]),
        step_iterations=np.array([r.iterations for r in rec]),
        step_success=np.array([r.success for r in rec]),
        step_fallback=np.array([r.fallback for r in rec]),
        final_state=x[-1],
        final_error=float(np.linalg.norm(x[-1] - pb.xf)),
        cost=cost,
        build_time_s=controller.build_time_s,
        settings=settings or {},
        **phases,
    )
