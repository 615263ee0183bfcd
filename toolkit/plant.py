"""The simulated robot: the plant of a closed loop, and the replay of open-loop controls.

:class:`Plant` has do-mpc's simulator shape: ``y = plant.make_step(u)`` applies the
torque ``u`` (held over one sampling period) to the true dynamics, integrated with
``substeps`` RK4 steps of Pinocchio's ABA (optionally with friction and an external
wrench), and returns the measurement y = x + noise.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from . import dynamics
from .exceptions import ParameterError
from .integrators import rk4_step
from .robot import Robot
from .validation import as_vector


@dataclass
class Plant:
    """A robot simulated with fine RK4 between sampling instants.

    Attributes:
        robot: the true model (may differ from a controller's model).
        dt: sampling period (s).
        substeps: RK4 steps per period.
        friction, wrench: disturbances of :mod:`toolkit.dynamics` (sharp Coulomb sign).
        noise_std: standard deviation of Gaussian noise added to the measured state,
            scalar or per state component (rad, rad/s); None = exact measurements.
        seed: seed of the noise generator (reproducible runs).
    """

    robot: Robot
    dt: float
    substeps: int = 20
    friction: dynamics.JointFriction | None = None
    wrench: dynamics.ExternalWrench | Sequence[dynamics.ExternalWrench] | None = None
    noise_std: float | Sequence[float] | np.ndarray | None = None
    seed: int | None = None

    def __post_init__(self) -> None:
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ParameterError(f"Plant.dt must be a positive sampling period, got {self.dt}")
        if int(self.substeps) < 1:
            raise ParameterError(f"Plant.substeps must be >= 1, got {self.substeps}")
        nx = 2 * self.robot.nv
        if self.noise_std is not None:
            std = np.broadcast_to(np.asarray(self.noise_std, dtype=np.float64), (nx,)).copy()
            if np.any(std < 0) or not np.all(np.isfinite(std)):
                raise ParameterError(f"Plant.noise_std must be finite and >= 0, got {self.noise_std}")
            self._std = std
        else:
            self._std = None
        self._rng = np.random.default_rng(self.seed)
        self.x = np.zeros(nx)
        self.t = 0.0

    def reset(self, x0: np.ndarray) -> np.ndarray:
        """Set the true state and time 0; returns the (noisy) measurement."""
        self.x = as_vector(x0, 2 * self.robot.nv, "x0").copy()
        self.t = 0.0
        return self.measure()

    def derivative(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return dynamics.state_derivative(self.robot, x, u, friction=self.friction, wrench=self.wrench)

    def make_step(self, u: np.ndarray) -> np.ndarray:
        """Apply ``u`` (N m) for one period; returns the measurement of the new state."""
        u = as_vector(u, self.robot.nv, "u")
        h = self.dt / self.substeps
        x = self.x
        for _ in range(int(self.substeps)):
            x = rk4_step(self.derivative, x, u, h)
        self.x = x
        self.t += self.dt
        return self.measure()

    def measure(self) -> np.ndarray:
        if self._std is None:
            return self.x.copy()
        return self.x + self._rng.normal(0.0, self._std)


def replay(robot: Robot, x0: np.ndarray, u: np.ndarray, dt: float | np.ndarray, substeps: int = 50,
           **disturbances) -> np.ndarray:
    """States (N+1, nx) reached by applying piecewise-constant controls u (N, nu) from x0."""
    u = np.atleast_2d(np.asarray(u, dtype=np.float64))
    dts = np.broadcast_to(np.asarray(dt, dtype=np.float64), (u.shape[0],))
    plant = Plant(robot, float(dts[0]) if len(dts) else 1.0, substeps=substeps, **disturbances)
    xs = [plant.reset(x0)]
    for k in range(u.shape[0]):
        plant.dt = float(dts[k])
        xs.append(plant.make_step(u[k]))
    return np.array(xs)
