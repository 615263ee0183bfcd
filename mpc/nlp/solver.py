"""NLP solvers for a transcribed problem: IPOPT (default), FATROP and SQP on proxsuite.

:class:`OCPSolver` builds the solver once (compiling its functions to C, cached on
disk) and solves many times, e.g. from a new start state in MPC, with warm starts. A solve
only solves: the :class:`~mpc.nlp.plan.Plan` it returns computes its analysis (replays on
the plant, feedback gains, discretisation check; :mod:`mpc.analysis`) when that is first
read (``benchmarks/plan_analysis.py`` measures both).

Default ('auto'): FATROP when the problem is stage-wise (fixed horizon), IPOPT when the
horizon is free or the problem has a path constraint. Both are interior-point methods
with the exact Hessian; FATROP factorises the KKT system with a Riccati recursion over
the stages instead of IPOPT's general sparse MUMPS, which suits the stage-wise structure
(``benchmarks/rest_to_rest.py`` compares them). A free horizon couples every stage through
T; ``solver='fatrop'`` takes it as a state T_k with T_{k+1} = T_k
(:class:`~mpc.transcription.layout.StagewiseTimeLayout`), which is stage-wise again. Both
solvers find local minima of the nonconvex minimum-time problems, not always the same
ones, and neither is uniformly faster there: 'auto' keeps IPOPT for free horizons. SQP on
proxqp is offered but is the least robust from cold starts on these nonconvex problems.

Hessian ('auto'): exact, unless the dynamics are large: then the Gauss-Newton Hessian,
with the dynamics compiled once as one C function with its Jacobian, and IPOPT
(:mod:`mpc.transcription.hessian` decides, for the RTI too).

Limits: every solve stops at ``max_iter`` iterations and after ``max_wall_time`` seconds
(defaults :data:`~mpc.nlp.limits.DEFAULT_MAX_ITER`, :data:`~mpc.nlp.limits.DEFAULT_MAX_WALL_TIME`;
both per solve too; :mod:`mpc.nlp.limits`): IPOPT and SQP stop at the deadline, FATROP at an
iteration budget of the time left (its solver built once per iteration limit). The plan's
:attr:`~mpc.nlp.plan.Plan.stop` says why the solver stopped (:mod:`mpc.nlp.diagnosis`).
"""
from __future__ import annotations

import logging
import time
from dataclasses import replace
from typing import Any

import casadi as ca
import numpy as np

from mpc.analysis.feedback import PlanContext
from mpc.codegen.build import compiled_nlpsol, compiler_available
from mpc.exceptions import ProblemError, SolverError
from mpc.formulation.model import check_state_magnitude
from mpc.formulation.problem import OptimalControlProblem
from mpc.formulation.references import HorizonReference
from mpc.nlp.diagnosis import classify_status, dual_infeasibility, fatrop_status, solver_stop
from mpc.nlp.limits import (
    DEFAULT_MAX_ITER,
    DEFAULT_MAX_WALL_TIME,
    TIME_LIMIT_STATUS,
    Deadline,
    FatropBudget,
    as_wall_time,
)
from mpc.nlp.plan import Plan, WarmStart
from mpc.transcription.guesses import GUESSES, nlp_layout
from mpc.transcription.hessian import (
    HESSIANS,
    LARGE_DYNAMICS_INSTRUCTIONS,
    choose_hessian,
    large_dynamics,
    nlp_dynamics,
    resolve_hessian,
)
from mpc.transcription.multiple_shooting import MultipleShooting
from toolkit import interrupts
from toolkit.validation import as_int, as_positive, as_vector

__all__ = ["DEFAULT_MAX_ITER", "DEFAULT_MAX_WALL_TIME", "HESSIANS", "LARGE_DYNAMICS_INSTRUCTIONS", "OCPSolver",
           "SOLVERS", "large_dynamics", "resolve_hessian", "solve", "solver_options"]

logger = logging.getLogger(__name__)

SOLVERS = ("auto", "ipopt", "fatrop", "sqp")
#: Largest NLP built without being asked: above it the build and the solver's
#: initialisation take minutes and gigabytes.
MAX_VARIABLES = 200_000
#: The solver's memory per decision variable (bytes), for the estimate in the refusal's message.
BYTES_PER_VARIABLE = 2.3e3

#: Default convergence tolerances of :class:`OCPSolver` by Hessian. The Gauss-Newton
#: iteration converges linearly (fast only where the residuals are small), so a tight
#: tolerance can cost it many times the iterations of a looser one; the plan is checked by
#: its feedback replay either way.
EXACT_TOL = 1e-8
GAUSS_NEWTON_TOL = 1e-6

#: Solver statuses that mean "interrupted by the user" (CasADi catches SIGINT in its solvers).
INTERRUPTED = ("User_Requested_Stop", "USER_REQUESTED_STOP")

def solver_options(solver: str, *, tol: float, max_iter: int, warm_start: bool, n_g: int,
                   equality: list[bool] | None = None) -> tuple[str, dict]:
    """CasADi plugin name and options for one of :data:`SOLVERS`; ``equality`` flags which of
    the n_g constraints are equalities (default: all)."""
    if solver == "ipopt":
        opts = {
            "print_time": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.tol": tol,
            "ipopt.max_iter": max_iter,
        }
        if warm_start:
            opts.update({
                "ipopt.warm_start_init_point": "yes",
                "ipopt.warm_start_bound_push": 1e-6,
                "ipopt.warm_start_mult_bound_push": 1e-6,
                "ipopt.mu_init": 1e-3,
            })
        return "ipopt", opts
    if solver == "fatrop":
        return "fatrop", {
            "print_time": False,
            "structure_detection": "auto",
            "equality": [True] * n_g if equality is None else list(equality),
            "fatrop.print_level": 0, "debug": False,
            "fatrop.tol": tol,
            "fatrop.max_iter": max_iter,
        }
    if solver == "sqp":
        return "sqpmethod", {
            "print_time": False,
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
            "qpsol": "proxqp",
            "qpsol_options": {"error_on_fail": False, "proxqp": {"eps_abs": 1e-9, "max_iter": 10000}},
            "hessian_approximation": "exact",
            "convexify_strategy": "regularize",
            "convexify_margin": 1e-6,
            "tol_pr": tol,
            "tol_du": tol,
            "max_iter": max_iter,
            "error_on_fail": False,
        }
    raise ProblemError(f"unknown solver '{solver}': choose one of {', '.join(SOLVERS)}")


class OCPSolver:
    """An :class:`~mpc.formulation.problem.OptimalControlProblem` transcribed by multiple shooting with a ready NLP solver.

    Args:
        problem: what to solve.
        solver: 'auto' (fatrop for a fixed horizon, else ipopt), 'ipopt', 'fatrop' (a free
            horizon as a state on every node) or
            'sqp' (sqpmethod with proxqp QPs).
        compile: run the NLP functions as compiled C (cached on disk); falls back to the
            CasADi virtual machine when no C compiler is found.
        warm_start: configure the solver for warm starts (MPC).
        tol, max_iter: convergence tolerance (default :data:`EXACT_TOL`, or :data:`GAUSS_NEWTON_TOL`
            with the Gauss-Newton Hessian) and iteration limit.
        max_wall_time: wall-time limit of each :meth:`solve` (s; None: none), the 'auto'
            fallback to IPOPT included, the build not. FATROP takes it as an iteration
            budget (see the module's notes).
        replay_substeps: RK4 steps per interval of the plans' replays on the plant and of
            their discretisation check's reference (their analysis, when asked).
        hessian: 'exact' (the Lagrangian's, through the dynamics), 'gauss-newton' (the
            cost's only, :meth:`~mpc.transcription.multiple_shooting.MultipleShooting.gauss_newton_hessian`:
            the dynamics are then compiled once as one function with its Jacobian and the
            NLP calls it, so the C code does not grow with N), or 'auto' (Gauss-Newton for
            exact-Hessian NLPs whose C is too large to compile optimised at once, measured:
            :func:`mpc.transcription.hessian.choose_hessian`; its reason is
            :attr:`hessian_choice` and the plans' ``extra['hessian_choice']``). Gauss-Newton runs on
            IPOPT or SQP, not FATROP (which computes its own exact Hessian).
        max_variables: refuse to build an NLP with more decision variables than this
            (:data:`MAX_VARIABLES`), with its size and memory estimate in the message.
        collision_check: with a collision constraint, check each plan's fine replay on
            the meshes (:meth:`~mpc.nlp.plan.Plan.record_clearance`; a plan in contact fails).
    """

    def __init__(
        self,
        problem: OptimalControlProblem,
        solver: str = "auto",
        *,
        compile: bool = True,
        warm_start: bool = False,
        tol: float | None = None,
        max_iter: int = DEFAULT_MAX_ITER,
        max_wall_time: float | None = DEFAULT_MAX_WALL_TIME,
        replay_substeps: int = 50,
        hessian: str = "auto",
        max_variables: int = MAX_VARIABLES,
        collision_check: bool = True,
    ):
        if not isinstance(problem, OptimalControlProblem):
            raise ProblemError(f"problem must be an mpc.formulation.problem.OptimalControlProblem, got {type(problem).__name__}")
        if solver not in SOLVERS:
            raise ProblemError(f"unknown solver '{solver}': choose one of {', '.join(SOLVERS)}")
        # A NaN tol reaches IPOPT unchecked and a float max_iter is truncated by the plugin.
        tol = None if tol is None else as_positive(tol, "tol", error=ProblemError)
        max_iter = as_int(max_iter, "max_iter", minimum=1, error=ProblemError)
        max_wall_time = as_wall_time(max_wall_time)
        replay_substeps = as_int(replay_substeps, "replay_substeps", minimum=1, error=ProblemError)
        max_variables = as_int(max_variables, "max_variables", minimum=1, error=ProblemError)
        n_w = nlp_layout(problem).n_w
        if n_w > max_variables:
            raise ProblemError(f"the NLP would have {n_w} decision variables (N = {problem.steps}, about "
                               f"{n_w * BYTES_PER_VARIABLE / 1e9:.1f} GB for the solver), above max_variables = "
                               f"{max_variables}: use fewer steps, or max_variables={n_w} "
                               f"(pinmpc: --max-variables {n_w}) to build it anyway")
        start = time.perf_counter()
        f = problem.model.f
        can_compile = compile and compiler_available()
        self.hessian_choice = choose_hessian(problem, hessian, solver=solver, compile=can_compile)
        self.hessian = hessian = self.hessian_choice.hessian
        if tol is None:  # Gauss-Newton converges linearly: 1e-8 can take it thousands of iterations
            tol = GAUSS_NEWTON_TOL if hessian == "gauss-newton" else EXACT_TOL
        self.auto = solver == "auto"
        if solver == "auto":  # path constraints are appended after the stages: not FATROP's layout
            fatrop_ok = not (problem.free_time or problem.path_constraint is not None or hessian == "gauss-newton"
                             or problem.terminal_rows > problem.nx)  # FATROP: at most nx rows on a node
            solver = "fatrop" if fatrop_ok else "ipopt"
        self._options = dict(compile=compile, warm_start=warm_start, tol=tol, max_iter=max_iter,
                             max_wall_time=max_wall_time, replay_substeps=replay_substeps, hessian=hessian,
                             max_variables=max_variables, collision_check=collision_check)
        self.max_iter, self.max_wall_time = max_iter, max_wall_time
        self.collision_check = bool(collision_check) and problem.collision is not None
        self._fallback: OCPSolver | None = None
        if solver == "fatrop" and problem.path_constraint is not None:
            raise ProblemError(f"fatrop needs a stage-wise problem: the {problem.path_constraint.name} are not laid "
                               "out stage by stage; use ipopt or sqp")
        self.problem = problem
        self.solver_name = solver
        self.replay_substeps = replay_substeps
        if compile and not can_compile:
            logger.warning("no C compiler found: the NLP runs on CasADi's virtual machine")
        self.dynamics, self.codegen, compile_nlp = nlp_dynamics(problem.model, hessian, can_compile)
        # FATROP takes a free horizon as a state (T_{k+1} = T_k): stage-wise again.
        self.transcription = ms = MultipleShooting(problem, dynamics=self.dynamics,
                                                   stagewise_time=solver == "fatrop" and problem.free_time)
        plugin, opts = solver_options(solver, tol=tol, max_iter=max_iter, warm_start=warm_start, n_g=ms.lbg.size,
                                      equality=(ms.lbg == ms.ubg).tolist())
        if hessian == "gauss-newton":
            opts["hess_lag"] = ms.gauss_newton_hessian()
        if not compile_nlp and solver == "ipopt" and problem.collision is not None:
            opts["jac_g"] = ms.constraint_jacobian()  # on the VM: the constraint's rows node by node
        self._deadline = None if solver == "fatrop" else Deadline(ms.nlp)  # FATROP calls no callback
        if self._deadline is not None:
            opts["iteration_callback"] = self._deadline
        self._plugin, self._solver_opts, self._nlp_source = plugin, opts, ms.nlp
        try:
            if compile_nlp:
                self._solver, self.codegen = compiled_nlpsol(f"ocp_{solver}", plugin, ms.nlp, opts)
                if self.codegen.get("compiled") and self.codegen.get("path"):
                    self._nlp_source = self.codegen["path"]
            else:
                self._solver = ca.nlpsol(f"ocp_{solver}", plugin, ms.nlp, opts)
        except RuntimeError as exc:
            raise SolverError(f"cannot create the {solver} solver: {exc}") from None
        self._variants: dict[int, ca.Function] = {max_iter: self._solver}
        self.fatrop_budget = FatropBudget() if solver == "fatrop" else None
        self.build_time_s = time.perf_counter() - start
        self.default_cost_scale: float | None = None
        # Plans are replayed on the model's own f with fine RK4 (compiled if the NLP's is).
        self._replay_model = replace(problem.model, f=self.dynamics)

    def cost_scale(self, w0: np.ndarray, p_unscaled: np.ndarray) -> float:
        """1 / J(initial guess): the objective IPOPT sees starts near 1."""
        J = float(self.transcription.cost_fn(w0, p_unscaled))
        return 1.0 / J if np.isfinite(J) and J > 1e-9 else 1.0

    def solve(
        self,
        x_init: np.ndarray | None = None,
        x_target: np.ndarray | None = None,
        *,
        initial_guess: str = "interpolation",
        warm_start: Plan | WarmStart | np.ndarray | None = None,
        cost_scale: float | None = None,
        reference: HorizonReference | None = None,
        disturbance: np.ndarray | None = None,
        parameters: np.ndarray | None = None,
        max_iter: int | None = None,
        max_wall_time: float | None = None,
        clock: Any = None,
    ) -> Plan:
        """Solve from ``x_init`` (default: the problem's x0) to ``x_target`` (default xf).

        ``warm_start`` is a previous Plan (primal and dual), a :class:`~mpc.nlp.plan.WarmStart`
        (e.g. a plan's vectors shifted by one interval) or a decision vector. The plan's
        analysis is not computed here: it is when first read.
        ``reference``: the references over the horizon (:class:`~mpc.formulation.references.HorizonReference`,
        default: the problem's for ``x_target``); ``disturbance``: the input disturbance d
        (nu,) of the prediction model f(x, u + d), N m; ``parameters``: the problem's whole
        parameter vector instead (references, disturbance and weights, e.g. a controller's
        :class:`~mpc.formulation.references.ReferenceSchedule`'s). None of them recompiles anything.
        ``max_iter``, ``max_wall_time`` (s): this solve's limits (default: the solver's); the
        time counts from this call, the 'auto' fallback to IPOPT included, on ``clock``: None is
        the wall clock (``time.perf_counter``); a closed loop's step budget passes
        ``time.process_time``, this process's CPU time, which other processes do not consume.
        """
        pb, ms = self.problem, self.transcription
        t_start = time.perf_counter()
        max_iter = self.max_iter if max_iter is None else as_int(max_iter, "max_iter", minimum=1, error=ProblemError)
        max_wall_time = self.max_wall_time if max_wall_time is None else as_wall_time(max_wall_time)
        now = time.perf_counter if clock is None else clock
        deadline = None if max_wall_time is None else now() + max_wall_time
        x_init = pb.x0 if x_init is None else check_state_magnitude(
            as_vector(x_init, pb.nx, "x_init", error=ProblemError), "x_init")
        if parameters is not None:
            parameters = as_vector(parameters, pb.reference_layout.size, "parameters", error=ProblemError)
            reference = pb.reference_layout.unpack(parameters)
        elif reference is None:
            reference = pb.reference(x_target)
        elif not isinstance(reference, HorizonReference):
            raise ProblemError(f"reference must be an mpc.formulation.references.HorizonReference, got {type(reference).__name__}")
        check_state_magnitude(reference.x, "the reference states")
        x_target = reference.x[-1]
        if initial_guess not in GUESSES:
            raise ProblemError(f"unknown initial guess '{initial_guess}': choose one of {', '.join(GUESSES)}")
        if cost_scale is not None:
            # A negative scale turns the minimisation into a maximisation, zero drops the cost:
            # both 'succeed' at a point that is not the optimum.
            cost_scale = as_positive(cost_scale, "cost_scale", error=ProblemError)
        n_w, n_g = nlp_layout(pb).n_w, ms.n_plan_g  # plans' layout (the NLP's may hold T on every node)
        args: dict[str, Any] = {"lbx": ms.lbw, "ubx": ms.ubw}
        warm = warm_start
        if isinstance(warm, Plan):
            warm = WarmStart(warm.w, warm.lam_w, warm.lam_g)
        if isinstance(warm, WarmStart):
            args["x0"] = ms.to_nlp(as_vector(warm.w, n_w, "warm_start.w", error=ProblemError))
            if warm.lam_w is not None:
                lam_w = as_vector(warm.lam_w, n_w, "warm_start.lam_w", error=ProblemError)
                args["lam_x0"] = ms.to_nlp(lam_w, multipliers=True)
                args["lam_g0"] = ms.constraint_multipliers_to_nlp(
                    as_vector(warm.lam_g, n_g, "warm_start.lam_g", error=ProblemError))
        elif warm is not None:
            args["x0"] = ms.to_nlp(as_vector(warm, n_w, "warm_start (decision vector)", error=ProblemError))
        else:
            args["x0"] = ms.to_nlp(ms.initial_guess(initial_guess, x_init, x_target))
        p1 = ms.parameters(x_init, reference=reference, disturbance=disturbance, problem_parameters=parameters)
        scale = cost_scale if cost_scale is not None else self.cost_scale(args["x0"], p1)
        args["p"] = p1.copy()
        args["p"][-1] = scale
        args["lbg"], args["ubg"] = ms.constraint_bounds(x_init, p1)

        budget_note = ""
        if deadline is not None and self._deadline is None:  # FATROP: the time left as iterations
            solver, budget_note = self._fatrop_budget(args, max_iter, deadline - now())
        else:
            solver = self._variant(max_iter)
            if self._deadline is not None:
                self._deadline.arm(deadline, now)
        t0 = time.perf_counter()
        try:
            with interrupts.deferred():  # CasADi's solvers catch Ctrl-C: it is raised after them
                sol = solver(**args)
        except RuntimeError as exc:
            raise SolverError(f"{self.solver_name} raised: {exc}") from None
        finally:
            timed_out = self._deadline is not None and self._deadline.stopped
            if self._deadline is not None:
                self._deadline.arm(None)
        solve_time = time.perf_counter() - t0
        stats = solver.stats()

        w_nlp = np.array(sol["x"]).reshape(-1)
        w = ms.from_nlp(w_nlp)
        X, Ut, T = ms.layout.unpack(w)
        U = Ut * pb.u_max
        T = float(T) if T is not None else float(pb.horizon)
        t = np.linspace(0.0, T, pb.steps + 1)
        cost = float(ms.cost_fn(w_nlp, p1))
        g = np.array(ms.defects_fn(w_nlp, p1)).reshape(-1)
        g_viol = float(np.max(np.maximum(np.maximum(args["lbg"] - g, g - args["ubg"]), 0.0))) if g.size else 0.0
        w_viol = max(float(np.max(np.maximum(ms.lbw - w_nlp, 0.0))), float(np.max(np.maximum(w_nlp - ms.ubw, 0.0))))
        success = bool(stats.get("success", False)) and bool(np.all(np.isfinite(w)))
        status = stats.get("return_status", stats.get("unified_return_status", "unknown"))
        if self.solver_name == "fatrop":  # its own flag says why; return_status is a bare code
            status = "Solve_Succeeded" if success else fatrop_status(stats.get("fatrop", {}).get("return_flag", status))
        status = str(status)
        if timed_out:  # the callback stopped it: the status is CasADi's 'User_Requested_Stop'
            status = TIME_LIMIT_STATUS
        elif status in INTERRUPTED:  # CasADi turned Ctrl-C into a status: it is the user's stop
            raise KeyboardInterrupt(f"{self.solver_name} interrupted")
        interrupts.check()  # ... or swallowed it
        iterations = int(stats.get("iter_count", -1))
        cause = classify_status(status, success)
        if budget_note and cause == "iteration limit":  # FATROP stopped at the budget of its time limit
            cause = "time limit"
        if self.fatrop_budget is not None:
            self.fatrop_budget.record(solve_time, iterations)
        stop = solver_stop(cause, problem=pb, solver=self.solver_name, status=status, iterations=iterations,
                           solve_time_s=solve_time, max_iter=max_iter, max_wall_time=max_wall_time, x_init=x_init,
                           x_target=np.asarray(x_target), constraint_violation=g_viol, bound_violation=w_viol,
                           dual_infeasibility=None if success else dual_infeasibility(solver, sol, args["p"]),
                           budget_note=budget_note)
        plan = Plan(
            objective=pb.objective.name,
            integrator=pb.integrator,
            steps=pb.steps,
            substeps=pb.substeps,
            solver=self.solver_name,
            success=bool(success),
            status=status,
            iterations=iterations,
            solve_time_s=solve_time,
            build_time_s=self.build_time_s,
            wall_time_s=self.build_time_s + (time.perf_counter() - t_start),
            cost=cost,
            T=T,
            t=t,
            x=X,
            u=U,
            constraint_violation=max(g_viol, w_viol),
            terminal_error=pb.terminal_error(X[-1], x_target),
            initial_guess="warm start" if warm_start is not None else initial_guess,
            robot=pb.model.name,
            stop=stop,
            extra={"codegen": self.codegen, "cost_scale": scale, "hessian": self.hessian,
                   "hessian_choice": self.hessian_choice.as_dict()},
            w=w,
            lam_w=ms.from_nlp(np.array(sol["lam_x"]), multipliers=True),
            lam_g=ms.constraint_multipliers_from_nlp(np.array(sol["lam_g"])),
            # What the plan's analysis needs, when asked (mpc.analysis.feedback).
            _context=PlanContext(pb, x_init.copy(), np.array(x_target), self._replay_model, self.replay_substeps,
                                 self.dynamics),
        )
        if not plan.success:
            logger.warning("%s did not converge: %s (%s)", self.solver_name, status, stop.cause)
            left = None if deadline is None else deadline - now()
            # 'auto' falls back to IPOPT (general sparse KKT) from the same start, in the time left;
            # not when the time is spent or the start or target cannot be met by any solver.
            if (self.auto and self.solver_name == "fatrop" and (left is None or left > 0)
                    and stop.cause not in ("time limit", "infeasible start", "infeasible target")):
                if self._fallback is None:
                    self._fallback = OCPSolver(pb, "ipopt", **self._options)
                    self._fallback.hessian_choice = self.hessian_choice  # 'auto''s, not the retry's fixed one
                retry = self._fallback.solve(x_init, initial_guess=initial_guess, warm_start=warm_start,
                                             cost_scale=cost_scale, reference=reference, disturbance=disturbance,
                                             parameters=parameters, max_iter=max_iter,
                                             max_wall_time=None if deadline is None else max(
                                                 deadline - now(), 1e-6), clock=clock)
                retry.extra["fallback_from"] = {"solver": "fatrop", "status": status, "cause": stop.cause,
                                                "iterations": plan.iterations, "solve_time_s": plan.solve_time_s}
                retry.solve_time_s += plan.solve_time_s
                return retry
        if self.collision_check:
            plan.record_clearance()
        return plan

    # -- limits ------------------------------------------------------------------------
    def _variant(self, max_iter: int) -> ca.Function:
        """The solver with iteration limit ``max_iter`` (built once per limit, from the
        compiled library when there is one)."""
        solver = self._variants.get(max_iter)
        if solver is None:
            opts = dict(self._solver_opts)
            key = {"ipopt": "ipopt.max_iter", "fatrop": "fatrop.max_iter"}.get(self._plugin, "max_iter")
            opts[key] = max_iter
            try:
                solver = ca.nlpsol(f"ocp_{self.solver_name}_{max_iter}", self._plugin, self._nlp_source, opts)
            except RuntimeError as exc:
                raise SolverError(f"cannot create the {self.solver_name} solver: {exc}") from None
            self._variants[max_iter] = solver
        return solver

    def _fatrop_budget(self, args: dict[str, Any], max_iter: int, time_left: float) -> tuple[ca.Function, str]:
        """(solver, note) for a FATROP solve that must end within ``time_left`` (s): its iteration
        limit the time left over its time per iteration, when that is fewer than ``max_iter``."""
        budget = self.fatrop_budget
        if budget.iteration_time_s is None:
            budget.estimate(self._solver, args["x0"], args["p"],
                            args.get("lam_g0", np.zeros(self.transcription.lbg.size)))
        n = budget.iterations(time_left, max_iter)
        return (self._variant(max_iter), "") if n is None else (self._variant(n), budget.note(n))


#: Re-solves of :func:`solve` with ``refine=True`` at most.
MAX_REFINEMENTS = 2


def solve(problem: OptimalControlProblem, solver: str = "auto", *, initial_guess: str = "interpolation",
          compile: bool = True, refine: bool = False, **options: Any) -> Plan:
    """Transcribe, build and solve ``problem`` (see :class:`OCPSolver`; ``options`` are its
    keywords: max_iter, max_wall_time, hessian, ...).

    ``refine``: ask the plan for its discretisation check
    (:func:`mpc.analysis.discretisation.discretisation_check`); when it finds the intervals
    too coarse, solve again with the substeps it found sufficient, warm-started from the plan
    (at most :data:`MAX_REFINEMENTS` times); the plan's ``extra['refined_from']`` lists the coarser solves.
    ``max_wall_time`` bounds the solves together (the refinements get the time left; none
    starts once it is spent); the builds are not counted.
    """
    ocp = OCPSolver(problem, solver, compile=compile, **options)
    # Progress for -v (the CLI's solve): a large NLP's solve can take minutes.
    logger.info("%s: solving %d variables, %d constraints", ocp.solver_name, np.size(ocp.transcription.lbw),
                np.size(ocp.transcription.lbg))
    limit = ocp.max_wall_time
    start = time.perf_counter()
    plan = ocp.solve(initial_guess=initial_guess)
    spent = time.perf_counter() - start
    history = []
    while refine and len(history) < MAX_REFINEMENTS:
        needed = plan.substeps_needed
        if needed is None or needed <= problem.substeps:
            break
        if limit is not None and spent >= limit:
            logger.info("intervals too coarse (%.2g), but the wall-time limit (%g s) is spent: not refined",
                        plan.discretisation_error, limit)
            plan.extra["refinement_skipped"] = f"the wall-time limit ({limit:g} s) was spent"
            break
        history.append({"substeps": problem.substeps, "status": plan.status, "iterations": plan.iterations,
                        "discretisation_error": plan.discretisation_error, "solve_time_s": plan.solve_time_s})
        logger.info("intervals too coarse (%.2g): solving again with %d substeps", plan.discretisation_error, needed)
        problem = problem.with_(substeps=needed)
        warm = plan.w if plan.w is not None and np.all(np.isfinite(plan.w)) else None
        finer = OCPSolver(problem, solver, compile=compile, **options)
        start = time.perf_counter()
        plan = finer.solve(initial_guess=initial_guess, warm_start=warm,
                           max_wall_time=None if limit is None else limit - spent)
        spent += time.perf_counter() - start
    if history:
        plan.extra["refined_from"] = history
    return plan
