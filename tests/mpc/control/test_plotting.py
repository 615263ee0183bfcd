"""mpc.control.plotting: figures a person reads.

Checked on the matplotlib objects of the figures (captured as they are saved): a frame
task's figure has the frame's path (Pinocchio's forward kinematics of the states) against
its reference and the task error in metres; a diverging open-loop replay does not set the
axes of the real trajectory; every titled axes names its units.
"""

from types import SimpleNamespace

import numpy as np
import pytest

from mpc.control import plotting
from mpc.control.closed_loop import ClosedLoopResult
from mpc.formulation.references import ReferenceTrajectory
from mpc.formulation.tasks import FrameTask
from toolkit.dynamics import frame_placement

UNITS = ("[rad]", "[rad/s]", "[N m]", "[m]", "[s]", "[J]", "[N]", "[m, rad]", "[m/s, rad/s]")


class Figures(list):
    """The figures the module made, in order; drawn to their files only when ``render``."""

    render = False


@pytest.fixture
def figures(monkeypatch):
    """The figures the module saves (still inspectable after they are closed)."""
    import matplotlib.pyplot as plt

    saved = Figures()
    real = plotting.save_figure

    def capture(fig, path, title=None, **kw):
        saved.append(fig)
        if saved.render:
            return real(fig, path, title, **kw)
        if title:
            fig.suptitle(title)
        plt.close(fig)
        return path

    monkeypatch.setattr(plotting, "save_figure", capture)
    return saved


def _by_title(fig, text):
    found = [a for a in fig.axes if text in a.get_title()]
    assert found, f"no axes titled with {text!r}: {[a.get_title() for a in fig.axes]}"
    return found[0]


def _line(ax, label):
    found = [ln for ln in ax.get_lines() if ln.get_label() == label]
    assert found, f"no line '{label}' in {ax.get_title()!r}: {[ln.get_label() for ln in ax.get_lines()]}"
    return found[0]


def _assert_titles_have_units(fig):
    titled = [a.get_title() for a in fig.axes if a.get_title()]
    assert titled
    for title in titled:
        assert any(u in title for u in UNITS), f"no unit in the title {title!r}"


def _ur5_motion(ur5, K=41, T=2.0):
    """A smooth rest-to-rest motion of ur5 (t, x, u) from its neutral configuration."""
    t = np.linspace(0.0, T, K)
    q0 = np.array([0.0, -1.2, 1.4, -1.5, -1.5, 0.0])
    q1 = q0 + np.array([0.5, -0.3, 0.4, 0.2, 0.3, 0.1])
    s = 10 * (t / T) ** 3 - 15 * (t / T) ** 4 + 6 * (t / T) ** 5
    ds = (30 * (t / T) ** 2 - 60 * (t / T) ** 3 + 30 * (t / T) ** 4) / T
    x = np.hstack([q0 + s[:, None] * (q1 - q0), ds[:, None] * (q1 - q0)])
    return t, x, np.zeros((K - 1, ur5.nv))


def _problem(task, ur5, xf):
    return SimpleNamespace(objective=task, xf=xf, u_max=np.array([150.0] * 3 + [28.0] * 3),
                           v_max=np.full(ur5.nv, 3.15))


def _result(t, x, u):
    K = len(t) - 1
    return ClosedLoopResult(t=t, x=x, y=x, u=u, step_solve_time_s=np.zeros(K), step_iterations=np.zeros(K, int),
                            step_success=np.ones(K, bool), step_fallback=np.zeros(K, bool), final_state=x[-1],
                            final_error=0.0, cost=0.0, build_time_s=0.0)


def test_a_reach_closed_loop_plots_the_frame_path_against_its_target_and_the_error_in_metres(ur5, figures, tmp_path):
    t, x, u = _ur5_motion(ur5)
    target = frame_placement(ur5, x[-1, :6])[0] + [0.0, 0.0, 0.01]  # 1 cm above where the motion ends
    task = FrameTask(ur5, None, target)
    figures.render = True
    out = plotting.plot_closed_loop(_result(t, x, u), tmp_path / "reach.png", problem=_problem(task, ur5, x[-1]),
                                    heading="reach")
    assert out.stat().st_size > 10_000
    fig = figures[-1]
    P = np.array([frame_placement(ur5, xk[:6], task.frame)[0] for xk in x])
    path_ax = _by_title(fig, "frame path")
    i, j = ("xyz".index(path_ax.get_xlabel()[0]), "xyz".index(path_ax.get_ylabel()[0]))
    line = _line(path_ax, "frame path")
    np.testing.assert_allclose(line.get_xdata(), P[:, i], atol=1e-12)
    np.testing.assert_allclose(line.get_ydata(), P[:, j], atol=1e-12)
    np.testing.assert_allclose(_line(path_ax, "target").get_xydata()[0], target[[i, j]])
    error_ax = _by_title(fig, "task error")
    assert "[m]" in error_ax.get_title() and error_ax.get_ylabel().endswith("[m]")
    np.testing.assert_allclose(error_ax.get_lines()[0].get_ydata(), np.linalg.norm(P - target, axis=1), atol=1e-12)
    assert error_ax.get_lines()[0].get_ydata()[-1] == pytest.approx(0.01, abs=1e-9)
    # Each component against the target, and the title's final error in metres.
    components = [a for a in fig.axes if a.get_ylabel() in ("x [m]", "y [m]", "z [m]")
                  and a.get_xlabel() in ("", "t [s]")]
    assert len(components) == 3
    assert "final 1.00e-02 m" in fig.get_suptitle()
    _assert_titles_have_units(fig)
    # The joint-space posture is not the task's target: no dotted target lines on q.
    assert all(ln.get_linestyle() != ":" for ln in _by_title(fig, "joint positions").get_lines())


def test_a_circle_closed_loop_plots_the_reference_path_and_the_tracking_error(ur5, figures, tmp_path):
    t, x, u = _ur5_motion(ur5)
    P = np.array([frame_placement(ur5, xk[:6])[0] for xk in x])
    offset = 0.002 * np.column_stack([np.cos(4 * t), np.sin(4 * t), np.zeros_like(t)])  # 2 mm off, always
    reference = ReferenceTrajectory(t[1] - t[0], x, np.zeros((len(t), 6)), P + offset)
    task = FrameTask(ur5, None, P[0])
    plotting.plot_closed_loop(_result(t, x, u), tmp_path / "circle.png", problem=_problem(task, ur5, x[0]),
                              reference=reference, heading="circle")
    fig = figures[-1]
    path_ax = _by_title(fig, "frame path")
    assert path_ax.get_title().endswith("[m]")
    i, j = ("xyz".index(path_ax.get_xlabel()[0]), "xyz".index(path_ax.get_ylabel()[0]))
    np.testing.assert_allclose(_line(path_ax, "reference").get_ydata(), (P + offset)[:, j], atol=1e-12)
    np.testing.assert_allclose(_line(path_ax, "frame path").get_xdata(), P[:, i], atol=1e-12)
    error = _by_title(fig, "task error").get_lines()[0].get_ydata()
    np.testing.assert_allclose(error, 0.002, atol=1e-12)
    assert _by_title(fig, "task error").get_yscale() == "linear"  # a tracking error, not a convergence
    assert "RMS 2.00e-03 m" in fig.get_suptitle()
    _assert_titles_have_units(fig)


def test_a_diverging_open_loop_replay_does_not_set_the_axes_of_the_plan(planar, figures, tmp_path):
    t = np.linspace(0.0, 2.0, 41)
    x = np.column_stack([-5 + 6 * t / 2, -4 + 4 * t / 2, np.full_like(t, 3.5), np.full_like(t, 2.0)])
    u = np.full((40, 2), 100.0)
    diverging = x.copy()
    diverging[:, :2] += np.expm1(8 * t)[:, None]  # e^16 ≈ 9e6 rad at the end
    diverging[-3:] = np.inf  # and then not finite at all
    plan = SimpleNamespace(t=t, x=x, u=u, objective="tracking", integrator="rk4", steps=40, solver="ipopt",
                           T=2.0, cost=1.0, success=True, status="Solve_Succeeded", analysis_available=True,
                           replay_x=diverging, replay_terminal_error=np.inf, feedback_replay_x=x + 1e-6,
                           feedback_replay_terminal_error=1e-6)
    problem = SimpleNamespace(objective=SimpleNamespace(name="tracking"), xf=x[-1], u_max=np.array([1000.0, 1000.0]),
                              v_max=np.array([4.7, 4.7]))
    plotting.plot_plan(plan, tmp_path / "with_replay.png", problem=problem)
    with_replay = _by_title(figures[-1], "joint positions")
    plan_alone = SimpleNamespace(**{**vars(plan), "analysis_available": False})
    plotting.plot_plan(plan_alone, tmp_path / "plan.png", problem=problem)
    alone = _by_title(figures[-1], "joint positions")
    assert with_replay.get_ylim() == alone.get_ylim()
    lo, hi = with_replay.get_ylim()
    assert lo < -5 < 1 < hi and hi - lo < 1.2 * 6  # the plan's range (-5 to 1 rad), padded
    replay = _line(with_replay, "open-loop replay")  # drawn, and leaves the axes
    assert np.nanmax(replay.get_ydata()) > hi
    _line(with_replay, "replay with feedback")
    _assert_titles_have_units(figures[-1])
    # The targets of the two joints (dotted) and the velocity limits, which the plan nears, are shown.
    velocity = _by_title(figures[-1], "joint velocities")
    assert velocity.get_ylim()[1] > 4.7 and velocity.get_ylim()[0] < -4.7


def test_a_joint_space_closed_loop_of_two_joints_has_its_plane_and_units(planar, figures, tmp_path):
    t = np.linspace(0.0, 1.0, 11)
    x = np.column_stack([np.linspace(-5, 1.57, 11), np.linspace(-4, 0, 11), np.zeros((11, 2))])
    problem = SimpleNamespace(objective=SimpleNamespace(name="lqr"), xf=np.array([1.57, 0, 0, 0]),
                              u_max=np.array([1000.0, 1000.0]), v_max=None)
    plotting.plot_closed_loop(_result(t, x, np.zeros((10, 2))), tmp_path / "loop.png", problem=problem,
                              heading="rest-to-rest")
    fig = figures[-1]
    plane = _by_title(fig, "q2 [rad] against q1 [rad]")
    np.testing.assert_allclose(_line(plane, "path").get_xdata(), x[:, 0])
    assert "final ‖x_K − x_f‖" in fig.get_suptitle() and "[rad; rad/s]" in fig.get_suptitle()
    _assert_titles_have_units(fig)
    # Far torque limits (1000 N m against zero torque) do not squash the torques' axes.
    assert _by_title(fig, "joint torques").get_ylim()[1] < 1.0


def test_the_frame_path_measures_the_orientation_error_as_an_angle(ur5):
    q = np.array([0.0, -1.2, 1.4, -1.5, -1.5, 0.0])
    p, R = frame_placement(ur5, q)
    task = FrameTask(ur5, None, p, R)
    turned = q.copy()
    turned[5] += 0.3  # the last joint turns the end effector about its axis
    x = np.vstack([np.concatenate([q, np.zeros(6)]), np.concatenate([turned, np.zeros(6)]), np.full(12, np.nan)])
    fp = plotting.frame_path(task, [0.0, 0.1, 0.2], x)
    np.testing.assert_allclose(fp.orientation_error[:2], [0.0, 0.3], atol=1e-9)
    assert fp.error[0] == pytest.approx(0.0, abs=1e-12)
    assert np.all(np.isnan(fp.position[2])) and np.isnan(fp.error[2])  # a diverged state: no placement
    assert fp.fixed_target


def test_free_motion_plots_the_energy_drift_in_joules(figures, tmp_path):
    t = np.linspace(0.0, 1.0, 31)
    x = np.column_stack([np.sin(t), np.cos(t), np.cos(t), -np.sin(t)])
    plotting.plot_free_motion(t, x, 10.0 + 1e-6 * t, tmp_path / "free.png", title="free motion")
    fig = figures[-1]
    energy = _by_title(fig, "energy drift")
    np.testing.assert_allclose(energy.get_lines()[0].get_ydata(), 1e-6 * t, atol=1e-15)
    _assert_titles_have_units(fig)
