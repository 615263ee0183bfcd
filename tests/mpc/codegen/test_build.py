"""How generated C is built (mpc.codegen.build, toolkit.compiler): translation units compiled at
once and linked into one library, the -O level per unit, a Jacobian given instead of
CasADi's AD, and the progress records that the ``pinmpc`` command shows on stderr."""

from __future__ import annotations

import io
import json
import logging
import sys
import tempfile
import threading
import time
from dataclasses import replace
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from mpc import codegen
from mpc.codegen import background as codegen_background
from mpc.codegen import build as codegen_build
from mpc.codegen import cache as codegen_cache
from mpc.codegen import units as codegen_units
from mpc.codegen.build import (
    BuildEvent,
    compiled_function,
    generated_units,
    jacobian_like,
    optimisation_flag,
)
from mpc.exceptions import SolverError
from pinmpc.cli.common import BuildProgress
from toolkit.compiler import run_compilers

pytestmark = pytest.mark.skipif(not codegen.compiler_available(), reason="needs a C compiler")


@pytest.fixture
def cache(tmp_path, monkeypatch):
    folder, tmp = tmp_path / "cache", tmp_path / "tmp"
    tmp.mkdir()
    monkeypatch.setenv("PINMPC_CACHE_DIR", str(folder))
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    monkeypatch.delenv("CC", raising=False)
    return folder


def chain(name: str, n: int = 40) -> ca.Function:
    """A function whose C grows with n (nested sines: no two terms alike)."""
    x = ca.SX.sym("x", 3)
    y = x
    for k in range(n):
        y = ca.sin(y * (1.0 + 0.01 * k)) + ca.vertcat(y[1], y[2], y[0])
    return ca.Function(name, [x], [y])


def _generate_one(f: ca.Function) -> str:
    return codegen_units.generate_c(f.name(), [f])


#: A command of the run_compilers test: marks its start, waits until another has started
#: (which never happens one at a time: exit 7 after 2400 polls, a hang's bound), says how
#: many run now (starts minus ends), marks its end.
TOGETHER = """
cd "$1"; touch "s$2"; n=0
until [ "$(ls | grep -c '^s')" -ge 2 ]; do n=$((n + 1)); [ $n -ge 2400 ] && exit 7; sleep 0.05; done
running=$(( $(ls | grep -c '^s') - $(ls | grep -c '^e') )); touch "e$2"; echo "$2 $running"
"""


def test_run_compilers_keeps_the_order_and_runs_two_at_once(tmp_path):
    out = run_compilers([["sh", "-c", TOGETHER, "sh", str(tmp_path), str(i)] for i in range(4)], jobs=2)
    assert [p.returncode for p in out] == [0, 0, 0, 0], [p.stderr for p in out]  # none waited alone
    rows = [p.stdout.split() for p in out]
    assert [r[0] for r in rows] == ["0", "1", "2", "3"] and all(int(r[1]) <= 2 for r in rows)


def test_run_compilers_reports_each_failure():
    out = run_compilers([["sh", "-c", "echo bad >&2; exit 3"], ["true"]])
    assert (out[0].returncode, out[0].stderr.strip(), out[1].returncode) == (3, "bad", 0)


def test_optimisation_level_falls_with_the_size_of_the_largest_function():
    small, large = _generate_one(chain("s", 3)), _generate_one(chain("l", 1000))
    limit = codegen_units.O2_MAX_FUNCTION_BYTES
    assert codegen_units.largest_function_bytes(large) > limit > codegen_units.largest_function_bytes(small)
    assert (optimisation_flag(small), optimisation_flag(large)) == ("-O2", "-O1")
    # Many small functions are -O2 however large the unit: the largest function decides.
    many = codegen_units.generate_c("many", [chain(f"m{k}", 40) for k in range(60)])
    assert len(many) > codegen_units.O2_MAX_FUNCTION_BYTES and optimisation_flag(many) == "-O2"


def test_a_small_source_is_one_unit_a_large_one_is_split_evenly(monkeypatch):
    small = [chain("a", 2), chain("b", 2)]
    assert len(generated_units("lib", small)) == 1
    monkeypatch.setattr(codegen_units, "SPLIT_MIN_BYTES", 1000)
    funs = [chain("a", 60), chain("b", 20), chain("c", 40)]
    units = generated_units("lib", funs)
    assert len(units) == 2
    sizes = sorted(len(u) for u in units)
    assert sizes[1] < 1.5 * sizes[0]  # a (60) alone against b + c (20 + 40)
    holds = [[f.name() for f in funs if f"int {f.name()}(const casadi_real** arg" in u] for u in units]
    assert sorted(holds) == [["a"], ["b", "c"]]


def test_split_units_link_into_one_library_with_every_function(cache, monkeypatch):
    monkeypatch.setattr(codegen_units, "SPLIT_MIN_BYTES", 1000)
    funs = [chain("fa", 30), chain("fb", 30)]
    units = generated_units("two", funs)
    assert len(units) == 2
    loaded, info = codegen.load_compiled(units, "two", lambda p: {f.name(): ca.external(f.name(), p) for f in funs},
                                         functions=[f.name() for f in funs])
    assert info["compiled"] and not info["cached"]
    x = np.array([0.1, 0.2, 0.3])
    for f in funs:
        np.testing.assert_allclose(np.array(loaded[f.name()](x)), np.array(f(x)), rtol=1e-14, atol=1e-14)
    again, info2 = codegen.load_compiled(units, "two", lambda p: p)
    assert info2["cached"] and again == info["path"]


def test_a_given_jacobian_is_the_one_compiled(cache):
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    f = ca.Function("lin", [x, u], [ca.vertcat(x[1], -x[0] + u)], ["x", "u"], ["xdot"])
    ref = f.jacobian()
    # A deliberately different "Jacobian" (2 x the true one): the compiled derivative must be it.
    ins = ref.sx_in()
    doubled = ca.Function("whatever", ins, [2 * o for o in ref.call(ins)])
    ext, info = compiled_function(f, doubled)
    assert info["compiled"]
    J = ext.jacobian()
    got = [np.array(o) for o in J([0.3, 0.4], [0.5], np.zeros(2))]
    want = [2 * np.array(o) for o in ref([0.3, 0.4], [0.5], np.zeros(2))]
    for g, w in zip(got, want):
        np.testing.assert_allclose(g, w)


def test_a_jacobian_of_the_wrong_shape_is_refused_by_name():
    x = ca.SX.sym("x", 2)
    f = ca.Function("g2", [x], [ca.sin(x)])
    wrong = ca.Function("j", [x], [ca.jacobian(ca.sin(x), x)])  # misses the nominal output input
    with pytest.raises(SolverError, match="Jacobian given for g2"):
        jacobian_like(f, wrong)


def test_every_build_is_announced_and_its_end_too(cache, caplog):
    with caplog.at_level(logging.INFO, logger="mpc.codegen.progress"):
        compiled_function(chain("announced", 3))
    events = [r.pinmpc_build for r in caplog.records if hasattr(r, "pinmpc_build")]
    assert [e.phase for e in events] == ["start", "done"]
    assert events[0].functions == ("announced", "jac_announced") and events[0].source_bytes > 0
    assert events[1].elapsed_s > 0
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="mpc.codegen.progress"):
        compiled_function(chain("announced", 3))  # from the cache: nothing to announce
    assert not [r for r in caplog.records if hasattr(r, "pinmpc_build")]


class _Stream(io.StringIO):
    def __init__(self, tty: bool):
        super().__init__()
        self.tty = tty

    def isatty(self) -> bool:
        return self.tty


def _record(event: BuildEvent) -> logging.LogRecord:
    record = logging.LogRecord("mpc.codegen.progress", logging.INFO, __file__, 0, "msg", (), None)
    record.pinmpc_build = event
    return record


EVENT = BuildEvent("start", "pgk6_f_ext", ("pgk6_f", "jac_pgk6_f"), 2_500_000, 2, ("-O1", "-O1"))


def _run(handler: BuildProgress, seconds: float, shown=lambda text: True) -> None:
    """A build's start, then its end (said to have lasted ``seconds``) once ``shown(text so
    far)`` or once the display's thread has ended without it (the test's assertions then
    fail): the thread had its time, however busy the machine."""
    handler.emit(_record(EVENT))
    display = next((t for t in threading.enumerate() if t.name == f"build-progress-{EVENT.name}"), None)
    while not shown(handler.stream.getvalue()) and display is not None and display.is_alive():
        time.sleep(0.01)
    handler.emit(_record(replace(EVENT, phase="done", elapsed_s=seconds)))


@pytest.mark.parametrize("tty", [False, True])
def test_a_long_build_is_shown_with_what_it_compiles(tty, monkeypatch):
    monkeypatch.setattr(BuildProgress, "DELAY_S", 0.05)
    monkeypatch.setattr(BuildProgress, "TICK_S", 0.05)
    stream = _Stream(tty)
    # Until the line is shown, on a terminal rewritten twice with the elapsed time.
    _run(BuildProgress(stream), 0.4, lambda text: text.count("\r\033[K") >= 3 if tty else "compiling" in text)
    text = stream.getvalue()
    assert "pgk6_f, jac_pgk6_f (2.5 MB of C, -O1, 2 units in parallel)" in text
    assert "compiled pgk6_f_ext" in text and "in 0.4 s" in text
    if tty:  # one line rewritten in place, with the elapsed seconds
        assert text.count("\r\033[K") >= 3 and text.count("\n") == 1
    else:  # a log line when shown and one at the end
        assert text.count("\n") == 2 and "\r" not in text


def test_a_quick_build_is_silent(monkeypatch):
    monkeypatch.setattr(BuildProgress, "DELAY_S", 3600.0)  # quick: ends long before it, however busy the machine
    stream = _Stream(True)
    _run(BuildProgress(stream), 0.01)
    assert stream.getvalue() == ""


def test_the_command_shows_a_build_on_stderr(tmp_path):
    """The ``pinmpc`` command installs the display: a build longer than its delay shows."""
    import subprocess
    from pathlib import Path

    root = Path(__file__).resolve().parents[3]
    code = ("import sys; from pinmpc.cli.common import BuildProgress, install_build_progress; "
            "BuildProgress.DELAY_S = 0.0; install_build_progress(); "
            "import casadi as ca; from mpc.codegen.build import compiled_function; "
            "x = ca.SX.sym('x', 2); compiled_function(ca.Function('shown', [x], [ca.sin(x)]))")
    env = {"PYTHONPATH": str(root), "PINMPC_CACHE_DIR": str(tmp_path), "PATH": "/usr/bin:/bin",
           "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=900,
                          check=False)
    assert proc.returncode == 0, proc.stderr
    assert "pinmpc: compiling shown_ext: shown, jac_shown" in proc.stderr
    assert "pinmpc: compiled shown_ext" in proc.stderr


def _optimised_in_cache(cache, name: str):
    """The optimised library of ``name`` once its background builder (named by the lock
    file) has ended; a builder that died without installing it fails the test."""
    for lock in cache.glob("*.building"):
        try:
            pid = int(lock.read_text().strip() or 0)
        except (OSError, ValueError):
            continue
        while codegen_cache.pid_alive(pid):  # not our child: poll until it has ended
            time.sleep(0.1)
    libs = [p for p in cache.glob(f"{name}_*.so") if codegen.sidecar_path(p).exists()
            and "-O0" not in json.loads(codegen.sidecar_path(p).read_text())["flags"]]
    assert libs, "the background build ended without installing the optimised library"
    return libs[0]


def test_a_very_large_source_is_built_at_O0_then_optimised_in_the_background(cache, monkeypatch, caplog):
    monkeypatch.setattr(codegen_build, "BACKGROUND_MIN_BYTES", 0)
    monkeypatch.setenv(codegen_background.BACKGROUND_ENV, "1")
    f = chain("bg", 5)
    with caplog.at_level(logging.INFO, logger="mpc.codegen.progress"):
        quick, info = compiled_function(f)
    events = [r.pinmpc_build for r in caplog.records if hasattr(r, "pinmpc_build")]
    assert [e.phase for e in events] == ["start", "done"]
    assert set(events[0].optimisation) == {"-O0"} and events[0].optimised and events[1].background_pid
    assert "-O0" in json.loads(codegen.sidecar_path(Path(info["path"])).read_text())["flags"]
    _, info_again = compiled_function(f)  # while it builds: the quick one, and no second builder
    assert info_again["cached"] and info_again["path"] == info["path"]
    optimised = _optimised_in_cache(cache, "bg_ext")
    ext, info2 = compiled_function(f)  # then the optimised one
    assert info2["cached"] and info2["path"] == str(optimised)
    x = np.array([0.1, -0.4, 0.7])
    assert np.array_equal(np.array(ext(x)), np.array(quick(x)))  # -O0 and -O2: bit for bit
    assert np.array_equal(np.array(ext.jacobian()(x, 0)), np.array(quick.jacobian()(x, 0)))


def test_background_builds_can_be_switched_off(cache, monkeypatch):
    monkeypatch.setattr(codegen_build, "BACKGROUND_MIN_BYTES", 0)
    monkeypatch.setenv(codegen_background.BACKGROUND_ENV, "0")
    _, info = compiled_function(chain("fg", 3))
    assert info["compiled"] and "-O0" not in json.loads(codegen.sidecar_path(Path(info["path"])).read_text())["flags"]


def test_both_builds_of_a_large_source_and_the_vm_agree_bit_for_bit(cache, monkeypatch):
    """What a first run computes with the quick -O0 build is what the next runs compute with
    the optimised one (and what CasADi's VM computes): f and its Jacobian of a UR5."""
    from mpc.formulation.model import robot_model
    from toolkit.robot import load_robot

    monkeypatch.setattr(codegen_build, "BACKGROUND_MIN_BYTES", 0)
    monkeypatch.setenv(codegen_background.BACKGROUND_ENV, "1")
    f = robot_model(load_robot("ur5")).f
    quick, info = compiled_function(f)
    assert "-O0" in json.loads(codegen.sidecar_path(Path(info["path"])).read_text())["flags"]
    _optimised_in_cache(cache, "f_ext")
    optimised, info2 = compiled_function(f)
    assert info2["path"] != info["path"]
    rng = np.random.default_rng(3)
    X, U = rng.uniform(-1.5, 1.5, (12, 50)), rng.uniform(-20, 20, (6, 50))
    outs = [np.array(g.map(50)(X, U)) for g in (f, quick, optimised)]
    jacs = [[np.array(o) for o in g.jacobian().map(50)(X, U, np.zeros((12, 50)))] for g in (f, quick, optimised)]
    for k in (1, 2):
        assert np.array_equal(outs[k], outs[0])
        assert all(np.array_equal(a, b) for a, b in zip(jacs[k], jacs[0]))


def test_the_command_gives_the_build_records_back_when_it_returns(capsys):
    from mpc.codegen import build_logger
    from pinmpc.cli import main

    assert main(["robots"]) == 0
    capsys.readouterr()
    assert build_logger.propagate and not [h for h in build_logger.handlers if isinstance(h, BuildProgress)]


def _library_with_a_shared_part(scale: float) -> list[ca.Function]:
    """Two functions calling one large part named 'part' (its math depends on ``scale``)."""
    x = ca.SX.sym("x", 3)
    y = x
    for k in range(30):
        y = ca.sin(scale * y * (1.0 + 0.01 * k)) + ca.vertcat(y[1], y[2], y[0])
    part = ca.Function("part", [x], [y], {"never_inline": True})
    return [ca.Function("top1", [x], [2.0 * part(x)]), ca.Function("top2", [x], [part(x) + x])]


def test_a_part_called_across_units_is_this_librarys_own(cache, monkeypatch):
    """Two libraries whose units call a part of the same name: each gets its own part, also
    when the other library is loaded first (the units are linked -Bsymbolic)."""
    monkeypatch.setattr(codegen_units, "SPLIT_MIN_BYTES", 1000)
    monkeypatch.setattr(codegen_units, "SHARED_MIN_INSTRUCTIONS", 50)
    x = np.array([0.3, -0.2, 0.5])
    loaded = []
    for scale in (1.0, 0.5):
        funs = _library_with_a_shared_part(scale)
        units = generated_units(f"lib{int(scale * 10)}", funs)
        assert len(units) == 2 and sum(u.count("compiled in another unit") for u in units) == 1
        lib, _ = codegen.load_compiled(units, f"lib{int(scale * 10)}",
                                       lambda p, funs=funs: {f.name(): ca.external(f.name(), p) for f in funs})
        loaded.append((funs, lib))
    for funs, lib in loaded:
        for f in funs:
            np.testing.assert_allclose(np.array(lib[f.name()](x)), np.array(f(x)), rtol=1e-13, atol=1e-13)
