"""mpc.rti.budget: the time budget of an RTI step, and the controller's use of it.

The clock is never raced: a budget is either far away (1e6 s) or already spent (a step
started in the past, or a budget of 1e-9 s, spent before the first solve ends), so every
assertion holds on any machine. What is checked: the iteration caps handed to the QP
solver, the measured time per iteration, and what the controller skips or applies once the
budget is spent (the prediction, the recovery, further SQP iterations), as its records say.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from mpc.exceptions import ProblemError
from mpc.presets.problems import seed_mpc_problem
from mpc.rti import RTIController
from mpc.rti.budget import PRIOR_ITERATION_TIME_S, StepBudget, time_budget
from mpc.rti.qp import BUDGET_MIN_INNER_ITERATIONS, BUDGET_MIN_ITERATIONS
from toolkit.plant import Plant
from toolkit.robot import load_robot

SPENT = 1e-9  # s: a budget no solve fits in


class FakeQP:
    """Records the caps it is given; each solve 'takes' ``iterations`` iterations."""

    def __init__(self, iterations: int):
        self.iterations, self.caps = iterations, []

    def budget(self, iterations):
        self.caps.append(iterations)


def test_a_budget_is_a_positive_time_or_the_default():
    assert time_budget(None, 0.05, "step_budget_s") == 0.05
    assert time_budget(math.inf, 0.05, "step_budget_s") == math.inf
    assert time_budget("0.2", 0.05, "step_budget_s") == 0.2
    for bad in (0.0, -1.0, float("nan"), "soon"):
        with pytest.raises(ProblemError, match="step_budget_s must be a time in seconds"):
            time_budget(bad, 0.05, "step_budget_s")


def test_no_deadline_means_no_cap_and_a_past_one_means_none_left():
    budget = StepBudget()
    budget.start(math.inf)
    assert budget.deadline is None and not budget.spent() and budget.iterations_left() is None
    budget.start(1.0, time.process_time() - 2.0)  # a step that began 2 CPU s ago with 1 s to spend
    assert budget.spent() and budget.iterations_left() == 0.0
    budget.stop()
    assert budget.deadline is None and not budget.spent()


def test_each_solve_is_capped_at_what_is_left_and_its_time_is_measured():
    budget = StepBudget()
    assert budget.iteration_time_s() == PRIOR_ITERATION_TIME_S
    budget.start(1e6)
    qp = FakeQP(iterations=40)
    assert budget.solve(qp, lambda: True) is True
    # The cap: the time left over the prior time per iteration (1e6 s / 1e-3 s).
    assert qp.caps[0] == pytest.approx(1e6 / PRIOR_ITERATION_TIME_S, rel=1e-6)
    # Measured: the solve's time over 40 iterations folded into the prior's single one,
    # so the estimate fell (a solve of 40 iterations here takes far less than 40 ms).
    after = budget.iteration_time_s()
    assert after < PRIOR_ITERATION_TIME_S
    budget.solve(qp, lambda: False)
    assert qp.caps[1] == pytest.approx(1e6 / after, rel=1e-3)
    # The soft solves have their own estimate; a solve of no iterations measures nothing.
    assert budget.iteration_time_s("soft") == PRIOR_ITERATION_TIME_S
    before = budget.iteration_time_s()
    budget.solve(FakeQP(iterations=0), lambda: True)
    assert budget.iteration_time_s() == before


@pytest.fixture(scope="module")
def problem():
    return seed_mpc_problem(load_robot("planar_2dof"))


def test_the_qp_caps_follow_the_budget_within_their_bounds(problem):
    rti = RTIController(problem, qp="condensed")
    qp, settings = rti.qp, rti.qp._qp.settings
    limits = (settings.max_iter, settings.max_iter_in)
    qp.budget(0.0)
    assert (settings.max_iter, settings.max_iter_in) == (BUDGET_MIN_ITERATIONS, BUDGET_MIN_INNER_ITERATIONS)
    qp.budget(1e4)  # √1e4 = 100 inner, 100 outer: their product the budget
    assert settings.max_iter_in == min(100, limits[1]) and settings.max_iter == min(max(25, 10_000 // 100),
                                                                                     limits[0])
    qp.budget(1e12)
    assert (settings.max_iter, settings.max_iter_in) == limits
    qp.budget(None)
    assert (settings.max_iter, settings.max_iter_in) == limits


def test_a_spent_budget_skips_the_prediction_and_the_initial_sqp_and_says_so(problem):
    # Without the affine feedback every preparation would solve the predicted QP: the budget skips it.
    rti = RTIController(problem, step_budget_s=SPENT, init_budget_s=SPENT, affine_feedback=False)
    roomy = RTIController(problem, step_budget_s=1e6, init_budget_s=1e6)
    x = problem.x0.copy()
    for ctrl in (rti, roomy):
        ctrl.reset()
        u = ctrl.make_step(x)
        assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= problem.u_max + 1e-9)
    first, roomy_first = rti.records[0], roomy.records[0]
    assert first.over_budget and first.sqp_iterations == 1 and "time budget of 1e-09 s is spent" in first.status
    assert not roomy_first.over_budget and roomy_first.sqp_iterations > 1
    plant = Plant(load_robot("planar_2dof"), rti.dt, substeps=10)
    y = plant.reset(x)
    for _ in range(5):
        y = plant.make_step(rti.make_step(y))
    later = rti.records[1:]
    assert all(r.over_budget for r in later)
    # The feedback still solves its QP (at the least iterations a budget leaves): the loop goes on.
    assert all(r.success for r in later) and np.all(np.isfinite(y))


def test_a_failed_qp_with_the_budget_spent_applies_the_shifted_plan_without_recovery(problem):
    rti = RTIController(problem, step_budget_s=SPENT)
    rti.reset()
    x = problem.x0.copy()
    rti.make_step(x)
    u_plan = rti.make_step(x)  # a step with the plan shifted once
    assert rti.records[-1].success
    # A measurement far outside the velocity bounds: the QP linearised along the plan fails.
    wild = x.copy()
    wild[2:] = 4.0 * problem.v_max
    u = rti.make_step(wild)
    record = rti.records[-1]
    assert not record.success and record.fallback and record.over_budget
    assert "time budget of 1e-09 s is spent: applied the shifted previous plan" in record.status
    assert "recovered" not in record.status and "soft-constrained" not in record.status
    assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= problem.u_max + 1e-9)
    assert u_plan.shape == u.shape
