"""``pinmpc solve``: a failure exits 1 with its cause in one line, a plan that meets its
checks at an iteration limit exits 0 with a warning that says which checks it passed; with
--scene, bad scenes exit 2, the plan goes around the obstacles and --html draws them."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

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
    # The exact Hessian: without a compiler 'auto' times a trial of both, and a busy machine may choose either.
    r = run_cli(*SOLVE, "--horizon", "0.05", "--steps", "10", "--hessian", "exact")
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


# -- a reach around a box that stands across the free path: the scene files of scenes/ --
SCENES_DIR = Path(__file__).resolve().parents[3] / "scenes"


def _ur10_urdf() -> Path:
    from toolkit.robot import example_robot_data_dir

    return example_robot_data_dir() / "ur_description" / "urdf" / "ur10_robot.urdf"


def _reach_around_the_box(capsys, tmp_path, robot, scene, position, *options):
    """Solve the reach with and without the scene; the plan with it reaches the target with
    its meshes clear (coal), the plan without it passes through the box. The frame's
    position is computed by plain Pinocchio on the URDF."""
    import pinocchio as pin
    from toolkit.robot import load_robot
    from mpc.world import CollisionConstraint, load_scene

    target = np.array([float(v) for v in position.split()])
    args = ["solve", "reach", "--robot", robot, "--position", position, *options]
    code, out, err = run_in_process(capsys, *args, "--scene", str(scene), "--collision-margin", "0.04",
                                    "--json", str(tmp_path / "around.json"))
    assert code == 0, err
    around = json.loads((tmp_path / "around.json").read_text())
    assert around["verdict"] == "solved" and around["min_distance"] >= 0
    urdf = load_robot(robot).urdf_path
    model = pin.buildModelFromUrdf(str(urdf))
    data, tool = model.createData(), model.getFrameId("tool0")
    for x in (around["x"][-1], around["feedback_replay_x"][-1]):  # the plan's end and the plant's
        pin.framesForwardKinematics(model, data, np.asarray(x[:model.nq]))
        assert np.linalg.norm(data.oMf[tool].translation - target) < 1e-4

    code, out, err = run_in_process(capsys, *args, "--json", str(tmp_path / "free.json"))
    assert code == 0, err
    free = np.asarray(json.loads((tmp_path / "free.json").read_text())["x"])
    box = CollisionConstraint(load_robot(robot), load_scene(scene), self_collision=False)
    assert box.closest_approach(free[:, :model.nq], np.zeros(len(free))).min_distance < 0  # through the box


def test_ur5_reaches_around_a_box_across_its_free_path(capsys, tmp_path):
    _reach_around_the_box(capsys, tmp_path, "ur5", SCENES_DIR / "ur5_box.toml", "0.4 0.3 0.3", "--steps", "20")


@pytest.mark.slow
def test_an_arm_given_by_its_urdf_reaches_around_a_box_across_its_free_path(capsys, tmp_path):
    _reach_around_the_box(capsys, tmp_path, str(_ur10_urdf()), SCENES_DIR / "ur10_box.toml", "0.6 0.4 0.4",
                          "--frame", "tool0", "--steps", "20")
