"""The toolkit commands of the ``pinmpc`` CLI."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np


PINMPC = str(Path(sys.executable).with_name("pinmpc"))


def run_cli(*args):
    return subprocess.run([PINMPC, *args], capture_output=True, text=True)


def test_robots_lists_bundled_and_example_robot_data():
    r = run_cli("robots")
    assert r.returncode == 0
    assert "planar_2dof" in r.stdout and "ur5" in r.stdout and "panda" in r.stdout


def test_dynamics_prints_and_writes_json(tmp_path):
    out = tmp_path / "dyn.json"
    r = run_cli("dynamics", "planar_2dof", "--q", "-5 -4", "--v", "1 -2", "--json", str(out))
    assert r.returncode == 0, r.stderr
    assert "M(q)" in r.stdout and "G(q)" in r.stdout
    data = json.loads(out.read_text())
    q2 = -4.0
    np.testing.assert_allclose(data["M"], [[200 + 50 * np.cos(q2), 23.5 + 25 * np.cos(q2)], [23.5 + 25 * np.cos(q2), 122.5]], atol=1e-9)
    np.testing.assert_allclose(data["G"][1], 245.25 * np.cos(-9.0), atol=1e-9)


def test_solve_rest_to_rest_writes_json_plot_html(tmp_path):
    out = tmp_path / "plan.json"
    r = run_cli("solve", "rest-to-rest", "--objective", "tracking", "--integrator", "rk4", "--steps", "40",
                "--substeps", "2", "--json", str(out), "--plot", str(tmp_path / "p.png"), "--html", str(tmp_path / "a.html"))
    assert r.returncode == 0, r.stderr
    data = json.loads(out.read_text())
    for key in ("objective", "integrator", "steps", "solver", "success", "status", "iterations", "solve_time_s",
                "cost", "T", "t", "x", "u", "replay_terminal_error"):
        assert key in data
    assert data["success"] and data["replay_terminal_error"] < 1e-3
    assert np.allclose(data["x"][-1], [np.pi / 2, 0, 0, 0], atol=1e-6)
    assert (tmp_path / "p.png").stat().st_size > 10_000 and (tmp_path / "a.html").stat().st_size > 10_000


def test_solve_warns_when_plan_does_not_replay():
    # Euler N=20 satisfies its own discrete dynamics but misses x_f on the real arm.
    r = run_cli("solve", "rest-to-rest", "--objective", "tracking", "--integrator", "euler", "--steps", "20")
    assert r.returncode == 0, r.stderr
    assert "from x_f" in r.stderr and "--substeps" in r.stderr
    ok = run_cli("solve", "rest-to-rest", "--objective", "tracking", "--integrator", "rk4", "--steps", "100")
    assert ok.returncode == 0 and "from x_f" not in ok.stderr


def test_solve_failure_exits_1():
    r = run_cli("solve", "rest-to-rest", "--objective", "tracking", "--horizon", "0.05", "--steps", "10", "--solver", "ipopt")
    assert r.returncode == 1
    assert "solver failed" in r.stderr


def test_solve_bad_steps_exits_2():
    r = run_cli("solve", "rest-to-rest", "--steps", "0")
    assert r.returncode == 2 and "must be >= 1" in r.stderr


def test_mpc_cli_writes_json(tmp_path):
    out = tmp_path / "mpc.json"
    r = run_cli("mpc", "rest-to-rest", "--duration", "2", "--noise-var", "0.01", "--seed", "1", "--json", str(out),
                "--plot", str(tmp_path / "m.png"), "--no-progress")
    assert r.returncode == 0, r.stderr
    data = json.loads(out.read_text())
    for key in ("t", "x", "u", "step_solve_time_s", "final_state", "final_error"):
        assert key in data
    assert len(data["u"]) == 20 and len(data["step_solve_time_s"]) == 20


def test_mpc_cli_bad_noise_exits_2():
    r = run_cli("mpc", "rest-to-rest", "--noise-var", "-1")
    assert r.returncode == 2 and "--noise-var" in r.stderr
