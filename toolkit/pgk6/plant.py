r"""Simulated 6-PGK robots: two implementations of :class:`~toolkit.protocols.PlantProtocol`.

Two plants, both measured in platform coordinates y = x = (q_p, q̇_p) (12,) and driven by
the six actuator forces τ_a (N), held over each sampling period ``dt``:

* :class:`ReducedPlant` integrates the reduced dynamics M_p q̈_p + h_p = J_aᵀ τ_a (one
  compiled-once CasADi RK4 step); the loops close exactly by construction.
* :class:`TreePlant` integrates the 24-DoF tree under Pinocchio's own constraint dynamics
  (``constraintDynamics``, 18 CONTACT_3D constraints, Baumgarte stabilisation against
  drift) with RK4: the reference simulator; it records the largest loop residual.

Either serves the closed loop of :func:`toolkit.loop.run_loop` (the tracking controllers,
:func:`toolkit.pgk6.control.simulate_tracking`; an MPC, ``mpc.control.closed_loop.run_closed_loop``)
and the open-loop :func:`toolkit.loop.replay`.

Units: SI (m, rad, s, N).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..exceptions import ParameterError
from ..integrators import discrete_dynamics, rk4_step
from ..validation import as_positive, as_vector
from .model import PGK6

__all__ = ["ReducedPlant", "TreePlant"]


class _PlatformPlant:
    """Common bookkeeping: sampling period, time, input checks."""

    def __init__(self, model: PGK6, dt: float, substeps: int) -> None:
        if not isinstance(model, PGK6):
            raise ParameterError(f"model must be a PGK6, got {type(model).__name__}")
        if not isinstance(substeps, (int, np.integer)) or substeps < 1:
            raise ParameterError(f"substeps must be a positive integer, got {substeps!r}")
        self.model = model
        self.dt = as_positive(dt, "dt")
        self.substeps = int(substeps)
        self.t = 0.0

    @property
    def x(self) -> np.ndarray:
        """True platform state (q_p, q̇_p) (12,)."""
        raise NotImplementedError

    def measure(self) -> np.ndarray:
        """The measurement: the exact platform state."""
        return self.x.copy()

    def _advance(self, u: np.ndarray) -> None:
        raise NotImplementedError

    def make_step(self, u: Any) -> np.ndarray:
        """Apply the actuator forces ``u`` (N) for one period; returns the new measurement."""
        self._advance(as_vector(u, 6, "u"))
        self.t += self.dt
        if not np.all(np.isfinite(self.x)):
            raise ParameterError(f"the {type(self).__name__} left the workspace or diverged at t = {self.t:.4g} s")
        return self.measure()


class ReducedPlant(_PlatformPlant):
    """RK4 (``substeps`` per period) on the reduced dynamics ẋ = (q̇_p, M_p⁻¹(J_aᵀ τ_a − h_p))."""

    def __init__(self, model: PGK6, dt: float, substeps: int = 1) -> None:
        super().__init__(model, dt, substeps)
        f = model.state_derivative_function()
        self._step = discrete_dynamics(f, "rk4", self.substeps)
        self._x = np.zeros(12)

    @property
    def x(self) -> np.ndarray:
        return self._x

    def reset(self, x0: Any) -> np.ndarray:
        """Set the platform state (12,) and time 0; returns the measurement."""
        self._x, self.t = as_vector(x0, 12, "x0").copy(), 0.0
        return self.measure()

    def _advance(self, u: np.ndarray) -> None:
        self._x = np.array(self._step(self._x, u, self.dt)).reshape(-1)


class TreePlant(_PlatformPlant):
    """RK4 (``substeps`` per period) on the 24-DoF tree under Pinocchio's constraint dynamics.

    Args:
        baumgarte: (K_p 1/s², K_d 1/s) of the loop constraints' Baumgarte stabilisation.

    Attributes:
        X: tree state (q, v) (48,).
        loop_residual: the largest loop-closure residual seen since :meth:`reset` (m).
    """

    def __init__(self, model: PGK6, dt: float, substeps: int = 1,
                 baumgarte: tuple[float, float] = (100.0, 20.0)) -> None:
        super().__init__(model, dt, substeps)
        self.kp, self.kd = (float(b) for b in baumgarte)
        self.X = np.zeros(2 * model.nq)
        self.loop_residual = 0.0

    @property
    def x(self) -> np.ndarray:
        n = self.model.nq
        return np.concatenate(self.model.platform_state(self.X[:n], self.X[n:]))

    def _record_residual(self) -> None:
        res = float(np.max(np.abs(self.model.loop_residuals(self.X[: self.model.nq]))))
        self.loop_residual = max(self.loop_residual, res)

    def reset(self, x0: Any) -> np.ndarray:
        """Put the tree in the configuration and velocity of the platform state x0 (12,)."""
        x0 = as_vector(x0, 12, "x0")
        self.X = np.concatenate(self.model.tree_state(x0[:6], x0[6:]))
        self.t, self.loop_residual = 0.0, 0.0
        self._record_residual()
        return self.measure()

    def _rhs(self, X: np.ndarray, u: np.ndarray) -> np.ndarray:
        return self.model.tree_state_derivative(X, u, baumgarte_kp=self.kp, baumgarte_kd=self.kd)

    def _advance(self, u: np.ndarray) -> None:
        h = self.dt / self.substeps
        for _ in range(self.substeps):
            self.X = rk4_step(self._rhs, self.X, u, h)
        if np.all(np.isfinite(self.X)):
            self._record_residual()
