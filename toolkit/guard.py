r"""The divergence guard of a closed loop: when to stop it, and the safe input after.

:func:`toolkit.loop.run_loop` asks its guard after every step k whether to stop, given the
measured state y_k (the guard sees what the controller sees). :class:`DivergenceGuard` stops
a loop when

* **the state leaves its bounds by a margin**: y_i < lo_i − m_i or y_i > hi_i + m_i, with
  the margins m from the bounds themselves: a fraction of a joint's range for a position, a
  fraction of the limit for a velocity (unbounded components are not watched);
* **an error keeps growing**: the error to the reference e_k (any function of t and y, e.g.
  a frame's distance to its target, m) rose at each of the last W steps, to at least
  ``growth`` times e_{k−W} and above a floor (a healthy loop catching up with a moving
  reference grows its error for a few steps, not for W);
* **the controller fails K steps in a row** (its own report of each step: ``failed``).

After a stop the loop runs the **brake** for ``settle_steps`` periods in place of the
controller: the input that decelerates every joint as q̈ = −q̇ / T_b with gravity
compensated, u = ID(q, q̇, −q̇ / T_b) clipped to |u_i| ≤ u_max,i; at rest it is the torque
that holds the arm (gravity compensation). ID is the model's inverse dynamics (RNEA for a
robot, :func:`toolkit.dynamics.inverse_dynamics`).

Units: SI (s; rad or m, rad/s or m/s; N m or N).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

import numpy as np

from .exceptions import ParameterError
from .validation import as_int, as_per_component, as_positive

__all__ = ["POSITION_MARGIN", "VELOCITY_MARGIN", "Brake", "DivergenceGuard", "bound_margins"]

logger = logging.getLogger(__name__)

#: Default margin beyond a position bound, as a fraction of the joint's range q_max − q_min.
POSITION_MARGIN = 0.1
#: Default margin beyond a velocity bound, as a fraction of the limit v_max.
VELOCITY_MARGIN = 0.25


def bound_margins(lo: Any, hi: Any, nq: int, *, position_margin: float = POSITION_MARGIN,
                  velocity_margin: float = VELOCITY_MARGIN) -> np.ndarray:
    """Margins m (2 nq,) beyond the state bounds lo ≤ x ≤ hi of x = (q, q̇): the fraction
    ``position_margin`` of each finite position range, ``velocity_margin`` of each finite
    velocity limit (max(|lo|, |hi|)); inf where a bound is infinite."""
    lo = np.asarray(lo, dtype=np.float64).reshape(-1)
    hi = np.asarray(hi, dtype=np.float64).reshape(-1)
    if lo.shape != (2 * nq,) or hi.shape != (2 * nq,):
        raise ParameterError(f"state bounds must have {2 * nq} components, got {lo.shape} and {hi.shape}")
    position_margin = as_positive(position_margin, "position_margin (fraction of the range)")
    velocity_margin = as_positive(velocity_margin, "velocity_margin (fraction of the limit)")
    m = np.full(2 * nq, np.inf)
    width = hi[:nq] - lo[:nq]
    finite = np.isfinite(width)
    m[:nq][finite] = position_margin * width[finite]
    limit = np.maximum(np.abs(lo[nq:]), np.abs(hi[nq:]))
    finite = np.isfinite(limit)
    m[nq:][finite] = velocity_margin * limit[finite]
    return m


class Brake:
    """The brake of a stopped loop (see the module's docstring): ``make_step(y) -> u``.

    Args:
        inverse_dynamics: (q, q̇, q̈) -> u, the input that gives the acceleration q̈ at (q, q̇).
        u_max: the input bounds (nu,) (N m or N).
        nq: number of positions (y = (q, q̇)).
        stop_time: T_b (s), the time constant of the deceleration q̈ = −q̇ / T_b.
    """

    def __init__(self, inverse_dynamics: Callable[[np.ndarray, np.ndarray, np.ndarray], Any], u_max: Any, nq: int,
                 stop_time: float):
        self.inverse_dynamics = inverse_dynamics
        self.nq = as_int(nq, "nq", minimum=1)
        self.u_max = np.asarray(u_max, dtype=np.float64).reshape(-1)
        if not (np.all(np.isfinite(self.u_max)) and np.all(self.u_max > 0)):
            raise ParameterError(f"the brake needs positive finite input bounds u_max, got {u_max}")
        self.stop_time = as_positive(stop_time, "stop_time (s)")

    def make_step(self, y: Any) -> np.ndarray:
        y = np.asarray(y, dtype=np.float64).reshape(-1)
        q, v = y[: self.nq], y[self.nq: 2 * self.nq]
        u = np.asarray(self.inverse_dynamics(q, v, -v / self.stop_time), dtype=np.float64).reshape(-1)
        if not np.all(np.isfinite(u)):
            return np.zeros_like(self.u_max)
        return np.clip(u, -self.u_max, self.u_max)


class DivergenceGuard:
    """When to stop a closed loop, and its brake (see the module's docstring).

    Args:
        lo, hi: state bounds (nx,) (±inf where none).
        margin: the margins m (nx,) beyond them (:func:`bound_margins`).
        dt: the loop's sampling period (s).
        brake: the input after a stop (:class:`Brake`, or anything with ``make_step(y)``).
        settle_time: how long the brake runs (s).
        error: (t, y) -> e_k >= 0, the error to the reference, or None (not watched).
        error_floor: the error must exceed this (the error's units) to count as growing.
        growth_time: W dt, how long the error must grow (s); W >= 2 steps.
        growth: the factor e_k / e_{k−W} that counts as growing.
        failed: () -> whether the controller's last step failed, or None (not watched).
        max_failed_steps: K.
        names: the joints' names (nq), for the reasons.

    Attributes:
        stopped_at_step, stop_reason: the step after which the loop stopped (None) and why ('').
    """

    def __init__(self, lo: Any, hi: Any, margin: Any, dt: float, brake: Any, *, settle_time: float = 0.5,
                 error: Callable[[float, np.ndarray], float] | None = None, error_floor: float = 0.0,
                 growth_time: float = 1.0, growth: float = 2.0, failed: Callable[[], bool] | None = None,
                 max_failed_steps: int = 10, names: Any = None):
        self.lo = np.asarray(lo, dtype=np.float64).reshape(-1)
        self.hi = np.asarray(hi, dtype=np.float64).reshape(-1)
        nx = self.lo.size
        self.margin = as_per_component(margin, nx, "margin", allow_inf=True)
        if self.hi.shape != (nx,) or np.any(self.margin < 0):
            raise ParameterError(f"the guard needs bounds lo, hi and margins >= 0 of one size, got {nx}, "
                                 f"{self.hi.size} and {self.margin}")
        self.dt = as_positive(dt, "dt (s)")
        self.brake = brake
        self.settle_steps = max(1, int(np.ceil(as_positive(settle_time, "settle_time (s)") / self.dt - 1e-9)))
        self.error, self.failed = error, failed
        self.error_floor = float(error_floor)
        self.growth_steps = max(2, int(round(as_positive(growth_time, "growth_time (s)") / self.dt)))
        self.growth = as_positive(growth, "growth (factor)")
        self.max_failed_steps = as_int(max_failed_steps, "max_failed_steps", minimum=1)
        self.names = [str(i) for i in range(nx // 2)] if names is None else [str(n) for n in names]
        self.reset()

    def reset(self) -> None:
        self._errors: list[float] = []
        self._failures = 0
        self.stopped_at_step: int | None = None
        self.stop_reason = ""

    def check(self, k: int, t: float, y: Any) -> str | None:
        """After step k (the measurement y at time t, s): the reason to stop, or None."""
        y = np.asarray(y, dtype=np.float64).reshape(-1)
        reason = self._bounds(y) or self._failure() or self._growth(t, y)
        if reason:
            self.stopped_at_step, self.stop_reason = int(k), reason
            logger.warning("t = %.3g s: closed loop stopped: %s", t, reason)
        return reason

    def safe_input(self, y: Any) -> np.ndarray:
        """The brake's input at the measurement y."""
        return np.asarray(self.brake.make_step(y), dtype=np.float64)

    def _bounds(self, y: np.ndarray) -> str | None:
        over = np.maximum(self.lo - y, y - self.hi)
        beyond = over > self.margin
        if not beyond.any():
            return None
        i = int(np.argmax(np.where(beyond, over - self.margin, -np.inf)))
        n = y.size // 2
        kind, j = ("position", i) if i < n else ("velocity", i - n)
        bound = self.lo[i] if y[i] < self.lo[i] else self.hi[i]
        name = self.names[j] if j < len(self.names) else str(j)
        return (f"the {kind} of joint '{name}' is {y[i]:.4g}, beyond its bound {bound:.4g} by {over[i]:.3g} "
                f"(margin {self.margin[i]:.3g})")

    def _failure(self) -> str | None:
        if self.failed is None:
            return None
        self._failures = self._failures + 1 if self.failed() else 0
        if self._failures >= self.max_failed_steps:
            return f"{self._failures} controller steps failed in a row"
        return None

    def _growth(self, t: float, y: np.ndarray) -> str | None:
        if self.error is None:
            return None
        e = float(self.error(t, y))
        self._errors.append(e)
        W = self.growth_steps
        if len(self._errors) <= W or not np.isfinite(e) or e <= self.error_floor:
            return None
        window = np.array(self._errors[-W - 1:])
        if np.all(np.diff(window) > 0) and e >= self.growth * window[0]:
            return (f"the tracking error grew at each of the last {W} steps, from {window[0]:.3g} to {e:.3g} "
                    f"(floor {self.error_floor:.3g})")
        return None
