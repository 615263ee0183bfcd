"""The NLP solvers on a transcribed problem (FATROP, IPOPT, SQP on proxqp; :class:`OCPSolver`,
:func:`solve`), their result (:class:`Plan`, whose analysis is computed when asked; a
:class:`WarmStart` to start from) and the nonlinear MPC that re-solves it at every sampling
instant (:class:`NMPC`)."""

from mpc.nlp.nmpc import NMPC
from mpc.nlp.plan import Plan, WarmStart
from mpc.nlp.solver import SOLVERS, OCPSolver, solve

__all__ = ["NMPC", "SOLVERS", "OCPSolver", "Plan", "WarmStart", "solve"]
