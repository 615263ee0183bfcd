"""The on-disk cache of compiled libraries: its folder, whole-file writes, verification
against each library's sidecar, and the removal of what stopped builds left behind.

Each library ``<name>.so`` has a sidecar ``<name>.so.json`` (size, SHA-256, flags) written
after the library is complete; both are written to a temporary file and renamed into
place, so a reader sees a whole file or none. Before a library is loaded its size and hash
are checked against the sidecar: a truncated file would kill the process with SIGBUS inside
dlopen, a zero-length or garbage one would fail to load on every run. Temporary build
folders and files carry the pid of the process that made them; the first compilation of a
process removes those whose process is gone (a SIGKILL during gcc, a full disk during a copy).
Cache folder: ``$PINMPC_CACHE_DIR`` or ``~/.cache/pinmpc/codegen``.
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
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import casadi as ca

from mpc.exceptions import SolverError

__all__ = ["BUILD_PREFIX", "GENERATE_PREFIX", "MIN_FREE_BYTES", "STALE_AFTER_S", "STALE_UNOWNED_S",
           "CacheUnwritableError", "cache_dir", "check_writable", "clean_stale_temporaries", "configured_cache_dir",
           "cpu_fingerprint", "discard_library", "install_library", "pid_alive", "sidecar_path", "sweep_once",
           "unlink", "verify_library", "write_atomic"]

logger = logging.getLogger(__name__)

#: Temporaries of a dead process are removed only once they are this old (seconds): a pid
#: from another host or container sharing the folder cannot be checked.
STALE_AFTER_S = 60.0
#: Temporaries without a pid (none of this module's) are removed after this many seconds.
STALE_UNOWNED_S = 3600.0
#: Below this much free space (or the source's size, if larger) a build is not attempted.
MIN_FREE_BYTES = 1 << 20

#: Name prefixes of the temporary folders of gcc runs and of code generation (pid follows).
BUILD_PREFIX = "pinmpc_cc_"
GENERATE_PREFIX = "pinmpc_gen_"
_BUILD_DIR_RE = re.compile(rf"^(?:{BUILD_PREFIX}|{GENERATE_PREFIX})(\d+)_")
_TMP_FILE_RE = re.compile(r"\.(\d+)\.tmp$")

# Libraries whose hash matched their sidecar in this process, by path: the stat of both at
# that time. A library or sidecar that changes on disk changes its stat and is checked again.
_verified: dict[Path, tuple[int, ...]] = {}
# Cache folders (and temporary folders) already swept of stale files in this process.
_swept: set[tuple[str, str]] = set()


class CacheUnwritableError(SolverError):
    """The cache folder cannot take a new library (no permission, read-only, disk full)."""


def cache_dir() -> Path:
    """The folder compiled solvers are kept in (created if missing)."""
    path = configured_cache_dir()
    path.mkdir(parents=True, exist_ok=True)
    return path


def configured_cache_dir() -> Path:
    root = os.environ.get("PINMPC_CACHE_DIR")
    return Path(root) if root else Path.home() / ".cache" / "pinmpc" / "codegen"


@functools.lru_cache(maxsize=1)
def cpu_fingerprint() -> str:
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


def write_atomic(target: Path, write: Callable[[Path], None]) -> None:
    """``write`` into ``<target>.<pid>.tmp``, then rename it to ``target``: a reader sees the
    old file, the whole new one, or none. On any failure the temporary file is removed."""
    partial = target.with_name(f"{target.name}.{os.getpid()}.tmp")
    try:
        write(partial)
        os.replace(partial, target)
    except BaseException:
        unlink(partial)
        raise


def unlink(path: Path) -> bool:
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
    gone = unlink(library)
    unlink(sidecar_path(library))
    return gone


def install_library(built: Path, target: Path, flags: tuple[str, ...]) -> None:
    """Copy the freshly built ``built`` into the cache as ``target``, then its sidecar.

    Raises :class:`CacheUnwritableError` (and leaves neither file nor temporary) when a
    write fails."""
    size = built.stat().st_size
    meta = {"size": size, "sha256": _sha256(built), "flags": list(flags), "casadi": ca.__version__}
    try:
        write_atomic(target, lambda tmp: _copy_file(built, tmp))
        # The sidecar last: its presence says the library before it is complete.
        write_atomic(sidecar_path(target), lambda tmp: _write_text(tmp, json.dumps(meta, indent=1)))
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


def check_writable(folder: Path, need_bytes: int) -> None:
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
        unlink(probe)
    try:
        free = shutil.disk_usage(folder).free
    except OSError:
        return
    if free < max(need_bytes, MIN_FREE_BYTES):
        raise CacheUnwritableError(f"cache folder {folder} has {free} bytes free ({os.strerror(errno.ENOSPC)})")


# --- temporaries left behind

def pid_alive(pid: int) -> bool:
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
    return age > STALE_AFTER_S and not pid_alive(pid)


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
                if _stale(entry, int(m.group(1)) if m else None, now) and unlink(Path(entry.path)):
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


def sweep_once(folder: Path) -> None:
    key = (str(folder), tempfile.gettempdir())
    if key not in _swept:
        _swept.add(key)
        clean_stale_temporaries(folder)
