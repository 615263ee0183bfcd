"""pinmpc.cli.common: --lock-joints (parsed, merged with the robot's own, applied to every
command that loads a robot), --frame for every frame task, the message of a robot
without an end effector, and output folders checked for writing before any work."""

import argparse
import json

import pytest

from pinmpc.cli import main
from pinmpc.cli.common import joint_locks, locked_joints


def _code(argv):
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code)


def test_joint_locks_are_names_or_name_equals_position():
    assert joint_locks("head_pan=0.3, l_finger r_finger") == {"head_pan": 0.3, "l_finger": None, "r_finger": None}
    for text, needle in (("", "expected joint names"), ("=1", "expected NAME"), ("a=b", "a: expected a position"),
                         ("a=inf", "a: the position must be finite")):
        with pytest.raises(argparse.ArgumentTypeError, match=needle):
            joint_locks(text)


def test_locks_add_to_the_robots_own():
    args = argparse.Namespace(lock_joints={"panda_joint7": 0.2})
    assert locked_joints(args, "panda") == {"panda_finger_joint1": None, "panda_finger_joint2": None,
                                            "panda_joint7": 0.2}
    assert locked_joints(argparse.Namespace(lock_joints=None), "panda") is None  # the robot's own, by default
    assert locked_joints(args, "ur5") == {"panda_joint7": 0.2}


def test_dynamics_and_solve_take_lock_joints(tmp_path, capsys):
    out = tmp_path / "dyn.json"
    assert _code(["dynamics", "ur5", "--lock-joints", "shoulder_pan_joint=0.5 wrist_3_joint", "--json", str(out)]) == 0
    assert "nq=4, nv=4" in capsys.readouterr().out and len(json.loads(out.read_text())["q"]) == 4
    plan = tmp_path / "plan.json"
    assert _code(["solve", "rest-to-rest", "--robot", "ur5", "--steps", "10", "--lock-joints",
                  "shoulder_pan_joint wrist_1_joint wrist_2_joint wrist_3_joint", "--json", str(plan)]) == 0
    assert json.loads(plan.read_text())["x"][0].__len__() == 4  # two joints: q and v


@pytest.mark.parametrize("argv, needle", [
    (["dynamics", "ur5", "--lock-joints", "nope"], "cannot lock joint(s) nope: no such joint"),
    (["dynamics", "ur5", "--lock-joints", "elbow_joint=9"], "joint 'elbow_joint' locked at 9"),
    (["solve", "pgk6-rest-to-rest", "--lock-joints", "slider1"], "--lock-joints does not apply"),
    (["dynamics", "ur5", "--lock-joints", "a=b"], "a: expected a position"),
])
def test_bad_locks_exit_2_in_one_line(argv, needle, capsys):
    assert _code(argv) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1


THREE_LINK = """<?xml version="1.0"?>
<robot name="arm">
  <link name="base"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="20" velocity="3"/></joint>
  <link name="l1"><inertial><origin xyz="0 0 0.1"/><mass value="1"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.005"/></inertial></link>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.2"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="20" velocity="3"/></joint>
  <link name="l2"><inertial><origin xyz="0.15 0 0"/><mass value="1"/>
    <inertia ixx="0.005" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="tool_joint" type="fixed"><parent link="l2"/><child link="tool"/><origin xyz="0.3 0 0"/></joint>
  <link name="tool"/>
</robot>
"""


def test_a_urdf_without_an_end_effector_names_frame_and_the_side_file(tmp_path, capsys):
    path = tmp_path / "arm.urdf"
    path.write_text(THREE_LINK)
    for argv in (["solve", "reach", "--robot", str(path), "--position", "0.2 0 0.3"],
                 ["mpc", "circle", "--robot", str(path), "--duration", "0.1"]):
        assert _code(argv) == 2
        err = capsys.readouterr().err
        assert "--frame NAME" in err and str(tmp_path / "arm.toml") in err and "chains: tool" in err
        assert err.count("\n") == 1
    plan = tmp_path / "plan.json"
    # the tool at j1 = 0.5, j2 = -0.3 rad
    assert _code(["solve", "reach", "--robot", str(path), "--frame", "tool", "--position",
                  "0.251515993 0.137403813 0.288656062", "--no-compile", "--json", str(plan)]) == 0
    assert json.loads(plan.read_text())["success"]


def test_a_continuous_target_six_radians_away_is_taken_the_short_way(tmp_path, caplog):
    path = tmp_path / "wheel.urdf"
    path.write_text(THREE_LINK.replace('name="j1" type="revolute"', 'name="j1" type="continuous"')
                    .replace('<limit lower="-3" upper="3" effort="20" velocity="3"/>',
                             '<limit effort="20" velocity="3"/>'))
    plan = tmp_path / "plan.json"
    assert _code(["solve", "rest-to-rest", "--robot", str(path), "--q0", "0 0", "--qf", "6 0.5", "--steps", "20",
                  "--no-compile", "--json", str(plan)]) == 0
    assert "continuous joint 'j1': target 6 rad taken as -0.2832 rad" in caplog.text
    x = json.loads(plan.read_text())["x"]
    assert x[-1][0] == pytest.approx(6.0 - 2 * 3.141592653589793, abs=1e-6)


def test_an_output_folder_is_checked_for_writing_before_any_work(tmp_path, capsys):
    from pinmpc.cli.common import check_output_dir
    from toolkit.exceptions import ParameterError

    assert check_output_dir("--out", tmp_path / "new" / "deeper") == tmp_path / "new" / "deeper"
    assert not (tmp_path / "new").exists()  # probed, not created
    (tmp_path / "file").write_text("")
    with pytest.raises(ParameterError, match=r"--out x: exists and is not a directory"):
        check_output_dir("--out x", tmp_path / "file")
    with pytest.raises(ParameterError, match=r"--out y: cannot write in /sys"):  # a read-only mount, even for root
        check_output_dir("--out y", "/sys/pinmpc-probe/out")
    spec = tmp_path / "spec.toml"
    spec.write_text('name = "c"\nduration = 0.5\n[[controllers]]\nname = "ctc"\nkind = "ctc"\ndt = 0.01\n')
    # Before: the campaign started, then failed on its first write ("Operation not permitted", no option named).
    for argv, needle in ((["campaign", "run", str(spec), "--out", "/sys/pinmpc-probe/c"],
                          "pinmpc: error: --out /sys/pinmpc-probe/c: cannot write in /sys"),
                         (["campaign", "report", str(tmp_path), "--out", "/sys/pinmpc-probe/r"],
                          "pinmpc: error: --out /sys/pinmpc-probe/r: cannot write in /sys"),
                         (["pgk6", "generate", "--out", str(tmp_path / "file")], "exists and is not a directory")):
        assert _code(argv) == 2
        captured = capsys.readouterr()
        assert needle in captured.err and len(captured.err.strip().splitlines()) == 1 and "campaign '" not in captured.out
