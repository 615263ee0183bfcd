"""``pinmpc mpc PROBLEM``: a closed-loop NMPC or RTI experiment from the catalogue."""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from mpc.formulation.feasibility import check_problem
from mpc.analysis.clearance import trajectory_clearance
from mpc.nlp.solver import SOLVERS
from mpc.presets.catalogue import CATALOGUE, problem_entry
from mpc.presets.controllers import make_mpc_controller
from mpc.rti import QP_FORMS
from mpc.rti.controller import CONDENSED_MAX_CONTROLS
from toolkit.plant import MAX_NOISE_STD
from toolkit.validation import as_periods

from .common import (
    EXIT_OK,
    DeprecatedAlias,
    add_command,
    add_frame_target,
    add_mismatch,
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
    nonnegative_float,
    nonnegative_int,
    positive_float,
    refuse,
    variance_to_std,
    world_drawing,
    wrote,
)

__all__ = ["cmd_mpc", "register"]


def _controller(args: argparse.Namespace, problem: Any, reference: Any = None) -> tuple[Any, str]:
    """(controller, label) of --solver: 'rti' or an NLP solver re-solved every step (NMPC)."""
    if args.solver == "rti":
        budget = {} if args.max_wall_time is None else {"step_budget_s": args.max_wall_time}
        return make_mpc_controller("rti", problem, qp=args.qp or "auto", offset_free=args.offset_free,
                                   reference=reference, **budget)
    limits = {"max_iter": args.max_iter, "time_budget": args.max_wall_time}
    return make_mpc_controller("nmpc", problem, solver=args.solver, offset_free=args.offset_free, reference=reference,
                               **{k: v for k, v in limits.items() if v is not None})


def _mismatch_text(setup: Any, spec: str | float) -> str:
    if isinstance(spec, str):
        return setup.mismatch_presets.get(spec, spec)
    return f"relative error {spec:+g}"


def cmd_mpc(args: argparse.Namespace) -> int:
    from mpc.control.closed_loop import run_closed_loop
    from mpc.control.plotting import plot_closed_loop

    check_outputs(args)
    entry = problem_entry(args.problem)
    robot_name, setup = entry.setup(args.robot)
    if args.solver != "rti":
        refuse(args, ["qp"], "it is the QP form of --solver rti")
    else:
        refuse(args, ["max_iter"], "it is the NLP solver's limit (--solver auto, ipopt, fatrop or sqp)")
    if not setup.seed_settings:
        refuse(args, ["seed_settings"], f"the seed's MPC settings exist for seed 001's arm, not for {robot_name}")
    if not setup.noise:
        refuse(args, ["noise_std"], f"the {args.problem} plant has no measurement noise")
    if args.simulator is not None and args.simulator not in setup.simulators:
        refuse(args, ["simulator"], f"the {args.problem} plant of {robot_name} offers "
                                    f"{', '.join(setup.simulators)}")
    duration = setup.duration if args.duration is None else args.duration
    horizon = setup.horizon if args.horizon is None else args.horizon
    sampling = setup.sampling if args.sampling is None else args.sampling
    simulator = args.simulator or setup.simulators[0]
    as_periods(duration, sampling, "--duration")

    system = load_system(args, setup, robot_name)
    model = system if args.mismatch is None else setup.mismatch(system, args.mismatch)
    seed_settings = {"seed_settings": True} if args.seed_settings else {}  # refused above where it does not exist
    collision = collision_overrides(args, model, f"the {args.problem} model")
    problem = setup.mpc(model, horizon=horizon, sampling=sampling, **seed_settings, **collision,
                        **motion_overrides(args, setup.positions(system)),
                        **frame_target_overrides(args, setup.cartesian, args.problem))
    if setup.reference is None:
        refuse(args, ["radius", "period"], f"{args.problem} follows no reference trajectory")
        reference = None
        check_problem(problem)  # the start and the set point (a reference is checked where it is built)
    else:
        reference = setup.reference(problem, duration, args.radius or 0.1, args.period or 4.0)
    controller, solver = _controller(args, problem, reference)
    # MuJoCo simulates the --scene's obstacles too (its contacts are counted).
    world = {"scene": problem.collision.scene} if problem.collision is not None and simulator == "mujoco" else {}
    plant = setup.plant(system, controller.dt, simulator, args.noise_std, args.seed, **world)
    noise_var = None if args.noise_std is None else args.noise_std**2
    settings = {"problem": args.problem, "robot": robot_name, "seed_settings": args.seed_settings,
                "mismatch": args.mismatch, "noise_std": args.noise_std, "noise_var": noise_var, "seed": args.seed,
                "horizon": problem.horizon, "sampling": controller.dt, "steps": problem.steps,
                "simulator": simulator, "solver": solver, "offset_free": args.offset_free,
                "problem_numbers": problem.describe()}
    result = run_closed_loop(controller, plant, problem.x0, duration, progress=not args.no_progress,
                             settings=settings)
    residual = getattr(plant, "loop_residual", None)
    if residual is not None:
        result.settings["loop_residual_m"] = residual
    contacts = plant.contact_summary() if hasattr(plant, "contact_summary") else None
    if contacts is not None:
        result.settings["contacts"] = contacts
    print(f"{args.problem} on {robot_name}: {solver}" + (" offset-free" if args.offset_free else "")
          + f", {simulator} plant"
          + (", seed settings" if args.seed_settings else "")
          + (f", controller model: {_mismatch_text(setup, args.mismatch)}" if args.mismatch is not None else "")
          + (f", noise std {args.noise_std} rad on q" if args.noise_std else ""))
    print(result.summary())
    line = f"  final state {np.round(result.final_state, 4)}, target {np.round(problem.xf, 4)}"
    if problem.path_constraint is not None:
        violation = max(problem.path_constraint.violation(x) for x in result.x)
        result.settings["path_violation_max"] = violation
        line += f"; largest {problem.path_constraint.name} violation {violation:.1e}"
    if residual is not None:
        line += f", loop residual {residual:.1e} m"
    print(line)
    clearance = None if problem.collision is None else trajectory_clearance(problem.collision, result.t, result.x)
    if clearance is not None:
        # Per sample (the obstacles where they are at its time): the loop's clearance, step by step.
        result.settings.update(min_distance=clearance.min_distance, closest_approach=clearance.record(),
                               clearance_m=clearance.approach.distances.tolist())
        print(f"  closest approach {clearance.min_distance:.3g} m (coal, the meshes, along the {clearance.along}): "
              f"{clearance.phrase()}")
    if contacts is not None:
        print(f"  {_contact_text(contacts)}")
    # A step cut short by its time budget (the previous plan applied) is counted and warned
    # about; a solver that failed within its budget fails the command.
    out_of_time = result.out_of_time_steps
    failed = result.failed_steps - out_of_time
    if out_of_time:
        print(f"  warning: {out_of_time} steps ran out of their time budget and applied the previous plan "
              f"(a longer --sampling, --solver rti, or --max-wall-time inf to simulate without one)")
    collided = clearance is not None and not clearance.collision_free
    verdict = f"FAILED ({failed} steps): " if failed else ("FAILED (collision): " if collided else "")
    if args.json:
        wrote(result.save_json(args.json))
    if args.plot:
        wrote(plot_closed_loop(result, args.plot, problem=problem, reference=reference,
                               labels=list(setup.plot_labels) if setup.plot_labels else None,
                               heading=f"{'FAILED: ' if failed else ''}{args.problem} on {robot_name}, "
                                       f"closed-loop {solver}"))
    if args.html:
        from toolkit.visualization import animate

        robot, q = setup.frames(system, result.x)
        wrote(animate(robot, result.t, q, args.html, title=f"{verdict}{args.problem} on {robot_name}, closed-loop "
                                                           f"{solver}: final error {result.final_error:.2e}",
                      **world_drawing(problem.collision)))
    if result.stopped:
        return failure(result.stop_line())
    if collided:
        return failure(f"the closed loop collides: {clearance.phrase()}")
    if failed:
        return failure(f"{failed} MPC steps failed to converge")
    if contacts and contacts["contacts"]:
        return failure(f"the robot touched {_contact_text(contacts).removeprefix('contacts: ')}")
    return EXIT_OK


def _contact_text(summary: dict[str, Any]) -> str:
    """The simulator's contacts in one line: counts, the first pair and when, the deepest."""
    if not summary["contacts"]:
        return "contacts: none (robot-obstacle and self)"
    first, deepest = summary["first"], summary["deepest"]
    return (f"contacts: {summary['contacts']} (obstacle {summary['obstacle']}, self {summary['self']}); first "
            f"{first['first']}-{first['second']} at t = {first['time']:.3f} s, deepest {1e3 * deepest['depth']:.1f} mm "
            f"({deepest['first']}-{deepest['second']})")


def register(sub: argparse._SubParsersAction) -> None:
    p = add_command(sub, "mpc", help="run a closed-loop NMPC experiment")
    add_problem(p)
    add_motion(p)
    add_frame_target(p)
    p.add_argument("--radius", type=positive_float, default=None, help="circle: its radius (m; default 0.1)")
    p.add_argument("--period", type=positive_float, default=None, help="circle: its period (s; default 4)")
    p.add_argument("--offset-free", action="store_true",
                   help="estimate an input disturbance and predict with it: no steady error under a wrong model")
    p.add_argument("--seed-settings", action="store_true",
                   help="seed 001's MPC exactly: Q = I, R = I (N m), beta = 1e4 terminal weight")
    add_mismatch(p, "seed: b1 = 180, b2 = 45 for the arm, platform mass +20 %% for pgk6")
    p.add_argument("--noise-std", type=at_most(nonnegative_float, MAX_NOISE_STD, "a standard deviation"), default=None,
                   metavar="SIGMA",
                   help="standard deviation of Gaussian noise on the measured q (rad), e.g. 0.3545 = sqrt(pi/25)")
    p.add_argument("--noise-var", dest="noise_std", action=DeprecatedAlias, new="--noise-std",
                   convert=variance_to_std, note=" (a standard deviation, rad)", metavar="V",
                   help=argparse.SUPPRESS)
    p.add_argument("--seed", type=nonnegative_int, default=0, help="noise seed")
    p.add_argument("--duration", type=positive_float, default=None, help="closed-loop time (s); default 10 (pgk6: 2)")
    p.add_argument("--horizon", type=positive_float, default=None,
                   help="prediction horizon (s); default 1 (pgk6: 0.5)")
    p.add_argument("--sampling", type=positive_float, default=None,
                   help="sampling period (s); default 0.1 (seed arm), 0.05 (other robots, pgk6)")
    p.add_argument("--simulator", choices=sorted({s for e in CATALOGUE.values() for st in e.setups.values()
                                                   for s in st.simulators}), default=None,
                   help="plant: rk4 (a robot's ABA, fine RK4) or mujoco (MuJoCo, contacts counted: any is a "
                        "failure); pgk6: tree (24-DoF constraint dynamics, default) or reduced")
    p.add_argument("--solver", choices=[*SOLVERS, "rti"], default="auto",
                   help="NLP solver re-solved every step, or 'rti': one SQP real-time iteration on proxqp")
    p.add_argument("--qp", choices=QP_FORMS, default=None,
                   help=f"QP form of --solver rti (default auto: condensed for N nu <= {CONDENSED_MAX_CONTROLS}, "
                        "else riccati)")
    add_scene(p)
    add_solver_limits(p, "time budget of each MPC step after the first (s of this process's CPU time, which a busy "
                         "machine does not cut short; default: the sampling period): an NMPC solve stopped by it "
                         "applies the previous plan; an RTI step caps its QP iterations to it and applies the "
                         "previous plan if its QP fails once it is spent")
    add_outputs(p, "the closed loop")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_mpc)
