r"""The seed's computed-torque family on the 6-PGK robot, in platform coordinates.

The laws of :mod:`toolkit.control_laws` (seed equations 3, 6, 7) need of a model only
:class:`~toolkit.protocols.DynamicsProtocol`; :class:`PlatformDynamics` provides it for the
closed-chain dynamics M_p(q_p) q̈_p + h_p(q_p, q̇_p) = J_aᵀ τ_a, so that with
e = q_p,d − q_p and a* = q̈_p,d + K_v ė + K_p e (critically damped: K_p = ω², K_v = 2ω):

=============  ==================================================  ========
controller     actuator forces τ_a (N)                             seed
=============  ==================================================  ========
ctc            J_a⁻ᵀ (M_p a* + C_p q̇_p + G_p)                      eq. 3
low-speed      J_a⁻ᵀ (diag(M_p) a* + G_p)                          eq. 6
newton-euler   J_a⁻ᵀ Sᵀ RNEA(φ(q_p), S q̇_p, S a* + Ṡ q̇_p)          eq. 7
=============  ==================================================  ========

:func:`make_platform_controller` builds them (toolkit's :class:`~toolkit.controllers.ComputedTorque`,
:class:`~toolkit.controllers.LowSpeed`, :class:`~toolkit.controllers.NewtonEuler` on a
:class:`PlatformDynamics`; ``make_step(y) -> τ_a`` with y = (q_p, q̇_p)). The plant is either
the reduced dynamics (RK4 on x = (q_p, q̇_p), exact closure by construction) or the 24-DoF
tree under Pinocchio's constraint dynamics (Baumgarte-stabilised): :mod:`toolkit.pgk6.plant`,
:func:`simulate_tracking` (the closed loop of :func:`toolkit.loop.run_loop`).

Units: SI (m, rad, s, N).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import dynamics
from ..controllers import (
    ComputedTorque,
    Controller,
    Gains,
    LowSpeed,
    NewtonEuler,
    TorqueLimit,
    make_controller,
)
from ..exceptions import ParameterError
from ..loop import run_loop
from ..results import readable_log_axis, save_figure
from ..simulation import SimulationResult
from ..trajectories import JointReference, PeriodicTrajectory
from ..validation import as_periods, as_vector
from . import PGK6, ReducedPlant, TreePlant

logger = logging.getLogger(__name__)

__all__ = [
    "PLATFORM_CONTROLLERS",
    "PlatformDynamics",
    "TrackingRun",
    "circle_tilt_reference",
    "make_platform_controller",
    "plot_tracking",
    "run_tracking_study",
    "simulate_tracking",
]


class PlatformDynamics:
    r""":class:`~toolkit.protocols.DynamicsProtocol` of the 6-PGK in platform coordinates q_p.

    M_p, h_p = C_p q̇_p + G_p and G_p are the model's reduced dynamics
    (:meth:`PGK6.dynamics_terms <toolkit.pgk6.PGK6.dynamics_terms>`); the Newton-Euler
    form is τ_p = Sᵀ RNEA(φ(q_p), S q̇_p, S q̈_p + Ṡ q̇_p) on the tree; the actuation map
    is τ_a = J_a(q_p)⁻ᵀ τ_p (N), and the actuator limits are the URDF's force limits.

    Args:
        model: the controller's :class:`~toolkit.pgk6.PGK6`.
    """

    nv = 6

    def __init__(self, model: PGK6) -> None:
        if not isinstance(model, PGK6):
            raise ParameterError(f"the platform controllers need a PGK6 model, got {type(model).__name__}")
        self.model = model
        self.name = f"{model.name}-platform"
        # A law asks for several of M_p, h_p, G_p, J_a at one state: one evaluation of the
        # kinematics and dynamics per state, kept until the state changes.
        self._q_key: bytes | None = None
        self._v_key: bytes | None = None
        self._at_q: dict[str, np.ndarray] = {}

    @property
    def source(self) -> PGK6:
        return self.model

    @property
    def actuator_limit(self) -> np.ndarray:
        """The URDF's actuator force bounds (N), (6,)."""
        return self.model.force_limit

    def _terms(self, q: np.ndarray, v: np.ndarray | None) -> dict[str, np.ndarray]:
        """M_p, G_p, J_a at q (and h_p at (q, v) when v is given)."""
        qb = q.tobytes()
        vb = None if v is None else v.tobytes()
        fresh = qb != self._q_key or "M" not in self._at_q
        if fresh or (vb is not None and vb != self._v_key):
            M, h, G, J = self.model.dynamics_terms(q, np.zeros(6) if v is None else v)
            self._q_key, self._v_key = qb, (np.zeros(6).tobytes() if v is None else vb)
            self._at_q = {"M": M, "h": h, "G": G, "J": J}
        return self._at_q

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        return self._terms(q, None)["M"]

    def nonlinear_effects(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        return self._terms(q, v)["h"]

    def gravity(self, q: np.ndarray) -> np.ndarray:
        return self._terms(q, None)["G"]

    def inverse_dynamics(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """τ_p = Sᵀ RNEA(φ(q_p), S q̇_p, S q̈_p + Ṡ q̇_p): one recursive pass on the tree."""
        q_tree, S, Sdot_dq = self.model.tree_kinematics(q, v)
        if q.tobytes() != self._q_key:  # J_a for the actuation map, from the same S
            self._q_key, self._v_key, self._at_q = q.tobytes(), None, {}
        self._at_q.setdefault("J", S[self.model.rail_q])
        return S.T @ dynamics.inverse_dynamics(self.model.tree, q_tree, S @ v, S @ a + Sdot_dq)

    def actuation(self, q: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """τ_a = J_a(q_p)⁻ᵀ τ_p (N)."""
        J = self._at_q.get("J") if q.tobytes() == self._q_key else None
        if J is None:
            J = self.model.actuator_jacobian(q, warn=False)
        return np.linalg.solve(J.T, tau)

    def __repr__(self) -> str:
        return f"PlatformDynamics({self.name!r})"


#: Platform controllers by CLI name (toolkit's laws on :class:`PlatformDynamics`).
PLATFORM_CONTROLLERS: dict[str, type[Controller]] = {
    "ctc": ComputedTorque,
    "low-speed": LowSpeed,
    "newton-euler": NewtonEuler,
}


def make_platform_controller(name: str, model: PGK6, reference: JointReference,
                             gains: Gains | float | Sequence[float] | np.ndarray = 10.0, *,
                             torque_limit: TorqueLimit = None, dt: float = 1e-3) -> Controller:
    """The platform controller called ``name`` ('ctc', 'low-speed', 'newton-euler') on the
    controller's model ``model``; ``torque_limit='model'`` is the URDF's force limits (N)."""
    return make_controller(name, PlatformDynamics(model), reference, gains, torque_limit=torque_limit,
                           table=PLATFORM_CONTROLLERS, dt=dt)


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
        controller: a platform controller (:func:`make_platform_controller`; its own model
            may differ: mismatch); its sampling period becomes ``dt``.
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
    if not (isinstance(controller, Controller) and isinstance(controller.dynamics, PlatformDynamics)):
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
    ref0 = controller.reference.sample(0.0)
    err = np.full(6, float(initial_error)) if np.ndim(initial_error) == 0 else as_vector(initial_error, 6,
                                                                                          "initial_error")
    qp = ref0.q + err if q0 is None else as_vector(q0, 6, "q0")
    vp = ref0.v.copy() if v0 is None else as_vector(v0, 6, "v0")
    N = as_periods(duration, dt, "duration", bytes_each=8.0 * 40)  # a record of t, q, v, F, references, errors
    sim = (ReducedPlant(plant, dt, int(substeps)) if simulator == "reduced"
           else TreePlant(plant, dt, int(substeps), baumgarte))
    controller.dt = float(dt)
    trace = run_loop(controller, sim, np.concatenate([qp, vp]), N, final_input=True)
    result = SimulationResult.from_trace(controller, trace, measured=True)
    Q = result.q
    if simulator == "reduced":  # exact by construction: checked on a subsample of the run
        residual = max(float(np.max(np.abs(plant.loop_residuals(plant.tree_configuration(Q[k])))))
                       for k in range(0, N + 1, max(1, N // 50)))
    else:
        residual = sim.loop_residual
    factor = controller.robot.platform_mass / plant.platform_mass
    return TrackingRun(result=result, q_a=plant.ik_batch(Q), loop_residual=residual, simulator=simulator,
                       mismatch=float(factor))


def run_tracking_study(plant: PGK6, controllers: Sequence[str] = ("ctc", "low-speed", "newton-euler"), *,
                       mismatch: Sequence[float] = (1.0, 1.2), omega: float = 10.0, duration: float = 5.0,
                       dt: float = 1e-3, initial_error: Sequence[float] | np.ndarray | None = None,
                       reference: JointReference | None = None, simulator: str = "reduced",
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
    """PNG: position error (m), orientation error (rad; both log scale) and actuator forces
    (N) vs time (s), one column per platform-mass factor of the controllers' model (side by side)."""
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
        axes[0, c].set_title(f"{head}: platform position error [m]", fontsize=10)
        axes[1, c].set_title(f"{head}: platform orientation error [rad]", fontsize=10)
        axes[2, c].set_title(f"{head}: actuator forces [N] (leg 1 dark, legs 2-6 light)", fontsize=10)
        axes[0, c].set_ylabel("‖position error‖ [m]")
        axes[1, c].set_ylabel("‖orientation error‖ [rad]")
        axes[2, c].set_ylabel("actuator force [N]")
        axes[2, c].set_xlabel("t [s]")
        for ax in axes[:, c]:
            ax.grid(True, alpha=0.3)
            readable_log_axis(ax.yaxis)
        axes[0, c].legend(fontsize=8)
    return save_figure(fig, path, title, dpi=100)

