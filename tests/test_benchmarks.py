"""The benchmark scripts import and parse their arguments (their speed is never asserted)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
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
