"""Errors of the mpc package (all derive from toolkit's PinmpcError)."""

from __future__ import annotations

from toolkit.exceptions import ParameterError, PinmpcError

__all__ = ["AnalysisUnavailableError", "InfeasibleError", "ProblemError", "SolverError"]


class ProblemError(ParameterError):
    """An optimal-control problem is ill-posed: bad bounds, horizon, steps, states."""


class InfeasibleError(ProblemError):
    """A problem its robot cannot carry out, found before anything is solved or run: a
    reference out of reach, beyond the joint, velocity or torque limits, or a start whose
    gravity torques exceed them (:mod:`mpc.formulation.feasibility`)."""


class SolverError(PinmpcError):
    """A solver could not be created or failed in a way that leaves no usable result."""


class AnalysisUnavailableError(PinmpcError):
    """A plan's analysis (replays, feedback gains, discretisation check) was asked of a plan
    that does not hold the problem it solves (a plan built by hand or read from a file)."""
