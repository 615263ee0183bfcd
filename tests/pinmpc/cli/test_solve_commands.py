"""``pinmpc solve``: a failure exits 1 with its cause in one line, a plan that meets its
checks at an iteration limit exits 0 with a warning that says which checks it passed."""

import json
import subprocess
import sys
from pathlib import Path

PINMPC = str(Path(sys.executable).with_name("pinmpc"))
#: The seed arm's rest-to-rest on IPOPT without compiling: quick to build and to solve.
SOLVE = ["solve", "rest-to-rest", "--solver", "ipopt", "--no-compile"]


def run_cli(*args):
    return subprocess.run([PINMPC, *args], capture_output=True, text=True)


def _last_line(text: str) -> str:
    return text.strip().splitlines()[-1]


def test_a_plan_that_meets_its_checks_at_the_iteration_limit_is_acceptable(tmp_path):
    out = tmp_path / "plan.json"
    r = run_cli(*SOLVE, "--max-iter", "18", "--json", str(out))
    assert r.returncode == 0, r.stderr
    assert "acceptable (Maximum_Iterations_Exceeded)" in r.stdout
    warning = [line for line in r.stderr.splitlines() if line.startswith("pinmpc: warning:")]
    assert len(warning) == 1 and "iteration limit (18" in warning[0]
    assert "but the plan meets its checks: defects" in warning[0] and "feedback replay ends" in warning[0]
    data = json.loads(out.read_text())
    assert data["verdict"] == "acceptable" and data["stop"]["cause"] == "iteration limit"


def test_a_real_failure_exits_1_with_its_cause():
    r = run_cli(*SOLVE, "--horizon", "0.05", "--steps", "10")
    assert r.returncode == 1
    line = _last_line(r.stderr)
    assert line.startswith("pinmpc: error: ipopt found the constraints locally infeasible") and "--horizon" in line
    assert "FAILED" in r.stdout and "why:" not in r.stdout  # the reason is the error line, once


def test_the_wall_time_limit_stops_the_solve():
    r = run_cli(*SOLVE, "--max-wall-time", "1e-9")
    assert r.returncode == 1
    assert _last_line(r.stderr).startswith("pinmpc: error: ipopt stopped at its wall-time limit (1e-09 s")
