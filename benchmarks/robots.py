"""The toolkit per robot: build times (cold and warm cache), a second target, OCP solve, closed-loop MPC.

Robots: seed 001's planar arm ``planar_2dof``, ``ur5``, ``panda``, ``kinova`` (example-robot-data)
and the 6-PGK parallel robot ``pgk6``. Every problem comes from the catalogue
(:func:`mpc.presets.catalogue.problem_entry`): ``rest-to-rest`` for the arms, ``pgk6-rest-to-rest``
for the parallel robot, as ``pinmpc`` poses them. What is measured, per robot:

``build``   the tracking OCP's solver (``mpc.nlp.solver.OCPSolver``, 'auto') and the set-point
            MPC's RTI controller (``mpc.rti.RTIController``) built **cold** (each in a fresh,
            empty compile cache: ``PINMPC_CACHE_DIR`` set to a new temporary folder, deleted
            afterwards: generation of the C, gcc and the load) and **warm** (the configured
            cache, ``$PINMPC_CACHE_DIR`` or ``~/.cache/pinmpc/codegen``, filled by an untimed
            build first: generation of the C, the cache's hash check and the load). Seconds;
            the warm one is the median of ``--repeats`` builds, the cold one of
            ``--cold-repeats`` (default 1: cold builds of panda and pgk6 are long gcc runs).
            ``warm/cold`` is their ratio, in this process.
``target``  a second target: the RTI controller (and the OCP solver) built again for
            ``problem.with_(xf=x_mid)``, x_mid the rest state halfway between the start and the
            target: targets are run-time parameters of the compiled code, so this build must
            hit the cache (``codegen["cached"]``) and take well under a second; and
            ``controller.set_target(x_mid)`` on the built controller (µs).
``solve``   the rest-to-rest tracking OCP (``setup.ocp(system, "tracking")``) solved ``--repeats``
            times from the same cold start (interpolation guess): median time inside the solver,
            iterations, success, the plan's terminal error ‖x_N − x_f‖ and the error of its replay
            with the plan's feedback gains on the model (``feedback_replay_terminal_error``).
            Arms also: the ``reach`` problem (the end effector to the position it has at the
            joint-space target configuration, ``setup.ocp(system, "frame", position=...)``).
``mpc``     the set-point MPC (``setup.mpc(system, horizon=setup.horizon, sampling=setup.sampling)``) in closed loop
            for ``--duration`` s on the catalogue's default plant (``setup.plant``; pgk6: the 24-DoF
            tree simulator), by the full-NLP ``mpc.nlp.nmpc.NMPC`` (warm-started) and by the RTI
            controller: per-step ``make_step`` time, median and p99 over every step of every
            repeat except step 0 (the initial solve, reported as ``first``), final error
            ‖x_K − x_f‖, failed steps; ``NMPC/RTI`` the ratio of their step medians (same process).
            Arms also: the reach MPC by RTI (terminal cost on the task).

One robot's failure (any stage) is recorded with its error message and the benchmark goes
on; so is a closed loop stopped for running over ``--loop-budget`` wall seconds (default 120;
one over a third of it is not repeated). Repeats alternate the controllers; the garbage collector is paused during each closed
loop; the plant's simulation is not timed. OpenBLAS runs single-threaded
(``OPENBLAS_NUM_THREADS=1`` unless set). The machines are shared and noisy (2 cores): the
load average is recorded per robot; quote medians and the ratios taken in the same run.
No speed is asserted anywhere.

Run::

    .venv/bin/python benchmarks/robots.py [--quick] [--robots planar_2dof ur5] [--repeats 3]

``--quick``: the arm only, 1 repeat, 1 s closed loops (the smoke test). Writes
``out/bench/robots.json`` (``--json``) and the tables as markdown beside it.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before NumPy loads OpenBLAS

import argparse
import contextlib
import gc
import json
import platform
import shutil
import statistics
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from mpc.control.closed_loop import ClosedLoopResult, run_closed_loop
from mpc.nlp.nmpc import NMPC
from mpc.nlp.solver import OCPSolver
from mpc.presets.catalogue import problem_entry
from mpc.rti import RTIController
from toolkit.results import write_json

OUT = Path(__file__).resolve().parent.parent / "out" / "bench"
ROBOTS = ("planar_2dof", "ur5", "panda", "kinova", "pgk6")
#: The catalogue's problem per robot (default: the joint-space rest to rest).
PROBLEMS = {"pgk6": "pgk6-rest-to-rest"}
DEFAULT_PROBLEM = "rest-to-rest"
#: Robots that get the Cartesian reach problem too (fixed-base serial arms).
REACH_ROBOTS = ("planar_2dof", "ur5", "panda", "kinova")
CACHE_ENV = "PINMPC_CACHE_DIR"


# -- helpers -----------------------------------------------------------------------------------
def _load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def _error(exc: BaseException) -> str:
    """One line: the exception's first line and, for a chained CasADi message, its last (the cause)."""
    lines = [line.strip() for line in f"{type(exc).__name__}: {exc}".strip().splitlines() if line.strip()]
    text = lines[0] if len(lines) == 1 else f"{lines[0]} … {lines[-1]}"
    return text[:400]


def _median(values: list[float]) -> float:
    return float(statistics.median(values)) if values else float("nan")


@contextlib.contextmanager
def _cache_folder(path: str | None) -> Iterator[None]:
    """``PINMPC_CACHE_DIR`` = path (None: unset) for the duration, restored afterwards."""
    old = os.environ.get(CACHE_ENV)
    if path is None:
        os.environ.pop(CACHE_ENV, None)
    else:
        os.environ[CACHE_ENV] = path
    try:
        yield
    finally:
        if old is None:
            os.environ.pop(CACHE_ENV, None)
        else:
            os.environ[CACHE_ENV] = old


def _codegen(obj: Any) -> dict[str, Any]:
    cg = getattr(obj, "codegen", None) or {}
    out = {k: cg.get(k) for k in ("compiled", "cached", "generate_s", "compile_s", "source_bytes", "reason")
           if k in cg}
    if cg.get("dynamics"):
        dyn = cg["dynamics"]
        out["dynamics"] = {k: dyn.get(k) for k in ("compiled", "cached", "compile_s", "source_bytes")}
    return out


def _timed_build(make: Callable[[], Any]) -> tuple[Any, float]:
    start = time.perf_counter()
    obj = make()
    return obj, time.perf_counter() - start


class Stages:
    """The results of one robot, stage by stage; a failing stage records its error and the rest go on."""

    def __init__(self, log: Callable[[str], None]):
        self.results: dict[str, Any] = {}
        self.errors: list[dict[str, str]] = []
        self.log = log

    def run(self, stage: str, fn: Callable[[], Any]) -> Any:
        start = time.perf_counter()
        try:
            out = fn()
        except KeyboardInterrupt:
            raise
        except Exception as exc:  # noqa: BLE001 - the benchmark records any failure and goes on
            msg = _error(exc)
            self.results[stage] = {"error": msg, "traceback": traceback.format_exc(limit=6)}
            self.errors.append({"stage": stage, "error": msg})
            self.log(f"  {stage}: ERROR {msg}")
            return None
        self.results[stage] = out
        self.log(f"  {stage}: done in {time.perf_counter() - start:.1f} s")
        return out


# -- the stages ----------------------------------------------------------------------------------
def bench_build(label: str, make: Callable[[], Any], repeats: int, cold_repeats: int) -> tuple[Any, dict[str, Any]]:
    """Cold builds (fresh cache each) and warm builds (configured cache, filled first): the last warm object."""
    cold, cold_info = [], []
    for _ in range(cold_repeats):
        folder = tempfile.mkdtemp(prefix=f"pinmpc_bench_cold_{label}_")
        try:
            with _cache_folder(folder):
                obj, seconds = _timed_build(make)
            cold.append(seconds)
            cold_info.append(_codegen(obj))
            del obj
        finally:
            shutil.rmtree(folder, ignore_errors=True)
    fill, fill_s = _timed_build(make)  # fills the configured cache if it lacks this build
    fill_info = _codegen(fill)
    del fill
    warm, warm_info, obj = [], [], None
    for _ in range(repeats):
        obj, seconds = _timed_build(make)
        warm.append(seconds)
        warm_info.append(_codegen(obj))
    out = {"cold_s": _median(cold), "cold_all_s": cold, "cold_codegen": cold_info[0] if cold_info else None,
           "fill_s": fill_s, "fill_codegen": fill_info, "warm_s": _median(warm), "warm_all_s": warm,
           "warm_codegen": warm_info[-1], "warm_all_cached": all(bool(i.get("cached")) for i in warm_info)}
    out["warm_over_cold"] = out["warm_s"] / out["cold_s"] if cold else None
    return obj, out


def _mid_target(problem: Any) -> np.ndarray:
    """The rest state halfway between the problem's start and target (positions), at rest."""
    x0, xf = np.asarray(problem.x0, dtype=np.float64), np.asarray(problem.xf, dtype=np.float64)
    n = problem.nq
    return np.concatenate([0.5 * (x0[:n] + xf[:n]), np.zeros(xf.size - n)])


def bench_target(rti: RTIController, mpc_problem: Any, ocp_problem: Any, rti_first_s: float,
                 ocp_first_s: float | None) -> dict[str, Any]:
    """A second target: RTI and OCP built for problem.with_(xf=...), and set_target on the built RTI."""
    out: dict[str, Any] = {}
    x_mid = _mid_target(mpc_problem)
    second, seconds = _timed_build(lambda: RTIController(mpc_problem.with_(xf=x_mid)))
    cg = _codegen(second)
    out["rti"] = {"build_s": seconds, "cached": bool(cg.get("cached")), "codegen": cg,
                  "ratio_to_first_warm_build": seconds / rti_first_s if rti_first_s else None,
                  "under_1s": bool(seconds < 1.0)}
    del second
    start = time.perf_counter()
    rti.set_target(x_mid)
    out["rti_set_target_us"] = (time.perf_counter() - start) * 1e6
    rti.set_target(np.asarray(mpc_problem.xf, dtype=np.float64))
    rti.reset()
    x_mid_ocp = _mid_target(ocp_problem)
    second, seconds = _timed_build(lambda: OCPSolver(ocp_problem.with_(xf=x_mid_ocp)))
    cg = _codegen(second)
    out["ocp"] = {"build_s": seconds, "cached": bool(cg.get("cached")), "codegen": cg,
                  "ratio_to_first_warm_build": seconds / ocp_first_s if ocp_first_s else None}
    return out


def bench_solve(solver: OCPSolver, repeats: int) -> dict[str, Any]:
    plans = [solver.solve() for _ in range(repeats)]  # the first plan's analysis is read below
    first = plans[0]
    times = [p.solve_time_s for p in plans]
    return {"solver": first.solver, "success": all(p.success for p in plans), "status": first.status,
            "iterations": first.iterations, "iterations_all": sorted({p.iterations for p in plans}),
            "solve_median_s": _median(times), "solve_times_s": times, "cost": first.cost,
            "terminal_error": first.terminal_error,
            "feedback_replay_terminal_error": first.feedback_replay_terminal_error,
            "replay_terminal_error": first.replay_terminal_error,
            "constraint_violation": first.constraint_violation, "N": first.steps, "T": first.T,
            "compiled": bool((solver.codegen or {}).get("compiled"))}


class LoopBudgetExceeded(RuntimeError):
    """A closed loop ran longer than its wall-time budget."""


class _Budgeted:
    """A controller whose make_step raises :class:`LoopBudgetExceeded` once the loop (since
    reset) has run ``budget_s`` of wall time; everything else is the controller's."""

    def __init__(self, controller: Any, budget_s: float):
        self._controller, self._budget_s = controller, budget_s
        self._start, self._steps = time.perf_counter(), 0

    def __getattr__(self, name: str) -> Any:
        return getattr(self._controller, name)

    def reset(self) -> None:
        self._controller.reset()
        self._start, self._steps = time.perf_counter(), 0

    def make_step(self, y: np.ndarray) -> np.ndarray:
        elapsed = time.perf_counter() - self._start
        if elapsed > self._budget_s:
            raise LoopBudgetExceeded(f"closed loop stopped after {self._steps} steps in {elapsed:.0f} s, over the "
                                     f"{self._budget_s:g} s budget (--loop-budget): "
                                     f"{elapsed / max(self._steps, 1) * 1e3:.0f} ms per step with the simulation")
        self._steps += 1
        return self._controller.make_step(y)


def _closed_loop(controller: Any, setup: Any, system: Any, x0: np.ndarray, duration: float,
                 budget_s: float = float("inf")) -> ClosedLoopResult:
    plant = setup.plant(system, controller.dt, setup.simulators[0], None, None)
    if np.isfinite(budget_s):
        controller = _Budgeted(controller, budget_s)
    gc.collect()
    gc.disable()
    try:
        return run_closed_loop(controller, plant, x0, duration)
    finally:
        gc.enable()


def _loop_stats(runs: list[ClosedLoopResult]) -> dict[str, Any]:
    steps = np.concatenate([r.step_solve_time_s[1:] for r in runs])
    out = {"repeats": len(runs), "steps_timed": int(steps.size),
           "step_median_ms": float(np.median(steps) * 1e3) if steps.size else float("nan"),
           "step_p99_ms": float(np.percentile(steps, 99) * 1e3) if steps.size else float("nan"),
           "step_max_ms": float(np.max(steps) * 1e3) if steps.size else float("nan"),
           "first_step_ms": _median([float(r.step_solve_time_s[0]) * 1e3 for r in runs]),
           "final_error": float(runs[0].final_error), "final_error_max": float(max(r.final_error for r in runs)),
           "cost": float(runs[0].cost), "failed_steps": int(sum(r.failed_steps for r in runs)),
           "fallbacks": int(sum(np.sum(r.step_fallback) for r in runs))}
    if runs[0].feedback_time_s is not None:
        out["feedback_median_us"] = float(np.median(np.concatenate([r.feedback_time_s[1:] for r in runs])) * 1e6)
    return out


def bench_mpc(controllers: dict[str, Any], setup: Any, system: Any, x0: np.ndarray, duration: float,
              repeats: dict[str, int], log: Callable[[str], None], budget_s: float = float("inf")) -> dict[str, Any]:
    """Closed loops, repeats alternating the controllers; a failing controller is recorded, the others go on.
    A loop running longer than ``budget_s`` (wall time, simulation included) is stopped and recorded as
    an error; a controller whose loop took more than a third of it is not repeated."""
    runs: dict[str, list[ClosedLoopResult]] = {name: [] for name in controllers}
    errors: dict[str, str] = {}
    wall: dict[str, list[float]] = {name: [] for name in controllers}
    for rep in range(max(repeats.values())):
        for name, ctrl in controllers.items():
            if name in errors or rep >= repeats[name] or (wall[name] and wall[name][-1] > budget_s / 3):
                continue
            start = time.perf_counter()
            try:
                runs[name].append(_closed_loop(ctrl, setup, system, x0, duration, budget_s))
            except Exception as exc:  # noqa: BLE001
                errors[name] = _error(exc)
                log(f"  mpc {name}: ERROR {errors[name]}")
            wall[name].append(time.perf_counter() - start)
    out: dict[str, Any] = {"duration_s": duration}
    for name in controllers:
        out[name] = {"error": errors[name]} if name in errors else _loop_stats(runs[name])
        out[name]["loop_wall_s"] = wall[name]
    a, b = out.get("nmpc", {}), out.get("rti", {})
    if "step_median_ms" in a and "step_median_ms" in b:
        out["nmpc_over_rti"] = a["step_median_ms"] / b["step_median_ms"]
    return out


def reach_position(system: Any, xf: np.ndarray) -> list[float]:
    """The end effector's position at the joint-space problem's target configuration (m): reachable."""
    from toolkit.dynamics import frame_placement

    position, _ = frame_placement(system, np.asarray(xf)[: system.nv])
    return np.asarray(position, dtype=np.float64).reshape(3).tolist()


def bench_robot(robot: str, args: argparse.Namespace, log: Callable[[str], None]) -> dict[str, Any]:
    st = Stages(log)
    load_before = _load()
    t_robot = time.perf_counter()
    entry = problem_entry(PROBLEMS.get(robot, DEFAULT_PROBLEM))
    name, setup = entry.setup(robot)
    system = st.run("load", lambda: setup.load(name))
    problems = None
    if system is not None:
        st.results["load"] = {"system": type(system).__name__}
        problems = st.run("problems", lambda: (setup.ocp(system, "tracking"),
                                               setup.mpc(system, horizon=setup.horizon,
                                                         sampling=setup.sampling)))
    if problems is not None:
        st.results.pop("problems")
    info: dict[str, Any] = {"robot": robot, "problem": entry.name}
    if problems is not None:
        ocp, mpc_pb = problems
        info["ocp_problem"] = {"N": ocp.steps, "horizon_s": ocp.horizon, "integrator": ocp.integrator, "nx": ocp.nx,
                       "nu": ocp.nu}
        info["mpc_problem"] = {"N": mpc_pb.steps, "horizon_s": mpc_pb.horizon, "sampling_s": mpc_pb.horizon / mpc_pb.steps}
        built = st.run("build_ocp", lambda: bench_build(f"{robot}_ocp", lambda: OCPSolver(ocp), args.repeats,
                                                        args.cold_repeats))
        solver, ocp_build = built if built is not None else (None, None)
        if built is not None:
            st.results["build_ocp"] = ocp_build
        built = st.run("build_rti", lambda: bench_build(f"{robot}_rti", lambda: RTIController(mpc_pb), args.repeats,
                                                        args.cold_repeats))
        rti, rti_build = built if built is not None else (None, None)
        if built is not None:
            st.results["build_rti"] = rti_build
        if rti is not None:
            st.run("second_target", lambda: bench_target(rti, mpc_pb, ocp, rti_build["warm_s"],
                                                         ocp_build["warm_s"] if ocp_build else None))
        if solver is not None:
            st.run("solve", lambda: bench_solve(solver, args.repeats))
        if rti is not None:
            def mpc_stage() -> dict[str, Any]:
                nmpc, nmpc_s = _timed_build(lambda: NMPC(mpc_pb))
                out = bench_mpc({"nmpc": nmpc, "rti": rti}, setup, system, mpc_pb.x0, args.duration,
                                {"nmpc": args.nmpc_repeats, "rti": args.repeats}, log, args.loop_budget)
                out["nmpc_build_s"] = nmpc_s
                return out
            st.run("mpc", mpc_stage)
        if robot in REACH_ROBOTS and not args.no_reach:
            bench_reach(robot, system, ocp, args, st)
    info.update(st.results)
    info["errors"] = st.errors
    info["loadavg_before"], info["loadavg_after"] = load_before, _load()
    info["wall_s"] = time.perf_counter() - t_robot
    return info


def bench_reach(robot: str, system: Any, ocp: Any, args: argparse.Namespace, st: Stages) -> None:
    """The reach problem: OCP solve (warm builds) and the reach MPC by RTI in closed loop."""
    _, rsetup = problem_entry("reach").setup(robot)

    def solve_stage() -> dict[str, Any]:
        position = reach_position(system, ocp.xf)
        problem = rsetup.ocp(system, "frame", position=position)
        solver, seconds = _timed_build(lambda: OCPSolver(problem))
        out = bench_solve(solver, args.repeats)
        out.update(position=position, build_s=seconds, codegen=_codegen(solver))
        return out

    st.run("reach_solve", solve_stage)

    def mpc_stage() -> dict[str, Any]:
        position = reach_position(system, ocp.xf)
        problem = rsetup.mpc(system, horizon=rsetup.horizon, sampling=rsetup.sampling, position=position)
        rti, seconds = _timed_build(lambda: RTIController(problem))
        out = bench_mpc({"rti": rti}, rsetup, system, problem.x0, args.duration, {"rti": args.repeats}, st.log,
                        args.loop_budget)
        out.update(position=position, rti_build_s=seconds, codegen=_codegen(rti),
                   problem={"N": problem.steps, "sampling_s": problem.horizon / problem.steps})
        return out

    st.run("reach_mpc", mpc_stage)


# -- output ---------------------------------------------------------------------------------------
def _f(v: Any, spec: str = ".3g") -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "**no**"
    if isinstance(v, (int, np.integer)):
        return str(v)
    if isinstance(v, float):
        return "nan" if not np.isfinite(v) else format(v, spec)
    return str(v)


def _cached(codegen: dict[str, Any]) -> str:
    """'yes' / '**no**': compiled code from the cache or not; 'vm': on CasADi's virtual machine ('vm, f: yes':
    with the dynamics compiled on their own, from the cache)."""
    if codegen.get("compiled"):
        return _f(bool(codegen.get("cached")))
    dyn = codegen.get("dynamics") or {}
    return f"vm, f: {_f(bool(dyn.get('cached')))}" if dyn.get("compiled") else "vm"


def _err(stage: Any) -> str | None:
    if isinstance(stage, dict) and "error" in stage:
        return f"ERROR: {stage['error'][:90]}"
    return None


def markdown(results: dict[str, dict], meta: dict[str, Any]) -> str:
    lines = [f"# Robots benchmark ({meta['date']})", "",
             (f"Load average before {meta['loadavg_before']}, after {meta['loadavg_after']}; {meta['cpu_count']} CPUs; "
              f"casadi {meta['casadi']}; repeats {meta['repeats']} (cold builds {meta['cold_repeats']}, NMPC loops "
              f"{meta['nmpc_repeats']}); closed loops {meta['duration_s']:g} s. Shared, noisy machine: medians; "
              "ratios are taken in this process."), ""]
    lines += ["## Build (s): cold = empty cache, warm = filled cache; second target = RTI (OCP) for problem.with_(xf=…)",
              "", ("| robot | OCP cold | OCP warm | warm/cold | RTI cold | RTI warm | warm/cold | 2nd target RTI | cached "
                   "| 2nd target OCP | cached | set_target µs |"), "|---" * 12 + "|"]
    for robot, r in results.items():
        o, t, tg = r.get("build_ocp"), r.get("build_rti"), r.get("second_target")
        cells = []
        for b in (o, t):
            e = _err(b) if b is not None else "–"
            vm = "" if e or (b["warm_codegen"] or {}).get("compiled") else " (vm)"
            cells += [e, "", ""] if e else [_f(b["cold_s"]) + vm, _f(b["warm_s"]) + vm,
                                            _f(b["warm_over_cold"], ".2f")]
        if tg is None or _err(tg):
            cells += [_err(tg) or "–", "", "", "", ""]
        else:
            cells += [_f(tg["rti"]["build_s"]), _cached(tg["rti"]["codegen"]), _f(tg["ocp"]["build_s"]),
                      _cached(tg["ocp"]["codegen"]), _f(tg["rti_set_target_us"], ".0f")]
        lines.append(f"| {robot} | " + " | ".join(cells) + " |")
    lines += ["", "(vm): the NLP runs on CasADi's virtual machine (Gauss-Newton Hessian), its dynamics f compiled "
              "once with their Jacobian: the time is theirs."]
    lines += ["", "## OCP solve (rest to rest, tracking; reach: end effector to a position)", "",
              "| robot | problem | solver | N | ok | it | solve ms (median) | terminal error | feedback replay error |",
              "|---" * 9 + "|"]
    for robot, r in results.items():
        for key, label in (("solve", r.get("problem", "")), ("reach_solve", "reach")):
            s = r.get(key)
            if s is None:
                continue
            if _err(s):
                lines.append(f"| {robot} | {label} | {_err(s)} | | | | | | |")
                continue
            lines.append(f"| {robot} | {label} | {s['solver']} | {s['N']} | {_f(s['success'])} | {s['iterations']} | "
                         f"{_f(s['solve_median_s'] * 1e3)} | {_f(s['terminal_error'], '.1e')} | "
                         f"{_f(s['feedback_replay_terminal_error'], '.1e')} |")
    lines += ["", "## Closed-loop MPC (step time excludes step 0, the initial solve)", "",
              ("| robot | problem | controller | N | sampling s | steps timed | step median ms | step p99 ms | first ms "
               "| final error | failed steps | NMPC/RTI |"), "|---" * 12 + "|"]
    for robot, r in results.items():
        for key, label in (("mpc", "set point"), ("reach_mpc", "reach")):
            m = r.get(key)
            if m is None:
                continue
            if _err(m):
                lines.append(f"| {robot} | {label} | {_err(m)} | | | | | | | | | |")
                continue
            prob = r.get("mpc_problem", {}) if key == "mpc" else m.get("problem", {})
            for name in ("nmpc", "rti"):
                c = m.get(name)
                if c is None:
                    continue
                if "error" in c:
                    lines.append(f"| {robot} | {label} | {name}: ERROR {c['error'][:90]} | | | | | | | | | |")
                    continue
                ratio = _f(m.get("nmpc_over_rti"), ".1f") if name == "rti" and "nmpc_over_rti" in m else ""
                lines.append(f"| {robot} | {label} | {name} | {_f(prob.get('N'))} | {_f(prob.get('sampling_s'))} "
                             f"| {c['steps_timed']} | {_f(c['step_median_ms'])} | {_f(c['step_p99_ms'])} | "
                             f"{_f(c['first_step_ms'])} | {_f(c['final_error'], '.1e')} | {c['failed_steps']} | "
                             f"{ratio} |")
    errors = [(robot, e["stage"], e["error"]) for robot, r in results.items() for e in r.get("errors", [])]
    lines += ["", "## Failures", ""]
    lines += [f"- {robot}, {stage}: {msg}" for robot, stage, msg in errors] or ["none"]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--robots", nargs="+", choices=ROBOTS, default=None, help=f"default: all ({', '.join(ROBOTS)})")
    parser.add_argument("--repeats", type=int, default=None, help="warm builds, solves, RTI loops (default 3)")
    parser.add_argument("--cold-repeats", type=int, default=1, help="cold builds per solver (default 1)")
    parser.add_argument("--nmpc-repeats", type=int, default=1, help="closed loops of the full-NLP NMPC (default 1)")
    parser.add_argument("--duration", type=float, default=None, help="closed-loop length, s (default 3; --quick 1)")
    parser.add_argument("--loop-budget", type=float, default=120.0,
                        help="wall s: a longer closed loop is stopped (recorded as an error), one longer than a "
                             "third of it not repeated (default 120)")
    parser.add_argument("--no-reach", action="store_true", help="skip the reach problem")
    parser.add_argument("--quick", action="store_true", help="the arm only, 1 repeat, 1 s closed loops")
    parser.add_argument("--json", type=Path, default=OUT / "robots.json")
    parser.add_argument("--report", type=Path, default=None, help="only print the tables of a JSON this script wrote")
    args = parser.parse_args(argv)
    if args.report is not None:
        saved = json.loads(args.report.read_text())
        print(markdown(saved["results"], saved["meta"]))
        return 0
    if args.quick:
        args.robots = args.robots or ["planar_2dof"]
        args.repeats = args.repeats or 1
        args.duration = args.duration or 1.0
    args.robots = args.robots or list(ROBOTS)
    args.repeats = args.repeats or 3
    args.duration = args.duration or 3.0
    if args.repeats < 1 or args.cold_repeats < 0 or args.nmpc_repeats < 1 or args.duration <= 0:
        parser.error("--repeats and --nmpc-repeats must be >= 1, --cold-repeats >= 0, --duration > 0")

    def log(msg: str) -> None:
        print(msg, flush=True)

    started = time.perf_counter()
    meta = {"date": time.strftime("%Y-%m-%d %H:%M:%S"), "loadavg_before": _load(), "cpu_count": os.cpu_count(),
            "python": sys.version.split()[0], "platform": platform.platform(), "casadi": ca.__version__,
            "repeats": args.repeats, "cold_repeats": args.cold_repeats, "nmpc_repeats": args.nmpc_repeats,
            "duration_s": args.duration, "quick": args.quick, "cache_dir": os.environ.get(CACHE_ENV),
            "gc_paused_during_loops": True, "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS")}
    results = {}
    for robot in args.robots:
        log(f"{robot} (load {_load()[0]})")
        try:
            results[robot] = bench_robot(robot, args, log)
        except KeyboardInterrupt:
            raise
        except Exception as exc:  # noqa: BLE001 - e.g. the catalogue has no entry: record, next robot
            results[robot] = {"robot": robot, "errors": [{"stage": "setup", "error": _error(exc)}]}
            log(f"  setup: ERROR {_error(exc)}")
    meta["loadavg_after"] = _load()
    meta["run_time_s"] = time.perf_counter() - started
    md = markdown(results, meta)
    write_json(args.json, {"meta": meta, "results": results})
    md_path = args.json.with_suffix(".md")
    md_path.write_text(md)
    print()
    print(md)
    print(f"wrote {args.json} and {md_path} ({meta['run_time_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
