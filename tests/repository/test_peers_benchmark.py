"""benchmarks/peers.py (pinmpc beside acados): the problems it hands to acados, the acados
side's closed-form arm, panda's dynamics exported as SX instructions (rebuilt here, and in
the acados venv when it exists), and a quick run without the acados venv (no speed is
asserted)."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from toolkit import dynamics
from toolkit.robot import load_robot

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "benchmarks" / "peers.py"
SX_GRAPH = ROOT / "benchmarks" / "peers" / "sx_graph.py"
ACADOS_PYTHON = ROOT / "benchmarks" / "peers" / ".venv-acados" / "bin" / "python"


def _load(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def peers():
    return _load("peers_benchmark", SCRIPT)


@pytest.fixture(scope="module")
def sx_graph():
    return _load("peers_sx_graph_test", SX_GRAPH)


@pytest.fixture(scope="module")
def panda_problem(peers):
    return peers.panda_mpc_problem(load_robot("panda"))


def _points(f: ca.Function, rng: np.random.Generator, count: int) -> list[np.ndarray]:
    return [rng.uniform(-2.0, 2.0, (f.size1_in(i), count)) for i in range(f.n_in())]


def test_sx_graph_round_trip_is_the_same_function(sx_graph, rng):
    """Every kind of instruction (inputs, constants, unary and binary operations, a sparse
    output, an output entry that is an input or a constant) survives JSON and the rebuild
    bit for bit; what cannot be exported is refused."""
    x, y = ca.SX.sym("x", 3), ca.SX.sym("y", 2)
    e = ca.vertcat(ca.sin(x[0]) * ca.cos(y[1]) / (1.5 + x[1] ** 2), ca.exp(-x[2]) - ca.sqrt(2.0 + y[0] ** 2),
                   ca.fmax(x[0], y[0]) * ca.tanh(x[1]), x[2], 0.25, ca.atan2(x[0], y[1]), ca.constpow(x[1], 3))
    f = ca.Function("g", [x, y], [e, ca.SX(ca.Sparsity.lower(2), ca.vertcat(x[0] * y[0], 3.0, x[1] - y[1]))],
                    ["x", "y"], ["e", "low"])
    graph = json.loads(json.dumps(sx_graph.export_function(f)))
    g = sx_graph.rebuild_function(graph)
    assert g.name_in() == ["x", "y"] and g.name_out() == ["e", "low"] and g.sparsity_out(1) == ca.Sparsity.lower(2)
    assert g.n_instructions() == f.n_instructions()
    points = _points(f, rng, 20)
    for a, b in zip(f.map(20)(*points), g.map(20)(*points)):
        assert np.array_equal(np.array(a), np.array(b))
    with pytest.raises(ValueError, match="only an SX Function"):
        m = ca.MX.sym("m")
        sx_graph.export_function(ca.Function("m", [m], [2 * m]))
    z = ca.SX.sym("z")
    with pytest.raises(ValueError, match="free variables"):
        sx_graph.export_function(ca.Function("free", [x], [x * z], {"allow_free": True}))
    with pytest.raises(ValueError, match="not an exported SX graph"):
        sx_graph.rebuild_function({"format": "something else"})


def test_panda_dynamics_round_trip_is_pinmpcs_f(sx_graph, panda_problem, rng):
    """panda's f (Pinocchio's ABA through the bridge) exported and rebuilt: the same
    instructions and, at random states, the same numbers bit for bit."""
    f = panda_problem.model.f
    g = sx_graph.rebuild_function(json.loads(json.dumps(sx_graph.export_function(f))))
    assert g.n_instructions() == f.n_instructions() > 1000
    points = _points(f, rng, 50)
    assert np.array_equal(np.array(f.map(50)(*points)), np.array(g.map(50)(*points)))


@pytest.mark.skipif(not ACADOS_PYTHON.exists(), reason="no acados venv (bash benchmarks/peers/setup_acados.sh)")
def test_panda_dynamics_rebuild_in_the_acados_venvs_casadi(sx_graph, peers, panda_problem, tmp_path):
    """The export rebuilt by the acados venv's casadi (another version) gives pinmpc's q̈
    at the benchmark's check states to 1e-9, the benchmark's own threshold (measured:
    bit for bit)."""
    graph = tmp_path / "panda.json"
    graph.write_text(json.dumps(sx_graph.export_function(panda_problem.model.f)))
    q, v, tau = peers.dynamics_samples(panda_problem, 10)
    points = tmp_path / "points.npz"
    np.savez(points, x=np.hstack([q, v]).T, u=tau.T)
    code = ("import json, sys, numpy as np, casadi\n"
            f"sys.path.insert(0, {str(SX_GRAPH.parent)!r})\n"
            "import sx_graph\n"
            f"f = sx_graph.rebuild_function(json.load(open({str(graph)!r})))\n"
            f"p = np.load({str(points)!r})\n"
            "print(json.dumps({'casadi': casadi.__version__, 'xdot': np.array(f.map(10)(p['x'], p['u'])).tolist()}))\n")
    proc = subprocess.run([str(ACADOS_PYTHON), "-c", code], check=False, capture_output=True, text=True, timeout=900,
                          env={**os.environ, "PYTHONPATH": ""})
    assert proc.returncode == 0, proc.stderr[-2000:]
    answer = json.loads(proc.stdout.splitlines()[-1])
    assert answer["casadi"] != ca.__version__
    robot = panda_problem.model.robot
    aba = np.array([dynamics.forward_dynamics(robot, *s) for s in zip(q, v, tau)])
    a = np.array(answer["xdot"]).T[:, 7:]
    assert np.max(np.abs(a - aba) / np.max(np.abs(aba), axis=1, keepdims=True)) < 1e-9


def test_closed_form_arm_is_pinocchios_aba(planar, rng):
    """The acados side's dynamics (read off the URDF, plain casadi) equal ABA to 1e-9."""
    arm_model = _load("peers_arm_model", ROOT / "benchmarks" / "peers" / "arm_model.py")
    p = arm_model.arm_parameters()
    assert (p.b1, p.b2, p.b3, p.b4, p.b5) == pytest.approx((200.0, 50.0, 23.5, 25.0, 122.5))  # seed 001, Table 2.1
    f = arm_model.acceleration_function(p)
    for _ in range(20):
        q, v, tau = rng.uniform(-6, 6, 2), rng.uniform(-4.7, 4.7, 2), rng.uniform(-1000, 1000, 2)
        a = dynamics.forward_dynamics(planar, q, v, tau)
        assert np.max(np.abs(np.array(f(q, v, tau)).ravel() - a)) <= 1e-9 * np.max(np.abs(a))


def test_problem_specs_carry_pinmpcs_costs_and_bounds(peers, planar):
    """The numbers sent to acados: the tracking cost on q only, the MPC's Bryson-scaled R
    (identity on the scaled torques) and Riccati P, the bounds and the guess."""
    tracking = peers.problem_spec(peers.tracking_problem(planar))
    assert tracking["objective"] == "least-squares" and tracking["terminal"] == "equality"
    assert np.allclose(tracking["Q"], np.diag([1.0, 1.0, 0.0, 0.0])) and np.allclose(tracking["R"], 0.0)
    assert tracking["N"] == 100 and tracking["horizon"] == 3.0 and tracking["u_max"] == [1000.0, 1000.0]
    problem = peers.seed_mpc_problem(planar)
    mpc = peers.problem_spec(problem)
    assert np.allclose(mpc["Q"], np.eye(4)) and np.allclose(mpc["R"], np.eye(2))
    assert np.allclose(mpc["P"], problem.terminal_matrix) and mpc["N"] == 10
    min_time = peers.min_time_problem(planar)
    assert peers.problem_spec(min_time)["objective"] == "min-time" and peers.problem_spec(min_time)["horizon"] is None
    X, U = peers.initial_guess(min_time)
    assert X.shape == (101, 5) and U.shape == (100, 2) and np.all(X[:, 4] == X[0, 4]) and np.all(U == 0)
    assert tracking["dynamics"] == "planar_2dof" and tracking["u_ref"] == [0.0, 0.0]
    assert tracking["x_lo"][:2] == [-np.inf, -np.inf] and tracking["x_hi"][2:] == pytest.approx([1.5 * np.pi] * 2)


def test_panda_spec_is_pinmpcs_mpc_problem(peers, panda_problem):
    """The panda case's numbers sent to acados: N = 20 over 1 s, the preset's RK4 substeps (2
    from panda's stiffness), Q = I,
    R = I on the scaled torques about the holding torque of x_f, the Riccati P, the URDF's
    torque, velocity and position bounds; acados' stage cost at a state equals pinmpc's."""
    pb = panda_problem
    spec = peers.problem_spec(pb)
    assert spec["dynamics"] == "panda" and (spec["nx"], spec["nu"], spec["N"]) == (14, 7, 20)
    assert spec["horizon"] == pytest.approx(1.0) and spec["substeps"] == pb.substeps == 2 and spec["terminal"] == "cost"
    assert np.allclose(spec["Q"], np.eye(14)) and np.allclose(spec["R"], np.eye(7))
    assert np.allclose(spec["P"], pb.terminal_matrix)
    robot = pb.model.robot
    u_hold = pb.model.holding_control(pb.xf[:7])
    assert np.abs(u_hold).max() > 1.0  # gravity: the reference is not zero
    assert np.allclose(np.asarray(spec["u_ref"]) * np.asarray(spec["u_max"]), u_hold, atol=1e-9)
    assert spec["u_max"] == pytest.approx(robot.model.effortLimit)
    assert spec["x_lo"] == pytest.approx(np.concatenate([robot.model.lowerPositionLimit, -robot.model.velocityLimit]))
    assert spec["x_hi"] == pytest.approx(np.concatenate([robot.model.upperPositionLimit, robot.model.velocityLimit]))
    x = pb.xf + np.linspace(-0.3, 0.3, 14)
    u_scaled = np.linspace(-0.5, 0.5, 7)
    dx, du = x - np.asarray(spec["xf"]), u_scaled - np.asarray(spec["u_ref"])
    acados_l = dx @ np.asarray(spec["Q"]) @ dx + du @ np.asarray(spec["R"]) @ du
    assert acados_l == pytest.approx(float(pb.stage_costs(x[None, :], (u_scaled * pb.u_max)[None, :])[0]), rel=1e-12)
    X, U = peers.initial_guess(pb)
    assert X.shape == (21, 14) and U.shape == (20, 7)
    q, v, tau = peers.dynamics_samples(pb, 50)
    assert np.all((q >= pb.q_min) & (q <= pb.q_max)) and np.all(np.abs(v) <= pb.v_max)
    assert np.all(np.abs(tau) <= pb.u_max)
    assert set(peers.MPC_CASES["panda_mpc"].rows) >= {"pinmpc-rti", "pinmpc-rti-sparse", "pinmpc-nmpc"}


@pytest.mark.slow
def test_quick_run_without_acados_reports_pinmpc_alone(tmp_path):
    """--quick with no acados venv: one line says how to make it, pinmpc's rows are measured
    and written; no acados row or ratio appears."""
    out = tmp_path / "peers.json"
    # The installed package (a clean checkout's toolkit has no compiled bridge); a developer's PYTHONPATH is kept.
    env = dict(os.environ)
    missing = tmp_path / "no-venv" / "bin" / "python"
    proc = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--cases", "tracking", "min_time", "mpc",
                           "--acados-python", str(missing), "--json", str(out)],
                          capture_output=True, text=True, env=env, timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    skip_lines = [line for line in proc.stdout.splitlines() if line.startswith("acados skipped")]
    assert len(skip_lines) == 1 and "setup_acados.sh" in skip_lines[0]
    data = json.loads(out.read_text())
    assert data["meta"]["acados"] == skip_lines[0]
    results = data["results"]
    assert set(results) == {"tracking", "min_time", "mpc"}
    for case in results.values():
        assert not any(name.startswith("acados") for name in case["rows"]) and case["ratios"] == {}
    tracking = results["tracking"]["rows"]["pinmpc-auto"]
    for key in ("median_ms", "p99_ms", "max_ms", "iterations", "objective", "terminal_error", "constraint_violation"):
        assert key in tracking
    assert tracking["success"] and tracking["objective"] == pytest.approx(43.618, abs=1e-3)
    assert results["min_time"]["rows"]["pinmpc-auto"]["success"]
    rti = results["mpc"]["rows"]["pinmpc-rti"]
    for key in ("median_ms", "p99_ms", "max_ms", "feedback_median_ms", "preparation_median_ms", "cost"):
        assert key in rti
    assert rti["failed_steps"] == 0 and rti["final_error"] < 1e-3
    assert abs(rti["cost_rel_diff"]) < 0.02  # within 2 % of the full-NLP MPC's closed-loop cost
