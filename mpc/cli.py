"""The ``pinmpc`` command: toolkit's commands plus the optimal-control ones.

Exit codes: 0 success, 1 solver failure, 2 bad input (one line on stderr naming it).
"""

from __future__ import annotations

import argparse
import logging
import sys

from toolkit import cli as toolkit_cli
from toolkit import cli_control, cli_pgk6
from toolkit.exceptions import PinmpcError

from .objectives import OBJECTIVES
from .solvers import HESSIANS, SOLVERS

# Replay terminal error (‖x(T) − x_f‖ on the fine plant) above which `solve` warns (issue 3 goal).
REPLAY_WARN = 1e-3


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit code 2
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="pinmpc", description="Robot dynamics and MPC on Pinocchio and CasADi")
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress details")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    toolkit_cli.register(sub)
    cli_control.register(sub)
    cli_pgk6.register(sub)
    _register_solve(sub)
    _register_mpc(sub)
    return parser


def _register_mpc(sub) -> None:
    p = sub.add_parser("mpc", help="run a closed-loop NMPC experiment")
    p.add_argument("problem", choices=["rest-to-rest", "pgk6-rest-to-rest"],
                   help="the arm's (or --robot's) joint-space problem, or the 6-PGK platform's (mpc.pgk6.mpc_problem)")
    p.add_argument("--seed-settings", action="store_true",
                   help="seed 001's MPC exactly: Q = I, R = I (N m), beta = 1e4 terminal weight")
    p.add_argument("--mismatch", action="store_true",
                   help="controller model with b1 = 180, b2 = 45 (plant 200/50); pgk6: platform mass +20 %%")
    p.add_argument("--noise-var", type=float, default=None, metavar="V",
                   help="variance of Gaussian noise on the measured q (rad²), e.g. 0.12566 = pi/25")
    p.add_argument("--seed", type=int, default=0, help="noise seed")
    p.add_argument("--duration", type=float, default=None, help="closed-loop time (s); default 10 (pgk6: 2)")
    p.add_argument("--horizon", type=float, default=None, help="prediction horizon (s); default 1 (pgk6: 0.5)")
    p.add_argument("--sampling", type=float, default=None,
                   help="sampling period (s); default 0.1 (arm), 0.05 (ur5, pgk6)")
    p.add_argument("--simulator", choices=["tree", "reduced"], default="tree",
                   help="pgk6 plant: the 24-DoF tree under Pinocchio's constraint dynamics, or the reduced dynamics")
    p.add_argument("--solver", choices=[*SOLVERS, "rti"], default="auto",
                   help="NLP solver re-solved every step, or 'rti': one SQP real-time iteration on proxqp")
    p.add_argument("--qp", choices=["condensed", "sparse"], default="condensed", help="QP form of --solver rti")
    p.add_argument("--robot", choices=["planar_2dof", "ur5"], default="planar_2dof",
                   help="seed 001's arm, or UR5 joint-space rest-to-rest with its URDF limits")
    p.add_argument("--json", metavar="FILE", help="write the closed loop as JSON")
    p.add_argument("--plot", metavar="FILE.png", help="write the q, q̇, u and q1-q2 plots")
    p.add_argument("--html", metavar="FILE.html", help="pgk6: write a standalone meshcat animation of the closed loop")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_mpc)


def cmd_mpc(args: argparse.Namespace) -> int:
    import numpy as np

    from toolkit.exceptions import ParameterError
    from toolkit.plant import Plant
    from toolkit.robot import load_robot

    from .closed_loop import run_closed_loop
    from .controller import NMPC, joint_space_mpc_problem, seed_mpc_problem
    from .plotting import plot_trajectory
    from .seed import mismatched_arm

    pgk6 = args.problem == "pgk6-rest-to-rest"
    if args.noise_var is not None and not (np.isfinite(args.noise_var) and args.noise_var >= 0):
        raise ParameterError(f"--noise-var must be a variance >= 0, got {args.noise_var}")
    if pgk6 and (args.seed_settings or args.noise_var or args.robot != "planar_2dof"):
        raise ParameterError("--seed-settings, --noise-var and --robot are the joint-space problem's: not with "
                             "pgk6-rest-to-rest")
    if not pgk6 and (args.html or args.simulator != "tree"):
        raise ParameterError("--html and --simulator are pgk6-rest-to-rest's")
    if args.duration is None:
        args.duration = 2.0 if pgk6 else 10.0
    if args.horizon is None:
        args.horizon = 0.5 if pgk6 else 1.0
    if args.sampling is None:
        args.sampling = 0.1 if args.robot == "planar_2dof" and not pgk6 else 0.05
    for name in ("duration", "horizon", "sampling"):
        if not getattr(args, name) > 0:
            raise ParameterError(f"--{name} must be positive, got {getattr(args, name)}")
    if pgk6:
        return _mpc_pgk6(args)
    plant_robot = load_robot(args.robot)
    if args.robot == "planar_2dof":
        model = mismatched_arm() if args.mismatch else plant_robot
        problem = seed_mpc_problem(model, seed_settings=args.seed_settings, horizon=args.horizon,
                                   sampling=args.sampling)
    elif args.mismatch or args.seed_settings:
        raise ParameterError("--mismatch and --seed-settings are seed 001's arm experiments: use --robot planar_2dof")
    else:
        steps = max(1, int(round(args.horizon / args.sampling)))
        problem = joint_space_mpc_problem(plant_robot, steps=steps, sampling=args.sampling)
    if args.solver == "rti":
        from .rti import RTIController

        controller = RTIController(problem, qp=args.qp)
    else:
        controller = NMPC(problem, args.solver)
    std = None
    if args.noise_var:
        sigma = float(np.sqrt(args.noise_var))
        std = [sigma] * plant_robot.nv + [0.0] * plant_robot.nv
    plant = Plant(plant_robot, controller.dt, substeps=20, noise_std=std, seed=args.seed)
    settings = {"seed_settings": args.seed_settings, "mismatch": args.mismatch, "noise_var": args.noise_var,
                "seed": args.seed, "horizon": args.horizon, "sampling": args.sampling, "robot": args.robot,
                "solver": f"rti ({args.qp})" if args.solver == "rti" else controller.ocp.solver_name}
    result = run_closed_loop(controller, plant, problem.x0, args.duration, progress=not args.no_progress,
                             settings=settings)
    print(("seed settings" if args.seed_settings else "Riccati terminal cost (default)")
          + (", model mismatch b1=180 b2=45" if args.mismatch else "")
          + (f", noise variance {args.noise_var} on q" if args.noise_var else ""))
    print(result.summary())
    print(f"  final state {np.round(result.final_state, 4)}, target {np.round(problem.xf, 4)}")
    if args.json:
        result.save_json(args.json)
        print(f"wrote {args.json}")
    if args.plot:
        plot_trajectory(result.t, result.x, result.u, args.plot, xf=problem.xf, u_max=problem.u_max,
                        v_max=problem.v_max, title=f"closed-loop NMPC: final error {result.final_error:.2e}")
        print(f"wrote {args.plot}")
    return _closed_loop_status(result)


def _closed_loop_status(result) -> int:
    """The exit code of a closed loop: 1 (with a message) if any MPC step failed."""
    failed = int((~result.step_success).sum())
    if failed:
        print(f"pinmpc: error: {failed} MPC steps failed to converge", file=sys.stderr)
        return 1
    return 0


def _mpc_pgk6(args: argparse.Namespace) -> int:
    """The 6-PGK platform's rest-to-rest NMPC (or RTI) in closed loop on the tree or reduced plant."""
    import numpy as np

    from toolkit.pgk6 import load_pgk6
    from toolkit.pgk6.plant import ReducedPlant

    from .closed_loop import run_closed_loop
    from .controller import NMPC
    from .pgk6 import closed_loop_on_tree, mpc_problem
    from .plotting import plot_trajectory

    model = load_pgk6()
    steps = max(1, int(round(args.horizon / args.sampling)))
    controller_model = model.with_platform_mass(1.2) if args.mismatch else model
    problem = mpc_problem(controller_model, horizon=steps * args.sampling, steps=steps)
    if args.solver == "rti":
        from .rti import RTIController

        controller = RTIController(problem, qp=args.qp)
    else:
        controller = NMPC(problem, args.solver, replay_substeps=1)
    settings = {"robot": model.name, "mismatch": "platform mass +20 %" if args.mismatch else None,
                "simulator": args.simulator, "horizon": problem.horizon, "sampling": args.sampling, "steps": steps,
                "solver": f"rti ({args.qp})" if args.solver == "rti" else
                f"{controller.ocp.solver_name} ({controller.ocp.hessian} Hessian)"}
    if args.simulator == "tree":
        result = closed_loop_on_tree(problem, args.duration, controller=controller, plant_model=model,
                                     progress=not args.no_progress, settings=settings)
    else:
        result = run_closed_loop(controller, ReducedPlant(model, controller.dt, substeps=4), problem.x0,
                                 args.duration, progress=not args.no_progress, settings=settings)
    residual = result.settings.get("loop_residual_m")
    violation = max(problem.path_constraint.violation(x) for x in result.x)
    result.settings["path_violation_max"] = violation
    print(f"pgk6 platform NMPC ({settings['solver']}, {args.simulator} plant"
          + (", controller model with platform mass +20 %" if args.mismatch else "") + ")")
    print(result.summary())
    print(f"  final platform pose {np.round(result.final_state[:6], 4)}, target {np.round(problem.xf[:6], 4)}; "
          f"largest stroke/speed/rod-limit violation {violation:.1e}"
          + (f", loop residual {residual:.1e} m" if residual is not None else ""))
    if args.json:
        result.save_json(args.json)
        print(f"wrote {args.json}")
    if args.plot:
        labels = [("t [s]", "q_p [m, rad]"), ("t [s]", "q̇_p [m/s, rad/s]"), ("t [s]", "τ_a [N]"), ("x [m]", "y [m]")]
        plot_trajectory(result.t, result.x, result.u, args.plot, xf=problem.xf, u_max=problem.u_max, labels=labels,
                        title=f"pgk6 closed-loop NMPC: final error {result.final_error:.2e}")
        print(f"wrote {args.plot}")
    if args.html:
        from toolkit.visualization import animate

        animate(model.tree, result.t, model.tree_configurations(result.x[:, :6]), args.html)
        print(f"wrote {args.html}")
    return _closed_loop_status(result)


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got '{text}'") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _register_solve(sub) -> None:
    p = sub.add_parser("solve", help="solve an optimal-control problem")
    p.add_argument("problem", choices=["rest-to-rest", "pgk6-rest-to-rest"],
                   help="the arm's (or --robot's) joint-space problem, or the 6-PGK platform's")
    p.add_argument("--robot", default="planar_2dof", help="robot (default: seed 001's arm)")
    p.add_argument("--objective", choices=list(OBJECTIVES), default="tracking")
    p.add_argument("--integrator", choices=["euler", "rk4"], default=None,
                   help="default: the seed's choice for the objective")
    p.add_argument("--steps", type=_positive_int, default=None, help="shooting intervals N")
    p.add_argument("--substeps", type=_positive_int, default=1, help="integrator steps per interval")
    p.add_argument("--horizon", type=float, default=None, help="T in s (fixed-horizon objectives)")
    p.add_argument("--solver", choices=SOLVERS, default="auto")
    p.add_argument("--guess", choices=["interpolation", "constant", "gravity"], default="interpolation")
    p.add_argument("--hessian", choices=HESSIANS, default="auto",
                   help="exact, or gauss-newton (cost Hessian only; the dynamics compiled once with their "
                        "Jacobian); auto: gauss-newton for large dynamics such as pgk6's")
    p.add_argument("--no-compile", action="store_true", help="do not compile the NLP (or the dynamics) to C")
    p.add_argument("--json", metavar="FILE", help="write the result as JSON")
    p.add_argument("--plot", metavar="FILE.png", help="write the q, q̇, u and q1-q2 plots")
    p.add_argument("--html", metavar="FILE.html", help="write a standalone meshcat animation")
    p.set_defaults(func=cmd_solve)


def cmd_solve(args: argparse.Namespace) -> int:
    from toolkit.robot import load_robot

    from .plotting import plot_plan
    from .problem import seed_problem
    from .solvers import solve

    overrides = {"substeps": args.substeps}
    if args.integrator:
        overrides["integrator"] = args.integrator
    if args.steps:
        overrides["steps"] = args.steps
    if args.horizon is not None:
        overrides["horizon"] = args.horizon
    if args.problem == "pgk6-rest-to-rest":
        from .pgk6 import pgk6_problem

        problem = pgk6_problem(args.objective, **overrides)
        robot = problem.robot.parallel.tree  # the 24-DoF tree, for the animation
    else:
        robot = load_robot(args.robot)
        if robot.name == "planar_2dof":
            problem = seed_problem(args.objective, robot=robot, **overrides)
        else:
            from .problem import joint_space_problem

            problem = joint_space_problem(robot, args.objective, **overrides)
    plan = solve(problem, args.solver, initial_guess=args.guess, compile=not args.no_compile, hessian=args.hessian)
    print(plan.summary())
    replay = plan.replay_terminal_error
    if plan.success and replay is not None and replay > REPLAY_WARN:
        # The plan satisfies its own discrete dynamics but not the robot's: say so, with the fix.
        example = (" (seed min-time-energy, RK4 N=50, needs --substeps 14)"
                   if args.problem == "rest-to-rest" and args.robot == "planar_2dof" else "")
        print(f"note: the controls replayed on the plant end {replay:.2g} from x_f (> {REPLAY_WARN:g}): the "
              f"transcription is too coarse; use --integrator rk4 and more --steps or --substeps{example}",
              file=sys.stderr)
    if args.json:
        plan.save_json(args.json)
        print(f"wrote {args.json}")
    if args.plot:
        plot_plan(plan, args.plot, xf=problem.xf, u_max=problem.u_max, v_max=problem.v_max)
        print(f"wrote {args.plot}")
    if args.html:
        from toolkit.visualization import animate

        q = plan.x[:, : problem.robot.nq]
        if args.problem == "pgk6-rest-to-rest":
            q = problem.robot.parallel.tree_configurations(q)
        animate(robot, plan.t, q, args.html)
        print(f"wrote {args.html}")
    if not plan.success:
        print(f"pinmpc: error: solver failed: {plan.status}", file=sys.stderr)
        return 1
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(message)s")
    try:
        return int(args.func(args))
    except PinmpcError as exc:
        print(f"pinmpc: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"pinmpc: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
