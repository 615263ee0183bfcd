"""The cost study's result: one row per formulation and n, and the fitted growth."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from ..exceptions import ParameterError
from .counting import SEED_FORMULA_TEXT, OperationCount

__all__ = ["CostRow", "CostStudyResult"]


@dataclass
class CostRow:
    """One formulation at one n.

    Attributes:
        n: number of joints.
        formulation: key of :data:`~.formulations.FORMULATIONS`.
        family: the seed's family it is compared with.
        counts: operations after ``ca.cse`` (the figures compared with the seed).
        raw: operations of the graph as built.
        seed_multiplications, seed_additions: the seed's formulas at n.
        build_time_s: time to build the graph and merge subexpressions (s).
        casadi_time_s: CasADi SX virtual machine time per trajectory point (s), from a
            ``map`` over many points, or None when not timed.
        compiled_time_s: the same ``map`` JIT-compiled to C (gcc -O1) per point (s), or None
            when not asked for or the graph is too large (:data:`~.timing.MAX_JIT_INSTRUCTIONS`).
        compile_time_s: the one-off JIT compilation of that map (s).
        numeric_time_s: numeric Pinocchio time per point (s), None where Pinocchio has no
            such algorithm (the Lagrange forms) or when not timed.
        max_abs_error: largest |τ − τ_RNEA| (N m) on random states (numeric Pinocchio).
    """

    n: int
    formulation: str
    family: str
    counts: OperationCount
    raw: OperationCount
    seed_multiplications: float
    seed_additions: float
    build_time_s: float
    casadi_time_s: float | None = None
    compiled_time_s: float | None = None
    compile_time_s: float | None = None
    numeric_time_s: float | None = None
    max_abs_error: float = float("nan")

    @property
    def ratio_multiplications(self) -> float:
        """Our multiplications / the seed's."""
        return self.counts.multiplications / self.seed_multiplications

    @property
    def ratio_additions(self) -> float:
        """Our additions / the seed's."""
        return self.counts.additions / self.seed_additions

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form, with both counts and the ratios to the seed."""
        d = asdict(self)
        d["counts"] = self.counts.to_dict()
        d["raw"] = self.raw.to_dict()
        d["ratio_multiplications"] = self.ratio_multiplications
        d["ratio_additions"] = self.ratio_additions
        return d


@dataclass
class CostStudyResult:
    """Operation counts, timings and fitted growth exponents of every formulation.

    Attributes:
        rows: one :class:`CostRow` per (n, formulation).
        exponents: formulation -> {"multiplications": p, "additions": p}, the slope of the
            log-log least-squares line through the largest n (``fit_ns``).
        seed_exponents: family -> the same fit of the seed's polynomials on ``fit_ns``.
        marginal: formulation -> {"multiplications": Δ, "additions": Δ}, the cost of the
            last joint added, count(max_n) − count(max_n − 1) (compare 132 and 111 for
            Newton-Euler: a linear count a n + b has a log-log slope above 1 when b < 0).
        fit_ns: the n used for the fits.
        max_n, seed: the study's parameters.
    """

    rows: list[CostRow]
    exponents: dict[str, dict[str, float]]
    seed_exponents: dict[str, dict[str, float]]
    marginal: dict[str, dict[str, int]]
    fit_ns: list[int]
    max_n: int
    seed: int

    @property
    def formulations(self) -> list[str]:
        """The formulations studied, in the order they were run."""
        return list(dict.fromkeys(r.formulation for r in self.rows))

    def row(self, formulation: str, n: int) -> CostRow:
        """The row of ``formulation`` at ``n`` joints.

        Raises:
            ParameterError: there is no such row.
        """
        for r in self.rows:
            if r.formulation == formulation and r.n == n:
                return r
        raise ParameterError(f"no row for formulation '{formulation}' at n = {n}")

    def table(self) -> list[dict[str, Any]]:
        """Flat rows (one per n and formulation) for printing or a DataFrame."""
        return [
            {
                "n": r.n,
                "formulation": r.formulation,
                "mul": r.counts.multiplications,
                "add": r.counts.additions,
                "other": sum(r.counts.others.values()),
                "seed_mul": round(r.seed_multiplications, 1),
                "seed_add": round(r.seed_additions, 1),
                "mul/seed": r.ratio_multiplications,
                "add/seed": r.ratio_additions,
                "casadi_us": None if r.casadi_time_s is None else 1e6 * r.casadi_time_s,
                "compiled_us": None if r.compiled_time_s is None else 1e6 * r.compiled_time_s,
                "pinocchio_us": None if r.numeric_time_s is None else 1e6 * r.numeric_time_s,
                "max_err": r.max_abs_error,
            }
            for r in self.rows
        ]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form: parameters, fits, the seed's formulas as text, every row."""
        return {
            "max_n": self.max_n,
            "seed": self.seed,
            "fit_ns": list(self.fit_ns),
            "exponents": self.exponents,
            "seed_exponents": self.seed_exponents,
            "marginal": self.marginal,
            "seed_formulas": {k: {"multiplications": m, "additions": a} for k, (m, a) in SEED_FORMULA_TEXT.items()},
            "rows": [r.to_dict() for r in self.rows],
        }
