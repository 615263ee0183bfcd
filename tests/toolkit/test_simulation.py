"""toolkit.simulation: a tracking experiment is a whole number of periods, bounded in periods,
substeps and noise; a model mismatch that overflows the masses is refused by name."""

import pytest

from toolkit.exceptions import ParameterError


@pytest.mark.parametrize("kwargs, needle", [
    # Before: silently 2 periods of 0.3 s, a 0.6 s run for a 0.5 s duration.
    (dict(duration=0.5, dt=0.3), r"duration \(0.5 s\) must be a whole number of sampling periods \(0.3 s\)"),
    # Before: an OverflowError in the quintic, or a run of 1e305 periods.
    (dict(duration=1e308), r"duration = 1e\+308 s in sampling periods of 0.001 s would be beyond 1e308"),
    (dict(duration=0.1, dt=1e-300), r"would be 1e\+299 \(about .* TB\)"),
    (dict(substeps=10**9), r"substeps \(RK4 steps per period\) would be 1e\+09"),
    (dict(duration=100.0, substeps=5000), r"the plant's RK4 steps \(100000 periods x 5000 substeps\) would be 5e\+08"),
    (dict(noise_std_q=1e308), r"noise_std_q must be a standard deviation in \[0, 1000\]"),
])
def test_a_tracking_experiment_is_bounded_and_whole(planar, kwargs, needle):
    from toolkit.simulation import TrackingExperiment

    with pytest.raises(ParameterError, match=needle):
        TrackingExperiment(planar, **{"duration": 1.0, **kwargs})


def test_a_mismatch_that_overflows_the_masses_is_refused(planar):
    from toolkit.simulation import mismatched_robot

    # Before: Pinocchio's RuntimeError "The 3d inertia should be symmetric".
    with pytest.raises(ParameterError, match=r"mismatch scale 1e\+308 overflows .* joint 'joint1' of planar_2dof"):
        mismatched_robot(planar, 1e308)
