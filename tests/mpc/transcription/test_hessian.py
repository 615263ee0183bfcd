"""Gauss-Newton Hessian and dynamics compiled once (mpc.codegen.build.compiled_function).

The Gauss-Newton Hessian changes the path of the iterates, not the KKT point: every solve
here is compared with the exact-Hessian solve of the same problem.
"""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest

from mpc.codegen.build import compiled_function
from mpc.exceptions import ProblemError
from mpc.formulation.model import continuous_dynamics
from mpc.nlp.solver import LARGE_DYNAMICS_INSTRUCTIONS, OCPSolver, resolve_hessian
from mpc.presets.pgk6 import pgk6_problem
from mpc.presets.problems import joint_space_problem, seed_problem
from mpc.transcription.multiple_shooting import MultipleShooting
from toolkit.pgk6 import load_pgk6
from toolkit.robot import load_robot


@pytest.fixture(scope="module")
def pgk6():
    return load_pgk6()


def _random_states(model, rng, count):
    """Platform states near home (inside the workspace) and forces (N)."""
    xs = [np.concatenate([model.home + rng.uniform(-0.04, 0.04, 6), rng.uniform(-0.3, 0.3, 6)]) for _ in range(count)]
    return xs, [rng.uniform(-60.0, 60.0, 6) for _ in range(count)]


@pytest.mark.slow
def test_compiled_dynamics_equal_the_symbolic_ones_with_their_jacobian(pgk6):
    f = pgk6.state_derivative_function()
    fc, info = compiled_function(f)
    assert info["source_bytes"] > 1e6 and info["path"].endswith(".so")
    x, u = ca.SX.sym("x", 12), ca.SX.sym("u", 6)
    jac_sx = ca.Function("J", [x, u], [ca.jacobian(f(x, u), ca.vertcat(x, u))])
    xm, um = ca.MX.sym("x", 12), ca.MX.sym("u", 6)
    jac_c = ca.Function("Jc", [xm, um], [ca.jacobian(fc(xm, um), ca.vertcat(xm, um))])  # AD through jac_<name>
    rng = np.random.default_rng(3)
    for xk, uk in zip(*_random_states(pgk6, rng, 5)):
        np.testing.assert_allclose(np.array(fc(xk, uk)), np.array(f(xk, uk)), rtol=1e-12, atol=1e-12)
        J = np.array(jac_sx(xk, uk))
        np.testing.assert_allclose(np.array(jac_c(xk, uk)), J, rtol=1e-10, atol=1e-10 * np.abs(J).max())
        # and both against central finite differences of the compiled function
        z, eps = np.concatenate([xk, uk]), 1e-6
        fd = np.column_stack([(np.array(fc((z + e)[:12], (z + e)[12:])) - np.array(fc((z - e)[:12], (z - e)[12:])))
                              .ravel() / (2 * eps) for e in eps * np.eye(18)])
        np.testing.assert_allclose(fd, J, atol=1e-5 * np.abs(J).max())
    again, info2 = compiled_function(f)
    assert info2["cached"] and info2["path"] == info["path"]


def test_gauss_newton_hessian_is_the_cost_hessian_only():
    pb = seed_problem("tracking", steps=10)
    ms = MultipleShooting(pb)
    H = ms.gauss_newton_hessian()
    rng = np.random.default_rng(0)
    w = ms.initial_guess() + 0.1 * rng.standard_normal(ms.layout.n_w)
    p = ms.parameters(pb.x0, pb.xf, 0.5)
    n_g = ms.lbg.size
    a = np.array(H(w, p, 2.0, rng.standard_normal(n_g)).full())
    b = np.array(H(w, p, 2.0, np.zeros(n_g)).full())
    np.testing.assert_array_equal(a, b)  # no constraint curvature
    exact = ca.Function("h", [ms.nlp["x"], ms.nlp["p"]], [ca.hessian(ms.nlp["f"], ms.nlp["x"])[0]])
    full = np.array(exact(w, p).full())
    np.testing.assert_allclose(a, 2.0 * np.triu(full), atol=1e-12)
    assert np.count_nonzero(np.tril(a, -1)) == 0  # IPOPT's hess_lag takes the upper triangle


@pytest.mark.parametrize("solver, tol, rel, x_tol", [("ipopt", 1e-10, 1e-9, 2e-3), ("sqp", 1e-8, 1e-6, 2e-2)])
def test_gauss_newton_reaches_the_exact_hessian_optimum_on_the_arm(solver, tol, rel, x_tol):
    pb = seed_problem("tracking", steps=30)
    exact = OCPSolver(pb, "ipopt", hessian="exact", tol=1e-10).solve()
    gn = OCPSolver(pb, solver, hessian="gauss-newton", tol=tol).solve()
    assert exact.success and gn.success and gn.extra["hessian"] == "gauss-newton"
    assert gn.extra["codegen"]["dynamics"]["path"]  # the arm's ABA compiled with its Jacobian
    assert gn.cost == pytest.approx(exact.cost, rel=rel)
    # the optimum is flat (cost equal to 1e-11 at states 4e-4 apart): states to x_tol (rad, rad/s)
    np.testing.assert_allclose(gn.x, exact.x, atol=x_tol)


@pytest.mark.slow
def test_pgk6_auto_is_gauss_newton_on_compiled_dynamics_with_the_exact_optimum(pgk6):
    pb = pgk6_problem("tracking", model=pgk6, steps=4, horizon=0.4)
    auto = OCPSolver(pb, replay_substeps=5, tol=1e-8)  # the Gauss-Newton default (1e-6) is looser
    assert auto.hessian == "gauss-newton" and auto.solver_name == "ipopt"
    assert auto.codegen["dynamics"]["cached"] in (True, False)
    plan = auto.solve()
    exact_solver = OCPSolver(pb, hessian="exact", replay_substeps=5)  # its C would be > 100 MB: the VM
    assert exact_solver.codegen["compiled"] is False and "too large" in exact_solver.codegen["reason"]
    exact = exact_solver.solve()  # a few seconds
    assert plan.success and exact.success
    assert plan.cost == pytest.approx(exact.cost, rel=1e-7)
    np.testing.assert_allclose(plan.w, exact.w, atol=1e-6)
    np.testing.assert_allclose(plan.replay_x, exact.replay_x, atol=1e-7)  # compiled replay = symbolic replay
    assert plan.constraint_violation < 1e-8


def test_hessian_choice_and_its_errors(pgk6):
    assert resolve_hessian("auto", pgk6.state_derivative_function()) == "gauss-newton"
    arm, ur5 = (continuous_dynamics(load_robot(name)) for name in ("planar_2dof", "ur5"))
    assert arm.n_instructions() < LARGE_DYNAMICS_INSTRUCTIONS < ur5.n_instructions()
    assert resolve_hessian("auto", arm) == "exact" and resolve_hessian("auto", ur5) == "gauss-newton"
    assert OCPSolver(joint_space_problem(load_robot("ur5"), steps=5), "fatrop", compile=False).hessian == "exact"
    with pytest.raises(ProblemError, match="unknown hessian 'newton'"):
        OCPSolver(seed_problem("tracking", steps=5), hessian="newton")
    with pytest.raises(ProblemError, match="fatrop takes only the exact Hessian"):
        OCPSolver(seed_problem("tracking", steps=5), "fatrop", hessian="gauss-newton")
    # 'auto' never hands the Gauss-Newton Hessian to FATROP
    assert OCPSolver(seed_problem("tracking", steps=5), hessian="gauss-newton", compile=False).solver_name == "ipopt"


@pytest.mark.slow
def test_cli_solve_pgk6_reports_the_hessian(tmp_path, capsys):
    import json

    from pinmpc.cli import main

    out = tmp_path / "plan.json"
    assert main(["solve", "pgk6-rest-to-rest", "--steps", "4", "--horizon", "0.4", "--json", str(out)]) == 0
    assert "Gauss-Newton Hessian" in capsys.readouterr().out
    plan = json.loads(out.read_text())
    assert plan["success"] and plan["extra"]["hessian"] == "gauss-newton"
    with pytest.raises(SystemExit) as exc:
        main(["solve", "pgk6-rest-to-rest", "--hessian", "nope"])
    assert exc.value.code == 2 and "invalid choice: 'nope'" in capsys.readouterr().err


@pytest.mark.slow
def test_external_dynamics_are_called_as_they_are(pgk6):
    """A problem whose f is already compiled (a casadi External): Gauss-Newton without a new
    compilation, the same optimum; the exact Hessian is refused with the reason."""
    from mpc.rti import RTIController

    pb = pgk6_problem("tracking", model=pgk6, steps=4, horizon=0.4)
    fc, _ = compiled_function(pb.model.f)
    external = pb.with_(model=dataclasses.replace(pb.model, f=fc))
    ocp = OCPSolver(external, replay_substeps=5)
    assert ocp.hessian == "gauss-newton" and "dynamics" not in ocp.codegen and ocp.dynamics is fc
    plan, ref = ocp.solve(), OCPSolver(pb, replay_substeps=5).solve()
    assert plan.success and plan.cost == pytest.approx(ref.cost, rel=1e-10)
    with pytest.raises(ProblemError, match="External .* without them"):
        OCPSolver(external, hessian="exact")
    with pytest.raises(ProblemError, match="External .* without them"):  # FATROP's own Hessian is exact
        OCPSolver(external.with_(path_constraint=None), "fatrop")
    with pytest.raises(ProblemError, match="External .* without them"):
        RTIController(external.with_(path_constraint=None, terminal="cost"), hessian="exact")
    rti = RTIController(external.with_(terminal="cost", terminal_weight=100.0))
    assert rti.codegen["compiled"] is False and rti.iterate(pb.x0, max_iter=50, tol=1e-10)["converged"]


#: A hand-written 3-link arm (yaw, shoulder, elbow; light links under 10-20 N m): f is small
#: (a few hundred instructions), but its stiffness asks for 3 RK4 substeps, and the exact
#: Hessian of the unrolled map makes megabytes of C.
THREE_LINK = """<?xml version="1.0"?>
<robot name="three_link">
  <link name="base"/>
  <joint name="yaw" type="revolute"><parent link="base"/><child link="link1"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 0 1"/><limit lower="-3.14" upper="3.14" effort="20" velocity="3"/></joint>
  <link name="link1"><inertial><origin xyz="0 0 0.05"/><mass value="1.0"/>
    <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.001"/></inertial></link>
  <joint name="shoulder" type="revolute"><parent link="link1"/><child link="link2"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 1 0"/><limit lower="-2.0" upper="2.0" effort="20" velocity="3"/></joint>
  <link name="link2"><inertial><origin xyz="0.15 0 0"/><mass value="0.8"/>
    <inertia ixx="0.0005" ixy="0" ixz="0" iyy="0.006" iyz="0" izz="0.006"/></inertial></link>
  <joint name="elbow" type="revolute"><parent link="link2"/><child link="link3"/>
    <origin xyz="0.3 0 0"/><axis xyz="0 1 0"/><limit lower="-2.5" upper="2.5" effort="10" velocity="3"/></joint>
  <link name="link3"><inertial><origin xyz="0.125 0 0"/><mass value="0.5"/>
    <inertia ixx="0.0003" ixy="0" ixz="0" iyy="0.0026" iyz="0" izz="0.0026"/></inertial></link>
  <joint name="tool_joint" type="fixed"><parent link="link3"/><child link="tool"/><origin xyz="0.25 0 0"/></joint>
  <link name="tool"/>
</robot>
"""


@pytest.fixture(scope="module")
def three_link(tmp_path_factory):
    path = tmp_path_factory.mktemp("three_link") / "three_link.urdf"
    path.write_text(THREE_LINK)
    return load_robot(path)


def test_auto_measures_the_exact_hessian_code_of_a_small_stiff_arm_and_takes_gauss_newton(three_link, caplog):
    """The 3-link arm's f is below the instruction threshold, but the measured C of its
    exact-Hessian NLP is too large to compile optimised: 'auto' takes Gauss-Newton, says why
    in the log and in the plan, and the solve succeeds."""
    import logging

    from mpc.transcription.hessian import EXACT_MAX_SOURCE_BYTES

    pb = joint_space_problem(three_link)
    assert pb.model.f.n_instructions() < LARGE_DYNAMICS_INSTRUCTIONS and pb.substeps > 1
    with caplog.at_level(logging.INFO, logger="mpc.transcription.hessian"):
        ocp = OCPSolver(pb)
    choice = ocp.hessian_choice
    assert choice.hessian == ocp.hessian == "gauss-newton" and ocp.solver_name == "ipopt"
    measured = choice.source_bytes if choice.source_bytes is not None else choice.estimated_bytes
    assert measured > EXACT_MAX_SOURCE_BYTES and "MB of C" in choice.reason
    assert f"Gauss-Newton Hessian: {choice.reason}" in caplog.text
    plan = ocp.solve()
    assert plan.success and plan.extra["hessian_choice"] == choice.as_dict()
    assert plan.extra["codegen"]["dynamics"]["compiled"]  # f compiled once, not the NLP on the VM


def test_auto_keeps_the_exact_hessian_where_its_code_compiles_at_once():
    from mpc.transcription.hessian import EXACT_MAX_SOURCE_BYTES, choose_hessian

    choice = choose_hessian(seed_problem("tracking"))
    assert choice.hessian == "exact" and 0 < choice.source_bytes <= EXACT_MAX_SOURCE_BYTES
    again = choose_hessian(seed_problem("tracking"))  # measured once per NLP
    assert again == choice


def test_auto_keeps_the_exact_hessian_for_objectives_that_are_not_sums_of_squares(ur5):
    """Minimum time: the Gauss-Newton Hessian (the cost's alone, zero for T) lacks the
    curvature; the exact one is kept even for dynamics whose exact C is large."""
    from mpc.transcription.hessian import choose_hessian

    for pb in (seed_problem("min-time"), joint_space_problem(ur5, "min-time", steps=5)):
        choice = choose_hessian(pb)
        assert choice.hessian == "exact" and "not a sum of squares" in choice.reason
    assert OCPSolver(joint_space_problem(ur5, "min-time", steps=5), compile=False).hessian == "exact"


def test_auto_estimates_code_far_too_large_without_generating_it(ur5):
    from mpc.transcription.hessian import EXACT_MAX_SOURCE_BYTES, MEASURED_BAND, choose_hessian

    choice = choose_hessian(joint_space_problem(ur5, steps=5))
    assert choice.hessian == "gauss-newton" and choice.source_bytes is None
    assert choice.estimated_bytes > MEASURED_BAND * EXACT_MAX_SOURCE_BYTES and "estimated" in choice.reason


def test_without_compiling_a_short_trial_on_the_virtual_machine_decides():
    from mpc.transcription.hessian import GAUSS_NEWTON_ITERATION_FACTOR, choose_hessian

    choice = choose_hessian(seed_problem("tracking", steps=20), compile=False)
    trial = choice.trial_s
    assert set(trial) == {"exact", "gauss-newton"} and all(t > 0 for t in trial.values())
    expected = "exact" if trial["exact"] <= GAUSS_NEWTON_ITERATION_FACTOR * trial["gauss-newton"] else "gauss-newton"
    assert choice.hessian == expected and "virtual machine" in choice.reason
    asked = choose_hessian(seed_problem("tracking", steps=20), "exact", compile=False)
    assert asked.hessian == "exact" and asked.reason == "asked: hessian='exact'" and asked.trial_s is None
