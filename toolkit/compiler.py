"""The C compiler as a child that Ctrl-C stops: gcc in its own process group.

CasADi's JIT runs the compiler through ``system()``, which ignores SIGINT in the caller
while the child runs: the user's first Ctrl-C is lost. Here gcc runs in its own session
(the terminal's SIGINT reaches Python only), and an interrupt, or any other exception,
kills the driver and its cc1/as/ld children together before it propagates.
:func:`run_compilers` runs several command lines at once (at most ``jobs``), e.g. the
translation units of one library that :func:`build_library` compiles and links.
"""

from __future__ import annotations

import os
import signal
import subprocess
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import IO

__all__ = ["MAX_JOBS", "build_library", "run_compiler", "run_compilers"]

#: Compiler processes at once: a large generated source takes gcc up to ~4.5 GB.
MAX_JOBS = 2
_POLL_S = 0.02


def _kill(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except OSError:
        pass
    proc.wait()


def _compiler_env(cmd: Sequence[str]) -> dict[str, str] | None:
    """The compiler's environment: its temporary files (``TMPDIR``) beside its output (``-o``),
    in the caller's build folder, so that a compiler killed with its children leaves none
    behind in the system's folder."""
    if "-o" not in cmd[:-1]:
        return None
    return dict(os.environ, TMPDIR=str(Path(cmd[cmd.index("-o") + 1]).resolve().parent))


def run_compiler(cmd: list[str]) -> subprocess.CompletedProcess:
    """Run ``cmd`` (a compiler command line) to completion, capturing its output."""
    return run_compilers([cmd])[0]


def run_compilers(cmds: Sequence[list[str]], jobs: int = MAX_JOBS) -> list[subprocess.CompletedProcess]:
    """Run the command lines ``cmds``, at most ``jobs`` at once, each to completion; their
    results in order. Output goes to temporary files (no pipe to drain while others run).
    On an exception (Ctrl-C) every running one is killed with its children first."""
    results: list[subprocess.CompletedProcess | None] = [None] * len(cmds)
    running: dict[int, tuple[subprocess.Popen, IO[str], IO[str]]] = {}
    pending = list(range(len(cmds)))
    try:
        while pending or running:
            while pending and len(running) < max(1, jobs):
                i = pending.pop(0)
                out, err = tempfile.TemporaryFile("w+"), tempfile.TemporaryFile("w+")
                proc = subprocess.Popen(cmds[i], stdout=out, stderr=err, text=True, start_new_session=True,
                                        env=_compiler_env(cmds[i]))
                running[i] = (proc, out, err)
            done = [i for i, (proc, _, _) in running.items() if proc.poll() is not None]
            if not done:  # poll: os.wait() would reap children that are not ours
                time.sleep(_POLL_S)
                continue
            for i in done:
                proc, out, err = running.pop(i)
                out.seek(0)
                err.seek(0)
                results[i] = subprocess.CompletedProcess(cmds[i], proc.returncode, out.read(), err.read())
                out.close()
                err.close()
    except BaseException:
        for proc, out, err in running.values():
            _kill(proc)
            out.close()
            err.close()
        raise
    return [r for r in results if r is not None]


def build_library(cc: str, c_files: Sequence[Path], levels: Sequence[str], flags: Sequence[str], out: Path,
                  libs: Sequence[str] = ()) -> subprocess.CompletedProcess | None:
    """Compile ``c_files`` (each at its own -O level of ``levels``, with ``flags``, which hold
    ``-shared``) into the shared library ``out``, linked to ``libs`` (found there at run time:
    rpath). One file: one gcc command; several: their objects at once
    (:func:`run_compilers`), then the link. Returns the first failed command, or None."""
    tail = [*libs, *[f"-Wl,-rpath,{Path(lib).parent}" for lib in libs], "-lm"]
    if len(c_files) == 1:
        proc = run_compiler([cc, levels[0], *flags, str(c_files[0]), "-o", str(out), *tail])
        return proc if proc.returncode else None
    objects = [c.with_suffix(".o") for c in c_files]
    compile_flags = [f for f in flags if f != "-shared" and not f.startswith("-Wl,")]  # link flags: the link only
    procs = run_compilers([[cc, level, *compile_flags, "-c", str(c), "-o", str(o)]
                           for level, c, o in zip(levels, c_files, objects)])
    failed = next((p for p in procs if p.returncode), None)
    if failed is not None:
        return failed
    proc = run_compiler([cc, *flags, *map(str, objects), "-o", str(out), *tail])
    return proc if proc.returncode else None
