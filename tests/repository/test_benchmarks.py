"""The benchmark scripts import and parse their arguments (their speed is never asserted)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPTS = sorted((ROOT / "benchmarks").glob("*.py"))


@pytest.mark.parametrize("script", SCRIPTS, ids=[s.stem for s in SCRIPTS])
def test_benchmark_script_starts(script):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run([sys.executable, str(script), "--help"], capture_output=True, text=True, env=env, timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "usage:" in proc.stdout


@pytest.mark.slow
def test_robots_benchmark_quick_runs_and_reports_every_stage(tmp_path):
    """benchmarks/robots.py --quick (the arm: cold and warm builds, a second target, solve,
    closed loops) runs to the end and writes its JSON; no time is asserted."""
    # The installed package (a clean checkout's toolkit has no compiled bridge); a developer's PYTHONPATH is kept.
    env = dict(os.environ)
    out = tmp_path / "robots.json"
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "robots.py"), "--quick", "--json", str(out)],
                          capture_output=True, text=True, env=env, timeout=1200)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "| planar_2dof |" in proc.stdout and "## Failures" in proc.stdout
    arm = json.loads(out.read_text())["results"]["planar_2dof"]
    for stage in ("build_ocp", "build_rti", "second_target", "solve", "mpc"):
        assert "error" not in arm[stage], (stage, arm[stage])
    assert arm["build_rti"]["cold_codegen"]["cached"] is False  # the cold build had an empty cache
    assert arm["build_rti"]["warm_all_cached"]
    assert arm["second_target"]["rti"]["cached"]  # a new target reuses the compiled code
    assert arm["solve"]["success"]
    assert arm["mpc"]["rti"]["failed_steps"] == 0 and arm["mpc"]["rti"]["steps_timed"] > 0
    assert "reach_solve" in arm  # measured, or its failure recorded
    assert out.with_suffix(".md").exists()


@pytest.mark.slow
def test_plan_analysis_benchmark_quick_writes_every_row(tmp_path):
    """benchmarks/plan_analysis.py --quick: the NMPC step and solve rows, with and without the
    old per-step work and the analysis, in its JSON; the optima agree (no time is asserted)."""
    out = tmp_path / "plan_analysis.json"
    script = ROOT / "benchmarks" / "plan_analysis.py"
    proc = subprocess.run([sys.executable, str(script), "--quick", "--json", str(out)],
                          capture_output=True, text=True, env=dict(os.environ), timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = json.loads(out.read_text())
    assert set(report["steps"]) == {"arm seed_mpc_problem", "ur5 joint_space_mpc_problem"}
    assert set(report["solves"]) == {"arm seed tracking rk4 N=100", "ur5 joint_space_problem"}
    for case in report["steps"].values():
        assert set(case["rows"]) == {"now", "now + old per-step work"}
        assert case["same_torques"] and case["same_iterations"]
        assert all(r["median_ms"] > 0 and r["p99_ms"] >= r["median_ms"] for r in case["rows"].values())
    for case in report["solves"].values():
        assert set(case["rows"]) == {"now (solve)", "solve + analysis asked", "analysis alone"}
        assert case["same_optimum"] and case["status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    assert "x now" in proc.stdout


@pytest.mark.slow
def test_robustness_benchmark_quick_classifies_and_times_every_case(tmp_path):
    """benchmarks/robustness.py --quick (the arm: two tasks, the default and one random start,
    each a ``pinmpc`` subprocess): every case has a class, a wall time and its command line;
    a success has its independent check; no time is asserted."""
    out = tmp_path / "robustness.json"
    script = ROOT / "benchmarks" / "robustness.py"
    proc = subprocess.run([sys.executable, str(script), "--quick", "--json", str(out)],
                          capture_output=True, text=True, env=dict(os.environ), timeout=1200)
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = json.loads(out.read_text())
    meta, cases = report["meta"], report["cases"]
    assert meta["complete"] and meta["robots"] == ["planar_2dof"] and len(meta["loadavg_before"]) == 3
    assert {(c["task"], c["start"]) for c in cases} == {
        (task, start) for task in ("rest-to-rest", "circle-rti")
        for start in ("default", "random 1")}
    for case in cases:
        assert case["class"] in ("succeeded", "refused", "failed", "timeout", "crashed"), case
        assert case["wall_s"] > 0 and case["compile_s"] >= 0
        assert case["argv"][:1] == ["pinmpc"] and "--robot" in case["argv"]
        assert (case["reason"] is None) == (case["class"] == "succeeded")
        if case["class"] == "succeeded":
            assert "failed" in case["check"] or "skipped" in case["check"], case["check"]
    assert report["summary"]["planar_2dof"]["cases"] == len(cases)
    assert set(report["robots"]["planar_2dof"]["starts"]) == {"default", "random 1"}
    assert "| planar_2dof |" in proc.stdout and "## Reasons" in proc.stdout
    assert out.with_suffix(".md").read_text().startswith("# Robustness benchmark")


@pytest.mark.slow
def test_collision_benchmark_quick_reports_free_and_scene_rows(tmp_path):
    """benchmarks/collision.py --quick (UR5, free space and one obstacle, plan and RTI loop on
    CasADi's VM): the scene row has its distance rows (pairs x N), a plan clear of the
    obstacle by coal and an RTI loop that kept the primitives apart; no time is asserted."""
    out = tmp_path / "collision.json"
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "collision.py"), "--quick", "--json", str(out)],
                          capture_output=True, text=True, env=dict(os.environ), timeout=1800)
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = json.loads(out.read_text())
    free, scene = report["cases"]
    assert (free["obstacles"], scene["obstacles"]) == (0, 1) and free["pairs"] == 0 < scene["pairs"]
    assert scene["rti"]["rows"] == scene["pairs"] * 10 and scene["plan"]["rows"] > 0
    assert scene["plan"]["verdict"] in ("solved", "acceptable") and scene["plan"]["min_distance"] >= 0.0
    assert scene["rti"]["min_primitive_distance"] >= 0.01 - 1e-3
    assert scene["rti"]["step_median_ms_ratio"] > 0 and "| ur5 | 1 | off |" in proc.stdout
