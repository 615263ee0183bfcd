r"""One closed loop and one open-loop replay, for any plant and any controller.

:func:`run_loop` is the block diagram of :mod:`toolkit.protocols` (a controller's
``make_step(y) -> u`` on a plant's ``make_step(u) -> y``), recording the true states,
the measurements, the inputs and the controllers' step times. Computed-torque tracking
(:func:`toolkit.simulation.simulate_closed_loop`, :func:`toolkit.pgk6.control.simulate_tracking`)
and MPC (``mpc.control.closed_loop.run_closed_loop``) are thin layers over it that add their own
metrics. :func:`replay` applies piecewise-constant inputs to any plant.

The closed loop runs with the BLAS/OpenMP libraries limited to one thread
(:class:`toolkit.threads.blas_threads`; ``$PINMPC_BLAS_THREADS`` or the ``blas_threads``
argument change or lift the limit): their threads slow the loops' small dense algebra.

Units: SI (s; the plant's state and input units).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from .exceptions import ParameterError
from .protocols import ControllerProtocol, GuardProtocol, PlantProtocol
from .threads import DEFAULT
from .threads import blas_threads as limit_threads
from .validation import as_int, as_per_component, as_positive, as_rows

__all__ = ["LoopTrace", "replay", "run_loop"]


@dataclass
class LoopTrace:
    """What a closed loop went through.

    Attributes:
        t: sampling instants k dt (s), (K+1,).
        x: true plant states at those instants, (K+1, nx).
        y: measurements the controller saw, (K+1, ny).
        u: inputs, (K, nu), or (K+1, nu) when the controller also ran at the last instant
            (each held over the following period).
        step_time_s: wall time of each ``controller.make_step`` (s), (len(u),).
        stopped_at_step: the step k after which a guard stopped the loop (the inputs from
            k + 1 on are its brake's), or None.
        stop_reason: why it stopped ('' if it did not).
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    u: np.ndarray
    step_time_s: np.ndarray
    stopped_at_step: int | None = None
    stop_reason: str = ""


def _label(controller: Any) -> str:
    return str(getattr(controller, "name", type(controller).__name__))


def run_loop(controller: ControllerProtocol, plant: PlantProtocol, x0: Any, steps: int, *,
             final_input: bool = False, progress: bool = False, blas_threads: int | None = DEFAULT,
             guard: GuardProtocol | None = None) -> LoopTrace:
    """Run ``controller`` on ``plant`` from the true state ``x0`` for ``steps`` periods.

    The controller is reset, then called at t_k = k dt for k = 0 … K−1 (and at t_K too with
    ``final_input``, so that a tracking result has an input at every sample); its input is
    held over [t_k, t_k+1) by ``plant.make_step``.

    ``guard`` (:class:`~toolkit.protocols.GuardProtocol`, e.g. :class:`toolkit.guard.DivergenceGuard`):
    asked after every step whether to stop; if it does, its safe input replaces the
    controller for its ``settle_steps`` periods and the loop ends there (the trace records
    the step and the reason; ``final_input`` is then not applied).

    ``blas_threads``: thread limit of the BLAS/OpenMP libraries while the loop runs
    (reset, steps, plant), the previous counts restored after; None leaves them alone;
    default ``$PINMPC_BLAS_THREADS``, else 1 (:mod:`toolkit.threads`).

    Raises:
        ParameterError: ``steps`` negative, the controller's and the plant's sampling
            periods differ, or the plant's state stops being finite (or the plant refuses
            the state, e.g. a parallel robot leaving its workspace).
    """
    steps = as_int(steps, "steps", minimum=0)
    dt = as_positive(getattr(plant, "dt", None), "plant.dt (s)")
    controller_dt = as_positive(getattr(controller, "dt", None), "controller.dt (s)")
    if abs(controller_dt - dt) > 1e-9 * dt:
        raise ParameterError(f"controller.dt = {controller_dt:.6g} s differs from the plant's dt = {dt:.6g} s: "
                             "the controller's clock would drift from the plant's time")
    with limit_threads(blas_threads):
        return _run(controller, plant, x0, steps, dt, final_input, progress, guard)


def _run(controller: ControllerProtocol, plant: PlantProtocol, x0: Any, steps: int, dt: float, final_input: bool,
         progress: bool, guard: GuardProtocol | None) -> LoopTrace:
    """The loop of :func:`run_loop`, arguments checked."""
    controller.reset()
    if guard is not None:
        guard.reset()
    y = np.asarray(plant.reset(x0), dtype=np.float64)
    xs, ys, us, times = [np.array(plant.x, dtype=np.float64)], [y], [], []
    bar: Any = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=steps, desc="closed loop", unit="step", leave=False)
    try:
        stopped, reason = _steps(controller, plant, guard, steps, dt, (xs, ys, us, times), bar)
    finally:
        if bar is not None:
            bar.close()
    if final_input and stopped is None:
        start = time.perf_counter()
        us.append(np.asarray(controller.make_step(ys[-1]), dtype=np.float64))
        times.append(time.perf_counter() - start)
    nu = us[0].size if us else 0
    return LoopTrace(t=dt * np.arange(len(xs)), x=np.array(xs), y=np.array(ys),
                     u=np.array(us).reshape(len(us), nu), step_time_s=np.array(times), stopped_at_step=stopped,
                     stop_reason=reason)


def _steps(controller: ControllerProtocol, plant: PlantProtocol, guard: GuardProtocol | None, steps: int, dt: float,
           lists: tuple[list, list, list, list], bar: Any) -> tuple[int | None, str]:
    """The steps of :func:`run_loop`, appended to ``lists`` (x, y, u, step times): (the step
    after which the guard stopped the loop, or None; its reason)."""
    xs, ys, us, times = lists
    stopped: int | None = None
    reason = ""
    y = ys[-1]
    k, end = 0, steps
    while k < end:
        start = time.perf_counter()
        u = np.asarray(controller.make_step(y) if stopped is None else guard.safe_input(y), dtype=np.float64)
        times.append(time.perf_counter() - start)
        us.append(u)
        try:
            y = np.asarray(plant.make_step(u), dtype=np.float64)
        except ParameterError as exc:  # e.g. the 6-PGK's plants outside the workspace
            raise ParameterError(f"the closed loop of '{_label(controller)}' left the workspace or diverged at "
                                 f"t = {(k + 1) * dt:.4g} s ({exc})") from None
        x = np.array(plant.x, dtype=np.float64)
        if not np.all(np.isfinite(x)):
            raise ParameterError(f"the closed loop of '{_label(controller)}' diverged at t = {(k + 1) * dt:.4g} s")
        xs.append(x)
        ys.append(y)
        if guard is not None and stopped is None:
            reason = guard.check(k, (k + 1) * dt, y) or ""
            if reason:  # the brake's periods follow, then the loop ends
                stopped, end = k, k + 1 + guard.settle_steps
        if bar is not None:
            bar.update()
        k += 1
    return stopped, reason


def replay(plant: PlantProtocol, x0: Any, u: Any, dt: float | np.ndarray | None = None) -> np.ndarray:
    """True states (N+1, nx) reached by holding each input u_k (N, nu) for dt_k seconds
    from ``x0`` (open loop).

    Args:
        dt: hold times (s), scalar or (N,); default the plant's ``dt``. The plant's ``dt`` is
            set to each in turn and left at the last one.
    """
    u = as_rows(u, None, "u")
    N = u.shape[0]
    dts = as_per_component(plant.dt if dt is None else dt, N, "dt (s)", error=ParameterError)
    if np.any(dts <= 0):
        raise ParameterError(f"dt must be positive hold times (s), got {dt!r}")
    plant.reset(x0)
    xs = [np.array(plant.x, dtype=np.float64)]
    for k in range(N):
        plant.dt = float(dts[k])
        plant.make_step(u[k])
        xs.append(np.array(plant.x, dtype=np.float64))
    return np.array(xs)
