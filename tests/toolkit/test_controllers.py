"""Computed-torque family (seed 000 eqs. 3, 6, 7), reference trajectories, closed-loop harness."""

import json

import numpy as np
import pinocchio as pin
import pytest

from toolkit import dynamics
from toolkit.controllers import (
    CONTROLLERS,
    ComputedTorque,
    Gains,
    LowSpeed,
    NewtonEuler,
    PDGravity,
    critically_damped_error,
    make_controller,
)
from toolkit.cost_study import chain_robot
from toolkit.dynamics import JointFriction
from toolkit.exceptions import DimensionError, ParameterError, PinmpcError
from toolkit.simulation import (
    TrackingExperiment,
    mismatched_robot,
    plot_results,
    run_tracking_experiment,
    simulate_closed_loop,
    summary_table,
)
from toolkit.trajectories import (
    PeriodicTrajectory,
    QuinticTrajectory,
    quintic_time_law,
    sample_trajectory,
)

# ----------------------------------------------------------------------------- helpers


def cartesian_robot(masses=(3.0, 2.0, 1.5)):
    """PX-PY-PZ gantry: M is diagonal and constant, C = 0, G = (0, 0, m_z g)."""
    model = pin.Model()
    parent = 0
    for name, joint, m in zip("xyz", (pin.JointModelPX(), pin.JointModelPY(), pin.JointModelPZ()), masses):
        parent = model.addJoint(parent, joint, pin.SE3.Identity(), f"slide_{name}")
        model.appendBodyToJoint(parent, pin.Inertia(m, np.zeros(3), 0.01 * np.eye(3)), pin.SE3.Identity())
    model.gravity = pin.Motion(np.array([0.0, 0.0, -9.81]), np.zeros(3))
    return chain_robot(model, "gantry")


def pendulum_robot():
    """One revolute joint about x with an offset mass under gravity: M constant, C = 0, G ≠ 0."""
    model = pin.Model()
    j = model.addJoint(0, pin.JointModelRX(), pin.SE3.Identity(), "hinge")
    model.appendBodyToJoint(j, pin.Inertia(2.0, np.array([0.0, 0.3, 0.1]), np.diag([0.02, 0.03, 0.04])),
                            pin.SE3.Identity())
    model.gravity = pin.Motion(np.array([0.0, 0.0, -9.81]), np.zeros(3))
    return chain_robot(model, "pendulum")


def planar_reference():
    # hanging arm, moderate motion: no torque limit is reached
    return QuinticTrajectory([-np.pi / 2, 0.0], [-0.8, 0.7], 1.5)


def ur5_reference():
    q0 = np.array([0.0, -1.2, 1.0, -0.5, 0.4, 0.0])
    return QuinticTrajectory(q0, q0 + np.array([0.4, -0.3, 0.5, 0.3, -0.4, 0.6]), 1.0)


# ----------------------------------------------------------------------------- trajectories


def test_quintic_rest_to_rest_and_derivatives():
    traj = QuinticTrajectory([0.0, 1.0], [2.0, -1.0], 2.0, t0=0.5)
    start, end = traj.sample(0.5), traj.sample(2.5)
    np.testing.assert_allclose(start.q, [0.0, 1.0], atol=1e-15)
    np.testing.assert_allclose(end.q, [2.0, -1.0], atol=1e-15)
    for s in (start, end, traj.sample(0.0), traj.sample(5.0)):
        np.testing.assert_allclose(s.v, 0.0, atol=1e-15)
        np.testing.assert_allclose(s.a, 0.0, atol=1e-12)
    h = 1e-6
    for t in (0.7, 1.3, 2.2):
        lo, mid, hi = traj.sample(t - h), traj.sample(t), traj.sample(t + h)
        np.testing.assert_allclose((hi.q - lo.q) / (2 * h), mid.v, rtol=1e-7, atol=1e-8)
        np.testing.assert_allclose((hi.v - lo.v) / (2 * h), mid.a, rtol=1e-6, atol=1e-6)
    # peak speed 15/8 Δ/T at mid-time, peak acceleration 10/√3 Δ/T² at τ = 1/2 ∓ √3/6
    np.testing.assert_allclose(np.abs(traj.sample(1.5).v), traj.peak_velocity, rtol=1e-12)
    t_peak = 0.5 + 2.0 * (0.5 - np.sqrt(3) / 6)
    np.testing.assert_allclose(np.abs(traj.sample(t_peak).a), traj.peak_acceleration, rtol=1e-9)


def test_quintic_time_law_is_monotone_and_smooth():
    tau = np.linspace(0, 1, 101)
    s, ds, dds = quintic_time_law(tau)
    assert s[0] == 0 and s[-1] == 1
    assert np.all(np.diff(s) > 0)
    assert ds[0] == ds[-1] == 0 and dds[0] == dds[-1] == 0


def test_periodic_with_ramp_starts_at_rest_and_derivatives():
    ref = PeriodicTrajectory([0.1, -0.2], [0.3, 0.5], [0.5, 1.5], phase=[0.2, 1.0], ramp=0.8)
    s0 = ref.sample(0.0)
    np.testing.assert_allclose(s0.q, [0.1, -0.2])
    np.testing.assert_allclose(s0.v, 0.0, atol=1e-15)
    h = 1e-6
    for t in (0.3, 0.79, 1.7):
        lo, mid, hi = ref.sample(t - h), ref.sample(t), ref.sample(t + h)
        np.testing.assert_allclose((hi.q - lo.q) / (2 * h), mid.v, rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose((hi.v - lo.v) / (2 * h), mid.a, rtol=1e-5, atol=1e-5)
    # after the ramp: the plain sinusoid
    t = 2.3
    w = 2 * np.pi * np.array([0.5, 1.5])
    np.testing.assert_allclose(ref.sample(t).q, [0.1, -0.2] + np.array([0.3, 0.5]) * np.sin(w * t + [0.2, 1.0]))
    traj = sample_trajectory(ref, np.linspace(0, 1, 11))
    assert traj.q.shape == (11, 2) and traj.a.shape == (11, 2)
    json.dumps(traj.to_dict())


# ----------------------------------------------------------------------------- the laws


def test_gains_critically_damped():
    g = Gains.critically_damped([2.0, 5.0], 2)
    np.testing.assert_allclose(g.kp, [4.0, 25.0])
    np.testing.assert_allclose(g.kv, [4.0, 10.0])
    np.testing.assert_allclose(g.damping_ratio, 1.0)
    np.testing.assert_allclose(g.natural_frequency, [2.0, 5.0])


@pytest.mark.parametrize("name", ["planar", "ur5"])
def test_eq3_equals_eq7_with_perfect_model(name, request, rng):
    robot = request.getfixturevalue(name)
    ref = planar_reference() if name == "planar" else ur5_reference()
    ctc, ne = ComputedTorque(robot, ref, 7.0), NewtonEuler(robot, ref, 7.0)
    for _ in range(5):
        t = rng.uniform(0, 1.5)
        q, v = robot.random_configuration(rng), rng.uniform(-2, 2, robot.nv)
        tau3, tau7 = ctc.torque(t, q, v)[0], ne.torque(t, q, v)[0]
        np.testing.assert_allclose(tau3, tau7, rtol=1e-10, atol=1e-9)


@pytest.mark.parametrize("make_robot", [cartesian_robot, pendulum_robot])
def test_eq6_equals_eq3_when_C_is_zero_and_M_diagonal(make_robot, rng):
    robot = make_robot()
    n = robot.nv
    ref = QuinticTrajectory(np.zeros(n), rng.uniform(-1, 1, n), 1.0)
    ctc, low = ComputedTorque(robot, ref, 6.0), LowSpeed(robot, ref, 6.0)
    for _ in range(5):
        t, q, v = rng.uniform(0, 1), rng.uniform(-1, 1, n), rng.uniform(-2, 2, n)
        M = dynamics.mass_matrix(robot, q)
        # the case the seed describes: no velocity coupling, diagonal inertia
        np.testing.assert_allclose(M, np.diag(np.diag(M)), atol=1e-14)
        np.testing.assert_allclose(dynamics.coriolis_matrix(robot, q, v), 0.0, atol=1e-14)
        np.testing.assert_allclose(low.torque(t, q, v)[0], ctc.torque(t, q, v)[0], rtol=1e-12, atol=1e-12)


def test_eq6_differs_from_eq3_on_a_coupled_arm(planar):
    ref = planar_reference()
    q, v = np.array([-1.0, 0.9]), np.array([1.5, -2.0])
    tau3 = ComputedTorque(planar, ref, 6.0).torque(0.7, q, v)[0]
    tau6 = LowSpeed(planar, ref, 6.0).torque(0.7, q, v)[0]
    assert np.max(np.abs(tau3 - tau6)) > 1.0  # N m: the dropped coupling is not negligible here


def test_pd_gravity_law_and_default_inertia(planar):
    ref = planar_reference()
    pd = PDGravity(planar, ref, 5.0)
    np.testing.assert_allclose(pd.inertia, np.diag(dynamics.mass_matrix(planar, ref.sample(0).q)))
    q, v = np.array([-1.4, 0.2]), np.array([0.3, -0.1])
    s = ref.sample(0.4)
    expected = pd.inertia * (25.0 * (s.q - q) + 10.0 * (s.v - v)) + dynamics.gravity(planar, q)
    np.testing.assert_allclose(pd.torque(0.4, q, v)[0], expected, rtol=1e-12)


# ----------------------------------------------------------------------------- closed loop


@pytest.mark.parametrize("name", ["planar", "ur5"])
def test_ctc_error_dynamics_match_the_critically_damped_response(name, request):
    """Perfect model: ë + K_v ė + K_p e = 0, so e(t) = (e0 + (ė0 + ω e0) t) e^{−ωt} per joint."""
    robot = request.getfixturevalue(name)
    ref = planar_reference() if name == "planar" else ur5_reference()
    n = robot.nv
    omega = np.linspace(4.0, 9.0, n)
    e_q = np.linspace(0.08, -0.05, n)  # q(0) − q_d(0)
    e_v = np.linspace(-0.3, 0.2, n)  # q̇(0) − q̇_d(0)
    scenario = TrackingExperiment(robot, duration=1.2, dt=0.01, zero_order_hold=False, substeps=4,
                        initial_error=e_q, v0=ref.sample(0).v + e_v)
    res = simulate_closed_loop(scenario, ComputedTorque(robot, ref, omega))
    analytic = critically_damped_error(res.t, -e_q, -e_v, omega)
    assert np.max(np.abs(analytic)) > 0.04  # a response worth comparing
    np.testing.assert_allclose(res.error, analytic, atol=1e-7)


def test_ctc_error_dynamics_with_the_adaptive_integrator(planar):
    ref = planar_reference()
    scenario = TrackingExperiment(planar, duration=0.8, dt=0.02, zero_order_hold=False, integrator="adaptive",
                        initial_error=[0.05, -0.1])
    res = simulate_closed_loop(scenario, NewtonEuler(planar, ref, 8.0))
    analytic = critically_damped_error(res.t, [-0.05, 0.1], [0.0, 0.0], 8.0)
    np.testing.assert_allclose(res.error, analytic, atol=1e-8)


def test_sampled_ctc_error_is_first_order_in_the_control_period(planar):
    ref = planar_reference()
    errs = []
    for dt in (4e-3, 2e-3):
        scenario = TrackingExperiment(planar, duration=1.5, dt=dt, substeps=1)
        errs.append(simulate_closed_loop(scenario, ComputedTorque(planar, ref, 8.0)).max_error)
    assert 1.6 < errs[0] / errs[1] < 2.4


def test_pd_gravity_holds_a_static_pose(planar):
    q_star = np.array([-1.0, 0.6])
    hold = QuinticTrajectory(q_star, q_star, 1.0)
    res = simulate_closed_loop(TrackingExperiment(planar, duration=1.0, dt=2e-3, substeps=2),
                               PDGravity(planar, hold, 6.0))
    np.testing.assert_allclose(res.error, 0.0, atol=1e-10)
    np.testing.assert_allclose(res.tau[-1], dynamics.gravity(planar, q_star), rtol=1e-9)
    # from a displaced start it returns to the pose (Takegaki-Arimoto)
    res = simulate_closed_loop(TrackingExperiment(planar, duration=3.0, dt=2e-3, substeps=2, initial_error=[0.1, -0.1]),
                               PDGravity(planar, hold, 6.0))
    assert res.final_error < 0.01 * 0.1


def test_torque_limits_are_respected_and_reported(planar):
    ref = planar_reference()
    limit = np.array([900.0, 300.0])
    ctrl = ComputedTorque(planar, ref, 10.0, torque_limit=limit)
    res = simulate_closed_loop(TrackingExperiment(planar, duration=1.5, dt=2e-3, substeps=2, initial_error=0.2), ctrl)
    assert np.all(np.abs(res.tau) <= limit + 1e-12)
    assert res.saturated.any() and ctrl.saturated_steps > 0
    assert 0 < res.saturation_fraction < 1
    np.testing.assert_allclose(np.abs(res.tau[res.saturated]), np.broadcast_to(limit, res.tau.shape)[res.saturated])
    # the unclipped law exceeds the bound exactly where the clip is reported
    ctrl.reset()
    ctrl.make_step(np.concatenate([res.q[0], res.v[0]]))  # at the controller's t = 0
    np.testing.assert_array_equal(ctrl.last_saturated, np.abs(ctrl.last_unclipped) > limit)


def test_model_effort_limits(ur5):
    ctrl = make_controller("newton-euler", ur5, ur5_reference(), 10.0, torque_limit="model")
    np.testing.assert_allclose(ctrl.torque_limit, ur5.model.effortLimit)
    tau = ctrl.make_step(np.concatenate([ur5_reference().sample(0).q + 2.0, np.zeros(6)]))
    assert np.all(np.abs(tau) <= ur5.model.effortLimit)
    assert ctrl.last_saturated.any()


def test_mismatched_model_scales_the_dynamics(planar, rng):
    heavy = mismatched_robot(planar, 0.25)
    q = rng.uniform(-3, 3, 2)
    np.testing.assert_allclose(dynamics.mass_matrix(heavy, q), 1.25 * dynamics.mass_matrix(planar, q), rtol=1e-12)
    np.testing.assert_allclose(dynamics.gravity(heavy, q), 1.25 * dynamics.gravity(planar, q), rtol=1e-12)
    assert planar.model.armature[0] == 99.0  # the original is untouched
    random = mismatched_robot(planar, 0.2, rng=np.random.default_rng(3))
    ratio = np.diag(dynamics.mass_matrix(random, q)) / np.diag(dynamics.mass_matrix(planar, q))
    assert np.all((ratio > 0.8) & (ratio < 1.2)) and not np.allclose(ratio, ratio[0])


def test_mismatch_and_friction_degrade_ctc(planar):
    ref = planar_reference()
    scenario = TrackingExperiment(planar, duration=1.5, dt=2e-3, substeps=2)
    exact = simulate_closed_loop(scenario, ComputedTorque(planar, ref, 8.0)).rms_error
    wrong = simulate_closed_loop(scenario, ComputedTorque(mismatched_robot(planar, -0.3), ref, 8.0)).rms_error
    scenario.friction = JointFriction(viscous=30.0, coulomb=20.0)
    rough = simulate_closed_loop(scenario, ComputedTorque(planar, ref, 8.0)).rms_error
    assert wrong > 10 * exact and rough > 10 * exact


def test_run_scenario_compares_all_controllers_with_the_same_noise(planar, tmp_path):
    ref = planar_reference()
    scenario = TrackingExperiment(planar, duration=0.4, dt=4e-3, substeps=1, noise_std_q=1e-3, noise_std_v=1e-2, seed=7)
    controllers = [make_controller(n, planar, ref, 8.0) for n in CONTROLLERS]
    results = run_tracking_experiment(scenario, controllers)
    assert list(results) == list(CONTROLLERS)
    again = simulate_closed_loop(scenario, make_controller("ctc", planar, ref, 8.0))
    np.testing.assert_array_equal(again.q, results["ctc"].q)
    other = simulate_closed_loop(TrackingExperiment(planar, duration=0.4, dt=4e-3, substeps=1, noise_std_q=1e-3,
                                          noise_std_v=1e-2, seed=8), make_controller("ctc", planar, ref, 8.0))
    assert not np.allclose(other.q, again.q)
    rows = summary_table(results)
    assert {r["controller"] for r in rows} == set(CONTROLLERS)
    text = json.dumps(results["ctc"].to_dict())
    assert json.loads(text)["tau"][0] == pytest.approx(results["ctc"].tau[0].tolist())
    png = plot_results(results, tmp_path / "track.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# ----------------------------------------------------------------------------- one closed-loop vocabulary


def test_controllers_keep_their_own_clock(planar):
    ref = planar_reference()
    ctrl = ComputedTorque(planar, ref, 8.0, dt=0.01)
    rng = np.random.default_rng(1)
    for k in range(3):
        q, v = rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2)
        np.testing.assert_array_equal(ctrl.make_step(np.concatenate([q, v])), ctrl.torque(0.01 * k, q, v)[0])
    assert ctrl.t == pytest.approx(0.03) and [r.t for r in ctrl.records] == pytest.approx([0.0, 0.01, 0.02])
    ctrl.reset()
    assert ctrl.t == 0.0 and ctrl.records == [] and ctrl.steps == 0


def test_plants_controllers_and_models_follow_the_protocols(planar):
    from mpc.nlp.nmpc import NMPC
    from mpc.presets.problems import seed_mpc_problem
    from toolkit.control_laws import RobotDynamics
    from toolkit.pgk6 import TreePlant, load_pgk6
    from toolkit.pgk6.control import PlatformDynamics, make_platform_controller
    from toolkit.plant import Plant
    from toolkit.protocols import ControllerProtocol, DynamicsProtocol, PlantProtocol

    pgk6 = load_pgk6()
    assert isinstance(Plant(planar, 0.01), PlantProtocol) and isinstance(TreePlant(pgk6, 0.01), PlantProtocol)
    ref = planar_reference()
    for ctrl in [make_controller(n, planar, ref) for n in CONTROLLERS] + [NMPC(seed_mpc_problem(planar))]:
        assert isinstance(ctrl, ControllerProtocol)
    assert isinstance(RobotDynamics(planar), DynamicsProtocol) and isinstance(PlatformDynamics(pgk6), DynamicsProtocol)
    platform = make_platform_controller("ctc", pgk6, PeriodicTrajectory(pgk6.home, 0.01, 0.5))
    assert isinstance(platform, ComputedTorque) and platform.robot is pgk6


def test_one_replay_serves_every_plant(planar):
    from toolkit.loop import replay as replay_on
    from toolkit.plant import Plant, replay_on_robot

    u = np.array([[300.0, 50.0], [-200.0, 10.0], [0.0, 0.0]])
    x0 = np.array([-1.0, 0.5, 0.0, 0.0])
    xs = replay_on(Plant(planar, 0.05, substeps=10), x0, u, [0.05, 0.02, 0.05])
    np.testing.assert_array_equal(xs, replay_on_robot(planar, x0, u, [0.05, 0.02, 0.05], substeps=10))
    assert xs.shape == (4, 4) and not np.allclose(xs[1], xs[0])


def test_one_closed_loop_serves_computed_torque_and_the_mpc_layer(planar):
    from mpc.control.closed_loop import run_closed_loop
    from toolkit.loop import run_loop
    from toolkit.plant import Plant

    ref = planar_reference()
    scenario = TrackingExperiment(planar, duration=0.2, dt=4e-3, substeps=2, initial_error=0.05)
    tracked = simulate_closed_loop(scenario, ComputedTorque(planar, ref, 8.0))
    ctrl = ComputedTorque(planar, ref, 8.0, dt=4e-3)
    x0 = np.concatenate(scenario.initial_state(ctrl))
    res = run_closed_loop(ctrl, Plant(planar, 4e-3, substeps=2), x0, 0.2)
    np.testing.assert_array_equal(res.x[:, :2], tracked.q)
    np.testing.assert_array_equal(res.u, tracked.tau[:-1])
    assert np.isnan(res.cost) and np.all(res.step_success) and len(res.step_solve_time_s) == 50
    s = ref.sample(0.2)
    assert res.final_error == pytest.approx(np.linalg.norm(res.x[-1] - np.concatenate([s.q, s.v])))
    json.dumps(res.to_dict())
    with pytest.raises(ParameterError, match="dt"):  # a 1 ms controller on a 4 ms plant
        run_loop(ComputedTorque(planar, ref, 8.0), Plant(planar, 4e-3), x0, 10)


def test_with_model_gives_a_fresh_robot(planar):
    model = planar.model.copy()
    model.inertias[2] = pin.Inertia(2.0 * model.inertias[2].mass, np.array(model.inertias[2].lever),
                                    np.array(model.inertias[2].inertia))
    q = np.array([0.3, -0.4])
    before = dynamics.mass_matrix(planar, q)  # fills planar's cached Data
    heavy = planar.with_model(model, "heavy")
    assert heavy.name == "heavy" and heavy.model is model and heavy.data is not planar.data
    assert heavy.urdf_path == planar.urdf_path
    assert not np.allclose(dynamics.mass_matrix(heavy, q), before)
    np.testing.assert_array_equal(dynamics.mass_matrix(planar, q), before)


# ----------------------------------------------------------------------------- bad input


def test_controllers_need_a_vector_configuration(ur5_free_flyer):
    with pytest.raises(ParameterError):
        ComputedTorque(ur5_free_flyer, QuinticTrajectory(np.zeros(13), np.zeros(13), 1.0))


def test_bad_controller_inputs_raise_package_errors(planar):
    ref = planar_reference()
    with pytest.raises(DimensionError):
        ComputedTorque(planar, QuinticTrajectory([0.0], [1.0], 1.0))
    with pytest.raises(ParameterError):
        ComputedTorque(planar, ref, -3.0)
    with pytest.raises(DimensionError):
        ComputedTorque(planar, ref, [1.0, np.nan])
    with pytest.raises(ParameterError):
        ComputedTorque(planar, ref, torque_limit=-1.0)
    with pytest.raises(ParameterError):
        ComputedTorque(planar, ref, torque_limit="lots")
    with pytest.raises(ParameterError):
        make_controller("pid", planar, ref)
    with pytest.raises(ParameterError):
        ComputedTorque("planar_2dof", ref)
    with pytest.raises(ParameterError):
        ComputedTorque(planar, "not a reference")
    ctrl = ComputedTorque(planar, ref)
    with pytest.raises(DimensionError):
        ctrl.make_step([0.0, 0.0, 0.0])
    with pytest.raises(DimensionError):
        ctrl.make_step([np.nan, 0.0, 0.0, 0.0])
    with pytest.raises(DimensionError):
        ctrl.torque(0.0, [0.0, 0.0, 0.0], [0.0, 0.0])
    with pytest.raises(ParameterError):
        ctrl.torque(float("inf"), [0.0, 0.0], [0.0, 0.0])
    with pytest.raises(ParameterError):
        ComputedTorque(planar, ref, dt=0.0)
    with pytest.raises(ParameterError):
        Gains(kp=[1.0, 2.0], kv=[1.0, 0.0])


def test_bad_scenario_and_trajectory_inputs_raise_package_errors(planar):
    for kwargs in ({"duration": -1.0}, {"duration": 1.0, "dt": 0.0}, {"duration": 1.0, "substeps": 0},
                   {"duration": 1.0, "integrator": "euler"}, {"duration": 1.0, "noise_std_q": -1e-3},
                   {"duration": 1.0, "zero_order_hold": False, "noise_std_v": 0.1},
                   {"duration": 1.0, "initial_error": "big"}, {"duration": 1.0, "friction": 3.0}):
        with pytest.raises(ParameterError):
            TrackingExperiment(planar, **kwargs)
    with pytest.raises(ParameterError):
        mismatched_robot(planar, -1.5)
    with pytest.raises(ParameterError):
        QuinticTrajectory([0.0, 0.0], [1.0, 1.0], 0.0)
    with pytest.raises(DimensionError):
        QuinticTrajectory([0.0, 0.0], [1.0], 1.0)
    with pytest.raises(ParameterError):
        PeriodicTrajectory([0.0, 0.0], 0.1, -1.0)
    with pytest.raises(ParameterError):
        PeriodicTrajectory([0.0, 0.0], 0.1, 1.0, ramp=-1.0)
    with pytest.raises(PinmpcError):
        QuinticTrajectory([0.0], [1.0], 1.0).sample("soon")


# ----------------------------------------------------------------------------- CLI


def _parser():
    from pinmpc.cli import build_parser

    return build_parser()


def _exit_code(argv) -> int:
    from pinmpc.cli import main

    try:
        return main(argv)
    except SystemExit as exc:  # argparse's own refusals
        return int(exc.code)


def test_cli_track_writes_json_and_plot(tmp_path, capsys):
    out, png = tmp_path / "track.json", tmp_path / "track.png"
    args = _parser().parse_args(["track", "planar_2dof", "--controller", "all", "--q0", "-1.5708 0", "--qf",
                                 "-1.2 0.3", "--duration", "0.3", "--dt", "0.005", "--substeps", "1",
                                 "--friction", "5,1", "--mismatch", "0.1", "--json", str(out), "--plot", str(png)])
    assert args.func(args) == 0
    text = capsys.readouterr().out
    for name in CONTROLLERS:
        assert name in text
    data = json.loads(out.read_text())
    assert set(data["results"]) == set(CONTROLLERS)
    assert png.read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize("argv", [
    ["track", "planar_2dof", "--duration", "-1"],
    ["track", "planar_2dof", "--q0", "1 2 3"],
    ["track", "planar_2dof", "--friction", "1,2,3"],
    ["track", "planar_2dof", "--omega", "0"],
    ["track", "no_such_robot"],
])
def test_cli_track_bad_input_exits_2_with_one_line(argv, capsys):
    assert _exit_code(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "error" in err
