"""Ctrl-C on the ``pinmpc`` command: exit 130 and one line, during a build, a solve and a
closed loop, with no partial output and no compiler left running."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from toolkit import interrupts

PINMPC = str(Path(sys.executable).with_name("pinmpc"))
pytestmark = pytest.mark.slow


def _interrupt(args, after_s, tmp_path, env_extra=None):
    """Start the command, send SIGINT after ``after_s``, return (code, stderr, seconds to exit)."""
    import os

    env = dict(os.environ, **(env_extra or {}))
    # A terminal's Ctrl-C: SIGINT with its default disposition (a test runner may ignore it).
    proc = subprocess.Popen([PINMPC, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            cwd=tmp_path, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    time.sleep(after_s)
    assert proc.poll() is None, "the command ended before the interrupt"
    proc.send_signal(signal.SIGINT)
    start = time.perf_counter()
    _, err = proc.communicate(timeout=60)
    return proc.returncode, err, time.perf_counter() - start


def _no_partial_files(folder: Path):
    return [p.name for p in folder.rglob("*") if p.is_file() and (".tmp" in p.name or p.suffix in (".json", ".png"))]


def test_ctrl_c_ends_a_closed_loop(tmp_path):
    code, err, took = _interrupt(["mpc", "rest-to-rest", "--duration", "5000", "--no-progress", "--json", "loop.json",
                                  "--plot", "loop.png"], 6.0, tmp_path)
    assert code == 130 and err == "pinmpc: interrupted\n" and took < 5.0
    assert not _no_partial_files(tmp_path)


def test_ctrl_c_ends_a_long_solve(tmp_path):
    code, err, took = _interrupt(["solve", "rest-to-rest", "--objective", "tracking", "--steps", "3000",
                                  "--solver", "ipopt", "--no-compile", "--json", "plan.json"], 6.0, tmp_path)
    assert code == 130 and err == "pinmpc: interrupted\n" and took < 5.0
    assert not _no_partial_files(tmp_path)


def test_ctrl_c_during_a_build_leaves_no_compiler_and_no_partial_cache(tmp_path):
    cache = tmp_path / "cache"
    code, err, took = _interrupt(["solve", "rest-to-rest", "--steps", "70", "--json", "plan.json"], 3.0, tmp_path,
                                 {"PINMPC_CACHE_DIR": str(cache)})
    assert code == 130 and err == "pinmpc: interrupted\n" and took < 5.0
    time.sleep(1.0)
    compilers = subprocess.run(["pgrep", "-f", str(cache)], capture_output=True, text=True).stdout.split()
    assert not compilers
    assert not [p for p in cache.rglob("*.so")] or all(p.with_name(p.name + ".json").exists()
                                                        for p in cache.rglob("*.so"))
    assert not (tmp_path / "plan.json").exists()


def test_the_first_ctrl_c_stops_the_cost_study_while_gcc_compiles(tmp_path):
    """The cost study JIT-compiles its timing functions: the first Ctrl-C during gcc stops it."""
    import os

    proc = subprocess.Popen([PINMPC, "cost-study", "--max-n", "16", "--compiled", "--json", "cost.json"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=tmp_path,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    while proc.poll() is None:  # until gcc runs (or the study ends, which fails below)
        if subprocess.run(["pgrep", "-f", "pinmpc_jit_"], capture_output=True).returncode == 0:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the cost study ended before gcc ran"
    os.kill(proc.pid, signal.SIGINT)  # once
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and err.strip().splitlines()[-1] == "pinmpc: interrupted"
    time.sleep(0.5)
    assert subprocess.run(["pgrep", "-f", "pinmpc_jit_"], capture_output=True).returncode != 0
    assert not (tmp_path / "cost.json").exists()


def test_a_registered_stop_request_raises_keyboard_interrupt(monkeypatch):
    monkeypatch.setattr(interrupts, "_checks", [])
    interrupts.check()  # nothing registered: nothing happens
    interrupts.register(lambda: True)
    with pytest.raises(KeyboardInterrupt):
        interrupts.check()
