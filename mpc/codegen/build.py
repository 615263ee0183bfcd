"""Compile CasADi solvers' functions to C once, cache the shared object on disk.

``compiled_nlpsol`` generates the C code of an NLP solver's functions (objective,
constraints, their derivatives and the Hessian of the Lagrangian), compiles it with gcc
and loads it back. ``compiled_function`` does the same for one function and its Jacobian
(e.g. a robot's dynamics ẋ = f(x, u)), loaded as a ``casadi.external`` that symbolic
expressions call: its C size does not grow with the number of shooting intervals. The
cache key is the SHA-256 of the generated source and the flags, so a changed model,
problem or CasADi version compiles anew and a repeated one loads at once. Cache folder:
``$PINMPC_CACHE_DIR`` or ``~/.cache/pinmpc/codegen``. A large source is split into
translation units compiled at once, each at its -O level (:mod:`mpc.codegen.units`); a
very large one is built at -O0 for this run and optimised in the background for the next
(:mod:`mpc.codegen.background`). Every build is announced on
:data:`mpc.codegen.gcc.build_logger`.

A damaged cache entry (:func:`~mpc.codegen.cache.verify_library`) is deleted and rebuilt;
one that passes the check but still fails to load is rebuilt once, then :class:`SolverError`.
When the cache cannot take a new library (no permission, read-only, disk full) the caller
gets its CasADi virtual-machine version instead, with one warning per cache folder and
``compiled: False`` and the reason in its build info.
"""

from __future__ import annotations

import logging
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TypeVar

import casadi as ca

from mpc.codegen import background as background_builds
from mpc.codegen.cache import (
    GENERATE_PREFIX,
    CacheUnwritableError,
    cache_dir,
    configured_cache_dir,
    discard_library,
    sweep_once,
)
from mpc.codegen.gcc import (
    CFLAGS,
    SAME_NUMBERS_FLAGS,
    compile_to,
    is_cached,
    target_path,
)
from mpc.codegen.units import (
    BuildEvent,
    generated_units,
    jacobian_like,
    optimisation_flag,
)
from mpc.exceptions import SolverError

__all__ = ["BACKGROUND_MIN_BYTES", "MAX_SOURCE_BYTES", "compile_shared_object", "compiled_function",
           "compiled_nlpsol", "compiler_available", "load_compiled", "nlp_source"]

logger = logging.getLogger(__name__)

T = TypeVar("T")

#: Above this size gcc takes minutes: such solvers stay on CasADi's virtual machine.
MAX_SOURCE_BYTES = 4_000_000
#: Sources above this size are compiled at -O0 first and optimised in the background when
#: the caller allows it (:func:`compile_shared_object`).
BACKGROUND_MIN_BYTES = 1_500_000

# Cache folders whose fallback to the virtual machine has been warned about.
_warned: set[str] = set()


def compiler_available() -> bool:
    """Whether a C compiler is on PATH."""
    return shutil.which(os.environ.get("CC", "gcc")) is not None



# --- compiling and loading

def compile_shared_object(source: str | Sequence[str], name: str, *, link: tuple[str | Path, ...] = (),
                          functions: Sequence[str] = (), background: bool = False) -> tuple[Path, bool]:
    """Compile C ``source`` to a cached shared object; returns (path, was_cached).

    ``source``: one C source, or several translation units of one library (each with its
    own static helpers and distinct exported names, e.g. from :func:`generated_units`):
    they are compiled at once, at most :data:`toolkit.compiler.MAX_JOBS` processes, each at
    its own -O level (:func:`optimisation_flag`), then linked. A cached library is returned
    only if it matches its sidecar (:func:`verify_library`); a damaged one is deleted and
    rebuilt. ``link``: shared objects (absolute paths, e.g. from :func:`compiled_function`)
    whose functions the source calls; the result loads them from there (rpath).
    ``functions``: the names it holds, for the progress records (:class:`BuildEvent`).

    ``background``: a source above :data:`BACKGROUND_MIN_BYTES` (gcc -O1: a minute or more,
    e.g. the 6-PGK's dynamics) is compiled at -O0 now (seconds; several times slower to run)
    and at its own levels by a detached, lower-priority process for the next runs
    (:func:`mpc.codegen.background.enabled`); once that library is in the cache it is the one
    returned. Both give the same numbers, bit for bit (:data:`SAME_NUMBERS_FLAGS`).
    Raises :class:`CacheUnwritableError` if the library cannot be written to the cache
    (checked before gcc runs) and :class:`SolverError` if gcc fails.
    """
    units = [source] if isinstance(source, str) else list(source)
    if not units:
        raise SolverError(f"compiling {name}: no C source")
    libs = [str(Path(lib).resolve()) for lib in link]
    levels = tuple(optimisation_flag(u) for u in units)
    size = sum(len(u) for u in units)
    try:
        folder = cache_dir()
    except OSError as exc:
        raise CacheUnwritableError(f"cannot create the cache folder {configured_cache_dir()} "
                                   f"({exc.strerror or exc})") from None
    sweep_once(folder)
    if not (background and size > BACKGROUND_MIN_BYTES and background_builds.enabled()):
        return compile_to(target_path(folder, name, units, levels, (), libs), units, levels, (), libs,
                           BuildEvent("start", name, tuple(functions) or (name,), size, len(units), levels))
    extra = SAME_NUMBERS_FLAGS
    optimised = target_path(folder, name, units, levels, extra, libs)
    if is_cached(optimised, (*levels, *CFLAGS, *extra)):
        return optimised, True
    quick = ("-O0",) * len(units)
    event = BuildEvent("start", name, tuple(functions) or (name,), size, len(units), quick, optimised=optimised.name)
    spec = {"units": units, "name": name, "link": libs, "functions": list(functions), "target": str(optimised),
            "levels": list(levels), "extra": list(extra)}
    path, cached = compile_to(target_path(folder, name, units, quick, extra, libs), units, quick, extra, libs, event,
                               after=lambda: background_builds.start(spec, optimised))
    if cached:
        background_builds.start(spec, optimised)
    return path, cached


def _load_error(exc: Exception, path: Path) -> str:
    """CasADi's many-line load error in one line: the loader's own message for ``path``."""
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    for ln in lines:
        if ln.startswith(f"Error code: {path}:"):
            return ln.removeprefix(f"Error code: {path}:").strip()
    return lines[-1][:200] if lines else type(exc).__name__


def _fallback(reason: str) -> None:
    """One warning per cache folder and process, then quieter notes."""
    folder = str(configured_cache_dir())
    if folder in _warned:
        logger.info("not compiled: %s", reason)
        return
    _warned.add(folder)
    logger.warning("%s: running on CasADi's virtual machine instead (slower; this warning is shown once)", reason)


def load_compiled(source: str | Sequence[str], name: str, load: Callable[[str], T], *,
                  link: tuple[str | Path, ...] = (), functions: Sequence[str] = (),
                  background: bool = True) -> tuple[T | None, dict[str, Any]]:
    """Compile ``source`` (one C source or translation units, :func:`compile_shared_object`;
    or take it from the cache) and ``load`` the library's path.

    Returns (loaded, info) with info = {compile_s, cached, path, compiled[, reason]}. A
    library that passes its check but whose load raises RuntimeError is rebuilt once; a
    second failure raises :class:`SolverError` in one line. When the cache cannot take the
    library, returns (None, info) with compiled False and the reason, after one warning:
    the caller then runs its CasADi virtual-machine version. ``background``: as for
    :func:`compile_shared_object` (a very large source: -O0 now, optimised for the next runs).
    """
    compile_s = 0.0  # gcc and the cache check, not the load
    for attempt in range(2):
        start = time.perf_counter()
        try:
            path, cached = compile_shared_object(source, name, link=link, functions=functions,
                                                 background=background)
        except CacheUnwritableError as exc:
            _fallback(str(exc))
            return None, {"compile_s": compile_s + time.perf_counter() - start, "cached": False, "path": None,
                          "compiled": False, "reason": str(exc)}
        compile_s += time.perf_counter() - start
        try:
            loaded = load(str(path))
        except RuntimeError as exc:
            message = _load_error(exc, path)
            if attempt:
                raise SolverError(f"cannot load the compiled library {path}: {message}") from None
            logger.warning("cannot load %s (%s): rebuilding it", path, message)
            discard_library(path)
            continue
        return loaded, {"compile_s": compile_s, "cached": cached, "path": str(path), "compiled": True}
    raise AssertionError("unreachable")


def nlp_source(solver: ca.Function, name: str) -> str:
    """The C of an NLP solver's functions (objective, constraints, their derivatives, the
    Hessian of the Lagrangian), as ``compiled_nlpsol`` would compile it. Raises OSError when
    the temporary folder cannot take it."""
    with tempfile.TemporaryDirectory(prefix=f"{GENERATE_PREFIX}{os.getpid()}_") as tmp:
        cwd = os.getcwd()
        os.chdir(tmp)  # generate_dependencies writes into the working directory
        try:
            solver.generate_dependencies(f"{name}.c")
        finally:
            os.chdir(cwd)
        return (Path(tmp) / f"{name}.c").read_text()


def compiled_nlpsol(name: str, solver: str, nlp: dict[str, Any], options: dict[str, Any]) -> tuple[ca.Function, dict]:
    """``casadi.nlpsol`` whose NLP functions run as compiled C (cached on disk).

    Returns the solver and build info {generate_s, compile_s, cached, path, compiled,
    source_bytes[, reason]}: the symbolic solver (compiled False and the reason) when the C
    is larger than :data:`MAX_SOURCE_BYTES` (gcc would take minutes) or the cache cannot take it.
    """
    start = time.perf_counter()
    symbolic = ca.nlpsol(name, solver, nlp, options)
    try:
        source = nlp_source(symbolic, f"{name}_nlp")
    except OSError as exc:
        reason = f"cannot generate C in {tempfile.gettempdir()} ({exc.strerror or exc})"
        _fallback(reason)
        return symbolic, {"generate_s": time.perf_counter() - start, "compile_s": 0.0, "cached": False,
                          "path": None, "compiled": False, "source_bytes": 0, "reason": reason}
    generated = time.perf_counter()
    if len(source) > MAX_SOURCE_BYTES:
        reason = (f"generated C too large ({len(source) / 1e6:.1f} MB, above {MAX_SOURCE_BYTES / 1e6:.1f} MB: gcc "
                  "would take minutes)")
        logger.info("%s: %s, not compiled: the NLP runs on CasADi's virtual machine", name, reason)
        return symbolic, {"generate_s": generated - start, "compile_s": 0.0, "cached": False, "path": None,
                          "compiled": False, "source_bytes": len(source), "reason": reason}
    fast, build = load_compiled(source, f"{name}_nlp", lambda path: ca.nlpsol(name, solver, path, options))
    info = {"generate_s": generated - start, **build, "source_bytes": len(source)}
    if fast is None:
        return symbolic, info
    logger.info("%s: generated in %.2f s, %s in %.2f s", name, info["generate_s"],
                "loaded from cache" if info["cached"] else "compiled", info["compile_s"])
    return fast, info


def compiled_function(f: ca.Function, jacobian: ca.Function | None = None) -> tuple[ca.Function, dict]:
    """``f`` (and its Jacobian, ``jac_<name>``) as compiled C, cached on disk, loaded with
    ``casadi.external``: MX expressions that call it get compiled first derivatives (no
    second derivatives: a Hessian through it is not available).

    ``jacobian``: the Jacobian to compile (e.g. from Pinocchio's analytic derivatives,
    :func:`mpc.transcription.hessian.state_jacobian`), with the signature of ``f.jacobian()``; default
    CasADi's AD of f. A large source is split into translation units compiled at once
    (:func:`generated_units`). Returns the external Function and build info {generate_s,
    compile_s, cached, path, compiled, source_bytes, units[, reason]}; ``f`` itself, with
    compiled False and the reason, when the cache cannot take the library.
    """
    if not compiler_available():
        raise SolverError("compiled_function needs a C compiler (gcc, or $CC)")
    start = time.perf_counter()
    jac = f.jacobian() if jacobian is None else jacobian_like(f, jacobian)
    logger.info("%s_ext: generating the C of %s and %s (%d and %d instructions)", f.name(), f.name(), jac.name(),
                f.n_instructions(), jac.n_instructions())
    units = generated_units(f"{f.name()}_ext", [f, jac])  # jac named jac_<name>: casadi.external finds it
    generated = time.perf_counter()
    size = sum(len(u) for u in units)
    ext, build = load_compiled(units, f"{f.name()}_ext", lambda path: ca.external(f.name(), path),
                               functions=(f.name(), jac.name()))
    info = {"generate_s": generated - start, **build, "source_bytes": size, "units": len(units)}
    if ext is None:
        return f, info
    logger.info("%s: %.1f MB of C %s in %.2f s", f.name(), size / 1e6,
                "loaded from cache" if info["cached"] else "compiled", info["compile_s"])
    return ext, info
