"""toolkit.trajectories: references of any positive length sample finite values (a quintic of
1e308 s barely moves: no OverflowError from T²)."""

import numpy as np

from toolkit.trajectories import PeriodicTrajectory, QuinticTrajectory


def test_a_very_long_quintic_or_ramp_samples_finite_values():
    """Before: `track --move-time 1e308` (or `--ramp 1e308`) ended in an OverflowError traceback."""
    slow = QuinticTrajectory([0.0, 1.0], [1.0, 2.0], 1e308)
    sample = slow.sample(1.0)
    assert np.all(np.isfinite(np.concatenate([sample.q, sample.v, sample.a])))
    np.testing.assert_array_equal(sample.q, [0.0, 1.0])
    assert np.all(slow.peak_acceleration == 0.0) and np.all(np.isfinite(slow.peak_velocity))
    normal = QuinticTrajectory([0.0], [1.0], 2.0)
    np.testing.assert_allclose(normal.peak_acceleration, 10.0 / np.sqrt(3.0) / 4.0)
    np.testing.assert_allclose(normal.sample(1.0).q, [0.5])
    ramped = PeriodicTrajectory([0.0], 0.3, 0.5, ramp=1e308).sample(0.7)
    assert np.all(np.isfinite(np.concatenate([ramped.q, ramped.v, ramped.a])))
