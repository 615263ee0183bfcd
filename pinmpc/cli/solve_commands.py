"""``pinmpc solve PROBLEM``: one optimal-control solve from the catalogue."""

from __future__ import annotations

import argparse
import math
import sys

from mpc.formulation.objectives import OBJECTIVES
from mpc.nlp.limits import DEFAULT_MAX_WALL_TIME
from mpc.nlp.plan import ACCEPTABLE_ERROR, Plan
from mpc.nlp.solver import MAX_VARIABLES, SOLVERS
from mpc.presets.catalogue import problem_entry
from mpc.transcription.guesses import GUESSES
from mpc.transcription.hessian import HESSIANS
from toolkit.integrators import MAX_SUBSTEPS

from .common import (
    EXIT_OK,
    add_command,
    add_frame_target,
    add_motion,
    add_outputs,
    add_problem,
    add_scene,
    add_solver_limits,
    at_most,
    check_outputs,
    collision_overrides,
    failure,
    frame_target_overrides,
    load_system,
    motion_overrides,
    positive_float,
    positive_int,
    refuse,
    world_drawing,
    wrote,
)

__all__ = ["REPLAY_WARN", "cmd_solve", "register", "replay_notes"]

#: Replay terminal error ‖x(T) − x_f‖ on the fine plant above which ``solve`` warns: a plan
#: that satisfies its own discrete dynamics but not the robot's is not a solution (the
#: tolerance of an acceptable plan's replay).
REPLAY_WARN = ACCEPTABLE_ERROR


def _substeps_flags(plan: Plan) -> str:
    """The options that make a too coarse plan fine, from its discretisation check."""
    options = []
    if plan.substeps_needed is not None:
        options.append(f"--integrator {plan.integrator} --substeps {plan.substeps_needed}")
    if plan.rk4_substeps_needed is not None:
        options.append(f"--integrator rk4 --substeps {plan.rk4_substeps_needed}")
    return " or ".join(options) or "more --steps (the substeps needed exceed a thousand)"


def replay_notes(plan: Plan) -> list[str]:
    """Notes on a solved plan's replay on the plant, each naming its cause.

    The plan's check is its feedback replay (the plan's gains K on the fine plant); the
    discretisation check says whether the transcription is too coarse. The open-loop replay
    (the controls alone) diverges on an unstable plant however fine the transcription: it
    is reported, never blamed on the transcription.
    """
    notes = []
    d = plan.discretisation
    coarse = bool(plan.discretisation_too_coarse)
    if coarse:
        effect = "" if d["terminal_effect"] is None else f", which moves the replay's end by {d['terminal_effect']:.2g}"
        notes.append(f"note: the transcription is too coarse: its intervals differ from fine RK4 by up to "
                     f"{d['error']:.2g} (tolerance {d['tolerance']:.0e}){effect}; use {_substeps_flags(plan)}")
    feedback, open_loop = plan.feedback_replay_terminal_error, plan.replay_terminal_error
    if feedback is None or not math.isfinite(feedback):  # no gains: only the open-loop replay to go by
        if open_loop is not None and open_loop > REPLAY_WARN:
            notes.append(f"note: the controls replayed open loop on the plant end {open_loop:.2g} from x_f "
                         f"(> {REPLAY_WARN:g}); the plan has no feedback gains to tell why")
    elif feedback > REPLAY_WARN:
        n_sat = plan.feedback_saturated_intervals or 0
        saturated = f"the feedback was clipped at u_max on {n_sat} of {plan.steps} intervals"
        why = ("the coarse transcription explains it" if coarse else "the transcription is fine: "
               + (f"{saturated}, the plan leaves it no margin" if n_sat else "the deviations outgrow the "
                  "linearisation the gains are designed on"))
        notes.append(f"note: the plan with its feedback gains, replayed on the plant, ends {feedback:.2g} from x_f "
                     f"(> {REPLAY_WARN:g}): {why}")
    elif open_loop is not None and open_loop > REPLAY_WARN and not coarse:
        notes.append(f"note: the controls alone (open loop) end {open_loop:.2g} from x_f, the plan with its feedback "
                     f"gains {feedback:.1e}, and the transcription is fine: the plant's open loop amplifies small "
                     "errors (unstable), so apply the plan with its gains K (in --json)")
    return notes


def cmd_solve(args: argparse.Namespace) -> int:
    from mpc.control.plotting import plot_plan
    from mpc.nlp.solver import solve

    check_outputs(args)
    entry = problem_entry(args.problem)
    robot_name, setup = entry.setup(args.robot)
    system = load_system(args, setup, robot_name)
    if setup.cartesian:
        refuse(args, ["objective"], f"{args.problem} has its own objective (a frame task)")
    if not setup.seed_settings:
        refuse(args, ["seed_settings"], f"the seed's settings exist for seed 001's arm, not for {robot_name}")
    overrides = {**motion_overrides(args, setup.positions(system)),
                 **frame_target_overrides(args, setup.cartesian, args.problem)}
    overrides.update(collision_overrides(args, system, f"the {args.problem} model"))
    for key in ("integrator", "steps", "substeps", "horizon"):
        if getattr(args, key) is not None:
            overrides[key] = getattr(args, key)
    if args.seed_settings:
        overrides["seed_settings"] = True
    problem = setup.ocp(system, args.objective or "tracking", **overrides)
    # Given substeps are the user's; otherwise too coarse intervals are solved again, finer.
    limits = {} if args.max_iter is None else {"max_iter": args.max_iter}
    if args.max_wall_time is not None:  # inf: no limit
        limits["max_wall_time"] = None if math.isinf(args.max_wall_time) else args.max_wall_time
    plan = solve(problem, args.solver, initial_guess=args.guess, compile=not args.no_compile, hessian=args.hessian,
                 max_variables=args.max_variables, refine=args.substeps is None and not args.seed_settings, **limits)
    plan.extra["problem"] = problem.describe()
    print(plan.summary(diagnosis=False))
    verdict, diagnosis = plan.verdict, plan.diagnosis
    if verdict == "solved":
        for note in replay_notes(plan) + ([f"note: {diagnosis}"] if diagnosis else []):
            print(note, file=sys.stderr)
    elif verdict == "acceptable":
        print(f"pinmpc: warning: {diagnosis}", file=sys.stderr)
    if args.json:
        wrote(plan.save_json(args.json))
    if args.plot:
        wrote(plot_plan(plan, args.plot, problem=problem,
                         labels=list(setup.plot_labels) if setup.plot_labels else None))
    if args.html:
        from toolkit.visualization import animate

        robot, q = setup.frames(system, plan.x)
        title = f"FAILED ({plan.stop.cause if plan.stop else plan.status})" if verdict == "failed" else verdict
        wrote(animate(robot, plan.t, q, args.html, title=f"{args.problem} on {robot_name}, {plan.objective}: {title}",
                      **world_drawing(problem.collision)))
    if verdict == "failed":
        return failure(diagnosis)
    return EXIT_OK


def register(sub: argparse._SubParsersAction) -> None:
    p = add_command(sub, "solve", help="solve an optimal-control problem")
    add_problem(p)
    add_motion(p)
    add_frame_target(p)
    p.add_argument("--objective", choices=list(OBJECTIVES), default=None, help="default: tracking")
    p.add_argument("--seed-settings", action="store_true",
                   help="seed 001's discretisation per objective (Euler for lqr and min-time, RK4 x1 for "
                        "min-time-energy) instead of the robust default (RK4, enough substeps)")
    p.add_argument("--integrator", choices=["euler", "rk4"], default=None,
                   help="default: the problem's choice for the objective")
    p.add_argument("--steps", type=positive_int, default=None, help="shooting intervals N")
    p.add_argument("--substeps", type=at_most(positive_int, MAX_SUBSTEPS, "integrator steps per interval"), default=None,
                   help="integrator steps per interval (default: the problem's)")
    p.add_argument("--horizon", type=positive_float, default=None, help="T in s (fixed-horizon objectives)")
    p.add_argument("--solver", choices=SOLVERS, default="auto")
    p.add_argument("--guess", choices=GUESSES, default="interpolation")
    p.add_argument("--hessian", choices=HESSIANS, default="auto",
                   help="exact, or gauss-newton (cost Hessian only; the dynamics compiled once with their "
                        "Jacobian); auto: gauss-newton for large dynamics such as pgk6's")
    p.add_argument("--no-compile", action="store_true", help="do not compile the NLP (or the dynamics) to C")
    p.add_argument("--max-variables", type=positive_int, default=MAX_VARIABLES, metavar="N",
                   help=f"refuse larger NLPs (default {MAX_VARIABLES}: beyond it builds take minutes and GBs)")
    add_scene(p)
    add_solver_limits(p, f"wall-time limit of the solves together (s; default {DEFAULT_MAX_WALL_TIME:g}; "
                         "the 'auto' fallback and the finer re-solves included, the builds not)")
    add_outputs(p, "the plan")
    p.set_defaults(func=cmd_solve)
