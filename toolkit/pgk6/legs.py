"""The structure of a 6-PGK tree: its platform joints and its six P-S-U legs.

Reads a loaded 24-DoF tree (:class:`~toolkit.robot.Robot`) and its validated loop
closures (:class:`~.schema.LoopClosure`) and checks that they describe the mechanism
the kinematics assume: a platform on PX-PY-PZ-RZ-RY-RX joints from the world, six
vertical rails on the base, a universal joint (RX then RY) per leg on the platform, and
named URDF frames where the loops say. See docs/design.md, section 'The 6-PGK parallel robot'.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..exceptions import RobotLoadError
from ..robot import Robot
from .schema import LoopClosure, Placement

__all__ = ["Leg", "read_leg", "read_platform_joints"]

_PLATFORM_TYPES = ("JointModelPX", "JointModelPY", "JointModelPZ", "JointModelRZ", "JointModelRY", "JointModelRX")


@dataclass(frozen=True)
class Leg:
    """One P-S-U leg as found in the tree.

    Attributes:
        name: leg name (``leg1`` …).
        rail_joint, u1_joint, u2_joint: Pinocchio joint ids of the actuated rail and the
            two revolute joints of the universal joint.
        rail_q, u1_q, u2_q: their indices in q (= in v: every joint has one DoF).
        base_point: rail origin b_i in the world (m).
        socket: socket offset c_i in the rail joint's frame (m).
        platform_point: universal-joint centre p_i in the platform frame (m).
        universal_rotation: R_u,i, the universal joint's frame in the platform frame.
        length: rod length L (m).
        stroke: (lower, upper) slider position limits (m).
        force_limit: actuator force bound (N), from the URDF effort limit.
        tip_placement, socket_placement: the loop-closure frames (pin.SE3) in the
            ``u2_joint`` and ``rail_joint`` frames.
    """

    name: str
    rail_joint: int
    u1_joint: int
    u2_joint: int
    rail_q: int
    u1_q: int
    u2_q: int
    base_point: np.ndarray
    socket: np.ndarray
    platform_point: np.ndarray
    universal_rotation: np.ndarray
    length: float
    stroke: tuple[float, float]
    force_limit: float
    tip_placement: pin.SE3
    socket_placement: pin.SE3


def _se3(placement: Placement) -> pin.SE3:
    return pin.SE3(pin.rpy.rpyToMatrix(np.array(placement.rpy)), np.array(placement.xyz))


def _joint(robot: Robot, name: str, source: Path, field: str) -> int:
    """Id of joint ``name``, given by the side data's ``field``."""
    if not robot.model.existJointName(name):
        raise RobotLoadError(f"{source}: {field}: unknown joint '{name}' in {robot.urdf_path.name}")
    return int(robot.model.getJointId(name))


def read_platform_joints(robot: Robot, names: list[str] | tuple[str, ...], source: Path) -> list[int]:
    """Joint ids of the platform's six joints, checked to be the serial chain
    PX-PY-PZ-RZ-RY-RX from the world with identity origins (so q_p are joint coordinates)."""
    model = robot.model
    joints = [_joint(robot, n, source, f"parallel.platform_joints[{k}]") for k, n in enumerate(names)]
    parent = 0
    for k, jid in enumerate(joints):
        j = model.joints[jid]
        if j.shortname() != _PLATFORM_TYPES[k] or model.parents[jid] != parent:
            raise RobotLoadError(
                f"{robot.urdf_path}: platform joint '{names[k]}' must be {_PLATFORM_TYPES[k][10:]} and the child "
                f"of joint {parent} (got {j.shortname()[10:]}, parent {model.parents[jid]})")
        if not model.jointPlacements[jid].isIdentity(1e-12):
            raise RobotLoadError(f"{robot.urdf_path}: platform joint '{names[k]}' must have an identity origin")
        parent = jid
    return joints


def read_leg(robot: Robot, platform_joint: int, k: int, entry: LoopClosure, source: Path) -> Leg:
    """Leg ``k`` (0-based) from its loop closure, checked against the tree.

    ``platform_joint`` is the id of the platform's last joint (the universal joints' parent).
    """
    model = robot.model
    where = f"{source}: loop {k + 1}"
    u2 = _joint(robot, entry.rod_tip_joint, source, f"loop[{k}].rod_tip_joint")
    rail = _joint(robot, entry.socket_joint, source, f"loop[{k}].socket_joint")
    u1 = int(model.parents[u2])
    tip = _se3(entry.rod_tip_placement)
    sock = _se3(entry.socket_placement)
    checks = [
        (model.joints[rail].shortname() == "JointModelPZ" and model.parents[rail] == 0,
         f"socket joint '{entry.socket_joint}' must be a prismatic joint along z on the base"),
        (np.allclose(model.jointPlacements[rail].rotation, np.eye(3), atol=1e-12),
         f"socket joint '{entry.socket_joint}' must not rotate its frame (vertical rail)"),
        (model.joints[u2].shortname() == "JointModelRY" and model.jointPlacements[u2].isIdentity(1e-12),
         f"rod-tip joint '{entry.rod_tip_joint}' must be a revolute joint about y at its parent's origin"),
        (model.joints[u1].shortname() == "JointModelRX" and model.parents[u1] == platform_joint,
         f"the parent of '{entry.rod_tip_joint}' must be a revolute joint about x on the platform"),
        (np.allclose(tip.translation[:2], 0.0, atol=1e-12) and tip.translation[2] < 0,
         "rod_tip_placement must be (0, 0, -L) with L > 0"),
    ]
    for ok, message in checks:
        if not ok:
            raise RobotLoadError(f"{where}: {message}")
    # The named frames of the URDF (rod tip, socket) must sit where the loop says.
    for key, frame, jid, placement in (("rod_tip_frame", entry.rod_tip_frame, u2, tip),
                                       ("socket_frame", entry.socket_frame, rail, sock)):
        if frame is None:
            continue
        if not model.existFrame(frame):
            raise RobotLoadError(f"{where}: {key} '{frame}' is not a frame of {robot.urdf_path.name}")
        f = model.frames[model.getFrameId(frame)]
        if f.parentJoint != jid or not f.placement.isApprox(placement, 1e-9):
            raise RobotLoadError(
                f"{where}: {key} '{frame}' is at {np.round(f.placement.translation, 6).tolist()} on joint "
                f"{model.names[f.parentJoint]}, the loop says {np.round(placement.translation, 6).tolist()} on "
                f"{model.names[jid]}: URDF and side data disagree; regenerate both")
    lo = float(model.lowerPositionLimit[model.idx_qs[rail]])
    hi = float(model.upperPositionLimit[model.idx_qs[rail]])
    if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
        raise RobotLoadError(f"{where}: joint '{entry.socket_joint}' needs finite stroke limits, got [{lo}, {hi}]")
    return Leg(
        name=entry.name or f"leg{k + 1}",
        rail_joint=rail, u1_joint=u1, u2_joint=u2,
        rail_q=int(model.idx_qs[rail]), u1_q=int(model.idx_qs[u1]), u2_q=int(model.idx_qs[u2]),
        base_point=np.array(model.jointPlacements[rail].translation),
        socket=np.array(sock.translation),
        platform_point=np.array(model.jointPlacements[u1].translation),
        universal_rotation=np.array(model.jointPlacements[u1].rotation),
        length=float(-tip.translation[2]),
        stroke=(lo, hi),
        force_limit=float(model.effortLimit[model.idx_vs[rail]]),
        tip_placement=tip, socket_placement=sock,
    )
