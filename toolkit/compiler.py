"""The C compiler as a child that Ctrl-C stops: gcc in its own process group.

CasADi's JIT runs the compiler through ``system()``, which ignores SIGINT in the caller
while the child runs: the user's first Ctrl-C is lost. Here gcc runs in its own session
(the terminal's SIGINT reaches Python only), and an interrupt, or any other exception,
kills the driver and its cc1/as/ld children together before it propagates.
"""

from __future__ import annotations

import os
import signal
import subprocess


def run_compiler(cmd: list[str]) -> subprocess.CompletedProcess:
    """Run ``cmd`` (a compiler command line) to completion, capturing its output."""
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        out, err = proc.communicate()
    except BaseException:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except OSError:
            pass
        proc.wait()
        raise
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)
