"""Ctrl-C on the ``pinmpc`` command: exit 130 and one line, during a build, a solve and a
closed loop, with no partial output and no compiler left running.

No test guesses how long the command takes to reach the work it interrupts: each waits for
an event (a progress line on stderr, a compiler that started) and only then sends SIGINT.
The work is much longer than any wait (a solve of minutes, a compiler that never returns,
a closed loop of 50000 steps), so that it is still running when the event arrives on any
machine. The waits end at the event or at the command's end (which fails the test).
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from toolkit import interrupts

PINMPC = str(Path(sys.executable).with_name("pinmpc"))
MESSAGE = "pinmpc: interrupted"
#: Bound of the exit after SIGINT (s): a Ctrl-C that has not ended the command by then failed.
EXIT_LIMIT_S = 600.0
pytestmark = pytest.mark.slow


class Command:
    """A ``pinmpc`` command started as from a terminal, its stdout and stderr collected as they come."""

    def __init__(self, args: list[str], cwd: Path, env_extra: dict[str, str] | None = None):
        env = dict(os.environ, OPENBLAS_NUM_THREADS="1", **(env_extra or {}))
        # A terminal's Ctrl-C: SIGINT with its default disposition (a test runner may ignore it).
        self.proc = subprocess.Popen([PINMPC, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
                                     cwd=cwd, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        self._chunks: dict[str, list[bytes]] = {"out": [], "err": []}
        self._readers = [threading.Thread(target=self._read, args=(stream, self._chunks[key]), daemon=True)
                         for key, stream in (("out", self.proc.stdout), ("err", self.proc.stderr))]
        for reader in self._readers:
            reader.start()

    @staticmethod
    def _read(stream, chunks: list[bytes]) -> None:
        while data := os.read(stream.fileno(), 65536):
            chunks.append(data)

    def text(self, key: str = "err") -> str:
        return b"".join(self._chunks[key]).decode(errors="replace")

    def wait_for(self, what: str, ready) -> None:
        """Until ``ready()``; fails if the command ends first (the work was too short)."""
        while not ready():
            if self.proc.poll() is not None:
                self.finish()
                pytest.fail(f"the command ended (exit {self.proc.returncode}) before {what}:\n{self.text()[-3000:]}")
            time.sleep(0.05)

    def wait_for_stderr(self, pattern: str) -> None:
        self.wait_for(f"stderr matching {pattern!r}", lambda: re.search(pattern, self.text()) is not None)

    def interrupt(self) -> tuple[int, str, str]:
        """SIGINT (once), then wait for the end: (exit code, stdout, stderr)."""
        assert self.proc.poll() is None, "the command ended before the interrupt"
        self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(timeout=EXIT_LIMIT_S)
        except subprocess.TimeoutExpired:
            self.kill()
            pytest.fail(f"still running {EXIT_LIMIT_S:.0f} s after Ctrl-C:\n{self.text()[-3000:]}")
        self.finish()
        return self.proc.returncode, self.text("out"), self.text("err")

    def finish(self) -> None:
        for reader in self._readers:
            reader.join(timeout=60)

    def kill(self) -> None:
        self.proc.kill()
        self.proc.wait()
        self.finish()


def _lines(err: str) -> list[str]:
    """stderr's lines, progress bars (rewritten in place with \\r) and blank lines left out."""
    return [s.strip() for s in re.split(r"[\r\n]", err) if s.strip() and not s.startswith("closed loop:")]


def _ends_with_the_message(err: str, allowed: tuple[str, ...] = ()) -> bool:
    """The last line is the message and the others are progress (no traceback, no warning)."""
    lines = _lines(err)
    return bool(lines) and lines[-1] == MESSAGE and all(line.startswith(allowed) for line in lines[:-1])


def _partial_files(folder: Path) -> list[str]:
    return [p.name for p in folder.rglob("*") if p.is_file() and (".tmp" in p.name or p.suffix in (".json", ".png"))]


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie, killed and waiting for its parent, does not)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")


def _hanging_compiler(folder: Path) -> tuple[Path, Path]:
    """A ``$CC`` that records its pid, runs gcc, then never returns (a compiler still at work
    on any machine): (the script, the file of the pids of its runs)."""
    pids = folder / "compiler_pids"
    script = folder / "hanging_cc"
    script.write_text(f'#!/bin/sh\necho $$ >> "{pids}"\ngcc "$@" || exit $?\nexec sleep 3600\n')
    script.chmod(0o755)
    return script, pids


def _compilers_left(pids: Path, marker: str) -> list[str]:
    """The compilers still running once they had the time to die after SIGKILL (bounded:
    a leftover one hangs for an hour)."""
    recorded = [int(p) for p in pids.read_text().split()]
    start = time.monotonic()
    while True:
        left = [str(p) for p in recorded if _alive(p)]
        left += subprocess.run(["pgrep", "-f", marker], capture_output=True, text=True).stdout.split()
        if not left or time.monotonic() - start > 60:
            return left
        time.sleep(0.1)


def test_ctrl_c_ends_a_closed_loop(tmp_path):
    """Waits for the progress bar to count a step: the loop runs (50000 steps to go)."""
    cmd = Command(["mpc", "rest-to-rest", "--duration", "5000", "--json", "loop.json", "--plot", "loop.png"], tmp_path)
    cmd.wait_for_stderr(r"closed loop:[^\r\n]*\|\s*[1-9]\d*/50000")
    code, out, err = cmd.interrupt()
    assert code == 130 and _ends_with_the_message(err), (code, err[-2000:])
    assert out == "" and not _partial_files(tmp_path)


def test_ctrl_c_ends_a_long_solve(tmp_path):
    """Waits for -v's line that the solver starts: panda over 3000 intervals on CasADi's
    virtual machine (63000 variables), minutes of IPOPT iterations."""
    cmd = Command(["-v", "solve", "rest-to-rest", "--robot", "panda", "--objective", "tracking", "--steps", "3000",
                   "--solver", "ipopt", "--no-compile", "--json", "plan.json"], tmp_path)
    cmd.wait_for_stderr(r"ipopt: solving \d+ variables")
    code, out, err = cmd.interrupt()
    assert code == 130 and _lines(err)[-1] == MESSAGE and "Traceback" not in err, (code, err[-2000:])
    assert "solved" not in out and not _partial_files(tmp_path)


def test_ctrl_c_during_a_build_leaves_no_compiler_and_no_partial_cache(tmp_path):
    """Waits for the compiler to run and the progress line that the build is under way."""
    cache, tmp = tmp_path / "cache", tmp_path / "tmp"
    tmp.mkdir()
    cc, pids = _hanging_compiler(tmp_path)
    cmd = Command(["solve", "rest-to-rest", "--steps", "70", "--json", "plan.json"], tmp_path,
                  {"PINMPC_CACHE_DIR": str(cache), "TMPDIR": str(tmp), "CC": str(cc)})
    cmd.wait_for("the compiler", pids.exists)
    cmd.wait_for_stderr(r"pinmpc: compiling \w+")  # shown once the build lasts (BuildProgress.DELAY_S)
    code, out, err = cmd.interrupt()
    assert code == 130 and _ends_with_the_message(err, ("pinmpc: compiling", "pinmpc: stopped compiling")), \
        (code, err[-2000:])
    assert not _compilers_left(pids, str(tmp_path))
    libraries = list(cache.rglob("*.so"))
    assert all(p.with_name(p.name + ".json").exists() for p in libraries)  # only whole entries (dynamics)
    assert not [p.name for p in cache.rglob("*") if ".tmp" in p.name]
    assert not list(tmp.iterdir())  # the build folder went with the build
    assert not (tmp_path / "plan.json").exists()


def test_the_first_ctrl_c_stops_the_cost_study_while_gcc_compiles(tmp_path):
    """The cost study JIT-compiles its timing functions: the first Ctrl-C during gcc stops it."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    cc, pids = _hanging_compiler(tmp_path)
    cmd = Command(["cost-study", "--max-n", "16", "--compiled", "--json", "cost.json"], tmp_path,
                  {"TMPDIR": str(tmp), "CC": str(cc)})
    cmd.wait_for("gcc on a timing function", pids.exists)
    code, _, err = cmd.interrupt()  # once
    assert code == 130 and _lines(err)[-1] == MESSAGE, (code, err[-2000:])
    assert not _compilers_left(pids, f"{tmp}/pinmpc_jit_")
    assert not (tmp_path / "cost.json").exists()


def test_a_registered_stop_request_raises_keyboard_interrupt(monkeypatch):
    monkeypatch.setattr(interrupts, "_checks", [])
    interrupts.check()  # nothing registered: nothing happens
    interrupts.register(lambda: True)
    with pytest.raises(KeyboardInterrupt):
        interrupts.check()
