r"""The computed-torque family of seed 000 (equations 3, 6, 7) and PD + gravity, one interface.

Every controller holds its own model (a :class:`~toolkit.robot.Robot`, or any
:class:`~toolkit.protocols.DynamicsProtocol` such as the 6-PGK's platform dynamics; it
may differ from the plant's: model mismatch), the reference it tracks and its own clock,
and is stepped like a do-mpc controller (:class:`~toolkit.protocols.ControllerProtocol`)::

    ctrl = ComputedTorque(robot, reference, gains=10.0, dt=1e-3)  # ω = 10 rad/s on every joint
    tau = ctrl.make_step(y)          # y = (q, q̇) measured at the controller's time t; t += dt
    tau, clipped = ctrl.torque(t, q, v)   # the law at any (t, q, q̇), no bookkeeping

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

Each law is written once, in :mod:`toolkit.control_laws`, and its generalised force goes
through the model's actuation map (the identity for a serial arm).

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

from . import control_laws
from .control_laws import as_dynamics
from .exceptions import DimensionError, ParameterError
from .protocols import DynamicsProtocol
from .robot import Robot
from .trajectories import JointReference, ReferenceSample
from .validation import as_finite, as_positive, as_vector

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
    "TorqueStep",
    "critically_damped_error",
    "make_controller",
]

TorqueLimit = float | Sequence[float] | np.ndarray | str | None

#: A controller's model: a serial robot, or any DynamicsProtocol (e.g. the 6-PGK's platform).
ControllerModel = Robot | DynamicsProtocol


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


def _torque_limit(model: DynamicsProtocol, limit: TorqueLimit) -> np.ndarray | None:
    if limit is None:
        return None
    if isinstance(limit, str):
        if limit != "model":
            raise ParameterError(f"torque_limit must be a number, {model.nv} numbers, 'model' or None, got '{limit}'")
        bound = model.actuator_limit
        if bound is None:
            raise ParameterError(f"robot '{model.name}' has no usable effort limits in its model")
        return np.asarray(bound, dtype=np.float64).copy()
    return _positive_vector(limit, model.nv, "torque_limit")


@dataclass(frozen=True)
class TorqueStep:
    """One sampling instant of a computed-torque controller.

    Attributes:
        t: the controller's time (s).
        saturated: (n,) bool, the joints (actuators) clipped at ±τ_max.
    """

    t: float
    saturated: np.ndarray




class Controller(ABC):
    """A joint-space tracking controller on its own model, with its own clock.

    Args:
        robot: the controller's model (may differ from the plant): a
            :class:`~toolkit.robot.Robot` (nq = nv) or any
            :class:`~toolkit.protocols.DynamicsProtocol`.
        reference: the desired motion (``reference.dim`` = the model's n).
        gains: :class:`Gains`, or ω (rad/s, scalar or per joint) for critically damped
            gains K_p = ω², K_v = 2ω.
        torque_limit: None (no limit), a positive bound (N m, or N) for every actuator or
            per actuator, or ``"model"`` for the model's actuator limits.
        dt: sampling period (s): :meth:`make_step` advances the controller's time by dt.

    Attributes:
        dynamics: the model as a :class:`~toolkit.protocols.DynamicsProtocol`.
        t: the controller's time (s) at the next :meth:`make_step`.
        records: one :class:`TorqueStep` per :meth:`make_step` since :meth:`reset`.
        steps: calls of :meth:`make_step` since construction or :meth:`reset`.
        saturated_steps: how many of them clipped at least one joint.
        last_saturated: (n,) bool, which joints the last step clipped.
        last_unclipped: (n,) the law's torque before clipping at the last step.
    """

    name: ClassVar[str] = "controller"

    def __init__(self, robot: ControllerModel, reference: JointReference,
                 gains: Gains | float | Sequence[float] | np.ndarray = 10.0, *, torque_limit: TorqueLimit = None,
                 dt: float = 1e-3) -> None:
        self.dynamics = as_dynamics(robot)
        n = self.dynamics.nv
        if not isinstance(reference, JointReference):
            raise ParameterError(f"reference must have .dim and .sample(t), got {type(reference).__name__}")
        if reference.dim != n:
            raise DimensionError(f"reference has {reference.dim} joints, robot '{self.dynamics.name}' has nq = {n}")
        self.reference = reference
        self.gains = gains if isinstance(gains, Gains) else Gains.critically_damped(gains, n)
        if self.gains.dim != n:
            raise DimensionError(f"gains have {self.gains.dim} joints, robot '{self.dynamics.name}' has nv = {n}")
        self.torque_limit = _torque_limit(self.dynamics, torque_limit)
        self.dt = as_positive(dt, "dt")
        self.reset()

    @property
    def robot(self) -> Any:
        """What the model describes (a Robot, or e.g. the 6-PGK)."""
        return self.dynamics.source

    @property
    def model_name(self) -> str:
        """The model's name (shows a mismatch in results)."""
        return self.dynamics.name

    def reset(self) -> None:
        """Back to t = 0; forget the records and the saturation statistics."""
        n = self.dynamics.nv
        self.t = 0.0
        self.records: list[TorqueStep] = []
        self.steps = 0
        self.saturated_steps = 0
        self.last_saturated = np.zeros(n, dtype=bool)
        self.last_unclipped = np.zeros(n)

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
        """The control law's actuator command before any limit (N m or N), (n,)."""

    # -- the interface

    def _checked(self, t: float, q: Any, v: Any) -> tuple[float, np.ndarray, np.ndarray]:
        n = self.dynamics.nv
        return as_finite(t, "t (s)"), as_vector(q, n, "q"), as_vector(v, n, "v")

    def _limit(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.torque_limit is None:
            return tau, np.zeros(tau.size, dtype=bool)
        return np.clip(tau, -self.torque_limit, self.torque_limit), np.abs(tau) > self.torque_limit

    def torque(self, t: float, q: Any, v: Any) -> tuple[np.ndarray, np.ndarray]:
        """(τ within the limits (N m), bool mask of the clipped joints) at time t (s) and
        state (q, q̇); no clock, no bookkeeping."""
        t, q, v = self._checked(t, q, v)
        return self._limit(np.asarray(self.law(t, q, v), dtype=np.float64).reshape(-1))

    def _step_at(self, t: float, q: Any, v: Any) -> np.ndarray:
        t, q, v = self._checked(t, q, v)
        self.last_unclipped = np.asarray(self.law(t, q, v), dtype=np.float64).reshape(-1)
        tau, self.last_saturated = self._limit(self.last_unclipped)
        self.steps += 1
        if self.last_saturated.any():
            self.saturated_steps += 1
        self.records.append(TorqueStep(t, self.last_saturated))
        return tau

    def make_step(self, y: Any) -> np.ndarray:
        """Torque τ (N m), limits applied, for the measured state y = (q, q̇) (2n,) at the
        controller's time t (s); then t += dt (:meth:`torque` takes a time instead)."""
        n = self.dynamics.nv
        y = as_vector(y, 2 * n, "y")
        tau = self._step_at(self.t, y[:n], y[n:])
        self.t += self.dt
        return tau

    @property
    def saturation_fraction(self) -> float:
        """Share of the steps that clipped at least one joint."""
        return self.saturated_steps / self.steps if self.steps else 0.0

    def __repr__(self) -> str:
        return f"{type(self).__name__}(robot={self.dynamics.name!r}, omega={self.gains.natural_frequency.tolist()})"


class ComputedTorque(Controller):
    """Seed equation 3: τ = M(q)(q̈_d + K_v ė + K_p e) + C(q, q̇) q̇ + G(q)
    (:func:`toolkit.control_laws.computed_torque`)."""

    name = "ctc"

    def law(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        ref, e, edot = self.tracking_error(t, q, v)
        return control_laws.computed_torque(self.dynamics, q, v, self.commanded_acceleration(ref, e, edot))


class LowSpeed(Controller):
    """Seed equation 6: C dropped and M replaced by its diagonal, τ = diag(M(q)) a* + G(q)
    (:func:`toolkit.control_laws.low_speed`)."""

    name = "low-speed"

    def law(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        ref, e, edot = self.tracking_error(t, q, v)
        return control_laws.low_speed(self.dynamics, q, self.commanded_acceleration(ref, e, edot))


class NewtonEuler(Controller):
    """Seed equation 7: τ = RNEA(q, q̇, q̈_d + K_v ė + K_p e), one O(n) recursion
    (:func:`toolkit.control_laws.newton_euler`)."""

    name = "newton-euler"

    def law(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        ref, e, edot = self.tracking_error(t, q, v)
        return control_laws.newton_euler(self.dynamics, q, v, self.commanded_acceleration(ref, e, edot))


class PDGravity(Controller):
    """PD plus gravity compensation: τ = m̄ ∘ (K_p e + K_v ė) + G(q)
    (:func:`toolkit.control_laws.pd_gravity`).

    Args:
        inertia: m̄ (kg m²), scalar or (n,), the inertia that turns the acceleration gains
            into torque gains; default: diag M(q_d(0)) of the controller's model.
        (the others as :class:`Controller`)
    """

    name = "pd-gravity"

    def __init__(self, robot: ControllerModel, reference: JointReference,
                 gains: Gains | float | Sequence[float] | np.ndarray = 10.0, *, torque_limit: TorqueLimit = None,
                 dt: float = 1e-3, inertia: float | Sequence[float] | np.ndarray | None = None) -> None:
        super().__init__(robot, reference, gains, torque_limit=torque_limit, dt=dt)
        if inertia is None:
            inertia = np.diag(self.dynamics.mass_matrix(reference.sample(0.0).q)).copy()
        self.inertia = _positive_vector(inertia, self.dynamics.nv, "inertia")

    def law(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        _, e, edot = self.tracking_error(t, q, v)
        return control_laws.pd_gravity(self.dynamics, q, e, edot, self.gains.kp, self.gains.kv, self.inertia)


#: Controllers by their CLI name.
CONTROLLERS: dict[str, type[Controller]] = {
    cls.name: cls for cls in (ComputedTorque, LowSpeed, NewtonEuler, PDGravity)
}


def make_controller(name: str, robot: ControllerModel, reference: JointReference,
                    gains: Gains | float | Sequence[float] | np.ndarray = 10.0, *,
                    torque_limit: TorqueLimit = None, table: dict[str, type[Controller]] | None = None,
                    dt: float = 1e-3) -> Controller:
    """The controller called ``name`` ('ctc', 'low-speed', 'newton-euler', 'pd-gravity'), looked up
    in ``table`` (default :data:`CONTROLLERS`), sampled every ``dt`` seconds."""
    table = CONTROLLERS if table is None else table
    try:
        cls = table[name]
    except KeyError:
        raise ParameterError(f"unknown controller '{name}': choose one of {sorted(table)}") from None
    return cls(robot, reference, gains, torque_limit=torque_limit, dt=dt)
