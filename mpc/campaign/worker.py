"""What a worker does: build (or reuse) a controller and its plant, run one scenario, measure it.

Controllers are expensive to build (an NMPC's problem and compiled solver, an RTI's
generated functions: loaded from the compile cache, but not for free) and cheap to
reset, so each worker process keeps them in :data:`_CACHE`, keyed by
:attr:`~mpc.campaign.scenarios.Scenario.controller_key`, and reuses them for every
scenario it is given (``run_loop`` resets a controller before each closed loop). Plants
are built per scenario: they hold the scenario's noise seed.

:func:`run_scenario` never raises for a scenario's own failure (a solver error, a
diverged loop, a bad setting): it returns a row with ``status = "error"`` and the error,
so that a campaign goes on.
"""

from __future__ import annotations

import logging
import os
import socket
import time
import traceback
from typing import Any

import numpy as np

from mpc.campaign.scenarios import Scenario
from mpc.control.closed_loop import run_closed_loop
from mpc.presets.catalogue import problem_entry
from mpc.presets.controllers import MPC_KINDS, make_mpc_controller
from toolkit.controllers import make_controller
from toolkit.pgk6.control import PlatformDynamics
from toolkit.robot import Robot
from toolkit.trajectories import QuinticTrajectory
from toolkit.validation import as_per_component, as_vector

logger = logging.getLogger(__name__)

__all__ = ["clear_cache", "run_batch", "run_scenario"]

#: This process's systems and controllers, by key (see the module docstring).
_CACHE: dict[str, Any] = {}


def clear_cache() -> None:
    """Forget this process's systems and controllers."""
    _CACHE.clear()


def _cached(key: str, build: Any) -> tuple[Any, bool]:
    """(value, whether it was already built) for ``key``."""
    if key in _CACHE:
        return _CACHE[key], True
    _CACHE[key] = value = build()
    return value, False


def _tracking_dynamics(model: Any) -> Any:
    """A controller model the computed-torque laws take: a Robot as is, a parallel robot
    through its platform dynamics (toolkit.pgk6.control)."""
    if isinstance(model, Robot):
        return model
    return PlatformDynamics(model)


def _build_controller(sc: Scenario, setup: Any, system: Any, problem: Any, x0: np.ndarray) -> Any:
    """The scenario's controller on its (possibly mismatched) model of ``system``; a
    tracking controller's quintic runs from the nominal start ``x0``'s q to x_f's."""
    c = sc.controller
    mismatch = sc.mismatch
    model = system if (not isinstance(mismatch, str) and mismatch == 0) else setup.mismatch(system, mismatch)
    if c["kind"] in MPC_KINDS:
        pb = setup.mpc(model, horizon=c["horizon"] or setup.horizon, sampling=c["sampling"] or setup.sampling)
        return make_mpc_controller(c["kind"], pb, solver=c.get("solver", "auto"), qp=c.get("qp", "auto"))[0]
    nq = problem.nx // 2
    move = c["move_time"] or 0.7 * sc.duration
    reference = QuinticTrajectory(x0[:nq], problem.xf[:nq], move)
    dyn = _tracking_dynamics(model)
    return make_controller(c["kind"], dyn, reference, c["omega"], torque_limit=c["torque_limit"], dt=c["dt"])


def _x0(sc: Scenario, x0: np.ndarray) -> tuple[np.ndarray, float]:
    """The perturbed initial state and the perturbation's norm (seeded by the draw)."""
    std = as_per_component(sc.x0_std, x0.size, "draws.x0_std (rad, rad/s)")
    if not np.any(std > 0):
        return x0.copy(), 0.0
    delta = np.random.default_rng([sc.seed, 1]).normal(0.0, 1.0, x0.size) * std
    return x0 + delta, float(np.linalg.norm(delta))


def _violation(problem: Any, x: np.ndarray, u: np.ndarray) -> float:
    """Largest excess over the problem's limits: |u| > u_max, |q̇| > v_max, q outside
    [q_min, q_max], path constraints (0: none exceeded; the limits' own units)."""
    n = problem.nx // 2
    worst = [0.0]
    if u.size:
        worst.append(float(np.max(np.abs(u) - problem.u_max)))
    if problem.v_max is not None:
        worst.append(float(np.max(np.abs(x[:, n:]) - problem.v_max)))
    if problem.q_min is not None:
        worst.append(float(np.max(problem.q_min - x[:, :n])))
    if problem.q_max is not None:
        worst.append(float(np.max(x[:, :n] - problem.q_max)))
    if problem.path_constraint is not None:
        worst.append(max(float(problem.path_constraint.violation(xk)) for xk in x))
    return max(0.0, *worst)


def _rms_error(controller: Any, problem: Any, t: np.ndarray, x: np.ndarray) -> float:
    """RMS over the samples of ‖q − q_ref(t)‖ (rad or m): the reference of a tracking
    controller, else the target's q."""
    n = problem.nx // 2
    reference = getattr(controller, "reference", None)
    if reference is not None:
        q_ref = np.array([reference.sample(float(tk)).q for tk in t])
    else:
        q_ref = np.broadcast_to(problem.xf[:n], (t.size, n))
    return float(np.sqrt(np.mean(np.sum((x[:, :n] - q_ref) ** 2, axis=1))))


def nan_metrics() -> dict[str, Any]:
    nan = float("nan")
    return {"status": "error", "error": "", "success": False, "final_error": nan, "rms_error": nan,
            "max_torque": nan, "constraint_violation": nan, "step_time_median_s": nan, "step_time_p99_s": nan,
            "steps": 0, "failed_steps": 0, "cost": nan, "x0_perturbation": nan, "build_time_s": 0.0,
            "controller_cached": False}


def run_scenario(sc: Scenario, keep_trajectory: bool = False) -> tuple[dict[str, Any], dict[str, np.ndarray] | None]:
    """One closed loop: (its row of the table, its trajectory t, x, u or None).

    The row holds :meth:`Scenario.parameters` and the metrics: ``status`` ('ok' or
    'error') and ``error``, ``success`` (ok, no failed step, final error <=
    ``success_tolerance``), ``final_error`` ‖x_K − x_f‖, ``rms_error``, ``max_torque`` (max
    |u|, N m or N), ``constraint_violation``, ``step_time_median_s`` and ``step_time_p99_s``
    of ``make_step``, ``steps``, ``failed_steps``, ``cost``, ``wall_time_s`` (the whole
    scenario, a controller build included), ``build_time_s`` (0 when reused), the worker.
    """
    start = time.perf_counter()
    row = {**sc.parameters(), **nan_metrics()}
    trajectory = None
    try:
        robot_name, setup = problem_entry(sc.problem).setup(sc.robot)
        row["robot"] = robot_name
        sys_key = f"system:{sc.problem}:{robot_name}"
        (system, problem), _ = _cached(sys_key, lambda: setup.default_system(robot_name))
        nominal = problem.x0 if sc.x0 is None else as_vector(sc.x0, problem.nx, "x0 (the campaign's initial state)")
        t_build = time.perf_counter()
        controller, reused = _cached(sc.controller_key,
                                     lambda: _build_controller(sc, setup, system, problem, nominal))
        row["build_time_s"] = 0.0 if reused else time.perf_counter() - t_build
        row["controller_cached"] = reused
        simulator = sc.simulator or setup.simulators[0]
        plant = setup.plant(system, controller.dt, simulator, sc.noise_std or None, sc.seed)
        x0, row["x0_perturbation"] = _x0(sc, nominal)
        result = run_closed_loop(controller, plant, x0, sc.duration)
        st = result.step_solve_time_s
        row.update(status="ok", final_error=result.final_error, rms_error=_rms_error(controller, problem, result.t,
                                                                                    result.x),
                   max_torque=float(np.max(np.abs(result.u))) if result.u.size else 0.0,
                   constraint_violation=_violation(problem, result.x, result.u),
                   step_time_median_s=float(np.median(st)), step_time_p99_s=float(np.percentile(st, 99)),
                   steps=int(st.size), failed_steps=result.failed_steps, cost=result.cost)
        row["success"] = bool(result.failed_steps == 0 and not result.stopped and np.isfinite(result.final_error)
                              and result.final_error <= sc.success_tolerance)
        if keep_trajectory:
            trajectory = {"t": result.t, "x": result.x, "u": result.u}
    except Exception as exc:  # noqa: BLE001 - a scenario's failure is a result, the campaign goes on
        row["error"] = f"{type(exc).__name__}: {exc}"[:2000]
        logger.info("scenario %s failed: %s\n%s", sc.id, row["error"], traceback.format_exc())
    row["wall_time_s"] = time.perf_counter() - start
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    row["finished_at"] = time.time()
    return row, trajectory


def run_batch(scenarios: list[Scenario], keep_trajectories: bool = False
              ) -> list[tuple[dict[str, Any], dict[str, np.ndarray] | None]]:
    """:func:`run_scenario` for each of ``scenarios``, in this process (a Dask task).

    The controllers' own warnings (a solver that did not converge at one step) are muted
    while the batch runs: the table counts them (``failed_steps``), a terminal full of them
    from every worker would hide the progress bar."""
    quiet = logging.getLogger("mpc")
    level = quiet.level
    quiet.setLevel(max(level, logging.ERROR))
    try:
        return [run_scenario(sc, keep_trajectories) for sc in scenarios]
    finally:
        quiet.setLevel(level)
