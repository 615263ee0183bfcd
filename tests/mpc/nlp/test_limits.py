"""mpc.nlp.limits: the wall-time limit's validation, FATROP's iteration budget."""

import pytest

from mpc.exceptions import ProblemError
from mpc.nlp.limits import FatropBudget, as_wall_time, iteration_budget


def test_wall_times_are_positive_or_none():
    assert as_wall_time(None) is None and as_wall_time(2) == 2.0
    for bad in (0.0, -1.0, float("nan"), float("inf"), "soon"):
        with pytest.raises(ProblemError, match="max_wall_time"):
            as_wall_time(bad)


def test_budgets_are_powers_of_the_square_root_of_two():
    assert [iteration_budget(n) for n in (0, 1, 2, 3, 4, 5, 6, 8, 11, 12, 16, 1000)] == \
        [1, 1, 2, 2, 4, 4, 5, 8, 8, 11, 16, 724]


def test_fatrop_budget_fits_the_time_left():
    budget = FatropBudget()
    budget.record(0.9, 8)  # 9 evaluations: 0.1 s per iteration
    assert budget.iteration_time_s == pytest.approx(0.1)
    assert budget.iterations(200.0, 1000) is None  # 1000 iterations fit
    assert budget.iterations(1.0, 1000) == 8 and budget.iterations(-1.0, 1000) == 1
    budget.record(0.9, 2)  # 0.3 s per iteration on a busy machine: the least time counts
    assert budget.iteration_time_s == pytest.approx(0.1)
    for _ in range(8):
        budget.record(0.6, 2)  # ... of the last 8 solves
    assert budget.iteration_time_s == pytest.approx(0.2)
    assert "an iteration budget of 5 at 0.2 s each" in budget.note(5)


def test_a_wall_time_beyond_any_solve_fits_every_iteration_limit():
    """Before: `solve --max-wall-time 1e308` ended in an OverflowError traceback (int of infinity)."""
    budget = FatropBudget()
    assert budget.iterations(1e308, 10**12) is None  # before any measurement too
    budget.record(0.9, 8)
    assert budget.iterations(1e308, 10**12) is None and budget.iterations(float("inf"), 1000) is None
    assert budget.iterations(0.35, 1000) == 2  # 3 fit, rounded down to a budget
