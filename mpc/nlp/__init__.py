"""The NLP solvers on a transcribed problem (FATROP, IPOPT, SQP on proxqp; :class:`OCPSolver`,
:func:`solve`), their result (:class:`Plan`) and the nonlinear MPC that re-solves it at every
sampling instant (:class:`NMPC`)."""

from mpc.nlp.nmpc import NMPC
from mpc.nlp.plan import Plan
from mpc.nlp.solver import SOLVERS, OCPSolver, solve

__all__ = ["NMPC", "SOLVERS", "OCPSolver", "Plan", "solve"]
