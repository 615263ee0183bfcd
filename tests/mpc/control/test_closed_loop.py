"""mpc.control.closed_loop: toolkit's closed loop plus the MPC's metrics.

The closed-loop cost must be Σ Δt l(x_k, u_k) of the controller problem's objective on the
true states (computed here independently, from the objective's own stage cost), the final
error the distance to the target, the arrays of the documented shapes; a controller without
a problem gets a NaN cost; a duration that is not a whole number of periods is refused.
"""

import numpy as np
import pytest

from mpc.control.closed_loop import ClosedLoopResult, run_closed_loop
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
