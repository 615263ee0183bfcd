r"""Operation counts of CasADi SX graphs, and the seed's cost table to compare them with.

A graph's operations are counted by walking its instructions (``f.instruction_id(k)``,
a ``casadi.OP_*`` code each). Operation classes: multiplications are ``OP_MUL``,
``OP_SQ`` (x²) and ``OP_TWICE`` (2x); additions are ``OP_ADD`` and ``OP_SUB``; every
other operation (sin, cos, negation, division, ...) is listed by name under ``others``.
Inputs, outputs, constants and parameters are not operations.

The seed's cost per trajectory point of n joints (multiplications M(n), additions A(n)):

.. math::
    \text{Lagrange:}\quad M = \tfrac{128}{3}n^4 + \tfrac{512}{3}n^3 + \tfrac{739}{3}n^2 + \tfrac{160}{3}n,
    \quad A = \tfrac{98}{3}n^4 + \tfrac{781}{6}n^3 + \tfrac{559}{3}n^2 + \tfrac{245}{6}n \\
    \text{d'Alembert:}\quad M = \tfrac{13}{6}n^3 + \tfrac{105}{2}n^2 + \tfrac{268}{3}n + 69,
    \quad A = \tfrac43 n^3 + 44n^2 + \tfrac{146}{3}n + 45 \\
    \text{Newton-Euler:}\quad M = 132n, \quad A = 111n - 4
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import casadi as ca

from ..exceptions import ParameterError

__all__ = ["SEED_FORMULAS", "SEED_FORMULA_TEXT", "OperationCount", "count_operations", "seed_counts", "with_cse"]

_OP_NAMES: dict[int, str] = {
    getattr(ca, name): name[3:].lower() for name in dir(ca) if name.startswith("OP_")
}
_NOT_OPERATIONS = {ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_CONST, ca.OP_PARAMETER}
_MULTIPLICATIONS = {ca.OP_MUL, ca.OP_SQ, ca.OP_TWICE}
_ADDITIONS = {ca.OP_ADD, ca.OP_SUB}


@dataclass(frozen=True)
class OperationCount:
    """Operations of one CasADi SX graph.

    Attributes:
        multiplications: OP_MUL + OP_SQ + OP_TWICE instructions.
        additions: OP_ADD + OP_SUB instructions.
        others: every other operation by CasADi name (``sin``, ``cos``, ``neg``, ...).
    """

    multiplications: int
    additions: int
    others: dict[str, int] = field(default_factory=dict)

    @property
    def total(self) -> int:
        """All operations (inputs, outputs and constants excluded)."""
        return self.multiplications + self.additions + sum(self.others.values())

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form, ``total`` included."""
        return {
            "multiplications": self.multiplications,
            "additions": self.additions,
            "others": dict(self.others),
            "total": self.total,
        }


def count_operations(f: ca.Function) -> OperationCount:
    """Count the operations of a CasADi Function by walking its instructions.

    ``f`` must be an SXFunction (an MXFunction is expanded to SX first). Every
    instruction k is classified by ``f.instruction_id(k)`` (``casadi.OP_*``).

    Raises:
        ParameterError: ``f`` is not a CasADi Function or cannot be expanded to SX.
    """
    if not isinstance(f, ca.Function):
        raise ParameterError(f"count_operations needs a casadi.Function, got {type(f).__name__}")
    if not f.is_a("SXFunction"):
        try:
            f = f.expand()
        except RuntimeError as exc:
            raise ParameterError(f"cannot expand '{f.name()}' to an SX graph: {exc}") from None
    counts = Counter(f.instruction_id(k) for k in range(f.n_instructions()))
    others = {
        _OP_NAMES.get(op, str(op)): c
        for op, c in sorted(counts.items())
        if op not in _NOT_OPERATIONS | _MULTIPLICATIONS | _ADDITIONS
    }
    return OperationCount(
        multiplications=sum(counts[op] for op in _MULTIPLICATIONS),
        additions=sum(counts[op] for op in _ADDITIONS),
        others=others,
    )


def with_cse(f: ca.Function) -> ca.Function:
    """The same Function with common subexpressions merged (``ca.cse``): each distinct
    operation once, which is what a code generator evaluates."""
    args = f.sx_in()
    outs = f.call(args)
    return ca.Function(f.name(), args, [ca.cse(o) for o in outs], f.name_in(), f.name_out())


def _poly(*coefficients: float) -> Callable[[float], float]:
    """Polynomial c0 n^k + c1 n^(k-1) + ... + ck (Horner)."""

    def p(n: float) -> float:
        value = 0.0
        for c in coefficients:
            value = value * n + c
        return value

    return p


#: The seed's cost per trajectory point: family -> (multiplications(n), additions(n)).
SEED_FORMULAS: dict[str, tuple[Callable[[float], float], Callable[[float], float]]] = {
    "lagrange": (
        _poly(128 / 3, 512 / 3, 739 / 3, 160 / 3, 0.0),
        _poly(98 / 3, 781 / 6, 559 / 3, 245 / 6, 0.0),
    ),
    "dalembert": (_poly(13 / 6, 105 / 2, 268 / 3, 69.0), _poly(4 / 3, 44.0, 146 / 3, 45.0)),
    "newton_euler": (_poly(132.0, 0.0), _poly(111.0, -4.0)),
}

#: Printable form of :data:`SEED_FORMULAS`.
SEED_FORMULA_TEXT: dict[str, tuple[str, str]] = {
    "lagrange": ("128/3 n⁴ + 512/3 n³ + 739/3 n² + 160/3 n", "98/3 n⁴ + 781/6 n³ + 559/3 n² + 245/6 n"),
    "dalembert": ("13/6 n³ + 105/2 n² + 268/3 n + 69", "4/3 n³ + 44 n² + 146/3 n + 45"),
    "newton_euler": ("132 n", "111 n − 4"),
}


def seed_counts(family: str, n: int) -> tuple[float, float]:
    """The seed's (multiplications, additions) for ``family`` and n joints."""
    try:
        mul, add = SEED_FORMULAS[family]
    except KeyError:
        raise ParameterError(f"unknown family '{family}': choose one of {sorted(SEED_FORMULAS)}") from None
    return mul(n), add(n)
