"""Cartesian tasks: frame residuals through the bridge, inverse kinematics, reach and circle."""

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from mpc.control.closed_loop import run_closed_loop
from mpc.exceptions import ProblemError
from mpc.formulation.tasks import FrameTask
from mpc.nlp.solver import solve
from mpc.presets.problems import circle_problem, reach_problem
from mpc.rti import RTIController
from pinmpc.cli import main
from toolkit.inverse_kinematics import frame_inverse_kinematics
from toolkit.plant import Plant


def test_frame_task_residual_is_pinocchios_frame_placement(ur5, rng):
    """Symbolic task error = numeric forward kinematics (position and rotation) on random states."""
    R_target = pin.rpy.rpyToMatrix(0.1, -0.2, 0.3)
    task = FrameTask(ur5, None, [0.3, 0.2, 0.1], R_target)
    fid = ur5.frame_id(None)
    for _ in range(5):
        q = ur5.random_configuration(rng)
        x = np.concatenate([q, np.zeros(ur5.nv)])
        e = np.array(task.task_error(ca.DM(x), ca.DM(task.task_reference()), ur5.nq)).reshape(-1)
        pin.framesForwardKinematics(ur5.model, ur5.data, q)
        oMf = ur5.data.oMf[fid]
        np.testing.assert_allclose(e[:3], oMf.translation - [0.3, 0.2, 0.1], atol=1e-12)
        np.testing.assert_allclose(e[3:], (oMf.rotation - R_target).reshape(-1, order="F"), atol=1e-12)


def test_inverse_kinematics_reaches_a_target_inside_the_limits_and_reports_one_it_cannot(ur5):
    ik = frame_inverse_kinematics(ur5, [0.4, 0.3, 0.3])
    assert ik.success and ik.error < 1e-7
    pin.framesForwardKinematics(ur5.model, ur5.data, ik.q)
    np.testing.assert_allclose(ur5.data.oMf[ur5.frame_id(None)].translation, [0.4, 0.3, 0.3], atol=1e-7)
    assert np.all(ik.q >= ur5.model.lowerPositionLimit - 1e-12) and np.all(ik.q <= ur5.model.upperPositionLimit + 1e-12)
    far = frame_inverse_kinematics(ur5, [3.0, 0.0, 0.0], restarts=2)
    assert not far.success and far.error > 1.0


def test_reach_refuses_an_unreachable_target_and_an_unknown_frame(ur5):
    with pytest.raises(ProblemError, match="out of reach"):
        reach_problem(ur5, [3.0, 0.0, 0.0])
    with pytest.raises(ProblemError, match="no frame 'gripper'"):
        reach_problem(ur5, [0.4, 0.3, 0.3], frame="gripper")


@pytest.mark.slow
def test_reach_ends_on_the_target_at_rest_and_its_feedback_replay_too(ur5):
    pb = reach_problem(ur5, [0.4, 0.3, 0.3])
    plan = solve(pb)
    assert plan.success
    q_N, v_N = plan.x[-1, : ur5.nq], plan.x[-1, ur5.nq:]
    assert np.linalg.norm(pb.objective.frame_position(q_N) - [0.4, 0.3, 0.3]) < 1e-6
    assert np.abs(v_N).max() < 1e-6
    assert plan.terminal_error < 1e-6  # in the task's units (m, m/s)
    assert plan.feedback_replay_terminal_error < 1e-3


@pytest.mark.slow
def test_rti_follows_a_cartesian_circle(ur5):
    """UR5's tool follows a 10 cm circle in 4 s: RMS error in metres far below the radius."""
    pb, ref = circle_problem(ur5, radius=0.1, period=4.0)
    res = run_closed_loop(RTIController(pb, reference=ref), Plant(ur5, pb.dt, substeps=20), pb.x0, 4.0)
    assert np.all(res.step_success)
    assert res.settings["task_rms_error"] < 2e-3
    assert res.final_error == res.settings["task_error"] < 2e-3


@pytest.mark.parametrize("argv, message", [
    (["solve", "reach", "--robot", "ur5", "--position", "3 0 0"], "out of reach"),
    # Before: "out of reach ... (closest configuration: nan away)".
    (["solve", "reach", "--robot", "ur5", "--position", "1e308 0 0"],
     "the target position [1e+308, 0.0, 0.0] m is beyond any workspace (|p| <= 1e+06 m per axis)"),
    (["solve", "reach", "--robot", "ur5"], "needs a target position"),
    (["solve", "reach", "--robot", "ur5", "--position", "0.4 0.3"], "expected 3 numbers"),
    (["solve", "reach", "--robot", "ur5", "--position", "0.4 0.3 0.3", "--frame", "gripper"], "no frame 'gripper'"),
    (["solve", "rest-to-rest", "--robot", "ur5", "--position", "0.4 0.3 0.3"], "no frame target"),
    (["solve", "rest-to-rest", "--robot", "double_pendulum"], "--u-max"),
    (["solve", "rest-to-rest", "--robot", "ur5", "--qf", "0 0 0 0 0 9"], "above q_max"),
    (["solve", "rest-to-rest", "--robot", "ur5", "--q0", "0 0"], "expected 6 numbers"),
])
def test_bad_targets_exit_2_with_one_line_naming_them(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err


@pytest.mark.slow
def test_too_coarse_intervals_are_solved_again_finer(ur5):
    """UR5's rest-to-rest at one RK4 substep is flagged by the discretisation check; with
    refine=True the solve is repeated at the substeps the check found sufficient."""
    from mpc.presets.problems import joint_space_problem

    pb = joint_space_problem(ur5, substeps=1)
    plan = solve(pb, refine=True)
    assert plan.success
    history = plan.extra["refined_from"]
    assert history[0]["substeps"] == 1 and history[0]["discretisation_error"] > plan.discretisation_error
    assert plan.substeps > 1 and not plan.discretisation_too_coarse
    assert plan.feedback_replay_terminal_error < 1e-3


def test_stiffness_substeps_grow_with_the_interval_and_the_arms_stiffness(ur5, planar):
    from mpc.analysis.discretisation import stiffness_substeps
    from mpc.presets.problems import joint_space_problem

    pb = joint_space_problem(ur5, substeps=1)
    s = stiffness_substeps(pb)
    assert s >= 2  # UR5's wrist at Δt = 50 ms
    assert stiffness_substeps(pb.with_(horizon=4 * pb.horizon)) > s
    assert stiffness_substeps(joint_space_problem(planar, substeps=1)) == 1


@pytest.mark.slow
def test_the_circle_command_reports_its_tracking_error_in_metres(tmp_path):
    import json

    out = tmp_path / "circle.json"
    assert main(["mpc", "circle", "--robot", "ur5", "--solver", "rti", "--duration", "2", "--no-progress",
                 "--json", str(out)]) == 0
    settings = json.loads(out.read_text())["settings"]
    assert settings["task_rms_error"] < 2e-3 and settings["problem_numbers"]["task"]["frame"] == "tool0"
