"""mpc.presets.catalogue: every problem is posed on its robots from data, including robots beyond the seeds'."""

from __future__ import annotations

import numpy as np
import pytest

from mpc.exceptions import ProblemError
from mpc.presets.catalogue import CATALOGUE, problem_entry


@pytest.mark.parametrize("problem, robot", [("rest-to-rest", None), ("rest-to-rest", "ur5"),
                                            ("rest-to-rest", "panda"), ("pgk6-rest-to-rest", None)])
def test_every_entry_builds_its_problems_within_the_limits(problem, robot):
    name, setup = problem_entry(problem).setup(robot)
    system = setup.load(name)
    ocp = setup.ocp(system, "tracking", steps=4)
    mpc = setup.mpc(system, setup.horizon, setup.sampling)
    for pb in (ocp, mpc):
        assert pb.model.state_violation(pb.x0) == 0 and pb.model.state_violation(pb.xf) == 0
    assert mpc.dt == pytest.approx(setup.sampling) and not mpc.free_time
    plant = setup.plant(system, mpc.dt, setup.simulators[0], None, 0)
    y = plant.reset(mpc.x0)
    assert y.shape == (mpc.nx,) and plant.make_step(np.zeros(mpc.nu)).shape == (mpc.nx,)
    robot_, q = setup.frames(system, np.vstack([mpc.x0, mpc.xf]))
    assert q.shape == (2, robot_.nq)


def test_mismatch_presets_and_factors():
    name, setup = problem_entry("rest-to-rest").setup(None)
    arm = setup.load(name)
    seed = setup.mismatch(arm, "seed")
    from mpc.presets.seed import lumped_parameters

    lp = lumped_parameters(seed)
    assert lp["b1"] == pytest.approx(180.0) and lp["b2"] == pytest.approx(45.0)
    heavier = setup.mismatch(arm, 0.2)
    assert sum(i.mass for i in heavier.model.inertias) == pytest.approx(1.2 * sum(i.mass for i in arm.model.inertias))
    with pytest.raises(ProblemError, match="unknown mismatch 'nope'"):
        setup.mismatch(arm, "nope")
    _, other = problem_entry("rest-to-rest").setup("ur5")
    assert other.mismatch_presets == {} and not other.seed_settings


def test_unknown_names_are_refused():
    with pytest.raises(ProblemError, match="unknown problem 'swing-up'"):
        problem_entry("swing-up")
    with pytest.raises(ProblemError, match="defined for pgk6 only, not for 'ur5'"):
        CATALOGUE["pgk6-rest-to-rest"].setup("ur5")
