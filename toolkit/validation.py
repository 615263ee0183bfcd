"""Checks on user input that turn bad arrays into errors naming the parameter."""

from __future__ import annotations

from typing import Any

import numpy as np

from .exceptions import DimensionError, ParameterError


def as_vector(value: Any, size: int, name: str) -> np.ndarray:
    """Return ``value`` as a float64 vector of length ``size``.

    Raises DimensionError naming ``name`` when the shape is wrong or a value is NaN/inf.
    """
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DimensionError(f"{name} must be a numeric vector of length {size}: {exc}") from None
    if arr.ndim == 2 and 1 in arr.shape:
        arr = arr.reshape(-1)
    if arr.shape != (size,):
        raise DimensionError(
            f"{name} must have shape ({size},), got {arr.shape if arr.ndim else 'a scalar'}"
        )
    if not np.all(np.isfinite(arr)):
        raise DimensionError(f"{name} contains NaN or infinite values: {arr}")
    return arr


def as_matrix(value: Any, shape: tuple[int, int], name: str) -> np.ndarray:
    """Return ``value`` as a finite float64 matrix of the given shape."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DimensionError(f"{name} must be a numeric array of shape {shape}: {exc}") from None
    if arr.shape != shape:
        raise DimensionError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise DimensionError(f"{name} contains NaN or infinite values")
    return arr


def as_finite(value: Any, name: str) -> float:
    """Return ``value`` as a finite float; ParameterError naming ``name`` otherwise."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a number, got {value!r}") from None
    if not np.isfinite(x):
        raise ParameterError(f"{name} must be finite, got {x}")
    return x


def as_positive(value: Any, name: str) -> float:
    """Return ``value`` as a positive finite float; ParameterError naming ``name`` otherwise."""
    x = as_finite(value, name)
    if x <= 0:
        raise ParameterError(f"{name} must be positive, got {x}")
    return x
