"""mpc.nlp.solver: the NLP solvers on the transcription. FATROP and IPOPT reach the same
optimum, plans satisfy their bounds and reach the target, warm starts save iterations, a
failure is reported as one with its cause, the iteration and wall-time limits stop every
solver, bad options are refused before anything is built."""

import numpy as np
import pytest

from mpc.exceptions import ProblemError
from mpc.nlp.solver import OCPSolver, solve
from mpc.presets.problems import joint_space_problem, seed_problem
from mpc.transcription.guesses import nlp_layout


@pytest.fixture(scope="module")
def tracking_plans():
    pb = seed_problem("tracking", steps=40, integrator="rk4", substeps=2)
    return {s: OCPSolver(pb, s).solve() for s in ("ipopt", "fatrop")}


def test_two_solvers_agree(tracking_plans):
    a, b = tracking_plans["ipopt"], tracking_plans["fatrop"]
    assert a.success and b.success
    assert a.cost == pytest.approx(b.cost, rel=1e-6)
    np.testing.assert_allclose(a.x, b.x, atol=1e-4)
    np.testing.assert_allclose(a.u, b.u, atol=1e-1)


def test_rk4_plan_replays_to_target(tracking_plans):
    plan = tracking_plans["fatrop"]
    assert plan.terminal_error < 1e-6
    assert plan.replay_terminal_error < 1e-3
    assert np.all(np.abs(plan.u) <= 1000 + 1e-6)
    assert np.all(np.abs(plan.x[:, 2:]) <= 1.5 * np.pi + 1e-6)


def test_euler_plan_misses_target_on_replay():
    plan = solve(seed_problem("tracking", steps=50, integrator="euler"))
    assert plan.success and plan.terminal_error < 1e-6
    assert plan.replay_terminal_error > 1e-2  # Euler's discretisation error, reported honestly


@pytest.mark.slow
def test_min_time_uses_velocity_bound():
    plan = solve(seed_problem("min-time", steps=40, integrator="rk4"))
    assert plan.success
    assert 1.5 < plan.T < 3.0
    assert np.max(np.abs(plan.x[:, 2:])) == pytest.approx(1.5 * np.pi, abs=1e-4)
    free = solve(seed_problem("min-time", steps=40, integrator="rk4", v_max=None))
    assert free.success and free.T < plan.T - 0.1


def test_warm_start_from_solution_takes_fewer_iterations():
    s = OCPSolver(seed_problem("tracking", steps=30), "ipopt", warm_start=True)
    cold = s.solve()
    warm = s.solve(warm_start=cold)
    assert warm.success and warm.iterations < cold.iterations


def test_solver_failure_is_reported(planar):
    # Unreachable in 0.05 s with |u| <= 1000 N m: infeasible, must not pass as a result.
    pb = seed_problem("tracking", steps=10, horizon=0.05)
    plan = OCPSolver(pb, "ipopt", max_iter=200).solve()
    assert not plan.success
    assert "Infeasible" in plan.status or "Maximum" in plan.status or "Restoration" in plan.status
    # ... and stays a failure: the cause and what to try in one line.
    assert plan.verdict == "failed" and plan.stop.cause == "local infeasibility", plan.diagnosis
    assert "locally infeasible" in plan.diagnosis and "--horizon" in plan.diagnosis and "\n" not in plan.diagnosis


#: 21 iterations of either solver to converge: room for a limit to stop it.
MANY_ITERATIONS = dict(steps=20, substeps=2)


@pytest.mark.parametrize("solver", ["ipopt", "sqp"])
def test_the_wall_time_limit_stops_ipopt_and_sqp(solver):
    s = OCPSolver(seed_problem("tracking", **MANY_ITERATIONS), solver, compile=False)
    plan = s.solve(max_wall_time=1e-9)  # past before the first iteration ends
    assert plan.status == "Maximum_WallTime_Exceeded" and plan.stop.cause == "time limit"
    assert plan.iterations <= 2 and plan.verdict == "failed"
    assert "wall-time limit (1e-09 s" in plan.diagnosis and "--max-wall-time" in plan.diagnosis
    again = s.solve(max_iter=30)  # the limit was this solve's only
    assert again.stop.cause in ("converged", "iteration limit") and again.iterations > 2


def test_the_wall_time_limit_stops_fatrop_by_an_iteration_budget():
    s = OCPSolver(seed_problem("tracking", **MANY_ITERATIONS), "fatrop", compile=False)
    plan = s.solve(max_wall_time=1e-9)
    assert plan.stop.cause == "time limit" and plan.status == "MaxIterExceeded" and plan.iterations <= 2
    assert "iteration budget of 1" in plan.diagnosis
    assert s.solve().success and s.fatrop_budget.iteration_time_s > 0
    # The budget is the time left over the time per iteration, rounded down to a power of √2.
    s.fatrop_budget.iteration_time_s = 1.0
    plan = s.solve(max_wall_time=5.0)
    assert plan.stop.cause == "time limit" and "iteration budget of 4 at 1 s each" in plan.diagnosis
    assert plan.iterations <= 5


def test_auto_spends_no_fallback_on_a_spent_time_limit():
    # The exact Hessian keeps 'auto' on FATROP (its Hessian trial on the VM may choose Gauss-Newton, then IPOPT).
    s = OCPSolver(seed_problem("tracking", **MANY_ITERATIONS), compile=False, hessian="exact")
    plan = s.solve(max_wall_time=1e-9)
    assert plan.solver == "fatrop" and plan.stop.cause == "time limit" and "fallback_from" not in plan.extra
    assert s._fallback is None


def test_the_iteration_limit_names_the_violation_and_the_dual_infeasibility():
    plan = OCPSolver(seed_problem("tracking", **MANY_ITERATIONS), "ipopt", compile=False, max_iter=5).solve()
    assert plan.stop.cause == "iteration limit" and plan.verdict == "failed"
    stop = plan.stop
    assert stop.constraint_violation > 1e-3 and stop.dual_infeasibility > 0 and stop.max_iter == 5
    assert (f"iteration limit (5; 5 iterations" in plan.diagnosis
            and f"constraint violation {stop.constraint_violation:.1e}" in plan.diagnosis
            and f"dual infeasibility {stop.dual_infeasibility:.1e}" in plan.diagnosis
            and "the plan fails its checks (defects" in plan.diagnosis and "--max-iter" in plan.diagnosis)


@pytest.mark.parametrize("solver", ["ipopt", "fatrop"])
def test_a_plan_that_meets_its_checks_at_the_iteration_limit_is_acceptable(solver):
    s = OCPSolver(seed_problem("tracking", **MANY_ITERATIONS), solver, compile=False, max_iter=18)
    plan = s.solve()
    assert not plan.success and plan.stop.cause == "iteration limit"
    assert plan.verdict == "acceptable" and plan.acceptance.passed, plan.acceptance
    assert "but the plan meets its checks: defects" in plan.diagnosis and "feedback replay ends" in plan.diagnosis
    assert s.solve(max_iter=100).verdict == "solved"  # another limit for one solve


def test_an_infeasible_start_names_the_joint_and_the_bound():
    pb = seed_problem("tracking", **MANY_ITERATIONS)
    x_init = pb.x0.copy()
    x_init[2] = 10.0  # joint 1's velocity, above its 1.5 pi rad/s
    plan = OCPSolver(pb, "ipopt", compile=False, max_iter=100).solve(x_init)
    assert plan.verdict == "failed" and plan.stop.cause == "infeasible start", plan.diagnosis
    assert ("the start's joint 'joint1' velocity, 10 rad/s, is above its upper limit 4.712 rad/s" in plan.diagnosis
            and "--q0" in plan.diagnosis)


def test_solve_shares_the_wall_time_limit_with_the_refinements(monkeypatch):
    # Euler N = 20 is too coarse: the finer solve gets the time the first one left.
    limits = []
    original = OCPSolver.solve
    monkeypatch.setattr(OCPSolver, "solve", lambda self, *a, **k: limits.append((self.max_wall_time,
                                                                                 k.get("max_wall_time")))
                        or original(self, *a, **k))
    plan = solve(seed_problem("tracking", steps=20, integrator="euler"), "ipopt", compile=False, refine=True,
                 max_wall_time=50.0)
    assert plan.success and len(plan.extra["refined_from"]) == len(limits) - 1 >= 1
    assert limits[0] == (50.0, None) and all(0 < left < 50.0 for _, left in limits[1:])


def test_same_transcription_solves_ur5(ur5):
    # The bridge's ABA makes the arm's code work on any loaded robot: UR5 with its URDF limits.
    pb = joint_space_problem(ur5, "tracking", steps=10)
    plan = OCPSolver(pb, "ipopt", compile=False).solve()
    assert plan.success, plan.status
    assert plan.x.shape == (11, 12) and plan.u.shape == (10, 6)
    np.testing.assert_allclose(plan.x[0], pb.x0, atol=1e-8)
    np.testing.assert_allclose(plan.x[-1], pb.xf, atol=1e-6)
    assert np.all(np.abs(plan.u) <= pb.u_max * (1 + 1e-6))
    assert np.all(np.abs(plan.x[:, 6:]) <= pb.v_max * (1 + 1e-6))


def test_fatrop_solves_the_free_horizon_as_a_state_and_plans_keep_the_plain_layout():
    pb = seed_problem("min-time", steps=30, integrator="rk4")
    ip, fa = OCPSolver(pb, "ipopt").solve(), OCPSolver(pb, "fatrop").solve()
    assert ip.success and fa.success, (ip.status, fa.status)
    assert fa.w.size == nlp_layout(pb).n_w and fa.lam_w.size == nlp_layout(pb).n_w and fa.lam_g.size == ip.lam_g.size
    assert fa.constraint_violation < 1e-8 and fa.terminal_error < 1e-6
    # Both are local minima of a nonconvex problem; each is a KKT point the other can confirm.
    again = OCPSolver(pb, "ipopt").solve(warm_start=fa)
    assert again.success and again.T == pytest.approx(fa.T, rel=1e-6), (again.T, fa.T)
    refined = OCPSolver(pb, "fatrop").solve(warm_start=ip)
    assert refined.success and refined.T <= ip.T * (1 + 1e-6)


@pytest.mark.parametrize("options, needle", [
    (dict(solver="snopt"), "unknown solver 'snopt'"),
    (dict(tol=float("nan")), "tol"),
    (dict(tol=-1e-6), "tol"),
    (dict(max_iter=2.5), "max_iter"),
    (dict(max_iter=0), "max_iter"),
    (dict(max_wall_time=0.0), "max_wall_time"),
    (dict(max_wall_time=float("nan")), "max_wall_time"),
    (dict(replay_substeps=0), "replay_substeps"),
    (dict(max_variables=10), "max_variables"),
])
def test_bad_solver_options_are_refused_before_anything_is_built(options, needle):
    with pytest.raises(ProblemError, match=needle):
        OCPSolver(seed_problem("tracking", steps=10), compile=False, **options)


def test_bad_solve_arguments_are_refused():
    s = OCPSolver(seed_problem("tracking", steps=10), "ipopt", compile=False)
    with pytest.raises(ProblemError, match="x_init"):
        s.solve(np.zeros(3))
    with pytest.raises(ProblemError, match="initial guess"):
        s.solve(initial_guess="random")
    with pytest.raises(ProblemError, match="cost_scale"):
        s.solve(cost_scale=-1.0)
    with pytest.raises(ProblemError, match="max_wall_time"):
        s.solve(max_wall_time=-1.0)
    with pytest.raises(ProblemError, match="max_iter"):
        s.solve(max_iter=0)


# -- collision constraints ---------------------------------------------------------------
@pytest.fixture(scope="module")
def ball_in_the_way(ur5):
    """UR5's rest-to-rest motion and a ball where its wrist passes half way (clear of the start and the target)."""
    from toolkit.dynamics import frame_placement
    from mpc.world.constraint import CollisionConstraint
    from mpc.world.scene import Scene, Sphere

    pb = joint_space_problem(ur5, "tracking", steps=10)
    half_way = 0.5 * (pb.x0[:6] + pb.xf[:6])
    ball = Sphere("ball", radius=0.05, position=np.asarray(frame_placement(ur5, half_way, "wrist_2_link")[0]).ravel())
    collision = CollisionConstraint(ur5, Scene((ball,)), self_collision=False, margin=0.01)
    assert collision.distances.closest(half_way, collision.scene.parameters())[0] < 0  # the straight line hits it
    return pb.with_(collision=collision)


def _node_distances(pb, plan):
    s = pb.collision.scene.parameters()
    return np.array([pb.collision.distances(x[:pb.nq], s) for x in plan.x[1:]])


@pytest.mark.slow
def test_collision_rows_keep_the_margin_on_the_nodes_and_coal_sees_between_them(ball_in_the_way):
    """The nodes hold the primitives 1 cm apart, the motion between two of them cuts the
    ball's corner: the exact check of the fine replay finds it, and the plan fails."""
    from mpc.nlp.plan import COLLISION_STATUS

    pb = ball_in_the_way
    plan = OCPSolver(pb, "ipopt", compile=False, hessian="gauss-newton").solve()
    assert np.min(_node_distances(pb, plan)) >= pb.collision.margin - 1e-6
    assert plan.closest_approach["samples"] == pb.steps * 50 + 1
    assert plan.min_distance < 0 and plan.closest_approach["pair"][1] == "ball"
    dt = pb.horizon / pb.steps
    assert abs(plan.closest_approach["time"] / dt - round(plan.closest_approach["time"] / dt)) > 1e-6  # between nodes
    assert plan.status == COLLISION_STATUS and plan.extra["solver_status"] == "Solve_Succeeded"
    assert not plan.success and plan.verdict == "failed" and "inside obstacle 'ball'" in plan.diagnosis


@pytest.mark.slow
def test_fatrop_takes_the_collision_rows_stage_by_stage(ball_in_the_way):
    pb = ball_in_the_way
    plan = OCPSolver(pb, "fatrop", compile=False, replay_substeps=10).solve()
    assert plan.solver == "fatrop" and plan.extra.get("solver_status", plan.status) == "Solve_Succeeded"
    assert np.min(_node_distances(pb, plan)) >= pb.collision.margin - 1e-6
    assert plan.min_distance is not None and plan.closest_approach["samples"] == pb.steps * 10 + 1
