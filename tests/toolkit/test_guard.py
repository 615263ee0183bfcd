"""toolkit.guard: when a closed loop is stopped, and the brake that runs after.

Each stop condition is planted (a state beyond its bound, an error that keeps growing, a
controller that keeps failing) and the guard must stop at the step it happens with a reason
naming it; the healthy counterparts (inside the margin, an error that grows and falls back,
failures that are not consecutive) must not stop. The brake is checked against Pinocchio's
RNEA directly, and a loop stopped by the guard against the plant's own states.
"""

import numpy as np
import pinocchio as pin
import pytest

from toolkit.exceptions import ParameterError
from toolkit.guard import Brake, DivergenceGuard, bound_margins
from toolkit.loop import run_loop
from toolkit.plant import Plant

DT = 0.05
U_MAX = np.array([2000.0, 1000.0])  # N m: gravity at most ~1000 N m (its rotors: 99 kg m²)


def _rnea(robot, q, v, a):
    return pin.rnea(robot.model, robot.model.createData(), q, v, a)


@pytest.fixture(scope="module")
def brake(planar):
    return Brake(lambda q, v, a: _rnea(planar, q, v, a), U_MAX, 2, stop_time=0.2)


def _guard(brake, **kwargs):
    lo = np.array([-2.0, -2.0, -3.0, -3.0])
    hi = np.array([2.0, 2.0, 3.0, 3.0])
    return DivergenceGuard(lo, hi, bound_margins(lo, hi, 2), DT, brake, names=["shoulder", "elbow"], **kwargs)


def test_the_margins_are_fractions_of_the_ranges_and_limits():
    lo = np.array([-1.0, 0.0, -np.inf, -2.0, -np.inf, -4.0])
    hi = np.array([1.0, 3.0, np.inf, 2.0, np.inf, 4.0])
    m = bound_margins(lo, hi, 3, position_margin=0.1, velocity_margin=0.5)
    np.testing.assert_allclose(m, [0.2, 0.3, np.inf, 1.0, np.inf, 2.0])
    with pytest.raises(ParameterError, match="state bounds must have 6 components"):
        bound_margins(lo[:4], hi[:4], 3)


def test_a_state_beyond_its_bound_by_the_margin_stops_the_loop_naming_the_joint(brake):
    guard = _guard(brake)
    assert guard.check(0, DT, np.array([2.3, 0.0, 0.0, 0.0])) is None  # beyond the bound, inside the margin (0.4)
    reason = guard.check(1, 2 * DT, np.array([2.5, 0.0, 0.0, 0.0]))
    assert reason and "position of joint 'shoulder' is 2.5" in reason and "bound 2" in reason
    assert guard.stopped_at_step == 1 and guard.stop_reason == reason
    guard.reset()
    reason = guard.check(0, DT, np.array([0.0, 0.0, 0.0, -3.9]))  # velocity margin 0.75
    assert reason and "velocity of joint 'elbow'" in reason and "bound -3" in reason


def test_an_error_growing_for_the_whole_window_stops_one_that_falls_back_does_not(brake):
    errors = iter([])
    guard = _guard(brake, error=lambda t, y: next(errors), error_floor=0.05, growth_time=0.25, growth=2.0)
    W = guard.growth_steps
    assert W == 5
    y = np.zeros(4)
    # Grows for 4 steps, falls once, grows again: never W steps in a row.
    errors = iter([0.1, 0.12, 0.15, 0.2, 0.3, 0.25, 0.3, 0.35, 0.4, 0.45])
    assert all(guard.check(k, k * DT, y) is None for k in range(10))
    guard.reset()
    # Grows at every step, doubling within W steps: stopped at the W-th growth.
    errors = iter(0.1 * 1.2 ** np.arange(20))
    stops = [guard.check(k, k * DT, y) for k in range(20)]
    k = next(i for i, s in enumerate(stops) if s)
    assert k == W and 1.2**W >= 2.0  # the first step with W growths behind it, doubled by then
    assert "grew at each of the last 5 steps" in stops[k]
    guard.reset()
    # Growing, but below the floor: not a divergence.
    errors = iter(1e-3 * 1.5 ** np.arange(8))
    assert all(guard.check(k, k * DT, y) is None for k in range(8))


def test_consecutive_failed_steps_stop_the_loop(brake):
    outcomes = iter([])
    guard = _guard(brake, failed=lambda: next(outcomes), max_failed_steps=3)
    y = np.zeros(4)
    outcomes = iter([True, True, False, True, True, False, True])
    assert all(guard.check(k, k * DT, y) is None for k in range(7))
    guard.reset()
    outcomes = iter([False, True, True, True])
    assert [guard.check(k, k * DT, y) is None for k in range(4)] == [True, True, True, False]
    assert guard.stop_reason == "3 controller steps failed in a row" and guard.stopped_at_step == 3


def test_the_brake_holds_the_arm_at_rest_and_decelerates_it_in_motion(planar, brake):
    q = np.array([0.4, -0.7])
    np.testing.assert_allclose(brake.make_step(np.concatenate([q, [0.0, 0.0]])), _rnea(planar, q, np.zeros(2),
                                                                                        np.zeros(2)), rtol=1e-12)
    v = np.array([0.5, -0.3])
    u = brake.make_step(np.concatenate([q, v]))
    np.testing.assert_allclose(u, _rnea(planar, q, v, -v / 0.2), rtol=1e-12)
    # The acceleration it gives (ABA) opposes the velocity.
    a = pin.aba(planar.model, planar.model.createData(), q, v, u)
    assert np.all(a * v < 0)
    # Fast: clipped to the torque limits.
    u = brake.make_step(np.concatenate([q, [50.0, -50.0]]))
    assert np.all(np.abs(u) <= U_MAX) and np.any(np.abs(u) == U_MAX)


def test_bad_guard_settings_are_named(brake):
    with pytest.raises(ParameterError, match="positive finite input bounds"):
        Brake(lambda q, v, a: np.zeros(2), [1.0, np.inf], 2, 0.2)
    with pytest.raises(ParameterError, match="max_failed_steps"):
        _guard(brake, max_failed_steps=0)
    with pytest.raises(ParameterError, match="dt"):
        DivergenceGuard(np.zeros(4), np.ones(4), np.zeros(4), -1.0, brake)


class Runaway:
    """A controller that drives the shoulder at its torque limit: a planted divergence."""

    dt = DT

    def __init__(self, robot):
        self.robot, self.t = robot, 0.0

    def reset(self):
        self.t = 0.0

    def make_step(self, y):
        self.t += self.dt
        g = _rnea(self.robot, y[:2], np.zeros(2), np.zeros(2))
        return np.clip(g + np.array([U_MAX[0], 0.0]), -U_MAX, U_MAX)


def test_a_planted_divergence_is_stopped_and_braked(planar, brake):
    guard = _guard(brake, settle_time=1.0)
    plant = Plant(planar, DT, substeps=10)
    steps = 200
    trace = run_loop(Runaway(planar), plant, np.zeros(4), steps, guard=guard)
    k = trace.stopped_at_step
    assert k is not None and k < steps and trace.stop_reason == guard.stop_reason
    assert "joint 'shoulder'" in trace.stop_reason
    # The plant's own state at the stop is beyond the bound by the margin, the one before is not.
    lo, hi, m = guard.lo, guard.hi, guard.margin
    assert np.any(np.maximum(lo - trace.x[k + 1], trace.x[k + 1] - hi) > m)
    assert np.all(np.maximum(lo - trace.x[k], trace.x[k] - hi) <= m)
    # The brake ran settle_steps periods, then the loop ended; its inputs are the brake's.
    assert len(trace.u) == k + 1 + guard.settle_steps == len(trace.x) - 1
    for xk, uk in zip(trace.y[k + 1:-1], trace.u[k + 1:]):
        np.testing.assert_allclose(uk, brake.make_step(xk), rtol=1e-12)
        assert np.all(np.abs(uk) <= U_MAX)
    # It slowed the arm down: the final speed well below the speed at the stop.
    assert np.linalg.norm(trace.x[-1, 2:]) < 0.5 * np.linalg.norm(trace.x[k + 1, 2:])
