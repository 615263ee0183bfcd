r"""The seed's computed-torque family on the 6-PGK robot, in platform coordinates.

The laws of :mod:`toolkit.controllers` (seed equations 3, 6, 7), written for the
closed-chain dynamics M_p(q_p) q̈_p + h_p(q_p, q̇_p) = J_aᵀ τ_a. With e = q_p,d − q_p and
a* = q̈_p,d + K_v ė + K_p e (critically damped: K_p = ω², K_v = 2ω):

=========================  ==================================================  ========
class                      actuator forces τ_a (N)                             seed
=========================  ==================================================  ========
PlatformComputedTorque     J_a⁻ᵀ (M_p a* + C_p q̇_p + G_p)                      eq. 3
PlatformLowSpeed           J_a⁻ᵀ (diag(M_p) a* + G_p)                          eq. 6
PlatformNewtonEuler        J_a⁻ᵀ Sᵀ RNEA(φ(q_p), S q̇_p, S a* + Ṡ q̇_p)          eq. 7
=========================  ==================================================  ========

They subclass toolkit's controllers (same gains, references, force limits and
bookkeeping; ``make_step(t, q_p, q̇_p) -> τ_a``) on the reduced-coordinate view
:class:`~toolkit.pgk6.model.PlatformRobot`. The plant is either the reduced dynamics
(RK4 on x = (q_p, q̇_p), exact closure by construction) or the 24-DoF tree under
Pinocchio's constraint dynamics (Baumgarte-stabilised): :mod:`toolkit.pgk6.plant`,
:func:`simulate_tracking`.

Units: SI (m, rad, s, N).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..controllers import ComputedTorque, Controller, Gains, LowSpeed, NewtonEuler, make_controller
from ..exceptions import ParameterError
from ..simulation import SimulationResult, save_figure
from ..trajectories import PeriodicTrajectory, Reference
from ..validation import as_vector
from .model import PGK6, PlatformRobot
from .plant import ReducedPlant, TreePlant

logger = logging.getLogger(__name__)

__all__ = [
    "PLATFORM_CONTROLLERS",
    "PlatformComputedTorque",
    "PlatformLowSpeed",
    "PlatformNewtonEuler",
    "TrackingRun",
    "circle_tilt_reference",
    "make_platform_controller",
    "plot_tracking",
    "run_tracking_study",
    "simulate_tracking",
]


class _PlatformLaw:
    """Mixin: accept a :class:`PGK6` (or its :class:`PlatformRobot`) as the controller's model."""

    robot: PlatformRobot

    def __init__(self, robot: PGK6 | PlatformRobot, reference: Reference,
                 gains: Gains | float | Sequence[float] | np.ndarray = 10.0, *,
                 torque_limit: float | Sequence[float] | np.ndarray | str | None = None) -> None:
        if isinstance(robot, PGK6):
            robot = robot.as_robot()
        if not isinstance(robot, PlatformRobot) or robot.parallel is None:
            raise ParameterError(f"the platform controllers need a PGK6 model, got {type(robot).__name__}")
        if isinstance(torque_limit, str) and torque_limit == "model":
            torque_limit = robot.parallel.force_limit
        super().__init__(robot, reference, gains, torque_limit=torque_limit)  # type: ignore[call-arg]

    @property
    def parallel(self) -> PGK6:
        """The controller's model of the parallel robot."""
        return self.robot.parallel


class PlatformComputedTorque(_PlatformLaw, ComputedTorque):
    """Seed equation 3 in platform coordinates: τ_a = J_a⁻ᵀ (M_p a* + h_p)."""

    def law(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        ref, e, edot = self.tracking_error(t, q, v)
        a = self.commanded_acceleration(ref, e, edot)
        M, h, _, J = self.parallel.dynamics_terms(q, v, with_gravity=False)
        return np.linalg.solve(J.T, M @ a + h)


class PlatformLowSpeed(_PlatformLaw, LowSpeed):
    """Seed equation 6: C_p dropped, M_p replaced by its diagonal: τ_a = J_a⁻ᵀ (diag(M_p) a* + G_p)."""

    def law(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        ref, e, edot = self.tracking_error(t, q, v)
        a = self.commanded_acceleration(ref, e, edot)
        M, _, G, J = self.parallel.dynamics_terms(q, v)
        return np.linalg.solve(J.T, np.diag(M) * a + G)


class PlatformNewtonEuler(_PlatformLaw, NewtonEuler):
    """Seed equation 7: one recursive Newton-Euler pass on the tree, projected:
    τ_a = J_a⁻ᵀ Sᵀ RNEA(φ(q_p), S q̇_p, S a* + Ṡ q̇_p)."""

    def law(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        ref, e, edot = self.tracking_error(t, q, v)
        return self.parallel.inverse_dynamics_rnea(q, v, self.commanded_acceleration(ref, e, edot))


#: Platform controllers by CLI name.
PLATFORM_CONTROLLERS: dict[str, type[Controller]] = {
    "ctc": PlatformComputedTorque,
    "low-speed": PlatformLowSpeed,
    "newton-euler": PlatformNewtonEuler,
}


def make_platform_controller(name: str, model: PGK6, reference: Reference,
                             gains: Gains | float | Sequence[float] | np.ndarray = 10.0, *,
                             torque_limit: Any = None) -> Controller:
    """The platform controller called ``name`` ('ctc', 'low-speed', 'newton-euler')."""
    return make_controller(name, model, reference, gains, torque_limit=torque_limit,  # type: ignore[arg-type]
                           table=PLATFORM_CONTROLLERS)


def circle_tilt_reference(home: Sequence[float] | np.ndarray, *, radius: float = 0.05, tilt: float = np.deg2rad(5.0),
                          period: float = 5.0, heave: float = 0.0) -> PeriodicTrajectory:
    r"""A horizontal circle of the platform centre plus a conical tilt, starting at ``home``.

    x = x_h + r (cos ωt − 1), y = y_h + r sin ωt, z = z_h + heave sin ωt,
    pitch = tilt (cos ωt − 1), roll = tilt sin ωt, yaw = yaw_h, with ω = 2π / period.

    Args:
        home: start pose q_p (m, rad).
        radius: r (m).  tilt: amplitude (rad).  period: s.  heave: vertical amplitude (m).
    """
    home = as_vector(home, 6, "home")
    for name, value in (("radius", radius), ("tilt", tilt), ("heave", heave)):
        if not (np.isfinite(value) and value >= 0):
            raise ParameterError(f"{name} must be >= 0, got {value}")
    if not (np.isfinite(period) and period > 0):
        raise ParameterError(f"period must be positive (s), got {period}")
    center = home + np.array([-radius, 0.0, 0.0, 0.0, -tilt, 0.0])
    amplitude = np.array([radius, radius, heave, 0.0, tilt, tilt])
    phase = np.array([0.5 * np.pi, 0.0, 0.0, 0.0, 0.5 * np.pi, 0.0])
    return PeriodicTrajectory(center, amplitude, 1.0 / period, phase)


@dataclass
class TrackingRun:
    """A closed-loop platform tracking run.

    Attributes:
        result: toolkit's :class:`~toolkit.simulation.SimulationResult` in platform
            coordinates (q = q_p, tau = actuator forces τ_a in N, error = q_p,d − q_p).
        q_a: slider positions along the run (m), (N, 6).
        loop_residual: max loop-closure residual of the plant over the run (m).
        simulator: 'reduced' or 'tree'.
        mismatch: the controller model's platform mass factor (1 = exact model).
    """

    result: SimulationResult
    q_a: np.ndarray
    loop_residual: float
    simulator: str
    mismatch: float = 1.0
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def position_error(self) -> np.ndarray:
        """‖e_xyz‖₂ (m) per sample."""
        return np.linalg.norm(self.result.error[:, :3], axis=1)

    @property
    def orientation_error(self) -> np.ndarray:
        """‖e_ψθφ‖₂ (rad) per sample."""
        return np.linalg.norm(self.result.error[:, 3:], axis=1)

    def metrics(self, t_settle: float = 2.0) -> dict[str, Any]:
        """Errors after ``t_settle`` seconds and the force peaks."""
        r = self.result
        late = r.t >= t_settle - 1e-12
        return {
            "controller": r.controller,
            "model": r.model,
            "simulator": self.simulator,
            "platform_mass_factor": self.mismatch,
            "max_position_error_after_settle_m": float(np.max(self.position_error[late])) if late.any() else None,
            "max_orientation_error_after_settle_rad": float(np.max(self.orientation_error[late])) if late.any()
            else None,
            "final_position_error_m": float(self.position_error[-1]),
            "rms_position_error_m": float(np.sqrt(np.mean(self.position_error**2))),
            "peak_force_N": r.peak_torque.tolist(),
            "saturation_fraction": r.saturation_fraction,
            "loop_residual_m": self.loop_residual,
            "t_settle_s": t_settle,
        }

    def to_dict(self, t_settle: float = 2.0) -> dict[str, Any]:
        """JSON-ready: the metrics, the platform-coordinate run and the slider positions."""
        d = {"metrics": self.metrics(t_settle)}
        d.update(self.result.to_dict())
        d["q_a"] = self.q_a.tolist()
        return d


def simulate_tracking(plant: PGK6, controller: Controller, duration: float, *, dt: float = 1e-3, substeps: int = 1,
                      q0: Sequence[float] | np.ndarray | None = None, v0: Sequence[float] | np.ndarray | None = None,
                      initial_error: Sequence[float] | np.ndarray | float = 0.0, simulator: str = "reduced",
                      baumgarte: tuple[float, float] = (100.0, 20.0)) -> TrackingRun:
    r"""Run ``controller`` on ``plant`` with zero-order hold every ``dt`` seconds.

    Args:
        plant: the true robot.
        controller: a platform controller (its own model may differ: mismatch).
        duration: simulated time (s).
        dt: control period (s); ``substeps`` RK4 steps per period.
        q0, v0: initial platform state (default: the reference at t = 0 plus
            ``initial_error`` (m, rad), velocity the reference's).
        simulator: 'reduced' (RK4 on x = (q_p, q̇_p), the symbolic reduced dynamics) or
            'tree' (RK4 on the 24-DoF tree under Pinocchio's constraint dynamics, Baumgarte
            gains ``baumgarte`` = (K_p 1/s², K_d 1/s) against drift).
    """
    if not isinstance(plant, PGK6):
        raise ParameterError(f"plant must be a PGK6, got {type(plant).__name__}")
    if not isinstance(controller, _PlatformLaw):
        raise ParameterError(f"controller must be a platform controller, got {type(controller).__name__}")
    for name, value in (("duration", duration), ("dt", dt)):
        if not (isinstance(value, (int, float, np.floating)) and np.isfinite(value) and value > 0):
            raise ParameterError(f"{name} must be a positive number of seconds, got {value!r}")
    if dt > duration:
        raise ParameterError(f"dt = {dt} s exceeds the duration {duration} s")
    if not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise ParameterError(f"substeps must be a positive integer, got {substeps!r}")
    if simulator not in ("reduced", "tree"):
        raise ParameterError(f"simulator must be 'reduced' or 'tree', got '{simulator}'")
    controller.reset()
    ref0 = controller.reference.sample(0.0)
    err = np.full(6, float(initial_error)) if np.ndim(initial_error) == 0 else as_vector(initial_error, 6,
                                                                                          "initial_error")
    qp = ref0.q + err if q0 is None else as_vector(q0, 6, "q0")
    vp = ref0.v.copy() if v0 is None else as_vector(v0, 6, "v0")
    N = int(round(duration / dt))
    t_grid = dt * np.arange(N + 1)
    Q, V, TAU = np.empty((N + 1, 6)), np.empty((N + 1, 6)), np.empty((N + 1, 6))
    SAT = np.zeros((N + 1, 6), dtype=bool)
    sim = (ReducedPlant(plant, dt, int(substeps)) if simulator == "reduced"
           else TreePlant(plant, dt, int(substeps), baumgarte))
    y = sim.reset(np.concatenate([qp, vp]))
    for k in range(N + 1):
        Q[k], V[k] = y[:6], y[6:]
        tau = controller.make_step(t_grid[k], Q[k], V[k])
        TAU[k], SAT[k] = tau, controller.last_saturated
        if k < N:
            try:
                y = sim.make_step(tau)
            except ParameterError:
                raise ParameterError(f"the closed loop of '{controller.name}' left the workspace or diverged at "
                                     f"t = {t_grid[k + 1]:.4g} s") from None
    if simulator == "reduced":  # exact by construction: checked on a subsample of the run
        residual = max(float(np.max(np.abs(plant.loop_residuals(plant.tree_configuration(Q[k])))))
                       for k in range(0, N + 1, max(1, N // 50)))
    else:
        residual = sim.loop_residual
    refs = [controller.reference.sample(float(t)) for t in t_grid]
    q_ref, v_ref = np.array([r.q for r in refs]), np.array([r.v for r in refs])
    result = SimulationResult(controller=controller.name, model=controller.robot.name, t=t_grid, q=Q, v=V, tau=TAU,
                              q_ref=q_ref, v_ref=v_ref, error=q_ref - Q, saturated=SAT)
    q_a = plant.ik_batch(Q)
    factor = controller.parallel.platform_mass / plant.platform_mass
    return TrackingRun(result=result, q_a=q_a, loop_residual=residual, simulator=simulator, mismatch=float(factor))


def run_tracking_study(plant: PGK6, controllers: Sequence[str] = ("ctc", "low-speed", "newton-euler"), *,
                       mismatch: Sequence[float] = (1.0, 1.2), omega: float = 10.0, duration: float = 5.0,
                       dt: float = 1e-3, initial_error: Sequence[float] | np.ndarray | None = None,
                       reference: Reference | None = None, simulator: str = "reduced",
                       torque_limit: Any = None) -> dict[tuple[str, float], TrackingRun]:
    """Every controller with every platform-mass factor of its model, on the same start.

    Default reference: :func:`circle_tilt_reference` from home (5 s circle of 5 cm and a 5°
    tilt); default start error: (1 cm, −1 cm, 1 cm, 1°, −1°, 1°).
    """
    if reference is None:
        reference = circle_tilt_reference(plant.home)
    if initial_error is None:
        initial_error = np.array([0.01, -0.01, 0.01, *np.deg2rad([1.0, -1.0, 1.0])])
    runs: dict[tuple[str, float], TrackingRun] = {}
    for factor in mismatch:
        model = plant if factor == 1.0 else plant.with_platform_mass(factor)
        for name in controllers:
            ctrl = make_platform_controller(name, model, reference, omega, torque_limit=torque_limit)
            runs[(name, float(factor))] = simulate_tracking(plant, ctrl, duration, dt=dt, initial_error=initial_error,
                                                            simulator=simulator)
            logger.info("%s (platform x%g): %s", name, factor, runs[(name, float(factor))].metrics())
    return runs


def plot_tracking(runs: dict[tuple[str, float], TrackingRun] | Sequence[TrackingRun], path: str | Path,
                  title: str | None = None) -> Path:
    """PNG: position error, orientation error (log scale) and actuator forces vs time, one
    column per platform-mass factor of the controllers' model (side by side)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    items = list(runs.values() if isinstance(runs, dict) else runs)
    if not items:
        raise ParameterError("plot_tracking needs at least one run")
    factors = sorted({r.mismatch for r in items})
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(3, len(factors), figsize=(6.0 * len(factors), 9), sharex=True, squeeze=False)
    for c, f in enumerate(factors):
        for run in (r for r in items if r.mismatch == f):
            t = run.result.t
            label = run.result.controller
            style = {"ctc": "-", "low-speed": "--", "newton-euler": ":"}.get(label, "-.")
            axes[0, c].semilogy(t, np.maximum(run.position_error, 1e-12), style, label=label)
            axes[1, c].semilogy(t, np.maximum(run.orientation_error, 1e-12), style, label=label)
            line = axes[2, c].plot(t, run.result.tau[:, 0], style, label=f"{label} (leg 1)")[0]
            axes[2, c].plot(t, run.result.tau[:, 1:], style, color=line.get_color(), alpha=0.35, lw=0.8)
        head = "exact model" if abs(f - 1.0) < 1e-12 else f"model platform mass x{f:g}"
        axes[0, c].set_title(head)
        axes[0, c].set_ylabel("‖position error‖ (m)")
        axes[1, c].set_ylabel("‖orientation error‖ (rad)")
        axes[2, c].set_ylabel("actuator force (N)")
        axes[2, c].set_xlabel("t (s)")
        for ax in axes[:, c]:
            ax.grid(True, alpha=0.3)
        axes[0, c].legend(fontsize=8)
    return save_figure(fig, path, title, dpi=100)

