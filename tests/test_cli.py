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
