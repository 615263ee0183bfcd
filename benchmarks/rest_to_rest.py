"""Seed 001's rest-to-rest problems: our solvers vs the seed's report vs a plain CasADi Opti baseline.

What is run (docs/design.md, section "The 2-DoF planar arm"), on the 2-DoF planar arm from
x0 = (-5, -4, 0, 0) to xf = (π/2, 0, 0, 0), |u| ≤ 1000 N m, |q̇| ≤ 3π/2 rad/s:

* **seed rows**: every row of the seed's table, with the seed's settings (tracking Euler/RK4
  N = 100/50, lqr Euler 100, min-time Euler 100, min-time-energy RK4 50, one integrator step
  per interval);
* **default rows**: our recommendation per objective: RK4 at the seed's N (the package's
  ``SEED_SETTINGS``) with the smallest number of integrator substeps per interval whose
  controls, replayed on the plant (fine RK4, 50 steps per interval), end within 1e-3 of x_f.
  The substeps are searched in every run (one cold solve per candidate on CasADi's virtual
  machine, doubling then bisection guided by RK4's error order; the probes are in the JSON).
  When the default coincides with a seed row (tracking RK4 100 needs no substeps), that row
  is marked "seed + default" instead of repeated.

Methods, per row, all in the same process, built once, then solved ``--repeats`` times from
the same cold start (interpolation initial guess, no warm start), round-robin over the methods
so that the load of the shared machine hits them alike:

``auto``      ``OCPSolver(problem, "auto")``: FATROP for a fixed horizon, IPOPT for a free one;
              NLP compiled to C (cached in ~/.cache/pinmpc/codegen; above 4 MB of C it stays on
              CasADi's virtual machine, see ``vm`` in the table).
``ipopt``     ``OCPSolver(problem, "ipopt")``; ``fatrop`` likewise (a free horizon as a state T_k with
              T_{k+1} = T_k, so that the NLP stays stage-wise). A line
              that is the very solver ``auto`` chose says "= auto" and repeats auto's numbers.
``opti``      the baseline: plain ``casadi.Opti`` written the textbook way: MX variables X (4, N+1),
              U (2, N) (and T for a free horizon, dt = T/N, same bounds on T as ours), the same
              Euler/RK4 steps of the bridge's ABA Function, constraints by ``subject_to``,
              ``opti.minimize``, default IPOPT options, same initial guess as ours, no scaling.

How to read the table (one line per row and method):

``it``          solver iterations (identical over the repeats: same start, deterministic).
``median ms``   median over the repeats of the time inside the solver call (ours: ``Plan.solve_time_s``,
                the ``nlpsol`` call; opti: the ``opti.solve()`` call, which adds Opti's own
                bookkeeping); ``first ms`` the first solve after the build; build time is separate
                (JSON).
``cost``        the unscaled objective J (rectangle rule over the intervals); ``T`` the horizon (s);
``replay``      ‖x(T) − x_f‖ when the controls are replayed on the plant: small only when the
                transcription is accurate (Euler rows are not, whatever the solver says).
``seed``        the seed's reported iterations and time (MATLAB + CasADi + IPOPT, another machine):
                context, not a bar.
``x opti``      speed-up: opti median / this method's median (same row, same run).
``Δcost``       (J − J_opti) / |J_opti|: near 0 means the same optimum; large means another local
                optimum (see min-time-energy) or a failure.

The machine is shared (2 cores, other jobs): ``os.getloadavg()`` is recorded before every row and
printed; absolute times drift with it, ratios less. No speed is asserted. The goal (tracking
RK4 N = 100: auto ≤ 25 ms and ≥ 8x faster than opti, ``GOAL_MS``, ``GOAL_RATIO``) is checked and
printed as met or not met, not asserted.

Run::

    .venv/bin/python benchmarks/rest_to_rest.py [--quick]    # from the repository root

Options: ``--repeats R`` (default 5), ``--quick`` (repeats 2, no opti baseline on the rows with
substeps > 1, which are the slow ones), ``--rows SUBSTR`` (only rows whose label contains it,
e.g. ``"tracking RK4 N=100"``), ``--json`` (default out/bench/rest_to_rest.json), ``--md``
(default out/bench/rest_to_rest.md). With a warm codegen cache the default run takes a few
minutes, most of it the Opti baseline of the min-time-energy default row; with a cold cache,
gcc adds a few seconds per new NLP (minutes for large RK4 substeps).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import sys
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin

from mpc.exceptions import SolverError
from mpc.nlp.solver import OCPSolver
from mpc.presets.problems import seed_problem
from toolkit.plant import replay_on_robot
from toolkit.robot import load_robot

DEFAULT_OUT = Path(__file__).resolve().parent.parent / "out" / "bench"
REPLAY_TOL = 1e-3
MAX_SUBSTEPS = 32
# Goal: tracking RK4 N = 100 solved by 'auto' in ≤ 25 ms and ≥ 8x faster than the Opti baseline.
GOAL_MS, GOAL_RATIO = 25.0, 8.0

# The seed's report (docs/design.md, section "The rest-to-rest problems"): (objective, integrator, N)
# -> iterations, time (s), T.
SEED_REPORT: dict[tuple[str, str, int], dict[str, Any]] = {
    ("tracking", "euler", 100): {"iterations": 98, "time_s": 15.8},
    ("tracking", "euler", 50): {"iterations": 77, "time_s": 5.5},
    ("tracking", "rk4", 100): {"iterations": 126, "time_s": 55.7},
    ("tracking", "rk4", 50): {"iterations": 72, "time_s": 11.1},
    ("lqr", "euler", 100): {"iterations": 72, "time_s": 12.1},
    ("min-time", "euler", 100): {"iterations": 88, "time_s": 2.7, "T": 2.26},
    ("min-time-energy", "rk4", 50): {"iterations": 377, "time_s": 40.0, "T": 8.8},
}
# Our default discretisation per objective before the substeps search (mpc.formulation.problem.SEED_SETTINGS
# gives the steps; the integrator is RK4 for every objective).
DEFAULT_STEPS = {"tracking": 100, "lqr": 100, "min-time": 100, "min-time-energy": 50}


@dataclass
class Row:
    objective: str
    integrator: str
    steps: int
    substeps: int
    kind: str  # "seed", "default" or "seed + default"

    @property
    def label(self) -> str:
        sub = f" x{self.substeps}" if self.substeps > 1 else ""
        return f"{self.objective} {self.integrator.upper() if self.integrator == 'rk4' else 'Euler'} N={self.steps}{sub}"

    @property
    def seed(self) -> dict[str, Any] | None:
        return SEED_REPORT.get((self.objective, self.integrator, self.steps)) if self.substeps == 1 else None

    def problem(self):
        return seed_problem(self.objective, integrator=self.integrator, steps=self.steps, substeps=self.substeps)


def _load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


# -- the baseline --------------------------------------------------------------------------------
class OptiBaseline:
    """Plain CasADi Opti + IPOPT, the textbook way, for one RestToRestProblem."""

    def __init__(self, problem, X_guess: np.ndarray, U_guess: np.ndarray, T_guess: float):
        start = time.perf_counter()
        pb = problem
        self.problem = pb
        n, N = pb.nq, pb.steps
        aba = load_robot("planar_2dof").symbolic.aba()  # the bridge's Pinocchio ABA Function
        opti = ca.Opti()
        X = opti.variable(2 * n, N + 1)
        U = opti.variable(n, N)
        if pb.free_time:
            T = opti.variable()
            opti.subject_to(opti.bounded(pb.time_bounds[0], T, pb.time_bounds[1]))
        else:
            T = pb.horizon
        dt = T / N
        h = dt / pb.substeps

        def f(x, u):
            return ca.vertcat(x[n:], aba(x[:n], x[n:], u))

        xf = ca.DM(pb.xf)
        J = 0
        for k in range(N):
            x, u = X[:, k], U[:, k]
            for _ in range(pb.substeps):
                if pb.integrator == "euler":
                    x = x + h * f(x, u)
                else:
                    k1 = f(x, u)
                    k2 = f(x + h / 2 * k1, u)
                    k3 = f(x + h / 2 * k2, u)
                    k4 = f(x + h * k3, u)
                    x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            opti.subject_to(X[:, k + 1] == x)
            xk, uk = X[:, k], U[:, k]
            name = pb.objective.name
            if name == "tracking":
                stage = ca.sumsqr(xk[:n] - xf[:n])
            elif name == "lqr":
                stage = ca.sumsqr(xk - xf) + ca.sumsqr(uk)  # Q = I, R = I (the seed's)
            elif name == "min-time":
                stage = 1
            elif name == "min-time-energy":
                stage = 1 + ca.sumsqr(uk)
            else:
                raise ValueError(name)
            J = J + dt * stage
        opti.minimize(J)
        opti.subject_to(X[:, 0] == pb.x0)
        opti.subject_to(X[:, N] == pb.xf)
        for i in range(n):
            opti.subject_to(opti.bounded(-pb.u_max[i], U[i, :], pb.u_max[i]))
            opti.subject_to(opti.bounded(-pb.v_max[i], X[n + i, :], pb.v_max[i]))
        opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes"})
        self.opti, self.X, self.U, self.T, self.J = opti, X, U, T, J
        self.guess = (X_guess, U_guess, T_guess)
        # Construct the NLP solver now, so that the build is not timed with the first solve.
        adv = opti.advanced
        adv.bake()
        adv.solve_prepare()
        self.build_time_s = time.perf_counter() - start
        self.last: dict[str, Any] | None = None

    def solve(self) -> dict[str, Any]:
        opti, pb = self.opti, self.problem
        Xg, Ug, Tg = self.guess
        opti.set_initial(self.X, Xg.T)
        opti.set_initial(self.U, Ug.T)
        if pb.free_time:
            opti.set_initial(self.T, Tg)
        t0 = time.perf_counter()
        try:
            sol = opti.solve()
            ok = True
        except RuntimeError:
            sol = opti.debug
            ok = False
        elapsed = time.perf_counter() - t0
        st = sol.stats()
        U = np.atleast_2d(np.array(sol.value(self.U))).reshape(pb.nu, pb.steps).T
        X = np.array(sol.value(self.X)).reshape(pb.nx, pb.steps + 1).T
        T = float(sol.value(self.T)) if pb.free_time else float(pb.horizon)
        self.last = {"u": U, "x": X, "T": T}
        return {"success": bool(ok and st.get("success", False)), "status": str(st.get("return_status")),
                "iterations": int(st.get("iter_count", -1)), "solve_time_s": elapsed,
                "cost": float(sol.value(self.J)), "T": T,
                "terminal_error": float(np.linalg.norm(X[-1] - pb.xf))}

    def replay_error(self) -> float:
        pb, last = self.problem, self.last
        xr = replay_on_robot(pb.model.robot, pb.x0, last["u"], last["T"] / pb.steps, substeps=50)
        return float(np.linalg.norm(xr[-1] - pb.xf))


# -- our solvers ------------------------------------------------------------------------------------
def _ours_once(solver: OCPSolver, first: bool) -> dict[str, Any]:
    plan = solver.solve()
    out = {"success": plan.success, "status": plan.status, "iterations": plan.iterations,
           "solve_time_s": plan.solve_time_s, "cost": plan.cost, "T": plan.T,
           "terminal_error": plan.terminal_error, "constraint_violation": plan.constraint_violation,
           "solver": plan.solver}
    if first:
        out["replay_terminal_error"] = plan.replay_terminal_error
        out["u"] = plan.u
    if "fallback_from" in plan.extra:
        out["fallback_from"] = plan.extra["fallback_from"]
    return out


# -- the substeps search ----------------------------------------------------------------------------
def search_substeps(objective: str, steps: int, tol: float = REPLAY_TOL, log=print) -> dict[str, Any]:
    """Smallest RK4 substeps whose cold-start 'auto' solution replays within ``tol`` of x_f.

    One solve per candidate on CasADi's virtual machine (no compilation: the search must not
    depend on the state of the codegen cache). Candidates: 1, then doubling, the step capped by a
    prediction from RK4's observed error order on the last two failures; then bisection between
    the largest failure and the smallest success (first midpoint again by the prediction).
    Assumes the replay error decreases with substeps (the probes, kept in the result, show it).
    """
    start = time.perf_counter()
    probes: dict[int, dict[str, Any]] = {}

    def probe(s: int) -> bool:
        pb = seed_problem(objective, integrator="rk4", steps=steps, substeps=s)
        plan = OCPSolver(pb, "auto", compile=False).solve()
        probes[s] = {"success": plan.success, "replay_terminal_error": plan.replay_terminal_error,
                     "iterations": plan.iterations, "cost": plan.cost, "T": plan.T, "solver": plan.solver,
                     "solve_time_s_vm": plan.solve_time_s}
        ok = plan.success and plan.replay_terminal_error <= tol
        log(f"  search {objective} RK4 N={steps}: substeps {s:2d} -> replay {plan.replay_terminal_error:.2e} "
            f"({'ok' if ok else 'too large' if plan.success else 'solver failed'})")
        return ok

    def predict(a: int, b: int) -> float | None:
        ea, eb = probes[a]["replay_terminal_error"], probes[b]["replay_terminal_error"]
        if not (ea > eb > 0) or b <= a:
            return None
        order = math.log(ea / eb) / math.log(b / a)
        return b * (eb / tol) ** (1.0 / order) if order > 0.5 else None

    fails: list[int] = []
    s, found = 1, None
    while s <= MAX_SUBSTEPS:
        if probe(s):
            found = s
            break
        fails.append(s)
        nxt = 2 * s
        if len(fails) >= 2 and (p := predict(fails[-2], fails[-1])) is not None:
            nxt = min(nxt, max(s + 1, math.ceil(p)))
        s = min(nxt, MAX_SUBSTEPS) if s < MAX_SUBSTEPS else MAX_SUBSTEPS + 1
    if found is not None and fails:
        lo, hi = fails[-1], found
        while hi - lo > 1:
            p = predict(lo, hi)
            mid = min(max(math.ceil(p) if p is not None else (lo + hi) // 2, lo + 1), hi - 1)
            if probe(mid):
                hi = mid
            else:
                lo = mid
        found = hi
    return {"objective": objective, "integrator": "rk4", "steps": steps, "tol": tol, "substeps": found,
            "probes": {str(k): v for k, v in sorted(probes.items())}, "time_s": time.perf_counter() - start}


# -- one row ------------------------------------------------------------------------------------------
def run_row(row: Row, repeats: int, with_baseline: bool, log=print) -> dict[str, Any]:
    load_before = _load()
    pb = row.problem()
    methods: dict[str, Any] = {}
    built: dict[str, Any] = {}
    t_row = time.perf_counter()

    auto = OCPSolver(pb, "auto")
    built["auto"] = auto
    for name in ("ipopt", "fatrop"):
        if name == auto.solver_name:
            methods[name] = {"same_as_auto": True}
            continue
        built[name] = OCPSolver(pb, name)
    if with_baseline:
        X0, Ut0, T0 = auto.transcription.layout.unpack(auto.transcription.initial_guess("interpolation"))
        built["opti"] = OptiBaseline(pb, X0, Ut0 * pb.u_max, auto.problem.nominal_horizon())

    runs: dict[str, list[dict[str, Any]]] = {k: [] for k in built}
    for r in range(repeats):
        for name, obj in built.items():
            if name == "opti":
                runs[name].append(obj.solve())
            else:
                runs[name].append(_ours_once(obj, first=(r == 0)))

    base_cost = None
    for name, obj in built.items():
        rs = runs[name]
        times = [x["solve_time_s"] for x in rs]
        first = rs[0]
        m: dict[str, Any] = {
            "available": True,
            "solver": first.get("solver", "ipopt (Opti)") if name != "opti" else "ipopt (Opti, MX)",
            "success": all(x["success"] for x in rs),
            "status": first["status"],
            "iterations": first["iterations"],
            "iterations_all": sorted({x["iterations"] for x in rs}),
            "solve_time_median_s": statistics.median(times),
            "solve_time_first_s": times[0],
            "solve_time_min_s": min(times),
            "solve_time_max_s": max(times),
            "solve_times_s": times,
            "build_time_s": obj.build_time_s,
            "cost": first["cost"],
            "T": first["T"],
            "terminal_error": first["terminal_error"],
        }
        if name == "opti":
            m["replay_terminal_error"] = obj.replay_error()
            base_cost = m["cost"]
        else:
            m["replay_terminal_error"] = first["replay_terminal_error"]
            m["constraint_violation"] = first["constraint_violation"]
            cg = obj.codegen or {}
            m["compiled"] = bool(cg.get("compiled", False))
            m["codegen"] = {k: cg.get(k) for k in ("compiled", "cached", "generate_s", "compile_s", "source_bytes")}
            if "fallback_from" in first:
                m["fallback_from"] = first["fallback_from"]
        methods[name] = m
    # Comparisons with the baseline: speed-up and cost difference, and controls difference.
    if "opti" in methods:
        b = methods["opti"]
        ub = built["opti"].last["u"]
        for name in ("auto", "ipopt", "fatrop"):
            m = methods.get(name, {})
            if not m.get("available", True) or m.get("same_as_auto"):
                continue
            m["speedup_vs_opti"] = b["solve_time_median_s"] / m["solve_time_median_s"]
            m["cost_rel_diff_vs_opti"] = (m["cost"] - b["cost"]) / abs(b["cost"])
            u = runs[name][0]["u"]
            m["u_max_abs_diff_vs_opti_Nm"] = float(np.max(np.abs(u - ub)))
    for name in ("ipopt", "fatrop"):
        if methods[name].get("same_as_auto"):
            methods[name] = {**methods["auto"], "same_as_auto": True}
    result = {"label": row.label, "kind": row.kind, "objective": row.objective, "integrator": row.integrator,
              "steps": row.steps, "substeps": row.substeps, "free_time": pb.free_time,
              "horizon": pb.horizon, "seed_report": row.seed, "repeats": repeats,
              "baseline_run": with_baseline, "methods": methods, "loadavg_before": load_before,
              "loadavg_after": _load(), "row_wall_time_s": time.perf_counter() - t_row}
    a = methods["auto"]
    line = (f"{row.label:<32} auto={a['solver']:<6} it {a['iterations']:3d} median {a['solve_time_median_s'] * 1e3:8.1f} ms "
            f"cost {a['cost']:.6g} replay {a['replay_terminal_error']:.1e}")
    if "opti" in methods:
        line += (f" | opti it {methods['opti']['iterations']} {methods['opti']['solve_time_median_s'] * 1e3:.0f} ms "
                 f"x{a['speedup_vs_opti']:.0f}")
    log(line + f"  (load {load_before[0]}, row {result['row_wall_time_s']:.0f} s)")
    return result


# -- output -------------------------------------------------------------------------------------------
def _fmt_ms(x: float | None) -> str:
    if x is None:
        return "–"
    ms = x * 1e3
    return f"{ms:.1f}" if ms < 100 else f"{ms:.0f}"


def _fmt_cost(x: float) -> str:
    return f"{x:.7g}" if abs(x) < 1e4 else f"{x:.6g}"


def markdown(report: dict[str, Any]) -> str:
    lines = []
    meta = report["machine"]
    lines.append(f"# Rest-to-rest benchmark (seed 001), {report['started_utc']}")
    lines.append("")
    lines.append(f"{meta['cpu']} ({meta['cpu_count']} cores), load average (1, 5, 15 min) at start "
                 f"{meta['loadavg_start']}, at end {meta['loadavg_end']}; casadi {meta['casadi']}, "
                 f"pinocchio {meta['pinocchio']}; repeats {report['settings']['repeats']}; "
                 f"run time {report['run_time_s']:.0f} s.")
    lines.append("")
    lines.append("| row | kind | method | ok | it | median ms | first ms | cost | T s | replay | seed it | seed s | x opti | Δcost |")
    lines.append("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for res in report["rows"]:
        seed = res["seed_report"] or {}
        for name in ("auto", "ipopt", "fatrop", "opti"):
            m = res["methods"].get(name)
            if m is None:
                continue
            if not m.get("available", True):
                lines.append(f"| {res['label']} | {res['kind']} | {name} | n/a | | | | | | | | | | |")
                continue
            label = name
            if name == "auto":
                label = f"auto → {m['solver']}" + ("" if m.get("compiled", True) else " (vm)")
                if "fallback_from" in m:
                    label += " (fatrop failed, fell back)"
            elif m.get("same_as_auto"):
                label = f"{name} (= auto)"
            elif name != "opti" and not m.get("compiled", True):
                label += " (vm)"
            sp = m.get("speedup_vs_opti")
            dc = m.get("cost_rel_diff_vs_opti")
            seed_it = seed.get("iterations", "") if name == "auto" else ""
            seed_s = seed.get("time_s", "") if name == "auto" else ""
            if name == "auto" and "T" in seed:
                seed_s = f"{seed['time_s']} (T {seed['T']})"
            lines.append(
                f"| {res['label']} | {res['kind']} | {label} | {'yes' if m['success'] else '**no**'} | "
                f"{m['iterations']} | {_fmt_ms(m['solve_time_median_s'])} | {_fmt_ms(m['solve_time_first_s'])} | "
                f"{_fmt_cost(m['cost'])} | {m['T']:.4f} | {m['replay_terminal_error']:.1e} | {seed_it} | {seed_s} | "
                f"{'' if sp is None or m.get('same_as_auto') else f'{sp:.0f}x' if sp >= 10 else f'{sp:.1f}x'} | "
                f"{'' if dc is None or m.get('same_as_auto') else f'{dc:+.1e}'} |")
        if not res["baseline_run"]:
            lines.append(f"| {res['label']} | {res['kind']} | opti | skipped (--quick) | | | | | | | | | | |")
    lines.append("")
    lines.append("Substeps search (RK4, seed's N, smallest substeps with replay ≤ 1e-3, cold 'auto' solves):")
    lines.append("")
    for s in report["substeps_search"]:
        probes = ", ".join(f"{k}: {v['replay_terminal_error']:.1e}" for k, v in s["probes"].items())
        lines.append(f"- {s['objective']} N={s['steps']}: **{s['substeps']}** substeps (probes {probes}; {s['time_s']:.0f} s)")
    g = report.get("goal")
    if g:
        lines.append("")
        lines.append(f"Goal: tracking RK4 N=100, auto ≤ {GOAL_MS:.0f} ms and ≥ {GOAL_RATIO:.0f}x faster than opti: "
                     f"auto {g['auto_median_ms']:.1f} ms ({'met' if g['time_met'] else '**not met**'}), "
                     f"opti {g['opti_median_ms']:.0f} ms, speed-up {g['speedup']:.0f}x "
                     f"({'met' if g['ratio_met'] else '**not met**'}); load average before the row {g['loadavg']}.")
    return "\n".join(lines) + "\n"


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items() if k != "u"}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=None, help="solves per method and row (default 5; 2 with --quick)")
    ap.add_argument("--quick", action="store_true", help="repeats 2, no opti baseline on rows with substeps > 1")
    ap.add_argument("--rows", default=None, help="only rows whose label contains this text")
    ap.add_argument("--json", type=Path, default=DEFAULT_OUT / "rest_to_rest.json")
    ap.add_argument("--md", type=Path, default=DEFAULT_OUT / "rest_to_rest.md")
    args = ap.parse_args(argv)
    repeats = args.repeats if args.repeats is not None else (2 if args.quick else 5)
    if repeats < 1:
        ap.error("--repeats must be >= 1")
    started = time.perf_counter()
    started_utc = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    load_start = _load()

    def log(msg: str) -> None:
        print(msg, flush=True)

    log(f"rest-to-rest benchmark: repeats {repeats}, load average {load_start}")
    seed_rows = [Row(o, i, n, 1, "seed") for (o, i, n) in SEED_REPORT]
    searches = []
    default_rows: list[Row] = []
    for obj, steps in DEFAULT_STEPS.items():
        labels = [r.label for r in seed_rows if r.objective == obj] + [f"{obj} RK4 N={steps}"]
        if args.rows and not any(args.rows in lab for lab in labels):
            continue
        res = search_substeps(obj, steps, log=log)
        searches.append(res)
        if res["substeps"] is None:
            log(f"  {obj}: no substeps <= {MAX_SUBSTEPS} reaches replay <= {REPLAY_TOL}")
            continue
        cand = Row(obj, "rk4", steps, res["substeps"], "default")
        same = [r for r in seed_rows if (r.objective, r.integrator, r.steps, r.substeps) ==
                (cand.objective, cand.integrator, cand.steps, cand.substeps)]
        if same:
            same[0].kind = "seed + default"
        else:
            default_rows.append(cand)
    rows = [r for r in seed_rows + default_rows if args.rows is None or args.rows in r.label]

    results = []
    for row in rows:
        with_baseline = not (args.quick and row.substeps > 1)
        try:
            results.append(run_row(row, repeats, with_baseline, log=log))
        except (SolverError, RuntimeError) as exc:  # report, keep going
            log(f"{row.label}: ERROR {exc}")
            results.append({"label": row.label, "kind": row.kind, "error": str(exc)})

    goal = None
    for res in results:
        if res.get("objective") == "tracking" and res["integrator"] == "rk4" and res["steps"] == 100 \
                and res["substeps"] == 1 and "opti" in res["methods"]:
            a, b = res["methods"]["auto"], res["methods"]["opti"]
            goal = {"auto_median_ms": a["solve_time_median_s"] * 1e3, "opti_median_ms": b["solve_time_median_s"] * 1e3,
                    "speedup": a["speedup_vs_opti"], "time_met": a["solve_time_median_s"] * 1e3 <= GOAL_MS,
                    "ratio_met": a["speedup_vs_opti"] >= GOAL_RATIO, "loadavg": res["loadavg_before"],
                    "auto_solver": a["solver"]}
    report = {
        "benchmark": "rest_to_rest",
        "started_utc": started_utc,
        "settings": {"repeats": repeats, "quick": args.quick, "rows_filter": args.rows, "replay_tol": REPLAY_TOL,
                     "replay_substeps": 50, "initial_guess": "interpolation", "tol_ours": 1e-8,
                     "opti_ipopt_options": "defaults + print_level 0, sb yes"},
        "machine": {"cpu": _cpu_name(), "cpu_count": os.cpu_count(), "python": platform.python_version(),
                    "casadi": ca.__version__, "pinocchio": pin.__version__, "numpy": np.__version__,
                    "loadavg_start": load_start},
        "substeps_search": searches,
        "rows": [r for r in results if "error" not in r],
        "errors": [r for r in results if "error" in r],
        "goal": goal,
    }
    report["machine"]["loadavg_end"] = _load()
    report["run_time_s"] = time.perf_counter() - started
    md = markdown(report)
    for path, text in ((args.json, json.dumps(_jsonable(report), indent=1) + "\n"), (args.md, md)):
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    print()
    print(md)
    print(f"wrote {args.json} and {args.md} ({report['run_time_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
