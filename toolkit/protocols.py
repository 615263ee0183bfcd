r"""The closed-loop vocabulary: what a plant, a controller and a controller's model provide.

Shaped like do-mpc's simulator and controller: a closed loop reads as its block diagram
(:func:`toolkit.loop.run_loop`)::

    y = plant.reset(x0)
    for k in range(K):
        u = controller.make_step(y)      # u held for plant.dt seconds
        y = plant.make_step(u)

* :class:`PlantProtocol`: the simulated system. Implemented by :class:`toolkit.plant.Plant`
  (any fixed-base :class:`~toolkit.robot.Robot`: planar arm, UR5, ...) and the 6-PGK's
  :class:`~toolkit.pgk6.plant.ReducedPlant` and :class:`~toolkit.pgk6.plant.TreePlant`.
* :class:`ControllerProtocol`: anything that turns a measurement into an input and keeps
  its own clock (t += dt per step). Implemented by the computed-torque family
  (:mod:`toolkit.controllers`) and the MPC controllers (``mpc.nlp.nmpc.NMPC``,
  ``mpc.rti.RTIController``).
* :class:`GuardProtocol`: what stops a failing closed loop and the safe input after
  (:class:`toolkit.guard.DivergenceGuard`).
* :class:`DynamicsProtocol`: the model a computed-torque law evaluates,
  M(q) q̈ + h(q, q̇) = τ with h = C(q, q̇) q̇ + G(q) in generalised coordinates, and the
  actuation map τ ↦ u from generalised forces to actuator commands. Implemented by
  :class:`toolkit.control_laws.RobotDynamics` (a serial robot, u = τ) and
  :class:`toolkit.pgk6.control.PlatformDynamics` (the 6-PGK in platform coordinates,
  u = τ_a = J_a(q_p)^{-T} τ_p).

Units: SI (s; rad or m; N m or N).
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = ["ControllerProtocol", "DynamicsProtocol", "GuardProtocol", "PlantProtocol"]


@runtime_checkable
class PlantProtocol(Protocol):
    """A simulated system sampled every ``dt`` seconds.

    Attributes:
        dt: sampling period (s): how long :meth:`make_step` holds its input.
        x: the true state (nx,), e.g. (q, q̇) (rad, rad/s).
    """

    dt: float

    @property
    def x(self) -> np.ndarray: ...

    def reset(self, x0: Any) -> np.ndarray:
        """Set the true state to ``x0`` and the time to 0; returns the measurement y."""
        ...

    def make_step(self, u: Any) -> np.ndarray:
        """Apply ``u`` for ``dt`` seconds; returns the measurement y of the new state
        (possibly noisy)."""
        ...


@runtime_checkable
class ControllerProtocol(Protocol):
    """A sampled feedback controller with its own clock.

    Attributes:
        dt: sampling period (s); each :meth:`make_step` advances the controller's time
            by dt.

    Optional attributes, read when present: ``records`` (one report per step, e.g. an
    MPC solver's status, iterations and solve time), ``problem`` (the optimal-control
    problem an MPC predicts with), ``build_time_s`` (s spent building it).
    """

    dt: float

    def reset(self) -> None:
        """Back to time 0, no history."""
        ...

    def make_step(self, y: Any) -> np.ndarray:
        """The input u to hold for the next ``dt`` seconds, given the measured state
        y = (q, q̇)."""
        ...


@runtime_checkable
class GuardProtocol(Protocol):
    """What stops a closed loop that is failing, and what it applies after.

    Implemented by :class:`toolkit.guard.DivergenceGuard`.

    Attributes:
        settle_steps: how many periods the safe input runs after a stop.
    """

    settle_steps: int

    def reset(self) -> None:
        """Forget the loop so far (a new loop starts)."""
        ...

    def check(self, k: int, t: float, y: np.ndarray) -> str | None:
        """After step k (the measurement y at time t, s): why to stop the loop, or None."""
        ...

    def safe_input(self, y: np.ndarray) -> np.ndarray:
        """The input to hold for the next period after a stop, given the measurement y."""
        ...


@runtime_checkable
class DynamicsProtocol(Protocol):
    r"""M(q) q̈ + h(q, q̇) = τ in generalised coordinates, and the actuation map.

    Attributes:
        name: what the model is (reported in results).
        nv: number of generalised coordinates n (q, q̇ ∈ ℝⁿ).
        source: the object the model describes (a Robot, a parallel robot).
        actuator_limit: |u_i| bounds of the actuators (n,) (N m or N), or None.
    """

    name: str
    nv: int

    @property
    def source(self) -> Any: ...

    @property
    def actuator_limit(self) -> np.ndarray | None: ...

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q) (n, n)."""
        ...

    def nonlinear_effects(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """h(q, q̇) = C(q, q̇) q̇ + G(q) (n,)."""
        ...

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """G(q) (n,)."""
        ...

    def inverse_dynamics(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """τ = M(q) a + h(q, q̇) (n,) by a recursive Newton-Euler pass."""
        ...

    def actuation(self, q: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """The actuator commands u that exert the generalised forces τ at q."""
        ...
