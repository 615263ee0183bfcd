"""Compile CasADi solvers' functions to C once, cache the shared object on disk.

``compiled_nlpsol`` generates the C code of an NLP solver's functions (objective,
constraints, their derivatives and the Hessian of the Lagrangian), compiles it with gcc
and loads it back. ``compiled_function`` does the same for one function and its Jacobian
(e.g. a robot's dynamics ẋ = f(x, u)), loaded as a ``casadi.external`` that symbolic
expressions call: its C size does not grow with the number of shooting intervals. The
cache key is the SHA-256 of the generated source and the flags, so a changed model,
problem or CasADi version compiles anew and a repeated one loads at once. Cache folder: ``$PINMPC_CACHE_DIR`` or ``~/.cache/pinmpc/codegen``.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import os
import platform
import shutil
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

import casadi as ca

from .exceptions import SolverError

logger = logging.getLogger(__name__)

CFLAGS = ("-fPIC", "-shared", "-march=native")
# -O2 with the host's vector instructions makes small NLPs' functions (the arm's) markedly
# faster than -O1; on large sources -O2 costs minutes of gcc, so -O1 there.
O2_MAX_SOURCE_BYTES = 2_000_000
# Above this size gcc takes minutes (UR5's exact-Hessian RK4 NLP is ~21 MB of C):
# such solvers stay on CasADi's virtual machine.
MAX_SOURCE_BYTES = 4_000_000
# Sources above this size take gcc tens of seconds (e.g. the 6-PGK's reduced dynamics): warn first.
LONG_COMPILE_SOURCE_BYTES = 1_000_000


def cache_dir() -> Path:
    """The folder compiled solvers are kept in."""
    root = os.environ.get("PINMPC_CACHE_DIR")
    path = Path(root) if root else Path.home() / ".cache" / "pinmpc" / "codegen"
    path.mkdir(parents=True, exist_ok=True)
    return path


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


def compile_shared_object(source: str, name: str, *, link: tuple[str | Path, ...] = ()) -> tuple[Path, bool]:
    """Compile C ``source`` to a cached shared object; returns (path, was_cached).

    ``link``: shared objects (absolute paths, e.g. from :func:`compiled_function`) whose
    functions the source calls; the result loads them from there (rpath).
    """
    cc = os.environ.get("CC", "gcc")
    libs = [str(Path(lib).resolve()) for lib in link]
    flags = ("-O2" if len(source) <= O2_MAX_SOURCE_BYTES else "-O1", *CFLAGS)
    # -march=native objects only run on this CPU model: it is part of the key. Linked
    # objects are named by their own content hash, so their paths are enough.
    key = hashlib.sha256((source + " ".join(flags) + " ".join(libs) + ca.__version__
                          + _cpu_fingerprint()).encode()).hexdigest()[:20]
    target = cache_dir() / f"{name}_{key}.so"
    if target.is_file():
        return target, True
    if len(source) > LONG_COMPILE_SOURCE_BYTES:  # say so before a silent minute of gcc
        logger.warning("compiling %s (%.1f MB of C, %s, once; cached in %s): this can take a minute", name,
                       len(source) / 1e6, flags[0], target.parent)
    with tempfile.TemporaryDirectory(prefix="pinmpc_cc_") as tmp:
        c_file = Path(tmp) / f"{name}.c"
        c_file.write_text(source)
        out = Path(tmp) / f"{name}.so"
        rpaths = [f"-Wl,-rpath,{Path(lib).parent}" for lib in libs]
        proc = subprocess.run([cc, *flags, str(c_file), "-o", str(out), *libs, *rpaths, "-lm"], capture_output=True,
                              text=True)
        if proc.returncode != 0:
            raise SolverError(f"compiling {name} with {cc} failed: {proc.stderr.strip()[:500]}")
        # Atomic move: concurrent processes never load a half-written file.
        partial = target.with_suffix(f".{os.getpid()}.tmp")
        shutil.copyfile(out, partial)
        os.replace(partial, target)
    return target, False


def compiled_nlpsol(name: str, solver: str, nlp: dict[str, Any], options: dict[str, Any]) -> tuple[ca.Function, dict]:
    """``casadi.nlpsol`` whose NLP functions run as compiled C (cached on disk).

    Returns the solver and build info {generate_s, compile_s, cached, path}.
    """
    start = time.perf_counter()
    symbolic = ca.nlpsol(name, solver, nlp, options)
    with tempfile.TemporaryDirectory(prefix="pinmpc_gen_") as tmp:
        c_name = f"{name}_nlp.c"
        cwd = os.getcwd()
        os.chdir(tmp)  # generate_dependencies writes into the working directory
        try:
            symbolic.generate_dependencies(c_name)
        finally:
            os.chdir(cwd)
        source = (Path(tmp) / c_name).read_text()
    generated = time.perf_counter()
    if len(source) > MAX_SOURCE_BYTES:
        logger.info("%s: generated C is %.1f MB, not compiled", name, len(source) / 1e6)
        return symbolic, {"generate_s": generated - start, "compile_s": 0.0, "cached": False, "path": None,
                          "compiled": False, "source_bytes": len(source)}
    so_path, cached = compile_shared_object(source, f"{name}_nlp")
    compiled = time.perf_counter()
    fast = ca.nlpsol(name, solver, str(so_path), options)
    info = {
        "generate_s": generated - start,
        "compile_s": compiled - generated,
        "cached": cached,
        "path": str(so_path),
        "compiled": True,
        "source_bytes": len(source),
    }
    logger.info("%s: generated in %.2f s, %s in %.2f s", name, info["generate_s"],
                "loaded from cache" if cached else "compiled", info["compile_s"])
    return fast, info


def compiled_function(f: ca.Function) -> tuple[ca.Function, dict]:
    """``f`` (and its Jacobian, ``jac_<name>``) as compiled C, cached on disk, loaded with
    ``casadi.external``: MX expressions that call it get compiled first derivatives from
    CasADi's AD (no second derivatives: a Hessian through it is not available).

    Returns the external Function and build info {generate_s, compile_s, cached, path,
    source_bytes}.
    """
    if not compiler_available():
        raise SolverError("compiled_function needs a C compiler (gcc, or $CC)")
    start = time.perf_counter()
    gen = ca.CodeGenerator(f"{f.name()}_ext", {"with_header": False})
    gen.add(f)
    gen.add(f.jacobian())  # named jac_<name>: casadi.external finds it by that name
    source = gen.dump()
    generated = time.perf_counter()
    so_path, cached = compile_shared_object(source, f"{f.name()}_ext")
    compiled = time.perf_counter()
    info = {"generate_s": generated - start, "compile_s": compiled - generated, "cached": cached,
            "path": str(so_path), "source_bytes": len(source)}
    logger.info("%s: %.1f MB of C %s in %.2f s", f.name(), len(source) / 1e6,
                "loaded from cache" if cached else "compiled", info["compile_s"])
    return ca.external(f.name(), str(so_path)), info
