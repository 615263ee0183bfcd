"""The simulated robot: the plant of a closed loop, and the replay of open-loop controls.

:class:`Plant` implements :class:`~toolkit.protocols.PlantProtocol` (do-mpc's simulator
shape): ``y = plant.make_step(u)`` applies the torque ``u`` (held over one sampling
period) to the true dynamics ẋ = (q̇, ABA(q, q̇, u − τ_f + Jᵀh)), integrated with
``substeps`` RK4 steps (or the adaptive DOP853 of :func:`toolkit.integrators.simulate`)
of Pinocchio's ABA (optionally with friction and an external wrench), and returns the
measurement y = x + noise.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from . import dynamics
from .exceptions import DimensionError, ParameterError, PinmpcError
from .integrators import MAX_SUBSTEPS, rk4_step, simulate
from .loop import replay as replay_on
from .robot import Robot
from .validation import as_int, as_per_component, as_positive, as_vector, check_count

__all__ = ["MAX_NOISE_STD", "Plant", "check_noise_std", "replay_on_robot"]

#: Largest standard deviation of a measurement noise (rad, m, rad/s or m/s): three orders
#: of magnitude beyond any sensor's, where the measurement says nothing about the state; its
#: samples stay far below the state magnitudes the controllers refuse.
MAX_NOISE_STD = 1e3


def check_noise_std(std: np.ndarray, name: str) -> np.ndarray:
    """``std`` (finite) if every entry is in [0, :data:`MAX_NOISE_STD`], else ParameterError
    naming ``name``."""
    if np.any(std < 0) or np.any(std > MAX_NOISE_STD):
        raise ParameterError(f"{name} must be a standard deviation in [0, {MAX_NOISE_STD:g}] (rad or m, rad/s or "
                             f"m/s), got {np.max(np.abs(std)):g}")
    return std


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
        integrator: "rk4" (``substeps`` fixed steps per period) or "adaptive" (DOP853 with
            tolerances ``rtol``, ``atol``).
    """

    robot: Robot
    dt: float
    substeps: int = 20
    friction: dynamics.JointFriction | None = None
    wrench: dynamics.ExternalWrench | Sequence[dynamics.ExternalWrench] | None = None
    noise_std: float | Sequence[float] | np.ndarray | None = None
    seed: int | None = None
    integrator: str = "rk4"
    rtol: float = 1e-10
    atol: float = 1e-10

    def __post_init__(self) -> None:
        if not isinstance(self.robot, Robot):
            raise ParameterError(f"Plant.robot must be a toolkit.robot.Robot, got {type(self.robot).__name__}")
        self.dt = as_positive(self.dt, "Plant.dt (s)")
        # A fractional substeps would silently integrate int(substeps) * dt / substeps per period.
        self.substeps = as_int(self.substeps, "Plant.substeps", minimum=1)
        check_count(self.substeps, MAX_SUBSTEPS, "Plant.substeps (RK4 steps per period)", advice="fewer substeps")
        if self.seed is not None:
            self.seed = as_int(self.seed, "Plant.seed", minimum=0)
        if self.integrator not in ("rk4", "adaptive"):
            raise ParameterError(f"Plant.integrator must be 'rk4' or 'adaptive', got '{self.integrator}'")
        self.rtol = as_positive(self.rtol, "Plant.rtol")
        self.atol = as_positive(self.atol, "Plant.atol")
        nx = 2 * self.robot.nv
        if self.noise_std is not None:
            self._std = check_noise_std(as_per_component(self.noise_std, nx, "Plant.noise_std (rad, rad/s)"),
                                        "Plant.noise_std")
        else:
            self._std = None
        if self.friction is not None or self.wrench is not None:
            # Evaluated once here so that a friction vector of the wrong length or an unknown
            # frame fails at construction, not inside the first integration step.
            dynamics.external_torque(self.robot, self.robot.neutral(), np.zeros(self.robot.nv),
                                     self.friction, self.wrench)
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
        try:  # the derivative refuses a state that is no longer finite
            with np.errstate(over="ignore", invalid="ignore"):
                x = self._integrate(u)
            if not np.all(np.isfinite(x)):
                raise DimensionError("the state is not finite")
        except PinmpcError as exc:  # DimensionError from the derivative, solve_ivp's failure from simulate
            how = (f" ({exc})" if self.integrator == "adaptive" else
                   f" with RK4 steps of {self.dt / self.substeps:.3g} s")
            raise ParameterError(f"the plant's state left finite values in the period from t = {self.t:.4g} s{how}: "
                                 "the motion is unstable or too stiff for the integration (friction, gains or "
                                 "torques): a shorter period or more substeps, or smaller coefficients") from None
        self.x = x
        self.t += self.dt
        return self.measure()

    def _integrate(self, u: np.ndarray) -> np.ndarray:
        """The state after one period of ``u`` held."""
        if self.integrator == "adaptive":
            return simulate(lambda _t, xx: self.derivative(xx, u), self.x, self.dt, rtol=self.rtol,
                            atol=self.atol).x[-1]
        h = self.dt / self.substeps
        x = self.x
        for _ in range(int(self.substeps)):
            x = rk4_step(self.derivative, x, u, h)
        return x

    def measure(self) -> np.ndarray:
        """y = x + noise (the exact state without ``noise_std``)."""
        if self._std is None:
            return self.x.copy()
        return self.x + self._rng.normal(0.0, self._std)


def replay_on_robot(robot: Robot, x0: np.ndarray, u: np.ndarray, dt: float | np.ndarray, substeps: int = 50,
           **disturbances: Any) -> np.ndarray:
    """States (N+1, nx) reached by applying piecewise-constant controls u (N, nu), each held
    dt (s, scalar or (N,)), to ``robot`` from x0: :func:`toolkit.loop.replay` on a
    :class:`Plant` (``disturbances``: its friction, wrench)."""
    first = float(np.ravel(np.asarray(dt, dtype=np.float64))[0]) if np.size(dt) else 1.0
    return replay_on(Plant(robot, first, substeps=substeps, **disturbances), x0, u, dt)
