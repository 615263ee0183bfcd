r"""The time budget of one RTI step: its deadline and the QP iterations that fit before it.

An RTI step (:meth:`mpc.rti.controller.RTIController.make_step`) may take at most its
budget b (s; default the sampling period Δt). proxqp has iteration limits, not a clock, so
each solve of the step is capped at the iterations that fit in what is left of the budget,

.. math::  n = (t_\text{deadline} − t) / \hat t_\text{it},\qquad
           \hat t_\text{it} = \frac{\sum_j \gamma^{m-j} T_j}{\sum_j \gamma^{m-j} n_j},

with T_j and n_j the CPU time and the iterations of the controller's past solves of the
same kind (the hard QP, or the larger soft-constrained one; decay γ per solve; before any, a
pessimistic prior), handed to :meth:`mpc.rti.qp.RTIQP.budget`.
The controller checks :meth:`StepBudget.spent` between the phases of the step (recovery,
prediction, SQP iterations) and skips what no longer fits.

The budget counts this process's CPU time (``time.process_time``), not the wall clock: on a
shared machine the other processes' share of the cores would otherwise cut every step short
and the loop would run on fallbacks; on a core of its own the two are the same. The wall
time of each step is recorded beside it (slow steps are counted and warned about).
"""

from __future__ import annotations

import math
import time
from typing import Any

from mpc.exceptions import ProblemError

__all__ = ["ITERATION_TIME_DECAY", "PRIOR_ITERATION_TIME_S", "StepBudget", "time_budget"]

#: The time of one proxqp iteration (s) assumed before the controller has measured its own:
#: long, so that the first budgeted solves get fewer iterations than the budget would allow, not more.
PRIOR_ITERATION_TIME_S = 1e-3
#: γ, the weight of the past in the measured time per iteration (decay per solve).
ITERATION_TIME_DECAY = 0.9


def time_budget(value: Any, default: float, name: str) -> float:
    """A time budget (s): ``default`` for None, else a positive number (inf: none)."""
    if value is None:
        return float(default)
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ProblemError(f"{name} must be a time in seconds (> 0, or inf for none), got {value!r}") from None
    if not value > 0:  # NaN too
        raise ProblemError(f"{name} must be a time in seconds (> 0, or inf for none), got {value!r}")
    return value


class StepBudget:
    """The clock of the current step and the measured time per QP iteration.

    Attributes:
        deadline: process_time at which the current step's budget ends, None outside a
            step (or with an infinite budget).
        over: whether something was cut or skipped in the current step for lack of time.
    """

    def __init__(self) -> None:
        self.deadline: float | None = None
        self.over = False
        self._sums: dict[str, list[float]] = {}  # per kind of solve: [decayed time (s), decayed iterations]

    def start(self, budget: float, start: float | None = None) -> None:
        """A step of ``budget`` s of CPU time begins (at process_time ``start``, default now)."""
        start = time.process_time() if start is None else start
        self.deadline = None if math.isinf(budget) else start + budget
        self.over = False

    def stop(self) -> None:
        """The step ended: no deadline until the next :meth:`start`."""
        self.deadline = None

    def spent(self) -> bool:
        """Whether the current step's budget is spent."""
        return self.deadline is not None and time.process_time() >= self.deadline

    def iteration_time_s(self, kind: str = "hard") -> float:
        """t̂_it, the measured time of one QP iteration of a kind of solve (s)."""
        spent, iterations = self._sums.get(kind, (PRIOR_ITERATION_TIME_S, 1.0))
        return spent / iterations

    def iterations_left(self, kind: str = "hard") -> float | None:
        """The QP iterations of a kind of solve that fit in what is left of the step (None:
        no deadline)."""
        if self.deadline is None:
            return None
        return max(self.deadline - time.process_time(), 0.0) / self.iteration_time_s(kind)

    def solve(self, qp: Any, solve: Any, kind: str = "hard") -> bool:
        """``solve()`` (a solve of ``qp``, an :class:`~mpc.rti.qp.RTIQP`, of a ``kind``: 'hard'
        or 'soft') capped at :meth:`iterations_left`, its time and iterations folded into
        t̂_it; its result."""
        qp.budget(self.iterations_left(kind))
        start = time.process_time()
        ok = solve()
        if qp.iterations > 0:
            sums = self._sums.setdefault(kind, [PRIOR_ITERATION_TIME_S, 1.0])
            sums[0] = ITERATION_TIME_DECAY * sums[0] + (time.process_time() - start)
            sums[1] = ITERATION_TIME_DECAY * sums[1] + qp.iterations
        return ok
