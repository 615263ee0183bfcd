"""The 6-PGK parallel robot: model, kinematics, closed-chain dynamics, control.

The reduced dynamics in platform coordinates must equal Pinocchio's own constraint
dynamics on the 24-DoF tree (numeric ``pin.constraintDynamics`` with CONTACT_3D
constraints and the bridge's symbolic one), keep the loops closed, and conserve energy.
"""

from __future__ import annotations

import dataclasses
import json
import re
import shutil
import tomllib

import numpy as np
import pinocchio as pin
import pytest
import tomli_w

from toolkit.controllers import critically_damped_error
from toolkit.exceptions import (
    DimensionError,
    ParameterError,
    PinmpcError,
    RobotLoadError,
)
from toolkit.integrators import simulate
from toolkit.pgk6 import (
    PGK6,
    Geometry,
    SingularityWarning,
    WorkspaceError,
    generate,
    load_geometry,
    load_pgk6,
    robot_geometry,
)
from toolkit.pgk6.control import (
    circle_tilt_reference,
    make_platform_controller,
    simulate_tracking,
)
from toolkit.robot import bundled_urdf_dir, load_robot

INITIAL_ERROR = np.array([0.01, -0.01, 0.01, *np.deg2rad([1.0, -1.0, 1.0])])
OMEGA = 10.0  # rad/s, natural frequency of the critically damped error


@pytest.fixture(scope="module")
def pgk6() -> PGK6:
    return load_pgk6()


@pytest.fixture(scope="module")
def states(pgk6):
    """Random feasible platform states (pose within ±0.1 m, ±10° of home) and forces."""
    rng = np.random.default_rng(2024)
    out = []
    for _ in range(6):
        qp = pgk6.random_pose(rng)
        out.append((qp, rng.uniform(-0.6, 0.6, 6), rng.uniform(-20.0, 80.0, 6)))
    return out


# -- model and generator -------------------------------------------------------------------------
def test_bundled_robot_is_the_24_dof_tree_with_18_constraints(pgk6):
    tree = load_robot("pgk6")
    assert tree.nq == tree.nv == 24
    assert len(tree.side_data["loop"]) == 6
    models = pgk6.constraint_models()
    assert sum(cm.residualSize() for cm in models) == 18  # 24 − 18 = 6 DoF
    assert tree.end_effector == "platform"
    np.testing.assert_allclose(tree.model.gravity.linear, [0.0, 0.0, -9.81])
    # The committed files are what the generator writes from the committed parameters.
    geometry = load_geometry()
    assert robot_geometry(tree) == geometry


_NUMBER = re.compile(r"-?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?")


def _same_up_to_rounding(got: str, committed: str) -> None:
    """The texts are equal, numbers within 1e-12 relative: the last digit of a generated angle
    depends on the CPU's BLAS kernel (OpenBLAS picks it at run time), not on the geometry."""
    assert _NUMBER.split(got) == _NUMBER.split(committed)
    np.testing.assert_allclose([float(x) for x in _NUMBER.findall(got)],
                               [float(x) for x in _NUMBER.findall(committed)], rtol=1e-12, atol=1e-15)


def test_committed_files_are_up_to_date(tmp_path):
    urdf, side = generate(bundled_urdf_dir() / "pgk6_geometry.toml", tmp_path)
    _same_up_to_rounding(urdf.read_text(), (bundled_urdf_dir() / "pgk6.urdf").read_text())
    _same_up_to_rounding(side.read_text(), (bundled_urdf_dir() / "pgk6.toml").read_text())


def test_changed_parameter_regenerates_a_consistent_robot(tmp_path, pgk6):
    geometry = load_geometry().replace(rod_length=0.7, platform_radius=0.25, platform_mass=10.0)
    urdf, _ = generate(geometry, tmp_path)
    robot = PGK6.load(urdf)
    assert robot_geometry(robot.tree) == geometry
    np.testing.assert_allclose(robot.ik(robot.home), geometry.home_slider_heights(), atol=1e-12)
    assert not np.allclose(robot.ik(robot.home), pgk6.ik(pgk6.home))
    assert robot.platform_mass == pytest.approx(10.0)
    assert [leg.length for leg in robot.legs] == [0.7] * 6
    # Closure and dynamics stay exact on the new geometry.
    qp = robot.home + np.array([0.03, -0.02, 0.05, 0.1, -0.05, 0.08])
    dq, tau = np.linspace(-0.3, 0.4, 6), np.full(6, 40.0)
    q, v = robot.tree_state(qp, dq)
    assert np.max(np.abs(robot.loop_residuals(q))) < 1e-12
    a_tree, _ = robot.tree_forward_dynamics(q, v, robot.tree_force(tau))
    np.testing.assert_allclose(robot.forward_dynamics(qp, dq, tau), a_tree[robot.platform_q], atol=1e-8)


def test_bad_geometry_and_mismatched_side_data_are_refused(tmp_path):
    with pytest.raises(ParameterError, match="rod 1 cannot reach"):
        load_geometry().replace(rod_length=0.3)
    with pytest.raises(ParameterError, match="stroke"):
        load_geometry().replace(home_position=(0.0, 0.0, 2.5))
    with pytest.raises(ParameterError, match="rod_length"):
        load_geometry().replace(rod_length=-1.0)
    bad = tmp_path / "bad.toml"
    bad.write_text("[rod]\nlenght = 0.6\n")
    with pytest.raises(ParameterError, match="lenght"):
        load_geometry(bad)
    # A URDF whose side data says another rod length: the loops do not close.
    urdf, side = generate(None, tmp_path / "gen")
    data = tomllib.loads(side.read_text())
    data["loop"][0]["rod_tip_placement"]["xyz"] = [0.0, 0.0, -0.65]
    side.write_text(tomli_w.dumps(data))
    with pytest.raises(RobotLoadError, match="rod_tip_frame 'leg1_rod_tip'.*disagree"):
        PGK6.load(urdf)


# -- kinematics ------------------------------------------------------------------------------------
def test_ik_at_home_matches_the_reference_geometry(pgk6):
    # Leg 1: rail at -10° on R_b = 0.5, platform joint at -50° on R_p = 0.2, L = 0.6, z = 1.
    b = 0.5 * np.array([np.cos(np.deg2rad(-10)), np.sin(np.deg2rad(-10))])
    p = 0.2 * np.array([np.cos(np.deg2rad(-50)), np.sin(np.deg2rad(-50))])
    expected = 1.0 - np.sqrt(0.6**2 - np.sum((b - p) ** 2))
    np.testing.assert_allclose(pgk6.ik(pgk6.home), np.full(6, expected), atol=1e-14)
    q = pgk6.tree_configuration(pgk6.home)
    universal = [i for leg in pgk6.legs for i in (leg.u1_q, leg.u2_q)]
    np.testing.assert_allclose(q[universal], 0.0, atol=1e-14)  # universal joints zero at home


def test_ik_fk_round_trip(pgk6, states):
    for qp, _, _ in states:
        result = pgk6.fk(pgk6.ik(qp))
        assert result.converged and 0 < result.iterations < 10, result
        assert result.residual < 1e-12
        np.testing.assert_allclose(result.q_p, qp, atol=1e-10)
    stuck = pgk6.fk(pgk6.ik(states[0][0]), max_iter=1)
    assert not stuck.converged and stuck.iterations == 1 and "no convergence" in stuck.message
    with pytest.raises(PinmpcError, match="forward kinematics"):
        pgk6.fk(pgk6.ik(states[0][0]), max_iter=1, raise_on_failure=True)


def test_tree_configuration_closes_every_loop(pgk6, states):
    for qp, dq, _ in states:
        q, v = pgk6.tree_state(qp, dq)
        assert np.max(np.abs(pgk6.loop_residuals(q))) < 1e-12
        assert np.max(np.abs(pgk6.loop_velocity_residuals(q, v))) < 1e-12
        np.testing.assert_array_equal(q[pgk6.platform_q], qp)


def test_jacobians_against_finite_differences(pgk6, states):
    h = 1e-6
    for qp, dq, _ in states[:3]:
        J = pgk6.actuator_jacobian(qp)
        S = pgk6.constraint_jacobian_S(qp)
        J_fd = np.column_stack([(pgk6.ik(qp + h * e) - pgk6.ik(qp - h * e)) / (2 * h) for e in np.eye(6)])
        S_fd = np.column_stack([(pgk6.tree_configuration(qp + h * e) - pgk6.tree_configuration(qp - h * e)) / (2 * h)
                                for e in np.eye(6)])
        np.testing.assert_allclose(J, J_fd, atol=1e-8)
        np.testing.assert_allclose(S, S_fd, atol=1e-8)
        # Ṡ q̇: d/dt (S q̇) along q̇ at fixed q̇.
        _, _, sdot_dq = pgk6.tree_kinematics(qp, dq)
        fd = (pgk6.constraint_jacobian_S(qp + h * dq) - pgk6.constraint_jacobian_S(qp - h * dq)) @ dq / (2 * h)
        np.testing.assert_allclose(sdot_dq, fd, atol=1e-7)
        assert 1.0 < pgk6.condition_number(qp) < 100.0


def test_bad_inputs_name_the_problem(pgk6):
    far = pgk6.home + np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    with pytest.raises(WorkspaceError, match="cannot reach"):
        pgk6.ik(far)
    with pytest.raises(WorkspaceError, match="cannot reach"):
        pgk6.mass_matrix(far)
    high = pgk6.home + np.array([0.0, 0.0, 0.8, 0.0, 0.0, 0.0])
    with pytest.raises(WorkspaceError, match="stroke exceeded"):
        pgk6.ik(high)
    assert pgk6.ik(high, check_stroke=False)[0] > 1.2
    with pytest.raises(DimensionError, match="q_p"):
        pgk6.ik([0.0, 0.0, 1.0])
    with pytest.raises(DimensionError, match="q_p"):
        pgk6.forward_dynamics([0.0, 0.0, np.nan, 0, 0, 0], np.zeros(6), np.zeros(6))
    with pytest.raises(DimensionError, match="tau_a"):
        pgk6.forward_dynamics(pgk6.home, np.zeros(6), np.zeros(5))
    with pytest.raises(WorkspaceError, match="q_a\\[2\\].*stroke"):
        pgk6.fk([0.5, 0.5, 1.5, 0.5, 0.5, 0.5])
    with pytest.raises(ParameterError, match="platform mass factor"):
        pgk6.with_platform_mass(-1.0)


def test_singularity_warning_near_a_horizontal_rod(pgk6):
    # Move along +x until a rod is almost horizontal (reach margin → 0): J_a blows up.
    lo, hi = 0.0, 0.5
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        try:
            pgk6.ik(pgk6.home + np.array([mid, 0, 0, 0, 0, 0]), check_stroke=False)
            lo = mid
        except WorkspaceError:
            hi = mid
    near = pgk6.home + np.array([lo, 0, 0, 0, 0, 0])
    assert np.min(pgk6.reach_margin(near)) < 1e-8
    with pytest.warns(SingularityWarning, match="cond"):
        pgk6.actuator_jacobian(near)
    assert pgk6.condition_number(near) > 1e3


# -- dynamics -------------------------------------------------------------------------------------
def test_reduced_forward_dynamics_equals_pinocchio_constraint_dynamics(pgk6, states):
    model = pgk6.tree.model
    data = model.createData()
    cms = [pin.RigidConstraintModel(pin.ContactType.CONTACT_3D, model, leg.u2_joint, leg.tip_placement,
                                    leg.rail_joint, leg.socket_placement, pin.ReferenceFrame.LOCAL) for leg in pgk6.legs]
    cds = [cm.createData() for cm in cms]
    pin.initConstraintDynamics(model, data, cms, cds)
    prox = pin.ProximalSettings(1e-12, 0.0, 1)
    bridge = pgk6.tree.symbolic.constraint_dynamics(pgk6.point_constraints())
    fd_sym = pgk6.forward_dynamics()
    worst = 0.0
    for qp, dq, tau_a in states:
        q, v = pgk6.tree_state(qp, dq)
        tau = np.zeros(24)
        tau[pgk6.rail_q] = tau_a
        a_tree = np.array(pin.constraintDynamics(model, data, q, v, tau, cms, cds, prox))
        a_bridge = np.array(bridge(q, v, tau)[0]).ravel()
        ddq = pgk6.forward_dynamics(qp, dq, tau_a)
        ddq_sym = np.array(fd_sym(qp, dq, tau_a)).ravel()
        # The whole tree acceleration is S q̈_p + Ṡ q̇_p.
        _, S, sdot_dq = pgk6.tree_kinematics(qp, dq)
        for a in (a_tree, a_bridge):
            worst = max(worst, np.max(np.abs(a[pgk6.platform_q] - ddq)), np.max(np.abs(a - (S @ ddq + sdot_dq))))
        worst = max(worst, np.max(np.abs(ddq_sym - ddq)))
        assert np.max(np.abs(ddq)) > 0.1  # a genuine motion, not a trivial zero
    assert worst < 1e-8, worst


def test_symbolic_and_numeric_terms_agree(pgk6, states):
    funcs = {name: getattr(pgk6, name)() for name in ("mass_matrix", "gravity", "nonlinear_effects", "coriolis_matrix",
                                                     "inverse_dynamics")}
    for qp, dq, _ in states[:3]:
        ddq = np.linspace(-1.0, 1.0, 6)
        np.testing.assert_allclose(np.array(funcs["mass_matrix"](qp)), pgk6.mass_matrix(qp), atol=1e-10)
        np.testing.assert_allclose(np.array(funcs["gravity"](qp)).ravel(), pgk6.gravity(qp), atol=1e-10)
        np.testing.assert_allclose(np.array(funcs["nonlinear_effects"](qp, dq)).ravel(),
                                   pgk6.nonlinear_effects(qp, dq), atol=1e-10)
        np.testing.assert_allclose(np.array(funcs["coriolis_matrix"](qp, dq)), pgk6.coriolis_matrix(qp, dq),
                                   atol=1e-10)
        np.testing.assert_allclose(np.array(funcs["inverse_dynamics"](qp, dq, ddq)).ravel(),
                                   pgk6.inverse_dynamics(qp, dq, ddq), atol=1e-9)


def test_dynamics_structure_and_inverse_forward_round_trip(pgk6, states):
    h = 1e-6
    for qp, dq, tau_a in states[:3]:
        M = pgk6.mass_matrix(qp)
        np.testing.assert_allclose(M, M.T, atol=1e-12)
        assert np.linalg.eigvalsh(M).min() > 0
        C = pgk6.coriolis_matrix(qp, dq)
        G = pgk6.gravity(qp)
        np.testing.assert_allclose(C @ dq + G, pgk6.nonlinear_effects(qp, dq), atol=1e-10)
        Mdot = (pgk6.mass_matrix(qp + h * dq) - pgk6.mass_matrix(qp - h * dq)) / (2 * h)
        N = Mdot - 2 * C
        np.testing.assert_allclose(N, -N.T, atol=1e-6)  # Ṁ_p − 2 C_p skew-symmetric
        ddq = pgk6.forward_dynamics(qp, dq, tau_a)
        np.testing.assert_allclose(pgk6.inverse_dynamics(qp, dq, ddq), tau_a, atol=1e-9)
        np.testing.assert_allclose(pgk6.inverse_dynamics_rnea(qp, dq, ddq), tau_a, atol=1e-9)
        # Actuator space: M_a q̈_a + C_a q̇_a + G_a = τ_a with q̈_a = J_a q̈_p + J̇_a q̇_p.
        act = pgk6.actuator_dynamics(qp, dq)
        ddq_a = act.J_a @ ddq + act.J_a_dot @ dq
        np.testing.assert_allclose(act.M_a @ ddq_a + act.C_a @ act.dq_a + act.G_a, tau_a, atol=1e-8)
        np.testing.assert_allclose(act.M_a, act.M_a.T, atol=1e-9)
        J_next = pgk6.actuator_jacobian(qp + h * dq)
        J_prev = pgk6.actuator_jacobian(qp - h * dq)
        np.testing.assert_allclose(act.J_a_dot, (J_next - J_prev) / (2 * h), atol=1e-7)
    # Gravity: at home every actuator carries the same static load, total = the weight.
    static = pgk6.inverse_dynamics(pgk6.home, np.zeros(6), np.zeros(6))
    np.testing.assert_allclose(static, static[0], rtol=1e-12)
    weight = 9.81 * sum(inertia.mass for inertia in pgk6.tree.model.inertias)
    assert np.sum(static) == pytest.approx(weight, rel=1e-12)  # the rails carry everything vertically


def test_energy_is_conserved_with_zero_actuator_force(pgk6):
    f = pgk6.state_derivative_function()
    x0 = np.concatenate([pgk6.home, [0.05, -0.03, 0.02, 0.2, -0.1, 0.15]])
    traj = simulate(lambda _t, x: np.array(f(x, np.zeros(6))).ravel(), x0, 2.0, t_eval=np.linspace(0, 2, 41),
                    rtol=1e-12, atol=1e-12)
    energy = np.array([sum(pgk6.energy(x[:6], x[6:])) for x in traj.x])
    assert np.max(np.abs(energy - energy[0])) < 1e-7 * abs(energy[0])
    # The mechanism free-falls and moves internally (the universal joints turn).
    assert traj.x[-1, 2] < -15.0
    q_end = pgk6.tree_configuration(traj.x[-1, :6])
    assert np.max(np.abs(q_end[[leg.u1_q for leg in pgk6.legs]])) > 0.05
    assert max(np.max(np.abs(pgk6.loop_residuals(pgk6.tree_configuration(x[:6])))) for x in traj.x) < 1e-12


def test_loops_stay_closed_on_the_tree_simulator(pgk6):
    """Closed-loop computed torque on the 24-DoF tree under Pinocchio's constraint dynamics."""
    ref = circle_tilt_reference(pgk6.home)
    runs = {}
    for sim in ("tree", "reduced"):
        ctrl = make_platform_controller("ctc", pgk6, ref, OMEGA)
        runs[sim] = simulate_tracking(pgk6, ctrl, 0.4, dt=2e-3, initial_error=INITIAL_ERROR, simulator=sim)
    assert runs["tree"].loop_residual < 1e-9
    assert runs["reduced"].loop_residual < 1e-12
    np.testing.assert_allclose(runs["tree"].result.q, runs["reduced"].result.q, atol=1e-8)


# -- controllers -----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def tracking(pgk6):
    ref = circle_tilt_reference(pgk6.home)
    heavy = pgk6.with_platform_mass(1.2)
    out = {}
    for name, model in (("ctc", pgk6), ("low-speed", pgk6), ("ctc-mismatch", heavy)):
        ctrl = make_platform_controller(name.split("-mismatch")[0], model, ref, OMEGA)
        out[name] = simulate_tracking(pgk6, ctrl, 2.2, dt=2e-3, initial_error=INITIAL_ERROR)
    return out


def test_computed_torque_converges_critically_damped(pgk6, tracking):
    run = tracking["ctc"]
    m = run.metrics(t_settle=2.0)
    assert m["max_position_error_after_settle_m"] < 1e-4
    assert m["max_orientation_error_after_settle_rad"] < 1e-4
    # Seed eq. 5: ë + 2ω ė + ω² e = 0 from e(0), ė(0) = 0. The controller is sampled (zero-order
    # hold every dt): the loop lags by about dt / 2, an O(ω dt) relative deviation from eq. 5.
    early = run.result.t <= 1.0
    expected = critically_damped_error(run.result.t[early], -INITIAL_ERROR, np.zeros(6), OMEGA)  # e = q_d − q
    dt = run.result.t[1] - run.result.t[0]
    assert np.max(np.abs(run.result.error[early] - expected)) < 0.5 * OMEGA * dt * np.max(np.abs(INITIAL_ERROR))


def test_low_speed_law_degrades_and_mismatch_leaves_an_offset(tracking):
    ctc = tracking["ctc"].metrics()
    low = tracking["low-speed"].metrics()
    heavy = tracking["ctc-mismatch"].metrics()
    assert low["max_orientation_error_after_settle_rad"] > 10 * ctc["max_orientation_error_after_settle_rad"]
    assert low["max_position_error_after_settle_m"] > 3 * ctc["max_position_error_after_settle_m"]
    assert heavy["max_position_error_after_settle_m"] > 1e-3  # the model over-compensates gravity
    assert heavy["max_position_error_after_settle_m"] < 2e-2  # ... but stays bounded
    assert tracking["ctc-mismatch"].mismatch == pytest.approx(1.2)


def test_newton_euler_form_equals_computed_torque(pgk6, states):
    ref = circle_tilt_reference(pgk6.home)
    ctc = make_platform_controller("ctc", pgk6, ref, OMEGA)
    ne = make_platform_controller("newton-euler", pgk6, ref, OMEGA)
    low = make_platform_controller("low-speed", pgk6, ref, OMEGA)
    np.testing.assert_allclose(ctc.gains.damping_ratio, 1.0)
    for k, (qp, dq, _) in enumerate(states):
        t = 0.3 * k
        np.testing.assert_allclose(ne.torque(t, qp, dq)[0], ctc.torque(t, qp, dq)[0], atol=1e-9)
        assert np.max(np.abs(low.torque(t, qp, dq)[0] - ctc.torque(t, qp, dq)[0])) > 1e-3
    limited = make_platform_controller("ctc", pgk6, ref, 10.0, torque_limit=20.0)
    tau = limited.make_step(np.concatenate(states[0][:2]))  # at the controller's t = 0
    assert np.all(np.abs(tau) <= 20.0) and limited.saturated_steps == 1
    with pytest.raises(ParameterError, match="unknown controller"):
        make_platform_controller("pid", pgk6, ref)
    with pytest.raises(ParameterError, match="PGK6"):
        make_platform_controller("ctc", load_robot("planar_2dof"), ref)


def test_geometry_copy_is_independent(tmp_path):
    """A copied robot folder loads on its own (no reference to the bundled files)."""
    for name in ("pgk6.urdf", "pgk6.toml"):
        shutil.copy(bundled_urdf_dir() / name, tmp_path / name)
    robot = PGK6.load(tmp_path / "pgk6.urdf")
    assert isinstance(robot_geometry(robot.tree), Geometry)
    np.testing.assert_allclose(robot.ik(robot.home), load_pgk6().ik(robot.home), atol=1e-14)


# -- command line ----------------------------------------------------------------------------------
def test_cli_ik_prints_the_sliders_and_refuses_bad_poses(pgk6, capsys, tmp_path):
    from pinmpc.cli import main

    pose = pgk6.home + np.array([0.02, -0.01, 0.05, 0.0, 0.0, 0.0])
    out = tmp_path / "ik.json"
    assert main(["pgk6", "ik", "--pose", *map(str, pose), "--json", str(out)]) == 0
    assert "slider positions" in capsys.readouterr().out
    data = json.loads(out.read_text())
    np.testing.assert_allclose(data["q_a"], pgk6.ik(pose), atol=1e-12)
    assert data["condition_number"] == pytest.approx(pgk6.condition_number(pose))
    for bad, message in ((["0.5", "0", "1", "0", "0", "0"], "cannot reach"),
                         (["0", "0", "1.9", "0", "0", "0"], "stroke exceeded")):
        assert main(["pgk6", "ik", "--pose", *bad]) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1
    with pytest.raises(SystemExit) as exc:
        main(["pgk6", "ik", "--pose", "0", "0", "1"])
    assert exc.value.code == 2


def test_cli_track_writes_json_and_plot(capsys, tmp_path):
    from pinmpc.cli import main

    out = tmp_path / "track.json"
    assert main(["pgk6", "track", "--controller", "newton-euler", "--mismatch", "--duration", "0.4", "--settle",
                 "0.3", "--json", str(out), "--plot", str(tmp_path / "t.png")]) == 0
    assert "newton-euler" in capsys.readouterr().out
    data = json.loads(out.read_text())
    run = data["results"]["newton-euler"]
    assert data["platform_mass_factor"] == pytest.approx(1.2)
    assert len(run["t"]) == len(run["q"]) == len(run["q_a"]) == 201
    assert run["metrics"]["loop_residual_m"] < 1e-12
    assert (tmp_path / "t.png").stat().st_size > 10_000
    with pytest.raises(SystemExit) as exc:
        main(["pgk6", "track", "--dt", "-1"])
    assert exc.value.code == 2 and "--dt" in capsys.readouterr().err


# -- NMPC ------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_nmpc_min_time_rest_to_rest_respects_the_actuator_limits(pgk6, capsys, tmp_path):
    """`pinmpc solve pgk6-rest-to-rest`: RK4 multiple shooting on the symbolic reduced dynamics."""
    from mpc.presets.pgk6 import pgk6_problem, replay_on_tree
    from pinmpc.cli import main

    out = tmp_path / "plan.json"
    steps = 8
    assert main(["solve", "pgk6-rest-to-rest", "--objective", "min-time", "--steps", str(steps), "--json", str(out)]) == 0
    plan = json.loads(out.read_text())
    arm_keys = ("objective", "integrator", "steps", "solver", "success", "status", "iterations", "solve_time_s",
                "cost", "T", "t", "x", "u", "replay_terminal_error")
    assert all(key in plan for key in arm_keys) and plan["success"]
    problem = pgk6_problem("min-time", steps=steps)
    x, u = np.array(plan["x"]), np.array(plan["u"])
    np.testing.assert_allclose(x[0], problem.x0, atol=1e-9)
    np.testing.assert_allclose(x[-1], problem.xf, atol=1e-8)
    assert np.linalg.norm(problem.xf[:3] - problem.x0[:3]) == pytest.approx(0.15)
    # The force bound is active somewhere (minimum time), strokes and slider speeds hold at every node.
    assert np.max(np.abs(u)) == pytest.approx(problem.u_max[0], rel=1e-6)
    assert max(problem.path_constraint.violation(xk) for xk in x) < 1e-7
    assert plan["replay_terminal_error"] < 1e-2
    # The forces applied to the 24-DoF tree under Pinocchio's constraint dynamics give the same motion.
    tree = replay_on_tree(pgk6, problem.x0, u, plan["T"] / steps)
    assert tree["loop_residual_m"] < 1e-9
    np.testing.assert_allclose(tree["x"], np.array(plan["replay_x"]), atol=1e-6)


def test_nmpc_problem_hooks_refuse_bad_input(pgk6):
    from mpc.exceptions import ProblemError
    from mpc.nlp.solver import OCPSolver
    from mpc.presets.pgk6 import pgk6_problem
    from mpc.transcription.multiple_shooting import MultipleShooting

    problem = pgk6_problem("tracking", model=pgk6, steps=4)
    # Path constraint: the actuator positions of the nodes are IK of the platform pose.
    h = np.array(problem.path_constraint.function(problem.xf)).ravel()
    np.testing.assert_allclose(h[:6], pgk6.ik(problem.xf[:6]), atol=1e-12)
    with pytest.raises(ProblemError, match="f must be a CasADi Function"):
        problem.with_(model=dataclasses.replace(problem.model, f=pgk6.forward_dynamics()))
    with pytest.raises(ProblemError, match="x0 violates the actuator stroke"):
        problem.with_(x0=np.concatenate([pgk6.home, [0, 0, 3.0, 0, 0, 0]]))  # sliders faster than 2 m/s
    with pytest.raises(ProblemError, match="fatrop needs a stage-wise problem"):
        OCPSolver(problem, "fatrop", compile=False)
    with pytest.raises(WorkspaceError, match="cannot reach"):
        pgk6_problem("tracking", model=pgk6, target=pgk6.home + np.array([0.5, 0, 0, 0, 0, 0]))
    # Layout: x_0 = x_init, N defects, x_N = x_f (equalities), then 18 bounded rows per node.
    N = problem.steps
    ms = MultipleShooting(problem)
    n_eq = 12 * (N + 2)
    assert ms.lbg.size == n_eq + 18 * (N + 1)
    assert np.all(ms.lbg[:n_eq] == 0) and np.all(ms.ubg[:n_eq] == 0) and np.all(ms.lbg[n_eq:] < ms.ubg[n_eq:])
    soft = MultipleShooting(problem.with_(terminal="cost", terminal_weight=10.0))
    assert soft.lbg.size == 12 * (N + 1) + 18 * (N + 1)
    w = soft.initial_guess("constant")  # stays at x0: only the terminal cost β ‖x_0 − x_f‖² is left
    assert float(soft.cost_fn(w, soft.parameters(problem.x0, problem.xf, 1.0))) == pytest.approx(
        10.0 * np.sum((problem.x0 - problem.xf) ** 2) + problem.horizon * np.sum((problem.x0 - problem.xf)[:6] ** 2))
    # The 'gravity' guess of custom dynamics holds each node at rest: the static inverse dynamics.
    X, U, _ = ms.layout.unpack(ms.initial_guess("gravity"))
    for k in (0, 2):
        np.testing.assert_allclose(U[k] * problem.u_max, pgk6.inverse_dynamics(X[k, :6], np.zeros(6), np.zeros(6)),
                                   rtol=1e-9)


@pytest.mark.slow
def test_nmpc_closed_loop_on_the_tree_simulator(pgk6):
    """Receding-horizon NMPC on the reduced dynamics, the plant the 24-DoF tree (constraint dynamics)."""
    from mpc.presets.pgk6 import closed_loop_on_tree, pgk6_mpc_problem

    problem = pgk6_mpc_problem(pgk6, horizon=0.4, sampling=0.1)
    result = closed_loop_on_tree(problem, 0.2)
    assert result.step_success.all() and len(result.u) == 2
    assert result.step_iterations[1] < result.step_iterations[0]  # the second solve starts warm
    assert result.settings["loop_residual_m"] < 1e-9
    assert np.max(np.abs(result.u)) <= problem.u_max[0] + 1e-6
    start, end = (np.linalg.norm(x[:6] - problem.xf[:6]) for x in (result.x[0], result.x[-1]))
    assert end < 0.5 * start  # half-way there after half the horizon


@pytest.mark.slow
def test_cli_mpc_pgk6_closed_loop_on_the_tree(tmp_path, capsys):
    """`pinmpc mpc pgk6-rest-to-rest`: the receding-horizon NMPC (or RTI) with the tree as the plant."""
    from pinmpc.cli import main

    out = tmp_path / "loop.json"
    # No step budget: the loop's physics is checked here, not this machine's speed.
    assert main(["mpc", "pgk6-rest-to-rest", "--duration", "0.2", "--no-progress", "--max-wall-time", "inf",
                 "--json", str(out), "--plot", str(tmp_path / "loop.png")]) == 0
    text = capsys.readouterr().out
    assert "gauss-newton Hessian" in text and "tree plant" in text
    run = json.loads(out.read_text())
    assert len(run["u"]) == 4 and all(run["step_success"])
    assert run["settings"]["loop_residual_m"] < 1e-9 and run["settings"]["path_violation_max"] <= 1e-8
    assert np.max(np.abs(run["u"])) <= 60.0 + 1e-6
    assert (tmp_path / "loop.png").stat().st_size > 10_000
    assert main(["mpc", "pgk6-rest-to-rest", "--solver", "rti", "--mismatch", "--simulator", "reduced",
                 "--duration", "0.2", "--no-progress"]) == 0
    assert "platform mass +20 %" in capsys.readouterr().out
    assert main(["mpc", "pgk6-rest-to-rest", "--robot", "ur5"]) == 2
    assert "defined for pgk6 only, not for 'ur5'" in capsys.readouterr().err
    assert main(["mpc", "rest-to-rest", "--simulator", "reduced"]) == 2
    assert "--simulator does not apply" in capsys.readouterr().err
