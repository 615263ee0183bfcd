"""mpc.formulation.problem and mpc.formulation.objectives: the problem owns its facts (terminal weight parsed once,
layout and bounds, costs on numbers, least-squares residuals)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from mpc.control.closed_loop import run_closed_loop
from mpc.exceptions import ProblemError
from mpc.formulation.objectives import (
    LQR,
    OBJECTIVES,
    MinTime,
    MinTimeEnergy,
    Tracking,
    objective_from_name,
)
from mpc.nlp.nmpc import NMPC
from mpc.presets.problems import seed_mpc_problem, seed_problem
from mpc.transcription.guesses import decision_bounds, initial_guess, nlp_layout
from mpc.transcription.multiple_shooting import MultipleShooting
from toolkit.plant import Plant


@pytest.fixture(scope="module")
def problem(planar):
    return seed_problem("tracking", robot=planar, steps=10)


def test_terminal_weight_is_parsed_once_into_a_matrix(problem):
    assert problem.terminal_matrix is None  # equality terminal
    pb = problem.with_(terminal="cost", terminal_weight=7.0)
    np.testing.assert_array_equal(pb.terminal_matrix, 7.0 * np.eye(4))
    P = np.diag([1.0, 2.0, 3.0, 4.0])
    np.testing.assert_array_equal(problem.with_(terminal="cost", terminal_weight=P).terminal_matrix, P)
    rN = ca.Function("rN", [x := ca.SX.sym("x", 4)], [pb.terminal_residual(x, ca.DM(pb.xf))])
    dx = np.array([0.1, -0.2, 0.3, 0.4])
    assert float(ca.sumsqr(rN(pb.xf + dx))) == pytest.approx(7.0 * dx @ dx, rel=1e-12)


@pytest.mark.parametrize("weight, needle", [
    (-1.0, "terminal_weight must be finite and >= 0"),
    (np.nan, "terminal_weight must be finite and >= 0"),
    (np.diag([1.0, -1.0, 1.0, 1.0]), "terminal_weight must be positive semi-definite"),
    (np.eye(3), r"terminal_weight must be a scalar or a \(4, 4\) matrix"),
    ("heavy", "terminal_weight must be a number"),
])
def test_bad_terminal_weights_are_refused(problem, weight, needle):
    with pytest.raises(ProblemError, match=needle):
        problem.with_(terminal="cost", terminal_weight=weight)


def test_layout_and_bounds_are_the_problems(problem):
    pb = problem.with_(q_min=[-6.0, -6.0], q_max=[6.0, 6.0])
    lbw, ubw = decision_bounds(pb)
    ms = MultipleShooting(pb)
    np.testing.assert_array_equal(lbw, ms.lbw)
    assert nlp_layout(pb).n_w == lbw.size == 4 * 11 + 2 * 10
    X, U, T = nlp_layout(pb).unpack(ubw)
    np.testing.assert_array_equal(X[1:, 2:], np.full((10, 2), 1.5 * np.pi))
    np.testing.assert_array_equal(X[1:, :2], np.full((10, 2), 6.0))
    assert np.all(np.isinf(X[0]))  # node 0 is the given start: no bound that could make it infeasible
    np.testing.assert_array_equal(U, np.ones((10, 2))) and T is None
    w = initial_guess(pb)
    np.testing.assert_array_equal(nlp_layout(pb).unpack(nlp_layout(pb).shift(w))[0][:-1], nlp_layout(pb).unpack(w)[0][1:])


@pytest.mark.parametrize("name", list(OBJECTIVES))
def test_stage_costs_on_numbers_equal_the_symbolic_integrand(name, rng):
    obj = objective_from_name(name)
    X, U, xf = rng.normal(size=(6, 4)), rng.normal(size=(6, 2)) * 100, rng.normal(size=4)
    values = obj.stage_cost_values(X, U, xf, 2)
    x, u = ca.SX.sym("x", 4), ca.SX.sym("u", 2)
    ell = ca.Function("l", [x, u], [obj.stage_cost(x, u, ca.DM(xf), 2)])
    np.testing.assert_allclose(values, [float(ell(X[k], U[k])) for k in range(6)], rtol=1e-12)


@pytest.mark.parametrize("obj", [Tracking(weight=3.0), LQR(Q=np.diag([1, 2, 3, 4]), R=np.diag([0.5, 2.0])),
                                 LQR(Q=np.diag([1.0, 0.0, 0.0, 0.0]))])
def test_least_squares_residuals_square_to_the_stage_cost(obj, rng):
    x, u = ca.SX.sym("x", 4), ca.SX.sym("u", 2)
    xf = rng.normal(size=4)
    r = ca.Function("r", [x, u], [obj.residual(x, u, ca.DM(xf), 2)])
    for _ in range(3):
        xv, uv = rng.normal(size=4), rng.normal(size=2)
        assert float(ca.sumsqr(r(xv, uv))) == pytest.approx(obj.stage_cost_values(xv, uv, xf, 2)[0], rel=1e-10)
    assert obj.least_squares


def test_objectives_without_least_squares_form_say_so():
    assert not MinTime().least_squares and not MinTimeEnergy().least_squares
    with pytest.raises(ProblemError, match="tracking weight must be finite"):
        Tracking(weight=-1.0)
    with pytest.raises(ProblemError, match="energy_weight must be finite"):
        MinTimeEnergy(energy_weight=np.nan)


@pytest.mark.parametrize("objective", [Tracking(), LQR(R=np.eye(2) * 1e-6)])
def test_run_closed_loop_works_with_every_fixed_horizon_objective(planar, objective):
    """The closed-loop cost is the objective's own stage cost on the true states."""
    pb = seed_mpc_problem(planar).with_(objective=objective, terminal_weight=1e3)
    mpc = NMPC(pb)
    result = run_closed_loop(mpc, Plant(planar, mpc.dt), pb.x0, duration=0.5)
    expected = mpc.dt * np.sum(pb.stage_costs(result.x[:-1], result.u))
    assert result.cost == pytest.approx(expected, rel=1e-12) and result.cost > 0
    assert result.step_success.all()
    d = result.to_dict()  # each step's status and rescue travel with the JSON
    assert d["step_status"] == ["Solve_Succeeded"] * 5 and d["step_rescued_by"] == [""] * 5


def test_time_bounds_and_horizon_are_validated(problem):
    with pytest.raises(ProblemError, match="time_bounds must satisfy"):
        problem.with_(time_bounds=(1.0, np.inf))
    with pytest.raises(ProblemError, match="free-horizon problem has no fixed interval"):
        seed_problem("min-time").dt
    assert problem.dt == pytest.approx(0.3)


def test_a_horizon_beyond_any_motion_is_refused_before_a_solver_sees_it():
    """Before: horizon = 1e308 s reached FATROP, which raised from inside CasADi."""
    from mpc.formulation.problem import MAX_HORIZON
    from mpc.presets.problems import seed_problem

    with pytest.raises(ProblemError, match=r"horizon = 1e\+308 s is beyond any motion's \(at most 10000 s\): give a "
                                           r"shorter one \(pinmpc: --horizon\)"):
        seed_problem("tracking", horizon=1e308, steps=5)
    assert seed_problem("tracking", horizon=MAX_HORIZON, steps=5).dt == MAX_HORIZON / 5
    free = seed_problem("min-time", steps=5)
    with pytest.raises(ProblemError, match=r"time_bounds: T_max = 1e\+300 s is beyond any motion's"):
        free.with_(time_bounds=(1.0, 1e300))


def test_problem_sizes_and_input_bounds_are_bounded(planar):
    from mpc.presets.problems import seed_problem

    # Before: a MemoryError traceback (29.8 GiB for the references).
    with pytest.raises(ProblemError, match=r"steps N \(shooting intervals\) would be 1e\+09 \(about .* GB\), above "
                                           r"the limit of 1e\+05"):
        seed_problem("tracking", steps=10**9)
    with pytest.raises(ProblemError, match=r"substeps \(integrator steps per interval\) would be 1e\+09"):
        seed_problem("tracking", substeps=10**9)
    # Before: FATROP spun without end on u_max = 1e308.
    with pytest.raises(ProblemError, match=r"u_max\[0\] = 1e\+308 is beyond any actuator"):
        seed_problem("tracking", u_max=1e308)


# -- the configuration constraint (collision) --------------------------------------------
@pytest.fixture(scope="module")
def ur5_collision(ur5):
    from mpc.world.collision_model import robot_collision_model

    return robot_collision_model(ur5)


def test_a_collision_constraint_is_checked_against_the_problem(ur5, ur5_collision):
    from mpc.presets.problems import joint_space_problem
    from mpc.world.constraint import CollisionConstraint
    from mpc.world.scene import ConstantVelocity, Scene, Sphere

    pb = joint_space_problem(ur5, steps=4)
    with pytest.raises(ProblemError, match="collision must be a configuration constraint"):
        pb.with_(collision="table")
    around_the_base = CollisionConstraint(ur5_collision, Scene((Sphere("blob", radius=0.3, position=(0, 0, 0.1)),)),
                                          self_collision=False)
    with pytest.raises(ProblemError, match=r"x0 is in collision: link '\w+' .*obstacle 'blob'"):
        pb.with_(collision=around_the_base)
    moving = CollisionConstraint(ur5_collision, Scene((Sphere("ball", radius=0.05, position=(2, 2, 2),
                                                              motion=ConstantVelocity((0, 0, -0.1))),)))
    with pytest.raises(ProblemError, match="moving obstacles need a fixed horizon"):
        joint_space_problem(ur5, "min-time", steps=4, collision=moving)
    q_target = pb.xf[:6]
    import pinocchio as pin

    data = ur5.model.createData()
    pin.forwardKinematics(ur5.model, data, q_target)
    at_the_target = np.asarray(data.oMi[ur5.model.njoints - 1].translation)
    blocked = CollisionConstraint(ur5_collision, Scene((Sphere("ball", radius=0.15, position=at_the_target),)),
                                  self_collision=False)
    with pytest.raises(ProblemError, match="xf is in collision"):
        pb.with_(collision=blocked)  # terminal='equality': the fixed target must be clear too


def test_the_obstacle_poses_end_the_parameter_vector(ur5, ur5_collision):
    from mpc.presets.problems import joint_space_problem
    from mpc.world.constraint import CollisionConstraint
    from mpc.world.scene import ConstantVelocity, Scene, Sphere

    ball = Sphere("ball", radius=0.05, position=(1.5, 1.5, 1.0), motion=ConstantVelocity((0.0, -0.2, 0.0)))
    pb = joint_space_problem(ur5, steps=4, horizon=2.0, collision=CollisionConstraint(ur5_collision, Scene((ball,))))
    free = pb.with_(collision=None)
    layout = pb.reference_layout
    assert layout.n_scene == 12 and layout.size == free.reference_layout.size + 12 * 5
    p = pb.parameters()
    assert np.array_equal(p[:free.reference_layout.size], free.parameters())
    S = layout.scene(p)
    assert np.allclose(S[:, :3], [[1.5, 1.5 - 0.2 * t, 1.0] for t in np.linspace(0, 2, 5)])
    assert np.allclose(pb.scene_parameters(1.0)[0, :3], [1.5, 1.3, 1.0])
    assert "collision" in pb.describe() and pb.describe()["collision"]["obstacles"] == ["ball"]
