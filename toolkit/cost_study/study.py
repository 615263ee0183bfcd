r"""The cost study: count, check and time every formulation on random chains of 1 … n joints.

For each chain and formulation the graph τ(q, q̇, q̈) is built, its common
subexpressions merged (``ca.cse``), its operations counted before and after, its torque
checked against numeric RNEA, and optionally timed. The growth of each count is the slope
p of the log-log least-squares line through the larger chains, count ∝ n^p, compared
with the same fit of the seed's polynomials.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence

import numpy as np

from ..exceptions import ParameterError
from .chains import random_chain
from .counting import SEED_FORMULAS, count_operations, seed_counts, with_cse
from .formulations import FORMULATIONS
from .result import CostRow, CostStudyResult
from .timing import max_error, time_casadi, time_numeric

logger = logging.getLogger(__name__)

__all__ = ["fit_exponent", "run_cost_study"]


def fit_exponent(ns: Sequence[float], values: Sequence[float]) -> float:
    """Slope p of the least-squares line log(value) = p log(n) + c.

    Raises:
        ParameterError: fewer than two pairs, unequal lengths, or a value or n ≤ 0.
    """
    ns_arr = np.asarray(ns, dtype=np.float64)
    vals = np.asarray(values, dtype=np.float64)
    if ns_arr.size < 2 or ns_arr.shape != vals.shape:
        raise ParameterError("fit_exponent needs at least two (n, value) pairs of equal length")
    if np.any(ns_arr <= 0) or np.any(vals <= 0):
        raise ParameterError("fit_exponent needs positive n and values")
    slope, _ = np.polyfit(np.log(ns_arr), np.log(vals), 1)
    return float(slope)


def _check_arguments(max_n: int, min_n: int, formulations: Sequence[str] | None) -> list[str]:
    """The formulations to run, after checking the chain sizes."""
    if isinstance(max_n, bool) or not isinstance(max_n, (int, np.integer)) or not 1 <= max_n <= 16:
        raise ParameterError(f"max_n must be an integer in [1, 16], got {max_n!r}")
    if not isinstance(min_n, (int, np.integer)) or not 1 <= min_n <= max_n:
        raise ParameterError(f"min_n must be an integer in [1, max_n={max_n}], got {min_n!r}")
    names = list(FORMULATIONS) if formulations is None else list(formulations)
    unknown = [f for f in names if f not in FORMULATIONS]
    if unknown or not names:
        raise ParameterError(f"unknown formulation(s) {unknown}: choose from {sorted(FORMULATIONS)}")
    return names


def _fit_ns(min_n: int, max_n: int, fit_min_n: int | None) -> list[int]:
    """The chain sizes of the fits: from ``fit_min_n`` (default ⌈max_n/2⌉), at least the last two."""
    lo = fit_min_n if fit_min_n is not None else max(min_n, math.ceil(max_n / 2))
    fit_ns = [n for n in range(min_n, max_n + 1) if n >= lo]
    if len(fit_ns) < 2:
        fit_ns = list(range(max(min_n, max_n - 1), max_n + 1))
    return fit_ns if len(fit_ns) >= 2 else []


def _exponents(rows: list[CostRow], names: list[str], fit_ns: list[int]) -> dict[str, dict[str, float]]:
    """formulation -> fitted exponents of its multiplications and additions."""
    exponents: dict[str, dict[str, float]] = {}
    for name in names if fit_ns else []:
        sel = [r for r in rows if r.formulation == name and r.n in fit_ns]
        exponents[name] = {
            "multiplications": fit_exponent([r.n for r in sel], [r.counts.multiplications for r in sel]),
            "additions": fit_exponent([r.n for r in sel], [r.counts.additions for r in sel]),
        }
    return exponents


def _seed_exponents(fit_ns: list[int]) -> dict[str, dict[str, float]]:
    """family -> the same fit of the seed's polynomials."""
    if not fit_ns:
        return {}
    return {
        fam: {
            "multiplications": fit_exponent(fit_ns, [mul(n) for n in fit_ns]),
            "additions": fit_exponent(fit_ns, [add(n) for n in fit_ns]),
        }
        for fam, (mul, add) in SEED_FORMULAS.items()
    }


def _marginal(rows: list[CostRow], names: list[str], min_n: int, max_n: int) -> dict[str, dict[str, int]]:
    """formulation -> count(max_n) − count(max_n − 1), the cost of the last joint."""
    marginal: dict[str, dict[str, int]] = {}
    if max_n > min_n:
        for name in names:
            last = next(r for r in rows if r.formulation == name and r.n == max_n)
            prev = next(r for r in rows if r.formulation == name and r.n == max_n - 1)
            marginal[name] = {
                "multiplications": last.counts.multiplications - prev.counts.multiplications,
                "additions": last.counts.additions - prev.counts.additions,
            }
    return marginal


def run_cost_study(
    max_n: int = 12,
    seed: int = 0,
    *,
    formulations: Sequence[str] | None = None,
    min_n: int = 1,
    timing: bool = True,
    timing_points: int | None = None,
    fit_min_n: int | None = None,
    compiled: bool = False,
) -> CostStudyResult:
    """Count, check and time every formulation for chains of n = min_n … max_n joints.

    Args:
        max_n: largest chain (1 ≤ max_n ≤ 16; the Uicker-Kahn build grows as n⁴).
        seed: seed of the chains' random parameters (the chains are nested: chain n is
            the first n links of chain n + 1) and of the random test states.
        formulations: keys of :data:`~.formulations.FORMULATIONS` (default all).
        min_n: smallest chain.
        timing: also time the CasADi functions and numeric Pinocchio.
        timing_points: points per ``map`` evaluation (default: about 2·10⁶ instructions).
        fit_min_n: smallest n in the exponent fits (default: the upper half, ⌈max_n/2⌉).
        compiled: also time the functions JIT-compiled to C (needs gcc; graphs above
            :data:`~.timing.MAX_JIT_INSTRUCTIONS` are not compiled and get None).

    Raises:
        ParameterError: a chain size or formulation name out of range.
    """
    names = _check_arguments(max_n, min_n, formulations)
    rng = np.random.default_rng(seed)
    rows: list[CostRow] = []
    for n in range(min_n, max_n + 1):
        model = random_chain(n, seed)
        for name in names:
            builder, family = FORMULATIONS[name]
            start = time.perf_counter()
            f_raw = builder(model)
            f = with_cse(f_raw)
            build = time.perf_counter() - start
            seed_mul, seed_add = seed_counts(family, n)
            row = CostRow(
                n=n,
                formulation=name,
                family=family,
                counts=count_operations(f),
                raw=count_operations(f_raw),
                seed_multiplications=seed_mul,
                seed_additions=seed_add,
                build_time_s=build,
                max_abs_error=max_error(f, model, rng),
            )
            if timing:
                row.casadi_time_s, row.compiled_time_s, row.compile_time_s = time_casadi(
                    f, n, rng, timing_points, compiled)
                row.numeric_time_s = time_numeric(model, name, rng)
            logger.info("n=%d %s: %d mul, %d add (built in %.2f s)", n, name,
                        row.counts.multiplications, row.counts.additions, build)
            rows.append(row)
    fit_ns = _fit_ns(min_n, max_n, fit_min_n)
    return CostStudyResult(rows=rows, exponents=_exponents(rows, names, fit_ns),
                           seed_exponents=_seed_exponents(fit_ns), marginal=_marginal(rows, names, min_n, max_n),
                           fit_ns=fit_ns, max_n=int(max_n), seed=int(seed))
