"""Real-time iteration NMPC vs the full-NLP NMPC, closed loop, same problem, same run.

What is measured, per case:

``arm``  seed 001's 2-DoF arm, the default MPC of ``mpc.presets.problems.seed_mpc_problem``
         (prediction 1 s, sampling 0.1 s, N = 10, RK4, LQR stage cost with Bryson-scaled R,
         Riccati terminal cost), 10 s closed loop from x0 = (-5, -4, 0, 0) to
         xf = (π/2, 0, 0, 0), nominal plant (fine RK4 of Pinocchio's ABA, no noise).
``ur5``  UR5 joint-space rest-to-rest, ``mpc.presets.problems.joint_space_mpc_problem`` (N = 20,
         sampling 0.05 s, horizon 1 s, URDF torque/velocity/position limits), 3 s closed loop.
``panda`` the same on Franka's panda (7 DoF, fingers locked: nx = 14, nu = 7, N = 20), 3 s.
``pgk6`` the 6-PGK parallel robot's platform, ``mpc.presets.pgk6.pgk6_mpc_problem`` (N = 10, sampling
         0.05 s, RK4 on the symbolic reduced dynamics, LQR cost, |τ_a| ≤ 60 N) with a
         terminal cost (β = 100) and the slider speed bound lowered to 0.3 m/s so that the
         path constraint (strokes, slider speeds, rod angles on every node) is active
         during the first half of the motion; 2 s closed loop from home to home + (0.1, 0.1,
         0.05) m rolled 10°, plant: RK4 of the reduced dynamics
         (:class:`toolkit.pgk6.plant.ReducedPlant`). Reference: IPOPT (FATROP does not take
         the path constraint's layout) with the Gauss-Newton Hessian on the dynamics compiled
         once with their Jacobian (``mpc.codegen.build.compiled_function``); the RTI code links to
         the same compiled dynamics.

Controllers (all on the same problem object, so the same horizon, model and cost):

``rti-condensed``  :class:`mpc.rti.RTIController` with ``qp='condensed'`` (the default
                   ``qp='auto'`` picks it up to N nu = 60: the arm, the 6-PGK; beyond,
                   ``rti-riccati``): Gauss-Newton, condensed QP on proxqp's dense solver,
                   the QP's solution at the predicted state in the preparation (the
                   previous active set verified, else proxqp) and the affine feedback: that
                   solution's exact affine map of δx₀ on its active set, checked at δx₀
                   (proxqp solves if it fails).
``rti-condensed-proxqp``  ``affine_feedback=False``: proxqp solves at the predicted state in
                   the preparation and again, restarted from that solution with its
                   factorisation, in the feedback.
``rti-condensed-nopred``  no prediction solve (feedback = one warm-started proxqp solve).
``rti-sparse``     the stage-wise QP on proxqp's sparse solver.
``rti-riccati``    the stage-wise QP on HPIPM's Riccati interior point (``mpc.rti.riccati``):
                   prediction solve in the preparation (warm-started from the shifted
                   multipliers), feedback hot-started from the prediction's solution.
``rti-riccati-nopred``  HPIPM without the prediction solve: one warm-started solve per
                   step, in the feedback.
``nmpc-fatrop``, ``nmpc-ipopt``  :class:`mpc.nlp.nmpc.NMPC`: the full NLP re-solved every
                   step, warm-started from the shifted previous solution (compiled C when the
                   generated source is small enough, else CasADi's virtual machine).

Per controller: per-step wall time of ``make_step`` (median, p99, max over every step of
every repeat except step 0, which holds the initial solve from the interpolation guess
and is reported as ``first_step_ms``); for RTI the preparation and feedback medians
(feedback = from the measurement's arrival to u₀; preparation = folding the QP step into
the iterate, shift, linearisation, condensing, loading proxqp and the prediction solve);
per RTI controller the step's phases (``phases_us``, medians over the steps of the last
run: ``linearise`` the generated functions (stage outputs, condensing), ``load`` writing
the QP into its solver, ``qp`` every QP solve and the affine feedback, ``glue`` the rest
of ``make_step``: shifting, embedding, committing, Python); closed-loop cost Σ Δt l(x_k, u_k) on the true states and its difference to ``nmpc-fatrop``
(pgk6: ``nmpc-ipopt``) in the same run; the largest path-constraint violation over the
applied states (pgk6, ``path_violation_max``, in h's units: m, m/s); final error ‖x_K − x_f‖; build time (compiled objects come from the cache
when present). Repeats alternate the controllers; the garbage collector is paused during
each closed loop (as a real-time loop would), and the plant's simulation is not timed.
OpenBLAS runs single-threaded (``OPENBLAS_NUM_THREADS=1`` unless set): on a loaded machine
its threads compete with the loop and slow small dense solves (UR5's 120×120 KKT system)
down.

Run::

    .venv/bin/python benchmarks/realtime_mpc.py [--quick]    # from the repository root

Writes ``out/bench/realtime_mpc.json`` and ``.md``. No speed is asserted: the goals are
reported as met or missed. The goals (``GOALS``), for the condensed RTI controller: arm
feedback ≤ 50 µs, arm step median ≤ 0.3 ms and p99 ≤ 1 ms, UR5 step median ≤ 2 ms,
closed-loop cost within 2 % of the full-NLP MPC's (arm, UR5, parallel robot), the arm
within 1e-3 of x_f, the parallel robot's limits held on every applied node; and the
real-time targets of both the condensed and the Riccati form: panda step median ≤ 0.5 ms,
arm step median ≤ 40 µs. The machine may be shared: the load average is recorded before
and after.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before NumPy loads OpenBLAS

import argparse
import gc
import platform
import sys
import time
from pathlib import Path
from typing import Any, Callable

import casadi as ca
import numpy as np
import proxsuite

from mpc.control.closed_loop import ClosedLoopResult, run_closed_loop
from mpc.nlp.nmpc import NMPC
from mpc.presets.problems import joint_space_mpc_problem, seed_mpc_problem
from mpc.rti import RTIController
from toolkit.pgk6.plant import ReducedPlant
from toolkit.plant import Plant
from toolkit.results import write_json
from toolkit.robot import load_robot

OUT = Path(__file__).resolve().parent.parent / "out" / "bench"
REFERENCE = "nmpc-fatrop"
REFERENCES = {"pgk6": "nmpc-ipopt"}  # per case, when not REFERENCE
PGK6_SPEED = 0.3  # slider speed bound of the pgk6 case (m/s)

# The goals of real-time use, reported as met or missed, never asserted: (case, controller,
# metric, bound, label); met when the controller's metric is <= bound.
GOALS = [
    ("arm", "rti-condensed", "feedback_median_us", 50.0, "arm feedback median ≤ 50 µs"),
    ("arm", "rti-condensed", "step_median_ms", 0.3, "arm step median ≤ 0.3 ms"),
    ("arm", "rti-condensed", "step_p99_ms", 1.0, "arm step p99 ≤ 1 ms"),
    ("ur5", "rti-condensed", "step_median_ms", 2.0, "UR5 step median ≤ 2 ms"),
    ("arm", "rti-condensed", "cost_rel_diff_pct", 2.0, "arm closed-loop cost within 2 % of the full-NLP MPC"),
    ("ur5", "rti-condensed", "cost_rel_diff_pct", 2.0, "UR5 closed-loop cost within 2 % of the full-NLP MPC"),
    ("arm", "rti-condensed", "final_error", 1e-3, "arm reaches x_f within 1e-3"),
    # The parallel robot's RTI against its full-NLP MPC, and its limits.
    ("pgk6", "rti-condensed", "cost_rel_diff_pct", 2.0, "pgk6 closed-loop cost within 2 % of the full-NLP MPC"),
    ("pgk6", "rti-condensed", "path_violation_max", 1e-6, "pgk6 stroke/speed/rod limits held on every applied node"),
    # The real-time targets (acados' class of speed), for both QP forms.
    ("panda", "rti-condensed", "step_median_ms", 0.5, "panda step median ≤ 0.5 ms (condensed)"),
    ("panda", "rti-riccati", "step_median_ms", 0.5, "panda step median ≤ 0.5 ms (riccati)"),
    ("arm", "rti-condensed", "step_median_ms", 0.04, "arm step median ≤ 40 µs (condensed)"),
    ("arm", "rti-riccati", "step_median_ms", 0.04, "arm step median ≤ 40 µs (riccati)"),
    ("panda", "rti-riccati", "cost_rel_diff_pct", 2.0, "panda closed-loop cost within 2 % of the full-NLP MPC (riccati)"),
]
#: The RTI QP forms compared by ``faster_qp_form``.
QP_FORMS = ("rti-condensed", "rti-sparse", "rti-riccati")


def _controllers(problem, case: str) -> dict[str, Callable[[], Any]]:
    """Factories of the compared controllers (built once per process, reused over repeats)."""
    if case == "pgk6":
        return {
            "rti-condensed": lambda: RTIController(problem, qp="condensed"),
            "rti-condensed-proxqp": lambda: RTIController(problem, qp="condensed", affine_feedback=False),
            "rti-sparse": lambda: RTIController(problem, qp="sparse"),
            "rti-riccati": lambda: RTIController(problem, qp="riccati"),
            "nmpc-ipopt": lambda: NMPC(problem, "ipopt", replay_substeps=1),  # Gauss-Newton, compiled f
        }
    makers: dict[str, Callable[[], Any]] = {
        "rti-condensed": lambda: RTIController(problem, qp="condensed"),
        "rti-condensed-proxqp": lambda: RTIController(problem, qp="condensed", affine_feedback=False),
        "rti-condensed-nopred": lambda: RTIController(problem, qp="condensed", predictor=False),
        "rti-sparse": lambda: RTIController(problem, qp="sparse"),
        "rti-riccati": lambda: RTIController(problem, qp="riccati"),
        "rti-riccati-nopred": lambda: RTIController(problem, qp="riccati", predictor=False),
        "nmpc-fatrop": lambda: NMPC(problem, "fatrop"),
    }
    if case == "arm":
        makers["nmpc-ipopt"] = lambda: NMPC(problem, "ipopt")
    if case == "panda":  # proxqp fails on these forms' QPs of panda (iteration limit)
        for name in ("rti-condensed-proxqp", "rti-condensed-nopred", "rti-sparse"):
            del makers[name]
    return makers


def _plant(robot, problem, dt: float):
    """The nominal plant: fine RK4 of ABA, or for the parallel robot of its reduced dynamics."""
    model = problem.model.source
    return Plant(robot, dt) if problem.robot is not None else ReducedPlant(model, dt)


#: The RTI step's timed phases: the QP object's methods that make them.
PHASES = {"linearise": ("linearise",), "load": ("load",),
          "qp": ("solve", "solve_soft", "prepare_affine", "affine_feedback")}


class PhaseTimer:
    """Times the RTI step's phases: wraps the QP object's methods (an instance attribute
    shadows the class's method, so the controller calls the wrapper) and adds their wall
    times per step; :meth:`end_step` closes a step. ``linearise`` is the generated
    functions, ``load`` writing the QP into its solver, ``qp`` the solves and the affine
    feedback; the rest of the step is the controller's glue."""

    def __init__(self, controller):
        self.qp = controller.qp
        self.current = dict.fromkeys(PHASES, 0.0)
        self.steps: list[dict[str, float]] = []
        for phase, methods in PHASES.items():
            for name in methods:
                setattr(self.qp, name, self._timed(phase, getattr(self.qp, name)))

    def _timed(self, phase: str, method: Callable) -> Callable:
        current, clock = self.current, time.perf_counter

        def timed(*args, **kwargs):
            start = clock()
            try:
                return method(*args, **kwargs)
            finally:
                current[phase] += clock() - start
        return timed

    def end_step(self, total_s: float) -> None:
        step = dict(self.current)
        step["glue"] = total_s - sum(step.values())
        self.steps.append(step)
        for phase in self.current:
            self.current[phase] = 0.0

    def remove(self) -> None:
        for methods in PHASES.values():
            for name in methods:
                delattr(self.qp, name)

    def medians_us(self) -> dict[str, float]:
        steps = self.steps[1:]  # step 0 is the initial SQP
        return {phase: float(np.median([s[phase] for s in steps]) * 1e6) for phase in steps[0]} if steps else {}


def _phases(controller, robot, problem, duration: float) -> dict[str, float]:
    """Per-phase medians (µs) of one closed loop of an RTI controller (:class:`PhaseTimer`)."""
    timer = PhaseTimer(controller)
    make_step = controller.make_step

    def step(y):
        start = time.perf_counter()
        u = make_step(y)
        timer.end_step(time.perf_counter() - start)
        return u

    controller.make_step = step
    try:
        _run(controller, robot, problem, duration)
    finally:
        del controller.make_step
        timer.remove()
    return timer.medians_us()


def _run(controller, robot, problem, duration: float) -> tuple[ClosedLoopResult, float]:
    gc.collect()
    gc.disable()
    try:
        start = time.perf_counter()
        res = run_closed_loop(controller, _plant(robot, problem, controller.dt), problem.x0, duration)
        return res, time.perf_counter() - start
    finally:
        gc.enable()


def _stats(runs: list[ClosedLoopResult], problem=None) -> dict[str, Any]:
    steps = np.concatenate([r.step_solve_time_s[1:] for r in runs])
    out = {
        "steps_timed": int(steps.size),
        "step_median_ms": float(np.median(steps) * 1e3),
        "step_p99_ms": float(np.percentile(steps, 99) * 1e3),
        "step_max_ms": float(np.max(steps) * 1e3),
        "first_step_ms": float(np.median([r.step_solve_time_s[0] for r in runs]) * 1e3),
        "cost": float(runs[0].cost),
        "final_error": float(runs[0].final_error),
        "failed_steps": int(sum(np.sum(~r.step_success) for r in runs)),
        "fallbacks": int(sum(np.sum(r.step_fallback) for r in runs)),
        "qp_or_nlp_iterations_median": float(np.median(np.concatenate([r.step_iterations[1:] for r in runs]))),
    }
    if runs[0].feedback_time_s is not None:
        out["feedback_median_us"] = float(np.median(np.concatenate([r.feedback_time_s[1:] for r in runs])) * 1e6)
        out["preparation_median_us"] = float(
            np.median(np.concatenate([r.preparation_time_s[1:] for r in runs])) * 1e6)
    pc = getattr(problem, "path_constraint", None)
    if pc is not None:
        out["path_violation_max"] = float(max(pc.violation(x) for r in runs for x in r.x))
    return out


def bench_case(case: str, repeats: int, quick: bool) -> dict[str, Any]:
    if case == "arm":
        robot = load_robot("planar_2dof")
        problem = seed_mpc_problem(robot)
        duration = 10.0
    elif case == "pgk6":
        from mpc.presets.pgk6 import pgk6_mpc_problem

        problem = pgk6_mpc_problem(velocity_limit=PGK6_SPEED, terminal="cost", terminal_weight=100.0)
        robot = problem.model.source
        duration = 2.0
    else:
        robot = load_robot(case)  # ur5, panda
        problem = joint_space_mpc_problem(robot)
        duration = 1.5 if quick else 3.0
    reference = REFERENCES.get(case, REFERENCE)
    makers = _controllers(problem, case)
    built, build_s = {}, {}
    for name, make in makers.items():
        start = time.perf_counter()
        built[name] = make()
        build_s[name] = time.perf_counter() - start
    runs: dict[str, list[ClosedLoopResult]] = {name: [] for name in makers}
    loop_s: dict[str, float] = {name: 0.0 for name in makers}
    for rep in range(repeats):
        for name, ctrl in built.items():
            # The full-NLP MPC of the larger robots runs on CasADi's VM: once is enough.
            if name.startswith("nmpc") and case in ("ur5", "panda", "pgk6") and rep > 0:
                continue
            res, seconds = _run(ctrl, robot, problem, duration)
            runs[name].append(res)
            loop_s[name] += seconds
    ref_cost = _stats(runs[reference])["cost"]
    rows = {}
    for name in makers:
        s = _stats(runs[name], problem)
        s["cost_rel_diff_pct"] = float(abs(s["cost"] - ref_cost) / abs(ref_cost) * 100.0)
        s["build_s"] = build_s[name]
        s["repeats"] = len(runs[name])
        s["closed_loop_wall_s"] = loop_s[name]
        ctrl = built[name]
        statuses = [getattr(r, "qp_status", "") for r in ctrl.records[1:]]  # the last run
        s["affine_feedback_steps"] = statuses.count("AFFINE_FEEDBACK")
        s["steps_per_run"] = len(statuses)
        s["codegen"] = getattr(ctrl, "codegen", None) or getattr(getattr(ctrl, "ocp", None), "codegen", None)
        if name.startswith("rti-"):  # one more closed loop, with the phases timed (not in the medians above)
            s["phases_us"] = _phases(ctrl, robot, problem, duration)
        rows[name] = s
    rti_names = [n for n in rows if n.startswith("rti-") and rows[n]["failed_steps"] == 0]
    fastest_qp = min((n for n in QP_FORMS if n in rows and rows[n]["failed_steps"] == 0),
                     key=lambda n: rows[n]["step_median_ms"], default="none")
    return {
        "case": case,
        "problem": {"robot": robot.name, "N": problem.steps, "horizon_s": problem.horizon,
                    "sampling_s": problem.horizon / problem.steps, "duration_s": duration,
                    "x0": problem.x0, "xf": problem.xf, "integrator": problem.integrator},
        "controllers": rows,
        "faster_qp_form": fastest_qp.removeprefix("rti-"),
        "reference": reference,
        "speedup_rti_vs_nmpc": rows[reference]["step_median_ms"] / rows["rti-condensed"]["step_median_ms"],
        "speedup_riccati_vs_condensed": rows["rti-condensed"]["step_median_ms"] / rows["rti-riccati"]["step_median_ms"],
        "rti_without_failures": rti_names,
    }


def goals(results: dict[str, dict]) -> list[dict[str, Any]]:
    out = []
    for case, controller, metric, bound, label in GOALS:
        if case not in results:
            continue
        value = results[case]["controllers"][controller][metric]
        out.append({"goal": label, "value": value, "bound": bound, "met": bool(value <= bound)})
    return out


def _fmt(v: float, digits: int = 3) -> str:
    return f"{v:.{digits}g}" if isinstance(v, float) else str(v)


def markdown(results: dict[str, dict], goal_rows: list[dict], meta: dict) -> str:
    lines = [f"# Real-time MPC benchmark ({meta['date']})", "",
             f"Load average before {meta['loadavg_before']}, after {meta['loadavg_after']}; "
             f"{meta['cpu_count']} CPUs; proxsuite {meta['proxsuite']}, casadi {meta['casadi']}.", ""]
    cols = ["step_median_ms", "step_p99_ms", "step_max_ms", "feedback_median_us", "preparation_median_us",
            "cost", "cost_rel_diff_pct", "final_error", "failed_steps", "affine_feedback_steps", "build_s",
            "path_violation_max"]
    for case, res in results.items():
        p = res["problem"]
        lines += [f"## {case}: {p['robot']}, N = {p['N']}, sampling {p['sampling_s']:g} s, "
                  f"{p['duration_s']:g} s closed loop", "",
                  "| controller | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
        for name, row in res["controllers"].items():
            lines.append(f"| {name} | " + " | ".join(_fmt(row.get(c, float("nan"))) for c in cols) + " |")
        lines += ["", (f"Faster QP form here: **{res['faster_qp_form']}**; full-NLP MPC ({res['reference']}) / "
                       f"RTI step median: {res['speedup_rti_vs_nmpc']:.1f}x; condensed / riccati step median: "
                       f"{res['speedup_riccati_vs_condensed']:.2f}x."), "",
                  "Phases of the RTI step (medians, µs; one more closed loop, timed by phase):", "",
                  "| controller | linearise | load | qp | glue |", "|---|---|---|---|---|"]
        for name, row in res["controllers"].items():
            if "phases_us" in row:
                ph = row["phases_us"]
                lines.append(f"| {name} | " + " | ".join(_fmt(ph.get(c, float("nan"))) for c in
                                                        ("linearise", "load", "qp", "glue")) + " |")
        lines.append("")
    lines += ["``affine_feedback_steps``: steps of the last run (of ``steps_per_run``) whose feedback was the "
              "affine map of the predicted solution (the others: a proxqp solve).", ""]
    lines += ["## Goals of real-time use (reported, not asserted)", "", "| goal | measured | met |",
              "|---|---|---|"]
    lines += [f"| {g['goal']} | {_fmt(g['value'])} | {'yes' if g['met'] else 'no'} |" for g in goal_rows]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="one repeat, shorter UR5 run")
    parser.add_argument("--repeats", type=int, default=3, help="closed-loop repeats of the arm (default 3)")
    parser.add_argument("--cases", nargs="+", choices=["arm", "ur5", "panda", "pgk6"],
                        default=["arm", "ur5", "panda", "pgk6"])
    parser.add_argument("--json", type=Path, default=OUT / "realtime_mpc.json")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")
    repeats = 1 if args.quick else args.repeats
    meta = {"date": time.strftime("%Y-%m-%d %H:%M:%S"), "loadavg_before": [round(x, 2) for x in os.getloadavg()],
            "cpu_count": os.cpu_count(), "python": sys.version.split()[0], "platform": platform.platform(),
            "proxsuite": proxsuite.__version__, "casadi": ca.__version__, "repeats": repeats,
            "gc_paused_during_loops": True, "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS")}
    results = {case: bench_case(case, repeats if case == "arm" else min(repeats, 2), args.quick)
               for case in args.cases}
    meta["loadavg_after"] = [round(x, 2) for x in os.getloadavg()]
    goal_rows = goals(results)
    md = markdown(results, goal_rows, meta)
    write_json(args.json, {"meta": meta, "results": results, "goals": goal_rows})
    md_path = args.json.with_suffix(".md")
    md_path.write_text(md)
    print(md)
    print(f"wrote {args.json} and {md_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
