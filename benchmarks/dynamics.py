"""Speed of the dynamics: numeric Pinocchio vs the bridge's CasADi Functions.

What the design expects (docs/design.md, section "The CasADi-Pinocchio bridge", "Speed"):
a Function called from Python pays tens of µs of overhead whatever it computes, while the
same Function evaluated inside CasADi (``map``) or JIT-compiled costs a few µs or less per
point; this script measures both so that hot loops are kept inside CasADi.

What is measured, per robot (``planar_2dof``, ``ur5``) and per algorithm (rnea, crba = mass
matrix, aba, nle, coriolis, gravity, frame Jacobian of the end effector in
LOCAL_WORLD_ALIGNED):

``pin``        numeric Pinocchio called from Python (``pin.rnea(model, data, q, v, a)``, ...),
               one call per state, time per call. This is the baseline of every ratio.
``py-call``    the bridge's ``casadi.Function`` called from Python with numpy arrays, one call
               per state, time per call. Almost all of it is CasADi's per-call overhead
               (argument conversion, DM output), not arithmetic.
``map``        the same Function evaluated inside CasADi: ``f.map(N, "serial")`` called once on
               N random states (DM matrices built beforehand), time divided by N. CasADi's
               SX virtual machine does the arithmetic; this is roughly what a solver pays.
``jit-map``    the Function rebuilt with ``{"jit": True, "compiler": "shell", "jit_options":
               {"compiler": "gcc", "flags": ["-O2"]}}`` (compiled to C by gcc, loaded with
               dlopen), mapped the same way, time per point. ``jit s`` is the one-off
               compile time (code generation + gcc + load), measured once.
``gen ms``     bridge generation of the Function from scratch: a fresh ``SymbolicDynamics``
               (no cache), so it includes C++ ``loadFromString``, the cast to ``casadi::SX``,
               the templated algorithm, serialisation and ``Function.deserialize``.
``cached``     a repeated request on the same ``SymbolicDynamics`` (a dict look-up under a
               lock), and ``robot.symbolic.<alg>()`` (``cached*``), which also re-serialises
               the model and hashes it (sha256) to find the cache entry; µs per request,
               averaged over 100 requests.

How to read the table: every time is the median over ``--repeats`` repeats, in µs per point
(per call), except ``jit s`` (seconds) and ``gen ms`` (milliseconds). ``(xR)`` is the ratio to
the ``pin`` median measured in the same process just before: above 1 is slower than
numeric Pinocchio, below 1 faster. The machine is shared, so absolute numbers drift;
the ratios and the orders of magnitude are what matters. Pinocchio's crba fills only the
upper triangle (the toolkit symmetrises afterwards, not timed here), the bridge's crba
returns the full matrix. Numeric Pinocchio from Python itself carries about 1 µs of
binding overhead per call.

The JSON (``--json``, default ``out/bench/dynamics.json``) holds every repeat, the medians,
the ratios, a correctness check (max |difference| of the bridge Function against Pinocchio
at one state, and of the JIT map against the interpreted map), versions and settings.

Run::

    .venv/bin/python benchmarks/dynamics.py [--quick]    # from the repository root

No speed is asserted. The default run takes about 10 s (2 shared cores); ``--quick`` about 4 s.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin

from toolkit.robot import Robot, load_robot
from toolkit.symbolic import SymbolicDynamics, jit_compiled, symbolic_dynamics

ROBOTS = ("planar_2dof", "ur5")
ALGORITHMS = ("rnea", "crba", "aba", "nle", "coriolis", "gravity", "jacobian")
DEFAULT_JSON = Path(__file__).resolve().parent.parent / "out" / "bench" / "dynamics.json"
N_CACHED = 100  # cached requests timed per repeat (each is a few µs)
JIT_FLAGS = ("-O2",)  # toolkit.symbolic.jit_compiled (CasADi's "shell" JIT through gcc)


def _getter(alg: str, fid: int) -> Callable[[SymbolicDynamics], ca.Function]:
    """How to ask a SymbolicDynamics for ``alg``."""
    if alg == "jacobian":
        return lambda sym: sym.frame_jacobian(fid, "local_world_aligned")
    return lambda sym: getattr(sym, alg)()


def _numeric(robot: Robot, alg: str, fid: int) -> Callable[..., Any]:
    """Numeric Pinocchio call with the same inputs as the CasADi Function."""
    m, d = robot.model, robot.model.createData()
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    return {
        "rnea": lambda q, v, a: pin.rnea(m, d, q, v, a),
        "crba": lambda q: pin.crba(m, d, q),
        "aba": lambda q, v, tau: pin.aba(m, d, q, v, tau),
        "nle": lambda q, v: pin.nonLinearEffects(m, d, q, v),
        "coriolis": lambda q, v: pin.computeCoriolisMatrix(m, d, q, v),
        "gravity": lambda q: pin.computeGeneralizedGravity(m, d, q),
        "jacobian": lambda q: pin.computeFrameJacobian(m, d, q, fid, lwa),
    }[alg]


def _per_call(call: Callable[..., Any], points: list[tuple[np.ndarray, ...]]) -> float:
    """Seconds per call of ``call(*p)`` over ``points`` (garbage collector paused)."""
    gc.disable()
    try:
        start = time.perf_counter()
        for p in points:
            call(*p)
        return (time.perf_counter() - start) / len(points)
    finally:
        gc.enable()


def _per_point(mapped: ca.Function, args: list[ca.DM], n: int) -> float:
    """Seconds per point of one call of a mapped Function on ``n`` points."""
    gc.disable()
    try:
        start = time.perf_counter()
        mapped(*args)
        return (time.perf_counter() - start) / n
    finally:
        gc.enable()


def _as_full(x: Any) -> np.ndarray:
    return np.atleast_2d(np.array(x, dtype=np.float64))


def _check(robot: Robot, alg: str, f: ca.Function, numeric: Callable[..., Any], point: tuple) -> float:
    """max |f - Pinocchio| at one state (crba: Pinocchio's upper triangle symmetrised)."""
    ref = _as_full(numeric(*point))
    if alg == "crba":
        ref = np.triu(ref) + np.triu(ref, 1).T
    got = _as_full(f(*point))
    return float(np.max(np.abs(got.reshape(ref.shape) - ref)))


def _median(xs: list[float]) -> float:
    return float(statistics.median(xs))


def bench_robot(name: str, repeats: int, n_map: int, n_numeric: int, n_python: int, jit_dir: str) -> dict:
    robot = load_robot(name)
    fid = robot.frame_id()
    rng = np.random.default_rng(0)
    n_states = max(n_map, n_numeric, n_python)
    Q = np.column_stack([robot.random_configuration(rng) for _ in range(n_states)])
    V = rng.uniform(-2.0, 2.0, (robot.nv, n_states))
    A = rng.uniform(-5.0, 5.0, (robot.nv, n_states))  # accelerations (rnea) or torques (aba)
    states = (Q, V, A)
    serialized = robot.model.saveToString()
    key = symbolic_dynamics(robot.model).key
    out: dict[str, Any] = {
        "robot": name,
        "nq": robot.nq,
        "nv": robot.nv,
        "end_effector": robot.end_effector,
        "frame_id": fid,
        "algorithms": {},
    }
    for alg in ALGORITHMS:
        get = _getter(alg, fid)
        f = get(robot.symbolic)
        numeric = _numeric(robot, alg, fid)
        n_in = f.n_in()
        cols = [tuple(np.ascontiguousarray(s[:, i]) for s in states[:n_in]) for i in range(n_states)]
        map_args = [ca.DM(s[:, :n_map]) for s in states[:n_in]]
        mapped = f.map(n_map, "serial")

        jit_error = None
        jit_compile_s = None
        jit_mapped = None
        jit_diff = None
        try:
            start = time.perf_counter()
            fj = jit_compiled(f, jit_dir, JIT_FLAGS)
            jit_compile_s = time.perf_counter() - start
            jit_mapped = fj.map(n_map, "serial")
            ref_out = mapped(*map_args)
            jit_diff = float(np.max(np.abs(np.array(jit_mapped(*map_args)) - np.array(ref_out))))
        except RuntimeError as exc:  # no compiler, failed dlopen, ...
            jit_error = str(exc).strip().splitlines()[-1][:300]

        # Warm-up (first calls allocate work vectors and fill caches).
        _per_call(numeric, cols[:50])
        _per_call(f, cols[:20])
        mapped(*map_args)

        runs: dict[str, list[float]] = {"pin": [], "py_call": [], "map": [], "jit_map": [], "gen": [], "cached": [],
                                        "cached_via_robot": []}
        for _ in range(repeats):
            runs["pin"].append(_per_call(numeric, cols[:n_numeric]))
            runs["py_call"].append(_per_call(f, cols[:n_python]))
            runs["map"].append(_per_point(mapped, map_args, n_map))
            if jit_mapped is not None:
                runs["jit_map"].append(_per_point(jit_mapped, map_args, n_map))
            fresh = SymbolicDynamics(robot.model, serialized, key)  # not in toolkit.symbolic._CACHE
            start = time.perf_counter()
            get(fresh)
            runs["gen"].append(time.perf_counter() - start)
            runs["cached"].append(_per_call(get, [(fresh,)] * N_CACHED))
            runs["cached_via_robot"].append(_per_call(lambda: get(robot.symbolic), [()] * N_CACHED))

        med = {k: (_median(v) if v else None) for k, v in runs.items()}
        base = med["pin"]
        out["algorithms"][alg] = {
            "function": str(f),
            "n_instructions": int(f.n_instructions()),
            "median_s": med,
            "ratio_vs_pin": {k: (v / base if v is not None else None) for k, v in med.items()
                             if k in ("py_call", "map", "jit_map")},
            "repeats_s": runs,
            "jit_compile_s": jit_compile_s,
            "jit_error": jit_error,
            "check_max_abs_diff_vs_pin": _check(robot, alg, f, numeric, cols[0]),
            "check_max_abs_diff_jit_vs_map": jit_diff,
        }
        del jit_mapped, mapped
    return out


def _fmt_us(seconds: float | None, base: float | None = None) -> str:
    if seconds is None:
        return "n/a"
    us = seconds * 1e6
    text = f"{us:.3g}" if us < 100 else f"{us:.0f}"
    if base:
        ratio = seconds / base
        text += f" (x{ratio:.2g})" if ratio < 10 else f" (x{ratio:.0f})"
    return text


def print_table(results: list[dict], settings: dict) -> None:
    print(
        f"\nmedians of {settings['repeats']} repeats; pin over {settings['n_numeric']} calls, py-call over "
        f"{settings['n_python']} calls, map/jit-map over N={settings['n_map']} points per call"
    )
    print("times in µs per point (per call); (xR) = ratio to numeric Pinocchio; jit s = one-off compile")
    header = ("robot", "algorithm", "instr", "pin", "py-call", "map", "jit-map", "jit s", "gen ms", "cached",
              "cached*")
    widths = (11, 9, 5, 6, 12, 12, 12, 5, 6, 6, 7)
    line = "  ".join(h.rjust(w) if i > 1 else h.ljust(w) for i, (h, w) in enumerate(zip(header, widths)))
    print(line)
    print("-" * len(line))
    for res in results:
        for alg, r in res["algorithms"].items():
            m = r["median_s"]
            base = m["pin"]
            row = (
                res["robot"],
                alg,
                str(r["n_instructions"]),
                _fmt_us(base),
                _fmt_us(m["py_call"], base),
                _fmt_us(m["map"], base),
                _fmt_us(m["jit_map"], base) if r["jit_error"] is None else "failed",
                f"{r['jit_compile_s']:.2f}" if r["jit_compile_s"] is not None else "n/a",
                f"{m['gen'] * 1e3:.2f}",
                _fmt_us(m["cached"]),
                _fmt_us(m["cached_via_robot"]),
            )
            print("  ".join(c.rjust(w) if i > 1 else c.ljust(w) for i, (c, w) in enumerate(zip(row, widths))))
    print("cached = repeated request on the same SymbolicDynamics; cached* = robot.symbolic.<alg>() "
          "(re-serialises + hashes the model)")
    for res in results:
        for alg, r in res["algorithms"].items():
            if r["jit_error"]:
                print(f"JIT failed for {res['robot']}/{alg}: {r['jit_error']}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, default=DEFAULT_JSON, help=f"output JSON (default {DEFAULT_JSON})")
    parser.add_argument("--repeats", type=int, default=5, help="repeats per measurement (default 5)")
    parser.add_argument("--quick", action="store_true", help="fewer points, for a fast check")
    parser.add_argument("--robots", nargs="+", default=list(ROBOTS), help="robots to run (default: %(default)s)")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")
    settings = {
        "repeats": args.repeats,
        "quick": args.quick,
        "n_map": 100 if args.quick else 1000,
        "n_numeric": 200 if args.quick else 2000,
        "n_python": 50 if args.quick else 500,
        "jit_options": {"compiler": "shell (gcc)", "flags": list(JIT_FLAGS)},
    }
    wall = time.perf_counter()
    results = []
    with tempfile.TemporaryDirectory(prefix="pinmpc_bench_jit_") as jit_dir:
        for name in args.robots:
            print(f"benchmarking {name} ...", flush=True)
            results.append(
                bench_robot(name, args.repeats, settings["n_map"], settings["n_numeric"], settings["n_python"],
                            jit_dir + os.sep)
            )
            gc.collect()  # unload JIT libraries before the folder goes
    wall = time.perf_counter() - wall
    print_table(results, settings)
    report = {
        "benchmark": "pinmpc dynamics: numeric Pinocchio vs bridge CasADi Functions",
        "settings": settings,
        "environment": {
            "python": sys.version.split()[0],
            "pinocchio": pin.__version__,
            "casadi": ca.__version__,
            "numpy": np.__version__,
            "platform": platform.platform(),
            "cpu_count": os.cpu_count(),
            "loadavg": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        },
        "units": "seconds; ratio_vs_pin = median / median of numeric Pinocchio",
        "wall_time_s": wall,
        "results": results,
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(report, indent=2) + "\n")
    print(f"\nwall time {wall:.1f} s; JSON written to {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
