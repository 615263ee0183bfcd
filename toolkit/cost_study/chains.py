"""Random serial chains of revolute joints, the robots of the cost study."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from ..exceptions import ParameterError
from ..robot import Robot

__all__ = ["chain_robot", "random_chain"]


def _random_rotational_inertia(rng: np.random.Generator, mass: float) -> np.ndarray:
    """Inertia (kg m²) about the centre of mass of a randomly sized, randomly turned box."""
    a, b, c = rng.uniform(0.05, 0.4, 3)
    principal = mass / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return Q @ principal @ Q.T


def random_chain(n: int, seed: int = 0) -> pin.Model:
    """A serial chain of ``n`` revolute joints with random geometry and inertias.

    Modified Denavit-Hartenberg geometry (Craig): joint i turns about its own z axis and
    sits at Trans_x(a) Rot_x(α) Trans_z(d) from joint i−1, with α ~ U(−π, π),
    a ~ U(0.1, 0.5) m, d ~ U(0, 0.3) m (the first joint at the origin, α = a = 0).
    Each link: mass ~ U(1, 10) kg, centre of mass ~ U(−0.2, 0.2)³ m in the joint frame,
    rotational inertia of a box with sides ~ U(0.05, 0.4) m turned at random (so it is
    physically consistent). Gravity 9.81 m/s² along −z; no armature. The parameters are
    drawn link by link, so chain n is the first n links of chain n + 1 (same seed).

    Args:
        n: number of joints, 1 ≤ n ≤ 64.
        seed: seed of the numpy Generator that draws the parameters.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= 64:
        raise ParameterError(f"the number of joints n must be an integer in [1, 64], got {n!r}")
    rng = np.random.default_rng(seed)
    model = pin.Model()
    model.name = f"chain_{n}"
    parent = 0
    for i in range(n):
        alpha = rng.uniform(-np.pi, np.pi) if i else 0.0
        a = rng.uniform(0.1, 0.5) if i else 0.0
        d = rng.uniform(0.0, 0.3)
        R = pin.utils.rotate("x", alpha)
        placement = pin.SE3(R, np.array([a, 0.0, 0.0]) + R @ np.array([0.0, 0.0, d]))
        joint = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint{i + 1}")
        mass = rng.uniform(1.0, 10.0)
        com = rng.uniform(-0.2, 0.2, 3)
        inertia = pin.Inertia(mass, com, _random_rotational_inertia(rng, mass))
        model.appendBodyToJoint(joint, inertia, pin.SE3.Identity())
        joint_frame = model.addJointFrame(joint, -1)
        model.addBodyFrame(f"link{i + 1}", joint, pin.SE3.Identity(), joint_frame)
        parent = joint
    model.gravity = pin.Motion(np.array([0.0, 0.0, -9.81]), np.zeros(3))
    return model


def chain_robot(model: pin.Model, name: str | None = None) -> Robot:
    """Wrap a Python-built model (e.g. :func:`random_chain`) as a :class:`Robot`."""
    label = name or model.name or "generated"
    return Robot(name=label, model=model, urdf_path=Path(f"<generated:{label}>"),
                 description="model built in Python (no URDF)")
