"""The cost of the world: plans and RTI steps with obstacles and self-collision, beside the
same problems in free space, in the same run.

Per robot (``panda``, ``ur5``), scene size (0, 1, 5, 20 obstacles) and self-collision
(on, off), one case:

``plan``  ``pinmpc.solve`` of the reach problem (:func:`mpc.presets.problems.reach_problem`:
          the end effector from the robot's default start to :data:`TARGETS`, terminal task,
          the default solver), with the collision constraint
          (:class:`mpc.world.constraint.CollisionConstraint`, margin 1 cm) when the case has
          obstacles or self-collision: wall time, iterations, verdict, coal's exact minimum
          distance along the plan's fine replay (``plan.min_distance``, m) and the number of
          distance rows (pairs × N).
``rti``   the reach MPC (:func:`mpc.presets.problems.reach_mpc_problem`, horizon 0.5 s,
          sampling 0.05 s: N = 10) under :class:`mpc.rti.RTIController` (``qp='auto'``),
          closed loop on the nominal plant for ``--duration`` s from the same start: the
          step's wall time (median, p99 and max over every step but the first, which holds
          the initial SQP iterations), the distance rows (pairs × N), the primitives'
          smallest distance over the applied states (m, on numbers), and the final distance
          of the frame to its target (m).

The obstacles of a scene of size n are drawn once per robot (seeded): spheres, boxes and
capsules of 4-10 cm around the robot, 0.3-0.8 m from its base and 0.1-0.9 m high, each kept
only when coal's exact distance to the robot's meshes is at least 5 cm at the start and at
the inverse-kinematics posture of the target (the task stays possible); the scene of 20
begins with the scene of 5, which begins with the scene of 1. Free space (0 obstacles,
self-collision off) is each robot's baseline; ratios are to it, in the same run.

Run::

    .venv/bin/python benchmarks/collision.py [--quick] [--robots panda ur5] [--sizes 0 1 5 20]

``--quick``: UR5, 0 and 1 obstacle, self-collision off, 1 s loops, code on CasADi's virtual
machine (no gcc): the smoke test. Writes ``out/bench/collision.json`` and ``.md``. Compiled
code comes from the cache when present (the build time is reported beside it). OpenBLAS
runs single-threaded; the garbage collector is paused during each closed loop (as a
real-time loop would); the load average is recorded. No speed is asserted anywhere.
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
from typing import Any

import numpy as np
import pinocchio as pin

from mpc.control.closed_loop import run_closed_loop
from mpc.nlp.solver import solve
from mpc.presets.problems import joint_space_problem, reach_mpc_problem, reach_problem
from mpc.rti import RTIController
from mpc.world import Box, Capsule, ExactDistances, Scene, Sphere, robot_collision_model
from mpc.world.constraint import CollisionConstraint
from toolkit.inverse_kinematics import frame_inverse_kinematics
from toolkit.plant import Plant
from toolkit.results import write_json
from toolkit.robot import load_robot

OUT = Path(__file__).resolve().parent.parent / "out" / "bench"
#: The end effector's target per robot (m, in the world frame).
TARGETS = {"panda": (0.5, 0.2, 0.4), "ur5": (0.4, 0.3, 0.4)}
SIZES = (0, 1, 5, 20)
MARGIN = 0.01
#: An obstacle is kept when coal's distance to the meshes at the start and at the target's
#: posture is at least this (m).
CLEARANCE = 0.05
#: The goals of the collision issue, reported as met or missed: the ratio of a case with
#: self-collision and 5 obstacles to the same robot's free space.
GOALS = [("panda", 5, True, "rti", "step_median_ms", 2.0, "panda RTI step with self-collision and 5 obstacles ≤ 2x free"),
         ("panda", 5, True, "plan", "wall_s", 3.0, "panda plan with self-collision and 5 obstacles ≤ 3x free")]


def draw_scene(robot, model, size: int, q_keep: list[np.ndarray], seed: int) -> Scene:
    """``size`` obstacles around the robot, each clear of the meshes at the postures ``q_keep``."""
    rng = np.random.default_rng(seed)
    obstacles: list[Any] = []
    tries = 0
    while len(obstacles) < size:
        tries += 1
        if tries > 200 * (size + 1):
            raise RuntimeError(f"{robot.name}: no room for {size} obstacles clear of the start and the target")
        r, phi, z = rng.uniform(0.3, 0.8), rng.uniform(-np.pi, np.pi), rng.uniform(0.1, 0.9)
        position = [r * np.cos(phi), r * np.sin(phi), z]
        kind, extent = rng.integers(3), rng.uniform(0.04, 0.10)
        name = f"o{len(obstacles)}"
        if kind == 0:
            o = Sphere(name, radius=extent, position=position)
        elif kind == 1:
            o = Box(name, size=rng.uniform(0.04, 0.10, 3) * 2, position=position)
        else:
            o = Capsule(name, radius=extent / 2, length=2 * extent, position=position)
        exact = ExactDistances(model, Scene((o,)), self_collision=False)
        if min(exact.distances(q).min() for q in q_keep) >= CLEARANCE:
            obstacles.append(o)
    return Scene(tuple(obstacles))


def _pct(values: np.ndarray, p: float) -> float:
    return float(np.percentile(values, p)) if values.size else float("nan")


def plan_case(robot, collision, target, compile: bool) -> dict[str, Any]:
    start = time.perf_counter()
    problem = reach_problem(robot, target, collision=collision)
    plan = solve(problem, compile=compile)
    wall = time.perf_counter() - start
    return {"wall_s": wall, "solve_s": plan.solve_time_s, "iterations": plan.iterations, "verdict": plan.verdict,
            "status": plan.status, "min_distance": plan.min_distance,
            "rows": 0 if collision is None else collision.size * problem.steps}


def rti_case(robot, collision, target, duration: float, compile: bool) -> dict[str, Any]:
    problem = reach_mpc_problem(robot, target, horizon=0.5, sampling=0.05, collision=collision)
    start = time.perf_counter()
    ctrl = RTIController(problem, compile=compile)
    build = time.perf_counter() - start
    x0 = problem.x0
    gc.collect()
    gc.disable()
    try:
        res = run_closed_loop(ctrl, Plant(robot, problem.dt, substeps=20), x0, duration=duration)
    finally:
        gc.enable()
    steps = np.array([r.feedback_time_s + r.preparation_time_s for r in ctrl.records[1:]]) * 1e3
    data = robot.model.createData()
    frame = robot.model.getFrameId(problem.objective.frame)
    pin.framesForwardKinematics(robot.model, data, res.x[-1, :robot.nq])
    out = {"build_s": build, "step_median_ms": _pct(steps, 50), "step_p99_ms": _pct(steps, 99),
           "step_max_ms": float(steps.max()) if steps.size else float("nan"), "steps": int(steps.size),
           "failed_steps": int((~res.step_success).sum()), "qp": ctrl.qp_form,
           "rows": 0 if collision is None else collision.size * problem.steps,
           "final_frame_error_m": float(np.linalg.norm(data.oMf[frame].translation - np.asarray(target)))}
    if collision is not None:
        p = collision.parameter_trajectory(res.t)
        out["min_primitive_distance"] = float(min(collision.distances(x[:robot.nq], s).min()
                                                  for x, s in zip(res.x, p)))
    return out


def bench_robot(name: str, sizes: list[int], self_options: list[bool], duration: float, compile: bool,
                seed: int, progress) -> list[dict[str, Any]]:
    robot = load_robot(name)
    model = robot_collision_model(robot)
    target = TARGETS[name]
    q0 = joint_space_problem(robot).x0[:robot.nq]
    ik = frame_inverse_kinematics(robot, np.asarray(target), frame=robot.end_effector, q_init=q0,
                                  q_min=robot.model.lowerPositionLimit, q_max=robot.model.upperPositionLimit)
    scenes = {0: Scene(())}
    biggest = max(sizes)
    if biggest:
        full = draw_scene(robot, model, biggest, [q0, ik.q], seed)
        scenes.update({n: Scene(full.obstacles[:n]) for n in sizes if n})
    rows = []
    for n in sizes:
        for self_collision in self_options:
            case = {"robot": name, "obstacles": n, "self_collision": self_collision}
            collision = None
            if n or self_collision:
                collision = CollisionConstraint(model, scenes[n] if n else None, self_collision=self_collision,
                                                margin=MARGIN)
                case["pairs"] = collision.size
            else:
                case["pairs"] = 0
            progress(f"{name}: {n} obstacles, self-collision {'on' if self_collision else 'off'}: plan")
            try:
                case["plan"] = plan_case(robot, collision, target, compile)
            except Exception as exc:  # a case that cannot be posed is a row, not the end of the run
                case["plan"] = {"error": f"{type(exc).__name__}: {exc}"}
            progress(f"{name}: {n} obstacles, self-collision {'on' if self_collision else 'off'}: rti")
            try:
                case["rti"] = rti_case(robot, collision, target, duration, compile)
            except Exception as exc:
                case["rti"] = {"error": f"{type(exc).__name__}: {exc}"}
            rows.append(case)
    return rows


def ratios(rows: list[dict[str, Any]]) -> None:
    """Each case's plan wall time and RTI step median over its robot's free space."""
    base = {r["robot"]: r for r in rows if r["obstacles"] == 0 and not r["self_collision"]}
    for r in rows:
        b = base.get(r["robot"])
        if b is None:
            continue
        for part, metric in (("plan", "wall_s"), ("rti", "step_median_ms")):
            ours, free = r[part].get(metric), b[part].get(metric)
            if ours is not None and free:
                r[part][f"{metric}_ratio"] = ours / free


def goals(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    out = []
    for robot, n, self_collision, part, metric, bound, label in GOALS:
        row = next((r for r in rows if (r["robot"], r["obstacles"], r["self_collision"]) == (robot, n, self_collision)),
                   None)
        ratio = None if row is None else row[part].get(f"{metric}_ratio")
        out.append({"goal": label, "ratio": ratio, "met": None if ratio is None else bool(ratio <= bound)})
    return out


def _f(v: Any, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "-"
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    return str(v)


def markdown(rows: list[dict[str, Any]], goal_rows: list[dict[str, Any]], meta: dict[str, Any]) -> str:
    lines = ["# Collision benchmark", "",
             f"{meta['date']}, load average {meta['loadavg_before']} before, {meta['loadavg_after']} after; "
             f"compiled: {meta['compile']}", "",
             "| robot | obstacles | self | pairs | plan rows | plan s | x free | iterations | verdict | exact min d (m) "
             "| RTI rows | step median ms | p99 ms | max ms | x free | failed steps | min d (m) | frame error (m) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        p, q = r["plan"], r["rti"]
        lines.append(
            f"| {r['robot']} | {r['obstacles']} | {'on' if r['self_collision'] else 'off'} | {r['pairs']} | "
            f"{_f(p.get('rows'))} | {_f(p.get('wall_s'))} | {_f(p.get('wall_s_ratio'))} | {_f(p.get('iterations'))} | "
            f"{p.get('verdict', p.get('error', '-'))} | {_f(p.get('min_distance'))} | {_f(q.get('rows'))} | "
            f"{_f(q.get('step_median_ms'))} | {_f(q.get('step_p99_ms'))} | {_f(q.get('step_max_ms'))} | "
            f"{_f(q.get('step_median_ms_ratio'))} | {q.get('failed_steps', q.get('error', '-'))} | "
            f"{_f(q.get('min_primitive_distance'))} | {_f(q.get('final_frame_error_m'))} |")
    lines += ["", "| goal | ratio | met |", "|---|---|---|"]
    lines += [f"| {g['goal']} | {_f(g['ratio'])} | {g['met']} |" for g in goal_rows]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="UR5, 0 and 1 obstacle, no gcc: the smoke test")
    parser.add_argument("--robots", nargs="+", choices=sorted(TARGETS), default=["panda", "ur5"])
    parser.add_argument("--sizes", nargs="+", type=int, default=list(SIZES))
    parser.add_argument("--duration", type=float, default=2.0, help="closed-loop duration (s)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, default=OUT / "collision.json")
    args = parser.parse_args(argv)
    if any(n < 0 for n in args.sizes):
        parser.error("--sizes must be >= 0")
    robots, sizes, self_options = args.robots, sorted(set(args.sizes)), [False, True]
    duration, compile = args.duration, True
    if args.quick:
        robots, sizes, self_options, duration, compile = ["ur5"], [0, 1], [False], 1.0, False
    if 0 not in sizes:
        sizes = [0, *sizes]  # the baseline
    meta = {"date": time.strftime("%Y-%m-%d %H:%M:%S"), "loadavg_before": [round(x, 2) for x in os.getloadavg()],
            "cpu_count": os.cpu_count(), "python": sys.version.split()[0], "platform": platform.platform(),
            "compile": compile, "duration_s": duration, "margin_m": MARGIN, "seed": args.seed,
            "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS")}
    rows: list[dict[str, Any]] = []
    for name in robots:
        rows += bench_robot(name, sizes, self_options, duration, compile, args.seed,
                            lambda text: print(text, file=sys.stderr, flush=True))
    meta["loadavg_after"] = [round(x, 2) for x in os.getloadavg()]
    ratios(rows)
    goal_rows = goals(rows)
    md = markdown(rows, goal_rows, meta)
    write_json(args.json, {"meta": meta, "cases": rows, "goals": goal_rows})
    md_path = args.json.with_suffix(".md")
    md_path.write_text(md)
    print(md)
    print(f"wrote {args.json} and {md_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
