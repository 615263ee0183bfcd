"""Time plots of plans and closed loops, like seed 001's figure grids (PNG)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from toolkit.results import save_figure

__all__ = ["plot_plan", "plot_trajectory"]


def _figure(nrows: int, ncols: int, size=(11, 7)):
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt, *plt.subplots(nrows, ncols, figsize=size, constrained_layout=True)


def plot_trajectory(t: np.ndarray, x: np.ndarray, u: np.ndarray, path: str | Path, *, title: str = "",
                    xf: np.ndarray | None = None, t_u: np.ndarray | None = None, replay_x: np.ndarray | None = None,
                    u_max: np.ndarray | None = None, v_max: np.ndarray | None = None,
                    labels: list[tuple[str, str]] | None = None, feedback_x: np.ndarray | None = None) -> Path:
    """2x2 grid: q(t), q̇(t), u(t) (steps), and the q1-q2 plane. Returns the PNG path.

    ``replay_x``: an open-loop replay (grey dashes); ``feedback_x``: the replay with the
    plan's feedback (black dots). ``labels``: the four (x, y) axis labels (default: a
    joint-space arm's, rad and N m)."""
    n = u.shape[1]
    plt, fig, ax = _figure(2, 2)
    t_u = t[:-1] if t_u is None else t_u
    for i in range(n):
        ax[0, 0].plot(t, x[:, i], label=f"q{i + 1}")
        ax[0, 1].plot(t, x[:, n + i], label=f"q̇{i + 1}")
        ax[1, 0].step(t_u, u[:, i], where="post", label=f"u{i + 1}")
        if replay_x is not None:
            ax[0, 0].plot(t, replay_x[:, i], "--", color="grey", lw=1, label="open-loop replay" if i == 0 else None)
        if feedback_x is not None:
            ax[0, 0].plot(t, feedback_x[:, i], ":", color="k", lw=1, label="with feedback" if i == 0 else None)
    if xf is not None:
        for i in range(n):
            ax[0, 0].axhline(xf[i], color="k", ls=":", lw=0.8)
    if u_max is not None:
        for b in (u_max.max(), -u_max.max()):
            ax[1, 0].axhline(b, color="r", ls=":", lw=0.8)
    if v_max is not None:
        for b in (v_max.max(), -v_max.max()):
            ax[0, 1].axhline(b, color="r", ls=":", lw=0.8)
    ax[1, 1].plot(x[:, 0], x[:, 1] if n > 1 else x[:, n], "-")
    ax[1, 1].plot(x[0, 0], x[0, 1] if n > 1 else x[0, n], "go", label="start")
    if xf is not None:
        ax[1, 1].plot(xf[0], xf[1] if n > 1 else xf[n], "r*", ms=12, label="target")
    labels = labels or [("t [s]", "q [rad]"), ("t [s]", "q̇ [rad/s]"), ("t [s]", "u [N m]"), ("q1 [rad]", "q2 [rad]")]
    for a, (xl, yl) in zip(ax.flat, labels):
        a.set_xlabel(xl)
        a.set_ylabel(yl)
        a.grid(True, alpha=0.3)
        a.legend(fontsize=8)
    return save_figure(fig, path, title, dpi=110)


def plot_plan(plan, path: str | Path, *, xf: np.ndarray | None = None, **bounds) -> Path:
    """The grid for a :class:`~mpc.nlp.plan.Plan`, with its replays on the plant: open loop
    (dashed) and with the plan's feedback (dotted)."""
    replay = f"open-loop replay error {plan.replay_terminal_error:.1e}"
    if plan.feedback_replay_terminal_error is not None:
        replay = (f"replay error {plan.feedback_replay_terminal_error:.1e} with feedback, "
                  f"{plan.replay_terminal_error:.1e} open loop")
    title = (f"{plan.objective}, {plan.integrator} N={plan.steps}, {plan.solver}: T = {plan.T:.3f} s, "
             f"cost {plan.cost:.4g}, {replay}")
    if not plan.success:  # a failed solve must not look like a result
        title = f"FAILED ({plan.status}): {title}"
    return plot_trajectory(plan.t, plan.x, plan.u, path, title=title, xf=xf, replay_x=plan.replay_x,
                           feedback_x=plan.feedback_replay_x, **bounds)
