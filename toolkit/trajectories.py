r"""Joint-space reference trajectories with q, q̇, q̈ in closed form.

Two kinds, both smooth (C² or better), both sampled with ``reference.sample(t)``:

* :class:`QuinticTrajectory` — rest to rest from q0 to qf in T seconds with the quintic
  time law s(τ) = 10τ³ − 15τ⁴ + 6τ⁵, τ = (t − t0)/T (zero velocity and acceleration at
  both ends; held at q0 before t0 and at qf after t0 + T).
* :class:`PeriodicTrajectory` — q = c + σ(t) A ∘ sin(2π f t + φ), per joint, optionally
  faded in over ``ramp`` seconds by the same quintic σ so that it starts at rest.

Units: rad (or m for prismatic joints), s, Hz.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from .exceptions import DimensionError, ParameterError
from .validation import as_finite, as_positive, as_vector

__all__ = [
    "JointTrajectory",
    "PeriodicTrajectory",
    "QuinticTrajectory",
    "JointReference",
    "ReferenceSample",
    "quintic_time_law",
    "sample_trajectory",
]


@dataclass(frozen=True)
class ReferenceSample:
    """The desired motion at one instant.

    Attributes:
        t: time (s).
        q: desired position q_d (rad), (n,).
        v: desired velocity q̇_d (rad/s), (n,).
        a: desired acceleration q̈_d (rad/s²), (n,).
    """

    t: float
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray


@dataclass
class JointTrajectory:
    """A reference sampled on a time grid: t (N,), q, v, a (N, n)."""

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray

    def to_dict(self) -> dict[str, Any]:
        return {"t": self.t.tolist(), "q": self.q.tolist(), "v": self.v.tolist(), "a": self.a.tolist()}


@runtime_checkable
class JointReference(Protocol):
    """Anything that gives the desired joint motion at time t."""

    @property
    def dim(self) -> int:
        """Number of joints n."""
        ...

    def sample(self, t: float) -> ReferenceSample:
        """q_d, q̇_d, q̈_d at time t (s)."""
        ...


def _time(t: Any) -> float:
    return as_finite(t, "time")


def _per_joint(value: Any, n: int, name: str) -> np.ndarray:
    """A scalar broadcast to (n,) or an (n,) vector, finite float64."""
    if np.ndim(value) == 0:
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise DimensionError(f"{name} must be a number or a vector of {n} numbers, got {value!r}") from None
        if not np.isfinite(arr):
            raise DimensionError(f"{name} must be finite, got {value}")
        return np.full(n, float(arr))
    return as_vector(value, n, name)


def quintic_time_law(tau: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """s, ds/dτ, d²s/dτ² of s(τ) = 10τ³ − 15τ⁴ + 6τ⁵, τ clipped to [0, 1]."""
    x = np.clip(np.asarray(tau, dtype=np.float64), 0.0, 1.0)
    s = x**3 * (10.0 - 15.0 * x + 6.0 * x * x)
    ds = 30.0 * x * x * (1.0 - x) ** 2
    dds = 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x)
    return s, ds, dds


class QuinticTrajectory:
    r"""Rest-to-rest motion q(t) = q0 + (qf − q0) s((t − t0)/T).

    .. math:: \dot q = \frac{q_f - q_0}{T} s'(\tau), \qquad \ddot q = \frac{q_f - q_0}{T^2} s''(\tau)

    Peak speed 15/8 |Δq|/T at mid-time, peak acceleration 10/√3 |Δq|/T².

    Args:
        q0: start configuration (rad), (n,).
        qf: final configuration (rad), (n,).
        duration: T (s) > 0.
        t0: start time (s).
    """

    def __init__(self, q0: Sequence[float] | np.ndarray, qf: Sequence[float] | np.ndarray,
                 duration: float, t0: float = 0.0) -> None:
        self.q0 = as_vector(q0, np.size(q0), "q0")
        if self.q0.size == 0:
            raise DimensionError("q0 must have at least one joint")
        self.qf = as_vector(qf, self.q0.size, "qf")
        self.duration = as_positive(duration, "duration")
        self.t0 = _time(t0)

    @property
    def dim(self) -> int:
        return int(self.q0.size)

    @property
    def t_final(self) -> float:
        """End of the motion (s)."""
        return self.t0 + self.duration

    @property
    def peak_velocity(self) -> np.ndarray:
        """max_t |q̇_i| = 15/8 |Δq_i| / T (rad/s)."""
        return 15.0 / 8.0 * np.abs(self.qf - self.q0) / self.duration

    @property
    def peak_acceleration(self) -> np.ndarray:
        """max_t |q̈_i| = 10/√3 |Δq_i| / T² (rad/s²)."""
        return 10.0 / np.sqrt(3.0) * np.abs(self.qf - self.q0) / self.duration / self.duration  # T² may overflow

    def sample(self, t: float) -> ReferenceSample:
        t = _time(t)
        T = self.duration
        s, ds, dds = quintic_time_law((t - self.t0) / T)
        delta = self.qf - self.q0
        return ReferenceSample(t=t, q=self.q0 + delta * s, v=delta * (ds / T), a=delta * (dds / T / T))

    def __repr__(self) -> str:
        return f"QuinticTrajectory(q0={self.q0.tolist()}, qf={self.qf.tolist()}, duration={self.duration})"


class PeriodicTrajectory:
    r"""Smooth periodic motion q(t) = c + σ(t) h(t), h = A ∘ sin(2π f t + φ).

    σ is 1, or with ``ramp`` > 0 the quintic fade-in σ(t) = s(t / ramp), so that

    .. math:: \dot q = \dot σ h + σ \dot h, \qquad \ddot q = \ddot σ h + 2\dot σ \dot h + σ \ddot h.

    Args:
        center: c (rad), (n,).
        amplitude: A (rad), scalar or (n,), ≥ 0.
        frequency: f (Hz), scalar or (n,), > 0.
        phase: φ (rad), scalar or (n,).
        ramp: fade-in time (s), ≥ 0; 0 starts at full amplitude (and speed).
    """

    def __init__(self, center: Sequence[float] | np.ndarray, amplitude: float | Sequence[float] | np.ndarray,
                 frequency: float | Sequence[float] | np.ndarray, phase: float | Sequence[float] | np.ndarray = 0.0,
                 ramp: float = 0.0) -> None:
        self.center = as_vector(center, np.size(center), "center")
        if self.center.size == 0:
            raise DimensionError("center must have at least one joint")
        n = self.center.size
        self.amplitude = _per_joint(amplitude, n, "amplitude")
        if np.any(self.amplitude < 0):
            raise ParameterError(f"amplitude must be non-negative, got {self.amplitude}")
        self.frequency = _per_joint(frequency, n, "frequency")
        if np.any(self.frequency <= 0):
            raise ParameterError(f"frequency must be positive (Hz), got {self.frequency}")
        self.phase = _per_joint(phase, n, "phase")
        ramp = _time(ramp)
        if ramp < 0:
            raise ParameterError(f"ramp must be >= 0 s, got {ramp}")
        self.ramp = ramp

    @property
    def dim(self) -> int:
        return int(self.center.size)

    @property
    def peak_velocity(self) -> np.ndarray:
        """2π f A (rad/s), the steady peak speed (after the ramp)."""
        return 2.0 * np.pi * self.frequency * self.amplitude

    def sample(self, t: float) -> ReferenceSample:
        t = _time(t)
        w = 2.0 * np.pi * self.frequency
        arg = w * t + self.phase
        h, dh, ddh = self.amplitude * np.sin(arg), self.amplitude * w * np.cos(arg), -self.amplitude * w * w * np.sin(arg)
        if self.ramp > 0:
            s, ds, dds = quintic_time_law(t / self.ramp)
            ds, dds = ds / self.ramp, dds / self.ramp / self.ramp  # ramp² may overflow
        else:
            s, ds, dds = 1.0, 0.0, 0.0
        return ReferenceSample(t=t, q=self.center + s * h, v=ds * h + s * dh, a=dds * h + 2.0 * ds * dh + s * ddh)

    def __repr__(self) -> str:
        return (f"PeriodicTrajectory(center={self.center.tolist()}, amplitude={self.amplitude.tolist()}, "
                f"frequency={self.frequency.tolist()}, ramp={self.ramp})")


def sample_trajectory(reference: JointReference, t: Sequence[float] | np.ndarray) -> JointTrajectory:
    """Sample ``reference`` on the time grid ``t`` (s)."""
    times = np.asarray(t, dtype=np.float64).reshape(-1)
    if times.size == 0 or not np.all(np.isfinite(times)):
        raise DimensionError("the time grid must be a non-empty vector of finite values")
    samples = [reference.sample(float(ti)) for ti in times]
    return JointTrajectory(
        t=times,
        q=np.array([s.q for s in samples]),
        v=np.array([s.v for s in samples]),
        a=np.array([s.a for s in samples]),
    )
