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


# -- --scene: bad scenes and impossible motions are refused naming the file, field or pair --
SCENES = {
    "cone": '[obstacles.party_hat]\nshape = "cone"\nradius = 0.1\nposition = [0.5, 0.0, 0.4]\n',
    "negative": '[obstacles.ball]\nshape = "sphere"\nradius = -0.1\nposition = [0.5, 0.0, 0.4]\n',
    "blob": '[obstacles.blob]\nshape = "sphere"\nradius = 0.3\nposition = [0.0, 0.0, 0.4]\n',
    "wall": '[obstacles.wall]\nshape = "box"\nsize = [0.02, 4.0, 4.0]\nposition = [0.45, 0.0, 0.0]\n',
}
REACH = ["solve", "reach", "--robot", "panda", "--position", "0.6 0.0 0.3", "--no-compile"]


def run_in_process(capsys, *args):
    """(exit code, stdout, stderr) of the command run in this process (no start-up cost)."""
    from pinmpc.cli import main

    code = main(list(args))
    out = capsys.readouterr()
    return code, out.out, out.err


def _scene(tmp_path, name):
    path = tmp_path / f"{name}.toml"
    path.write_text(SCENES[name])
    return str(path)


def test_a_scene_with_an_unknown_shape_or_a_negative_radius_exits_2_naming_the_field(tmp_path, capsys):
    code, out, err = run_in_process(capsys, *REACH, "--scene", _scene(tmp_path, "cone"))
    assert code == 2 and "cone.toml: obstacle 'party_hat': shape must be one of" in _last_line(err)
    code, out, err = run_in_process(capsys, *REACH, "--scene", _scene(tmp_path, "negative"))
    assert code == 2 and "negative.toml: obstacle 'ball': radius: must be > 0" in _last_line(err)


def test_a_start_inside_an_obstacle_exits_2_naming_the_pair(tmp_path, capsys):
    code, out, err = run_in_process(capsys, *REACH, "--scene", _scene(tmp_path, "blob"))
    assert code == 2
    assert _last_line(err).startswith("pinmpc: error: x0 is in collision: link 'panda_link")
    assert "inside obstacle 'blob'" in err


def test_a_target_behind_a_wall_exits_2_naming_the_pair(tmp_path, capsys):
    code, out, err = run_in_process(capsys, *REACH, "--scene", _scene(tmp_path, "wall"))
    assert code == 2, out
    line = _last_line(err)
    assert "no posture of panda found that reaches the target [0.6, 0.0, 0.3] m clear of the obstacles" in line
    assert "obstacle 'wall'" in line


def test_scene_options_that_do_not_apply_are_refused(tmp_path, capsys):
    code, out, err = run_in_process(capsys, "solve", "pgk6-rest-to-rest", "--scene", _scene(tmp_path, "wall"))
    assert code == 2 and "--scene does not apply" in err



def test_the_html_draws_the_scene_and_the_collision_primitives(tmp_path, capsys, moving_scene, check_world_drawing):
    html = tmp_path / "plan.html"
    code, out, err = run_in_process(capsys, "solve", "rest-to-rest", "--robot", "ur5", "--steps", "10", "--substeps", "1",
                                    "--horizon", "2", "--max-iter", "1", "--scene", moving_scene,
                                    "--no-self-collision", "--html", str(html))
    assert code == 1 and f"wrote {html}" in out  # one iteration: the plan fails, and is drawn all the same
    check_world_drawing(html)


def test_the_html_draws_no_world_without_a_collision_constraint(tmp_path, capsys, animation_commands):
    html = tmp_path / "plan.html"
    code, out, err = run_in_process(capsys, "solve", "rest-to-rest", "--robot", "ur5", "--steps", "10", "--substeps", "1",
                                    "--max-iter", "1", "--no-self-collision", "--html", str(html))
    assert code == 1 and f"wrote {html}" in out
    assert not any("/pinmpc/" in c.get("path", "") for c in animation_commands(html))
