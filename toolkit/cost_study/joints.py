r"""1-DoF joints written in CasADi from a Pinocchio model: the pieces the hand-written
Lagrange formulations (:mod:`.lagrange`) build their kinematics from."""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin

from ..exceptions import ParameterError

__all__ = ["check_vector_space", "homogeneous", "joint_axis", "joint_motion", "skew", "state_symbols"]

_AXES = {"X": np.array([1.0, 0.0, 0.0]), "Y": np.array([0.0, 1.0, 0.0]), "Z": np.array([0.0, 0.0, 1.0])}


def joint_axis(model: pin.Model, j: int) -> tuple[str, np.ndarray]:
    """('revolute' | 'prismatic', unit axis in the joint frame) of the 1-DoF joint ``j``.

    Raises:
        ParameterError: joint ``j`` is not a revolute or prismatic 1-DoF joint.
    """
    joint = model.joints[j]
    short = joint.shortname()
    if short in {"JointModelRX", "JointModelRY", "JointModelRZ"}:
        return "revolute", _AXES[short[-1]]
    if short in {"JointModelPX", "JointModelPY", "JointModelPZ"}:
        return "prismatic", _AXES[short[-1]]
    if short in {"JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned"}:
        kind = "revolute" if "Revolute" in short else "prismatic"
        return kind, np.asarray(joint.axis, dtype=np.float64)
    raise ParameterError(
        f"joint '{model.names[j]}' is a {short}: the hand-written Lagrange formulations "
        "support 1-DoF revolute and prismatic joints only"
    )


def skew(e: np.ndarray) -> np.ndarray:
    """The cross-product matrix [e]×, [e]× x = e × x."""
    return np.array([[0.0, -e[2], e[1]], [e[2], 0.0, -e[0]], [-e[1], e[0], 0.0]])


def joint_motion(kind: str, axis: np.ndarray, qj: ca.SX) -> tuple[ca.SX, ca.SX]:
    """Rotation (3×3) and translation (3, m) of a 1-DoF joint at coordinate ``qj``.

    Revolute: Rodrigues R = I + sin q [e]× + (1 − cos q) [e]×², no translation.
    Prismatic: R = I, p = e q.
    """
    if kind == "prismatic":
        return ca.SX.eye(3), ca.DM(axis) * qj
    K = ca.DM(skew(axis))
    K2 = ca.DM(skew(axis) @ skew(axis))
    return ca.SX.eye(3) + ca.sin(qj) * K + (1 - ca.cos(qj)) * K2, ca.SX.zeros(3)


def homogeneous(R: Any, p: Any) -> ca.SX:
    """The 4×4 homogeneous transform [[R, p], [0, 1]]."""
    T = ca.SX.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def check_vector_space(model: pin.Model) -> None:
    """Refuse a model that is not a tree of 1-DoF joints (nq = nv = njoints − 1).

    Raises:
        ParameterError: the model has a multi-DoF joint or a configuration manifold.
    """
    if model.nq != model.nv or model.nv != model.njoints - 1:
        raise ParameterError(
            "the hand-written Lagrange formulations need a model of 1-DoF joints "
            f"(nq = nv = njoints − 1), got nq={model.nq}, nv={model.nv}, njoints={model.njoints}"
        )


def state_symbols(n: int) -> tuple[ca.SX, ca.SX, ca.SX]:
    """SX symbols q (rad or m), v = q̇ and a = q̈, each of size n."""
    return ca.SX.sym("q", n), ca.SX.sym("v", n), ca.SX.sym("a", n)
