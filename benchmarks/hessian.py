"""Exact vs Gauss-Newton Hessian: what ``OCPSolver(hessian='auto')`` chooses, and why.

For dynamics ẋ = f(x, u) above ``mpc.nlp.solver.LARGE_DYNAMICS_INSTRUCTIONS`` CasADi
instructions the exact Hessian of RK4 ∘ f is too large to compile, so it runs on CasADi's
virtual machine; 'auto' then compiles f once with its Jacobian
(``mpc.codegen.build.compiled_function``), lets the NLP call it, and gives IPOPT the Gauss-Newton
Hessian (the cost's; no second derivative of f). Rows (cold start: interpolation guess, no
warm start; same process, round-robin over the methods):

``arm``    seed 001's tracking problem, RK4, N = 100 (f: 92 instructions): auto = exact
           Hessian, FATROP, whole NLP compiled; against Gauss-Newton (IPOPT, compiled f).
``ur5``    UR5 joint-space tracking (``mpc.formulation.problem.joint_space_problem``), N = 40 with 2 RK4
           substeps (f: 1362 instructions): auto = Gauss-Newton; against the exact Hessian
           with FATROP and with IPOPT (VM: 21-44 MB of C, not compiled).
``pgk6``   the 6-PGK platform's tracking problem (``mpc.presets.pgk6.pgk6_problem``, N = 15, path
           constraints; f: 9 k instructions): auto = Gauss-Newton; against exact IPOPT (VM).
``ur5-mpc`` (closed loop) ``mpc.nlp.nmpc.joint_space_mpc_problem`` (N = 20, 0.05 s), 1 s of
           warm-started NMPC on UR5: auto (Gauss-Newton, IPOPT) against FATROP (exact, VM).

Per row and method: iterations, median solve time (``Plan.solve_time_s``), build time, cost,
replay error on the plant; the ratio to auto's median in the same run. Baselines on the VM
take minutes: ``--baseline-repeats`` (default 1). No speed is asserted.

Run::

    .venv/bin/python benchmarks/hessian.py [--repeats 5] [--quick]    # from the repository root

Writes ``out/bench/hessian.json``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent))

DEFAULT_JSON = Path(__file__).resolve().parent.parent / "out" / "bench" / "hessian.json"


def _problems(quick: bool) -> dict[str, tuple[Any, list[tuple[str, dict[str, Any]]]]]:
    from mpc.presets.pgk6 import pgk6_problem
    from mpc.presets.problems import joint_space_problem, seed_problem
    from toolkit.robot import load_robot

    ur5 = load_robot("ur5")
    ur5_steps, ur5_sub = (20, 4) if quick else (40, 2)
    return {
        "arm tracking RK4 N=100": (seed_problem("tracking", integrator="rk4", steps=100), [
            ("auto", {}), ("gauss-newton ipopt", {"solver": "ipopt", "hessian": "gauss-newton"})]),
        f"ur5 tracking N={ur5_steps}x{ur5_sub}": (
            joint_space_problem(ur5, "tracking", steps=ur5_steps, substeps=ur5_sub), [
                ("auto", {}), ("exact fatrop (VM)", {"solver": "fatrop", "hessian": "exact"}),
                ("exact ipopt (VM)", {"solver": "ipopt", "hessian": "exact"})]),
        "pgk6 tracking N=15": (pgk6_problem("tracking"), [
            ("auto", {}), ("exact ipopt (VM)", {"solver": "ipopt", "hessian": "exact"})]),
    }


def bench_solves(repeats: int, baseline_repeats: int, quick: bool) -> dict[str, Any]:
    from mpc.nlp.solver import OCPSolver

    out: dict[str, Any] = {}
    for label, (problem, methods) in _problems(quick).items():
        print(f"{label}: building {len(methods)} solvers", flush=True)
        solvers = {}
        for name, kw in methods:
            solver = kw.get("solver", "auto")
            opts = {k: v for k, v in kw.items() if k != "solver"}
            solvers[name] = OCPSolver(problem, solver, replay_substeps=10, **opts)
        plans: dict[str, list] = {name: [] for name in solvers}
        for r in range(repeats):
            for name, ocp in solvers.items():
                if name == "auto" or r < baseline_repeats:
                    plans[name].append(ocp.solve(initial_guess="interpolation"))
                    print(f"  {name}: {plans[name][-1].solve_time_s:.3f} s", flush=True)
        rows = {}
        for name, ocp in solvers.items():
            p = plans[name][-1]
            times = [pl.solve_time_s for pl in plans[name]]
            rows[name] = {"solver": ocp.solver_name, "hessian": ocp.hessian, "iterations": p.iterations,
                          "success": p.success, "status": p.status, "solve_s": times,
                          "median_solve_s": float(np.median(times)), "build_s": ocp.build_time_s, "cost": p.cost,
                          "replay_terminal_error": p.replay_terminal_error,
                          "nlp_compiled": bool(ocp.codegen.get("compiled")),
                          "dynamics_compiled": "dynamics" in ocp.codegen}
        base = rows["auto"]["median_solve_s"]
        for row in rows.values():
            row["x_auto"] = row["median_solve_s"] / base
            row["cost_rel_diff"] = (row["cost"] - rows["auto"]["cost"]) / abs(rows["auto"]["cost"])
        out[label] = rows
    return out


def bench_ur5_mpc(duration: float) -> dict[str, Any]:
    from mpc.control.closed_loop import run_closed_loop
    from mpc.nlp.nmpc import NMPC
    from mpc.presets.problems import joint_space_mpc_problem
    from toolkit.plant import Plant
    from toolkit.robot import load_robot

    ur5 = load_robot("ur5")
    problem = joint_space_mpc_problem(ur5)
    out = {}
    for name, solver in (("auto", "auto"), ("exact fatrop (VM)", "fatrop")):
        print(f"ur5 mpc: {name}", flush=True)
        ctrl = NMPC(problem, solver)
        res = run_closed_loop(ctrl, Plant(ur5, ctrl.dt), problem.x0, duration)
        t = res.step_solve_time_s
        out[name] = {"solver": ctrl.ocp.solver_name, "hessian": ctrl.ocp.hessian, "steps": int(t.size),
                     "first_step_s": float(t[0]), "median_warm_step_s": float(np.median(t[1:])),
                     "final_error": res.final_error, "failed_steps": int(np.sum(~res.step_success))}
    out["x_auto"] = out["exact fatrop (VM)"]["median_warm_step_s"] / out["auto"]["median_warm_step_s"]
    return out


def print_table(solves: dict[str, Any], mpc: dict[str, Any] | None) -> None:
    print(f"\n{'problem / method':<46}{'solver':>8}{'hessian':>14}{'iter':>6}{'median s':>10}{'x auto':>8}"
          f"{'build s':>9}{'cost':>12}{'Δcost':>10}{'replay':>10}")
    for label, rows in solves.items():
        for name, r in rows.items():
            print(f"{label + ' / ' + name:<46}{r['solver']:>8}{r['hessian']:>14}{r['iterations']:>6}"
                  f"{r['median_solve_s']:>10.3f}{r['x_auto']:>8.3g}{r['build_s']:>9.2f}{r['cost']:>12.6g}"
                  f"{r['cost_rel_diff']:>10.1e}{r['replay_terminal_error']:>10.1e}"
                  + ("" if r["success"] else f"  {r['status']}"))
    if mpc:
        a, e = mpc["auto"], mpc["exact fatrop (VM)"]
        print(f"\nUR5 NMPC, {a['steps']} steps: auto ({a['solver']}, {a['hessian']}) warm step median "
              f"{a['median_warm_step_s'] * 1e3:.1f} ms, final error {a['final_error']:.3g}; FATROP exact (VM) "
              f"{e['median_warm_step_s'] * 1e3:.1f} ms, final error {e['final_error']:.3g}: {mpc['x_auto']:.3g}x")


def main(argv: list[str] | None = None) -> int:
    import casadi as ca

    from toolkit.results import write_json

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5, help="solves of auto per row (default 5)")
    ap.add_argument("--baseline-repeats", type=int, default=1, help="solves of the other methods (default 1)")
    ap.add_argument("--quick", action="store_true", help="UR5 at N=20x4, no closed loop, 2 repeats")
    ap.add_argument("--json", type=Path, default=DEFAULT_JSON)
    args = ap.parse_args(argv)
    if args.repeats < 1 or args.baseline_repeats < 1:
        ap.error("--repeats and --baseline-repeats must be >= 1")
    repeats = 2 if args.quick else args.repeats
    wall = time.perf_counter()
    load_before = os.getloadavg()
    solves = bench_solves(repeats, min(args.baseline_repeats, repeats), args.quick)
    mpc = None if args.quick else bench_ur5_mpc(1.0)
    print_table(solves, mpc)
    report = {"benchmark": "exact vs Gauss-Newton Hessian (OCPSolver hessian='auto')",
              "settings": {"repeats": repeats, "baseline_repeats": args.baseline_repeats, "quick": args.quick},
              "environment": {"casadi": ca.__version__, "cpu_count": os.cpu_count(),
                              "loadavg_before": list(load_before), "loadavg_after": list(os.getloadavg())},
              "wall_time_s": time.perf_counter() - wall, "solves": solves, "ur5_mpc": mpc}
    write_json(args.json, report)
    print(f"\nwall time {report['wall_time_s']:.0f} s; load {load_before[0]:.2f} -> {os.getloadavg()[0]:.2f}; "
          f"JSON written to {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
