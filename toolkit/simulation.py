r"""Closed-loop tracking experiments: a computed-torque controller on a simulated robot.

The plant (:class:`toolkit.plant.Plant`) integrates ẋ = (q̇, q̈),
q̈ = ABA(q, q̇, τ − τ_f(q̇) + Jᵀh) (toolkit.dynamics, Pinocchio) with the plant's own
:class:`~toolkit.robot.Robot`, friction and contact wrench; the controller sees measured
states (optional Gaussian noise of explicitly named standard deviations, seeded) and uses
its own model, which may differ from the plant's (:func:`mismatched_robot`).

Two control timings:

* zero-order hold (default): the controller runs every ``dt`` seconds and its torque is
  held while the plant integrates over the period (``substeps`` RK4 steps, or the
  adaptive DOP853 of :func:`toolkit.integrators.simulate`): the closed loop of
  :func:`toolkit.loop.run_loop`;
* continuous: τ = controller(t, q, q̇) inside the right-hand side (no noise), so that the
  closed loop is the ODE the theory speaks of (the error-dynamics check).

Units: SI (s, rad, rad/s, N m).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from . import dynamics
from .controllers import Controller
from .dynamics import ExternalWrench, JointFriction
from .exceptions import DimensionError, ParameterError
from .integrators import MAX_SUBSTEPS, rk4_step, simulate
from .loop import LoopTrace, run_loop
from .plant import Plant, check_noise_std
from .results import save_figure
from .robot import Robot
from .validation import as_periods, as_vector, check_count

logger = logging.getLogger(__name__)

__all__ = [
    "MAX_PLANT_STEPS",
    "TrackingExperiment",
    "SimulationResult",
    "mismatched_robot",
    "plot_results",
    "run_tracking_experiment",
    "experiment_plant",
    "simulate_closed_loop",
    "summary_table",
]


#: Most RK4 steps of the plant in one controller's run (periods times substeps): ten million
#: are a long experiment's; more are a typo.
MAX_PLANT_STEPS = 10_000_000


def mismatched_robot(robot: Robot, scale: float, *, rng: np.random.Generator | None = None,
                     armature: bool = True) -> Robot:
    r"""A copy of ``robot`` whose link masses and inertias are off by a factor.

    Every link's mass and rotational inertia are multiplied by 1 + ``scale`` (centres of
    mass unchanged), or, with ``rng``, by independent factors drawn from
    U(1 − |scale|, 1 + |scale|) per link. With ``armature`` the rotor inertias are scaled
    by the same rule. Kinematics and gravity are untouched.

    Args:
        scale: relative error F (e.g. 0.2 for a model 20 % heavier), F > −1.
        rng: seeded generator for per-link random factors; None for the uniform factor.
        armature: scale the armature too.
    """
    try:
        scale = float(scale)
    except (TypeError, ValueError):
        raise ParameterError(f"mismatch scale must be a number, got {scale!r}") from None
    if not np.isfinite(scale) or scale <= -1.0 or (rng is not None and abs(scale) >= 1.0):
        raise ParameterError(f"mismatch scale must be finite and > −1 (|F| < 1 with random factors), got {scale}")
    model = robot.model.copy()
    for j in range(1, model.njoints):
        f = 1.0 + scale if rng is None else rng.uniform(1.0 - abs(scale), 1.0 + abs(scale))
        body = model.inertias[j]
        with np.errstate(over="ignore"):
            mass, inertia = body.mass * f, np.asarray(body.inertia) * f
        if not (np.isfinite(mass) and np.all(np.isfinite(inertia))):
            raise ParameterError(f"mismatch scale {scale:g} overflows the mass or inertia of the body of joint "
                                 f"'{model.names[j]}' of {robot.name}")
        model.inertias[j] = pin.Inertia(mass, np.asarray(body.lever), inertia)
    if armature:
        arm = np.asarray(model.armature, dtype=np.float64)
        factors = np.full(model.nv, 1.0 + scale) if rng is None else rng.uniform(1 - abs(scale), 1 + abs(scale), model.nv)
        model.armature = arm * factors
    label = f"{robot.name} (model x{1 + scale:g})" if rng is None else f"{robot.name} (model ±{abs(scale):g})"
    return robot.with_model(model, label)


@dataclass
class TrackingExperiment:
    """One closed-loop experiment, shared by every controller that runs it.

    Attributes:
        plant: the simulated robot (nq == nv).
        duration: simulated time (s), a whole number of periods ``dt``.
        dt: control period (s) with zero-order hold, else the output grid.
        zero_order_hold: False evaluates the controller inside the ODE (continuous).
        substeps: RK4 steps per ``dt``.
        integrator: "rk4" (fixed step dt/substeps) or "adaptive" (DOP853, tolerances
            ``rtol``/``atol``).
        q0, v0: initial state (default: the first controller's reference at t = 0 plus
            ``initial_error``).
        initial_error: added to the default q0 (rad), scalar or (nv,).
        friction: joint friction of the plant (not known to the controllers).
        wrench: external wrench(es) on the plant.
        noise_std_q: standard deviation of the position measurement noise (rad).
        noise_std_v: standard deviation of the velocity measurement noise (rad/s).
        seed: seed of the noise generator (each controller gets the same noise sequence).
    """

    plant: Robot
    duration: float
    dt: float = 1e-3
    zero_order_hold: bool = True
    substeps: int = 4
    integrator: str = "rk4"
    q0: Sequence[float] | np.ndarray | None = None
    v0: Sequence[float] | np.ndarray | None = None
    initial_error: float | Sequence[float] | np.ndarray = 0.0
    friction: JointFriction | None = None
    wrench: ExternalWrench | Sequence[ExternalWrench] | None = None
    noise_std_q: float = 0.0
    noise_std_v: float = 0.0
    seed: int = 0
    rtol: float = 1e-10
    atol: float = 1e-10

    def __post_init__(self) -> None:
        if not isinstance(self.plant, Robot):
            raise ParameterError(f"plant must be a toolkit Robot, got {type(self.plant).__name__}")
        if self.plant.nq != self.plant.nv:  # continuous joints are in their angle chart already
            raise ParameterError(f"plant '{self.plant.name}' has nq = {self.plant.nq} != nv = {self.plant.nv}, joints "
                                 f"{', '.join(self.plant.non_vector_joints)}: the simulator needs a vector state "
                                 "(fixed-base robots; free flyers and spherical joints are not supported)")
        for name in ("duration", "dt"):
            value = getattr(self, name)
            if not isinstance(value, (int, float, np.floating)) or not np.isfinite(value) or value <= 0:
                raise ParameterError(f"TrackingExperiment.{name} must be a positive number (s), got {value!r}")
        if self.dt > self.duration:
            raise ParameterError(f"TrackingExperiment.dt = {self.dt} s exceeds the duration {self.duration} s")
        if not isinstance(self.substeps, (int, np.integer)) or self.substeps < 1:
            raise ParameterError(f"TrackingExperiment.substeps must be a positive integer, got {self.substeps!r}")
        check_count(self.substeps, MAX_SUBSTEPS, "TrackingExperiment.substeps (RK4 steps per period)",
                    advice="fewer substeps")
        # Each controller's record holds t, q, q̇, τ, q_ref, q̇_ref, e and the clipped joints per period.
        periods = as_periods(self.duration, self.dt, "TrackingExperiment.duration",
                             bytes_each=8.0 * (1 + 7 * self.plant.nv))
        check_count(periods * self.substeps, MAX_PLANT_STEPS, f"the plant's RK4 steps ({periods} periods x "
                    f"{self.substeps} substeps)", advice="fewer substeps or a shorter duration")
        if self.integrator not in ("rk4", "adaptive"):
            raise ParameterError(f"TrackingExperiment.integrator must be 'rk4' or 'adaptive', got '{self.integrator}'")
        for name in ("noise_std_q", "noise_std_v"):
            value = getattr(self, name)
            if not isinstance(value, (int, float, np.floating)) or not np.isfinite(value) or value < 0:
                raise ParameterError(f"TrackingExperiment.{name} must be a non-negative standard deviation, got {value!r}")
            check_noise_std(np.array([value]), f"TrackingExperiment.{name}")
        if not self.zero_order_hold and (self.noise_std_q > 0 or self.noise_std_v > 0):
            raise ParameterError("measurement noise needs a sampled controller (zero_order_hold=True)")
        if np.ndim(self.initial_error) == 0:
            try:
                ok = np.isfinite(float(self.initial_error))
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise ParameterError(f"TrackingExperiment.initial_error must be finite (rad), got {self.initial_error!r}")
        if self.friction is not None and not isinstance(self.friction, JointFriction):
            raise ParameterError("TrackingExperiment.friction must be a toolkit.dynamics.JointFriction")

    @property
    def steps(self) -> int:
        """Number of control periods (``duration`` holds a whole number of them)."""
        return int(round(self.duration / self.dt))

    def initial_state(self, controller: Controller) -> tuple[np.ndarray, np.ndarray]:
        """(q0, v0) for a run of ``controller``."""
        n = self.plant.nv
        ref = controller.reference.sample(0.0)
        if self.q0 is None:
            if np.ndim(self.initial_error) == 0:
                err = np.full(n, float(self.initial_error))
            else:
                err = as_vector(self.initial_error, n, "initial_error")
            q0 = ref.q + err
        else:
            q0 = as_vector(self.q0, n, "q0")
        v0 = ref.v.copy() if self.v0 is None else as_vector(self.v0, n, "v0")
        return np.asarray(q0, dtype=np.float64).copy(), v0


@dataclass
class SimulationResult:
    """A closed-loop run.

    Attributes:
        controller: the controller's name.
        model: the controller's model name (shows a mismatch).
        t: times (s), (N,).
        q, v: plant state (rad, rad/s), (N, n).
        tau: applied torque (N m), (N, n) (held value over the following period).
        q_ref, v_ref: the reference (rad, rad/s), (N, n).
        error: q_ref − q (rad), (N, n).
        saturated: which joints were clipped at each sample, (N, n) bool.
    """

    controller: str
    model: str
    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray
    q_ref: np.ndarray
    v_ref: np.ndarray
    error: np.ndarray
    saturated: np.ndarray

    @classmethod
    def from_run(cls, controller: Controller, t: np.ndarray, q: np.ndarray, v: np.ndarray, tau: np.ndarray,
                 saturated: np.ndarray) -> "SimulationResult":
        """The result of ``controller``'s run: the reference sampled on ``t`` (s) and the
        error q_ref − q."""
        refs = [controller.reference.sample(float(tk)) for tk in t]
        q_ref = np.array([r.q for r in refs])
        return cls(controller=controller.name, model=controller.model_name, t=np.asarray(t), q=np.array(q),
                   v=np.array(v), tau=np.asarray(tau), q_ref=q_ref, v_ref=np.array([r.v for r in refs]),
                   error=q_ref - q, saturated=np.asarray(saturated, dtype=bool))

    @classmethod
    def from_trace(cls, controller: Controller, trace: LoopTrace, *, measured: bool = False) -> "SimulationResult":
        """The result of a :func:`~toolkit.loop.run_loop` with ``final_input`` (an input
        at every sample); q, v are the true states, or the measured ones with ``measured``."""
        n = controller.dynamics.nv
        states = trace.y if measured else trace.x
        saturated = np.array([r.saturated for r in controller.records]).reshape(len(trace.u), n)
        return cls.from_run(controller, trace.t, states[:, :n], states[:, n:], trace.u, saturated)

    @property
    def error_rate(self) -> np.ndarray:
        """ė = q̇_ref − q̇ (rad/s), (N, n)."""
        return self.v_ref - self.v

    @property
    def rms_error(self) -> float:
        """RMS over time and joints of e (rad)."""
        return float(np.sqrt(np.mean(self.error**2)))

    @property
    def max_error(self) -> float:
        """max |e| over time and joints (rad)."""
        return float(np.max(np.abs(self.error)))

    @property
    def final_error(self) -> float:
        """max_i |e_i| at the last sample (rad)."""
        return float(np.max(np.abs(self.error[-1])))

    @property
    def peak_torque(self) -> np.ndarray:
        """max |τ_i| per joint (N m)."""
        return np.max(np.abs(self.tau), axis=0)

    @property
    def saturation_fraction(self) -> float:
        """Share of the samples where at least one joint was clipped."""
        return float(np.mean(np.any(self.saturated, axis=1)))

    def summary(self) -> dict[str, Any]:
        return {
            "controller": self.controller,
            "model": self.model,
            "rms_error_rad": self.rms_error,
            "max_error_rad": self.max_error,
            "final_error_rad": self.final_error,
            "peak_torque_Nm": self.peak_torque.tolist(),
            "saturation_fraction": self.saturation_fraction,
        }

    def to_dict(self) -> dict[str, Any]:
        d = self.summary()
        for name in ("t", "q", "v", "tau", "q_ref", "v_ref", "error", "saturated"):
            d[name] = getattr(self, name).tolist()
        return d


def _plant_rhs(scenario: TrackingExperiment):
    plant, friction, wrench = scenario.plant, scenario.friction, scenario.wrench

    def f(x: np.ndarray, tau: np.ndarray) -> np.ndarray:
        return dynamics.state_derivative(plant, x, tau, friction=friction, wrench=wrench)

    return f


def experiment_plant(scenario: TrackingExperiment) -> Plant:
    """The sampled plant of a zero-order-hold scenario (its integrator, disturbances, noise)."""
    n = scenario.plant.nv
    std = np.concatenate([np.full(n, scenario.noise_std_q), np.full(n, scenario.noise_std_v)])
    return Plant(scenario.plant, scenario.dt, substeps=scenario.substeps, friction=scenario.friction,
                 wrench=scenario.wrench, noise_std=std if np.any(std > 0) else None, seed=scenario.seed,
                 integrator=scenario.integrator, rtol=scenario.rtol, atol=scenario.atol)


def simulate_closed_loop(scenario: TrackingExperiment, controller: Controller) -> SimulationResult:
    """Run ``controller`` on ``scenario`` and record every dt (s).

    The scenario's control period becomes the controller's sampling period
    (``controller.dt = scenario.dt``).
    """
    if not isinstance(controller, Controller):
        raise ParameterError(f"controller must be a toolkit Controller, got {type(controller).__name__}")
    n = scenario.plant.nv
    if controller.dynamics.nv != n or controller.reference.dim != n:
        raise DimensionError(f"controller '{controller.name}' has nv = {controller.dynamics.nv}, plant has {n}")
    controller.dt = scenario.dt
    q0, v0 = scenario.initial_state(controller)
    x = np.concatenate([q0, v0])
    N = scenario.steps
    if scenario.zero_order_hold:
        trace = run_loop(controller, experiment_plant(scenario), x, N, final_input=True)
        return SimulationResult.from_trace(controller, trace)
    controller.reset()
    f = _plant_rhs(scenario)
    t_grid = scenario.dt * np.arange(N + 1)
    X = np.empty((N + 1, 2 * n))

    def closed(t: float, xx: np.ndarray) -> np.ndarray:
        return f(xx, controller.torque(t, xx[:n], xx[n:])[0])

    if scenario.integrator == "rk4":
        # RK4 on the autonomous augmented state (x, t), ṫ = 1 (exact for t).
        def augmented(xa: np.ndarray, _u: Any) -> np.ndarray:
            return np.append(closed(xa[-1], xa[:-1]), 1.0)

        h = scenario.dt / scenario.substeps
        X[0] = x
        xa = np.append(x, 0.0)
        for k in range(N):
            for _ in range(scenario.substeps):
                xa = rk4_step(augmented, xa, None, h)
            xa[-1] = t_grid[k + 1]
            X[k + 1] = xa[:-1]
    else:
        X[:] = simulate(closed, x, t_grid[-1], t_eval=t_grid, rtol=scenario.rtol, atol=scenario.atol).x
    TAU = np.empty((N + 1, n))
    SAT = np.zeros((N + 1, n), dtype=bool)
    for k in range(N + 1):
        TAU[k], SAT[k] = controller.torque(t_grid[k], X[k, :n], X[k, n:])
    controller.steps = N + 1
    controller.saturated_steps = int(np.sum(np.any(SAT, axis=1)))
    return SimulationResult.from_run(controller, t_grid, X[:, :n], X[:, n:], TAU, SAT)


def run_tracking_experiment(scenario: TrackingExperiment, controllers: Sequence[Controller]) -> dict[str, SimulationResult]:
    """Run every controller on the same scenario (same initial state rule, same noise)."""
    if not controllers:
        raise ParameterError("run_tracking_experiment needs at least one controller")
    results: dict[str, SimulationResult] = {}
    for c in controllers:
        key = c.name if c.name not in results else f"{c.name}#{len(results)}"
        results[key] = simulate_closed_loop(scenario, c)
        logger.info("%s: rms error %.3e rad", key, results[key].rms_error)
    return results


def summary_table(results: dict[str, SimulationResult] | Sequence[SimulationResult]) -> list[dict[str, Any]]:
    """One summary row per run (see :meth:`SimulationResult.summary`)."""
    runs = results.values() if isinstance(results, dict) else results
    return [r.summary() for r in runs]


def plot_results(results: dict[str, SimulationResult] | Sequence[SimulationResult], path: str | Path,
                 title: str | None = None) -> Path:
    """PNG of the tracking error q_d − q (rad) and the torque τ (N m) of every joint vs time
    (s): per joint an error panel above a torque panel, four joints a row; each controller
    in its own line style, so that coinciding runs stay visible."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = list(results.values() if isinstance(results, dict) else results)
    if not runs:
        raise ParameterError("plot_results needs at least one result")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    n = runs[0].q.shape[1]
    cols = min(n, 4)
    rows = -(-n // cols)
    fig, axes = plt.subplots(2 * rows, cols, figsize=(3.4 * cols + 1, 5.6 * rows), sharex=True, squeeze=False)
    styles = ("-", "--", ":", "-.")
    for k, r in enumerate(runs):
        style = dict(ls=styles[k % len(styles)], lw=1.6 if k == 0 else 1.2)
        for j in range(n):
            axes[2 * (j // cols), j % cols].plot(r.t, r.error[:, j], label=r.controller, **style)
            axes[2 * (j // cols) + 1, j % cols].plot(r.t, r.tau[:, j], label=r.controller, **style)
    for j in range(rows * cols):
        err, tau = axes[2 * (j // cols), j % cols], axes[2 * (j // cols) + 1, j % cols]
        if j >= n:
            err.set_visible(False)
            tau.set_visible(False)
            continue
        err.set_title(f"joint {j + 1}: error q_d − q [rad]", fontsize=9)
        tau.set_title(f"joint {j + 1}: torque τ [N m]", fontsize=9)
        tau.set_xlabel("t [s]")
        tau.tick_params(labelbottom=True)
        for ax in (err, tau):
            ax.grid(True, alpha=0.3)
        if j % cols == 0:
            err.set_ylabel("q_d − q [rad]")
            tau.set_ylabel("τ [N m]")
    axes[0, cols - 1].legend(fontsize=8, loc="best")
    return save_figure(fig, path, title, dpi=110)


