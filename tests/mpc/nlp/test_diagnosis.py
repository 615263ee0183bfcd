"""mpc.nlp.diagnosis: the solvers' statuses classified, the start and the target checked
against the bounds (the joint named), one line per cause with what to try."""

import pytest

from mpc.nlp.diagnosis import STOP_CAUSES, classify_status, fatrop_status, outside_bounds, slow_solve, solver_stop
from mpc.presets.problems import joint_space_problem, seed_problem


@pytest.mark.parametrize("status, success, cause", [
    ("Solve_Succeeded", True, "converged"),
    ("Maximum_Iterations_Exceeded", False, "iteration limit"),
    ("MaxIterExceeded", False, "iteration limit"),
    ("Maximum_WallTime_Exceeded", False, "time limit"),
    ("Infeasible_Problem_Detected", False, "local infeasibility"),
    ("LocalInfeasibility", False, "local infeasibility"),
    ("Restoration_Failed", False, "restoration failure"),
    ("Search_Direction_Becomes_Too_Small", False, "tiny step"),
    ("Invalid_Number_Detected", False, "invalid number"),
    ("Solve_Succeeded", False, "other"),  # 'succeeded' on a plan that is not finite
    ("Something_New", False, "other"),
])
def test_statuses_are_classified(status, success, cause):
    assert classify_status(status, success) == cause and cause in STOP_CAUSES


def test_fatrop_flags_are_named():
    assert [fatrop_status(k) for k in (0, 1, 4)] == ["Solve_Succeeded", "MaxIterExceeded", "LocalInfeasibility"]
    assert fatrop_status(99) == "fatrop_return_flag_99"


def test_outside_bounds_names_the_joint_the_bound_and_the_unit(ur5):
    pb = joint_space_problem(ur5, "tracking", steps=5, substeps=1)
    assert outside_bounds(pb, pb.x0, "the start") is None
    x = pb.x0.copy()
    x[2] = 4.0
    assert outside_bounds(pb, x, "the start") == ("the start's joint 'elbow_joint' position, 4 rad, is above its "
                                                  "upper limit 3.142 rad")
    x = pb.x0.copy()
    x[6] = -10.0
    assert "joint 'shoulder_pan_joint' velocity, -10 rad/s, is below its lower limit -3.15 rad/s" in \
        outside_bounds(pb, x, "the target")


def test_a_target_outside_the_bounds_is_the_cause():
    pb = seed_problem("tracking", steps=10)
    xf = pb.xf.copy()
    xf[3] = -5.0  # joint 2's velocity, beyond its 1.5 pi rad/s
    stop = solver_stop("local infeasibility", problem=pb, solver="ipopt", status="Infeasible_Problem_Detected",
                       iterations=40, solve_time_s=0.5, max_iter=1000, max_wall_time=60.0, x_init=pb.x0,
                       x_target=xf, constraint_violation=1.0, bound_violation=0.0, dual_infeasibility=1e-2)
    assert stop.cause == "infeasible target" and ("the target's joint 'joint2' velocity, -5 rad/s, is below its lower limit -4.712 rad/s"
                                                in stop.reason)
    assert "--qf" in stop.advice and stop.line() == f"{stop.reason}; {stop.advice}"


def test_a_time_limit_stays_the_cause_and_names_the_start():
    pb = seed_problem("tracking", steps=10)
    x0 = pb.x0.copy()
    x0[2] = 10.0
    stop = solver_stop("time limit", problem=pb, solver="ipopt", status="Maximum_WallTime_Exceeded", iterations=3,
                       solve_time_s=0.05, max_iter=1000, max_wall_time=0.05, x_init=x0, x_target=pb.xf,
                       constraint_violation=1.0, bound_violation=0.0, dual_infeasibility=None)
    assert stop.cause == "time limit" and "wall-time limit (0.05 s; 3 iterations in 0.05 s" in stop.reason
    assert "(the start's joint 'joint1' velocity" in stop.reason and "dual" not in stop.reason


def test_a_quick_solve_needs_no_explanation():
    assert slow_solve(solver="ipopt", iterations=20, solve_time_s=0.1, hessian="exact", codegen={}) == ""
    line = slow_solve(solver="ipopt", iterations=30, solve_time_s=20.0, hessian="gauss-newton",
                      codegen={"compiled": True}, fallback={"solver": "fatrop", "status": "LocalInfeasibility",
                                                             "iterations": 530, "solve_time_s": 15.0})
    assert line == ("the solve took 20 s: 30 iterations in 20 s, 0.67 s each; after fatrop failed "
                    "(LocalInfeasibility, 530 iterations in 15 s)")
