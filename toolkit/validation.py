"""Checks on user input that turn bad numbers into errors naming the parameter.

One helper per kind of check: a vector or matrix of a given shape (:func:`as_vector`,
:func:`as_matrix`, :func:`as_per_component`, :func:`as_rows`), a scalar that is finite, positive or
non-negative (:func:`as_finite`, :func:`as_positive`, :func:`as_nonnegative`), an integer
(:func:`as_int`), a whole number of periods (:func:`as_periods`), a count of samples, steps
or instructions below what memory and time allow (:func:`check_count`), and the size of a
CasADi argument (:func:`check_symbolic_size`).
Each raises a :class:`~toolkit.exceptions.PinmpcError` (``error``: which one, e.g. the mpc
package's ProblemError) whose message names the parameter and what was expected.
"""

from __future__ import annotations

from numbers import Integral, Real
from typing import Any

import numpy as np

from .exceptions import DimensionError, ParameterError, PinmpcError

__all__ = ["MAX_PERIODS", "as_finite", "as_int", "as_matrix", "as_nonnegative", "as_per_component", "as_periods",
           "as_positive", "as_rows", "as_vector", "check_count", "check_symbolic_size"]

ErrorType = type[PinmpcError]

#: Most sampling periods in one run (a closed loop's record, a trajectory's samples): ten
#: million periods of a state, an input and a measurement are gigabytes, and hours of steps.
MAX_PERIODS = 10_000_000


def as_vector(value: Any, size: int, name: str, *, error: ErrorType = DimensionError) -> np.ndarray:
    """Return ``value`` as a finite float64 vector of length ``size`` (a (1, n) or (n, 1)
    matrix is flattened).

    Raises ``error`` (DimensionError) naming ``name`` when the shape is wrong or a value is
    NaN/inf.
    """
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise error(f"{name} must be a numeric vector of length {size}: {exc}") from None
    if arr.ndim == 2 and 1 in arr.shape:
        arr = arr.reshape(-1)
    if arr.shape != (size,):
        raise error(f"{name} must have shape ({size},), got {arr.shape if arr.ndim else 'a scalar'}")
    if not np.all(np.isfinite(arr)):
        raise error(f"{name} contains NaN or infinite values: {_one_line(arr)}")
    return arr


def _one_line(arr: np.ndarray) -> str:
    """An array in a message: one line, long ones summarised."""
    return np.array2string(arr, max_line_width=10**6, threshold=12, precision=6)


def as_per_component(value: Any, size: int, name: str, *, allow_inf: bool = False,
                     error: ErrorType = DimensionError) -> np.ndarray:
    """Return a scalar (repeated) or a length-``size`` vector as a float64 (size,) vector.

    NaN is always refused; ±inf only without ``allow_inf`` (bounds may be infinite).
    """
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise error(f"{name} must be a number or a numeric vector of length {size}, got {value!r}") from None
    if arr.ndim == 0:
        arr = np.full(size, float(arr))
    elif arr.ndim == 2 and 1 in arr.shape:
        arr = arr.reshape(-1)
    if arr.shape != (size,):
        raise error(f"{name} must be a scalar or have shape ({size},), got {arr.shape}")
    if np.any(np.isnan(arr)):
        raise error(f"{name} must not contain NaN, got {_one_line(arr)}")
    if not allow_inf and not np.all(np.isfinite(arr)):
        raise error(f"{name} must be finite, got {_one_line(arr)}")
    return arr


def as_matrix(value: Any, shape: tuple[int, int], name: str, *, error: ErrorType = DimensionError) -> np.ndarray:
    """Return ``value`` as a finite float64 matrix of the given shape."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise error(f"{name} must be a numeric array of shape {shape}: {exc}") from None
    if arr.shape != tuple(shape):
        raise error(f"{name} must have shape {tuple(shape)}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise error(f"{name} contains NaN or infinite values")
    return arr


def as_rows(value: Any, ncols: int | None, name: str, *, error: ErrorType = DimensionError) -> np.ndarray:
    """Return a sequence of vectors (e.g. inputs u_k) as a finite float64 (N, ncols) matrix;
    a single vector is one row (with ``ncols == 1``, a 1-D array is one column); ``ncols``
    None accepts any width."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise error(f"{name} must be a numeric (N, {ncols or 'n'}) array: {exc}") from None
    if arr.ndim == 1 and ncols == 1:
        arr = arr.reshape(-1, 1)
    arr = np.atleast_2d(arr)
    if arr.ndim != 2 or (ncols is not None and arr.shape[1] != ncols):
        raise error(f"{name} must have shape (N, {ncols or 'n'}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise error(f"{name} contains NaN or infinite values")
    return arr


def as_finite(value: Any, name: str, *, error: ErrorType = ParameterError) -> float:
    """Return ``value`` as a finite float; ``error`` (ParameterError) naming ``name`` otherwise.

    Strings and booleans are refused: '0.1' or True are not numbers of a physical quantity.
    """
    if isinstance(value, (str, bytes, bool, np.bool_)) or not isinstance(value, (Real, np.ndarray)):
        raise error(f"{name} must be a number, got {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise error(f"{name} must be a number, got {value!r}") from None
    if not np.isfinite(x):
        raise error(f"{name} must be finite, got {x}")
    return x


def as_positive(value: Any, name: str, *, error: ErrorType = ParameterError) -> float:
    """Return ``value`` as a positive finite float; ``error`` naming ``name`` otherwise."""
    x = as_finite(value, name, error=error)
    if x <= 0:
        raise error(f"{name} must be a positive number, got {x}")
    return x


def as_periods(length: float, period: float, name: str, *, error: ErrorType = ParameterError,
               maximum: int = MAX_PERIODS, bytes_each: float = 0.0) -> int:
    """The number of sampling periods in ``length`` (both s), which must be a whole number
    >= 1 of them (otherwise a run or a horizon would silently be another length) and at most
    ``maximum`` (:func:`check_count`; ``bytes_each``: the memory of one period's record)."""
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        count = float(length) / float(period)
    check_count(count, maximum, f"{name} = {length:g} s in sampling periods of {period:g} s",
                bytes_each=bytes_each, advice=f"a shorter {name} or a longer sampling period", error=error)
    steps = int(round(count))
    if steps < 1 or abs(steps * period - length) > 1e-9 * length:
        raise error(f"{name} ({length:g} s) must be a whole number of sampling periods ({period:g} s)")
    return steps


def _memory(nbytes: float) -> str:
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if nbytes >= size:
            return f"{nbytes / size:.3g} {unit}"
    return f"{nbytes / 1e3:.3g} kB"


def check_count(count: float, maximum: float, what: str, *, bytes_each: float = 0.0, advice: str = "",
                error: ErrorType = ParameterError) -> int:
    """``count`` (samples, steps, frames, instructions: a size that memory and time pay
    for) as an int when it is finite and at most ``maximum``; else ``error`` naming ``what``,
    the count, the memory it would take (``bytes_each`` bytes per item) and ``advice``
    (how to proceed). Checked before anything of that size is allocated or built."""
    count = float(count)
    if count <= maximum:
        return int(count)
    size = f"{count:.3g}" if np.isfinite(count) else "not a number" if np.isnan(count) else "beyond 1e308"
    memory = f" (about {_memory(count * bytes_each)})" if bytes_each > 0 and np.isfinite(count) else ""
    raise error(f"{what} would be {size}{memory}, above the limit of {maximum:.3g}"
                + (f": {advice}" if advice else ""))


def as_nonnegative(value: Any, name: str, *, error: ErrorType = ParameterError) -> float:
    """Return ``value`` as a finite float >= 0; ``error`` naming ``name`` otherwise."""
    x = as_finite(value, name, error=error)
    if x < 0:
        raise error(f"{name} must be a non-negative number, got {x}")
    return x


def as_int(value: Any, name: str, *, minimum: int | None = None, error: ErrorType = ParameterError) -> int:
    """Return ``value`` as an int (Python or NumPy integer; not a bool, not a float such as
    2.5 or 2.0), at least ``minimum`` if given; ``error`` naming ``name`` otherwise."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, Integral):
        raise error(f"{name} must be an integer{'' if minimum is None else f' >= {minimum}'}, got {value!r}")
    n = int(value)
    if minimum is not None and n < minimum:
        raise error(f"{name} must be an integer >= {minimum}, got {n}")
    return n


def check_symbolic_size(value: Any, size: int, name: str, *, error: ErrorType = DimensionError) -> Any:
    """Return a CasADi argument (SX/MX/DM, or numbers) unchanged if it is a (size, 1) column
    (or a row of that length), else raise ``error`` naming ``name``: CasADi's own
    ``Function::call`` error names neither the argument nor the expected size."""
    shape = tuple(int(s) for s in (value.shape if hasattr(value, "shape") else np.shape(value)))
    if shape not in ((size, 1), (1, size), (size,)) and not (size == 1 and shape in ((), (1,))):
        raise error(f"{name} must have shape ({size},), got {shape}")
    return value
