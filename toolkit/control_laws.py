r"""The seed's computed-torque laws, written once over :class:`~toolkit.protocols.DynamicsProtocol`.

With the commanded acceleration a* = q̈_d + K_v ė + K_p e (e = q_d − q, ė = q̇_d − q̇;
:meth:`toolkit.controllers.Controller.commanded_acceleration`) and the model's actuation
map τ ↦ u (identity for a serial arm, τ_a = J_a^{-T} τ_p for the 6-PGK):

=====================  ==========================================  ==============
function               generalised force τ (then u = actuation(τ))  seed 000
=====================  ==========================================  ==============
:func:`computed_torque`  τ = M(q) a* + C(q, q̇) q̇ + G(q)             equation 3
:func:`low_speed`        τ = diag(M(q)) a* + G(q)                   equation 6
:func:`newton_euler`     τ = RNEA(q, q̇, a*)                         equation 7
:func:`pd_gravity`       τ = m̄ ∘ (K_p e + K_v ė) + G(q)             baseline
=====================  ==========================================  ==============

:class:`RobotDynamics` is the protocol for a serial :class:`~toolkit.robot.Robot`, through
:mod:`toolkit.dynamics` (Pinocchio's CRBA, RNEA and generalised gravity).

Units: SI (rad, rad/s, rad/s², N m; m and N for prismatic joints).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from . import dynamics
from .exceptions import ParameterError
from .protocols import DynamicsProtocol
from .robot import Robot

__all__ = ["RobotDynamics", "as_dynamics", "computed_torque", "low_speed", "newton_euler", "pd_gravity"]


class RobotDynamics:
    """:class:`~toolkit.protocols.DynamicsProtocol` of a fixed-base robot with nq = nv.

    The actuation map is the identity (one actuator per joint) and the actuator limits
    are the URDF's effort limits.
    """

    def __init__(self, robot: Robot) -> None:
        if not isinstance(robot, Robot):
            raise ParameterError(f"robot must be a toolkit Robot, got {type(robot).__name__}")
        if robot.nq != robot.nv:  # continuous joints are in their angle chart already
            raise ParameterError(
                f"robot '{robot.name}' has nq = {robot.nq} != nv = {robot.nv}, joints "
                f"{', '.join(robot.non_vector_joints)}: the joint-space controllers need a vector configuration "
                "(no free flyer, no spherical joints)"
            )
        self.robot = robot
        self.name = robot.name
        self.nv = robot.nv

    @property
    def source(self) -> Robot:
        return self.robot

    @property
    def actuator_limit(self) -> np.ndarray | None:
        """The URDF's effort limits (N m, N), or None when some are missing or not positive."""
        effort = np.asarray(self.robot.model.effortLimit, dtype=np.float64)
        if effort.shape != (self.nv,) or not np.all(np.isfinite(effort)) or np.any(effort <= 0):
            return None
        return effort.copy()

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        return dynamics.mass_matrix(self.robot, q)

    def nonlinear_effects(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        return dynamics.nonlinear_effects(self.robot, q, v)

    def gravity(self, q: np.ndarray) -> np.ndarray:
        return dynamics.gravity(self.robot, q)

    def inverse_dynamics(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        return dynamics.inverse_dynamics(self.robot, q, v, a)

    def actuation(self, q: np.ndarray, tau: np.ndarray) -> np.ndarray:
        return tau

    def __repr__(self) -> str:
        return f"RobotDynamics({self.name!r})"


def as_dynamics(model: Any) -> DynamicsProtocol:
    """A :class:`~toolkit.robot.Robot` as :class:`RobotDynamics`; a protocol object as is."""
    if isinstance(model, Robot):
        return RobotDynamics(model)
    if isinstance(model, DynamicsProtocol):
        return model
    raise ParameterError(f"the controller's model must be a toolkit Robot or a DynamicsProtocol, "
                         f"got {type(model).__name__}")


def computed_torque(model: DynamicsProtocol, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Seed equation 3: u = actuation(M(q) a* + C(q, q̇) q̇ + G(q)), with C q̇ + G = h(q, q̇)."""
    h = model.nonlinear_effects(q, v)  # first: a model may evaluate M, h, G at one state at once
    return model.actuation(q, model.mass_matrix(q) @ a + h)


def low_speed(model: DynamicsProtocol, q: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Seed equation 6: C dropped and M replaced by its diagonal, u = actuation(diag(M(q)) a* + G(q))."""
    return model.actuation(q, np.diag(model.mass_matrix(q)) * a + model.gravity(q))


def newton_euler(model: DynamicsProtocol, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Seed equation 7: u = actuation(RNEA(q, q̇, a*)), one O(n) recursion instead of M and h."""
    return model.actuation(q, model.inverse_dynamics(q, v, a))


def pd_gravity(model: DynamicsProtocol, q: np.ndarray, e: np.ndarray, edot: np.ndarray, kp: np.ndarray,
               kv: np.ndarray, inertia: np.ndarray) -> np.ndarray:
    """PD plus gravity compensation: u = actuation(m̄ ∘ (K_p e + K_v ė) + G(q)), m̄ (n,) the
    inertia that turns the acceleration gains (1/s², 1/s) into force gains."""
    return model.actuation(q, inertia * (kp * e + kv * edot) + model.gravity(q))
