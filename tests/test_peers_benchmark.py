"""benchmarks/peers.py (pinmpc beside acados): the problems it hands to acados, the acados
side's closed-form arm, and a quick run without the acados venv (no speed is asserted)."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from toolkit import dynamics

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "benchmarks" / "peers.py"


def _load(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def peers():
    return _load("peers_benchmark", SCRIPT)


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


@pytest.mark.slow
def test_quick_run_without_acados_reports_pinmpc_alone(tmp_path):
    """--quick with no acados venv: one line says how to make it, pinmpc's rows are measured
    and written; no acados row or ratio appears."""
    out = tmp_path / "peers.json"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    missing = tmp_path / "no-venv" / "bin" / "python"
    proc = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--acados-python", str(missing), "--json", str(out)],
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
