"""mpc.control.offset_free: the input-disturbance estimate of offset-free MPC.

On a plant that is the prediction model with a constant input bias b, the estimate must
converge to b (there the one-step prediction error vanishes, so b is the estimator's only
fixed point), reset to zero, and refuse a gain outside (0, 1] and a state of the wrong size.
"""

import numpy as np
import pytest

from mpc.control.offset_free import DisturbanceEstimator
from mpc.exceptions import ProblemError
from mpc.presets.problems import seed_mpc_problem
from toolkit.integrators import discrete_dynamics


@pytest.fixture(scope="module")
def problem(planar):
    return seed_mpc_problem(planar)


def _biased_plant(problem, bias):
    """x⁺ = F(x, u + b): the prediction model's own interval map, with the bias added."""
    F = discrete_dynamics(problem.model.f, problem.integrator, problem.substeps)
    return lambda x, u: np.array(F(x, u + bias, problem.dt)).reshape(-1)


@pytest.mark.parametrize("gain", [1.0, 0.5])
def test_the_estimate_converges_to_a_constant_input_bias(problem, gain):
    bias = np.array([30.0, -12.0])  # N m, well inside the arm's torque bounds
    step = _biased_plant(problem, bias)
    est = DisturbanceEstimator(problem, gain)
    rng = np.random.default_rng(3)
    x = np.array([-1.0, 0.5, 0.2, -0.1])
    errors = []
    for _ in range(40):
        d = est.update(x)
        errors.append(np.linalg.norm(d - bias))
        u = rng.uniform(-50.0, 50.0, 2)
        est.record(x, u)
        x = step(x, u)
    assert errors[0] == pytest.approx(np.linalg.norm(bias))  # nothing recorded yet: d = 0
    assert errors[-1] < 1e-6 * np.linalg.norm(bias)
    assert errors[10] < errors[1]  # it converges, not only ends close


def test_reset_forgets_the_estimate(problem):
    est = DisturbanceEstimator(problem, 1.0)
    step = _biased_plant(problem, np.array([5.0, 5.0]))
    x = np.zeros(4)
    est.record(x, np.zeros(2))
    assert np.linalg.norm(est.update(step(x, np.zeros(2)))) > 1.0
    est.reset()
    np.testing.assert_array_equal(est.d, np.zeros(2))
    np.testing.assert_array_equal(est.update(x), np.zeros(2))  # nothing recorded since the reset


@pytest.mark.parametrize("gain", [0.0, -0.5, 1.5, float("nan")])
def test_a_gain_outside_zero_one_is_refused(problem, gain):
    with pytest.raises(ProblemError, match="gain"):
        DisturbanceEstimator(problem, gain)


def test_a_state_of_the_wrong_size_is_refused(problem):
    est = DisturbanceEstimator(problem)
    est.record(np.zeros(4), np.zeros(2))
    with pytest.raises(ProblemError, match="measured state y"):
        est.update(np.zeros(3))
