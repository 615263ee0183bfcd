"""Time and check one formulation: CasADi's SX virtual machine, JIT-compiled C, numeric Pinocchio.

Times are the best of three runs, per trajectory point (s). The CasADi functions are
timed through ``map`` over many points, so the per-call overhead is spread out; the
numeric Pinocchio times include Python's call overhead.
"""

from __future__ import annotations

import math
import tempfile
import time
from collections.abc import Callable
from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin

from ..symbolic import jit_compiled
from .formulations import dalembert_torque

__all__ = ["JIT_FLAGS", "MAX_JIT_INSTRUCTIONS", "max_error", "time_casadi", "time_numeric"]

#: gcc flags of the mapped function JIT-compiled by :func:`toolkit.symbolic.jit_compiled`.
JIT_FLAGS = ("-O1",)
#: Larger graphs take gcc minutes (Lagrange at n = 12 is 170k instructions): not compiled.
MAX_JIT_INSTRUCTIONS = 20_000


def _best_time(fn: Callable[[], Any], repeat: int, number: int) -> float:
    """Best over ``repeat`` runs of the mean time (s) of ``number`` calls of ``fn``."""
    best = math.inf
    for _ in range(repeat):
        start = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - start) / number)
    return best


def time_casadi(f: ca.Function, n: int, rng: np.random.Generator, points: int | None,
                compiled: bool = False) -> tuple[float, float | None, float | None]:
    """Seconds per point of ``f(q, v, a)`` through ``map``: on the SX virtual machine, and JIT-compiled.

    Args:
        f: the formulation, three inputs of size n.
        n: number of joints.
        rng: draws the evaluation points, U(−1, 1).
        points: points per ``map`` (None: about 2·10⁶ instructions, clipped to [20, 2000]).
        compiled: also JIT-compile the map (not when ``f`` has more than
            :data:`MAX_JIT_INSTRUCTIONS` instructions).

    Returns:
        (vm_time, compiled_time or None, compile_time or None), the last in seconds total.

    Raises:
        RuntimeError: the compiled map's output disagrees with the virtual machine's.
    """
    if points is None:
        points = int(np.clip(2e6 / max(f.n_instructions(), 1), 20, 2000))
    fm = f.map(points)
    args = [rng.uniform(-1.0, 1.0, (n, points)) for _ in range(3)]
    reference = np.asarray(fm(*args))  # also the warm-up
    vm = _best_time(lambda: fm(*args), repeat=3, number=1) / points
    if not compiled or f.n_instructions() > MAX_JIT_INSTRUCTIONS:
        return vm, None, None
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="pinmpc_jit_") as tmp:
        fj = jit_compiled(fm, tmp, JIT_FLAGS)
        out = np.asarray(fj(*args))
    compile_s = time.perf_counter() - start
    if not np.allclose(out, reference, rtol=1e-9, atol=1e-9):
        raise RuntimeError(f"JIT-compiled {f.name()} disagrees with the virtual machine")
    return vm, _best_time(lambda: fj(*args), repeat=3, number=1) / points, compile_s


def time_numeric(model: pin.Model, formulation: str, rng: np.random.Generator) -> float | None:
    """Seconds per point of numeric Pinocchio for ``formulation``, or None where Pinocchio
    has no such algorithm (the Lagrange forms)."""
    data = model.createData()
    q, v, a = (rng.uniform(-1.0, 1.0, model.nv) for _ in range(3))
    if formulation == "newton_euler":
        return _best_time(lambda: pin.rnea(model, data, q, v, a), repeat=3, number=500)
    if formulation == "dalembert":

        def matrix_form() -> np.ndarray:
            M = pin.crba(model, data, q)  # the Python binding returns the full symmetric M
            C = pin.computeCoriolisMatrix(model, data, q, v)
            return dalembert_torque(M, C, pin.computeGeneralizedGravity(model, data, q), v, a)

        return _best_time(matrix_form, repeat=3, number=200)
    return None


def max_error(f: ca.Function, model: pin.Model, rng: np.random.Generator, samples: int = 3) -> float:
    """Largest |τ_f − τ_RNEA| (N m) over ``samples`` random states, q, q̇, q̈ ~ U(−π, π)."""
    data = model.createData()
    worst = 0.0
    for _ in range(samples):
        q, v, a = (rng.uniform(-np.pi, np.pi, model.nv) for _ in range(3))
        tau = np.asarray(f(q, v, a), dtype=np.float64).reshape(-1)
        worst = max(worst, float(np.max(np.abs(tau - pin.rnea(model, data, q, v, a)))))
    return worst
