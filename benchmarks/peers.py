"""pinmpc side by side with acados on seed 001's 2-DoF arm and on panda, measured in the same run.

acados is not a dependency of pinmpc: it lives in its own venv
(``benchmarks/peers/.venv-acados``, made by ``benchmarks/peers/setup_acados.sh``) with its
own casadi, and runs in a subprocess (``benchmarks/peers/acados_server.py``) that this
script drives over JSON lines on stdin/stdout. Its dynamics: the arm's closed form
(``benchmarks/peers/arm_model.py``, read off the URDF); panda's are pinmpc's own
``problem.model.f`` (Pinocchio's ABA on casadi 3.8 SX), exported as its SX instruction
list and rebuilt operation by operation in the acados venv's casadi 3.6.7
(``benchmarks/peers/sx_graph.py``; 3.6.7 refuses 3.8's ``Function.serialize`` and
``save``). Each is checked against pinmpc's ABA on 50 random states (q, q̇, τ) within the
problem's bounds before its cases run: the largest relative difference
‖q̈_acados − q̈_ABA‖∞ / ‖q̈_ABA‖∞ is printed and must be below 1e-9, else the benchmark stops.

Cases (the problems are pinmpc's; the acados side receives their numbers: start, target,
horizon, N, bounds, cost matrices read off the objective's least-squares residual,
terminal condition, the same initial guess, and solves the same NLP: RK4 per interval
(acados: ERK with 4 stages), torques scaled by their bound, stage costs Δt l):

``tracking``  the catalogue's rest-to-rest tracking OCP (``pinmpc solve rest-to-rest
              --integrator rk4 --steps 100``: ∫‖q − q_f‖² dt, T = 3 s, N = 100, x_N = x_f,
              |u| ≤ 1000 N m, |q̇| ≤ 3π/2), from the interpolation guess, cold every solve.
              pinmpc: its default (``auto`` = FATROP) and IPOPT (``sqp`` is left out: from
              this guess it stops on a tiny search direction far from the optimum); acados:
              SQP with the Gauss-Newton Hessian and HPIPM (its Cython wrapper; its exact
              Hessian, regularised any way it offers, fails in the QP here). Per row: solve
              time (median, p99, max), iterations, objective J and its difference to pinmpc's
              default, the largest violation of pinmpc's own constraints (pinmpc's RK4 of
              ABA) by the row's solution, ‖x_N − x_f‖ and the controls replayed on the plant;
              for acados also pinmpc's default solver warm-started from acados' solution
              (is it a local optimum of pinmpc's NLP too?).
``min_time``  the catalogue's minimum-time OCP (RK4, N = 100, free T, x_N = x_f): pinmpc's
              time scaling t = τT with T a decision variable (IPOPT), or FATROP with T a
              state on every node (T_{k+1} = T_k, ``pinmpc-fatrop``);
              acados: T as a fifth state with dT/dτ = 0 and dx/dτ = T f(x, u), cost Σ Δτ T.
``mpc``       the default set-point MPC (``mpc.presets.problems.seed_mpc_problem``: N = 10, Δt 0.1 s,
              LQR with Bryson-scaled R, Riccati terminal cost), 10 s closed loop from
              x0 = (−5, −4, 0, 0) to (π/2, 0, 0, 0). The plant is pinmpc's (``toolkit.plant.Plant``,
              fine RK4 of ABA, 20 steps per period) simulated here for both: acados gets the
              measured state and returns u₀. pinmpc: ``RTIController`` (its QP forms) and
              ``NMPC`` (FATROP, full NLP every step, for reference); acados: SQP_RTI
              (Gauss-Newton, HPIPM on the stage-wise QP) through its Cython and its ctypes
              wrappers, SQP_RTI on the fully condensed QP (``-dense``), and SQP (full NLP
              every step, warm-started from the previous solution). acados' RTI keeps its
              iterate between steps unshifted (its plain use); pinmpc's shifts it. Per-step
              times are taken inside each process with perf_counter (pinmpc:
              ``RTIStepRecord``; acados: around its calls, feedback = x₀ ← y, the rti_phase 2
              solve and u₀; preparation = the rti_phase 1 solve); step 0, the initial solve to
              convergence, is left out of the statistics. Closed-loop cost Σ Δt l(x_k, u_k) on
              the true states and ‖x_K − x_f‖, computed here alike.
``panda_mpc`` the project's real-time target: ``mpc.presets.problems.joint_space_mpc_problem`` on
              panda (7 DoF, fingers locked; ``pinmpc mpc rest-to-rest --robot panda``: N = 20,
              Δt 0.05 s, RK4 substeps from its stiffness (2 per interval), Q = I, Bryson-scaled R on u − g(q_f),
              Riccati terminal cost; URDF torque, velocity and joint-position bounds), 5 s
              closed loop from its x0 to its x_f on the same plant. pinmpc: ``RTIController``
              condensed, sparse and (when available) riccati, and ``NMPC`` with its default
              solver for reference (``auto``: IPOPT with the Gauss-Newton Hessian around
              compiled dynamics; FATROP's exact Hessian of panda's ABA runs on CasADi's
              virtual machine, seconds per step); acados: SQP_RTI (Gauss-Newton, HPIPM on the
              stage-wise QP, Cython), SQP_RTI on the fully condensed QP and SQP (full NLP, for
              reference). acados differentiates the rebuilt ABA expression by its own AD;
              pinmpc's RTI uses Pinocchio's RNEA derivatives.

Rounds alternate the rows (``--rounds``, each row timing ``--repeats`` solves, or one closed
loop, per round), so the load of the shared machine hits them alike; compare only figures of
one run. Ratios pinmpc / acados are given per figure (median, p99, max) against each acados
row. The garbage collector is paused during the timed calls. Without the acados venv the
script prints one line saying how to make it and reports pinmpc's figures alone.

Rows are data: ``OCP_ROWS``, ``MPC_ROWS`` and ``PANDA_MPC_ROWS`` map a row name to the
factory of the solver or controller, the ``ACADOS_*_ROWS`` to acados' options; a later
pinmpc solver is one more line there. ``MPC_CASES`` says which robot, problem, rows and
duration an MPC case has.

Run::

    bash benchmarks/peers/setup_acados.sh                        # once: the acados venv
    .venv/bin/python benchmarks/peers.py [--quick]   # from the repository root

Writes ``out/bench/peers.json`` (``--json``); the acados side's build output goes to
``out/bench/peers_acados.log``, its generated code to ``out/bench/peers_acados/``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before NumPy loads OpenBLAS

import argparse
import gc
import importlib.util
import json
import platform
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from mpc.control.closed_loop import ClosedLoopResult, run_closed_loop
from mpc.formulation.objectives import StageReference
from mpc.formulation.problem import OptimalControlProblem
from mpc.nlp.nmpc import NMPC
from mpc.nlp.solver import OCPSolver
from mpc.presets.catalogue import problem_entry
from mpc.presets.problems import joint_space_mpc_problem, seed_mpc_problem
from mpc.rti import RTIController
from mpc.rti.controller import QP_FORMS, RTIStepRecord
from mpc.transcription import guesses
from mpc.transcription.guesses import nlp_layout
from mpc.transcription.multiple_shooting import MultipleShooting
from toolkit import dynamics
from toolkit.plant import Plant
from toolkit.results import write_json
from toolkit.robot import Robot, load_robot

ROOT = Path(__file__).resolve().parent.parent
PEERS = ROOT / "benchmarks" / "peers"
ACADOS_PYTHON = PEERS / ".venv-acados" / "bin" / "python"
SERVER = PEERS / "acados_server.py"
OUT = ROOT / "out" / "bench"
SETUP_HINT = ("acados skipped: no acados venv python at {path} (create the venv with "
              "`bash benchmarks/peers/setup_acados.sh`); pinmpc's figures alone")
#: Largest relative difference of the closed-form q̈ (acados side) to pinmpc's ABA.
DYNAMICS_TOLERANCE = 1e-9
DYNAMICS_SAMPLES = 50
#: Models whose dynamics the acados side writes itself (arm_model.py); any other model's
#: f is exported to it (sx_graph.py).
CLOSED_FORM_MODELS = ("planar_2dof",)
MPC_DURATION = 10.0  # s
PANDA_MPC_DURATION = 5.0  # s
PLANT_SUBSTEPS = 20  # RK4 steps of the plant per sampling period
CASES = ("tracking", "min_time", "mpc", "panda_mpc")


def _module(name: str, path: Path) -> Any:
    """A module of benchmarks/peers/ by file (``benchmarks.peers`` is this script, not a package)."""
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


sx_graph = _module("peers_sx_graph", PEERS / "sx_graph.py")

# -- pinmpc's rows: one line per solver or controller ----------------------------------
OCP_ROWS: dict[str, Callable[[OptimalControlProblem], OCPSolver]] = {
    "pinmpc-auto": lambda pb: OCPSolver(pb),  # the default: FATROP for a fixed horizon, IPOPT for a free one
    "pinmpc-ipopt": lambda pb: OCPSolver(pb, "ipopt"),
    "pinmpc-fatrop": lambda pb: OCPSolver(pb, "fatrop"),  # a free horizon as a state on every node
}
MPC_ROWS: dict[str, Callable[[OptimalControlProblem], Any]] = {
    "pinmpc-rti": lambda pb: RTIController(pb),  # the default (qp='auto'): here the condensed QP, affine feedback
    "pinmpc-rti-sparse": lambda pb: RTIController(pb, qp="sparse"),
    **({"pinmpc-rti-riccati": lambda pb: RTIController(pb, qp="riccati")} if "riccati" in QP_FORMS else {}),
    "pinmpc-nmpc-fatrop": lambda pb: NMPC(pb, "fatrop"),  # the full NLP every step (reference)
}
PANDA_MPC_ROWS: dict[str, Callable[[OptimalControlProblem], Any]] = {
    "pinmpc-rti": lambda pb: RTIController(pb, qp="condensed"),  # the default here (qp='auto') is the riccati row
    "pinmpc-rti-sparse": lambda pb: RTIController(pb, qp="sparse"),
    **({"pinmpc-rti-riccati": lambda pb: RTIController(pb, qp="riccati")} if "riccati" in QP_FORMS else {}),
    "pinmpc-nmpc": lambda pb: NMPC(pb),  # the full NLP every step (reference): IPOPT, Gauss-Newton
}
#: acados' rows: nlp_solver_type, wrapper and solver options beyond the server's defaults
#: (Gauss-Newton, HPIPM on the partially condensed QP with condensing horizon N, i.e. the
#: stage-wise QP, ERK with 4 stages).
ACADOS_OCP_ROWS: dict[str, dict[str, Any]] = {"acados-sqp": dict(solver="SQP", interface="cython")}
ACADOS_MPC_ROWS: dict[str, dict[str, Any]] = {
    "acados-rti": dict(solver="SQP_RTI", interface="cython"),
    "acados-rti-ctypes": dict(solver="SQP_RTI", interface="ctypes"),
    "acados-rti-dense": dict(solver="SQP_RTI", interface="cython", options={"qp_solver": "FULL_CONDENSING_HPIPM"}),
    "acados-sqp": dict(solver="SQP", interface="cython"),  # the full NLP every step (reference)
}
ACADOS_PANDA_MPC_ROWS: dict[str, dict[str, Any]] = {
    "acados-rti": ACADOS_MPC_ROWS["acados-rti"],
    "acados-rti-dense": ACADOS_MPC_ROWS["acados-rti-dense"],
    "acados-sqp": ACADOS_MPC_ROWS["acados-sqp"],
}
REFERENCE = {"tracking": "pinmpc-auto", "min_time": "pinmpc-auto", "mpc": "pinmpc-nmpc-fatrop",
             "panda_mpc": "pinmpc-nmpc"}


class PeerError(RuntimeError):
    """The acados side refused a request or died."""


# -- the problems ----------------------------------------------------------------------
def arm() -> Robot:
    return load_robot("planar_2dof")


def tracking_problem(robot: Robot) -> OptimalControlProblem:
    """``pinmpc solve rest-to-rest --integrator rk4 --steps 100`` (the catalogue's tracking OCP)."""
    return problem_entry("rest-to-rest").setup("planar_2dof")[1].ocp(robot, "tracking", integrator="rk4", steps=100)


def min_time_problem(robot: Robot) -> OptimalControlProblem:
    """``pinmpc solve rest-to-rest --objective min-time --integrator rk4 --steps 100``."""
    return problem_entry("rest-to-rest").setup("planar_2dof")[1].ocp(robot, "min-time", integrator="rk4", steps=100)


def panda() -> Robot:
    return load_robot("panda")


def panda_mpc_problem(robot: Robot) -> OptimalControlProblem:
    """``pinmpc mpc rest-to-rest --robot panda``'s prediction problem (N = 20, Δt = 0.05 s)."""
    return joint_space_mpc_problem(robot)


def problem_spec(problem: OptimalControlProblem) -> dict[str, Any]:
    """The problem as numbers for the acados side (``acados_server.py``'s docstring lists the fields).

    Q, R are the Gauss-Newton matrices JᵀJ of the objective's residual r(x, ũ) (linear in
    (x, ũ), ũ = u / u_max), so l = δxᵀQδx + δũᵀRδũ with δ about (x_f, ũ_ref), ũ_ref = u_ref /
    u_max the problem's constant input reference (e.g. the torque holding x_f); objectives
    without one must be min-time. The state bounds x_lo, x_hi (nx, ±inf where none) hold on
    nodes 1..N as in pinmpc. State references along the horizon, varying input references,
    path constraints and cross terms are refused (not encoded). ``dynamics`` names the
    model on the acados side (``problem.model.name``: the arm's closed form, or the model
    :func:`load_dynamics` registered)."""
    pb = problem
    nx, nu = pb.nx, pb.nu
    if pb.x_ref is not None or pb.path_constraint is not None:
        raise ValueError("the acados side takes a set point (no state reference trajectory) and no path constraint")
    if pb.integrator != "rk4":
        raise ValueError(f"the acados side integrates with RK4 only, the problem has '{pb.integrator}'")
    U_ref = pb.reference().u
    if np.any(U_ref != U_ref[0]):
        raise ValueError("the acados side takes a constant input reference")
    u_ref = U_ref[0]
    x_lo, x_hi = pb.model.state_bounds()
    spec: dict[str, Any] = dict(dynamics=pb.model.name, nx=nx, nu=nu, x0=pb.x0, xf=pb.xf, N=pb.steps,
                                horizon=pb.horizon, u_max=pb.u_max, v_max=pb.v_max, x_lo=x_lo, x_hi=x_hi,
                                u_ref=u_ref / pb.u_max, terminal=pb.terminal, P=pb.terminal_matrix,
                                substeps=pb.substeps, time_bounds=list(pb.time_bounds), tol=1e-8, max_iter=500)
    if pb.objective.name == "min-time":
        spec["objective"] = "min-time"
    else:
        x, ut = ca.SX.sym("x", nx), ca.SX.sym("u", nu)
        ref = StageReference(ca.DM(pb.xf), ca.DM(u_ref), ca.DM.zeros(pb.objective.task_size))
        r = pb.objective.residual(x, ca.DM(pb.u_max) * ut, ref, pb.nq)
        rJ = ca.Function("rJ", [x, ut], [r, ca.jacobian(r, ca.vertcat(x, ut))])
        r0, J = (np.array(a) for a in rJ(pb.xf, u_ref / pb.u_max))
        if np.max(np.abs(r0)) > 1e-12:
            raise ValueError(f"the objective's residual is not zero at (x_f, u_ref) (max {np.max(np.abs(r0)):.3g}): "
                             "a reference the acados side does not encode")
        H = J.T @ J
        if np.any(H[:nx, nx:]):
            raise ValueError("the acados side takes no state-input cross terms in the cost")
        spec.update(objective="least-squares", Q=H[:nx, :nx], R=H[nx:, nx:])
    return json.loads(json.dumps(spec, default=lambda a: np.asarray(a).tolist()))


def initial_guess(problem: OptimalControlProblem) -> tuple[np.ndarray, np.ndarray]:
    """pinmpc's interpolation guess as acados' states (N+1, nx [+ T]) and scaled inputs (N, nu)."""
    X, U, T = nlp_layout(problem).unpack(guesses.initial_guess(problem, "interpolation"))
    if T is not None:
        X = np.hstack([X, np.full((X.shape[0], 1), T)])
    return X, U


# -- the acados side -------------------------------------------------------------------
class AcadosPeer:
    """The acados server in its venv: ``request(cmd, **fields) -> answer``."""

    def __init__(self, python: Path = ACADOS_PYTHON, log: Path = OUT / "peers_acados.log"):
        log.parent.mkdir(parents=True, exist_ok=True)
        self._log = open(log, "w")
        self.proc = subprocess.Popen([str(python), str(SERVER)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=self._log, text=True, env={**os.environ, "PYTHONPATH": ""})
        self.log = log

    def request(self, cmd: str, **fields: Any) -> dict[str, Any]:
        text = json.dumps({"cmd": cmd, **fields}, default=lambda a: np.asarray(a).tolist())
        try:
            self.proc.stdin.write(text + "\n")
            self.proc.stdin.flush()
            line = self.proc.stdout.readline()
        except BrokenPipeError:
            line = ""
        if not line:
            raise PeerError(f"the acados server died during '{cmd}' (see {self.log})")
        answer = json.loads(line)
        if not answer.pop("ok"):
            raise PeerError(f"acados '{cmd}' failed: {answer['error']} (see {self.log})")
        return answer

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.stdin.write(json.dumps({"cmd": "quit"}) + "\n")
                self.proc.stdin.close()
            except BrokenPipeError:
                pass
            self.proc.wait(timeout=30)
        self._log.close()


def dynamics_samples(problem: OptimalControlProblem, samples: int = DYNAMICS_SAMPLES,
                     seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random (q, q̇, τ) (samples, n) each within the problem's bounds: q in [q_min, q_max]
    (rad; [−2π, 2π] where unbounded), |q̇| ≤ v_max (3π/2 rad/s if none), |τ| ≤ u_max (N m)."""
    model, n = problem.model, problem.nq
    lo, hi = model.state_bounds()
    q_lo, q_hi = np.where(np.isfinite(lo[:n]), lo[:n], -2 * np.pi), np.where(np.isfinite(hi[:n]), hi[:n], 2 * np.pi)
    v_max = np.where(np.isfinite(hi[n:]), hi[n:], 1.5 * np.pi)
    rng = np.random.default_rng(seed)
    return (rng.uniform(q_lo, q_hi, (samples, n)), rng.uniform(-v_max, v_max, (samples, n)),
            rng.uniform(-model.u_max, model.u_max, (samples, problem.nu)))


def load_dynamics(peer: AcadosPeer, problem: OptimalControlProblem) -> dict[str, Any]:
    """Register the problem's dynamics on the acados side: the closed form there for
    :data:`CLOSED_FORM_MODELS`, else pinmpc's f exported as SX instructions."""
    name = problem.model.name
    if name in CLOSED_FORM_MODELS:
        return {"model": name, "source": "closed form (benchmarks/peers/arm_model.py)"}
    answer = peer.request("load_dynamics", name=name, graph=sx_graph.export_function(problem.model.f))
    return {"model": name, "source": "pinmpc's f, SX instructions rebuilt in the acados venv's casadi", **answer}


def check_dynamics(peer: AcadosPeer, problem: OptimalControlProblem, samples: int = DYNAMICS_SAMPLES,
                   seed: int = 0) -> dict[str, Any]:
    """q̈ of the acados side's model of ``problem`` against pinmpc's ABA (Pinocchio,
    numerically) at random (q, q̇, τ) of :func:`dynamics_samples`. Returns the largest
    relative difference ‖Δq̈‖∞ / ‖q̈‖∞ over the samples, and the same against pinmpc's
    symbolic ``problem.model.f`` (what pinmpc's solvers evaluate)."""
    robot, n = problem.model.robot, problem.nq
    q, v, tau = dynamics_samples(problem, samples, seed)
    aba = np.array([dynamics.forward_dynamics(robot, *s) for s in zip(q, v, tau)])
    f = np.array(problem.model.f.map(samples)(np.hstack([q, v]).T, tau.T)).T[:, n:]
    peer_a = np.array(peer.request("accelerations", model=problem.model.name, q=q, v=v, tau=tau)["a"])

    def rel(a: np.ndarray, b: np.ndarray) -> float:
        return float(np.max(np.max(np.abs(a - b), axis=1) / np.max(np.abs(b), axis=1)))

    return {"model": problem.model.name, "samples": samples, "max_rel_diff": rel(peer_a, aba),
            "max_rel_diff_to_model_f": rel(peer_a, f), "tolerance": DYNAMICS_TOLERANCE}


class AcadosOCP:
    """An acados OCP solver on the server, with pinmpc's problem for the guess and the checks."""

    def __init__(self, peer: AcadosPeer, name: str, problem: OptimalControlProblem, workdir: Path, *,
                 solver: str, interface: str, options: dict[str, Any] | None = None):
        self.peer, self.name, self.problem, self.rti = peer, name, problem, solver == "SQP_RTI"
        self.build_s = peer.request("build", name=name, spec=problem_spec(problem), solver=solver,
                                    interface=interface, options=options or {}, workdir=str(workdir))["build_s"]

    def solve(self, repeats: int) -> dict[str, Any]:
        X, U = initial_guess(self.problem)
        return self.peer.request("solve", name=self.name, X=X, U=U, repeats=repeats)


class AcadosController:
    """acados' MPC as a pinmpc controller (``make_step(y) -> u``, ``records``) for
    :func:`mpc.control.closed_loop.run_closed_loop`: the step runs on the server, its times are
    measured there."""

    def __init__(self, ocp: AcadosOCP):
        self.ocp, self.problem = ocp, ocp.problem
        self.dt = self.problem.dt
        self.build_time_s = ocp.build_s
        self.records: list[RTIStepRecord] = []
        self.t = 0.0

    def reset(self) -> None:
        X, U = initial_guess(self.problem)
        self.ocp.peer.request("mpc_reset", name=self.ocp.name, X=X, U=U)
        self.records, self.t = [], 0.0

    def make_step(self, y: np.ndarray) -> np.ndarray:
        a = self.ocp.peer.request("mpc_step", name=self.ocp.name, y=np.asarray(y))
        # iterations as pinmpc counts them: the QP's (RTI), the NLP's (a full solve).
        iterations = a["qp_iter"] if self.ocp.rti else a["iterations"]
        self.records.append(RTIStepRecord(self.t, a["status"] == 0, f"acados status {a['status']}", iterations,
                                          a["feedback_s"] + a["preparation_s"],
                                          preparation_time_s=a["preparation_s"], feedback_time_s=a["feedback_s"],
                                          sqp_iterations=a["iterations"]))
        self.t += self.dt
        return np.asarray(a["u"], dtype=np.float64)


# -- figures ---------------------------------------------------------------------------
def time_stats(seconds: Any, prefix: str = "") -> dict[str, float]:
    """Median, p99 and max of wall times, in ms."""
    t = np.asarray(seconds, dtype=np.float64) * 1e3
    return {f"{prefix}median_ms": float(np.median(t)), f"{prefix}p99_ms": float(np.percentile(t, 99)),
            f"{prefix}max_ms": float(np.max(t)), f"{prefix}samples": int(t.size)}


def solution_figures(problem: OptimalControlProblem, X: np.ndarray, U: np.ndarray, T: float | None) -> dict[str, Any]:
    """Objective, pinmpc's constraint violation and final errors of a solution (X (N+1, nx),
    scaled inputs U (N, nu), T), all evaluated by pinmpc's transcription and plant."""
    ms = _transcription(problem)
    w = nlp_layout(problem).pack(X[:, : problem.nx], U, T)
    p = ms.parameters(problem.x0, problem.xf)
    g = np.array(ms.defects_fn(w, p)).reshape(-1)
    viol = max(float(np.max(np.abs(g))), float(np.max(np.maximum(ms.lbw - w, 0.0))),
               float(np.max(np.maximum(w - ms.ubw, 0.0))))
    horizon = problem.horizon if T is None else T
    replay = problem.model.replay(problem.x0, U * problem.u_max, horizon / problem.steps, 50)
    return {"objective": float(ms.cost_fn(w, p)), "T": float(horizon), "constraint_violation": viol,
            "terminal_error": float(np.linalg.norm(X[-1, : problem.nx] - problem.xf)),
            "replay_terminal_error": float(np.linalg.norm(replay[-1] - problem.xf))}


_TRANSCRIPTIONS: dict[int, tuple[OptimalControlProblem, MultipleShooting]] = {}


def _transcription(problem: OptimalControlProblem) -> MultipleShooting:
    """pinmpc's transcription of a problem (its symbolic dynamics), built once per problem."""
    if id(problem) not in _TRANSCRIPTIONS:
        _TRANSCRIPTIONS[id(problem)] = (problem, MultipleShooting(problem))
    return _TRANSCRIPTIONS[id(problem)][1]


def pinmpc_ocp_round(solver: OCPSolver, repeats: int) -> dict[str, Any]:
    """``repeats`` cold solves (interpolation guess); the solver call's times (s) and the last plan."""
    times, plan = [], None
    for _ in range(repeats):
        gc.disable()
        try:
            plan = solver.solve()
        finally:
            gc.enable()
        times.append(plan.solve_time_s)
    return {"times_s": times, "plan": plan}


def ocp_case(case: str, problem: OptimalControlProblem, rounds: int, repeats: int, peer: AcadosPeer | None,
             workdir: Path) -> dict[str, Any]:
    """Every row of an OCP case, rounds alternating the rows; figures per row."""
    pinmpc: dict[str, dict[str, Any]] = {}  # rows that could not be built: their error
    built: dict[str, OCPSolver] = {}
    build_s: dict[str, float] = {}
    for name, make in OCP_ROWS.items():
        start = time.perf_counter()
        try:
            solver = make(problem)
        except Exception as exc:  # e.g. FATROP on a free horizon: that row does not exist here
            pinmpc[name] = {"error": f"{type(exc).__name__}: {exc}"}
            continue
        if any(s.solver_name == solver.solver_name and s.hessian == solver.hessian for s in built.values()):
            continue  # 'auto' resolved to a row already there
        built[name], build_s[name] = solver, time.perf_counter() - start
    acados = {}
    if peer is not None:
        for name, row in ACADOS_OCP_ROWS.items():
            try:
                acados[name] = AcadosOCP(peer, f"{case}_{name.replace('-', '_')}", problem, workdir, **row)
            except PeerError as exc:  # reported as the row's error, the other rows go on
                pinmpc[name] = {"error": str(exc)}
    times: dict[str, list[float]] = {n: [] for n in [*built, *acados]}
    last: dict[str, Any] = {}
    for _ in range(rounds):
        for name, solver in built.items():
            r = pinmpc_ocp_round(solver, repeats)
            times[name] += r["times_s"]
            last[name] = r["plan"]
        for name, solver in acados.items():
            r = solver.solve(repeats)
            times[name] += r["times_s"]
            last[name] = r
    rows: dict[str, dict[str, Any]] = dict(pinmpc)
    for name, solver in built.items():
        plan = last[name]
        X, U, T = nlp_layout(problem).unpack(plan.w)
        rows[name] = {**time_stats(times[name]), "iterations": plan.iterations, "success": plan.success,
                      "status": plan.status, "solver": solver.solver_name, "hessian": solver.hessian,
                      "build_s": build_s[name], **solution_figures(problem, X, U, T)}
    reference = built.get(REFERENCE[case])
    for name, solver in acados.items():
        r = last[name]
        X, U = np.array(r["X"]), np.array(r["U"])
        T = float(X[0, problem.nx]) if problem.free_time else None
        rows[name] = {**time_stats(times[name]), "acados_time_tot": time_stats(r["acados_time_tot_s"]),
                      "iterations": r["iterations"][-1], "qp_iterations": r["qp_iterations"],
                      "success": r["status"][-1] == 0,
                      "status": f"acados status {r['status'][-1]}", "acados_cost": r["acados_cost"],
                      "build_s": solver.build_s, **solution_figures(problem, X, U, T)}
        if reference is not None:  # is acados' solution a local optimum of pinmpc's NLP too?
            plan = reference.solve(warm_start=nlp_layout(problem).pack(X[:, : problem.nx], U, T))
            rows[name]["pinmpc_from_this_solution"] = {"objective": plan.cost, "status": plan.status,
                                                       "iterations": plan.iterations}
    return _with_comparisons(case, problem, rows)


def _with_comparisons(case: str, problem: OptimalControlProblem, rows: dict[str, dict]) -> dict[str, Any]:
    """The case's rows plus the objective differences to the reference row and the ratios
    pinmpc / acados of every time figure."""
    ref = REFERENCE[case]
    key = "cost" if case in MPC_CASES else "objective"
    ref_value = rows.get(ref, {}).get(key)
    for row in rows.values():
        if ref_value is not None and key in row:
            row[f"{key}_diff"] = row[key] - ref_value
            row[f"{key}_rel_diff"] = (row[key] - ref_value) / abs(ref_value)
    figures = ["median_ms", "p99_ms", "max_ms"] + (["feedback_median_ms", "preparation_median_ms"]
                                                   if case in MPC_CASES else [])
    ratios = {}
    for p_name, p_row in rows.items():
        if not p_name.startswith("pinmpc") or "error" in p_row:
            continue
        for a_name, a_row in rows.items():
            if a_name.startswith("acados") and "error" not in a_row:
                ratios[f"{p_name} / {a_name}"] = {f: p_row[f] / a_row[f] for f in figures
                                                  if f in p_row and a_row.get(f, 0) > 0}
    return {"case": case, "problem": problem.describe(), "reference": ref, "rows": rows, "ratios": ratios,
            "ratio_figures": figures}


def _kind(row: str) -> str:
    """'rti' for a real-time iteration row, 'nlp' for a full-NLP one (an OCP solver, NMPC, SQP)."""
    return "rti" if "-rti" in row else "nlp"


def mpc_figures(runs: list[ClosedLoopResult]) -> dict[str, Any]:
    """Per-step times over every run except each run's step 0 (the initial solve), the
    phases' medians, closed-loop cost and final error of the last run."""
    steps = np.concatenate([r.step_solve_time_s[1:] for r in runs])
    out = {**time_stats(steps), "first_step_ms": float(np.median([r.step_solve_time_s[0] for r in runs]) * 1e3),
           "cost": float(runs[-1].cost), "final_error": float(runs[-1].final_error),
           "failed_steps": int(sum(r.failed_steps for r in runs)),
           "iterations_median": float(np.median(np.concatenate([r.step_iterations[1:] for r in runs]))),
           "runs": len(runs)}
    if runs[0].feedback_time_s is not None:
        fb = np.concatenate([r.feedback_time_s[1:] for r in runs])
        prep = np.concatenate([r.preparation_time_s[1:] for r in runs])
        out.update(time_stats(fb, "feedback_"), **time_stats(prep, "preparation_"))
    return out


@dataclass(frozen=True)
class MPCCase:
    """An MPC case: its robot (plant and model), prediction problem, rows and closed-loop duration (s)."""

    robot: Callable[[], Robot]
    problem: Callable[[Robot], OptimalControlProblem]
    rows: dict[str, Callable[[OptimalControlProblem], Any]]
    acados_rows: dict[str, dict[str, Any]]
    duration: float


MPC_CASES: dict[str, MPCCase] = {
    "mpc": MPCCase(arm, seed_mpc_problem, MPC_ROWS, ACADOS_MPC_ROWS, MPC_DURATION),
    "panda_mpc": MPCCase(panda, panda_mpc_problem, PANDA_MPC_ROWS, ACADOS_PANDA_MPC_ROWS, PANDA_MPC_DURATION),
}


def mpc_case(case: str, robot: Robot, problem: OptimalControlProblem, rounds: int, peer: AcadosPeer | None,
             workdir: Path, duration: float | None = None) -> dict[str, Any]:
    """Every row of the MPC case ``case`` (:data:`MPC_CASES`) on ``problem``, one closed loop of
    ``duration`` s (default the case's) per row and round, rounds alternating the rows."""
    spec = MPC_CASES[case]
    duration = spec.duration if duration is None else duration
    controllers: dict[str, Any] = {}
    build_s: dict[str, float] = {}
    failed: dict[str, dict[str, str]] = {}
    for name, make in spec.rows.items():
        start = time.perf_counter()
        controllers[name] = make(problem)
        build_s[name] = time.perf_counter() - start
    if peer is not None:
        for name, row in spec.acados_rows.items():
            try:
                ocp = AcadosOCP(peer, f"{case}_{name.replace('-', '_')}", problem, workdir, **row)
            except PeerError as exc:
                failed[name] = {"error": str(exc)}
                continue
            controllers[name] = AcadosController(ocp)
            build_s[name] = ocp.build_s
    runs: dict[str, list[ClosedLoopResult]] = {n: [] for n in controllers}
    for _ in range(rounds):
        for name, ctrl in controllers.items():
            gc.collect()
            gc.disable()
            try:
                runs[name].append(run_closed_loop(ctrl, Plant(robot, problem.dt, substeps=PLANT_SUBSTEPS),
                                                  problem.x0, duration))
            finally:
                gc.enable()
    rows = {name: {**mpc_figures(r), "build_s": build_s[name]} for name, r in runs.items()}
    rows.update(failed)
    out = _with_comparisons(case, problem, rows)
    out["duration_s"], out["plant"] = duration, f"toolkit.plant.Plant, RK4 of ABA, {PLANT_SUBSTEPS} steps per period"
    return out


# -- report ----------------------------------------------------------------------------
def _fmt(v: Any) -> str:
    if isinstance(v, bool) or v is None:
        return str(v)
    if isinstance(v, (int, np.integer)):
        return str(v)
    if isinstance(v, float):
        return f"{v:.6g}" if abs(v) >= 1 else f"{v:.3g}"
    return str(v)


def table(result: dict[str, Any]) -> str:
    case = result["case"]
    if case in MPC_CASES:
        cols = ["median_ms", "p99_ms", "max_ms", "feedback_median_ms", "preparation_median_ms", "first_step_ms",
                "iterations_median", "cost", "cost_rel_diff", "final_error", "failed_steps"]
    else:
        cols = ["median_ms", "p99_ms", "max_ms", "iterations", "objective", "objective_diff", "T",
                "constraint_violation", "terminal_error", "replay_terminal_error", "success"]
    lines = [f"## {case} (reference {result['reference']})", "", "| row | " + " | ".join(cols) + " |",
             "|---" * (len(cols) + 1) + "|"]
    for name, row in result["rows"].items():
        if "error" in row:
            lines.append(f"| {name} | not run: {row['error']} |")
            continue
        lines.append(f"| {name} | " + " | ".join(_fmt(row.get(c, "")) for c in cols) + " |")
    # Printed: each pinmpc row against the acados rows of its kind (RTI with RTI, full NLP
    # with full NLP); the JSON has every pair.
    pairs = {pair: r for pair, r in result["ratios"].items()
             if _kind(pair.split(" / ")[0]) == _kind(pair.split(" / ")[1])}
    if pairs:
        figures = result["ratio_figures"]
        lines += ["", "| pinmpc / acados | " + " | ".join(figures) + " |", "|---" * (1 + len(figures)) + "|"]
        lines += [f"| {pair} | " + " | ".join(f"{r[f]:.2f}" if f in r else "" for f in figures) + " |"
                  for pair, r in pairs.items()]
    for name, row in result["rows"].items():
        check = row.get("pinmpc_from_this_solution")
        if check:
            lines += ["", f"{name}'s solution as {result['reference']}'s warm start: objective "
                      f"{check['objective']:.6g}, {check['status']} in {check['iterations']} iterations."]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="one round of two solves (smoke test)")
    parser.add_argument("--rounds", type=int, default=5, help="rounds alternating the rows (default 5)")
    parser.add_argument("--repeats", type=int, default=5, help="OCP solves per row and round (default 5)")
    parser.add_argument("--cases", nargs="+", choices=CASES, default=list(CASES),
                        help="cases to run, in this order (default: all; e.g. --cases panda_mpc)")
    parser.add_argument("--no-acados", action="store_true", help="pinmpc's figures alone")
    parser.add_argument("--acados-python", type=Path, default=ACADOS_PYTHON,
                        help="the acados venv's python (default benchmarks/peers/.venv-acados/bin/python)")
    parser.add_argument("--json", type=Path, default=OUT / "peers.json")
    args = parser.parse_args(argv)
    if args.rounds < 1 or args.repeats < 1:
        parser.error("--rounds and --repeats must be >= 1")
    rounds, repeats = (1, 2) if args.quick else (args.rounds, args.repeats)
    meta: dict[str, Any] = {"date": time.strftime("%Y-%m-%d %H:%M:%S"), "cpu_count": os.cpu_count(),
                            "loadavg_before": [round(x, 2) for x in os.getloadavg()], "python": sys.version.split()[0],
                            "platform": platform.platform(), "casadi": ca.__version__, "rounds": rounds,
                            "repeats": repeats, "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS")}
    peer = None
    if args.no_acados or not args.acados_python.exists():
        meta["acados"] = ("acados skipped: --no-acados" if args.no_acados
                          else SETUP_HINT.format(path=args.acados_python))
        print(meta["acados"])
    else:
        peer = AcadosPeer(args.acados_python)
        meta["acados"] = peer.request("hello")
    workdir = OUT / "peers_acados"
    results: dict[str, Any] = {}
    robots: dict[str, Robot] = {}
    ocp_problems = {"tracking": tracking_problem, "min_time": min_time_problem}
    meta["dynamics"] = {}
    try:
        for case in args.cases:
            make_robot = MPC_CASES[case].robot if case in MPC_CASES else arm
            robot = robots.setdefault(make_robot.__name__, make_robot())
            problem = MPC_CASES[case].problem(robot) if case in MPC_CASES else ocp_problems[case](robot)
            if peer is not None and problem.model.name not in meta["dynamics"]:
                check = {**load_dynamics(peer, problem), **check_dynamics(peer, problem)}
                meta["dynamics"][problem.model.name] = check
                print(f"{check['model']} dynamics on the acados side ({check['source']}) vs pinmpc's ABA on "
                      f"{check['samples']} random states: max relative difference {check['max_rel_diff']:.3g} "
                      f"(required < {DYNAMICS_TOLERANCE:g}; to pinmpc's f: {check['max_rel_diff_to_model_f']:.3g})")
                if not check["max_rel_diff"] < DYNAMICS_TOLERANCE:
                    print(f"the acados side's {check['model']} dynamics are not pinmpc's: stopping", file=sys.stderr)
                    return 1
            if case in MPC_CASES:
                results[case] = mpc_case(case, robot, problem, rounds, peer, workdir)
            else:
                results[case] = ocp_case(case, problem, rounds, repeats, peer, workdir)
            print(table(results[case]))
    finally:
        if peer is not None:
            peer.close()
    meta["loadavg_after"] = [round(x, 2) for x in os.getloadavg()]
    write_json(args.json, {"meta": meta, "results": results})
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
