r"""Thread limits of the BLAS and OpenMP libraries in the hot loops.

A closed loop or an MPC step does small dense algebra (a 120×120 KKT solve, 12×12
matrix products) thousands of times. OpenBLAS's default is one thread per core; on such
sizes its threads only add synchronisation and, on a loaded machine, wait for a core, which
makes a step many times slower than single-threaded (``benchmarks/realtime_mpc.py``
measures it). So the library fixes the thread count of the loops itself instead of
depending on ``OPENBLAS_NUM_THREADS`` being set:

    with blas_threads():          # 1 thread inside (or $PINMPC_BLAS_THREADS), restored after
        for k in range(K): ...

:class:`blas_threads` asks threadpoolctl which BLAS/OpenMP libraries are loaded once (a
scan of the process's shared objects) and caches the answer; entering and leaving then
only calls each library's ``set_num_threads``, so the limit can wrap every controller step. The scan is redone when modules have been imported
since (a new extension may bring its own BLAS), or on :func:`refresh`.

Users keep control:

* the argument: ``blas_threads(4)`` limits to 4 threads, ``blas_threads(None)`` leaves the
  libraries alone (so does ``toolkit.loop.run_loop(..., blas_threads=None)``);
* the environment: :data:`ENV_VAR` (``PINMPC_BLAS_THREADS``) sets the default limit, a
  positive integer, or ``off`` (also ``none``, ``0``) to never touch the thread counts.

The thread count of a library is process-wide: do not run two limited loops with
different limits in two Python threads at once.
"""

from __future__ import annotations

import logging
import os
import sys
from types import TracebackType
from typing import Any

from .exceptions import ParameterError

logger = logging.getLogger(__name__)

__all__ = ["DEFAULT", "ENV_VAR", "blas_threads", "default_limit", "refresh", "thread_counts"]

#: Environment variable holding the default limit: a positive integer, or off/none/0.
ENV_VAR = "PINMPC_BLAS_THREADS"
#: Thread limit of the hot loops when :data:`ENV_VAR` is not set.
DEFAULT_LIMIT = 1
#: The libraries limited (threadpoolctl's user APIs).
USER_APIS = ("blas", "openmp")


class _Default:
    """Marker of "the limit from the environment" (distinct from None, which opts out)."""

    def __repr__(self) -> str:
        return "DEFAULT"


#: Pass as a limit to mean :func:`default_limit` (the environment's, else 1).
DEFAULT: Any = _Default()

_cache: dict[str, Any] = {"controllers": None, "modules": -1}
#: Limits in force, innermost last (None: an opted-out block): a block inside a block that
#: already limits as much costs a list append, not a round of library calls.
_active: list[int | None] = []


def default_limit() -> int | None:
    """The limit the hot loops use: ``$PINMPC_BLAS_THREADS`` (None when off/none/0), else 1.

    Raises:
        ParameterError: the variable holds something else (naming it and its value).
    """
    text = os.environ.get(ENV_VAR)
    if text is None or not text.strip():
        return DEFAULT_LIMIT
    word = text.strip().lower()
    if word in ("off", "none", "0"):
        return None
    try:
        value = int(word)
    except ValueError:
        value = -1
    if value < 1:
        raise ParameterError(f"{ENV_VAR}={text!r} must be a positive number of threads, or 'off' to leave the "
                             "BLAS/OpenMP thread counts alone")
    return value


def _resolve(limit: Any) -> int | None:
    if limit is DEFAULT:
        return default_limit()
    if limit is None:
        return None
    if isinstance(limit, bool) or not isinstance(limit, int) or limit < 1:
        raise ParameterError(f"the BLAS thread limit must be a positive integer or None (no limit), got {limit!r}")
    return int(limit)


def _controllers() -> list[Any]:
    """threadpoolctl's per-library controllers of the loaded BLAS/OpenMP libraries, cached;
    rescanned when ``sys.modules`` has grown (a newly imported extension may load a BLAS)."""
    if _cache["controllers"] is None or len(sys.modules) != _cache["modules"]:
        try:
            from threadpoolctl import ThreadpoolController
        except ImportError:  # a dependency; without it the limit is a no-op, said once
            if _cache["controllers"] is None:
                logger.warning("threadpoolctl is not installed: BLAS/OpenMP thread counts are not limited")
            _cache["controllers"], _cache["modules"] = [], len(sys.modules)
            return []
        found = ThreadpoolController().select(user_api=list(USER_APIS)).lib_controllers
        _cache["controllers"], _cache["modules"] = list(found), len(sys.modules)
        logger.debug("thread limits apply to %s", ", ".join(f"{c.internal_api} ({c.filepath})" for c in found))
    return _cache["controllers"]


def refresh() -> None:
    """Forget the cached list of BLAS/OpenMP libraries (after loading one by other means
    than an import, e.g. a CasADi plugin opened with dlopen)."""
    _cache["controllers"], _cache["modules"] = None, -1


def thread_counts() -> dict[str, int]:
    """Current thread count of each loaded BLAS/OpenMP library, by ``internal_api:filepath``."""
    return {f"{c.internal_api}:{c.filepath}": int(c.get_num_threads()) for c in _controllers()}


class blas_threads:
    """Context manager: BLAS and OpenMP libraries run at most ``limit`` threads inside the
    block; each library's previous count is restored on exit (also on an exception).

    Args:
        limit: the thread limit (a positive integer); None: leave the libraries alone;
            default: :func:`default_limit` (``$PINMPC_BLAS_THREADS``, else 1), read when
            the object is made.

    One object may be entered many times and nested (each entry restores what it found);
    making it once outside a loop saves the environment look-up. Enter + exit costs a
    few microseconds per library (the library list is cached, see the module doc), and
    well under one inside a block that already limits as much (a controller's step
    inside :func:`toolkit.loop.run_loop`).
    """

    __slots__ = ("limit", "_saved")

    def __init__(self, limit: Any = DEFAULT) -> None:
        self.limit: int | None = _resolve(limit)
        self._saved: list[list[tuple[Any, int]]] = []

    def __enter__(self) -> "blas_threads":
        saved: list[tuple[Any, int]] = []
        inner = next((a for a in reversed(_active) if a is not None), None)
        if self.limit is not None and (inner is None or inner > self.limit):
            for lib in _controllers():
                previous = int(lib.get_num_threads())
                if previous > self.limit:  # never raise a count the user lowered
                    lib.set_num_threads(self.limit)
                    saved.append((lib, previous))
        self._saved.append(saved)
        _active.append(self.limit)
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        _active.pop()
        for lib, previous in reversed(self._saved.pop()):
            lib.set_num_threads(previous)

    def __repr__(self) -> str:
        return f"blas_threads({self.limit})"
