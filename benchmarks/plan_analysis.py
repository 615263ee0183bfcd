"""What a solve saves by leaving the plan's analysis until it is asked for.

``OCPSolver.solve`` returns a :class:`mpc.nlp.plan.Plan` that holds what the solver produced;
its analysis (the open-loop replay on the plant, the feedback gains K along the plan, the
feedback replay and the discretisation check, :mod:`mpc.analysis`) is computed the first
time one of its attributes is read. The NMPC reads none of it, and warm-starts from the
previous plan's shifted vectors instead of a copy of the plan. Both measured, in one process:

``step`` rows   one NMPC step (``NMPC.make_step``, warm-started, the plant's simulation not
                timed) now, against the same step followed by the work the step did before
                (timed together, step by step, so that both see the same load): the
                ``replay_x`` / ``replay_terminal_error`` stand-ins that every solve filled,
                the whole plan it built (the previous 31-field ``Plan``) and the copy of it
                that carried the warm start. Cases: the seed arm's
                ``mpc.presets.seed_mpc_problem`` and UR5's ``joint_space_mpc_problem`` (6 DoF).
                A loop without that work must apply the same torques with the same
                iterations; the removed work is also timed alone (``removed_us``).
``solve`` rows  one cold solve (interpolation guess) now, against the solve plus its whole
                analysis when asked (what every solve computed before): the seed's
                ``seed_problem("tracking", integrator="rk4", steps=100)`` and UR5's
                ``joint_space_problem``. The optimum (cost, iterations, status) must be the
                same whether the analysis is asked or not.

Per row: median and p99 (ms) of the baseline (now) and of the compared path, their ratio to
the baseline's median. The garbage collector is paused while timing; OpenBLAS runs
single-threaded unless ``OPENBLAS_NUM_THREADS`` is set. No speed is asserted.

Run::

    .venv/bin/python benchmarks/plan_analysis.py [--repeats 5] [--quick]    # from the repository root

Writes ``out/bench/plan_analysis.json``.
"""

from __future__ import annotations

import math
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before NumPy loads OpenBLAS

import argparse
import gc
import sys
import time
from dataclasses import fields, make_dataclass
from pathlib import Path
from typing import Any

import numpy as np

DEFAULT_JSON = Path(__file__).resolve().parent.parent / "out" / "bench" / "plan_analysis.json"

#: The fields of the plan every solve built before the analysis was asked for (31): the NMPC
#: copied one per step to carry its warm start.
OLD_PLAN_FIELDS = (
    "objective", "integrator", "steps", "substeps", "solver", "success", "status", "iterations", "solve_time_s",
    "build_time_s", "wall_time_s", "cost", "T", "t", "x", "u", "constraint_violation", "replay_x",
    "replay_terminal_error", "terminal_error", "K", "feedback_replay_x", "feedback_replay_terminal_error",
    "feedback_saturated_intervals", "discretisation_error", "substeps_needed", "rk4_substeps_needed",
    "discretisation", "initial_guess", "robot", "extra", "w", "lam_w", "lam_g")
OldPlan = make_dataclass("OldPlan", [(name, Any) for name in OLD_PLAN_FIELDS])


def _stats_ms(times_s: list[float]) -> dict[str, float]:
    t = np.asarray(times_s) * 1e3
    return {"median_ms": float(np.median(t)), "p99_ms": float(np.percentile(t, 99)), "n": int(t.size)}


# -- per NMPC step ----------------------------------------------------------------------------
def _old_step_work(ctrl, plan) -> None:
    """What a step did before besides the solve: the solve's replay stand-ins (replay_x =
    x, its terminal error against the target) and the 31-field plan it filled, then the copy
    of that plan that carried the next warm start (the shifts of w and lam_w into it are
    done now as then, into a :class:`~mpc.nlp.plan.WarmStart`, so they are not repeated here)."""
    pb = ctrl.problem
    xr = plan.x.copy()
    replay_error = pb.terminal_error(xr[-1], pb.xf)  # the cases track their problem's x_f
    values = dict.fromkeys(OLD_PLAN_FIELDS)
    values.update({f.name: getattr(plan, f.name) for f in fields(plan) if f.name in values})  # not the analysis
    values.update(replay_x=xr, replay_terminal_error=replay_error)
    old = OldPlan(**values)
    OldPlan(**{**old.__dict__})


def _closed_loop(ctrl, plant, x0: np.ndarray, steps: int, old_work: bool) -> tuple[dict[str, list[float]], np.ndarray]:
    """Per step: the time (s) of ``make_step`` ('now') and, with ``old_work``, of the same step
    followed by :func:`_old_step_work` ('now + old per-step work', the same step paired, so
    that the machine's load affects both alike); and the torques applied."""
    times: dict[str, list[float]] = {"now": [], "now + old per-step work": []}
    us = []
    clock = time.perf_counter
    y = plant.reset(x0)
    gc.disable()
    try:
        for _ in range(steps):
            start = clock()
            u = ctrl.make_step(y)
            stepped = clock()
            if old_work:
                _old_step_work(ctrl, ctrl.plan)
                times["now + old per-step work"].append(clock() - start)
            times["now"].append(stepped - start)
            us.append(u)
            y = plant.make_step(u)
    finally:
        gc.enable()
    return times, np.array(us)


def bench_steps(repeats: int, quick: bool) -> dict[str, Any]:
    from mpc.nlp.nmpc import NMPC
    from mpc.presets.problems import joint_space_mpc_problem, seed_mpc_problem
    from toolkit.plant import Plant
    from toolkit.robot import load_robot

    arm, ur5 = load_robot("planar_2dof"), load_robot("ur5")
    cases = {"arm seed_mpc_problem": (arm, seed_mpc_problem(arm), 2.0 if quick else 5.0),
             "ur5 joint_space_mpc_problem": (ur5, joint_space_mpc_problem(ur5), 0.5 if quick else 2.0)}
    out: dict[str, Any] = {}
    for label, (robot, problem, duration) in cases.items():
        print(f"{label}: building", flush=True)
        ctrl = NMPC(problem, time_budget=math.inf)  # every solve to convergence: the rows compare the same work
        steps = int(round(duration / ctrl.dt))
        # The old work changes nothing the controller computes: the same torques and iterations without it.
        ctrl.reset()
        _, plain_u = _closed_loop(ctrl, Plant(robot, ctrl.dt), problem.x0, steps, old_work=False)
        plain_iterations = [rec.iterations for rec in ctrl.records]
        times: dict[str, list[float]] = {"now": [], "now + old per-step work": []}
        for r in range(repeats):
            ctrl.reset()
            t, u = _closed_loop(ctrl, Plant(robot, ctrl.dt), problem.x0, steps, old_work=True)
            for name in times:
                times[name] += t[name][1:]  # step 0 is the cold solve from the interpolation guess
            print(f"  repeat {r + 1}: {np.median(t['now'][1:]) * 1e3:.2f} ms/step now, "
                  f"{np.median(t['now + old per-step work'][1:]) * 1e3:.2f} with the old work", flush=True)
        same_torques = bool(np.array_equal(plain_u, u))
        same_iterations = plain_iterations == [rec.iterations for rec in ctrl.records]
        alone = []  # the removed work alone, on the last plan
        for _ in range(200):
            start = time.perf_counter()
            _old_step_work(ctrl, ctrl.plan)
            alone.append(time.perf_counter() - start)
        rows = {name: _stats_ms(t) for name, t in times.items()}
        base = rows["now"]["median_ms"]
        for row in rows.values():
            row["x_baseline"] = row["median_ms"] / base
        out[label] = {"solver": ctrl.ocp.solver_name, "hessian": ctrl.ocp.hessian, "N": problem.steps,
                      "steps_per_loop": steps, "rows": rows,
                      "removed_us": {"median": float(np.median(alone) * 1e6),
                                     "p99": float(np.percentile(alone, 99) * 1e6)},
                      "same_torques": same_torques, "same_iterations": same_iterations}
    return out


# -- per solve ---------------------------------------------------------------------------------
def bench_solves(repeats: int, quick: bool) -> dict[str, Any]:
    from mpc.nlp.solver import OCPSolver
    from mpc.presets.problems import joint_space_problem, seed_problem
    from toolkit.robot import load_robot

    ur5 = load_robot("ur5")
    ur5_settings = dict(steps=20, substeps=2) if quick else {}
    cases = {"arm seed tracking rk4 N=100": seed_problem("tracking", integrator="rk4", steps=100),
             "ur5 joint_space_problem": joint_space_problem(ur5, **ur5_settings)}
    out: dict[str, Any] = {}
    for label, problem in cases.items():
        print(f"{label}: building", flush=True)
        ocp = OCPSolver(problem)
        solve_s, analysis_s, optima = [], [], {"not asked": set(), "asked": set()}
        for r in range(repeats):
            gc.disable()
            try:
                start = time.perf_counter()
                plain = ocp.solve()
                solve_s.append(time.perf_counter() - start)
                asked = ocp.solve()
                start = time.perf_counter()
                asked.analysis, asked.replay_x, asked.replay_terminal_error  # everything a solve computed before
                analysis_s.append(time.perf_counter() - start)
            finally:
                gc.enable()
            optima["not asked"].add((plain.cost, plain.iterations, plain.status))
            optima["asked"].add((asked.cost, asked.iterations, asked.status))
            print(f"  repeat {r + 1}: solve {solve_s[-1] * 1e3:.1f} ms, analysis {analysis_s[-1] * 1e3:.1f} ms",
                  flush=True)
        total = [s + a for s, a in zip(solve_s, analysis_s)]
        rows = {"now (solve)": _stats_ms(solve_s), "solve + analysis asked": _stats_ms(total),
                "analysis alone": _stats_ms(analysis_s)}
        base = rows["now (solve)"]["median_ms"]
        for row in rows.values():
            row["x_baseline"] = row["median_ms"] / base
        cost, iterations, status = sorted(optima["not asked"])[0]
        out[label] = {"solver": ocp.solver_name, "hessian": ocp.hessian, "N": problem.steps,
                      "substeps": problem.substeps, "rows": rows, "cost": cost, "iterations": iterations,
                      "status": status, "same_optimum": optima["asked"] == optima["not asked"]
                      and len(optima["asked"]) == 1,
                      "feedback_replay_terminal_error": float(asked.feedback_replay_terminal_error),
                      "discretisation_too_coarse": asked.discretisation_too_coarse}
    return out


def print_table(steps: dict[str, Any], solves: dict[str, Any]) -> None:
    print(f"\n{'case / path':<58}{'median ms':>11}{'p99 ms':>10}{'x now':>8}")
    for kind, results in (("step", steps), ("solve", solves)):
        for label, res in results.items():
            for name, r in res["rows"].items():
                print(f"{kind + ' ' + label + ' / ' + name:<58}{r['median_ms']:>11.3f}{r['p99_ms']:>10.3f}"
                      f"{r['x_baseline']:>8.3f}")
    for label, res in steps.items():
        print(f"step {label}: removed work alone {res['removed_us']['median']:.1f} µs (p99 "
              f"{res['removed_us']['p99']:.1f}); same torques {res['same_torques']}, same iterations "
              f"{res['same_iterations']}")
    for label, res in solves.items():
        print(f"solve {label}: {res['solver']} ({res['hessian']}), cost {res['cost']:.10g}, {res['iterations']} "
              f"iterations, same optimum with and without the analysis {res['same_optimum']}")


def main(argv: list[str] | None = None) -> int:
    import casadi as ca

    from toolkit.results import write_json

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5, help="closed loops per controller and solves per case (5)")
    ap.add_argument("--quick", action="store_true", help="2 repeats, short closed loops, UR5's solve at N=20x2")
    ap.add_argument("--json", type=Path, default=DEFAULT_JSON)
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error("--repeats must be >= 1")
    repeats = 2 if args.quick else args.repeats
    wall = time.perf_counter()
    load_before = os.getloadavg()
    steps = bench_steps(repeats, args.quick)
    solves = bench_solves(repeats, args.quick)
    print_table(steps, solves)
    report = {"benchmark": "the plan's analysis when asked: NMPC steps and solves against the old per-step work",
              "settings": {"repeats": repeats, "quick": args.quick},
              "environment": {"casadi": ca.__version__, "cpu_count": os.cpu_count(),
                              "loadavg_before": list(load_before), "loadavg_after": list(os.getloadavg())},
              "wall_time_s": time.perf_counter() - wall, "steps": steps, "solves": solves}
    write_json(args.json, report)
    print(f"\nwall time {report['wall_time_s']:.0f} s; load {load_before[0]:.2f} -> {os.getloadavg()[0]:.2f}; "
          f"JSON written to {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
