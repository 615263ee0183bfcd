"""The hot loops fix the BLAS thread count themselves: one thread inside the closed loop,
the previous count after, whatever OPENBLAS_NUM_THREADS says (checked in fresh processes
where it is not set, through threadpoolctl's own report)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

# A fake controller records the BLAS thread counts threadpoolctl reports at each step.
SCRIPT = textwrap.dedent("""
    import json, sys
    import numpy as np
    from threadpoolctl import threadpool_info
    from toolkit.loop import run_loop

    def blas():
        return sorted(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas")

    class Plant:
        dt = 0.01
        def reset(self, x0):
            self.x = np.asarray(x0, dtype=float)
            return self.x
        def make_step(self, u):
            self.x = self.x + self.dt * np.asarray(u)
            return self.x

    class Controller:
        dt = 0.01
        seen = []
        def reset(self):
            pass
        def make_step(self, y):
            self.seen.append(blas())
            return -np.asarray(y)

    kwargs = json.loads(sys.argv[1])
    c = Controller()
    before = blas()
    run_loop(c, Plant(), np.ones(3), 5, **kwargs)
    after = blas()
    failed = None
    try:  # a loop that raises restores the count too
        c.make_step = lambda y: 1 / 0
        run_loop(c, Plant(), np.ones(3), 5, **kwargs)
    except ZeroDivisionError:
        failed = blas()
    print(json.dumps({"before": before, "inside": c.seen, "after": after, "after_error": failed}))
""")


def _run(kwargs: dict | None = None, **env: str) -> dict:
    environ = {k: v for k, v in os.environ.items()
               if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "PINMPC_BLAS_THREADS")}
    environ.update(PYTHONPATH=str(ROOT), **env)
    out = subprocess.run([sys.executable, "-c", SCRIPT, json.dumps(kwargs or {})], env=environ, capture_output=True,
                         text=True, timeout=900, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def default_run() -> dict:
    report = _run()
    if not report["before"] or max(report["before"]) < 2:
        pytest.skip(f"the BLAS starts with {report['before']} threads here: nothing to limit")
    return report


def test_the_closed_loop_runs_blas_single_threaded_and_restores_the_count(default_run):
    assert default_run["inside"] and all(counts == [1] * len(counts) for counts in default_run["inside"])
    assert default_run["after"] == default_run["before"]
    assert default_run["after_error"] == default_run["before"]


def test_the_environment_variable_sets_or_lifts_the_limit(default_run):
    off = _run(PINMPC_BLAS_THREADS="off")
    assert all(counts == off["before"] for counts in off["inside"]) and off["after"] == off["before"]
    two = _run(PINMPC_BLAS_THREADS="2")
    assert all(max(counts) <= 2 for counts in two["inside"])


def test_the_argument_lifts_the_limit(default_run):
    report = _run({"blas_threads": None})
    assert all(counts == report["before"] for counts in report["inside"])


def test_nested_limits_restore_what_they_found():
    from threadpoolctl import threadpool_info

    from toolkit.threads import blas_threads, refresh

    def counts():
        return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]

    refresh()
    start = counts()
    outer = blas_threads(1)
    with outer:
        assert all(n == 1 for n in counts())
        with outer, blas_threads(None):  # re-entering the same object nests too
            assert all(n == 1 for n in counts())
        assert all(n == 1 for n in counts())
    assert counts() == start


def test_bad_limits_are_refused_by_name(monkeypatch):
    from toolkit.exceptions import ParameterError
    from toolkit.threads import ENV_VAR, blas_threads, default_limit

    monkeypatch.setenv(ENV_VAR, "many")
    with pytest.raises(ParameterError, match="PINMPC_BLAS_THREADS='many'"):
        blas_threads()
    monkeypatch.setenv(ENV_VAR, "OFF")
    assert default_limit() is None
    monkeypatch.delenv(ENV_VAR)
    assert default_limit() == 1
    for bad in (0, -2, 1.5, True, "1"):
        with pytest.raises(ParameterError, match="positive integer"):
            blas_threads(bad)
