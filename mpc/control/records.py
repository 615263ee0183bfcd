"""What a receding-horizon controller records at each sampling instant."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["StepRecord"]


@dataclass
class StepRecord:
    """What happened at one sampling instant."""

    t: float
    success: bool
    status: str
    iterations: int
    solve_time_s: float
    fallback: bool = False
    #: the solver that rescued a failed solve ('auto': FATROP, then IPOPT), else ''
    rescued_by: str = ""
