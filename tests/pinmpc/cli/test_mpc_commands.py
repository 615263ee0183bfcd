"""``pinmpc mpc``: the closed loop's animation draws the world of its collision constraint; the RTI
among moving obstacles on the MuJoCo plant, checked on its own."""

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from pinmpc.cli import main

CROSSING = Path(__file__).resolve().parents[3] / "scenes" / "crossing_ball.toml"
REACH = ("mpc", "reach", "--robot", "panda", "--solver", "rti", "--position", "0.5 0.0 0.4", "--no-progress")


def _code(argv):
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code)


def test_the_html_draws_the_scene_and_the_collision_primitives(tmp_path, capsys, moving_scene, check_world_drawing):
    html = tmp_path / "loop.html"
    code = main(["mpc", "rest-to-rest", "--robot", "ur5", "--solver", "ipopt", "--max-iter", "3", "--duration", "0.1",
                 "--scene", moving_scene, "--no-self-collision", "--no-progress", "--html", str(html)])
    assert code in (0, 1) and f"wrote {html}" in capsys.readouterr().out  # 3 iterations a step may fail: it is drawn
    check_world_drawing(html)


def _ball_distances(t, x):
    """The smallest distance between panda's collision meshes and the crossing ball at each
    sample, by Pinocchio's kinematics and coal alone (the ball where the TOML puts it)."""
    import coal
    import pinocchio as pin

    from toolkit.robot import load_robot

    robot = load_robot("panda")
    model = robot.model
    geometry = pin.buildGeomFromUrdf(model, str(robot.urdf_path), pin.GeometryType.COLLISION,
                                     package_dirs=[str(d) for d in robot.package_dirs])
    data, gdata = model.createData(), pin.GeometryData(geometry)
    ball = tomllib.loads(CROSSING.read_text())["obstacles"]["ball"]
    times, positions = np.asarray(ball["motion"]["times"]), np.asarray(ball["motion"]["positions"])
    sphere = coal.Sphere(ball["radius"])
    out = np.full(len(t), np.inf)
    for k, (tk, xk) in enumerate(zip(t, x)):
        pin.forwardKinematics(model, data, np.asarray(xk[:model.nq]))
        pin.updateGeometryPlacements(model, data, geometry, gdata)
        centre = coal.Transform3s(np.eye(3), np.array([np.interp(tk, times, positions[:, i]) for i in range(3)]))
        for obj, placement in zip(geometry.geometryObjects, gdata.oMg):
            if obj.parentJoint == 0:  # the base's links do not move
                continue
            result = coal.DistanceResult()
            coal.distance(obj.geometry, coal.Transform3s(placement.rotation, placement.translation), sphere,
                          centre, coal.DistanceRequest(), result)
            out[k] = min(out[k], result.min_distance)
    return out


@pytest.mark.slow
def test_rti_reach_goes_around_a_ball_that_crosses_its_path_on_mujoco(tmp_path):
    """The ball crosses where the free reach's forearm passes: without the collision rows the
    arm goes through it; with them it reaches the target with no MuJoCo contact, and coal's
    distance of the meshes to the ball, recorded per sample, is positive at every one (and
    the same by plain Pinocchio and coal)."""
    pytest.importorskip("mujoco")
    free = tmp_path / "free.json"
    assert _code([*REACH, "--no-self-collision", "--duration", "1", "--json", str(free)]) == 0
    data = json.loads(free.read_text())
    assert _ball_distances(data["t"], data["x"]).min() < -0.02  # the free path goes through the ball

    out = tmp_path / "loop.json"
    assert _code([*REACH, "--scene", str(CROSSING), "--simulator", "mujoco", "--duration", "2",
                  "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    settings = data["settings"]
    assert settings["contacts"]["contacts"] == 0
    clearance = np.asarray(settings["clearance_m"])
    assert clearance.shape == (len(data["t"]),) and clearance.min() > 0
    assert settings["min_distance"] == pytest.approx(clearance.min())
    assert data["final_error"] < 1e-3  # reached the target
    ours = _ball_distances(data["t"], data["x"])
    assert ours.min() > 0
    # The CLI's clearance counts self pairs and the ball: never above the ball's alone.
    assert np.all(clearance <= ours + 1e-6)
