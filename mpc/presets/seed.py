"""Seed 001 specifics: the arm's lumped parameters and the parameter-mismatch model.

The lumped parameters of seed 001's Table 2.1 (docs/design.md, section 'The 2-DoF planar arm'):
B(q) = [[b1 + b2 cos q2, b3 + b4 cos q2], [b3 + b4 cos q2, b5]],
C(q, q̇) = c1 sin q2 [[q̇2, q̇1 + q̇2], [−q̇1, 0]] with c1 = −b4, and
g(q) = [g1 cos q1 + g2 cos(q1 + q2), g2 cos(q1 + q2)].
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from mpc.exceptions import ProblemError
from toolkit import dynamics
from toolkit.robot import Robot, load_robot

__all__ = ["lumped_parameters", "mismatched_arm"]


def lumped_parameters(robot: Robot) -> dict[str, float]:
    """b1..b5, c1, g1, g2 of a 2-DoF planar arm, read off Pinocchio's M(q) and G(q)."""
    M0 = dynamics.mass_matrix(robot, [0.0, 0.0])
    Mpi = dynamics.mass_matrix(robot, [0.0, np.pi])
    b1 = 0.5 * (M0[0, 0] + Mpi[0, 0])
    b2 = 0.5 * (M0[0, 0] - Mpi[0, 0])
    b3 = 0.5 * (M0[0, 1] + Mpi[0, 1])
    b4 = 0.5 * (M0[0, 1] - Mpi[0, 1])
    G = dynamics.gravity(robot, [0.0, 0.0])
    return {"b1": b1, "b2": b2, "b3": b3, "b4": b4, "b5": M0[1, 1], "c1": -b4, "g1": G[0] - G[1], "g2": G[1]}


def mismatched_arm(b1: float = 180.0, b2: float = 45.0, robot: Robot | None = None) -> Robot:
    """The planar arm with B11 = b1 + b2 cos q2, changed through physical parameters.

    No change of link masses and centres alone gives b1 = 180 with b3, b5 and g1 kept
    (link 1 and the motor contribute only 27.5 kg m² to b1, mostly through m l²), so:
    - b2 = 2 m2 a1 l2: link 2's centre of mass moves to l2 = b2 / (2 m2 a1) and its
      inertia about the CoM grows so that I2 + m2 l2² = b3 stays (b5 stays too);
    - b1: link 1's inertia about its CoM shrinks toward zero and the reflected rotor
      inertia of joint 1 (armature) takes up the rest.
    Lumped parameters that move as well: b4 = −c1 = b2 / 2 and g2 = m2 l2 g.
    """
    base = robot if robot is not None else load_robot("planar_2dof")
    model = base.model.copy()
    lp = lumped_parameters(base)
    link2 = model.inertias[2]
    m2 = link2.mass
    a1 = float(np.linalg.norm(model.jointPlacements[2].translation))
    l2 = b2 / (2.0 * m2 * a1)
    I2 = lp["b3"] - m2 * l2**2
    if l2 <= 0 or I2 < 0:
        raise ProblemError(f"b2 = {b2} cannot be realised (l2 = {l2:.3g} m, I2 = {I2:.3g} kg m²)")
    model.inertias[2] = pin.Inertia(m2, np.array([l2, 0.0, 0.0]), np.diag([0.1, I2, I2]))
    # b1 = (link 1 + motor about joint 1) + armature_1 + b3 + m2 a1²: only the first two move.
    delta = b1 - lp["b1"]
    link1 = model.inertias[1]
    I1c = np.array(link1.inertia)
    take = max(delta, -(I1c[2, 2] - I1c[0, 0]))  # link 1's own share, down to a thin rod
    I1c[2, 2] += take
    I1c[1, 1] = I1c[2, 2]
    model.inertias[1] = pin.Inertia(link1.mass, np.array(link1.lever), I1c)
    armature = np.array(model.armature)
    armature[0] += delta - take
    if armature[0] < 0:
        raise ProblemError(f"b1 = {b1} cannot be realised: joint 1's rotor inertia would be {armature[0]:.3g}")
    model.armature = armature
    return base.with_model(model, f"{base.name}_b1_{b1:g}_b2_{b2:g}")
