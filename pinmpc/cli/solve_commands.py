"""``pinmpc solve PROBLEM``: one optimal-control solve from the catalogue."""

from __future__ import annotations

import argparse
import sys

from mpc.catalogue import problem_entry
from mpc.objectives import OBJECTIVES
from mpc.policy import HESSIANS
from mpc.problem import GUESSES
from mpc.solvers import MAX_VARIABLES, SOLVERS

from .common import (
    EXIT_OK,
    add_command,
    add_outputs,
    add_problem,
    check_outputs,
    failure,
    positive_float,
    positive_int,
    wrote,
)

#: Replay terminal error ‖x(T) − x_f‖ on the fine plant above which ``solve`` warns: a plan
#: that satisfies its own discrete dynamics but not the robot's is not a solution.
REPLAY_WARN = 1e-3


def cmd_solve(args: argparse.Namespace) -> int:
    from mpc.plotting import plot_plan
    from mpc.solvers import solve

    check_outputs(args)
    entry = problem_entry(args.problem)
    robot_name, setup = entry.setup(args.robot)
    system = setup.load(robot_name)
    overrides = {"substeps": args.substeps}
    for key in ("integrator", "steps", "horizon"):
        if getattr(args, key) is not None:
            overrides[key] = getattr(args, key)
    problem = setup.ocp(system, args.objective, **overrides)
    plan = solve(problem, args.solver, initial_guess=args.guess, compile=not args.no_compile, hessian=args.hessian,
                 max_variables=args.max_variables)
    print(plan.summary())
    replay = plan.replay_terminal_error
    if plan.success and replay is not None and replay > REPLAY_WARN:
        print(f"note: the controls replayed on the plant end {replay:.2g} from x_f (> {REPLAY_WARN:g}): the "
              f"transcription is too coarse; use --integrator rk4 and more --steps or --substeps{setup.replay_hint}",
              file=sys.stderr)
    if args.json:
        wrote(plan.save_json(args.json))
    if args.plot:
        wrote(plot_plan(plan, args.plot, xf=problem.xf, u_max=problem.u_max, v_max=problem.v_max))
    if args.html:
        from toolkit.visualization import animate

        robot, q = setup.frames(system, plan.x)
        verdict = "solved" if plan.success else f"FAILED ({plan.status})"
        wrote(animate(robot, plan.t, q, args.html, title=f"{args.problem} on {robot_name}, {plan.objective}: {verdict}"))
    if not plan.success:
        return failure(f"solver failed: {plan.status}")
    return EXIT_OK


def register(sub: argparse._SubParsersAction) -> None:
    p = add_command(sub, "solve", help="solve an optimal-control problem")
    add_problem(p)
    p.add_argument("--objective", choices=list(OBJECTIVES), default="tracking")
    p.add_argument("--integrator", choices=["euler", "rk4"], default=None,
                   help="default: the problem's choice for the objective")
    p.add_argument("--steps", type=positive_int, default=None, help="shooting intervals N")
    p.add_argument("--substeps", type=positive_int, default=1, help="integrator steps per interval")
    p.add_argument("--horizon", type=positive_float, default=None, help="T in s (fixed-horizon objectives)")
    p.add_argument("--solver", choices=SOLVERS, default="auto")
    p.add_argument("--guess", choices=GUESSES, default="interpolation")
    p.add_argument("--hessian", choices=HESSIANS, default="auto",
                   help="exact, or gauss-newton (cost Hessian only; the dynamics compiled once with their "
                        "Jacobian); auto: gauss-newton for large dynamics such as pgk6's")
    p.add_argument("--no-compile", action="store_true", help="do not compile the NLP (or the dynamics) to C")
    p.add_argument("--max-variables", type=positive_int, default=MAX_VARIABLES, metavar="N",
                   help=f"refuse larger NLPs (default {MAX_VARIABLES}: beyond it builds take minutes and GBs)")
    add_outputs(p, "the plan")
    p.set_defaults(func=cmd_solve)
