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
    mpc = setup.mpc(system, horizon=setup.horizon, sampling=setup.sampling)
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


# -- one horizon signature: every MPC preset takes horizon (s) and sampling (s) ----------------
def _reach_target(robot):
    """A position (m) the end effector reaches inside the limits: where it is at the
    joint-space problem's target."""
    from mpc.presets.problems import joint_space_problem
    from toolkit.dynamics import frame_placement

    return np.asarray(frame_placement(robot, joint_space_problem(robot).xf[: robot.nq])[0]).ravel()


def _mpc_presets():
    """(name, robot loader, preset(robot, **kw) -> problem) of every MPC preset."""
    from mpc.presets.pgk6 import pgk6_mpc_problem
    from mpc.presets.problems import (
        circle_problem,
        joint_space_mpc_problem,
        reach_mpc_problem,
        seed_mpc_problem,
    )
    from toolkit.pgk6 import load_pgk6
    from toolkit.robot import load_robot

    return [
        ("seed", lambda: load_robot("planar_2dof"), seed_mpc_problem),
        ("seed, seed settings", lambda: load_robot("planar_2dof"),
         lambda r, **kw: seed_mpc_problem(r, seed_settings=True, **kw)),
        ("joint space", lambda: load_robot("ur5"), joint_space_mpc_problem),
        ("reach", lambda: load_robot("ur5"), lambda r, **kw: reach_mpc_problem(r, _reach_target(r), **kw)),
        ("circle", lambda: load_robot("ur5"), lambda r, **kw: circle_problem(r, **kw)[0]),
        ("pgk6", load_pgk6, pgk6_mpc_problem),
    ]


@pytest.mark.parametrize("preset", _mpc_presets(), ids=lambda p: p[0])
def test_every_mpc_preset_takes_horizon_and_sampling(preset):
    """steps = horizon / sampling and dt = sampling, for a horizon that is not the default;
    a horizon that is no whole number of samplings, or steps given, is refused."""
    _, load, build = preset
    system = load()
    pb = build(system, horizon=0.3, sampling=0.05)
    assert pb.steps == 6 and pb.dt == pytest.approx(0.05) and pb.horizon == pytest.approx(0.3)
    assert not pb.free_time
    pb = build(system, horizon=0.2, sampling=0.1)
    assert pb.steps == 2 and pb.dt == pytest.approx(0.1)
    with pytest.raises(ProblemError, match=r"horizon \(0\.25 s\) must be a whole number of sampling periods "
                                           r"\(0\.1 s\)"):
        build(system, horizon=0.25, sampling=0.1)
    with pytest.raises(ProblemError, match=r"sampling \(s\) must be a positive number"):
        build(system, horizon=0.3, sampling=-0.1)
    with pytest.raises(ProblemError, match=r"takes horizon \(s\) and sampling \(s\), not steps=4"):
        build(system, horizon=0.3, sampling=0.1, steps=4)


@pytest.mark.parametrize("problem, robot", [("rest-to-rest", None), ("rest-to-rest", "ur5"), ("reach", "ur5"),
                                            ("circle", "ur5"), ("pgk6-rest-to-rest", None)])
def test_a_setups_mpc_takes_the_presets_signature(problem, robot):
    """Setup.mpc(system, horizon=..., sampling=..., **overrides) for every entry; where no
    override needs translating, it is the preset itself, not an adapter."""
    from mpc.presets import catalogue
    from mpc.presets.problems import joint_space_mpc_problem, reach_mpc_problem, seed_mpc_problem

    name, setup = problem_entry(problem).setup(robot)
    system = setup.load(name)
    target = {"position": _reach_target(system)} if problem == "reach" else {}
    pb = setup.mpc(system, horizon=4 * setup.sampling, sampling=setup.sampling, **target)
    assert pb.steps == 4 and pb.dt == pytest.approx(setup.sampling)
    with pytest.raises(ProblemError, match="horizon .* whole number of sampling periods"):
        setup.mpc(system, horizon=1.5 * setup.sampling, sampling=setup.sampling, **target)
    assert catalogue.SEED_ARM.mpc is seed_mpc_problem
    assert catalogue.JOINT_SPACE.mpc is joint_space_mpc_problem
    assert catalogue.REACH.mpc is reach_mpc_problem


def test_the_adapters_that_remain_do_their_work():
    """The 6-PGK's MPC takes the joint-space overrides (x0, xf, u_max) as its start, target
    and force limit; the circle refuses a target; the reach MPC needs one."""
    _, setup = problem_entry("pgk6-rest-to-rest").setup(None)
    model = setup.load("pgk6")
    x0 = np.concatenate([model.home + np.array([0.02, 0.0, 0.0, 0.0, 0.0, 0.0]), np.zeros(6)])
    pb = setup.mpc(model, horizon=0.2, sampling=0.05, x0=x0, u_max=np.full(6, 50.0))
    np.testing.assert_allclose(pb.x0, x0)
    np.testing.assert_allclose(pb.u_max, 50.0)
    with pytest.raises(ProblemError, match="one force limit for its six actuators"):
        setup.mpc(model, horizon=0.2, sampling=0.05, u_max=np.arange(1.0, 7.0))
    name, circle = problem_entry("circle").setup("ur5")
    ur5 = circle.load(name)
    with pytest.raises(ProblemError, match="it takes no target position"):
        circle.mpc(ur5, horizon=0.2, sampling=0.05, position=np.array([0.3, 0.1, 0.4]))
    _, reach = problem_entry("reach").setup("ur5")
    with pytest.raises(ProblemError, match="the reach problem needs a target position"):
        reach.mpc(ur5, horizon=0.2, sampling=0.05, position=None)


def test_joint_space_robots_offer_the_mujoco_plant_with_a_scene():
    pytest.importorskip("mujoco")
    from mpc.presets.catalogue import JOINT_SPACE_SIMULATORS
    from mpc.world.mujoco_plant import MujocoPlant
    from mpc.world.scene import Scene, Sphere

    for entry in ("rest-to-rest", "reach", "circle"):
        assert problem_entry(entry).setup("ur5")[1].simulators == JOINT_SPACE_SIMULATORS == ("rk4", "mujoco")
    name, setup = problem_entry("reach").setup("ur5")
    robot = setup.load(name)
    scene = Scene((Sphere("ball", radius=0.1, position=[0.4, 0.0, 0.3]),))
    plant = setup.plant(robot, 0.05, "mujoco", 0.01, 3, scene=scene)
    assert isinstance(plant, MujocoPlant) and plant.scene is scene and plant.dt == 0.05
    y = plant.reset(np.zeros(12))
    assert np.all(y[:6] != 0) and np.all(y[6:] == 0)  # noise on q only, as the rk4 plant's
