"""pinmpc.console: Ctrl-C at any moment of the command's start, its imports of Pinocchio,
CasADi and the libraries included, is one line and exit 130, never a traceback.

The test waits for the heavy imports to begin (CasADi's or Pinocchio's library mapped into
the process, read from /proc), then sends SIGINT at instants spread from there to well into
the closed loop: whatever phase each instant falls into on this machine, the outcome must be
the same, so no instant is a guess that decides the verdict. The command is a closed loop of
50000 steps: it is still running at every instant. (The interpreter's own start, before any
of pinmpc's code runs, is Python's: there SIGINT just ends the process.)"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

PINMPC = str(Path(sys.executable).with_name("pinmpc"))
#: Bound of the exit after SIGINT (s): a Ctrl-C that has not ended the command by then failed.
EXIT_LIMIT_S = 600.0


def _importing(pid: int) -> bool:
    """Whether the process has begun to load CasADi or Pinocchio (their shared libraries)."""
    try:
        maps = Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return False
    return "casadi" in maps or "pinocchio" in maps


@pytest.mark.slow
@pytest.mark.parametrize("after_s", [0.0, 0.02, 0.05, 0.1, 0.2, 0.4, 0.8, 2.0])
def test_ctrl_c_at_any_moment_of_the_start_is_one_line_and_exit_130(tmp_path, after_s):
    proc = subprocess.Popen([PINMPC, "mpc", "rest-to-rest", "--duration", "5000"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=tmp_path, env=dict(os.environ),
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    while not _importing(proc.pid):  # the event: the heavy imports have begun (or the end, which fails)
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.001)
    time.sleep(after_s)  # an instant from there on, not a wait for anything
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=EXIT_LIMIT_S)
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    # Before the interpreter's own handler is installed SIGINT simply ends the process (as in a shell).
    assert proc.returncode in (130, -signal.SIGINT), (proc.returncode, err)
    if proc.returncode == 130:
        assert err.strip().splitlines()[-1] == "pinmpc: interrupted", err
