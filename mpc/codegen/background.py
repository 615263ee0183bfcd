"""Background builds: a very large source optimised by a detached, lower-priority process.

:func:`mpc.codegen.build.compile_shared_object` builds such a source at -O0 for the run at hand
and hands its optimised build to :func:`start`, which runs :func:`main` in a new session
(a Ctrl-C of the run does not stop it) at nice 10, the spec on its standard input. A lock
file ``<library>.building`` holds the builder's pid: one builder per library, a dead one's
lock ignored. The library reaches the cache the usual way (sidecar, atomic rename), and the
next build of the same source finds it there.
"""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

from mpc.codegen.cache import pid_alive, unlink, write_atomic
from mpc.codegen.gcc import compile_to
from mpc.codegen.units import BuildEvent

__all__ = ["BACKGROUND_ENV", "enabled", "main", "start"]

logger = logging.getLogger(__name__)

#: ``PINMPC_BACKGROUND_BUILDS=0`` compiles every source in the foreground.
BACKGROUND_ENV = "PINMPC_BACKGROUND_BUILDS"


def enabled() -> bool:
    """Whether long builds may go to a background process (not when
    ``$PINMPC_BACKGROUND_BUILDS`` is 0, false, no or off)."""
    return os.environ.get(BACKGROUND_ENV, "1").strip().lower() not in ("0", "false", "no", "off")


def _lock_path(target: Path) -> Path:
    return target.with_name(target.name + ".building")


def _building_pid(target: Path) -> int | None:
    """The pid of a live process building ``target`` (its lock file), else None (a dead
    one's lock is removed)."""
    lock = _lock_path(target)
    try:
        pid = int(lock.read_text().strip() or 0)
    except (OSError, ValueError):
        return None
    if pid_alive(pid):
        return pid
    unlink(lock)
    return None


def start(spec: dict[str, Any], target: Path) -> int:
    """Start (or find) the process that builds ``target`` from ``spec`` (units, name, link,
    functions, levels, extra flags); its pid (0 if it could not start). It runs
    :func:`main` in its own session (a Ctrl-C of this run does not stop it), niced, with the
    spec on its stdin."""
    pid = _building_pid(target)
    if pid is not None:
        return pid
    package_root = str(Path(__file__).resolve().parents[2])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([package_root, os.environ.get("PYTHONPATH", "")]),
               OPENBLAS_NUM_THREADS="1")
    # The child reads the spec, forks the builder (not our child: nothing to reap or to
    # warn about when this process ends), prints its pid and exits.
    proc = subprocess.run([sys.executable, "-c", "from mpc.codegen.background import main; main()"],
                          input=json.dumps(spec).encode(), stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                          env=env, start_new_session=True, close_fds=True, check=False, timeout=120)
    try:
        pid = int(proc.stdout.decode().split()[-1])
    except (IndexError, ValueError):
        logger.warning("the background build of %s did not start (exit code %s)", target.name, proc.returncode)
        return 0
    try:  # the lock names its builder from now on: a second call finds it
        write_atomic(_lock_path(target), lambda tmp: tmp.write_text(str(pid)))
    except OSError as exc:
        logger.debug("cannot write the lock of %s: %s", target.name, exc)
    return pid


def main() -> None:
    """The background build: the spec on stdin; a forked builder (its pid on stdout) builds
    it at low priority, guarded by ``<target>.building`` (the builder's pid: one builder per
    library; a dead builder's lock is ignored)."""
    spec = json.loads(sys.stdin.buffer.read())
    builder = os.fork()
    if builder:  # the starter reads the builder's pid from this pipe
        os.write(1, f"{builder}\n".encode())
        os._exit(0)
    os.nice(10)
    for fd in (0, 1):  # the starter reads our stdout to its end: let go of it
        os.dup2(os.open(os.devnull, os.O_RDWR), fd)
    target = Path(spec["target"])
    holder = _building_pid(target)
    if holder is not None and holder != os.getpid():
        return  # another process builds it
    lock = _lock_path(target)
    write_atomic(lock, lambda tmp: tmp.write_text(str(os.getpid())))
    units, levels = spec["units"], tuple(spec["levels"])
    try:
        compile_to(target, units, levels, tuple(spec["extra"]), spec["link"],
                    BuildEvent("start", spec["name"], tuple(spec["functions"]), sum(len(u) for u in units),
                               len(units), levels))
    finally:
        if _building_pid(target) == os.getpid():
            unlink(lock)
