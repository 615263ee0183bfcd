"""Robustness of the ``pinmpc`` command over many robots, tasks and starts: what succeeds,
what is refused, what fails and why, what never ends, and how long each takes.

Every case is one run of the command as a user types it, a subprocess with ``--json``
(``--pinmpc PATH`` chooses the installed command, so that the same script measures two
versions), classified from its exit code (``pinmpc/exits.py``) and its JSON:

``succeeded``  exit 0;
``refused``    exit 2, bad input refused up front (the reason: its ``error:`` line);
``failed``     exit 1, a solver or a closed loop failed (the reason: the first ``error:`` line);
``timeout``    no end within ``--timeout`` s (time spent compiling, as the command announces
               it on stderr, is not counted, but one compilation over ``--build-timeout`` s
               ends the case too): its process group is killed, the benchmark goes on.
               ``--clock cpu`` counts the command's own CPU seconds instead of wall seconds
               (gcc's excluded; a busy machine then ends no case early), with a wall cap
               (``--wall-cap``, default four times the timeout);
``crashed``    any other exit (a signal, a traceback).

Robots: :data:`ROBOTS`, the ones of ``benchmarks/robots.py`` (planar_2dof, ur5, panda,
kinova), ur3 and so100 by name, and four arms of example-robot-data by URDF path that no
test names (Talos' left arm, SO-101, xArm7, Z1); robots without a default end effector get
``--frame`` (the frame named in :data:`ROBOTS`) for the Cartesian tasks. Tasks
(:data:`TASKS`): ``rest-to-rest`` (``pinmpc solve rest-to-rest``), ``reach`` (``pinmpc solve
reach --position P``, P the end effector's position at q_reach, 0.3 of the way from the
middle of the joint range, clipped to ±π, to its upper end: inside the limits, so
reachable), ``set-point`` (``pinmpc mpc rest-to-rest``; ``set-point-rti`` with ``--solver rti``,
only when asked for), ``circle`` and ``circle-rti`` (``pinmpc mpc circle --radius 0.1 --period
4``, the default solver and ``--solver rti``). Starts: the command's default, and ``--random-starts`` configurations
drawn uniformly in the middle 80 % of each joint's range (clipped to ±π; seeded per robot
by ``--seed`` and the robot's name), at rest, given as ``--q0``; the targets stay the
command's.

A success is checked independently with plain Pinocchio (``pinocchio.aba`` and forward
kinematics on the robot's model, no CasADi and none of pinmpc's transcriptions or plants):
a plan's node defects against fine RK4 (the controls held over each interval), its
terminal error (rest to rest: ‖x_N − x_f‖; reach: the frame's distance to P, m) and its
excess over the torque, velocity and position bounds; a closed loop re-simulated step by
step with fine RK4 from each recorded state and control, its excess over the joint bounds
(rad, and relative for velocities and torques), the largest |q|, and its task error: set
point ‖q_K − q_f‖∞ at the end, circle the frame's RMS and largest distance to the circle
(p(t) = c + ρ(cos ωt e₁ + sin ωt e₂), c = p(0) − ρ e₁, e₁ = y, e₂ = −x: the CLI's
reference, m). The tolerances are :data:`TOLERANCES`; a success outside them is counted as
"check failed".

Wall time of each case: the whole command (imports, code generation, gcc, solve, checks);
the time the command reports compiling is given beside it, and the CPU seconds of the
command's own process (``own_cpu_s``) and of it with its children (``cpu_s``, gcc included). Background builds are off
(``PINMPC_BACKGROUND_BUILDS=0``: each compilation is done in the case that needs it, and
no process outlives its case); the compile cache is the command's (``$PINMPC_CACHE_DIR`` or
its default; ``--cache-dir`` to choose one). OpenBLAS runs single-threaded. The load
average is recorded per case: the machines are shared. No speed is asserted anywhere.

Run::

    .venv/bin/python benchmarks/robustness.py [--quick] [--pinmpc .venv/bin/pinmpc]
        [--robots ur3 so101] [--tasks reach circle-rti] [--random-starts 2] [--timeout 60]

``--quick``: the planar arm, two tasks, the default start and one random start (the smoke
test). Writes ``out/bench/robustness.json`` (``--json``; rewritten after every case, so a
stopped run keeps what it measured) and the tables as markdown beside it; ``--report
FILE`` prints the tables of a JSON this script wrote.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before NumPy loads OpenBLAS

import argparse
import json
import re
import resource
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import zlib
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from toolkit.results import write_json
from toolkit.robot import Robot, example_robot_data_dir, load_robot

OUT = Path(__file__).resolve().parent.parent / "out" / "bench"


@dataclass(frozen=True)
class RobotCase:
    """A robot of the benchmark: ``robot`` a name of ``pinmpc robots`` or (``by_path``) a URDF
    path inside example-robot-data's ``robots`` folder; ``frame`` the ``--frame`` of the
    Cartesian tasks (None: the robot's own end effector)."""

    robot: str
    by_path: bool = False
    frame: str | None = None


ROBOTS: dict[str, RobotCase] = {
    "planar_2dof": RobotCase("planar_2dof"),
    "ur5": RobotCase("ur5"),
    "panda": RobotCase("panda"),
    "kinova": RobotCase("kinova"),
    "ur3": RobotCase("ur3"),
    "so100": RobotCase("so100", frame="jaw"),
    "talos_left_arm": RobotCase("talos_data/robots/talos_left_arm.urdf", True, "wrist_left_ft_tool_link"),
    "so101": RobotCase("so_arm_description/urdf/so101.urdf", True, "gripper_frame_link"),
    "xarm7": RobotCase("xarm_description/urdf/xarm7.urdf", True, "link_eef"),
    "z1": RobotCase("z1_description/urdf/z1.urdf", True, "gripperStator"),
}


@dataclass(frozen=True)
class Task:
    """A task: the command's words, whether it is a plan or a closed loop, whether it takes
    a frame (``--frame``) and whether it needs the reach target (``--position``)."""

    argv: tuple[str, ...]
    kind: str  # "plan" or "loop"
    cartesian: bool = False
    reach: bool = False


CIRCLE_RADIUS, CIRCLE_PERIOD = 0.1, 4.0  # m, s: the CLI's defaults, given explicitly
_CIRCLE = ("--radius", str(CIRCLE_RADIUS), "--period", str(CIRCLE_PERIOD), "--no-progress")
TASKS: dict[str, Task] = {
    "rest-to-rest": Task(("solve", "rest-to-rest"), "plan"),
    "reach": Task(("solve", "reach"), "plan", cartesian=True, reach=True),
    "set-point": Task(("mpc", "rest-to-rest", "--no-progress"), "loop"),
    "set-point-rti": Task(("mpc", "rest-to-rest", "--solver", "rti", "--no-progress"), "loop"),
    "circle": Task(("mpc", "circle", *_CIRCLE), "loop", cartesian=True),
    "circle-rti": Task(("mpc", "circle", "--solver", "rti", *_CIRCLE), "loop", cartesian=True),
}
#: The tasks of a run without --tasks (the set point by RTI on demand: the circle covers the RTI).
DEFAULT_TASKS = ("rest-to-rest", "reach", "set-point", "circle", "circle-rti")
QUICK_TASKS = ("rest-to-rest", "circle-rti")

CLASSES = ("succeeded", "refused", "failed", "timeout", "crashed")
EXIT_CLASSES = {0: "succeeded", 1: "failed", 2: "refused"}

#: Tolerances of the independent checks of a success.
TOLERANCES = {
    "plan_defect": 1e-3,         # max |fine RK4 of an interval − the next node| (state units)
    "plan_terminal": 1e-3,       # rest to rest: ‖x_N − x_f‖∞
    "reach_m": 1e-3,             # the frame's distance to the target (m)
    "plan_bound_rel": 1e-4,      # relative excess over |u| ≤ u_max, |v| ≤ v_max
    "plan_q_bound": 1e-4,        # rad outside [q_min, q_max]
    "resimulation": 1e-6,        # closed loop: max |fine RK4 of a step − the next recorded state|
    "loop_q_bound": 0.05,        # rad outside [q_min, q_max]
    "loop_v_rel": 0.10,          # relative excess over v_max
    "loop_u_rel": 1e-6,          # relative excess over u_max
    "set_point_q": 1e-2,         # rad, ‖q_K − q_f‖∞
    "circle_rms_m": 1e-2,        # m, RMS distance to the circle
}
CHECK_SUBSTEPS = 20  # RK4 substeps per interval of the checks

_ERROR_LINE = re.compile(r"^pinmpc(?: [\w-]+)?: error: (.*)$")
_COMPILING = re.compile(r"^pinmpc: compiling (.+?), once")
_COMPILED = re.compile(r"^pinmpc: (?:compiled|stopped compiling) (.+?) in ([0-9.]+) s")
_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def _load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


# -- the cases --------------------------------------------------------------------------------
def robot_argument(case: RobotCase) -> str:
    """What ``--robot`` gets: the name, or the URDF's absolute path."""
    return str(example_robot_data_dir() / case.robot) if case.by_path else case.robot


def clipped_limits(robot: Robot) -> tuple[np.ndarray, np.ndarray]:
    lo = np.clip(np.asarray(robot.model.lowerPositionLimit, dtype=np.float64), -np.pi, np.pi)
    hi = np.clip(np.asarray(robot.model.upperPositionLimit, dtype=np.float64), -np.pi, np.pi)
    return lo, hi


def random_starts(name: str, robot: Robot, count: int, seed: int) -> list[np.ndarray]:
    """``count`` configurations uniform in the middle 80 % of each (±π-clipped) joint range,
    seeded by ``seed`` and the robot's name (the same whatever the other robots)."""
    rng = np.random.default_rng([seed, zlib.crc32(name.encode())])
    lo, hi = clipped_limits(robot)
    return [lo + rng.uniform(0.1, 0.9, lo.size) * (hi - lo) for _ in range(count)]


def reach_target(robot: Robot, frame: str | None) -> tuple[np.ndarray, np.ndarray]:
    """(q_reach, the frame's position there): 0.3 of the way from the middle of each joint's
    range to its upper end."""
    lo, hi = clipped_limits(robot)
    mid = 0.5 * (lo + hi)
    q = mid + 0.3 * (hi - mid)
    return q, frame_position(robot, frame, q)


def frame_position(robot: Robot, frame: str | None, q: np.ndarray) -> np.ndarray:
    """The frame's world position (m) by Pinocchio's forward kinematics."""
    fid = robot.model.getFrameId(frame or robot.end_effector)
    pin.framesForwardKinematics(robot.model, robot.data, np.asarray(q, dtype=np.float64))
    return np.array(robot.data.oMf[fid].translation)


def _numbers(q: np.ndarray) -> str:
    return " ".join(f"{v:.6f}" for v in q)


def command(pinmpc: str, robot_arg: str, case: RobotCase, task: Task, q0: np.ndarray | None,
            position: np.ndarray | None, json_path: Path) -> list[str]:
    argv = [pinmpc, *task.argv, "--robot", robot_arg]
    if task.cartesian and case.frame:
        argv += ["--frame", case.frame]
    if task.reach:
        argv += ["--position", _numbers(position)]
    if q0 is not None:
        argv += ["--q0", _numbers(q0)]
    return [*argv, "--json", str(json_path)]


# -- running one case ----------------------------------------------------------------------------
class _Compilations:
    """What the command announces compiling on stderr: the seconds of the finished builds and
    the start (monotonic) of the running ones."""

    def __init__(self) -> None:
        self.done_s = 0.0
        self.count = 0
        self.running: dict[str, float] = {}
        self.lock = threading.Lock()

    def line(self, text: str) -> None:
        with self.lock:
            if m := _COMPILING.match(text):
                self.running[m.group(1)] = time.monotonic()
            elif m := _COMPILED.match(text):
                self.running.pop(m.group(1), None)
                self.done_s += float(m.group(2))
                self.count += 1

    def now(self) -> tuple[float, float]:
        """(seconds compiling so far, of which the longest running build's)."""
        with self.lock:
            now = time.monotonic()
            running = [now - t for t in self.running.values()]
            return self.done_s + sum(running), max(running, default=0.0)


def _reader(stream: Any, lines: list[str], on_line: Any = None) -> None:
    for raw in iter(stream.readline, ""):
        text = raw.rstrip("\n").split("\r")[-1]
        lines.append(text)
        if on_line is not None:
            on_line(text)
    stream.close()


def _kill_group(pid: int) -> None:
    try:
        os.killpg(pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def _own_cpu_s(pid: int) -> float | None:
    """CPU seconds (user + system) of process ``pid`` itself, not of its children (gcc), from
    /proc (None where there is none)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / _CLOCK_TICKS  # utime, stime


_CLOCK_TICKS = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def run_case(argv: list[str], env: dict[str, str], timeout_s: float, build_timeout_s: float,
             clock: str = "wall", wall_cap_s: float = float("inf"), cwd: str | None = None) -> dict[str, Any]:
    """Run the command in its own process group and kill the group after ``timeout_s`` s
    outside announced compilations (``clock`` 'wall'), or of the command's own CPU time
    ('cpu': gcc's excluded; then also after ``wall_cap_s`` wall s outside compilations), or
    when one compilation runs over ``build_timeout_s``."""
    out: list[str] = []
    err: list[str] = []
    builds = _Compilations()
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.monotonic()
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True, errors="replace", cwd=cwd)
    threads = [threading.Thread(target=_reader, args=(proc.stdout, out), daemon=True),
               threading.Thread(target=_reader, args=(proc.stderr, err, builds.line), daemon=True)]
    for t in threads:
        t.start()
    killed, own_cpu = None, None
    try:
        while proc.poll() is None:
            wall = time.monotonic() - start
            own_cpu = _own_cpu_s(proc.pid) or own_cpu
            compiling, longest = builds.now()
            if clock == "wall" and wall - compiling > timeout_s:
                killed = (f"no end after {wall - compiling:.0f} s outside compilations (--timeout {timeout_s:g}; "
                          f"{own_cpu or 0:.0f} s of its own CPU)")
            elif clock == "cpu" and own_cpu is not None and own_cpu > timeout_s:
                killed = f"no end after {own_cpu:.0f} s of CPU (--timeout {timeout_s:g}, --clock cpu)"
            elif clock == "cpu" and wall - compiling > wall_cap_s:
                killed = f"no end after {wall - compiling:.0f} s outside compilations (--wall-cap {wall_cap_s:g})"
            elif longest > build_timeout_s:
                killed = f"one compilation ran over {build_timeout_s:g} s (--build-timeout)"
            if killed:
                _kill_group(proc.pid)
                break
            time.sleep(0.1)
        proc.wait()
    finally:
        _kill_group(proc.pid)  # whatever the command left behind in its group (none normally)
    wall = time.monotonic() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    for t in threads:
        t.join(timeout=5)
    compiling, _ = builds.now()
    cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    return {"exit_code": None if killed else proc.returncode, "wall_s": wall, "compile_s": compiling,
            "compilations": builds.count, "cpu_s": cpu, "own_cpu_s": own_cpu, "killed": killed,
            "stdout": out, "stderr": err}


def classify(run: dict[str, Any]) -> tuple[str, str | None]:
    """(class, reason): the reason of a refusal or failure is the first ``error:`` line of
    stderr (else its last line); of a timeout, why it was ended and the last line printed."""
    err = [line for line in run["stderr"] if line.strip()]
    if run["killed"]:
        last = (err or [line for line in run["stdout"] if line.strip()] or ["nothing printed"])[-1]
        return "timeout", f"{run['killed']}; last line: {last.strip()[:200]}"
    cls = EXIT_CLASSES.get(run["exit_code"], "crashed")
    if cls == "succeeded":
        return cls, None
    for line in err:
        if m := _ERROR_LINE.match(line.strip()):
            return cls, m.group(1).strip()[:400]
    if cls == "crashed":
        return cls, f"exit {run['exit_code']}: {(err or ['nothing on stderr'])[-1].strip()[:300]}"
    return cls, (err[-1].strip()[:400] if err else "nothing on stderr")


def reason_kind(reason: str) -> str:
    """A reason with its numbers replaced by '#' (and paths shortened): failures of one cause
    on different robots and starts group together."""
    text = re.sub(r"/\S*/([^/\s]+)", r"\1", reason)
    return _NUMBER.sub("#", text)


# -- the independent checks -----------------------------------------------------------------
def _rk4(robot: Robot, x: np.ndarray, u: np.ndarray, dt: float, substeps: int = CHECK_SUBSTEPS) -> np.ndarray:
    """Fine RK4 of ẋ = (v, ABA(q, v, u)), u held (plain Pinocchio; independent of the toolkit's
    integrators on purpose)."""
    m, d, n = robot.model, robot.data, robot.model.nv

    def f(s: np.ndarray) -> np.ndarray:
        return np.concatenate([s[n:], pin.aba(m, d, s[:n], s[n:], u)])

    h = dt / substeps
    for _ in range(substeps):
        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


def _vector(problem: dict[str, Any], key: str, n: int) -> np.ndarray | None:
    value = problem.get(key)
    if value is None:
        return None
    return np.broadcast_to(np.asarray(value, dtype=np.float64), (n,))


def _bound_excess(x: np.ndarray, u: np.ndarray, problem: dict[str, Any], n: int) -> dict[str, float]:
    """Largest excess over the bounds: q (rad outside), v and u (relative to their bound)."""
    out: dict[str, float] = {}
    q, v = x[:, :n], x[:, n:2 * n]
    q_min, q_max = _vector(problem, "q_min", n), _vector(problem, "q_max", n)
    if q_min is not None and q_max is not None:
        out["q_excess_rad"] = float(max(0.0, np.max(q_min - q), np.max(q - q_max)))
    for name, values, key in (("v", v, "v_max"), ("u", u, "u_max")):
        bound = _vector(problem, key, n)
        if bound is not None and values.size:
            with np.errstate(divide="ignore", invalid="ignore"):
                rel = np.where(np.isfinite(bound), np.abs(values) / bound - 1.0, -1.0)
            out[f"{name}_excess_rel"] = float(max(0.0, np.max(rel)))
    return out


def check_plan(robot: Robot, plan: dict[str, Any], frame: str | None, position: np.ndarray | None) -> dict[str, Any]:
    x, u, t = (np.asarray(plan[k], dtype=np.float64) for k in ("x", "u", "t"))
    n = robot.model.nv
    if x.ndim != 2 or x.shape[1] != 2 * n or u.shape[-1] != n:
        return {"skipped": f"state width {x.shape} is not 2 x {n} (the robot's nv here)"}
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u))):
        return {"failed": ["not finite"], "finite": False}
    defects = [np.max(np.abs(_rk4(robot, x[k], u[k], t[k + 1] - t[k]) - x[k + 1])) for k in range(len(u))]
    problem = (plan.get("extra") or {}).get("problem") or {}
    out: dict[str, Any] = {"defect_max": float(max(defects)), **_bound_excess(x, u, problem, n)}
    failed = []
    if out["defect_max"] > TOLERANCES["plan_defect"]:
        failed.append("defect")
    if position is not None:
        out["frame_error_m"] = float(np.linalg.norm(frame_position(robot, frame, x[-1, :n]) - position))
        if out["frame_error_m"] > TOLERANCES["reach_m"]:
            failed.append("frame error")
    elif problem.get("xf") is not None:
        out["terminal_error"] = float(np.max(np.abs(x[-1] - np.asarray(problem["xf"]))))
        if out["terminal_error"] > TOLERANCES["plan_terminal"]:
            failed.append("terminal error")
    if out.get("q_excess_rad", 0.0) > TOLERANCES["plan_q_bound"]:
        failed.append("q bounds")
    if max(out.get("v_excess_rel", 0.0), out.get("u_excess_rel", 0.0)) > TOLERANCES["plan_bound_rel"]:
        failed.append("v/u bounds")
    out["failed"] = failed
    return out


def check_loop(robot: Robot, result: dict[str, Any], frame: str | None, circle: bool) -> dict[str, Any]:
    x, u, t = (np.asarray(result[k], dtype=np.float64) for k in ("x", "u", "t"))
    n = robot.model.nv
    if x.ndim != 2 or x.shape[1] != 2 * n or (u.size and u.shape[-1] != n):
        return {"skipped": f"state width {x.shape} is not 2 x {n} (the robot's nv here)"}
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u))):
        return {"failed": ["not finite"], "finite": False}
    problem = (result.get("settings") or {}).get("problem_numbers") or {}
    resim = [np.max(np.abs(_rk4(robot, x[k], u[k], t[k + 1] - t[k]) - x[k + 1])) for k in range(len(u))]
    out: dict[str, Any] = {"resimulation_max": float(max(resim, default=0.0)), "q_abs_max": float(np.max(np.abs(x[:, :n]))),
                           **_bound_excess(x, u, problem, n)}
    failed = []
    if out["resimulation_max"] > TOLERANCES["resimulation"]:
        failed.append("re-simulation")
    if out.get("q_excess_rad", 0.0) > TOLERANCES["loop_q_bound"]:
        failed.append("q bounds")
    if out.get("v_excess_rel", 0.0) > TOLERANCES["loop_v_rel"]:
        failed.append("v bounds")
    if out.get("u_excess_rel", 0.0) > TOLERANCES["loop_u_rel"]:
        failed.append("u bounds")
    if circle:
        start = frame_position(robot, frame, x[0, :n])
        e1, e2 = np.array([0.0, 1.0, 0.0]), np.array([-1.0, 0.0, 0.0])
        a = 2.0 * np.pi * t / CIRCLE_PERIOD
        ref = start - CIRCLE_RADIUS * e1 + CIRCLE_RADIUS * (np.cos(a)[:, None] * e1 + np.sin(a)[:, None] * e2)
        err = np.array([np.linalg.norm(frame_position(robot, frame, xk[:n]) - rk) for xk, rk in zip(x, ref)])
        out["circle_rms_m"], out["circle_max_m"] = float(np.sqrt(np.mean(err**2))), float(np.max(err))
        if out["circle_rms_m"] > TOLERANCES["circle_rms_m"]:
            failed.append("circle error")
    elif problem.get("xf") is not None:
        out["set_point_error"] = float(np.max(np.abs(x[-1, :n] - np.asarray(problem["xf"])[:n])))
        if out["set_point_error"] > TOLERANCES["set_point_q"]:
            failed.append("set point error")
    out["failed"] = failed
    return out


def summary_fields(kind: str, data: dict[str, Any]) -> dict[str, Any]:
    """The few figures of the command's own JSON worth keeping."""
    if kind == "plan":
        keys = ("solver", "status", "iterations", "solve_time_s", "build_time_s", "terminal_error",
                "feedback_replay_terminal_error", "constraint_violation", "steps", "substeps")
        return {k: data.get(k) for k in keys if k in data}
    st = np.asarray(data.get("step_solve_time_s", []), dtype=np.float64)
    settings = data.get("settings") or {}
    out = {"steps": int(st.size), "failed_steps": int(np.sum(~np.asarray(data.get("step_success", []), dtype=bool))),
           "step_max_s": float(st.max()) if st.size else None,
           "step_median_s": float(np.median(st)) if st.size else None, "final_error": data.get("final_error"),
           "solver": settings.get("solver"), "sampling_s": settings.get("sampling")}
    for key in ("task_rms_error", "task_max_error"):
        if key in settings:
            out[key] = settings[key]
    return out


def check_case(robot: Robot, case: RobotCase, task: Task, data: dict[str, Any],
               position: np.ndarray | None) -> dict[str, Any]:
    try:
        if task.kind == "plan":
            return check_plan(robot, data, case.frame, position)
        return check_loop(robot, data, case.frame, circle=task.cartesian)
    except Exception as exc:  # noqa: BLE001 - a check that cannot run is recorded, the run goes on
        return {"skipped": f"{type(exc).__name__}: {exc}"[:300]}


# -- the run ------------------------------------------------------------------------------
def _interpreter(pinmpc: str) -> str | None:
    """The Python of an installed console script (its #! line), if it has one."""
    try:
        first = Path(pinmpc).read_text(errors="replace").splitlines()[0]
    except (OSError, IndexError):
        return None
    if not first.startswith("#!"):
        return None
    words = first[2:].split()
    if words and Path(words[0]).name == "env" and len(words) > 1:
        words = words[1:]  # #!/usr/bin/env python3
    # A shell wrapper (#!/bin/sh ... exec python -m pinmpc) has no Python of its own to ask.
    return words[0] if words and Path(words[0]).name.startswith("python") else None


def describe_command(pinmpc: str, env: dict[str, str]) -> dict[str, Any]:
    """The command's version and where its package lives."""
    info: dict[str, Any] = {"path": pinmpc}
    proc = subprocess.run([pinmpc, "--version"], capture_output=True, text=True, env=env, timeout=120)
    info["version"] = (proc.stdout or proc.stderr).strip()
    python = _interpreter(pinmpc)
    if python:
        # From "/": the current folder (a checkout, say) must not shadow the installed package.
        proc = subprocess.run([python, "-c", "import pinmpc; print(pinmpc.__file__)"], capture_output=True,
                              text=True, env=env, timeout=120, cwd="/")
        info["package"] = proc.stdout.strip() or proc.stderr.strip()[-300:]
    else:
        try:
            text = Path(pinmpc).read_text(errors="replace")
        except OSError:
            text = ""
        if text.startswith("#!") and len(text) < 2000:  # a wrapper script: what it runs
            info["wrapper"] = [line for line in text.splitlines()[1:] if line.strip() and not line.startswith("#")]
    return info


def run_robot(name: str, args: argparse.Namespace, env: dict[str, str], log: Any,
              record: Any) -> dict[str, Any]:
    case = ROBOTS[name]
    robot_arg = robot_argument(case)
    robot = load_robot(robot_arg)
    starts: list[tuple[str, np.ndarray | None]] = [("default", None)]
    starts += [(f"random {i + 1}", q) for i, q in enumerate(random_starts(name, robot, args.random_starts, args.seed))]
    q_reach, position = (None, None)
    if any(TASKS[t].reach for t in args.tasks):
        q_reach, position = reach_target(robot, case.frame)
    info = {"robot": robot_arg, "by_path": case.by_path, "frame": case.frame or robot.end_effector, "nv": robot.model.nv,
            "starts": {label: None if q is None else q.tolist() for label, q in starts},
            "q_reach": None if q_reach is None else q_reach.tolist(),
            "reach_position": None if position is None else position.tolist()}
    with tempfile.TemporaryDirectory(prefix="pinmpc_robustness_") as tmp:
        for task_name in args.tasks:
            task = TASKS[task_name]
            for label, q0 in starts:
                json_path = Path(tmp) / f"{task_name}_{label.replace(' ', '_')}.json"
                argv = command(args.pinmpc, robot_arg, case, task, q0, position, json_path)
                load = _load()
                run = run_case(argv, env, args.timeout, args.build_timeout, args.clock, args.wall_cap, cwd=tmp)
                cls, reason = classify(run)
                row: dict[str, Any] = {"robot": name, "task": task_name, "start": label, "class": cls,
                                       "reason": reason, "exit_code": run["exit_code"], "wall_s": run["wall_s"],
                                       "compile_s": run["compile_s"], "compilations": run["compilations"],
                                       "cpu_s": run["cpu_s"], "own_cpu_s": run["own_cpu_s"],
                                       "loadavg": load, "argv": [Path(argv[0]).name, *argv[1:-2]],
                                       "traceback": any("Traceback (most recent call last)" in line
                                                        for line in run["stderr"]),
                                       "notes": [line.strip()[:300] for line in run["stderr"]
                                                 if re.match(r"^\s*(note|warning|pinmpc: warning):", line)][:5],
                                       "stderr_tail": [line[:300] for line in run["stderr"][-8:]],
                                       "stdout_tail": [line[:300] for line in run["stdout"][-6:]]}
                if json_path.is_file():
                    try:
                        data = json.loads(json_path.read_text())
                    except (OSError, ValueError) as exc:
                        row["json_error"] = str(exc)[:200]
                    else:
                        row["result"] = summary_fields(task.kind, data)
                        if cls == "succeeded":
                            row["check"] = check_case(robot, case, task, data, position if task.reach else None)
                    json_path.unlink(missing_ok=True)
                record(row)
                check = row.get("check") or {}
                flag = f" (check failed: {', '.join(check['failed'])})" if check.get("failed") else ""
                compiling = f" ({run['compile_s']:.0f} s compiling)" if run["compile_s"] >= 1 else ""
                why = f": {reason[:140]}" if reason else ""
                log(f"  {task_name:>13} {label:>8}: {cls}{flag} in {run['wall_s']:.1f} s{compiling}{why}")
    return info


# -- output ---------------------------------------------------------------------------------------
SYMBOLS = {"succeeded": "ok", "refused": "R", "failed": "F", "timeout": "T", "crashed": "X"}


def _symbol(row: dict[str, Any]) -> str:
    s = SYMBOLS[row["class"]]
    return s + "!" if (row.get("check") or {}).get("failed") else s


def robot_table(cases: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per robot: counts per class, successes whose check failed, wall times (s)."""
    out: dict[str, dict[str, Any]] = {}
    for robot in dict.fromkeys(c["robot"] for c in cases):
        rows = [c for c in cases if c["robot"] == robot]
        counts = Counter(c["class"] for c in rows)
        walls = [c["wall_s"] for c in rows]
        out[robot] = {"cases": len(rows), **{k: counts.get(k, 0) for k in CLASSES},
                      "check_failed": sum(bool((c.get("check") or {}).get("failed")) for c in rows),
                      "wall_median_s": float(statistics.median(walls)), "wall_max_s": float(max(walls)),
                      "compile_s": float(sum(c["compile_s"] for c in rows)),
                      "cpu_median_s": _median([c.get("own_cpu_s") for c in rows])}
    return out


def _median(values: list[float | None]) -> float | None:
    known = [v for v in values if v is not None]
    return float(statistics.median(known)) if known else None


def _cpu(value: float | None) -> str:
    return "–" if value is None else f"{value:.1f}"


def _pct(k: int, n: int) -> str:
    return f"{k} ({100 * k / n:.0f} %)" if k else "0"


def markdown(report: dict[str, Any]) -> str:
    meta, cases = report["meta"], report["cases"]
    label = f" — {meta['label']}" if meta.get("label") else ""
    cmd = meta.get("command", {})
    lines = [f"# Robustness benchmark{label} ({meta['date']})", "",
             (f"`{cmd.get('path')}` ({cmd.get('version')}, "
              + (f"package {cmd['package']}" if cmd.get("package") else
                 f"wrapper `{'; '.join(cmd.get('wrapper') or ['?'])}`") + "); "
              f"{meta['cpu_count']} CPUs, load average before {meta['loadavg_before']}, after "
              f"{meta.get('loadavg_after', '–')}; timeout {meta['timeout_s']:g} s per case "
              + ("of the command's own CPU" if meta.get("clock") == "cpu" else "outside compilations") + " "
              f"(one compilation at most {meta['build_timeout_s']:g} s); starts: default + {meta['random_starts']} "
              f"random (seed {meta['seed']}); run time {meta.get('run_time_s', float('nan')):.0f} s"
              + ("" if meta.get("complete") else "; **incomplete run**") + "."), ""]
    if not cases:
        return "\n".join(lines + ["no cases"]) + "\n"
    table = robot_table(cases)
    lines += ["## Per robot", "",
              "| robot | cases | succeeded | refused | failed | timeout | crashed | succeeded, check failed "
              "| wall median s | wall max s | compiling s (sum) | own CPU median s |", "|---" * 12 + "|"]
    total = Counter()
    for robot, r in table.items():
        n = r["cases"]
        total.update({k: r[k] for k in (*CLASSES, "cases", "check_failed")})
        lines.append(f"| {robot} | {n} | " + " | ".join(_pct(r[k], n) for k in CLASSES)
                     + f" | {r['check_failed']} | {r['wall_median_s']:.1f} | {r['wall_max_s']:.1f} "
                       f"| {r['compile_s']:.0f} | {_cpu(r.get('cpu_median_s'))} |")
    walls = [c["wall_s"] for c in cases]
    lines.append(f"| **all** | {total['cases']} | " + " | ".join(_pct(total[k], total["cases"]) for k in CLASSES)
                 + f" | {total['check_failed']} | {statistics.median(walls):.1f} | {max(walls):.1f} "
                   f"| {sum(c['compile_s'] for c in cases):.0f} | "
                   f"{_cpu(_median([c.get('own_cpu_s') for c in cases]))} |")
    tasks = list(dict.fromkeys(c["task"] for c in cases))
    starts = list(dict.fromkeys(c["start"] for c in cases))
    lines += ["", f"## Per robot and task (starts: {', '.join(starts)}; ok succeeded, ok! succeeded but the "
              "independent check failed, R refused, F failed, T timeout, X crashed; seconds of wall time)", "",
              "| robot | " + " | ".join(tasks) + " |", "|---" * (len(tasks) + 1) + "|"]
    for robot in table:
        cells = []
        for task in tasks:
            rows = [c for c in cases if c["robot"] == robot and c["task"] == task]
            cells.append(" ".join(f"{_symbol(c)} {c['wall_s']:.0f}" for c in rows) or "–")
        lines.append(f"| {robot} | " + " | ".join(cells) + " |")
    kinds: dict[str, list[dict[str, Any]]] = {}
    for c in cases:
        if c["reason"]:
            kinds.setdefault(f"{c['class']}: {reason_kind(c['reason'])}", []).append(c)
    lines += ["", "## Reasons (refusals, failures, timeouts, crashes; numbers as #)", ""]
    for kind, rows in sorted(kinds.items(), key=lambda kv: (-len(kv[1]), kv[0])):
        where = "; ".join(f"{c['robot']} {c['task']} {c['start']}" for c in rows[:8]) + (" …" if len(rows) > 8 else "")
        lines.append(f"- {len(rows)} x {kind[:300]} ({where})")
    if not kinds:
        lines.append("none")
    bad = [c for c in cases if (c.get("check") or {}).get("failed")]
    lines += ["", "## Successes whose independent check failed (tolerances in the JSON's meta)", ""]
    for c in bad:
        figures = ", ".join(f"{k} {v:.3g}" for k, v in c["check"].items() if isinstance(v, float))
        lines.append(f"- {c['robot']} {c['task']} {c['start']}: {', '.join(c['check']['failed'])} ({figures})")
    if not bad:
        lines.append("none")
    skipped = [c for c in cases if "skipped" in (c.get("check") or {})]
    if skipped:
        lines += ["", "Checks not run: " + "; ".join(f"{c['robot']} {c['task']} {c['start']}: "
                                                     f"{c['check']['skipped'][:120]}" for c in skipped)]
    tb = [c for c in cases if c.get("traceback")]
    if tb:
        lines += ["", "Tracebacks on stderr: " + "; ".join(f"{c['robot']} {c['task']} {c['start']}" for c in tb)]
    return "\n".join(lines) + "\n"


def _default_pinmpc() -> str:
    beside = Path(sys.executable).parent / "pinmpc"
    return str(beside) if beside.is_file() else (shutil.which("pinmpc") or "pinmpc")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pinmpc", default=None, help="the pinmpc command to measure (default: the one beside this "
                                                      "Python, else the one on PATH)")
    parser.add_argument("--robots", nargs="+", choices=list(ROBOTS), default=None,
                        help=f"default: all ({', '.join(ROBOTS)})")
    parser.add_argument("--tasks", nargs="+", choices=list(TASKS), default=None,
                        help=f"default: {', '.join(DEFAULT_TASKS)}")
    parser.add_argument("--random-starts", type=int, default=None, help="random starts per robot (default 2)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random starts (default 0)")
    parser.add_argument("--timeout", type=float, default=60.0,
                        help="s per case outside compilations; a longer case is killed (default 60)")
    parser.add_argument("--clock", choices=["wall", "cpu"], default="wall",
                        help="what --timeout counts: wall s outside compilations (default), or the command's own "
                             "CPU s (gcc's excluded: the same on a busy machine), with --wall-cap")
    parser.add_argument("--wall-cap", type=float, default=None,
                        help="--clock cpu: wall s outside compilations after which a case is killed anyway "
                             "(default 4 x --timeout)")
    parser.add_argument("--build-timeout", type=float, default=600.0,
                        help="s: a case with one compilation running longer is killed (default 600)")
    parser.add_argument("--cache-dir", type=Path, default=None,
                        help="PINMPC_CACHE_DIR of the commands (default: theirs)")
    parser.add_argument("--label", default="", help="a name for this run in the tables (e.g. 'before')")
    parser.add_argument("--quick", action="store_true",
                        help=f"planar_2dof, tasks {', '.join(QUICK_TASKS)}, the default and one random start")
    parser.add_argument("--json", type=Path, default=OUT / "robustness.json")
    parser.add_argument("--report", type=Path, default=None, help="only print the tables of a JSON this script wrote")
    args = parser.parse_args(argv)
    if args.report is not None:
        print(markdown(json.loads(args.report.read_text())))
        return 0
    if args.quick:
        args.robots = args.robots or ["planar_2dof"]
        args.tasks = args.tasks or list(QUICK_TASKS)
        args.random_starts = 1 if args.random_starts is None else args.random_starts
    args.robots = args.robots or list(ROBOTS)
    args.tasks = args.tasks or list(DEFAULT_TASKS)
    args.random_starts = 2 if args.random_starts is None else args.random_starts
    args.wall_cap = 4.0 * args.timeout if args.wall_cap is None else args.wall_cap
    if args.random_starts < 0 or min(args.timeout, args.build_timeout, args.wall_cap) <= 0:
        parser.error("--random-starts must be >= 0, --timeout, --wall-cap and --build-timeout > 0")
    args.pinmpc = str(Path(args.pinmpc).absolute()) if args.pinmpc and os.sep in args.pinmpc else (
        args.pinmpc or _default_pinmpc())

    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PINMPC_BACKGROUND_BUILDS="0")
    if args.cache_dir is not None:
        env["PINMPC_CACHE_DIR"] = str(args.cache_dir.absolute())

    def log(msg: str) -> None:
        print(msg, flush=True)

    started = time.perf_counter()
    meta: dict[str, Any] = {
        "date": time.strftime("%Y-%m-%d %H:%M:%S"), "label": args.label, "loadavg_before": _load(),
        "cpu_count": os.cpu_count(), "python": sys.version.split()[0], "command": describe_command(args.pinmpc, env),
        "robots": args.robots, "tasks": args.tasks, "random_starts": args.random_starts, "seed": args.seed,
        "timeout_s": args.timeout, "clock": args.clock, "wall_cap_s": args.wall_cap if args.clock == "cpu" else None,
        "build_timeout_s": args.build_timeout, "quick": args.quick,
        "cache_dir": env.get("PINMPC_CACHE_DIR"), "PYTHONPATH": env.get("PYTHONPATH"), "tolerances": TOLERANCES,
        "check_substeps": CHECK_SUBSTEPS, "complete": False}
    report: dict[str, Any] = {"meta": meta, "robots": {}, "cases": [], "summary": {}}

    def save() -> None:
        meta["run_time_s"] = time.perf_counter() - started
        meta["loadavg_after"] = _load()
        report["summary"] = robot_table(report["cases"]) if report["cases"] else {}
        write_json(args.json, report)

    def record(row: dict[str, Any]) -> None:
        report["cases"].append(row)
        save()

    log(f"{meta['command'].get('version')} at {args.pinmpc}; load {meta['loadavg_before']}")
    for name in args.robots:
        log(f"{name} (load {_load()[0]})")
        try:
            report["robots"][name] = run_robot(name, args, env, log, record)
        except KeyboardInterrupt:
            raise
        except Exception as exc:  # noqa: BLE001 - a robot this Python cannot load: recorded, next robot
            report["robots"][name] = {"error": f"{type(exc).__name__}: {exc}"[:400]}
            log(f"  ERROR {report['robots'][name]['error']}")
    meta["complete"] = True
    save()
    md = markdown(report)
    md_path = args.json.with_suffix(".md")
    md_path.write_text(md)
    print()
    print(md)
    print(f"wrote {args.json} and {md_path} ({meta['run_time_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
