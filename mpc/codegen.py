"""Compile CasADi solvers' functions to C once, cache the shared object on disk.

``compiled_nlpsol`` generates the C code of an NLP solver's functions (objective,
constraints, their derivatives and the Hessian of the Lagrangian), compiles it with gcc
and loads it back. ``compiled_function`` does the same for one function and its Jacobian
(e.g. a robot's dynamics ẋ = f(x, u)), loaded as a ``casadi.external`` that symbolic
expressions call: its C size does not grow with the number of shooting intervals. The
cache key is the SHA-256 of the generated source and the flags, so a changed model,
problem or CasADi version compiles anew and a repeated one loads at once. Cache folder:
``$PINMPC_CACHE_DIR`` or ``~/.cache/pinmpc/codegen``. A large source is split into
translation units compiled at once, each at its -O level (:mod:`mpc.codegen_units`); a
very large one is built at -O0 for this run and optimised in the background for the next
(:mod:`mpc.codegen_background`). Every build is announced on ``mpc.codegen.build``.

The cache heals itself. Each library ``<name>.so`` has a sidecar ``<name>.so.json`` (size,
SHA-256, flags) written after the library is complete; both are written to a temporary
file and renamed into place, so a reader sees a whole file or none. Before a library is
loaded its size and hash are checked against the sidecar: a truncated file would kill the
process with SIGBUS inside dlopen, a zero-length or garbage one would fail to load on every
run. A damaged entry (no sidecar, wrong size or hash) is deleted and rebuilt; one that
passes the check but still fails to load is rebuilt once, then :class:`SolverError`.
When the cache cannot take a new library (no permission, read-only, disk full) the caller
gets its CasADi virtual-machine version instead, with one warning per cache folder and
``compiled: False`` and the reason in its build info. Temporary build folders and files
carry the pid of the process that made them; the first compilation of a process removes
those whose process is gone (a SIGKILL during gcc, a full disk during a copy).
"""

from __future__ import annotations

import errno
import functools
import hashlib
import json
import logging
import os
import platform
import re
import shutil
import signal
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, TypeVar

import casadi as ca

from toolkit.compiler import build_library

from . import codegen_background
from .codegen_units import BuildEvent, generated_units, jacobian_like, optimisation_flag
from .exceptions import SolverError

logger = logging.getLogger(__name__)
#: Where compilations are announced, with a :class:`BuildEvent` on each record.
build_logger = logging.getLogger(f"{__name__}.build")

T = TypeVar("T")

# -Bsymbolic: a function one translation unit calls in another (codegen_units) is bound to
# this library's own definition, never to a same-named one loaded before it.
CFLAGS = ("-fPIC", "-shared", "-march=native", "-Wl,-Bsymbolic")
# For the two builds of a very large source (-O0 now, optimised in the background): no
# floating-point contraction (fused multiply-add, which gcc does from -O1 on), so that both
# give the same numbers, bit for bit, and the same plans (as CasADi's VM does).
SAME_NUMBERS_FLAGS = ("-ffp-contract=off",)
# Above this size gcc takes minutes (UR5's exact-Hessian RK4 NLP is ~21 MB of C):
# such solvers stay on CasADi's virtual machine.
MAX_SOURCE_BYTES = 4_000_000
# Sources above this size take gcc tens of seconds (e.g. the 6-PGK's reduced dynamics): warn first.
LONG_COMPILE_SOURCE_BYTES = 1_000_000
#: Sources above this size (gcc: about a minute at -O1, the 6-PGK's dynamics and Jacobian)
#: are compiled at -O0 first and optimised in the background when the caller allows it
#: (:func:`compile_shared_object`).
BACKGROUND_MIN_BYTES = 1_500_000
#: Temporaries of a dead process are removed only once they are this old (seconds): a pid
#: from another host or container sharing the folder cannot be checked.
STALE_AFTER_S = 60.0
#: Temporaries without a pid (none of this module's) are removed after this many seconds.
STALE_UNOWNED_S = 3600.0
# Below this much free space (or the source's size, if larger) a build is not attempted.
MIN_FREE_BYTES = 1 << 20

_BUILD_PREFIX = "pinmpc_cc_"
_GENERATE_PREFIX = "pinmpc_gen_"
_BUILD_DIR_RE = re.compile(rf"^(?:{_BUILD_PREFIX}|{_GENERATE_PREFIX})(\d+)_")
_TMP_FILE_RE = re.compile(r"\.(\d+)\.tmp$")

# Libraries whose hash matched their sidecar in this process, by path: the stat of both at
# that time. A library or sidecar that changes on disk changes its stat and is checked again.
_verified: dict[Path, tuple[int, ...]] = {}
# Cache folders (and temporary folders) already swept of stale files in this process.
_swept: set[tuple[str, str]] = set()
# Cache folders whose fallback to the virtual machine has been warned about.
_warned: set[str] = set()


class CacheUnwritableError(SolverError):
    """The cache folder cannot take a new library (no permission, read-only, disk full)."""


def cache_dir() -> Path:
    """The folder compiled solvers are kept in (created if missing)."""
    path = _configured_cache_dir()
    path.mkdir(parents=True, exist_ok=True)
    return path


def _configured_cache_dir() -> Path:
    root = os.environ.get("PINMPC_CACHE_DIR")
    return Path(root) if root else Path.home() / ".cache" / "pinmpc" / "codegen"


def compiler_available() -> bool:
    """Whether a C compiler is on PATH."""
    return shutil.which(os.environ.get("CC", "gcc")) is not None


@functools.lru_cache(maxsize=1)
def _cpu_fingerprint() -> str:
    """The CPU model and instruction-set flags (Linux), else the platform's machine name."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
        keep = [ln for ln in lines if ln.startswith(("model name", "flags"))][:2]
        if keep:
            return "\n".join(keep)
    except OSError:
        pass
    return platform.machine() + platform.processor()


# --- writing: every file reaches the cache through these (tests replace them to fake a full disk)

def _copy_file(src: Path, dst: Path) -> None:
    """Copy the bytes of ``src`` to ``dst``."""
    shutil.copyfile(src, dst)


def _write_text(dst: Path, text: str) -> None:
    """Write ``text`` to ``dst``."""
    dst.write_text(text)


def _write_atomic(target: Path, write: Callable[[Path], None]) -> None:
    """``write`` into ``<target>.<pid>.tmp``, then rename it to ``target``: a reader sees the
    old file, the whole new one, or none. On any failure the temporary file is removed."""
    partial = target.with_name(f"{target.name}.{os.getpid()}.tmp")
    try:
        write(partial)
        os.replace(partial, target)
    except BaseException:
        _unlink(partial)
        raise


def _unlink(path: Path) -> bool:
    """Remove ``path`` if it exists; whether it is gone."""
    try:
        path.unlink(missing_ok=True)
        return True
    except OSError as exc:
        logger.debug("cannot remove %s: %s", path, exc)
        return False


# --- verifying what is loaded

def sidecar_path(library: Path) -> Path:
    """The sidecar of a cached library: ``<name>.so.json``."""
    return library.with_name(library.name + ".json")


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _stat_key(library: Path, st: os.stat_result) -> tuple[int, ...]:
    """What identifies this version of ``library`` and its sidecar (two stat calls)."""
    try:
        side = sidecar_path(library).stat()
    except OSError:
        return ()
    return (st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino,
            side.st_size, side.st_mtime_ns, side.st_ctime_ns, side.st_ino)


def verify_library(library: Path, flags: tuple[str, ...] | None = None) -> str | None:
    """Why the cached ``library`` must not be loaded, or None if it matches its sidecar
    (size, SHA-256 and, if given, the compiler ``flags``). The hash is computed once per
    process for an unchanged file."""
    try:
        st = library.stat()
    except OSError as exc:
        return f"cannot read it ({exc.strerror or exc})"
    key = _stat_key(library, st)
    if key and _verified.get(library) == key:
        return None
    try:
        meta = json.loads(sidecar_path(library).read_text())
    except FileNotFoundError:
        return f"no sidecar {sidecar_path(library).name}: an interrupted write, or an older pinmpc's entry"
    except (OSError, ValueError) as exc:
        return f"unreadable sidecar ({exc})"
    if not isinstance(meta, dict):
        return "unreadable sidecar (not an object)"
    if meta.get("size") != st.st_size:
        return f"{st.st_size} bytes, its sidecar says {meta.get('size')}"
    if flags is not None and meta.get("flags") != list(flags):
        return f"built with flags {meta.get('flags')}, not {list(flags)}"
    try:
        digest = _sha256(library)
    except OSError as exc:
        return f"cannot read it ({exc.strerror or exc})"
    if meta.get("sha256") != digest:
        return "its SHA-256 does not match its sidecar"
    _verified[library] = key
    return None


def discard_library(library: Path) -> bool:
    """Delete a cached library and its sidecar; whether the library is gone."""
    _verified.pop(library, None)
    gone = _unlink(library)
    _unlink(sidecar_path(library))
    return gone


def _install(built: Path, target: Path, flags: tuple[str, ...]) -> None:
    """Copy the freshly built ``built`` into the cache as ``target``, then its sidecar.

    Raises :class:`CacheUnwritableError` (and leaves neither file nor temporary) when a
    write fails."""
    size = built.stat().st_size
    meta = {"size": size, "sha256": _sha256(built), "flags": list(flags), "casadi": ca.__version__}
    try:
        _write_atomic(target, lambda tmp: _copy_file(built, tmp))
        # The sidecar last: its presence says the library before it is complete.
        _write_atomic(sidecar_path(target), lambda tmp: _write_text(tmp, json.dumps(meta, indent=1)))
    except OSError as exc:
        discard_library(target)  # a library without its sidecar would count as damaged
        raise CacheUnwritableError(f"cannot write {target.name} to {target.parent}: "
                                   f"{exc.strerror or exc}") from None
    try:
        st = target.stat()
    except OSError:
        return
    if st.st_size == size:  # what was hashed is what is there: no need to hash it again
        _verified[target] = _stat_key(target, st)


def _check_writable(folder: Path, need_bytes: int) -> None:
    """Raise :class:`CacheUnwritableError` if ``folder`` cannot take a new library:
    checked before gcc runs, so a cache that cannot keep its result costs no compilation."""
    if not os.access(folder, os.W_OK | os.X_OK):
        raise CacheUnwritableError(f"cache folder {folder} is not writable")
    probe = folder / f".write-probe.{os.getpid()}.tmp"
    try:
        os.close(os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600))
    except OSError as exc:
        raise CacheUnwritableError(f"cache folder {folder} is not writable ({exc.strerror or exc})") from None
    finally:
        _unlink(probe)
    try:
        free = shutil.disk_usage(folder).free
    except OSError:
        return
    if free < max(need_bytes, MIN_FREE_BYTES):
        raise CacheUnwritableError(f"cache folder {folder} has {free} bytes free ({os.strerror(errno.ENOSPC)})")


# --- temporaries left behind

def _pid_alive(pid: int) -> bool:
    if pid <= 0:
        return False
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    except (OverflowError, OSError):
        return False
    return True


def _stale(path: os.DirEntry, pid: int | None, now: float) -> bool:
    try:
        age = now - path.stat(follow_symlinks=False).st_mtime
    except OSError:
        return False
    if pid is None:
        return age > STALE_UNOWNED_S
    return age > STALE_AFTER_S and not _pid_alive(pid)


def clean_stale_temporaries(folder: Path | None = None) -> list[Path]:
    """Remove the temporaries of processes that are gone: ``*.tmp`` files in the cache
    ``folder`` (default :func:`cache_dir`) and ``pinmpc_cc_<pid>_*`` / ``pinmpc_gen_<pid>_*``
    build folders in the system's temporary folder, once older than :data:`STALE_AFTER_S`.
    Returns what was removed."""
    folder = cache_dir() if folder is None else folder
    now = time.time()
    removed: list[Path] = []
    try:
        with os.scandir(folder) as entries:
            for entry in entries:
                if not entry.name.endswith(".tmp") or not entry.is_file(follow_symlinks=False):
                    continue
                m = _TMP_FILE_RE.search(entry.name)
                if _stale(entry, int(m.group(1)) if m else None, now) and _unlink(Path(entry.path)):
                    removed.append(Path(entry.path))
    except OSError as exc:
        logger.debug("cannot sweep %s: %s", folder, exc)
    tmp_root = tempfile.gettempdir()
    try:
        with os.scandir(tmp_root) as entries:
            for entry in entries:
                m = _BUILD_DIR_RE.match(entry.name)
                if m and entry.is_dir(follow_symlinks=False) and _stale(entry, int(m.group(1)), now):
                    shutil.rmtree(entry.path, ignore_errors=True)
                    if not os.path.exists(entry.path):
                        removed.append(Path(entry.path))
    except OSError as exc:
        logger.debug("cannot sweep %s: %s", tmp_root, exc)
    if removed:
        logger.info("removed %d temporary file(s) left by stopped builds: %s", len(removed),
                    ", ".join(p.name for p in removed))
    return removed


def _sweep_once(folder: Path) -> None:
    key = (str(folder), tempfile.gettempdir())
    if key not in _swept:
        _swept.add(key)
        clean_stale_temporaries(folder)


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
    (:func:`background_builds_enabled`); once that library is in the cache it is the one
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
        raise CacheUnwritableError(f"cannot create the cache folder {_configured_cache_dir()} "
                                   f"({exc.strerror or exc})") from None
    _sweep_once(folder)
    if not (background and size > BACKGROUND_MIN_BYTES and codegen_background.enabled()):
        return _compile_to(_target(folder, name, units, levels, (), libs), units, levels, (), libs,
                           BuildEvent("start", name, tuple(functions) or (name,), size, len(units), levels))
    extra = SAME_NUMBERS_FLAGS
    optimised = _target(folder, name, units, levels, extra, libs)
    if _cached(optimised, (*levels, *CFLAGS, *extra)):
        return optimised, True
    quick = ("-O0",) * len(units)
    event = BuildEvent("start", name, tuple(functions) or (name,), size, len(units), quick, optimised=optimised.name)
    spec = {"units": units, "name": name, "link": libs, "functions": list(functions), "target": str(optimised),
            "levels": list(levels), "extra": list(extra)}
    path, cached = _compile_to(_target(folder, name, units, quick, extra, libs), units, quick, extra, libs, event,
                               after=lambda: codegen_background.start(spec, optimised))
    if cached:
        codegen_background.start(spec, optimised)
    return path, cached


def _compile_to(target: Path, units: list[str], levels: tuple[str, ...], extra: tuple[str, ...], libs: list[str],
                event: BuildEvent, after: Callable[[], int] | None = None) -> tuple[Path, bool]:
    """``target`` from the cache, or built from ``units`` and installed there; its records
    (:class:`BuildEvent`); ``after``: run once built (e.g. start the background build), its
    result the record's background_pid."""
    flags = (*levels, *CFLAGS, *extra)
    if _cached(target, flags):
        return target, True
    folder = target.parent
    _check_writable(folder, event.source_bytes)
    # A long build is said before it starts (a warning: a library user sees it too).
    build_logger.log(logging.WARNING if event.source_bytes > LONG_COMPILE_SOURCE_BYTES else logging.INFO,
                     "compiling %s, once (cached in %s)", event.describe(), folder, extra={"pinmpc_build": event})
    start = time.perf_counter()
    try:
        tmp_dir = tempfile.TemporaryDirectory(prefix=f"{_BUILD_PREFIX}{os.getpid()}_")
    except OSError as exc:
        raise CacheUnwritableError(f"cannot create a build folder in {tempfile.gettempdir()} "
                                   f"({exc.strerror or exc})") from None
    try:
        with tmp_dir as tmp:
            out = _build(os.environ.get("CC", "gcc"), units, levels, extra, libs, Path(tmp), event.name)
            _install(out, target, flags)
    except BaseException:
        build_logger.info("compiling %s stopped", event.name, extra={"pinmpc_build": replace(
            event, phase="failed", elapsed_s=time.perf_counter() - start)})
        raise
    done = replace(event, phase="done", elapsed_s=time.perf_counter() - start)
    if after is not None:
        done = replace(done, background_pid=after())
    build_logger.info("compiled %s in %.1f s", event.name, done.elapsed_s, extra={"pinmpc_build": done})
    return target, False


def _target(folder: Path, name: str, units: list[str], levels: tuple[str, ...], extra: tuple[str, ...],
            libs: list[str]) -> Path:
    """The cache entry of ``units`` built at ``levels`` (and ``extra`` flags): keyed by the
    sources, flags, linked objects, CasADi's version and the CPU (-march=native objects only
    run on this model; linked objects are named by their own content hash, so their paths
    are enough)."""
    flags = (*levels, *CFLAGS, *extra)
    key = hashlib.sha256(("\f".join(units) + " ".join(flags) + " ".join(libs) + ca.__version__
                          + _cpu_fingerprint()).encode()).hexdigest()[:20]
    return folder / f"{name}_{key}.so"


def _cached(target: Path, flags: tuple[str, ...]) -> bool:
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


def _load_error(exc: Exception, path: Path) -> str:
    """CasADi's many-line load error in one line: the loader's own message for ``path``."""
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    for ln in lines:
        if ln.startswith(f"Error code: {path}:"):
            return ln.removeprefix(f"Error code: {path}:").strip()
    return lines[-1][:200] if lines else type(exc).__name__


def _fallback(reason: str) -> None:
    """One warning per cache folder and process, then quieter notes."""
    folder = str(_configured_cache_dir())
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


def compiled_nlpsol(name: str, solver: str, nlp: dict[str, Any], options: dict[str, Any]) -> tuple[ca.Function, dict]:
    """``casadi.nlpsol`` whose NLP functions run as compiled C (cached on disk).

    Returns the solver and build info {generate_s, compile_s, cached, path, compiled,
    source_bytes[, reason]}: the symbolic solver (compiled False and the reason) when the C
    is too large or the cache cannot take it.
    """
    start = time.perf_counter()
    symbolic = ca.nlpsol(name, solver, nlp, options)
    c_name = f"{name}_nlp.c"
    try:
        with tempfile.TemporaryDirectory(prefix=f"{_GENERATE_PREFIX}{os.getpid()}_") as tmp:
            cwd = os.getcwd()
            os.chdir(tmp)  # generate_dependencies writes into the working directory
            try:
                symbolic.generate_dependencies(c_name)
            finally:
                os.chdir(cwd)
            source = (Path(tmp) / c_name).read_text()
    except OSError as exc:
        reason = f"cannot generate C in {tempfile.gettempdir()} ({exc.strerror or exc})"
        _fallback(reason)
        return symbolic, {"generate_s": time.perf_counter() - start, "compile_s": 0.0, "cached": False,
                          "path": None, "compiled": False, "source_bytes": 0, "reason": reason}
    generated = time.perf_counter()
    if len(source) > MAX_SOURCE_BYTES:
        logger.info("%s: generated C is %.1f MB, not compiled", name, len(source) / 1e6)
        return symbolic, {"generate_s": generated - start, "compile_s": 0.0, "cached": False, "path": None,
                          "compiled": False, "source_bytes": len(source),
                          "reason": f"generated C too large ({len(source) / 1e6:.1f} MB)"}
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
    :func:`mpc.policy.state_jacobian`), with the signature of ``f.jacobian()``; default
    CasADi's AD of f. A large source is split into translation units compiled at once
    (:func:`generated_units`). Returns the external Function and build info {generate_s,
    compile_s, cached, path, compiled, source_bytes, units[, reason]}; ``f`` itself, with
    compiled False and the reason, when the cache cannot take the library.
    """
    if not compiler_available():
        raise SolverError("compiled_function needs a C compiler (gcc, or $CC)")
    start = time.perf_counter()
    jac = f.jacobian() if jacobian is None else jacobian_like(f, jacobian)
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
