"""gcc on generated C: one library from its translation units, built in a temporary
folder and installed into the cache (:mod:`mpc.codegen.cache`), announced on
:data:`build_logger` with a :class:`~mpc.codegen.units.BuildEvent` on each record."""

from __future__ import annotations

import errno
import hashlib
import logging
import os
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import casadi as ca

from mpc.codegen.cache import (
    BUILD_PREFIX,
    CacheUnwritableError,
    check_writable,
    cpu_fingerprint,
    discard_library,
    install_library,
    verify_library,
)
from mpc.codegen.units import BuildEvent
from mpc.exceptions import SolverError
from toolkit.compiler import build_library

__all__ = ["CFLAGS", "LONG_COMPILE_SOURCE_BYTES", "SAME_NUMBERS_FLAGS", "build_logger", "compile_to", "is_cached",
           "target_path"]

logger = logging.getLogger(__name__)
#: Where compilations are announced, with a :class:`~mpc.codegen.units.BuildEvent` on each
#: record (``record.pinmpc_build``).
build_logger = logging.getLogger("mpc.codegen.progress")

# -Bsymbolic: a function one translation unit calls in another (mpc.codegen.units) is bound to
# this library's own definition, never to a same-named one loaded before it.
CFLAGS = ("-fPIC", "-shared", "-march=native", "-Wl,-Bsymbolic")
# For the two builds of a very large source (-O0 now, optimised in the background): no
# floating-point contraction (fused multiply-add, which gcc does from -O1 on), so that both
# give the same numbers, bit for bit, and the same plans (as CasADi's VM does).
SAME_NUMBERS_FLAGS = ("-ffp-contract=off",)
#: Sources above this size take gcc tens of seconds: the build is announced as a warning.
LONG_COMPILE_SOURCE_BYTES = 1_000_000


def compile_to(target: Path, units: list[str], levels: tuple[str, ...], extra: tuple[str, ...], libs: list[str],
                event: BuildEvent, after: Callable[[], int] | None = None) -> tuple[Path, bool]:
    """``target`` from the cache, or built from ``units`` and installed there; its records
    (:class:`BuildEvent`); ``after``: run once built (e.g. start the background build), its
    result the record's background_pid."""
    flags = (*levels, *CFLAGS, *extra)
    if is_cached(target, flags):
        return target, True
    folder = target.parent
    check_writable(folder, event.source_bytes)
    # A long build is said before it starts (a warning: a library user sees it too).
    build_logger.log(logging.WARNING if event.source_bytes > LONG_COMPILE_SOURCE_BYTES else logging.INFO,
                     "compiling %s, once (cached in %s)", event.describe(), folder, extra={"pinmpc_build": event})
    start = time.perf_counter()
    try:
        tmp_dir = tempfile.TemporaryDirectory(prefix=f"{BUILD_PREFIX}{os.getpid()}_")
    except OSError as exc:
        raise CacheUnwritableError(f"cannot create a build folder in {tempfile.gettempdir()} "
                                   f"({exc.strerror or exc})") from None
    try:
        with tmp_dir as tmp:
            out = _build(os.environ.get("CC", "gcc"), units, levels, extra, libs, Path(tmp), event.name)
            install_library(out, target, flags)
    except BaseException:
        build_logger.info("compiling %s stopped", event.name, extra={"pinmpc_build": replace(
            event, phase="failed", elapsed_s=time.perf_counter() - start)})
        raise
    done = replace(event, phase="done", elapsed_s=time.perf_counter() - start)
    if after is not None:
        done = replace(done, background_pid=after())
    build_logger.info("compiled %s in %.1f s", event.name, done.elapsed_s, extra={"pinmpc_build": done})
    return target, False


def target_path(folder: Path, name: str, units: list[str], levels: tuple[str, ...], extra: tuple[str, ...],
            libs: list[str]) -> Path:
    """The cache entry of ``units`` built at ``levels`` (and ``extra`` flags): keyed by the
    sources, flags, linked objects, CasADi's version and the CPU (-march=native objects only
    run on this model; linked objects are named by their own content hash, so their paths
    are enough)."""
    flags = (*levels, *CFLAGS, *extra)
    key = hashlib.sha256(("\f".join(units) + " ".join(flags) + " ".join(libs) + ca.__version__
                          + cpu_fingerprint()).encode()).hexdigest()[:20]
    return folder / f"{name}_{key}.so"


def is_cached(target: Path, flags: tuple[str, ...]) -> bool:
    """Whether ``target`` is in the cache, whole, built with ``flags``; a damaged entry is deleted."""
    if not target.exists():
        return False
    problem = verify_library(target, flags)
    if problem is None:
        return True
    logger.warning("cached library %s is damaged (%s): rebuilding it", target, problem)
    discard_library(target)
    return False


def _build(cc: str, units: list[str], levels: tuple[str, ...], extra: tuple[str, ...], libs: list[str], tmp: Path,
           name: str) -> Path:
    """gcc on ``units`` in ``tmp`` (:func:`toolkit.compiler.build_library`); the library."""
    c_files = [tmp / (f"{name}.c" if len(units) == 1 else f"{name}_{i}.c") for i in range(len(units))]
    for c_file, unit in zip(c_files, units):
        try:
            c_file.write_text(unit)
        except OSError as exc:
            raise CacheUnwritableError(f"cannot write the C source to {tmp} ({exc.strerror or exc})") from None
    out = tmp / f"{name}.so"
    failed = build_library(cc, c_files, levels, (*CFLAGS, *extra), out, libs)
    if failed is not None:
        if os.strerror(errno.ENOSPC) in failed.stderr:
            raise CacheUnwritableError(f"compiling {name}: {os.strerror(errno.ENOSPC)} in {tmp}")
        raise SolverError(f"compiling {name} with {cc} failed: {failed.stderr.strip()[:500]}")
    return out
