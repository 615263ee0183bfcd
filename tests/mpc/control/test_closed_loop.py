"""mpc.control.closed_loop: toolkit's closed loop plus the MPC's metrics.

The closed-loop cost must be Σ Δt l(x_k, u_k) of the controller problem's objective on the
true states (computed here independently, from the objective's own stage cost), the final
error the distance to the target, the arrays of the documented shapes; a controller without
a problem gets a NaN cost; a duration that is not a whole number of periods is refused.
"""

import json

import numpy as np
import pytest

from mpc.control.closed_loop import ClosedLoopResult, loop_guard, run_closed_loop
from mpc.control.records import StepRecord
from mpc.exceptions import ProblemError
from mpc.presets.problems import seed_mpc_problem
from toolkit.dynamics import gravity
from toolkit.plant import Plant


class HoldAtStart:
    """A controller that applies the torque holding q₀ against gravity, plus a small PD."""

    def __init__(self, robot, problem=None, dt=0.1):
        self.robot, self.dt = robot, dt
        if problem is not None:
            self.problem = problem
        self.t = 0.0

    def reset(self):
        self.t = 0.0

    def make_step(self, y):
        n = self.robot.nv
        self.t += self.dt
        return gravity(self.robot, y[:n]) - 5.0 * y[n:]


@pytest.fixture(scope="module")
def problem(planar):
    return seed_mpc_problem(planar)


def test_the_closed_loop_cost_is_the_objectives_stage_cost_on_the_true_states(planar, problem):
    ctrl = HoldAtStart(planar, problem, problem.dt)
    x0 = np.array([-1.0, 0.3, 0.0, 0.0])
    result = run_closed_loop(ctrl, Plant(planar, problem.dt, substeps=10), x0, 1.0)
    assert isinstance(result, ClosedLoopResult)
    K = 10
    assert result.t.shape == (K + 1,) and result.x.shape == (K + 1, 4) and result.u.shape == (K, 2)
    np.testing.assert_allclose(result.t, problem.dt * np.arange(K + 1))
    obj = problem.objective
    stage = obj.stage_cost_values(result.x[:-1], result.u, problem.xf, problem.nq,
                                  problem.reference().u[0], problem.reference().task[0])
    assert result.cost == pytest.approx(problem.dt * float(np.sum(stage)), rel=1e-12)
    assert result.final_error == pytest.approx(float(np.linalg.norm(result.x[-1] - problem.xf)), rel=1e-12)
    np.testing.assert_array_equal(result.final_state, result.x[-1])


def test_a_controller_without_a_problem_gets_no_cost(planar):
    result = run_closed_loop(HoldAtStart(planar), Plant(planar, 0.1, substeps=5), np.zeros(4), 0.5)
    assert np.isnan(result.cost) and result.u.shape == (5, 2)
    assert result.step_success.all() and (result.step_iterations == 0).all()


def test_a_duration_that_is_not_a_whole_number_of_periods_is_refused(planar):
    with pytest.raises(ProblemError, match="duration"):
        run_closed_loop(HoldAtStart(planar), Plant(planar, 0.1), np.zeros(4), 0.55)


# -- the loop's guard: planted divergences ------------------------------------------------------
class Planted:
    """An MPC-shaped controller (problem, dt, step records) with a planted fault: from step
    ``at`` on it either drives every joint at its torque limit (``runaway``) or reports
    failed steps while holding the arm (``failing``)."""

    def __init__(self, robot, problem, fault, at=5):
        self.robot, self.problem, self.fault, self.at = robot, problem, fault, at
        self.dt = problem.dt
        self.reset()

    def reset(self):
        self.t, self.k, self.records = 0.0, 0, []

    def target_at(self, t):
        return self.problem.xf

    def make_step(self, y):
        n = self.robot.nv
        faulty = self.k >= self.at
        u = gravity(self.robot, y[:n]) - 5.0 * y[n:]
        if faulty and self.fault == "runaway":
            u = np.asarray(self.problem.u_max, dtype=np.float64).copy()
        self.records.append(StepRecord(self.t, not (faulty and self.fault == "failing"), "planted", 1, 1e-4))
        self.t += self.dt
        self.k += 1
        return np.clip(u, -self.problem.u_max, self.problem.u_max)


def test_a_runaway_controller_is_stopped_beyond_its_bounds_braked_and_recorded(planar, problem, tmp_path):
    ctrl = Planted(planar, problem, "runaway")
    result = run_closed_loop(ctrl, Plant(planar, problem.dt, substeps=10), problem.x0, 10.0)
    assert result.stopped and "beyond its bound" in result.stop_reason and "joint '" in result.stop_reason
    k = result.stopped_at_step
    assert k >= ctrl.at and len(result.u) < 100
    # Checked on the plant's states: the state after step k is beyond a bound by more than
    # the margin (10 % of a range, 25 % of a velocity limit), none before it is.
    lo, hi = problem.model.state_bounds()
    n = planar.nv
    margin = np.where(np.arange(2 * n) < n, 0.1 * (hi - lo), 0.25 * np.maximum(np.abs(lo), np.abs(hi)))
    over = np.maximum(lo - result.x, result.x - hi) > np.where(np.isfinite(margin), margin, np.inf)
    assert over[k + 1].any() and not over[: k + 1].any()
    # The brake: within the torque limits, and it slows the arm (the final speed below the stop's).
    brake_u = result.u[k + 1:]
    assert len(brake_u) == round(problem.horizon / problem.dt)
    assert np.all(np.abs(brake_u) <= problem.u_max + 1e-9)
    assert np.linalg.norm(result.x[-1, n:]) < np.linalg.norm(result.x[k + 1, n:])
    # The per-step reports cover the controller's steps; the record says why it stopped.
    assert len(result.step_success) == k + 1
    assert result.stop_line().startswith(f"closed loop stopped at t = {(k + 1) * problem.dt:.3g} s")
    data = json.loads(result.save_json(tmp_path / "loop.json").read_text())
    assert data["stopped_at_step"] == k and data["stop_reason"] == result.stop_reason


def test_consecutive_failed_steps_stop_the_loop_and_the_guard_can_be_turned_off(planar, problem):
    ctrl = Planted(planar, problem, "failing")
    plant = Plant(planar, problem.dt, substeps=10)
    result = run_closed_loop(ctrl, plant, problem.x0, 5.0)
    assert result.stopped and result.stop_reason == f"{problem.steps} controller steps failed in a row"
    assert result.stopped_at_step == ctrl.at + problem.steps - 1
    unguarded = run_closed_loop(ctrl, plant, problem.x0, 5.0, guard=False)
    assert not unguarded.stopped and len(unguarded.u) == 50 and unguarded.failed_steps == 45


def test_a_guard_of_a_controller_without_a_problem_is_none(planar):
    assert loop_guard(HoldAtStart(planar)) is None


def test_a_solve_the_user_stopped_ends_the_loop_and_is_not_a_failed_step(planar, problem, monkeypatch):
    """CasADi's solvers turn Ctrl-C into the status 'User_Requested_Stop': the loop must end
    there (KeyboardInterrupt), not record a failed step and go on with the previous plan."""
    from mpc.nlp.nmpc import NMPC

    nmpc = NMPC(problem, solver="ipopt", compile=False)
    variant, solves = nmpc.ocp._variant, []

    class StoppedAtTheThird:
        def __init__(self, solver):
            self.solver = solver

        def __call__(self, **args):
            solves.append(1)
            return self.solver(**args)

        def stats(self):
            stats = dict(self.solver.stats())
            if len(solves) >= 3:
                stats.update(return_status="User_Requested_Stop", success=False)
            return stats

    monkeypatch.setattr(nmpc.ocp, "_variant", lambda max_iter: StoppedAtTheThird(variant(max_iter)))
    with pytest.raises(KeyboardInterrupt):
        run_closed_loop(nmpc, Plant(planar, problem.dt, substeps=10), problem.x0, 5.0)
    assert len(solves) == 3 and len(nmpc.records) == 2 and all(r.success for r in nmpc.records)


def test_a_loop_stopped_by_steps_out_of_time_says_so_and_what_to_try(planar, problem):
    """An NMPC whose every solve after the first has a budget no solve fits in (1e-9 s of CPU
    time): its steps fail, the guard stops the loop, and the line names the time budget."""
    from mpc.nlp.nmpc import NMPC

    ctrl = NMPC(problem, time_budget=1e-9)
    result = run_closed_loop(ctrl, Plant(planar, problem.dt, substeps=10), problem.x0, 5.0)
    assert result.stopped and result.stop_reason == f"{problem.steps} controller steps failed in a row"
    assert all(s.startswith("time budget 1e-09 s exceeded") for s in result.step_status[1:])
    line = result.stop_line()
    assert "every failed step ran out of its time budget" in line and "--solver rti" in line
