r"""The computed-torque family of seed 000 (equations 3, 6, 7) and PD + gravity, one interface.

Every controller holds its own model (a :class:`~toolkit.robot.Robot`, which may differ
from the plant's: model mismatch) and the reference it tracks, and is stepped like a
do-mpc controller::

    ctrl = ComputedTorque(robot, reference, gains=10.0)   # ω = 10 rad/s on every joint
    tau = ctrl.make_step(t, q, v)                          # N m (N for prismatic joints)

With e = q_d − q, ė = q̇_d − q̇ and the commanded acceleration
a* = q̈_d + K_v ė + K_p e (K_p, K_v diagonal, per joint):

==================  ============================================  ==============
class               law                                           seed
==================  ============================================  ==============
ComputedTorque      τ = M(q) a* + C(q, q̇) q̇ + G(q)               equation 3
LowSpeed            τ = diag(M(q)) a* + G(q)   (C dropped,        equation 6
                    off-diagonal M dropped)
NewtonEuler         τ = RNEA(q, q̇, a*)                            equation 7
PDGravity           τ = m̄ ∘ (K_p e + K_v ė) + G(q)                baseline
==================  ============================================  ==============

With a perfect model, computed torque (and its Newton-Euler form, the same torque by a
different algorithm) gives the decoupled error dynamics ë + K_v ė + K_p e = 0
(seed eq. 5). :meth:`Gains.critically_damped` picks K_p = ω², K_v = 2ω, whose response
is e(t) = (e₀ + (ė₀ + ω e₀) t) e^{−ωt} (:func:`critically_damped_error`).

Gains are accelerations per unit error (1/s², 1/s); PD + gravity has no inertia in its
law, so its gains are scaled by m̄, the diagonal of the model's M at the reference's
start (kg m²), unless ``inertia`` is given.

Torque limits are optional: the law's torque is clipped to ±τ_max per joint, and the
clipped joints are reported (``last_saturated``, ``saturated_steps``).
"""

from __future__ import annotations

import logging
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from . import dynamics
from .exceptions import DimensionError, ParameterError
from .robot import Robot
from .trajectories import Reference, ReferenceSample
from .validation import as_finite, as_vector

logger = logging.getLogger(__name__)

__all__ = [
    "CONTROLLERS",
    "ComputedTorque",
    "Controller",
    "Gains",
    "LowSpeed",
    "NewtonEuler",
    "PDGravity",
    "TorqueLimit",
    "critically_damped_error",
    "make_controller",
]

TorqueLimit = float | Sequence[float] | np.ndarray | str | None


def _positive_vector(value: Any, n: int, name: str) -> np.ndarray:
    if np.ndim(value) == 0:
        try:
            arr = np.full(n, float(value))
        except (TypeError, ValueError):
            raise ParameterError(f"{name} must be a positive number or {n} positive numbers, got {value!r}") from None
    else:
        arr = as_vector(value, n, name)
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ParameterError(f"{name} must be positive and finite, got {arr}")
    return arr


@dataclass(frozen=True, eq=False)
class Gains:
    """Diagonal feedback gains per joint.

    Attributes:
        kp: K_p (1/s²), (n,), > 0.
        kv: K_v (1/s), (n,), > 0.
    """

    kp: np.ndarray
    kv: np.ndarray

    def __post_init__(self) -> None:
        kp = _positive_vector(self.kp, np.size(self.kp), "kp")
        kv = _positive_vector(self.kv, kp.size, "kv")
        object.__setattr__(self, "kp", kp)
        object.__setattr__(self, "kv", kv)

    @classmethod
    def critically_damped(cls, omega: float | Sequence[float] | np.ndarray, n: int) -> "Gains":
        """K_p = ω², K_v = 2ω: each joint's error is critically damped with natural
        frequency ω (rad/s), scalar or (n,)."""
        w = _positive_vector(omega, n, "omega")
        return cls(kp=w * w, kv=2.0 * w)

    @property
    def dim(self) -> int:
        return int(self.kp.size)

    @property
    def natural_frequency(self) -> np.ndarray:
        """ω = √K_p (rad/s)."""
        return np.sqrt(self.kp)

    @property
    def damping_ratio(self) -> np.ndarray:
        """ζ = K_v / (2 √K_p); 1 is critical damping."""
        return self.kv / (2.0 * np.sqrt(self.kp))


def critically_damped_error(
    t: float | np.ndarray, e0: float | np.ndarray, edot0: float | np.ndarray, omega: float | np.ndarray
) -> np.ndarray:
    r"""Solution of ë + 2ω ė + ω² e = 0: e(t) = (e₀ + (ė₀ + ω e₀) t) e^{−ωt}.

    ``t`` (s) of shape (N,) and per-joint e₀ (rad), ė₀ (rad/s), ω (rad/s) of shape (n,)
    give an (N, n) array; scalars broadcast.
    """
    t = np.asarray(t, dtype=np.float64)
    e0, edot0, omega = (np.asarray(x, dtype=np.float64) for x in (e0, edot0, omega))
    tt = t[..., None] if t.ndim and (e0.ndim or edot0.ndim or omega.ndim) else t
    return (e0 + (edot0 + omega * e0) * tt) * np.exp(-omega * tt)


def _torque_limit(robot: Robot, limit: TorqueLimit) -> np.ndarray | None:
    if limit is None:
        return None
    if isinstance(limit, str):
        if limit != "model":
            raise ParameterError(f"torque_limit must be a number, {robot.nv} numbers, 'model' or None, got '{limit}'")
        effort = np.asarray(robot.model.effortLimit, dtype=np.float64)
        if effort.shape != (robot.nv,) or not np.all(np.isfinite(effort)) or np.any(effort <= 0):
            raise ParameterError(f"robot '{robot.name}' has no usable effort limits in its model: {effort}")
        return effort.copy()
    return _positive_vector(limit, robot.nv, "torque_limit")


class Controller(ABC):
    """A joint-space tracking controller on its own model.

    Args:
        robot: the controller's model (may differ from the plant).
        reference: the desired motion (``reference.dim == robot.nq``).
        gains: :class:`Gains`, or ω (rad/s, scalar or per joint) for critically damped
            gains K_p = ω², K_v = 2ω.
        torque_limit: None (no limit), a positive bound (N m) for every joint or per joint,
            or ``"model"`` for the model's effort limits.

    Attributes:
        steps: calls of :meth:`make_step` since construction or :meth:`reset`.
        saturated_steps: how many of them clipped at least one joint.
        last_saturated: (nv,) bool, which joints the last step clipped.
        last_unclipped: (nv,) the law's torque before clipping at the last step.
    """

    name: ClassVar[str] = "controller"

    def __init__(self, robot: Robot, reference: Reference, gains: Gains | float | Sequence[float] | np.ndarray = 10.0,
                 *, torque_limit: TorqueLimit = None) -> None:
        if not isinstance(robot, Robot):
            raise ParameterError(f"robot must be a toolkit Robot, got {type(robot).__name__}")
        if not isinstance(reference, Reference):
            raise ParameterError(f"reference must have .dim and .sample(t), got {type(reference).__name__}")
        if robot.nq != robot.nv:
            raise ParameterError(
                f"robot '{robot.name}' has nq = {robot.nq} != nv = {robot.nv}: the joint-space controllers "
                "need a vector configuration (no free flyer, no spherical joints)"
            )
        if reference.dim != robot.nq:
            raise DimensionError(f"reference has {reference.dim} joints, robot '{robot.name}' has nq = {robot.nq}")
        self.robot = robot
        self.reference = reference
        self.gains = gains if isinstance(gains, Gains) else Gains.critically_damped(gains, robot.nv)
        if self.gains.dim != robot.nv:
            raise DimensionError(f"gains have {self.gains.dim} joints, robot '{robot.name}' has nv = {robot.nv}")
        self.torque_limit = _torque_limit(robot, torque_limit)
        self.reset()

    def reset(self) -> None:
        """Forget the saturation statistics."""
        self.steps = 0
        self.saturated_steps = 0
        self.last_saturated = np.zeros(self.robot.nv, dtype=bool)
        self.last_unclipped = np.zeros(self.robot.nv)

    # -- the pieces every law uses

    def tracking_error(self, t: float, q: np.ndarray, v: np.ndarray) -> tuple[ReferenceSample, np.ndarray, np.ndarray]:
        """The reference sample and e = q_d − q (rad), ė = q̇_d − q̇ (rad/s)."""
        ref = self.reference.sample(t)
        return ref, ref.q - q, ref.v - v

    def commanded_acceleration(self, ref: ReferenceSample, e: np.ndarray, edot: np.ndarray) -> np.ndarray:
        """a* = q̈_d + K_v ė + K_p e (rad/s²)."""
        return ref.a + self.gains.kv * edot + self.gains.kp * e

    @abstractmethod
    def law(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The control law's torque before any limit (N m), (nv,)."""

    # -- the interface

    def _checked(self, t: float, q: Any, v: Any) -> tuple[float, np.ndarray, np.ndarray]:
        return as_finite(t, "t (s)"), as_vector(q, self.robot.nq, "q"), as_vector(v, self.robot.nv, "v")

    def _limit(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.torque_limit is None:
            return tau, np.zeros(tau.size, dtype=bool)
        return np.clip(tau, -self.torque_limit, self.torque_limit), np.abs(tau) > self.torque_limit

    def torque(self, t: float, q: Any, v: Any) -> tuple[np.ndarray, np.ndarray]:
        """(τ within the limits (N m), bool mask of the clipped joints); no bookkeeping."""
        t, q, v = self._checked(t, q, v)
        return self._limit(np.asarray(self.law(t, q, v), dtype=np.float64).reshape(-1))

    def make_step(self, t: float, q: Any, v: Any) -> np.ndarray:
        """Joint torque τ (N m) for the measured state (q, v) at time t (s), limits applied."""
        t, q, v = self._checked(t, q, v)
        self.last_unclipped = np.asarray(self.law(t, q, v), dtype=np.float64).reshape(-1)
        tau, self.last_saturated = self._limit(self.last_unclipped)
        self.steps += 1
        if self.last_saturated.any():
            self.saturated_steps += 1
        return tau

    @property
    def saturation_fraction(self) -> float:
        """Share of the steps that clipped at least one joint."""
        return self.saturated_steps / self.steps if self.steps else 0.0

    def __repr__(self) -> str:
        return f"{type(self).__name__}(robot={self.robot.name!r}, omega={self.gains.natural_frequency.tolist()})"


class ComputedTorque(Controller):
    """Seed equation 3: τ = M(q)(q̈_d + K_v ė + K_p e) + C(q, q̇) q̇ + G(q)."""

    name = "ctc"

    def law(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        ref, e, edot = self.tracking_error(t, q, v)
        a = self.commanded_acceleration(ref, e, edot)
        M = dynamics.mass_matrix(self.robot, q)
        C = dynamics.coriolis_matrix(self.robot, q, v)
        return M @ a + C @ v + dynamics.gravity(self.robot, q)


class LowSpeed(Controller):
    """Seed equation 6: C dropped and M replaced by its diagonal, τ = diag(M(q)) a* + G(q)."""

    name = "low-speed"

    def law(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        ref, e, edot = self.tracking_error(t, q, v)
        a = self.commanded_acceleration(ref, e, edot)
        return np.diag(dynamics.mass_matrix(self.robot, q)) * a + dynamics.gravity(self.robot, q)


class NewtonEuler(Controller):
    """Seed equation 7: τ = RNEA(q, q̇, q̈_d + K_v ė + K_p e), one O(n) recursion."""

    name = "newton-euler"

    def law(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        ref, e, edot = self.tracking_error(t, q, v)
        return dynamics.inverse_dynamics(self.robot, q, v, self.commanded_acceleration(ref, e, edot))


class PDGravity(Controller):
    """PD plus gravity compensation: τ = m̄ ∘ (K_p e + K_v ė) + G(q).

    Args:
        inertia: m̄ (kg m²), scalar or (nv,), the inertia that turns the acceleration gains
            into torque gains; default: diag M(q_d(0)) of the controller's model.
        (the others as :class:`Controller`)
    """

    name = "pd-gravity"

    def __init__(self, robot: Robot, reference: Reference, gains: Gains | float | Sequence[float] | np.ndarray = 10.0,
                 *, torque_limit: TorqueLimit = None, inertia: float | Sequence[float] | np.ndarray | None = None) -> None:
        super().__init__(robot, reference, gains, torque_limit=torque_limit)
        if inertia is None:
            inertia = np.diag(dynamics.mass_matrix(robot, reference.sample(0.0).q)).copy()
        self.inertia = _positive_vector(inertia, robot.nv, "inertia")

    def law(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        _, e, edot = self.tracking_error(t, q, v)
        return self.inertia * (self.gains.kp * e + self.gains.kv * edot) + dynamics.gravity(self.robot, q)


#: Controllers by their CLI name.
CONTROLLERS: dict[str, type[Controller]] = {
    cls.name: cls for cls in (ComputedTorque, LowSpeed, NewtonEuler, PDGravity)
}


def make_controller(name: str, robot: Robot, reference: Reference,
                    gains: Gains | float | Sequence[float] | np.ndarray = 10.0, *,
                    torque_limit: TorqueLimit = None, table: dict[str, type[Controller]] | None = None) -> Controller:
    """The controller called ``name`` ('ctc', 'low-speed', 'newton-euler', 'pd-gravity'), looked up
    in ``table`` (default :data:`CONTROLLERS`)."""
    table = CONTROLLERS if table is None else table
    try:
        cls = table[name]
    except KeyError:
        raise ParameterError(f"unknown controller '{name}': choose one of {sorted(table)}") from None
    return cls(robot, reference, gains, torque_limit=torque_limit)
