"""The NLP solvers' iteration and wall-time limits.

IPOPT and CasADi's SQP method call CasADi's iteration callback at every iteration:
:class:`Deadline` asks them to stop once a deadline has passed. FATROP calls no callback
and has no time option (nor ``acceptable_tol``), so its time limit is an iteration budget
(:class:`FatropBudget`): the time left over its time per iteration (the least of its last
solves': a solve slowed by a busy machine does not cut the next ones short; estimated before
the first from one evaluation of the NLP's functions), rounded down to a power of √2 so that
few solvers are built for the budgets.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from typing import Any

import casadi as ca
import numpy as np

from mpc.exceptions import ProblemError
from toolkit.validation import as_positive

__all__ = ["DEFAULT_MAX_ITER", "DEFAULT_MAX_WALL_TIME", "FATROP_EVALUATIONS_PER_ITERATION", "FATROP_TIMED_SOLVES",
           "TIME_LIMIT_STATUS",
           "Deadline", "FatropBudget", "as_wall_time", "iteration_budget"]

logger = logging.getLogger(__name__)

#: Default iteration limit of a solve.
DEFAULT_MAX_ITER = 1000
#: Default wall-time limit of a solve (s): a solve that fails does so within a minute.
DEFAULT_MAX_WALL_TIME = 60.0
#: The status of a solve stopped at its wall-time limit by :class:`Deadline` (IPOPT's name).
TIME_LIMIT_STATUS = "Maximum_WallTime_Exceeded"
#: FATROP's time per iteration, estimated before its first solve, is this many times one
#: evaluation of the NLP's functions (the line search evaluates f and g again, Riccati on top).
FATROP_EVALUATIONS_PER_ITERATION = 1.5
#: FATROP's time per iteration is the least of its last this many solves'.
FATROP_TIMED_SOLVES = 8


def as_wall_time(value: Any) -> float | None:
    """A wall-time limit: a positive number of seconds, or None (no limit)."""
    return None if value is None else as_positive(value, "max_wall_time", error=ProblemError)


class Deadline(ca.Callback):
    """CasADi's iteration callback (the ``iteration_callback`` option of ``nlpsol``) for
    IPOPT and the SQP method: asks the solver to stop once :attr:`deadline` (s, on the clock
    given to :meth:`arm`) has passed, and remembers that it did (:attr:`stopped`).
    The solver then reports 'User_Requested_Stop', as for Ctrl-C."""

    def __init__(self, nlp: dict[str, Any]):
        ca.Callback.__init__(self)
        x, g, p = nlp["x"].sparsity(), nlp["g"].sparsity(), nlp["p"].sparsity()
        self._sparsity = {"x": x, "f": ca.Sparsity.dense(1, 1), "g": g, "lam_x": x, "lam_g": g, "lam_p": p}
        self.deadline: float | None = None
        self.clock = time.perf_counter
        self.stopped = False
        self.construct("deadline", {})

    def arm(self, deadline: float | None, clock: Any = time.perf_counter) -> None:
        """Stop the next solve at ``deadline`` on ``clock`` (None: never)."""
        self.deadline, self.clock, self.stopped = deadline, clock, False

    def get_n_in(self) -> int:
        return ca.nlpsol_n_out()

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return ca.nlpsol_out(i)

    def get_name_out(self, i: int) -> str:
        return "ret"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return self._sparsity[ca.nlpsol_out(i)]

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(1, 1)

    def eval(self, arg: Any) -> list[int]:
        if self.deadline is not None and self.clock() >= self.deadline:
            self.stopped = True
            return [1]
        return [0]


def iteration_budget(n: int) -> int:
    """n >= 0 rounded down to a power of √2, as an integer (at least 1)."""
    if n <= 1:
        return 1
    return max(1, min(n, int(2 ** (math.floor(2 * math.log2(n)) / 2))))


class FatropBudget:
    """FATROP's time per iteration (s), and the iteration limit that fits a time left."""

    def __init__(self) -> None:
        #: measured (the least of the last :data:`FATROP_TIMED_SOLVES` solves') or estimated; None before either
        self.iteration_time_s: float | None = None
        self._measured: deque[float] = deque(maxlen=FATROP_TIMED_SOLVES)

    def iterations(self, time_left: float, max_iter: int) -> int | None:
        """The iteration limit that fits ``time_left`` (s), :func:`iteration_budget`-rounded;
        None when ``max_iter`` fits."""
        each = max(self.iteration_time_s or 0.0, 1e-9)
        fits = max(time_left, 0.0) / each  # a float: a limit of 1e308 s fits any max_iter
        return None if fits >= max_iter else iteration_budget(int(fits))

    def estimate(self, solver: ca.Function, x0: np.ndarray, p: np.ndarray, lam_g: np.ndarray) -> None:
        """Before the first solve: one evaluation of the solver's NLP functions at (x0, p)
        times :data:`FATROP_EVALUATIONS_PER_ITERATION`."""
        start = time.perf_counter()
        try:
            solver.get_function("nlp_hess_l")(x0, p, 1.0, lam_g)
            solver.get_function("nlp_jac_g")(x0, p)
            solver.get_function("nlp_grad_f")(x0, p)
            solver.get_function("nlp_f")(x0, p)
            solver.get_function("nlp_g")(x0, p)
        except RuntimeError as exc:  # no such function: the first solve measures it
            logger.info("cannot time the NLP's functions (%s)", exc)
            return
        self.iteration_time_s = FATROP_EVALUATIONS_PER_ITERATION * (time.perf_counter() - start)

    def record(self, solve_time_s: float, iterations: int) -> None:
        """A solve's time per iteration (iterations + 1 evaluations: the last point's too)."""
        if iterations < 1:
            return
        self._measured.append(solve_time_s / (iterations + 1))
        self.iteration_time_s = min(self._measured)

    def note(self, n: int) -> str:
        """How the time limit became ``n`` iterations, for the stop's reason."""
        return (f"; FATROP has no time option: an iteration budget of {n} at "
                f"{self.iteration_time_s or 0.0:.2g} s each")
