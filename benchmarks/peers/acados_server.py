"""The acados side of ``benchmarks/peers.py``: a JSON-lines server run by the acados venv's Python.

One request per line on stdin, one answer per line on the original stdout (everything
else that acados, make or gcc print goes to stderr, which the driver logs to a file).
Each request is ``{"cmd": NAME, ...}``; each answer ``{"ok": true, ...}`` or
``{"ok": false, "error": message}``. Commands:

``hello``          versions and paths (acados, casadi, whether the Cython wrapper builds).
``load_dynamics``  register ẋ = f(x, u) under ``name`` from ``graph``, an SX Function of
                   pinmpc's exported by :func:`sx_graph.export_function` and rebuilt here
                   operation by operation (:func:`sx_graph.rebuild_function`); answers its
                   instruction count. ``planar_2dof`` is registered from the start: the
                   arm's closed form (:mod:`arm_model`).
``accelerations``  q̈ of a registered model (``model``, default ``planar_2dof``) at given
                   (q, q̇, τ), τ in N m.
``build``          generate, compile and load one OCP solver (``name``, ``spec``: the problem
                   as numbers, ``solver``: 'SQP' or 'SQP_RTI', ``interface``: 'cython' or
                   'ctypes', ``options``: extra acados solver options).
``solve``          ``repeats`` cold solves of an OCP from the given initial guess (X, U):
                   per solve the wall time of ``solve()`` alone (s, perf_counter), acados'
                   own ``time_tot``, SQP iterations, status; the last solution.
``mpc_reset``      forget the iterate; the next ``mpc_step`` starts from the guess (X, U).
``mpc_step``       one sampling instant of the SQP_RTI controller at the measured state y:
                   the first call iterates to convergence (``rti_phase`` 0), the others run the
                   feedback phase (``rti_phase`` 2: x₀ ← y, the prepared QP solved, u₀); then
                   the preparation phase (``rti_phase`` 1: linearise at the iterate) for the
                   next instant. The iterate is not shifted (acados' plain RTI).

Problem spec (from the driver, read off pinmpc's problem): dynamics (a registered model's
name), nx, nu, x0, xf (nx), N, horizon T (s, or None for a free horizon), u_max (nu, N m),
x_lo, x_hi (nx: the state bounds on nodes 1..N, ±inf where none), objective
('least-squares' with Q (nx, nx) and R (nu, nu) on the scaled torques ũ = u / u_max about
(xf, u_ref), u_ref (nu) scaled too, or 'min-time'), terminal ('equality' or 'cost' with P),
substeps (RK4 steps per interval), time_bounds, tol, max_iter. Costs match pinmpc's:
acados scales stage costs by Δt and its least-squares cost is ½‖y − y_ref‖²_W, so
W = 2 blockdiag(Q, R) and W_e = 2 P give Σ Δt l + V_f exactly.
"""

from __future__ import annotations

import ctypes
import json
import os
import sys
import time
import traceback
from pathlib import Path

# The protocol keeps the real stdout; fd 1 then points at stderr so that acados' prints
# and make's output cannot corrupt the answers.
_PROTOCOL = os.fdopen(os.dup(1), "w", buffering=1)
os.dup2(2, 1)
sys.stdout = sys.stderr

import acados  # noqa: E402  (the comma-deps-acados package: libraries, headers, t_renderer)

# libacados has no RPATH to its sibling libraries: load them first by full path, so
# that the solvers' shared libraries find them already loaded (no LD_LIBRARY_PATH).
for _lib in ("libblasfeo.so", "libhpipm.so", "libqpOASES_e.so.3.1", "libacados.so"):
    ctypes.CDLL(os.path.join(acados.LIB_DIR, _lib), mode=ctypes.RTLD_GLOBAL)

import casadi as ca  # noqa: E402
import numpy as np  # noqa: E402
from acados.acados_template import AcadosModel, AcadosOcp, AcadosOcpSolver  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import arm_model  # noqa: E402
import sx_graph  # noqa: E402


def acados_root(workdir: Path) -> Path:
    """An ACADOS_SOURCE_DIR laid out as acados_template expects, made of links into the package.

    The templates need ``include/``, ``lib/``, ``bin/t_renderer`` and, for the Cython
    wrapper, ``include/../interfaces/acados_template/acados_template`` (the .pyx files):
    the package has the first three under ``install/`` and the templates beside it. A
    folder of links gives both (``include`` is a real folder so that ``include/..`` is
    this folder, not the package's ``install/``).
    """
    root = workdir / "acados_root"
    links = {Path("lib"): Path(acados.LIB_DIR), Path("bin"): Path(acados.BIN_DIR),
             Path("interfaces/acados_template/acados_template"): Path(acados.TEMPLATE_DIR)}
    links.update({Path("include") / p.name: p for p in Path(acados.INCLUDE_DIR).iterdir()})
    for rel, target in links.items():
        link = root / rel
        link.parent.mkdir(parents=True, exist_ok=True)
        if not (link.is_symlink() and link.resolve() == target.resolve()):
            if link.is_symlink():
                link.unlink()
            link.symlink_to(target)
    return root


def configure(workdir: Path) -> None:
    """Environment of acados_template: its root (ACADOS_SOURCE_DIR), t_renderer, and this
    venv's ``cython`` first on PATH (the generated Makefile calls ``cython``)."""
    root = acados_root(workdir)
    os.environ["ACADOS_SOURCE_DIR"] = str(root)
    os.environ["ACADOS_PYTHON_INTERFACE_PATH"] = str(root / "interfaces" / "acados_template" / "acados_template")
    os.environ["TERA_PATH"] = acados.TERA_PATH
    os.environ["PATH"] = os.pathsep.join([os.path.dirname(sys.executable), os.environ.get("PATH", "")])
    if str(workdir) not in sys.path:  # create_cython_solver imports c_generated_<name> from the cwd
        sys.path.insert(0, str(workdir))

SOLVERS: dict[str, "Solver"] = {}
PARAMETERS = arm_model.arm_parameters()


def _arm_dynamics() -> ca.Function:
    """The arm's ẋ = (q̇, q̈(q, q̇, τ)) in closed form, τ in N m."""
    x, u = ca.SX.sym("x", 4), ca.SX.sym("u", 2)
    a = arm_model.acceleration(PARAMETERS, x[:2], x[2:], u)
    return ca.Function("f", [x, u], [ca.vertcat(x[2:], a)], ["x", "u"], ["xdot"])


#: ẋ = f(x, u) (u in N m) by model name: the arm's closed form, and what ``load_dynamics`` adds.
DYNAMICS: dict[str, ca.Function] = {"planar_2dof": _arm_dynamics()}


class Solver:
    """One generated and loaded acados solver and what the MPC loop keeps between steps."""

    def __init__(self, name: str, spec: dict, solver, interface: str, nlp_solver: str, build_s: float):
        self.name, self.spec, self.solver, self.interface = name, spec, solver, interface
        self.nlp_solver, self.build_s = nlp_solver, build_s
        self.N = int(spec["N"])
        self.nx = int(spec["nx"]) + (spec["horizon"] is None)
        self.u_max = np.asarray(spec["u_max"], dtype=np.float64)
        self.started = False

    def set_guess(self, X: np.ndarray, U: np.ndarray) -> None:
        s = self.solver
        s.reset()
        for k in range(self.N):
            s.set(k, "x", X[k])
            s.set(k, "u", U[k])
        s.set(self.N, "x", X[self.N])

    def trajectory(self) -> tuple[np.ndarray, np.ndarray]:
        X = np.array([self.solver.get(k, "x") for k in range(self.N + 1)])
        U = np.array([self.solver.get(k, "u") for k in range(self.N)])
        return X, U


def _model(spec: dict) -> AcadosModel:
    """ẋ = f(x, u_max ũ) of the registered model ``spec['dynamics']`` on the scaled torques;
    with a free horizon the state also holds T and the time is τ = t / T ∈ [0, 1]:
    dx/dτ = T f(x, u), dT/dτ = 0."""
    dynamics = DYNAMICS[spec["dynamics"]]
    nx, nu = int(spec["nx"]), int(spec["nu"])
    if dynamics.size1_in(0) != nx or dynamics.size1_in(1) != nu:
        raise ValueError(f"model {spec['dynamics']} takes x ({dynamics.size1_in(0)}) and u "
                         f"({dynamics.size1_in(1)}), the spec has nx = {nx}, nu = {nu}")
    x, u = ca.SX.sym("x", nx), ca.SX.sym("u", nu)
    f = dynamics(x, ca.DM(spec["u_max"]) * u)
    model = AcadosModel()
    model.name = spec["name"]
    if spec["horizon"] is None:
        T = ca.SX.sym("T")
        x, f = ca.vertcat(x, T), ca.vertcat(T * f, 0)
    xdot = ca.SX.sym("xdot", x.shape[0])
    model.x, model.u, model.xdot = x, u, xdot
    model.f_expl_expr, model.f_impl_expr = f, xdot - f
    return model


def _ocp(spec: dict, nlp_solver: str, options: dict) -> AcadosOcp:
    nx, nu, N = int(spec["nx"]), int(spec["nu"]), int(spec["N"])
    free = spec["horizon"] is None
    ocp = AcadosOcp()
    ocp.model = model = _model(spec)
    nxa = nx + free
    ocp.dims.N = N
    x0, xf = np.asarray(spec["x0"], dtype=np.float64), np.asarray(spec["xf"], dtype=np.float64)
    x_lo, x_hi = (np.asarray(spec[k], dtype=np.float64) for k in ("x_lo", "x_hi"))
    c, cost = ocp.constraints, ocp.cost
    if spec["objective"] == "min-time":  # J = Σ_k Δτ T = T (acados scales stage costs by Δτ)
        cost.cost_type, cost.cost_type_e = "EXTERNAL", "EXTERNAL"
        model.cost_expr_ext_cost = model.x[nx]
        model.cost_expr_ext_cost_e = ca.SX(0)
    else:  # ½‖(x, ũ) − (x_ref, ũ_ref)‖²_W with W = 2 blockdiag(Q, R): Δt (δxᵀQδx + δũᵀRδũ)
        Q, R = np.asarray(spec["Q"], dtype=np.float64), np.asarray(spec["R"], dtype=np.float64)
        cost.cost_type, cost.cost_type_e = "LINEAR_LS", "LINEAR_LS"
        cost.W = 2.0 * np.block([[Q, np.zeros((nx, nu))], [np.zeros((nu, nx)), R]])
        cost.Vx = np.vstack([np.eye(nx), np.zeros((nu, nx))])
        cost.Vu = np.vstack([np.zeros((nx, nu)), np.eye(nu)])
        cost.yref = np.concatenate([xf, np.asarray(spec["u_ref"], dtype=np.float64)])
        P = np.asarray(spec["P"], dtype=np.float64) if spec["terminal"] == "cost" else np.zeros((nx, nx))
        cost.W_e, cost.Vx_e, cost.yref_e = 2.0 * P, np.eye(nx), xf
    # x₀ fixed (the first nx states; T is free there); |ũ| ≤ 1; the finite state bounds
    # (positions, velocities) on 1..N (and T bounds).
    c.idxbx_0 = np.arange(nx)
    c.lbx_0 = c.ubx_0 = x0
    c.idxbxe_0 = np.arange(nx)
    c.idxbu, c.lbu, c.ubu = np.arange(nu), -np.ones(nu), np.ones(nu)
    idx = [i for i in range(nx) if np.isfinite(x_lo[i]) or np.isfinite(x_hi[i])]
    big = 1e9  # a one-sided bound's other side (acados takes no infinite bounds)
    lo, hi = list(np.maximum(x_lo[idx], -big)), list(np.minimum(x_hi[idx], big))
    if free:
        idx, lo, hi = idx + [nx], lo + [spec["time_bounds"][0]], hi + [spec["time_bounds"][1]]
    c.idxbx, c.lbx, c.ubx = np.array(idx), np.array(lo), np.array(hi)
    if spec["terminal"] == "equality":  # x_N = x_f (and T within its bounds)
        c.idxbx_e = np.arange(nxa)
        c.lbx_e = np.concatenate([xf, [spec["time_bounds"][0]] if free else []])
        c.ubx_e = np.concatenate([xf, [spec["time_bounds"][1]] if free else []])
    else:
        c.idxbx_e, c.lbx_e, c.ubx_e = np.array(idx), np.array(lo), np.array(hi)
    o = ocp.solver_options
    o.tf = 1.0 if free else float(spec["horizon"])
    o.integrator_type = "ERK"  # explicit Runge-Kutta: 4 stages = classic RK4, as pinmpc's
    o.sim_method_num_stages = 4
    o.sim_method_num_steps = int(spec["substeps"])
    o.nlp_solver_type = nlp_solver
    o.qp_solver = "PARTIAL_CONDENSING_HPIPM"
    o.hessian_approx = "GAUSS_NEWTON"
    o.nlp_solver_max_iter = int(spec.get("max_iter", 200))
    o.tol = float(spec.get("tol", 1e-8))
    o.print_level = 0
    o.ext_fun_compile_flags = "-O2 -march=native"  # what pinmpc compiles its functions with
    for key, value in options.items():
        setattr(o, key, value)
    return ocp


def cmd_hello(req: dict) -> dict:
    try:
        import Cython  # noqa: F401

        cython = Cython.__version__
    except ImportError:
        cython = None
    return {"casadi": ca.__version__, "acados_dir": acados.DIR, "python": sys.version.split()[0],
            "cython": cython, "numpy": np.__version__}


def cmd_load_dynamics(req: dict) -> dict:
    f = sx_graph.rebuild_function(req["graph"], "f")
    if f.n_in() != 2 or f.n_out() != 1 or f.size1_out(0) != f.size1_in(0):
        raise ValueError(f"dynamics {req['name']}: expected (x, u) -> xdot, got {f}")
    DYNAMICS[req["name"]] = f
    return {"instructions": int(f.n_instructions()), "exported_by_casadi": req["graph"].get("casadi")}


def cmd_accelerations(req: dict) -> dict:
    name = req.get("model", "planar_2dof")
    q, v, tau = (np.asarray(req[k], dtype=np.float64) for k in ("q", "v", "tau"))
    if name == "planar_2dof":  # arm_model's own function, as the arm has always been checked
        f = arm_model.acceleration_function(PARAMETERS)
        a = np.array(f.map(q.shape[0])(q.T, v.T, tau.T)).T
        return {"a": a.tolist(), "parameters": PARAMETERS.__dict__}
    f, n = DYNAMICS[name], q.shape[1]
    xdot = np.array(f.map(q.shape[0])(np.vstack([q.T, v.T]), tau.T)).T
    return {"a": xdot[:, n:].tolist()}


def cmd_build(req: dict) -> dict:
    name, spec = req["name"], dict(req["spec"])
    spec["name"] = name
    nlp_solver, interface = req.get("solver", "SQP"), req.get("interface", "cython")
    options = req.get("options", {})
    workdir = Path(req["workdir"]).resolve()
    workdir.mkdir(parents=True, exist_ok=True)
    configure(workdir)
    os.chdir(workdir)  # create_cython_solver imports the generated module relative to the cwd
    start = time.perf_counter()
    ocp = _ocp(spec, nlp_solver, options)
    ocp.code_export_directory = f"c_generated_{name}"
    json_file = f"acados_ocp_{name}.json"
    if interface == "cython":
        AcadosOcpSolver.generate(ocp, json_file=json_file)
        AcadosOcpSolver.build(ocp.code_export_directory, with_cython=True, verbose=False)
        solver = AcadosOcpSolver.create_cython_solver(json_file)
    else:
        solver = AcadosOcpSolver(ocp, json_file=json_file, verbose=False)
    SOLVERS[name] = Solver(name, spec, solver, interface, nlp_solver, time.perf_counter() - start)
    return {"build_s": SOLVERS[name].build_s}


def cmd_solve(req: dict) -> dict:
    s = SOLVERS[req["name"]]
    X, U = np.asarray(req["X"], dtype=np.float64), np.asarray(req["U"], dtype=np.float64)
    times, acados_times, iterations, statuses = [], [], [], []
    for _ in range(int(req.get("repeats", 1))):
        s.set_guess(X, U)
        t0 = time.perf_counter()
        status = s.solver.solve()
        times.append(time.perf_counter() - t0)
        acados_times.append(float(np.ravel(s.solver.get_stats("time_tot"))[0]))
        iterations.append(int(np.ravel(s.solver.get_stats("sqp_iter"))[0]))
        statuses.append(int(status))
    Xs, Us = s.trajectory()
    qp_iter = np.ravel(s.solver.get_stats("qp_iter")) if s.nlp_solver == "SQP" else np.zeros(0)
    return {"times_s": times, "acados_time_tot_s": acados_times, "iterations": iterations, "status": statuses,
            "X": Xs.tolist(), "U": Us.tolist(), "acados_cost": float(s.solver.get_cost()),
            "qp_iterations": qp_iter[1:].astype(int).tolist()}  # per SQP iteration of the last solve


def cmd_mpc_reset(req: dict) -> dict:
    s = SOLVERS[req["name"]]
    s.set_guess(np.asarray(req["X"], dtype=np.float64), np.asarray(req["U"], dtype=np.float64))
    s.started = False
    s.init_max_iter, s.init_tol = int(req.get("init_max_iter", 100)), float(req.get("init_tol", 1e-9))
    return {}


def _first_step(s: Solver, y: np.ndarray) -> tuple[int, int]:
    """RTI iterations (rti_phase 0) from the guess until the iterate moves ≤ init_tol."""
    solver = s.solver
    solver.options_set("rti_phase", 0)
    w_old = np.concatenate([a.ravel() for a in s.trajectory()])
    status = 0
    for it in range(1, s.init_max_iter + 1):
        status = solver.solve()
        w = np.concatenate([a.ravel() for a in s.trajectory()])
        if np.max(np.abs(w - w_old)) <= s.init_tol:
            return it, int(status)
        w_old = w
    return s.init_max_iter, int(status)


def cmd_mpc_step(req: dict) -> dict:
    """One sampling instant: feedback (u₀ from y), then the next instant's preparation (RTI).

    SQP_RTI: the first instant iterates to convergence, later ones run rti_phase 2 (feedback)
    then rti_phase 1 (preparation). SQP: the whole NLP is solved in the feedback, warm-started
    from the previous solution; it has no preparation."""
    s = SOLVERS[req["name"]]
    solver = s.solver
    y = np.asarray(req["y"], dtype=np.float64)
    rti = s.nlp_solver == "SQP_RTI"
    iterations = 1
    t0 = time.perf_counter()
    solver.set(0, "lbx", y)
    solver.set(0, "ubx", y)
    if not rti:
        status = solver.solve()
    elif not s.started:
        iterations, status = _first_step(s, y)
    else:
        solver.options_set("rti_phase", 2)
        status = solver.solve()
    u = solver.get(0, "u")
    t1 = time.perf_counter()
    s.started = True
    feedback_tot = float(np.ravel(solver.get_stats("time_tot"))[0])
    if rti:
        qp_iter = int(np.ravel(solver.get_stats("qp_iter"))[-1])
    else:
        iterations = int(np.ravel(solver.get_stats("sqp_iter"))[0])
        qp_iter = -1
    preparation_tot = 0.0
    t2 = t1
    if rti:
        solver.options_set("rti_phase", 1)
        solver.solve()
        t2 = time.perf_counter()
        preparation_tot = float(np.ravel(solver.get_stats("time_tot"))[0])
    return {"u": (s.u_max * u).tolist(), "feedback_s": t1 - t0, "preparation_s": t2 - t1, "status": int(status),
            "iterations": iterations, "qp_iter": qp_iter, "acados_feedback_tot_s": feedback_tot,
            "acados_preparation_tot_s": preparation_tot}


COMMANDS = {"hello": cmd_hello, "load_dynamics": cmd_load_dynamics, "accelerations": cmd_accelerations,
            "build": cmd_build, "solve": cmd_solve,
            "mpc_reset": cmd_mpc_reset, "mpc_step": cmd_mpc_step}


def main() -> int:
    for line in sys.stdin:
        if not line.strip():
            continue
        try:
            req = json.loads(line)
            if req.get("cmd") == "quit":
                break
            answer = {"ok": True, **COMMANDS[req["cmd"]](req)}
        except Exception as exc:  # the driver reports it and stops that case
            traceback.print_exc()
            answer = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
        _PROTOCOL.write(json.dumps(answer) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
