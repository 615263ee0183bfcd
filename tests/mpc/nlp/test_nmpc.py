"""Closed-loop NMPC on the planar arm (seed 001 chapter 4)."""

import numpy as np
import pytest

from mpc.control.closed_loop import run_closed_loop
from mpc.exceptions import ProblemError
from mpc.formulation.terminal import riccati_terminal_weight
from mpc.nlp.nmpc import NMPC
from mpc.nlp.solver import OCPSolver
from mpc.presets.problems import seed_mpc_problem
from mpc.presets.seed import lumped_parameters, mismatched_arm
from toolkit.plant import Plant, replay_on_robot


def test_mismatch_model_has_the_seed_parameters(planar):
    lp = lumped_parameters(mismatched_arm())
    assert lp["b1"] == pytest.approx(180.0, abs=1e-9) and lp["b2"] == pytest.approx(45.0, abs=1e-9)
    assert lp["b3"] == pytest.approx(23.5, abs=1e-9) and lp["b5"] == pytest.approx(122.5, abs=1e-9)
    assert lp["g1"] == pytest.approx(784.8, abs=1e-9)
    # What moves with b2: b4 = b2 / 2, g2 = m2 l2 g.
    assert lp["b4"] == pytest.approx(22.5, abs=1e-9) and lp["g2"] == pytest.approx(22.5 * 9.81, abs=1e-9)
    # The plant keeps 200/50.
    assert lumped_parameters(planar)["b1"] == pytest.approx(200.0)


def test_riccati_terminal_weight_solves_the_dare(planar):
    pb = seed_mpc_problem(planar)
    P = pb.terminal_weight
    assert P.shape == (4, 4)
    np.testing.assert_allclose(P, P.T, atol=1e-8)
    assert np.linalg.eigvalsh(P).min() > 0
    assert riccati_terminal_weight(pb) == pytest.approx(P)


@pytest.fixture(scope="module")
def nominal_loop(planar_module):
    pb = seed_mpc_problem(planar_module)
    ctrl = NMPC(pb)
    return run_closed_loop(ctrl, Plant(planar_module, ctrl.dt), pb.x0, 10.0)


@pytest.fixture(scope="module")
def planar_module():
    from toolkit.robot import load_robot

    return load_robot("planar_2dof")


def test_nmpc_steps_analyse_nothing_and_copy_no_plan(planar_module, monkeypatch):
    # Neither the plan's check nor the open-loop replay runs in a closed loop, and the warm
    # start is the shifted vectors, not a copy of the plan; the last plan still analyses when asked.
    from mpc.analysis import feedback
    from mpc.formulation.model import DynamicModel
    from mpc.nlp.plan import Plan

    calls = []
    for owner, name in ((feedback, "check_plan"), (feedback, "replay_with_feedback"),
                        (feedback, "discretisation_check"), (DynamicModel, "replay")):
        original = getattr(owner, name)
        monkeypatch.setattr(owner, name, lambda *a, _f=original, _n=name, **k: calls.append(_n) or _f(*a, **k))
    plans = []
    plan_init = Plan.__init__
    monkeypatch.setattr(Plan, "__init__", lambda self, *a, **k: plans.append(1) or plan_init(self, *a, **k))
    pb = seed_mpc_problem(planar_module)
    ctrl = NMPC(pb)
    res = run_closed_loop(ctrl, Plant(planar_module, ctrl.dt), pb.x0, 2.0)
    assert np.all(res.step_success) and calls == []
    assert len(plans) == len(ctrl.records)  # one plan per solve, none copied to warm start
    assert ctrl.plan.K.shape == (pb.steps, 2, 4)
    assert calls == ["check_plan", "replay_with_feedback", "discretisation_check"]


def test_default_mpc_reaches_target(nominal_loop):
    assert np.all(nominal_loop.step_success)
    assert nominal_loop.final_error < 1e-3
    assert np.all(np.abs(nominal_loop.u) <= 1000 + 1e-6)


@pytest.mark.slow
def test_mpc_under_mismatch_stays_near_target_while_open_loop_misses(planar_module):
    model = mismatched_arm()
    pb = seed_mpc_problem(model)
    ctrl = NMPC(pb)
    res = run_closed_loop(ctrl, Plant(planar_module, ctrl.dt), pb.x0, 10.0)
    assert res.final_error < 1e-2
    # Open loop: the OCP's controls computed on the wrong model, replayed on the true arm.
    plan = OCPSolver(pb.with_(terminal="equality", horizon=3.0, steps=30)).solve()
    assert plan.success
    xr = replay_on_robot(planar_module, pb.x0, plan.u, plan.T / plan.steps)
    assert np.linalg.norm(xr[-1] - pb.xf) > 10 * res.final_error


def test_noise_is_seeded_and_on_q_only(planar_module):
    std = [0.1, 0.1, 0.0, 0.0]
    a = Plant(planar_module, 0.1, noise_std=std, seed=3)
    b = Plant(planar_module, 0.1, noise_std=std, seed=3)
    ya, yb = a.reset(np.zeros(4)), b.reset(np.zeros(4))
    np.testing.assert_array_equal(ya, yb)
    assert np.all(ya[2:] == 0) and np.any(ya[:2] != 0)


@pytest.mark.slow
def test_failed_step_falls_back_to_previous_plan(planar_module):
    pb = seed_mpc_problem(planar_module)
    ctrl = NMPC(pb)
    y = pb.x0
    ctrl.make_step(y)
    expected_next = ctrl.plan.u[1]
    ctrl.ocp = OCPSolver(pb, "ipopt", warm_start=True, max_iter=1)  # cannot converge in one iteration
    u1 = ctrl.make_step(Plant(planar_module, ctrl.dt).reset(y))
    rec = ctrl.records[-1]
    assert not rec.success and rec.fallback
    np.testing.assert_allclose(u1, expected_next)


def test_a_solve_over_its_time_budget_falls_back_and_says_so(planar_module):
    pb = seed_mpc_problem(planar_module)
    ctrl = NMPC(pb, compile=False, time_budget=1e-9)  # no solve fits
    assert NMPC(pb, compile=False).time_budget == pytest.approx(ctrl.dt)  # the default: the sampling period
    u0 = ctrl.make_step(pb.x0)  # the first solve has no plan to fall back on: no budget
    first = ctrl.records[-1]
    assert first.success and not first.fallback and np.all(np.isfinite(u0))
    expected = ctrl.plan.u[1]
    u1 = ctrl.make_step(Plant(planar_module, ctrl.dt).reset(pb.x0))
    rec = ctrl.records[-1]
    assert not rec.success and rec.fallback and rec.status.startswith("time budget 1e-09 s exceeded after")
    assert rec.solve_time_s > 0 and rec.iterations <= 2
    np.testing.assert_allclose(u1, expected)  # the shifted previous plan's control


def test_the_time_budget_is_checked(planar_module):
    import math

    pb = seed_mpc_problem(planar_module)
    assert NMPC(pb, compile=False, time_budget=math.inf).time_budget is None  # the solver's max_wall_time
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ProblemError, match="time_budget"):
            NMPC(pb, compile=False, time_budget=bad)


def test_nmpc_needs_fixed_horizon(planar_module):
    from mpc.presets.problems import seed_problem

    with pytest.raises(ProblemError, match="fixed prediction horizon"):
        NMPC(seed_problem("min-time", steps=10))


def test_closed_loop_cost_works_with_every_objective(planar_module):
    from mpc.formulation.objectives import Tracking

    pb = seed_mpc_problem(planar_module, horizon=0.5, sampling=0.1).with_(objective=Tracking())
    ctrl = NMPC(pb)
    res = run_closed_loop(ctrl, Plant(planar_module, ctrl.dt), pb.x0, 0.5)
    expected = ctrl.dt * np.sum(pb.stage_costs(res.x[:-1], res.u))
    assert np.isfinite(res.cost) and res.cost == pytest.approx(expected) and res.cost > 0
    assert set(res.to_dict()) >= {"t", "x", "y", "u", "cost", "final_error", "step_solve_time_s",
                                  "median_step_time_s", "build_time_s", "settings"}


# -- the controller factory ----------------------------------------------------------------------
@pytest.mark.parametrize("kind, settings, cls, label", [
    ("nmpc", dict(solver="ipopt"), "NMPC", r"^ipopt \(.+ Hessian\)$"),
    ("nmpc", dict(), "NMPC", r"^\w+ \(.+ Hessian\)$"),
    ("rti", dict(qp="sparse"), "RTIController", r"^rti \(sparse\)$"),
    ("rti", dict(), "RTIController", r"^rti \(condensed\)$"),  # auto: N nu = 6 is condensed
])
def test_the_factory_builds_each_kind(planar_module, kind, settings, cls, label):
    import re

    from mpc import make_mpc_controller as exported
    from mpc.presets import make_mpc_controller

    assert exported is make_mpc_controller
    pb = seed_mpc_problem(planar_module, horizon=0.3, sampling=0.1, integrator="euler")
    controller, text = make_mpc_controller(kind, pb, offset_free=True, compile=False, **settings)
    assert type(controller).__name__ == cls and re.match(label, text), text
    assert controller.dt == pytest.approx(0.1) and controller.problem is pb
    assert controller.make_step(pb.x0).shape == (2,)


def test_the_factory_refuses_an_unknown_kind_and_the_other_kinds_settings(planar_module):
    from mpc.presets import make_mpc_controller

    pb = seed_mpc_problem(planar_module, horizon=0.3, sampling=0.1, integrator="euler")
    with pytest.raises(ProblemError, match="unknown MPC controller kind 'ctc': choose one of nmpc, rti"):
        make_mpc_controller("ctc", pb)
    with pytest.raises(ProblemError, match="solver='fatrop' is for kind 'nmpc'"):
        make_mpc_controller("rti", pb, solver="fatrop")
    with pytest.raises(ProblemError, match="qp='sparse' is for kind 'rti'"):
        make_mpc_controller("nmpc", pb, qp="sparse")


@pytest.mark.slow
def test_the_nmpc_keeps_the_arm_off_an_obstacle_where_it_will_be(ur5):
    """A ball falls onto UR5's wrist: each prediction keeps the margin (or the distance it
    starts with) from the ball at the nodes' times, t + k Δt."""
    from mpc.presets.problems import joint_space_mpc_problem
    from mpc.world.constraint import CollisionConstraint
    from mpc.world.scene import ConstantVelocity, Scene, Sphere
    from toolkit.dynamics import frame_placement

    pb0 = joint_space_mpc_problem(ur5, horizon=0.5, sampling=0.1)
    wrist = np.asarray(frame_placement(ur5, pb0.x0[:6], "wrist_1_link")[0]).ravel()
    ball = Sphere("ball", radius=0.05, position=wrist + [0.0, 0.0, 0.2], motion=ConstantVelocity((0.0, 0.0, -0.4)))
    collision = CollisionConstraint(ur5, Scene((ball,)), self_collision=False, margin=0.01)
    pb = pb0.with_(collision=collision)
    ctrl = NMPC(pb, "ipopt", compile=False, time_budget=float("inf"))
    assert not ctrl.ocp.collision_check  # the loop is checked, not each prediction
    x = pb.x0
    for step in range(2):
        t = step * ctrl.dt
        ctrl.make_step(x)
        plan = ctrl.plan
        assert plan.success, plan.status
        S = pb.scene_parameters(t)
        lower = np.minimum(collision.margin, collision.distances(x[:6], S[0]))
        d = np.array([collision.distances(plan.x[k, :6], S[k]) for k in range(1, pb.steps + 1)])
        assert np.all(d >= lower - 1e-6)
        # The ball is in the way of the arm standing still: the prediction moved it.
        assert np.min(collision.distances(np.broadcast_to(x[:6], (1, 6))[0], S[-1])) < 0
        x = plan.x[1]
