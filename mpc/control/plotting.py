r"""Plots of plans and closed loops (PNG, PDF or SVG): what a control engineer reads.

The joint-space figure (2 x 2): positions q(t) (rad), velocities q̇(t) (rad/s), torques u(t)
(N m, held over each interval) and, for two coordinates, their plane (seed 001's figure);
for more, the distance to the target ‖q − q_f‖ (rad). A frame task (the reach problem, the
circle: an objective with a ``robot``, a ``frame`` and a target ``position``) makes it 3 x 2:
the frame's position p(t) against its reference p_ref(t) per component (m), the task error
‖p − p_ref‖ (m; with the orientation error θ = ∠(R_refᵀ R) (rad) when the task has a
rotation) and the frame's path against the reference path, in the plane of its two widest
coordinates. The frame's path is Pinocchio's forward kinematics of the states
(:func:`toolkit.dynamics.frame_placement`); the kinematics of a mismatched model are the
plant's (a mismatch scales masses and inertias only).

Axis limits come from the real trajectory (the plan, the closed loop), its targets and the
limits near it (at most 1.5 times its largest magnitude); overlays (a plan's open-loop replay, its
replay with feedback) are drawn inside them and never widen them: a diverging replay leaves
the axes instead of squashing the trajectory.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.dynamics import frame_placement
from toolkit.results import readable_log_axis, save_figure

__all__ = ["JOINT_LABELS", "FramePath", "frame_path", "is_frame_task", "label_unit", "plot_closed_loop",
           "plot_free_motion", "plot_plan", "plot_trajectory"]

#: (x, y) labels of the joint-space panels: positions, velocities, torques, the q1-q2 plane.
JOINT_LABELS = (("t [s]", "q [rad]"), ("t [s]", "q̇ [rad/s]"), ("t [s]", "u [N m]"), ("q1 [rad]", "q2 [rad]"))

#: Panel words of the joint-space figure and of a system with its own labels (e.g. pgk6's).
_JOINT_WORDS = ("joint positions", "joint velocities", "joint torques")
_SYSTEM_WORDS = ("positions", "velocities", "inputs")
_AXES = "xyz"
_AXIS_COLORS = ("tab:red", "tab:green", "tab:blue")
#: A reference under the real line: wide and light, so that both show where they coincide.
_REFERENCE_STYLE = dict(color="0.6", lw=3.5, alpha=0.6)


@dataclass(frozen=True)
class FramePath:
    """A frame's path along a trajectory, and its reference.

    Attributes:
        frame: the frame's name.
        t: times (K,), s.
        position: the frame's world position p(t_k) (K, 3), m (NaN where the state is not finite).
        reference: its reference p_ref(t_k) (K, 3), m.
        orientation_error: θ_k, the angle of R_ref,kᵀ R_k (K,), rad; None for a position task.
    """

    frame: str
    t: np.ndarray
    position: np.ndarray
    reference: np.ndarray
    orientation_error: np.ndarray | None = None

    @property
    def error(self) -> np.ndarray:
        """The task's position error ‖p − p_ref‖ (K,), m."""
        return np.linalg.norm(self.position - self.reference, axis=1)

    @property
    def fixed_target(self) -> bool:
        """Whether the reference is one point (a reach) rather than a path (a circle)."""
        return bool(np.allclose(self.reference, self.reference[0]))


def is_frame_task(objective: Any) -> bool:
    """Whether an objective is a frame task: it names a robot, a frame and a target position."""
    return all(getattr(objective, name, None) is not None for name in ("robot", "frame", "position"))


def _rotation_angle(R: np.ndarray) -> float:
    """The angle of a rotation matrix (rad), atan2 of its sine and cosine (accurate near 0 and π)."""
    s = 0.5 * np.linalg.norm([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return float(np.arctan2(s, 0.5 * (np.trace(R) - 1.0)))


def frame_path(task: Any, t: np.ndarray, x: np.ndarray, reference: Any = None) -> FramePath:
    """The frame path of a frame task (``robot``, ``frame``, ``task_reference()``) along states
    x (K, nx) at times t (K,) s, against ``reference`` (an object whose ``at(t)`` returns
    (x_ref, u_ref, task_ref), e.g. a :class:`~mpc.formulation.references.ReferenceTrajectory`)
    or, without one, the task's fixed target."""
    robot = task.robot
    t = np.asarray(t, dtype=np.float64).reshape(-1)
    x = np.atleast_2d(np.asarray(x, dtype=np.float64))
    if reference is None:
        rows = np.tile(np.asarray(task.task_reference(), dtype=np.float64), (len(t), 1))
    else:
        rows = np.array([np.asarray(reference.at(float(tk))[2], dtype=np.float64) for tk in t])
    with_rotation = getattr(task, "rotation", None) is not None and rows.shape[1] >= 12
    P = np.full((len(t), 3), np.nan)
    theta = np.full(len(t), np.nan)
    for k, xk in enumerate(x):
        q = xk[: robot.nq]
        if not np.all(np.isfinite(q)):  # a diverged state has no placement
            continue
        p, R = frame_placement(robot, q, task.frame)
        P[k] = p
        if with_rotation:
            theta[k] = _rotation_angle(rows[k, 3:12].reshape(3, 3, order="F").T @ R)
    return FramePath(str(task.frame), t, P, rows[:, :3].copy(), theta if with_rotation else None)


# -- axes ---------------------------------------------------------------------------
def _figure(nrows: int, ncols: int, size: tuple[float, float]):
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt, *plt.subplots(nrows, ncols, figsize=size, constrained_layout=True, squeeze=False)


def _finite(*arrays: Any) -> np.ndarray:
    values = [np.ravel(np.asarray(a, dtype=np.float64)) for a in arrays if a is not None]
    values = np.concatenate(values) if values else np.zeros(0)
    return values[np.isfinite(values)]


def _hold_limits(ax: Any, arrays: list[Any], bounds: Any = None) -> list[tuple[int, float]]:
    """Set the y-limits from ``arrays`` (the real trajectory and its targets), padded by 5 %,
    widened to the bounds ±b_i (``bounds``: a scalar or one per coordinate i) near it (|b_i|
    at most 1.5 times the data's largest magnitude); returns those bounds as (i, signed
    value). Later overlays keep these limits."""
    values = _finite(*arrays)
    lo, hi = (float(values.min()), float(values.max())) if values.size else (-1.0, 1.0)
    reach = 1.5 * max(abs(lo), abs(hi)) if values.size else 0.0
    near: list[tuple[int, float]] = []
    if bounds is not None:
        b = np.abs(np.atleast_1d(np.asarray(bounds, dtype=np.float64)))
        near = [(i, s * bi) for i, bi in enumerate(b) if np.isfinite(bi) and 0 < bi <= reach for s in (-1.0, 1.0)]
    lo, hi = min([lo, *(v for _, v in near)]), max([hi, *(v for _, v in near)])
    span = hi - lo
    pad = 0.05 * span if span > 0 else max(0.05 * abs(hi), 1e-3)
    ax.set_ylim(lo - pad, hi + pad)
    return near


def _inside(ax: Any, y: np.ndarray) -> np.ndarray:
    """An overlay's values, non-finite ones dropped and the rest clipped a few axis heights
    beyond the limits (a diverging line still leaves the axes, with no overflow in drawing)."""
    lo, hi = ax.get_ylim()
    span = hi - lo
    y = np.asarray(y, dtype=np.float64)
    return np.clip(np.where(np.isfinite(y), y, np.nan), lo - 10 * span, hi + 10 * span)


def label_unit(label: str) -> str:
    """The unit of an axis label, the text in its last brackets ('q [rad]' -> 'rad')."""
    found = re.findall(r"\[([^\]]*)\]", label)
    return found[-1] if found else ""


def _state_units(labels: list[tuple[str, str]] | None) -> str:
    """The units of a state x = (q, q̇), from the position and velocity labels ('rad; rad/s')."""
    labels = labels or JOINT_LABELS
    return f"{label_unit(labels[0][1])}; {label_unit(labels[1][1])}"


def _finish(ax: Any, title: str, xlabel: str, ylabel: str, legend: bool = False) -> None:
    ax.set_title(title, fontsize=10)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    if legend:
        ax.legend(fontsize=8)


def _time_panel(ax: Any, t: np.ndarray, Y: np.ndarray, *, step: bool = False, targets: np.ndarray | None = None,
                bounds: Any = None, overlays: tuple = (), names: list[str] | None = None) -> None:
    """One coordinate per line against t, the limits held to Y, its targets (dotted, each in
    its line's colour) and its near bounds (dots; red when all coordinates share one, else
    in each coordinate's colour); ``overlays``: (Y, style, label) drawn
    inside those limits."""
    Y = np.asarray(Y, dtype=np.float64).reshape(len(t), -1)
    for i in range(Y.shape[1]):
        label = names[i] if names else None
        if step:
            ax.step(t, Y[:, i], where="post", color=f"C{i % 10}", label=label)
        else:
            ax.plot(t, Y[:, i], color=f"C{i % 10}", label=label)
    near = _hold_limits(ax, [Y, targets], bounds)
    if targets is not None:
        for i, target in enumerate(np.ravel(targets)):
            ax.axhline(target, color=f"C{i % 10}", ls=":", lw=0.9)
    shared = bounds is None or np.unique(np.abs(np.atleast_1d(bounds))).size == 1
    for k, (i, b) in enumerate(near):  # one limit for all: red; else each in its coordinate's colour
        ax.axhline(b, color="r" if shared else f"C{i % 10}", ls=(0, (1, 2)), lw=1.1,
                   label=("limit" if shared else "limit (in its line's colour)") if k == 0 else None)
    for values, style, label in overlays:
        if values is None:
            continue
        values = np.asarray(values, dtype=np.float64).reshape(len(t), -1)
        for i in range(values.shape[1]):
            ax.plot(t, _inside(ax, values[:, i]), label=label if i == 0 else None, **style)
    if len(t) > 1 and t[-1] > t[0]:
        ax.set_xlim(t[0], t[-1])


def _error_scale(ax: Any, e: np.ndarray) -> None:
    """Log scale for an error that converges (its start over 100 times its last quarter's
    median, e.g. a reach), linear for one that stays in its range (a tracking error)."""
    e = np.asarray(e, dtype=np.float64)
    e = e[np.isfinite(e)]
    if e.size < 2:
        return
    tail = np.median(e[-max(1, e.size // 4):])
    if e[0] > 100 * tail and np.all(e >= 0) and e.max() > 0:
        ax.set_yscale("log")
        readable_log_axis(ax.yaxis)


def _figure_legend(fig: Any, axes: list[Any], title: str) -> None:
    """One legend for the coordinates' colours (shared by the state and input panels) and
    the overlays, outside the axes on the right."""
    handles, labels = [], []
    for ax in axes:
        for h, label in zip(*ax.get_legend_handles_labels()):
            if label not in labels:
                handles.append(h)
                labels.append(label)
    if handles:
        fig.legend(handles, labels, loc="outside right center", fontsize=8, title=title, title_fontsize=8)


# -- the figures ----------------------------------------------------------------------
def plot_trajectory(t: np.ndarray, x: np.ndarray, u: np.ndarray, path: str | Path, *, title: str = "",
                    xf: np.ndarray | None = None, t_u: np.ndarray | None = None, replay_x: np.ndarray | None = None,
                    u_max: np.ndarray | None = None, v_max: np.ndarray | None = None,
                    labels: list[tuple[str, str]] | None = None, feedback_x: np.ndarray | None = None,
                    frame: FramePath | None = None) -> Path:
    """q(t), q̇(t), u(t) (steps) and the q1-q2 plane (two coordinates) or the distance to
    ``xf`` (more); with ``frame`` (a :class:`FramePath`), also the frame's position against
    its reference, the task error (m) and the frame's path. Returns the path written.

    x (K, 2n) = (q, q̇); u (K−1, nu), held from ``t_u`` (default t[:-1]). ``xf``: the target
    state (dotted, in each coordinate's colour); ``u_max``, ``v_max``: limits (drawn where
    near the trajectory); ``replay_x``: an open-loop replay (grey dashes); ``feedback_x``:
    the replay with the plan's feedback (black dots), both inside the trajectory's limits.
    ``labels``: the four (x, y) axis labels, units in brackets (default :data:`JOINT_LABELS`)."""
    t = np.asarray(t, dtype=np.float64).reshape(-1)
    x = np.asarray(x, dtype=np.float64).reshape(len(t), -1)
    t_u = t[:-1] if t_u is None else np.asarray(t_u, dtype=np.float64).reshape(-1)
    u = np.asarray(u, dtype=np.float64).reshape(len(t_u), -1)
    n = x.shape[1] // 2
    custom = labels is not None
    labels = [tuple(pair) for pair in (labels or JOINT_LABELS)]
    if n == 1 and not custom:  # one joint: its phase plane
        labels[3] = ("q1 [rad]", "q̇1 [rad/s]")
    words = _SYSTEM_WORDS if custom else _JOINT_WORDS
    rows = 2 if frame is None else 3
    plt, fig, ax = _figure(rows, 2, (12.5, 3.3 * rows + 0.7))
    names = [str(i + 1) for i in range(max(n, u.shape[1]))]
    targets = None if xf is None else np.asarray(xf, dtype=np.float64).reshape(-1)
    _time_panel(ax[0, 0], t, x[:, :n], targets=None if targets is None else targets[:n], names=names,
                overlays=((_positions(replay_x, n), dict(ls="--", color="grey", lw=1), "open-loop replay"),
                          (_positions(feedback_x, n), dict(ls=":", color="k", lw=1), "replay with feedback")))
    _time_panel(ax[0, 1], t, x[:, n:], bounds=v_max)
    if len(t_u) == len(t) - 1 and len(t_u):  # the last input is held to the end
        t_u, u = np.append(t_u, t[-1]), np.vstack([u, u[-1:]])
    _time_panel(ax[1, 0], t_u, u, step=True, bounds=u_max, names=names)
    if t[-1] > t[0]:
        ax[1, 0].set_xlim(t[0], t[-1])
    for a, word, (xl, yl) in zip((ax[0, 0], ax[0, 1], ax[1, 0]), words, labels[:3]):
        _finish(a, f"{word} {yl}" + (", held over each interval" if a is ax[1, 0] else ""), xl, yl)
    if frame is None:
        _state_plane(ax[1, 1], t, x, n, targets, labels[3], custom)
    else:
        _frame_panels(fig, ax[1, 1], ax[2, 0], ax[2, 1], frame)
    _figure_legend(fig, [ax[0, 0], ax[0, 1], ax[1, 0]], "joint" if not custom else "q: coordinate\nu: input")
    return save_figure(fig, path, title, dpi=110)


def _positions(x: np.ndarray | None, n: int) -> np.ndarray | None:
    return None if x is None else np.atleast_2d(np.asarray(x, dtype=np.float64))[:, :n]


def _state_plane(ax: Any, t: np.ndarray, x: np.ndarray, n: int, targets: np.ndarray | None,
                 labels: tuple[str, str], custom: bool) -> None:
    """The plane of the first two coordinates (two of them, or a system's own plane), else
    the distance to the target ‖q − q_f‖ (rad) against t."""
    if n > 2 and not custom and targets is not None:
        d = np.linalg.norm(x[:, :n] - targets[:n], axis=1)
        ax.plot(t, d, color="k")
        _error_scale(ax, d)
        ax.set_xlim(t[0], t[-1])
        _finish(ax, "distance to the target ‖q − q_f‖ [rad]", "t [s]", "‖q − q_f‖ [rad]")
        return
    j = 1 if n > 1 else n  # one coordinate: its velocity
    ax.plot(x[:, 0], x[:, j], "-", color="k", lw=1.2, label="path")
    ax.plot(x[0, 0], x[0, j], "go", label="start")
    if targets is not None:
        ax.plot(targets[0], targets[j], "r*", ms=12, label="target")
    _finish(ax, f"path: {labels[1]} against {labels[0]}", labels[0], labels[1], legend=True)


def _frame_panels(fig: Any, ax_p: Any, ax_e: Any, ax_path: Any, frame: FramePath) -> None:
    """The frame's position per component against its reference (three stacked axes in
    ``ax_p``'s place), the task error and the frame's path."""
    t, P, Pr = frame.t, frame.position, frame.reference
    ref_label = "target" if frame.fixed_target else "reference"
    spec = ax_p.get_subplotspec()
    ax_p.remove()
    inner = spec.subgridspec(3, 1, hspace=0.0)
    comps = [fig.add_subplot(inner[0])]
    comps += [fig.add_subplot(inner[k], sharex=comps[0]) for k in (1, 2)]
    for i, a in enumerate(comps):
        a.plot(t, Pr[:, i], color=_REFERENCE_STYLE["color"], lw=_REFERENCE_STYLE["lw"], label=ref_label)
        a.plot(t, P[:, i], color=_AXIS_COLORS[i], lw=1.2, label=f"p_{_AXES[i]}")
        _hold_limits(a, [P[:, i], Pr[:, i]])
        a.set_ylabel(f"{_AXES[i]} [m]")
        a.grid(True, alpha=0.3)
        if i < 2:
            a.tick_params(labelbottom=False)
    if len(t) > 1 and t[-1] > t[0]:
        comps[0].set_xlim(t[0], t[-1])
    comps[0].set_title(f"frame '{frame.frame}' position p [m] against its {ref_label}", fontsize=10)
    comps[2].set_xlabel("t [s]")
    handles = [comps[0].get_lines()[0]] + [a.get_lines()[1] for a in comps]
    comps[0].legend(handles, [h.get_label() for h in handles], fontsize=7, ncols=4, loc="best")

    ax_e.plot(t, frame.error, color="k", label="position ‖p − p_ref‖ [m]")
    _error_scale(ax_e, frame.error)
    if len(t) > 1 and t[-1] > t[0]:
        ax_e.set_xlim(t[0], t[-1])
    title = "task error ‖p − p_ref‖ [m]"
    if frame.orientation_error is not None:
        twin = ax_e.twinx()
        twin.plot(t, frame.orientation_error, color="tab:purple", ls="--", label="orientation θ [rad]")
        _error_scale(twin, frame.orientation_error)
        twin.set_ylabel("θ [rad]", color="tab:purple")
        title += ", orientation θ [rad]"
        handles = ax_e.get_legend_handles_labels()[0] + twin.get_legend_handles_labels()[0]
        ax_e.legend(handles, [h.get_label() for h in handles], fontsize=8)
    _finish(ax_e, title, "t [s]", "‖p − p_ref‖ [m]")

    # The plane of the two widest coordinates of the path and its reference.
    extent = [float(np.ptp(v)) if v.size else 0.0 for v in (_finite(P[:, k], Pr[:, k]) for k in range(3))]
    i, j = sorted(sorted(range(3), key=lambda k: -extent[k])[:2])
    if frame.fixed_target:
        ax_path.plot(Pr[-1, i], Pr[-1, j], "r*", ms=12, label="target", zorder=3)
    else:
        ax_path.plot(Pr[:, i], Pr[:, j], label="reference", **_REFERENCE_STYLE)
    ax_path.plot(P[:, i], P[:, j], color="k", lw=1.2, label="frame path")
    ax_path.plot(P[0, i], P[0, j], "go", label="start")
    ax_path.set_aspect("equal", adjustable="datalim")
    _finish(ax_path, f"frame path in the {_AXES[i]}-{_AXES[j]} plane [m]", f"{_AXES[i]} [m]", f"{_AXES[j]} [m]",
            legend=True)


def plot_plan(plan: Any, path: str | Path, *, problem: Any = None, xf: np.ndarray | None = None,
              u_max: np.ndarray | None = None, v_max: np.ndarray | None = None,
              labels: list[tuple[str, str]] | None = None) -> Path:
    """The figure of a :class:`~mpc.nlp.plan.Plan`, with its replays on the plant: open loop
    (dashed) and with the plan's feedback (dotted), when the plan holds its problem.

    ``problem``: the problem the plan solves; it gives x_f and the limits (unless given) and,
    for a frame task, the frame's path against its target (then x_f, a posture, is not drawn)."""
    task = problem.objective if problem is not None and is_frame_task(problem.objective) else None
    if problem is not None:
        xf = problem.xf if xf is None and task is None else xf
        u_max = problem.u_max if u_max is None else u_max
        v_max = problem.v_max if v_max is None else v_max
    frame = None if task is None else frame_path(task, plan.t, plan.x)
    replay_x = feedback_x = None
    head = (f"{plan.objective}, {plan.integrator} N={plan.steps}, {plan.solver}: T = {plan.T:.3f} s, "
            f"cost {plan.cost:.4g}")
    if not plan.success:  # a failed solve must not look like a result
        head = f"FAILED ({plan.status}): {head}"
    ends = []
    if plan.analysis_available:
        replay_x, feedback_x = plan.replay_x, plan.feedback_replay_x
        if plan.feedback_replay_terminal_error is not None:
            ends.append(f"{plan.feedback_replay_terminal_error:.1e} with feedback")
        ends.append(f"{plan.replay_terminal_error:.1e} open loop")
    units = _state_units(labels)
    tail = f"replay's end ‖x(T) − x_f‖ [{units}]: {', '.join(ends)}" if ends else ""
    if frame is not None:
        tail = f"frame '{frame.frame}' {frame.error[-1]:.1e} m from its target at T" + (f"; {tail}" if tail else "")
    title = head + (f"\n{tail}" if tail else "")
    return plot_trajectory(plan.t, plan.x, plan.u, path, title=title, xf=xf, replay_x=replay_x,
                           feedback_x=feedback_x, u_max=u_max, v_max=v_max, labels=labels, frame=frame)


def plot_closed_loop(result: Any, path: str | Path, *, problem: Any, reference: Any = None,
                     labels: list[tuple[str, str]] | None = None, heading: str = "closed loop") -> Path:
    """The figure of a closed loop (a :class:`~mpc.control.closed_loop.ClosedLoopResult`) of
    a controller of ``problem``: its target and limits and, for a frame task, the frame's
    path against ``reference`` (the controller's reference trajectory; None: the task's
    target). The title is ``heading``, the final error (with its units) and the failed steps."""
    task = problem.objective if is_frame_task(problem.objective) else None
    frame = None if task is None else frame_path(task, result.t, result.x, reference)
    if frame is None:
        error = f"final ‖x_K − x_f‖ {result.final_error:.2e} [{_state_units(labels)}]"
    else:
        e = frame.error[np.isfinite(frame.error)]
        error = f"frame '{frame.frame}' error: final {frame.error[-1]:.2e} m"
        if not frame.fixed_target and e.size:  # a tracking error's size over the run
            error += f", RMS {np.sqrt(np.mean(e**2)):.2e} m, max {e.max():.2e} m"
    failed = int(np.sum(~np.asarray(result.step_success, dtype=bool)))
    title = f"{heading}: {error}" + (f", {failed} failed steps" if failed else "")
    return plot_trajectory(result.t, result.x, result.u, path, title=title, xf=problem.xf if task is None else None,
                           u_max=problem.u_max, v_max=problem.v_max, labels=labels, frame=frame)


def plot_free_motion(t: np.ndarray, x: np.ndarray, energy: np.ndarray, path: str | Path, *, title: str = "") -> Path:
    """A motion under zero torque: q(t) (rad), q̇(t) (rad/s), the energy's drift E(t) − E(0)
    (J; zero for an exact integration) and the q1-q2 plane. Returns the path written."""
    t = np.asarray(t, dtype=np.float64).reshape(-1)
    x = np.asarray(x, dtype=np.float64).reshape(len(t), -1)
    E = np.asarray(energy, dtype=np.float64).reshape(-1)
    n = x.shape[1] // 2
    labels = list(JOINT_LABELS) if n > 1 else [*JOINT_LABELS[:3], ("q1 [rad]", "q̇1 [rad/s]")]
    plt, fig, ax = _figure(2, 2, (12.5, 7.3))
    names = [str(i + 1) for i in range(n)]
    _time_panel(ax[0, 0], t, x[:, :n], names=names)
    _time_panel(ax[0, 1], t, x[:, n:])
    for a, word, (xl, yl) in zip((ax[0, 0], ax[0, 1]), _JOINT_WORDS, labels[:2]):
        _finish(a, f"{word} {yl}", xl, yl)
    ax[1, 0].plot(t, E - E[0], color="k")
    ax[1, 0].set_xlim(t[0], t[-1])
    _finish(ax[1, 0], "energy drift E(t) − E(0) [J] (kinetic + potential)", "t [s]", "E − E(0) [J]")
    _state_plane(ax[1, 1], t, x, n, None, labels[3], False)
    _figure_legend(fig, [ax[0, 0]], "joint")
    return save_figure(fig, path, title, dpi=110)
