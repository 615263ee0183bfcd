"""Loop closures of the 6-PGK tree: the six rod-tip ↔ socket point constraints, their
residuals, and Pinocchio's constraint dynamics on the 24-DoF tree (the reference
simulator of the closed chain).

Loop i holds when the rod tip (``tip_placement`` in the ``u2`` joint's frame) and the
socket (``socket_placement`` in the rail joint's frame) coincide: 3 equations per loop,
18 in all, leaving 24 − 18 = 6 DoF. See docs/design.md, section 'The 6-PGK parallel robot'.
Units: SI (m, m/s, N).
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin

from ..robot import Robot
from ..symbolic import PointConstraint
from ..validation import as_vector
from .kinematics import is_symbolic
from .legs import Leg

__all__ = ["LoopClosures"]


class LoopClosures:
    """The loop closures of :class:`~.model.PGK6` (a mixin: ``tree``, ``legs``, ``rail_q``
    and ``nq`` are set by the model's constructor)."""

    tree: Robot
    legs: list[Leg]
    rail_q: np.ndarray
    nq: int

    def point_constraints(self) -> list[PointConstraint]:
        """The 6 loop closures as the bridge's 3-D point constraints (rod tip ↔ socket)."""
        return [PointConstraint(leg.u2_joint, leg.tip_placement, leg.rail_joint, leg.socket_placement)
                for leg in self.legs]

    def constraint_models(self, baumgarte_kp: float = 0.0, baumgarte_kd: float = 0.0) -> list[pin.RigidConstraintModel]:
        """Pinocchio ``RigidConstraintModel`` (CONTACT_3D, LOCAL) per loop, with Baumgarte gains
        (1/s², 1/s) set through ``setBaumgarteCorrectorParameters`` (Pinocchio 4 API)."""
        models = []
        for leg in self.legs:
            cm = pin.RigidConstraintModel(pin.ContactType.CONTACT_3D, self.tree.model, leg.u2_joint, leg.tip_placement,
                                          leg.rail_joint, leg.socket_placement, pin.ReferenceFrame.LOCAL)
            cm.name = leg.name
            cm.setBaumgarteCorrectorParameters(pin.BaumgarteCorrectorParameters(float(baumgarte_kp),
                                                                                float(baumgarte_kd)))
            models.append(cm)
        return models

    def loop_residuals(self, q: Any) -> np.ndarray:
        """Rod tip minus socket position in the world, per loop (m), (6, 3)."""
        q = as_vector(q, self.nq, "q")
        model, data = self.tree.model, self.tree.data
        pin.forwardKinematics(model, data, q)
        return np.array([(data.oMi[leg.u2_joint] * leg.tip_placement).translation
                         - (data.oMi[leg.rail_joint] * leg.socket_placement).translation for leg in self.legs])

    def loop_velocity_residuals(self, q: Any, v: Any) -> np.ndarray:
        """Rod tip minus socket velocity in the world, per loop (m/s), (6, 3)."""
        q, v = as_vector(q, self.nq, "q"), as_vector(v, self.nq, "v")
        model, data = self.tree.model, self.tree.data
        pin.forwardKinematics(model, data, q, v)

        def point_velocity(jid: int, placement: pin.SE3) -> np.ndarray:
            nu = data.v[jid]
            local = np.array(nu.linear) + np.cross(np.array(nu.angular), np.array(placement.translation))
            return np.array(data.oMi[jid].rotation) @ local

        return np.array([point_velocity(leg.u2_joint, leg.tip_placement)
                         - point_velocity(leg.rail_joint, leg.socket_placement) for leg in self.legs])

    def tree_forward_dynamics(self, q: Any, v: Any, tau: Any, *, baumgarte_kp: float = 0.0,
                              baumgarte_kd: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Pinocchio's constraint dynamics on the tree: (a (24,), λ (18,) loop forces, N).

        ``tau`` (24,) are the tree's joint forces (actuators on the rails: :meth:`tree_force`).
        """
        q, v, tau = as_vector(q, self.nq, "q"), as_vector(v, self.nq, "v"), as_vector(tau, self.nq, "tau")
        key = (float(baumgarte_kp), float(baumgarte_kd))
        cache = self.__dict__.setdefault("_constraint_cache", {})
        if key not in cache:
            cms = self.constraint_models(*key)
            cds = [cm.createData() for cm in cms]
            data = self.tree.model.createData()
            pin.initConstraintDynamics(self.tree.model, data, cms, cds)
            cache[key] = (cms, cds, data, pin.ProximalSettings(1e-12, 0.0, 1))
        cms, cds, data, prox = cache[key]
        a = pin.constraintDynamics(self.tree.model, data, q, v, tau, cms, cds, prox)
        return np.array(a), np.array(data.lambda_c)

    def tree_state_derivative(self, x: Any, tau_a: Any, *, baumgarte_kp: float = 0.0,
                              baumgarte_kd: float = 0.0) -> np.ndarray:
        """Ẋ = (v, a) of the tree state X = (q, v) (48,) under Pinocchio's constraint dynamics
        with actuator forces τ_a (N) on the rails: the reference simulator of the closed chain."""
        x = as_vector(x, 2 * self.nq, "x")
        n = self.nq
        a, _ = self.tree_forward_dynamics(x[:n], x[n:], self.tree_force(tau_a), baumgarte_kp=baumgarte_kp,
                                          baumgarte_kd=baumgarte_kd)
        return np.concatenate([x[n:], a])

    def tree_force(self, tau_a: Any) -> Any:
        """Tree joint forces B τ_a: the actuator forces on the rail joints, zero elsewhere (24,)."""
        if is_symbolic(tau_a):
            out = [ca.SX(0.0)] * self.nq if isinstance(tau_a, ca.SX) else [0.0] * self.nq
            for i, j in enumerate(self.rail_q):
                out[j] = tau_a[i]
            return ca.vertcat(*out)
        tau_a = as_vector(tau_a, 6, "tau_a")
        out = np.zeros(self.nq)
        out[self.rail_q] = tau_a
        return out
