"""Speed of the 6-PGK robot's reduced dynamics vs Pinocchio's constraint dynamics, and its NMPC.

What is measured (docs/design.md, section "The 6-PGK parallel robot"), at random feasible
platform states (pose within ±0.1 m / ±10° of home, velocities ±0.6, forces 20-80 N):

``reduced numeric``   ``PGK6.forward_dynamics(q_p, q̇_p, τ_a)`` from Python: closed-form
                      kinematics (a CasADi call), Pinocchio's numeric CRBA and NLE on the
                      24-DoF tree, the projection and a 6×6 solve; per call.
``reduced py-call``   the symbolic reduced dynamics (one SX Function) called from Python.
``reduced map``       the same Function inside CasADi (``map(N)``, SX virtual machine), per point.
``reduced jit-map``   the same, compiled with gcc -O2 (JIT), per point. This is what a
                      solver pays per evaluation.
``constraint pin``    Pinocchio's ``constraintDynamics`` on the tree (18 CONTACT_3D loop
                      constraints, data prepared once), per call from Python: the reference.
``constraint map`` /  the bridge's symbolic ``constraintDynamics`` on the tree (the same
``constraint jit-map`` algorithm as SX), per point, interpreted / compiled.
``NMPC``              ``pinmpc solve pgk6-rest-to-rest`` problems (tracking, min-time) solved from
                      a cold start (interpolated guess, no warm start) by IPOPT: the default
                      (Gauss-Newton Hessian, f compiled once with its Jacobian) against the
                      same on CasADi's VM and the exact Hessian on the VM: solver time,
                      iterations, replay error, build time, and the ratio to the default.
``closed loop``       (``--closed-loop``) the receding-horizon NMPC (warm-started) on the
                      24-DoF tree simulator: time per step, final error, loop residual.

Every time is the median of ``--repeats`` repeats; ratios are taken between medians measured
in this process. The machine is shared (2 cores): absolute times drift, ratios less so.
Correctness is checked at the same states: max |q̈_p(reduced) − q̈_p(constraint dynamics)|.

Run::

    .venv/bin/python benchmarks/parallel_robot.py [--quick] [--no-nmpc] [--closed-loop]

Writes ``out/bench/parallel_robot.json`` (``--json``). No speed is asserted anywhere.
"""

from __future__ import annotations

import argparse
import gc
import os
import platform
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin

sys.path.insert(0, str(Path(__file__).resolve().parent))
from dynamics import JIT_FLAGS, _median, _per_call, _per_point  # noqa: E402  (benchmarks/dynamics.py)

from toolkit.pgk6 import PGK6, load_pgk6  # noqa: E402
from toolkit.results import write_json  # noqa: E402
from toolkit.symbolic import jit_compiled  # noqa: E402

DEFAULT_JSON = Path(__file__).resolve().parent.parent / "out" / "bench" / "parallel_robot.json"


def _states(robot: PGK6, n: int, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    return [(robot.random_pose(rng), rng.uniform(-0.6, 0.6, 6), rng.uniform(20.0, 80.0, 6)) for _ in range(n)]


def bench_dynamics(robot: PGK6, repeats: int, n_map: int, n_calls: int, jit_dir: str) -> dict[str, Any]:
    """Medians (s per evaluation) of every variant, the ratios and the correctness check."""
    states = _states(robot, n_map)
    model = robot.tree.model
    cms = robot.constraint_models()
    cds = [cm.createData() for cm in cms]
    data = model.createData()
    pin.initConstraintDynamics(model, data, cms, cds)
    prox = pin.ProximalSettings(1e-12, 0.0, 1)
    tree_points = []
    for qp, dq, tau_a in states:
        q, v = robot.tree_state(qp, dq)
        tree_points.append((q, v, robot.tree_force(tau_a)))

    fd = robot.forward_dynamics()  # symbolic reduced dynamics (q_p, dq_p, tau_a) -> ddq_p
    cd = robot.tree.symbolic.constraint_dynamics(robot.point_constraints())
    start = time.perf_counter()
    fd_jit = jit_compiled(fd, jit_dir, JIT_FLAGS)
    jit_reduced_s = time.perf_counter() - start
    start = time.perf_counter()
    cd_jit = jit_compiled(cd, jit_dir, JIT_FLAGS)
    jit_constraint_s = time.perf_counter() - start

    reduced_args = [ca.DM(np.column_stack([s[i] for s in states])) for i in range(3)]
    tree_args = [ca.DM(np.column_stack([p[i] for p in tree_points])) for i in range(3)]
    maps = {"reduced_map": (fd.map(n_map, "serial"), reduced_args),
            "reduced_jit_map": (fd_jit.map(n_map, "serial"), reduced_args),
            "constraint_map": (cd.map(n_map, "serial"), tree_args),
            "constraint_jit_map": (cd_jit.map(n_map, "serial"), tree_args)}
    calls = {
        "reduced_numeric": (robot.forward_dynamics, states[: max(1, n_calls // 5)]),
        "reduced_py_call": (fd, states[:n_calls]),
        "constraint_pin": (lambda q, v, tau: pin.constraintDynamics(model, data, q, v, tau, cms, cds, prox),
                           tree_points[:n_calls]),
    }
    runs: dict[str, list[float]] = {k: [] for k in (*calls, *maps)}
    for _ in range(repeats):
        for name, (call, points) in calls.items():
            runs[name].append(_per_call(call, points))
        for name, (mapped, args) in maps.items():
            runs[name].append(_per_point(mapped, args, n_map))
    median = {k: _median(v) for k, v in runs.items()}
    base = median["constraint_pin"]

    # Correctness at the same states: the reduced q̈_p against Pinocchio's tree acceleration.
    worst = 0.0
    ddq_jit = np.array(maps["reduced_jit_map"][0](*reduced_args))
    for k, ((qp, dq, tau_a), (q, v, tau)) in enumerate(zip(states, tree_points)):
        a = np.array(pin.constraintDynamics(model, data, q, v, tau, cms, cds, prox))[robot.platform_q]
        worst = max(worst, float(np.max(np.abs(a - ddq_jit[:, k]))))
        if k < 20:
            worst = max(worst, float(np.max(np.abs(a - robot.forward_dynamics(qp, dq, tau_a)))))
    return {
        "n_instructions": {"reduced": fd.n_instructions(), "constraint_dynamics": cd.n_instructions()},
        "jit_compile_s": {"reduced": jit_reduced_s, "constraint_dynamics": jit_constraint_s},
        "runs_s": runs,
        "median_s": median,
        "ratio_vs_constraint_pin": {k: m / base for k, m in median.items()},
        "speedup_jit_reduced_vs_constraint_pin": base / median["reduced_jit_map"],
        "speedup_jit_reduced_vs_constraint_jit": median["constraint_jit_map"] / median["reduced_jit_map"],
        "max_abs_difference_ddq_p": worst,
    }


#: NMPC configurations: (label, OCPSolver keywords). The first is the default ('auto').
NMPC_CONFIGS = (
    ("gauss-newton, compiled f", {"hessian": "gauss-newton", "compile": True}),
    ("gauss-newton, VM", {"hessian": "gauss-newton", "compile": False}),
    ("exact Hessian, VM", {"hessian": "exact", "compile": False}),
)


def bench_nmpc(repeats: int, baseline_repeats: int) -> dict[str, Any]:
    """Cold-start solves (interpolated guess, no warm start) of the platform's rest-to-rest
    problems with IPOPT: the default (Gauss-Newton Hessian, dynamics compiled once with their
    Jacobian) against the same on CasADi's VM and against the exact Hessian on the VM (the
    exact-Hessian C code is 134 MB: not compilable), all in this process."""
    from mpc.nlp.solver import OCPSolver
    from mpc.presets.pgk6 import pgk6_problem

    out: dict[str, Any] = {}
    for objective in ("tracking", "min-time"):
        problem = pgk6_problem(objective)
        rows: dict[str, Any] = {}
        for label, kwargs in NMPC_CONFIGS:
            ocp = OCPSolver(problem, "ipopt", replay_substeps=10, **kwargs)
            n = repeats if label == NMPC_CONFIGS[0][0] else baseline_repeats
            plans = [ocp.solve(initial_guess="interpolation") for _ in range(n)]
            p = plans[-1]
            dyn_cg = ocp.codegen.get("dynamics") or {}
            rows[label] = {
                "hessian": ocp.hessian, "compiled_dynamics": bool(dyn_cg),
                "dynamics_compile_s": dyn_cg.get("compile_s"), "dynamics_cached": dyn_cg.get("cached"),
                "build_s": ocp.build_time_s, "solve_s": [pl.solve_time_s for pl in plans],
                "median_solve_s": _median([pl.solve_time_s for pl in plans]), "iterations": p.iterations,
                "success": p.success, "status": p.status, "T": p.T, "cost": p.cost,
                "replay_terminal_error": p.replay_terminal_error, "constraint_violation": p.constraint_violation,
            }
        base = rows[NMPC_CONFIGS[0][0]]["median_solve_s"]
        for row in rows.values():
            row["x_default"] = row["median_solve_s"] / base
        out[objective] = {"steps": problem.steps, "integrator": problem.integrator,
                          "force_limit_N": problem.u_max.tolist(), "configs": rows}
    return out


def bench_closed_loop(duration: float) -> dict[str, Any]:
    """Receding-horizon NMPC (warm-started IPOPT, default Hessian) in closed loop with the tree simulator."""
    from mpc.presets.pgk6 import closed_loop_on_tree, pgk6_mpc_problem

    problem = pgk6_mpc_problem()
    start = time.perf_counter()
    result = closed_loop_on_tree(problem, duration)
    times = result.step_solve_time_s
    return {"horizon_s": problem.horizon, "steps": problem.steps, "sampling_s": problem.horizon / problem.steps,
            "duration_s": duration, "wall_s": time.perf_counter() - start, "build_s": result.build_time_s,
            "step_solve_s": times.tolist(), "first_step_s": float(times[0]),
            "median_warm_step_s": float(np.median(times[1:])) if times.size > 1 else None,
            "step_iterations": result.step_iterations.tolist(), "final_error": result.final_error,
            "loop_residual_m": result.settings["loop_residual_m"], "failed_steps": int(np.sum(~result.step_success))}


def _us(seconds: float) -> str:
    us = 1e6 * seconds
    return f"{us:.3g}" if us < 100 else f"{us:.0f}"


def print_table(dyn: dict[str, Any], nmpc: dict[str, Any] | None, settings: dict[str, Any],
                loop: dict[str, Any] | None = None) -> None:
    m, r = dyn["median_s"], dyn["ratio_vs_constraint_pin"]
    print(f"\nmedians of {settings['repeats']} repeats; map over N = {settings['n_map']} states, calls over "
          f"{settings['n_calls']} states (reduced numeric over {max(1, settings['n_calls'] // 5)})")
    print(f"{'evaluation':<34}{'µs':>10}{'x constraint pin':>18}")
    rows = [("reduced numeric (Python + pin)", "reduced_numeric"), ("reduced symbolic, py-call", "reduced_py_call"),
            ("reduced symbolic, map (VM)", "reduced_map"), ("reduced symbolic, jit-map (gcc)", "reduced_jit_map"),
            ("constraintDynamics pin (tree)", "constraint_pin"), ("constraintDynamics SX, map (VM)", "constraint_map"),
            ("constraintDynamics SX, jit-map", "constraint_jit_map")]
    for label, key in rows:
        print(f"{label:<34}{_us(m[key]):>10}{r[key]:>18.3g}")
    n = dyn["n_instructions"]
    print(f"SX instructions: reduced {n['reduced']}, constraint dynamics {n['constraint_dynamics']}; "
          f"JIT compile {dyn['jit_compile_s']['reduced']:.1f} s / {dyn['jit_compile_s']['constraint_dynamics']:.1f} s")
    print(f"compiled reduced dynamics: {dyn['speedup_jit_reduced_vs_constraint_pin']:.3g}x faster than Pinocchio's "
          f"constraintDynamics, {dyn['speedup_jit_reduced_vs_constraint_jit']:.3g}x faster than the compiled SX one; "
          f"max |Δq̈_p| = {dyn['max_abs_difference_ddq_p']:.2e}")
    if nmpc:
        print(f"\n{'NMPC, cold start, IPOPT':<40}{'N':>4}{'iter':>6}{'solve s':>9}{'x default':>10}{'build s':>9}"
              f"{'T s':>7}{'cost':>11}{'replay err':>11}  status")
        for obj, block in nmpc.items():
            for label, row in block["configs"].items():
                print(f"{obj + ' / ' + label:<40}{block['steps']:>4}{row['iterations']:>6}{row['median_solve_s']:>9.3f}"
                      f"{row['x_default']:>10.3g}{row['build_s']:>9.2f}{row['T']:>7.3f}{row['cost']:>11.5g}"
                      f"{row['replay_terminal_error']:>11.2e}  {row['status']}")
        first = next(iter(nmpc.values()))["configs"][NMPC_CONFIGS[0][0]]
        if first["dynamics_compile_s"] is not None:
            print(f"dynamics C (f and its Jacobian): {'loaded from cache' if first['dynamics_cached'] else 'compiled'} "
                  f"in {first['dynamics_compile_s']:.1f} s (once per model, cached on disk)")
    if loop:
        print(f"\nclosed-loop NMPC on the tree simulator ({loop['duration_s']} s, sampling {loop['sampling_s']:.3g} s, "
              f"N = {loop['steps']}): first step {loop['first_step_s']:.2f} s, warm steps median "
              f"{loop['median_warm_step_s']:.2f} s ({loop['step_iterations']} iterations), final error "
              f"{loop['final_error']:.2e}, loop residual {loop['loop_residual_m']:.1e} m, {loop['failed_steps']} failed")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, default=DEFAULT_JSON, help=f"output JSON (default {DEFAULT_JSON})")
    parser.add_argument("--repeats", type=int, default=5, help="repeats per measurement (default 5)")
    parser.add_argument("--quick", action="store_true", help="fewer states and one NMPC repeat")
    parser.add_argument("--no-nmpc", action="store_true", help="skip the NMPC solves")
    parser.add_argument("--closed-loop", action="store_true",
                        help="also run the receding-horizon NMPC on the tree simulator (about a minute)")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")
    settings = {"repeats": args.repeats, "quick": args.quick, "n_map": 100 if args.quick else 500,
                "n_calls": 50 if args.quick else 300, "nmpc_repeats": 1 if args.quick else 7,
                "nmpc_baseline_repeats": 1 if args.quick else 2}
    wall = time.perf_counter()
    robot = load_pgk6()
    with tempfile.TemporaryDirectory(prefix="pinmpc_bench_pgk6_") as jit_dir:
        dyn = bench_dynamics(robot, args.repeats, settings["n_map"], settings["n_calls"], jit_dir + os.sep)
        gc.collect()
    nmpc = None if args.no_nmpc else bench_nmpc(settings["nmpc_repeats"], settings["nmpc_baseline_repeats"])
    loop = bench_closed_loop(0.6) if args.closed_loop else None
    wall = time.perf_counter() - wall
    print_table(dyn, nmpc, settings, loop)
    report = {
        "benchmark": "pinmpc pgk6: reduced dynamics vs Pinocchio constraint dynamics; NMPC solve time",
        "settings": settings,
        "environment": {"python": sys.version.split()[0], "pinocchio": pin.__version__, "casadi": ca.__version__,
                        "numpy": np.__version__, "platform": platform.platform(), "cpu_count": os.cpu_count(),
                        "loadavg": list(os.getloadavg()) if hasattr(os, "getloadavg") else None},
        "units": "seconds per evaluation; ratio = median / median of pin.constraintDynamics",
        "wall_time_s": wall,
        "dynamics": dyn,
        "nmpc": nmpc,
        "closed_loop": loop,
    }
    write_json(args.json, report)
    print(f"\nwall time {wall:.1f} s; JSON written to {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
