"""Fault injection into the compiled-code cache (mpc.codegen.build): damaged entries, an
unwritable cache, a killed compilation, a full disk.

Each test has its own ``PINMPC_CACHE_DIR`` and temporary folder and compiles a tiny CasADi
function (gcc well under a second). A full disk and, under root (where chmod does not stop
writes), an unwritable folder are simulated by replacing the writer or ``os.access``.
"""

from __future__ import annotations

import errno
import json
import logging
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from mpc import codegen
from mpc.codegen import cache as codegen_cache
from mpc.codegen import compiled_function, compiled_nlpsol
from mpc.exceptions import SolverError

pytestmark = pytest.mark.skipif(not codegen.compiler_available(), reason="needs a C compiler")

REPO = Path(__file__).resolve().parents[3]
X = [1.0, 2.0]
EXPECTED = [np.sin(1.0) * 1.0, np.sin(2.0) * 1.0]

# The child's program: compile (or load) the tiny function and print its value.
CHILD = textwrap.dedent("""
    import casadi as ca
    from mpc.codegen.build import compiled_function
    x = ca.SX.sym("x", 2)
    fc, info = compiled_function(ca.Function("tiny", [x], [ca.sin(x) * x[0]]))
    print(fc([1.0, 2.0]).full().ravel().tolist(), info["cached"])
""")


def tiny() -> ca.Function:
    x = ca.SX.sym("x", 2)
    return ca.Function("tiny", [x], [ca.sin(x) * x[0]])


@pytest.fixture
def cache(tmp_path, monkeypatch) -> Path:
    """An empty cache folder and a private temporary folder (build folders go there)."""
    folder, tmp = tmp_path / "cache", tmp_path / "tmp"
    tmp.mkdir()
    monkeypatch.setenv("PINMPC_CACHE_DIR", str(folder))
    monkeypatch.setenv("TMPDIR", str(tmp))
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    monkeypatch.delenv("CC", raising=False)
    return folder


def child_env(cache: Path, **extra: str) -> dict[str, str]:
    env = dict(os.environ, PYTHONPATH=str(REPO), OPENBLAS_NUM_THREADS="1", **extra)
    env["PINMPC_CACHE_DIR"] = str(cache)
    return env


def built(cache: Path) -> Path:
    """Compile the tiny function into ``cache``; the library's path."""
    fc, info = compiled_function(tiny())
    np.testing.assert_allclose(fc(X).full().ravel(), EXPECTED)
    assert info.get("compiled", True) and not info["cached"]
    return Path(info["path"])


def damage(lib: Path, data: bytes) -> None:
    """Replace ``lib`` by ``data`` as a new file: this process may still have the old one
    mapped (a write in place would change the code under it)."""
    tmp = lib.with_name("damaged.bin")
    tmp.write_bytes(data)
    os.replace(tmp, lib)


def built_in_child(cache: Path) -> Path:
    """Compile the tiny function into ``cache`` in another process (this one never loads it)."""
    child = subprocess.run([sys.executable, "-c", CHILD], env=child_env(cache), capture_output=True, text=True,
                           check=False, timeout=900)
    assert child.returncode == 0, child.stderr[-500:]
    (lib,) = cache.glob("tiny_ext_*.so")
    return lib


def loads_again(lib: Path, caplog) -> dict:
    """Load the tiny function after ``lib`` was damaged: rebuilt, with a warning naming it."""
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="mpc.codegen"):
        fc, info = compiled_function(tiny())
    np.testing.assert_allclose(fc(X).full().ravel(), EXPECTED)
    assert info.get("compiled", True) and not info["cached"] and info["path"] == str(lib)
    assert any("damaged" in r.getMessage() and lib.name in r.getMessage() for r in caplog.records)
    assert codegen.verify_library(lib) is None  # whole again, with a matching sidecar
    return info


def leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir()) if folder.exists() else []


def test_truncated_library_is_rebuilt_without_crashing(cache, caplog):
    # Before: dlopen of a truncated ELF reads past its end, SIGBUS (exit 135), on every run.
    lib = built(cache)
    whole = lib.read_bytes()
    damage(lib, whole[: len(whole) // 4])
    child = subprocess.run([sys.executable, "-c", CHILD], env=child_env(cache), capture_output=True, text=True,
                           check=False, timeout=900)
    assert child.returncode == 0, f"exit {child.returncode}: {child.stderr[-500:]}"
    assert "damaged" in child.stderr and lib.name in child.stderr
    value, cached = child.stdout.strip().rsplit(" ", 1)
    np.testing.assert_allclose(json.loads(value), EXPECTED)
    assert cached == "False"
    assert lib.read_bytes() == whole  # healed for the next run
    damage(lib, whole[: len(whole) // 2])  # and in this process, after the check
    loads_again(lib, caplog)


def test_zero_length_library_is_rebuilt(cache, caplog):
    # Before: a 30-line CasADi load error on every run, the file never replaced.
    lib = built(cache)
    damage(lib, b"")
    loads_again(lib, caplog)


def test_garbage_library_of_the_right_size_is_rebuilt(cache, caplog):
    # Same size as the sidecar says: only the hash can tell.
    lib = built(cache)
    damage(lib, np.random.default_rng(0).bytes(lib.stat().st_size))
    loads_again(lib, caplog)


def test_missing_or_unreadable_sidecar_means_damaged(cache, caplog):
    lib = built(cache)
    codegen.sidecar_path(lib).unlink()
    loads_again(lib, caplog)
    codegen.sidecar_path(lib).write_text("{not json")
    loads_again(lib, caplog)


def test_a_verified_entry_is_hashed_once_per_process(cache, monkeypatch):
    lib = built(cache)
    calls: list[Path] = []
    real = codegen_cache._sha256
    monkeypatch.setattr(codegen_cache, "_sha256", lambda p: calls.append(p) or real(p))
    codegen_cache._verified.clear()  # as a new process
    for _ in range(3):
        _, info = compiled_function(tiny())
        assert info["cached"]
    assert calls == [lib]


def test_load_failure_after_the_check_rebuilds_once_then_one_line_error(cache, caplog):
    # A library whose sidecar matches but that does not load (e.g. written whole by a
    # broken tool): rebuilt once; if the rebuilt one fails too, one line, SolverError.
    lib = built_in_child(cache)  # not loaded here: a loaded library is found again by its name
    junk = b"\0" * 64
    damage(lib, junk)
    codegen.sidecar_path(lib).write_text(json.dumps({"size": len(junk), "sha256": codegen_cache._sha256(lib),
                                                     "flags": ["-O2", *codegen.CFLAGS]}))
    with caplog.at_level(logging.WARNING, logger="mpc.codegen"):
        fc, info = compiled_function(tiny())
    np.testing.assert_allclose(fc(X).full().ravel(), EXPECTED)
    assert not info["cached"] and any("cannot load" in r.getMessage() for r in caplog.records)

    def never(path: str):
        raise RuntimeError(f"line one\n  Error code: {path}: invalid ELF header\nline three")

    source = "double pinmpc_fault_probe(double x) { return 2.0 * x; }\n"
    with pytest.raises(SolverError, match="invalid ELF header") as err:
        codegen.load_compiled(source, "probe", never)
    assert "\n" not in str(err.value)


def unwritable(cache: Path, monkeypatch) -> None:
    """Make ``cache`` unwritable: chmod, and under root (which chmod does not stop) a
    write-permission check that says no."""
    cache.mkdir(parents=True, exist_ok=True)
    os.chmod(cache, 0o500)
    if os.access(cache, os.W_OK):
        real = os.access

        def access(path, mode, *args, **kwargs):
            if mode & os.W_OK and Path(path).resolve() == cache.resolve():
                return False
            return real(path, mode, *args, **kwargs)

        monkeypatch.setattr(os, "access", access)


def no_gcc(monkeypatch) -> list:
    """Record compiler runs (none is expected)."""
    runs: list = []
    real = subprocess.run
    monkeypatch.setattr(subprocess, "run", lambda *a, **k: runs.append(a) or real(*a, **k))
    return runs


def test_unwritable_cache_falls_back_to_the_vm_with_one_warning(cache, monkeypatch, caplog):
    # Before: gcc ran, then PermissionError from the copy into the cache; no fallback.
    unwritable(cache, monkeypatch)
    runs = no_gcc(monkeypatch)
    f = tiny()
    try:
        with caplog.at_level(logging.WARNING, logger="mpc.codegen"):
            fc, info = compiled_function(f)
            fc2, info2 = compiled_function(f)
            x = ca.MX.sym("x", 2)
            solver, nlp_info = compiled_nlpsol("fault_nlp", "ipopt", {"x": x, "f": ca.sumsqr(x - 1)},
                                               {"print_time": False, "ipopt.print_level": 0})
    finally:
        os.chmod(cache, 0o700)
    assert fc is f and fc2 is f  # the caller's VM path: its own symbolic function
    np.testing.assert_allclose(fc(X).full().ravel(), EXPECTED)
    for i in (info, info2, nlp_info):
        assert i["compiled"] is False and i["path"] is None and "not writable" in i["reason"]
    np.testing.assert_allclose(solver(x0=[0, 0])["x"].full().ravel(), [1, 1], atol=1e-6)
    assert runs == []  # checked before gcc
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and "virtual machine" in warnings[0].getMessage()
    assert leftovers(cache) == []


def test_unwritable_cache_gives_the_rti_its_vm_functions(cache, monkeypatch):
    from mpc.presets.problems import seed_mpc_problem
    from mpc.rti.functions import compiled_rti_functions
    from toolkit.robot import load_robot

    pb = seed_mpc_problem(load_robot("planar_2dof"), horizon=0.3, sampling=0.1, integrator="euler")
    unwritable(cache, monkeypatch)
    try:
        funs, info = compiled_rti_functions(pb)
    finally:
        os.chmod(cache, 0o700)
    assert info["compiled"] is False and "not writable" in info["reason"]
    assert funs and not any(f.is_a("External") for f in funs.values())


def test_cache_folder_that_cannot_be_created_falls_back(tmp_path, monkeypatch, caplog):
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv("PINMPC_CACHE_DIR", str(blocker / "cache"))  # under a regular file
    f = tiny()
    with caplog.at_level(logging.WARNING, logger="mpc.codegen"):
        fc, info = compiled_function(f)
    assert fc is f and info["compiled"] is False and "cannot create the cache folder" in info["reason"]


def enospc_after_half(src, dst, *args, **kwargs):
    """A copy onto a full disk: half the bytes land, then ENOSPC."""
    data = Path(src).read_bytes()
    Path(dst).write_bytes(data[: len(data) // 2])
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(dst))


def test_full_disk_while_copying_the_library_leaves_nothing(cache, monkeypatch, caplog):
    # Before: the OSError escaped and the partial *.<pid>.tmp stayed in the cache for good.
    f = tiny()
    with monkeypatch.context() as m, caplog.at_level(logging.WARNING, logger="mpc.codegen"):
        m.setattr(shutil, "copyfile", enospc_after_half)
        fc, info = compiled_function(f)
    assert fc is f and info["compiled"] is False and "No space left" in info["reason"]
    assert leftovers(cache) == []
    assert [r.levelno for r in caplog.records].count(logging.WARNING) == 1
    lib = built(cache)  # space is back: the next build succeeds and is kept
    assert leftovers(cache) == sorted([lib.name, codegen.sidecar_path(lib).name])


def test_full_disk_while_writing_the_sidecar_leaves_nothing(cache, monkeypatch):
    def full(dst, text):
        Path(dst).write_text(text[:3])
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(dst))

    monkeypatch.setattr(codegen_cache, "_write_text", full, raising=False)
    f = tiny()
    fc, info = compiled_function(f)
    assert fc is f and info.get("compiled") is False and "No space left" in info["reason"]
    assert leftovers(cache) == []  # not even the complete library: without its sidecar it is no entry


def test_nearly_full_disk_is_refused_before_gcc(cache, monkeypatch):
    runs = no_gcc(monkeypatch)
    real = shutil.disk_usage
    monkeypatch.setattr(shutil, "disk_usage", lambda p: real(p)._replace(free=1000))
    _, info = compiled_function(tiny())
    assert info.get("compiled") is False and "bytes free" in info["reason"] and runs == []


def dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def age(path: Path, seconds: float = 120.0) -> None:
    t = time.time() - seconds
    os.utime(path, (t, t))


def test_killed_compile_is_cleaned_up_on_the_next_run(cache, tmp_path):
    # Before: SIGKILL during gcc left its build folder (C source, object) in /tmp for good.
    slow_cc = tmp_path / "slow_cc"
    marker = tmp_path / "cc_started"
    slow_cc.write_text(f"#!/bin/sh\ntouch {marker}\nexec sleep 3600\n")  # until killed, however late
    slow_cc.chmod(0o755)
    tmp = Path(tempfile.gettempdir())
    child = subprocess.Popen([sys.executable, "-c", CHILD], env=child_env(cache, CC=str(slow_cc)),
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    try:
        while not marker.exists():  # until the (fake) compiler runs; a child that dies first fails here
            assert child.poll() is None, child.stderr.read().decode()[-500:]
            time.sleep(0.05)
    finally:
        os.killpg(child.pid, signal.SIGKILL)
        child.wait()
    left = [p for p in tmp.iterdir() if p.name.startswith("pinmpc_cc_")]
    assert left and any(p.suffix == ".c" for p in left[0].iterdir())
    fresh = tmp / f"pinmpc_cc_{dead_pid()}_fresh"  # a dead process's, but under a minute old: kept
    fresh.mkdir()
    for p in left:
        age(p)
    lib = built(cache)  # the next run: cleans up, then compiles
    assert [p.name for p in tmp.iterdir() if p.name.startswith("pinmpc_cc_")] == [fresh.name]
    assert leftovers(cache) == sorted([lib.name, codegen.sidecar_path(lib).name])


def test_stale_temporary_files_in_the_cache_are_removed(cache):
    cache.mkdir()
    dead, mine = dead_pid(), os.getpid()
    stale = cache / f"tiny_ext_0123.so.{dead}.tmp"
    running = cache / f"tiny_ext_4567.so.{mine}.tmp"  # a live process's: kept whatever its age
    recent = cache / f"tiny_ext_89ab.so.json.{dead}.tmp"  # too recent to be sure: kept
    for p in (stale, running, recent):
        p.write_bytes(b"partial")
    age(stale)
    age(running)
    built(cache)
    assert not stale.exists() and running.exists() and recent.exists()
