"""Inputs that cannot lie: physically impossible URDFs and bad numbers into the Python API
raise pinmpc's own exceptions with a message naming the link or the parameter."""

import casadi as ca
import numpy as np
import pytest

from mpc.control.closed_loop import run_closed_loop
from mpc.exceptions import ProblemError
from mpc.formulation.model import robot_model
from mpc.nlp.nmpc import NMPC
from mpc.nlp.solver import OCPSolver
from mpc.presets.problems import joint_space_mpc_problem, seed_mpc_problem, seed_problem
from mpc.transcription.guesses import initial_guess
from toolkit import dynamics
from toolkit.exceptions import (
    DimensionError,
    InvalidURDFError,
    ParameterError,
    PinmpcError,
    RobotLoadError,
)
from toolkit.loop import replay, run_loop
from toolkit.plant import Plant
from toolkit.robot import check_model_physics, load_robot
from toolkit.validation import (
    as_finite,
    as_int,
    as_per_component,
    as_periods,
    check_count,
    as_positive,
    as_rows,
    check_symbolic_size,
)

# ----------------------------------------------------------------------------- URDF physics

JOINT = ('<joint name="j1" type="{kind}"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>'
         '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>')


def inertial(mass="1", ixx="1", iyy="1", izz="1", ixy="0", ixz="0", iyz="0", origin=""):
    return (f'<inertial>{origin}<mass value="{mass}"/><inertia ixx="{ixx}" ixy="{ixy}" ixz="{ixz}" iyy="{iyy}" '
            f'iyz="{iyz}" izz="{izz}"/></inertial>')


def one_joint_urdf(tmp_path, link_inertial, kind="revolute", joint=None):
    body = '<link name="base"/>' + (joint or JOINT.format(kind=kind)) + f'<link name="l1">{link_inertial}</link>'
    path = tmp_path / "arm.urdf"
    path.write_text(f'<?xml version="1.0"?>\n<robot name="t">{body}</robot>')
    return path


@pytest.mark.parametrize("link_inertial, needle", [
    # Before: loaded, M(q) = [-1] (indefinite).
    (inertial(izz="-1"), r"link 'l1' <inertial>: inertia is not positive semi-definite"),
    (inertial(ixy="5"), r"link 'l1' <inertial>: inertia is not positive semi-definite"),
    # Before: urdfdom dropped the inertial, M(q) = [0] (singular).
    (inertial(mass="nan"), r"link 'l1' <inertial> <mass value> = 'nan' must be finite"),
    (inertial(mass="inf"), r"link 'l1' <inertial> <mass value> = 'inf' must be finite"),
    (inertial(ixy="nan"), r"link 'l1' <inertial> <inertia ixy> = 'nan' must be finite"),
    (inertial(origin='<origin xyz="nan 0 0"/>'), r"link 'l1' <inertial> <origin xyz> = 'nan 0 0' must be finite"),
    # Before: loaded (principal moments 1, 1, 3 are no rigid body).
    (inertial(izz="3"), r"link 'l1' <inertial>: inertia violates the triangle inequality"),
    # Before: yourdfpy's "could not convert string to float", no link named.
    (inertial(mass="heavy"), r"link 'l1' <inertial> <mass value> = 'heavy' is not a number"),
    ('<inertial><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>',
     r"link 'l1' <inertial> has no <mass value=...>"),
    ('<inertial><mass value="1"/><inertia ixx="1" ixy="0" iyy="1" iyz="0" izz="1"/></inertial>',
     r"link 'l1' <inertial> <inertia> has no ixz attribute"),
])
def test_physically_impossible_links_are_refused_naming_link_and_field(tmp_path, link_inertial, needle):
    with pytest.raises(InvalidURDFError, match=needle):
        load_robot(one_joint_urdf(tmp_path, link_inertial))


@pytest.mark.parametrize("attribute, needle", [
    ('<limit lower="-1" upper="1" effort="nan" velocity="1"/>', r"joint 'j1' <limit effort> = 'nan' must be finite"),
    ('<origin xyz="0 nan 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/>',
     r"joint 'j1' <origin xyz> = '0 nan 0' must be finite"),
    ('<origin xyz="0 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/>',
     r"joint 'j1' <origin xyz> = '0 0' must hold 3 numbers"),
])
def test_joint_numbers_are_checked_with_the_joint_named(tmp_path, attribute, needle):
    joint = ('<joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>'
             f'{attribute}</joint>')
    with pytest.raises(InvalidURDFError, match=needle):
        load_robot(one_joint_urdf(tmp_path, inertial(), joint=joint))


def test_massless_link_with_rotational_inertia_is_a_valid_body(tmp_path):
    # Before: refused ("has no inertia and carries no massive link").
    robot = load_robot(one_joint_urdf(tmp_path, inertial(mass="0", ixx="0.1", iyy="0.1", izz="0.2")))
    np.testing.assert_allclose(dynamics.mass_matrix(robot, [0.0]), [[0.2]])


def test_thin_rod_and_point_mass_are_valid_bodies(tmp_path):
    rod = load_robot(one_joint_urdf(tmp_path, inertial(ixx="0", iyy="0.5", izz="0.5", origin='<origin xyz="1 0 0"/>')))
    assert dynamics.mass_matrix(rod, [0.0])[0, 0] == pytest.approx(1.5)
    point = load_robot(one_joint_urdf(tmp_path, inertial(ixx="0", iyy="0", izz="0", origin='<origin xyz="1 0 0"/>')))
    assert dynamics.mass_matrix(point, [0.0])[0, 0] == pytest.approx(1.0)


@pytest.mark.parametrize("kind, link_inertial", [
    ("revolute", inertial(ixx="0", iyy="0", izz="0")),  # a point mass on the joint axis
    ("prismatic", inertial(mass="0")),  # inertia alone does not resist a translation
])
def test_a_singular_mass_matrix_is_refused_naming_the_joint(tmp_path, kind, link_inertial):
    with pytest.raises(InvalidURDFError, match=r"M\(q\) at the neutral configuration is singular.*joint 'j1'.*'l1'"):
        load_robot(one_joint_urdf(tmp_path, link_inertial, kind=kind))


def test_placeholder_inertia_negligible_next_to_the_robot_is_accepted():
    anymal = load_robot("anymal")  # its base link holds 1e-6 in all six inertia entries
    assert anymal.nv == 18


def test_pinocchio_models_are_checked_too(planar):
    model = planar.model.copy()
    inertia = model.inertias[1]
    inertia.inertia = np.diag([1.0, 1.0, -5.0])
    model.inertias[1] = inertia
    with pytest.raises(RobotLoadError, match=r"link 'link1' \(body of joint 'joint1'\).*positive semi-definite"):
        planar.with_model(model, "broken")
    with pytest.raises(InvalidURDFError, match="link 'link1'"):
        check_model_physics(model, "model")


# ----------------------------------------------------------------------------- helpers


def test_validation_helpers():
    assert as_int(np.int64(3), "n", minimum=1) == 3
    for bad in (2.5, 2.0, True, "3", None):
        with pytest.raises(ParameterError, match="n must be an integer"):
            as_int(bad, "n")
    with pytest.raises(ProblemError, match="n must be an integer >= 1, got 0"):
        as_int(0, "n", minimum=1, error=ProblemError)
    for bad, needle in (("0.1", "must be a number"), (True, "must be a number"), (np.nan, "must be finite"),
                        ([1.0, 2.0], "must be a number")):
        with pytest.raises(ParameterError, match=f"dt {needle}"):
            as_finite(bad, "dt")
    with pytest.raises(ParameterError, match="dt must be a positive number, got 0.0"):
        as_positive(0, "dt")
    np.testing.assert_array_equal(as_per_component(2.0, 3, "w"), [2.0, 2.0, 2.0])
    np.testing.assert_array_equal(as_per_component([-np.inf, 1.0], 2, "lo", allow_inf=True), [-np.inf, 1.0])
    with pytest.raises(DimensionError, match="lo must be finite"):
        as_per_component([-np.inf, 1.0], 2, "lo")
    assert as_rows([1.0, 2.0], 2, "u").shape == (1, 2) and as_rows([1.0, 2.0], 1, "u").shape == (2, 1)
    with pytest.raises(DimensionError, match=r"u must have shape \(N, 2\), got \(3, 3\)"):
        as_rows(np.zeros((3, 3)), 2, "u")
    with pytest.raises(DimensionError, match=r"q must have shape \(2,\), got \(3, 1\)"):
        check_symbolic_size(ca.SX.sym("q", 3), 2, "q")


# ----------------------------------------------------------------------------- toolkit


@pytest.mark.parametrize("kwargs, error, needle", [
    # Before: substeps=2.5 integrated int(2.5) * 0.1 / 2.5 = 0.08 s per 0.1 s period.
    (dict(substeps=2.5), ParameterError, r"Plant.substeps must be an integer >= 1, got 2.5"),
    (dict(substeps=0), ParameterError, r"Plant.substeps must be an integer >= 1, got 0"),
    # Before: NumPy's "expected non-negative integer" (ValueError).
    (dict(seed=-1), ParameterError, r"Plant.seed must be an integer >= 0, got -1"),
    (dict(seed=1.5), ParameterError, r"Plant.seed must be an integer"),
    (dict(dt="0.1"), ParameterError, r"Plant.dt \(s\) must be a number"),
    (dict(dt=0.0), ParameterError, r"Plant.dt \(s\) must be a positive number"),
    (dict(rtol=np.nan), ParameterError, r"Plant.rtol must be finite"),
    # Before: NumPy broadcast errors (at construction or in the first step).
    (dict(noise_std=[0.1, 0.1, 0.1]), DimensionError, r"Plant.noise_std .* shape \(4,\), got \(3,\)"),
    (dict(friction=dynamics.JointFriction(viscous=[1.0, 2.0, 3.0])), DimensionError,
     r"JointFriction.viscous .* shape \(2,\), got \(3,\)"),
    (dict(friction=3.0), ParameterError, r"friction must be a toolkit.dynamics.JointFriction"),
    # Before: accepted; each period then took a billion RK4 steps (no end), or the noise overflowed.
    (dict(substeps=10**9), ParameterError, r"Plant.substeps \(RK4 steps per period\) would be 1e\+09, above the "
                                           r"limit of 1e\+04"),
    (dict(noise_std=1e308), ParameterError, r"Plant.noise_std must be a standard deviation in \[0, 1000\]"),
])
def test_bad_plants_are_refused(planar, kwargs, error, needle):
    kwargs = {"dt": 0.1, **kwargs}
    with pytest.raises(error, match=needle):
        Plant(planar, **kwargs)


def test_plant_needs_a_robot():
    with pytest.raises(ParameterError, match="Plant.robot must be a toolkit.robot.Robot"):
        Plant("planar_2dof", 0.1)


def test_integer_substeps_integrate_the_whole_period(planar):
    a, b = Plant(planar, 0.1, substeps=2), Plant(planar, 0.1, substeps=np.int64(2))
    for p in (a, b):
        p.reset([0.0, 0.0, 1.0, 0.0])
        p.make_step([0.0, 0.0])
        assert p.t == pytest.approx(0.1)
    np.testing.assert_array_equal(a.x, b.x)


@pytest.mark.parametrize("call, needle", [
    (lambda r: dynamics.gravity(r, ca.SX.sym("q", 3)), r"q must have shape \(2,\), got \(3, 1\)"),
    (lambda r: dynamics.mass_matrix(r, ca.MX.sym("q", 1)), r"q must have shape \(2,\), got \(1, 1\)"),
    (lambda r: dynamics.forward_dynamics(r, ca.SX.sym("q", 2), ca.SX.sym("v", 3), [0, 0]),
     r"v must have shape \(2,\), got \(3, 1\)"),
    (lambda r: dynamics.forward_dynamics(r, ca.SX.sym("q", 2), ca.SX.sym("v", 2), [0, 0, 0]),
     r"tau must have shape \(2,\), got \(3,\)"),
    (lambda r: dynamics.inverse_dynamics(r, ca.SX.sym("q", 2), ca.SX.sym("v", 2), ca.SX.sym("a", 4)),
     r"a must have shape \(2,\), got \(4, 1\)"),
    (lambda r: dynamics.nonlinear_effects(r, ca.SX.sym("q", 2), ca.SX.sym("v", 1)), r"v must have shape \(2,\)"),
    (lambda r: dynamics.coriolis_matrix(r, ca.SX.sym("q", 3), ca.SX.sym("v", 2)), r"q must have shape \(2,\)"),
    (lambda r: dynamics.state_derivative(r, ca.SX.sym("x", 3), ca.SX.sym("u", 2)), r"x must have shape \(4,\)"),
    (lambda r: dynamics.kinetic_energy(r, ca.SX.sym("q", 2), ca.SX.sym("v", 3)), r"v must have shape \(2,\)"),
    (lambda r: dynamics.frame_placement(r, ca.SX.sym("q", 3), "link2"), r"q must have shape \(2,\)"),
    (lambda r: dynamics.difference(r, ca.SX.sym("q0", 2), ca.SX.sym("q1", 3)), r"q1 must have shape \(2,\)"),
    # numeric: v and a checked before friction is evaluated on them
    (lambda r: dynamics.forward_dynamics(r, [0, 0], [0, 0, 0], [0, 0], friction=dynamics.JointFriction(1.0)),
     r"v must have shape \(2,\)"),
    (lambda r: dynamics.inverse_dynamics(r, [0, 0], [0, 0], [0, 0, 0]), r"a must have shape \(2,\)"),
    (lambda r: dynamics.state_derivative(r, [0, 0, 0, 0], [0, 0, 0]), r"tau must have shape \(2,\)"),
    (lambda r: dynamics.difference(r, [0, 0], [0, 0, 0]), r"q1 must have shape \(2,\)"),
])
def test_dynamics_refuse_wrong_sizes_before_casadi(planar, call, needle):
    # Before (symbolic): CasADi's "Error in Function::call for 'aba'" naming no argument.
    with pytest.raises(DimensionError, match=needle):
        call(planar)


def test_symbolic_dynamics_still_accept_rows_and_columns(planar):
    assert dynamics.mass_matrix(planar, ca.SX.sym("q", 2)).shape == (2, 2)
    assert dynamics.forward_dynamics(planar, ca.SX.sym("q", 2), np.zeros(2), ca.SX.sym("t", 1, 2).T).shape == (2, 1)


class _Clock:
    def __init__(self, dt):
        self.dt = dt

    def reset(self):
        pass

    def make_step(self, y):
        return np.zeros(2)


def test_loop_and_replay_validate_their_numbers(planar):
    plant = Plant(planar, 0.1)
    with pytest.raises(ParameterError, match="steps must be an integer >= 0, got 2.5"):
        run_loop(_Clock(0.1), plant, np.zeros(4), 2.5)
    with pytest.raises(ParameterError, match=r"controller.dt \(s\) must be finite"):
        run_loop(_Clock(np.nan), plant, np.zeros(4), 2)
    with pytest.raises(ParameterError, match=r"controller.dt = 0.1 s differs from the plant's dt = 0.01 s"):
        run_loop(_Clock(0.1), Plant(planar, 0.01), np.zeros(4), 2)
    with pytest.raises(ParameterError, match=r"dt \(s\) must be a scalar or have shape \(3,\)"):
        replay(plant, np.zeros(4), np.zeros((3, 2)), [0.1, 0.1])
    with pytest.raises(DimensionError, match="u contains NaN"):
        replay(plant, np.zeros(4), [[0.0, np.nan]])


# ----------------------------------------------------------------------------- mpc


@pytest.fixture(scope="module")
def lqr(planar):
    return seed_problem("lqr", robot=planar, steps=10)


@pytest.fixture(scope="module")
def ocp(lqr):
    return OCPSolver(lqr, "ipopt", compile=False)


@pytest.mark.parametrize("kwargs, needle", [
    # Before: 'Solve_Succeeded' at 121.8 (cost_scale=-1, a maximisation) and 66.8 (0).
    (dict(cost_scale=-1.0), "cost_scale must be a positive number, got -1.0"),
    (dict(cost_scale=0.0), "cost_scale must be a positive number, got 0.0"),
    (dict(cost_scale=np.nan), "cost_scale must be finite"),
    # Before: CasADi "Error in Function::call for 'J'".
    (dict(x_target=[0.0, 0.0, 0.0]), r"x_target must have shape \(4,\), got \(3,\)"),
    (dict(warm_start=np.zeros(3)), r"warm_start \(decision vector\) must have shape \(64,\), got \(3,\)"),
    # Before: IPOPT ran to 'Invalid_Number_Detected'.
    (dict(x_target=[0.0, 0.0, 0.0, np.nan]), "x_target contains NaN"),
    (dict(x_init=[0.0, 0.0, 0.0]), r"x_init must have shape \(4,\), got \(3,\)"),
])
def test_solve_refuses_bad_numbers(ocp, kwargs, needle):
    with pytest.raises(ProblemError, match=needle):
        ocp.solve(**kwargs)


def test_solve_with_a_positive_cost_scale_finds_the_optimum(ocp):
    ref = ocp.solve()
    scaled = ocp.solve(cost_scale=3.0 * ref.extra["cost_scale"])
    assert scaled.success and scaled.cost == pytest.approx(ref.cost, rel=1e-5)


@pytest.mark.parametrize("kwargs, needle", [
    (dict(tol=np.nan), "tol must be finite"),  # before: accepted, handed to IPOPT
    (dict(tol=-1.0), "tol must be a positive number"),  # before: a 20-line CasADi error
    (dict(max_iter=2.5), "max_iter must be an integer >= 1, got 2.5"),  # before: truncated to 2
    (dict(max_iter=0), "max_iter must be an integer >= 1, got 0"),
    (dict(replay_substeps=0), "replay_substeps must be an integer >= 1, got 0"),
])
def test_solver_options_are_validated(lqr, kwargs, needle):
    with pytest.raises(ProblemError, match=needle):
        OCPSolver(lqr, "ipopt", compile=False, **kwargs)


def test_problem_numbers_are_validated(lqr, planar):
    with pytest.raises(ProblemError, match="horizon must be a number, got '3'"):  # before: NumPy TypeError
        lqr.with_(horizon="3")
    with pytest.raises(ProblemError, match="horizon must be finite"):
        lqr.with_(horizon=np.inf)
    with pytest.raises(ProblemError, match="substeps must be an integer >= 1, got 1.5"):
        lqr.with_(substeps=1.5)
    with pytest.raises(ProblemError, match=r"x_init must have shape \(4,\)"):
        initial_guess(lqr, "interpolation", [0.0, 0.0])
    with pytest.raises(ProblemError, match="OptimalControlProblem, got str"):
        OCPSolver("lqr")


@pytest.mark.parametrize("weight", [-1.0, np.nan])
def test_negative_or_nan_terminal_weight_is_refused(lqr, weight):
    # Before (the issue): terminal_weight=-1 'succeeded' with cost -54.65.
    with pytest.raises(ProblemError, match="terminal_weight must be finite and >= 0"):
        lqr.with_(terminal="cost", terminal_weight=weight)


@pytest.mark.parametrize("limit", [dict(v_max=np.nan), dict(q_min=[np.nan, 0.0]), dict(q_max=np.nan),
                                   dict(u_max=[1.0, np.nan])])
def test_nan_limits_are_refused_by_name(planar, limit):
    (name,) = limit
    with pytest.raises(ProblemError, match=f"{name} must not contain NaN"):
        robot_model(planar, **{"u_max": 1000.0, **limit})


def test_model_replay_and_holding_control_check_shapes(lqr):
    m = lqr.model
    cases = [
        (lambda: m.replay(np.zeros(4), np.zeros((5, 3)), 0.1), r"u \(N m\) must have shape \(N, 2\), got \(5, 3\)"),
        (lambda: m.replay(np.zeros(3), np.zeros((5, 2)), 0.1), r"x0 must have shape \(4,\), got \(3,\)"),
        (lambda: m.replay(np.zeros(4), np.zeros((5, 2)), [0.1, 0.2]), r"dt \(s\) must be a scalar or have shape \(5,\)"),
        (lambda: m.replay(np.zeros(4), np.zeros((5, 2)), -0.1), "dt must be positive hold times"),
        (lambda: m.replay(np.zeros(4), np.zeros((5, 2)), 0.1, substeps=2.5), "substeps must be an integer >= 1"),
        (lambda: m.holding_control(np.zeros(3)), r"q must have shape \(2,\), got \(3,\)"),
    ]
    for call, needle in cases:  # before: CasADi Function::call errors, NumPy broadcast errors, or silence
        with pytest.raises(ProblemError, match=needle):
            call()
    assert m.replay(np.zeros(4), np.zeros((0, 2)), 0.1).shape == (1, 4)


@pytest.mark.parametrize("call, needle", [
    (lambda r: seed_mpc_problem(r, sampling=0), r"sampling \(s\) must be a positive number, got 0"),
    (lambda r: seed_mpc_problem(r, horizon=np.nan), r"horizon \(s\) must be finite, got nan"),
    (lambda r: seed_mpc_problem(r, horizon="1"), r"horizon \(s\) must be a number"),
    # Before: silently 3 intervals of 0.333 s, a controller that is not sampled at 0.3 s.
    (lambda r: seed_mpc_problem(r, horizon=1.0, sampling=0.3), r"whole number of sampling periods"),
    # Before: "horizon must be a positive number of seconds, got 0" (names the wrong parameter).
    (lambda r: joint_space_mpc_problem(r, sampling=0), r"sampling \(s\) must be a positive number, got 0"),
    (lambda r: joint_space_mpc_problem(r, sampling=np.nan), r"sampling \(s\) must be finite"),
    (lambda r: joint_space_mpc_problem(r, horizon=1.0, sampling=0.3),
     r"horizon \(1 s\) must be a whole number of sampling periods \(0.3 s\)"),
    (lambda r: joint_space_mpc_problem(r, steps=20), r"takes horizon \(s\) and sampling \(s\), not steps=20"),
    (lambda r: joint_space_mpc_problem(r, u_max=[1.0, 2.0, 3.0]), r"u_max must be a scalar or have shape \(2,\)"),
    (lambda r: joint_space_mpc_problem("planar_2dof"), "robot must be a toolkit.robot.Robot"),
])
def test_mpc_presets_validate_sampling_and_horizon(planar, call, needle):
    with pytest.raises(ProblemError, match=needle):
        call(planar)


@pytest.fixture(scope="module")
def nmpc(planar):
    return NMPC(seed_mpc_problem(planar, horizon=0.3, sampling=0.1), compile=False)


@pytest.mark.parametrize("y, needle", [
    (np.zeros(3), r"the measured state y must have shape \(4,\), got \(3,\)"),  # before: CasADi Function::call
    (np.array([0.0, 0.0, np.nan, 0.0]), "the measured state y contains NaN"),
])
def test_nmpc_make_step_checks_the_measurement(nmpc, y, needle):
    with pytest.raises(ProblemError, match=needle):
        nmpc.make_step(y)


def test_closed_loop_refuses_a_plant_sampled_at_another_rate(nmpc, planar):
    with pytest.raises(ParameterError, match=r"controller.dt = 0.1 s differs from the plant's dt = 0.01 s"):
        run_closed_loop(nmpc, Plant(planar, 0.01), nmpc.problem.x0, 0.1)


# ----------------------------------------------------------------------------- sizes and magnitudes


def test_a_count_beyond_its_limit_names_the_size_and_the_memory():
    assert check_count(3.0, 10, "frames") == 3
    with pytest.raises(ParameterError, match=r"frames would be 2e\+09 \(about 16 GB\), above the limit of 1e\+07: "
                                             r"lower --fps"):
        check_count(2e9, 10**7, "frames", bytes_each=8.0, advice="lower --fps")
    with pytest.raises(ParameterError, match=r"frames would be beyond 1e308"):
        check_count(np.inf, 10**7, "frames")
    # Before: OverflowError (int of an infinite count) or a billion-period run.
    with pytest.raises(ParameterError, match=r"--duration = 1e\+308 s in sampling periods of 0.1 s would be beyond "
                                             r"1e308, above the limit of 1e\+07"):
        as_periods(1e308, 0.1, "--duration")
    with pytest.raises(ParameterError, match=r"1e\+299"):
        as_periods(0.1, 1e-300, "--duration")
    assert as_periods(2.0, 0.1, "--duration") == 20


def test_every_error_above_is_a_pinmpc_error():
    for cls in (ProblemError, DimensionError, ParameterError, InvalidURDFError):
        assert issubclass(cls, PinmpcError)
