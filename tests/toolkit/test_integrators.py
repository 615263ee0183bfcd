"""toolkit.integrators: the unrolled integrator graph is bounded before it is built."""

import pytest

from mpc.formulation.model import robot_model
from toolkit.exceptions import ParameterError


def test_the_integrator_graph_is_bounded_before_it_is_built(planar, ur5):
    from toolkit.integrators import discrete_dynamics

    assert discrete_dynamics(robot_model(planar).f, "rk4", 2).n_instructions() > 0
    # Before: a billion RK4 steps unrolled symbolically (no end, then out of memory).
    with pytest.raises(ParameterError, match=r"rk4 substeps per interval would be 1e\+09, above the limit of 1e\+04"):
        discrete_dynamics(robot_model(planar).f, "rk4", 10**9)
    f = robot_model(ur5).f
    with pytest.raises(ParameterError, match=rf"the graph of 1000 rk4 substeps of 'f' \({f.n_instructions()} "
                                             r"instructions each evaluation\) in instructions would be .* \(about .* MB\), "
                                             r"above the limit of 5e\+06: fewer substeps"):
        discrete_dynamics(f, "rk4", 1000)
