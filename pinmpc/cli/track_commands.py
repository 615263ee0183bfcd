"""``pinmpc track`` (the computed-torque family in closed loop) and ``pinmpc cost-study``."""

from __future__ import annotations

import argparse

import numpy as np

from toolkit.controllers import CONTROLLERS, make_controller
from toolkit.dynamics import JointFriction
from toolkit.exceptions import ParameterError
from toolkit.integrators import MAX_SUBSTEPS
from toolkit.plant import MAX_NOISE_STD
from toolkit.results import write_json
from toolkit.robot import load_robot
from toolkit.validation import as_periods, as_vector

from .common import (
    DeprecatedAlias,
    add_command,
    add_lock_joints,
    add_mismatch,
    add_outputs,
    at_most,
    check_outputs,
    floats,
    locked_joints,
    nonnegative_float,
    nonnegative_int,
    positive_float,
    positive_int,
    refuse,
    wrote,
)

__all__ = ["cmd_cost_study", "cmd_track", "register"]

_NOISE = at_most(nonnegative_float, MAX_NOISE_STD, "a standard deviation")


def _torque_limit(text: str | None) -> float | str | None:
    if text is None or text == "model":
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number (N m) or 'model', got '{text}'") from None


def _friction(values: list[float] | None) -> JointFriction | None:
    if values is None:
        return None
    if not 1 <= len(values) <= 2:
        raise ParameterError(f"--friction takes VISCOUS[,COULOMB] (N m s/rad, N m), got {len(values)} numbers")
    return JointFriction(viscous=values[0], coulomb=values[1] if len(values) == 2 else 0.0)


def _within_limits(robot, q: np.ndarray, name: str) -> np.ndarray:
    """``q`` (nq,) if every coordinate is within the robot's position limits (the URDF's,
    rad or m), else ParameterError naming ``name``, the joint and its limits."""
    m = robot.model
    lo, hi = np.asarray(m.lowerPositionLimit), np.asarray(m.upperPositionLimit)
    outside = np.flatnonzero((q < lo - 1e-12) | (q > hi + 1e-12))
    if outside.size:
        i = int(outside[0])
        joint = next(m.names[j] for j in range(1, m.njoints) if m.idx_qs[j] <= i < m.idx_qs[j] + m.nqs[j])
        raise ParameterError(f"{name}[{i}] = {q[i]:.6g} is outside the limits [{lo[i]:.6g}, {hi[i]:.6g}] of joint "
                             f"'{joint}' in {robot.name}'s URDF")
    return q


def _reference(args: argparse.Namespace, robot):
    """The reference of --reference, checked to stay inside the joint limits: a quintic
    between q0 and qf, a sinusoid within q0 ± amplitude."""
    from toolkit.trajectories import PeriodicTrajectory, QuinticTrajectory

    q0 = robot.neutral() if args.q0 is None else as_vector(args.q0, robot.nq, "--q0")
    _within_limits(robot, q0, "--q0")
    if np.isfinite(args.initial_error):  # the experiment names a non-finite one
        _within_limits(robot, q0 + args.initial_error, "--q0 + --initial-error (the plant's start)")
    if args.reference == "quintic":
        qf = q0 + 0.5 if args.qf is None else as_vector(args.qf, robot.nq, "--qf")
        _within_limits(robot, qf, "--qf" if args.qf is not None else "q0 + 0.5 (the default --qf)")
        move = args.move_time if args.move_time is not None else 0.7 * args.duration
        return QuinticTrajectory(q0, qf, move)
    amplitude = 0.3 if args.amplitude is None else args.amplitude
    for sign in (-1.0, 1.0):
        if np.isfinite(amplitude):
            _within_limits(robot, q0 + sign * abs(amplitude), f"(--q0 {'-' if sign < 0 else '+'} --amplitude)")
    return PeriodicTrajectory(q0, amplitude, 0.5 if args.frequency is None else args.frequency,
                              ramp=0.5 if args.ramp is None else args.ramp)


def _controller_model(args: argparse.Namespace, plant):
    """The controllers' model: the plant, or a mismatch of the catalogue (a preset of the
    robot, or masses and inertias x (1 + F), per link at random with --mismatch-random)."""
    from mpc.presets.catalogue import problem_entry
    from toolkit.simulation import mismatched_robot

    if args.mismatch is None or args.mismatch == 0:
        if args.mismatch_random:
            raise ParameterError("--mismatch-random needs a relative --mismatch F")
        return plant
    if args.mismatch_random:
        if isinstance(args.mismatch, str):
            raise ParameterError(f"--mismatch-random needs a relative --mismatch F, not the preset '{args.mismatch}'")
        return mismatched_robot(plant, args.mismatch, rng=np.random.default_rng(args.seed))
    _, setup = problem_entry("rest-to-rest").setup(plant.name)
    return setup.mismatch(plant, args.mismatch)


def cmd_track(args: argparse.Namespace) -> int:
    from toolkit.simulation import (
        TrackingExperiment,
        plot_results,
        run_tracking_experiment,
    )

    check_outputs(args)
    if args.reference == "quintic":
        refuse(args, ["amplitude", "frequency", "ramp"], "only with --reference periodic (the default is quintic)")
    else:
        refuse(args, ["qf", "move_time"], "only with --reference quintic")
    if args.integrator == "adaptive":
        refuse(args, ["substeps"], "the adaptive integrator chooses its own steps")
    as_periods(args.duration, args.dt, "--duration")
    # Beyond the Nyquist frequency of the control period the samples alias the motion.
    if args.frequency is not None and args.frequency >= 0.5 / args.dt:
        raise ParameterError(f"--frequency {args.frequency:g} Hz: at or above the Nyquist frequency {0.5 / args.dt:g} "
                             f"Hz of --dt {args.dt:g} s")
    if not args.omega < np.pi / args.dt:
        raise ParameterError(f"--omega {args.omega:g} rad/s: at or above the Nyquist frequency {np.pi / args.dt:g} "
                             f"rad/s of --dt {args.dt:g} s (the error dynamics cannot be faster than the sampling)")
    plant = load_robot(args.robot, locked_joints=locked_joints(args, args.robot))
    model = _controller_model(args, plant)
    scenario = TrackingExperiment(
        plant=plant,
        duration=args.duration,
        dt=args.dt,
        zero_order_hold=not args.continuous,
        substeps=4 if args.substeps is None else args.substeps,
        integrator=args.integrator,
        initial_error=args.initial_error,
        friction=_friction(args.friction),
        noise_std_q=args.noise_std,
        noise_std_v=args.noise_v,
        seed=args.seed,
    )
    reference = _reference(args, plant)
    names = list(CONTROLLERS) if args.controller == "all" else [args.controller]
    controllers = [make_controller(n, model, reference, args.omega, torque_limit=args.torque_limit) for n in names]
    results = run_tracking_experiment(scenario, controllers)
    print(f"tracking on {plant.name} (model: {model.name}), {reference!r}")
    print(f"omega = {args.omega} rad/s, dt = {args.dt} s, duration = {args.duration} s")
    print(f"{'controller':<14}{'rms e (rad)':>13}{'max e (rad)':>13}{'final e (rad)':>15}{'peak |tau| (N m)':>18}{'saturated':>11}")
    for name, r in results.items():
        print(f"{name:<14}{r.rms_error:>13.3e}{r.max_error:>13.3e}{r.final_error:>15.3e}"
              f"{float(np.max(r.peak_torque)):>18.4g}{100 * r.saturation_fraction:>10.1f}%")
    if args.json:
        wrote(write_json(args.json, {
            "robot": plant.name,
            "model": model.name,
            "reference": repr(reference),
            "omega": args.omega,
            "results": {k: r.to_dict() for k, r in results.items()},
        }))
    if args.plot:
        wrote(plot_results(results, args.plot, title=f"{plant.name}: tracking error and torque"))
    if args.html:
        from toolkit.visualization import animate

        name, run = next(iter(results.items()))
        stride = max(1, int(round(1.0 / (30.0 * args.dt))))  # about 30 frames per second
        wrote(animate(plant, run.t[::stride], run.q[::stride], args.html))
        print(f"  (animation of {name})")
    return 0


def cmd_cost_study(args: argparse.Namespace) -> int:
    from toolkit.cost_study import SEED_FORMULAS, plot_cost_study, run_cost_study

    check_outputs(args)
    result = run_cost_study(max_n=args.max_n, seed=args.seed, timing=not args.no_timing,
                            compiled=args.compiled and not args.no_timing)
    names = result.formulations
    for kind in ("multiplications", "additions"):
        print(f"{kind} per trajectory point (after cse) | seed's formulas")
        header = f"{'n':>3}" + "".join(f"{nm:>16}" for nm in names) + "".join(f"{'seed ' + f:>19}" for f in SEED_FORMULAS)
        print(header)
        for n in sorted({r.n for r in result.rows}):
            line = f"{n:>3}" + "".join(f"{getattr(result.row(nm, n).counts, kind):>16d}" for nm in names)
            idx = 0 if kind == "multiplications" else 1
            line += "".join(f"{SEED_FORMULAS[f][idx](n):>19.0f}" for f in SEED_FORMULAS)
            print(line)
    if result.exponents:
        print(f"fitted exponents (log-log least squares, n = {result.fit_ns[0]}..{result.fit_ns[-1]}):")
        for nm, e in result.exponents.items():
            print(f"  {nm:<16} mul n^{e['multiplications']:.2f}  add n^{e['additions']:.2f}")
        for fam, e in result.seed_exponents.items():
            print(f"  {'seed ' + fam:<16} mul n^{e['multiplications']:.2f}  add n^{e['additions']:.2f}")
    if result.marginal:
        print(f"cost of joint n = {result.max_n} (count(n) - count(n - 1)):")
        for nm, d in result.marginal.items():
            print(f"  {nm:<16} mul {d['multiplications']:>7d}  add {d['additions']:>7d}")
    if "newton_euler" in names:
        ne = [r for r in result.rows if r.formulation == "newton_euler"]
        print("Newton-Euler / seed (132 n, 111 n - 4): mul "
              f"{min(r.ratio_multiplications for r in ne):.3f}..{max(r.ratio_multiplications for r in ne):.3f}, add "
              f"{min(r.ratio_additions for r in ne):.3f}..{max(r.ratio_additions for r in ne):.3f}")
    if not args.no_timing:
        print("time per trajectory point (us): CasADi SX VM via map | numeric Pinocchio")
        print(f"{'n':>3}" + "".join(f"{nm:>16}" for nm in names) + f"{'pin dalembert':>16}{'pin rnea':>12}")
        for n in sorted({r.n for r in result.rows}):
            line = f"{n:>3}" + "".join(f"{1e6 * result.row(nm, n).casadi_time_s:>16.2f}" for nm in names)
            for nm, w in (("dalembert", 16), ("newton_euler", 12)):
                t = result.row(nm, n).numeric_time_s if nm in names else None
                line += f"{'-':>{w}}" if t is None else f"{1e6 * t:>{w}.2f}"
            print(line)
    if args.compiled and not args.no_timing:
        print("time per trajectory point (us), JIT-compiled map (gcc -O1) | compile time (s)")
        print(f"{'n':>3}" + "".join(f"{nm:>16}" for nm in names) + "".join(f"{nm[:10] + ' s':>13}" for nm in names))
        for n in sorted({r.n for r in result.rows}):
            rows = [result.row(nm, n) for nm in names]
            print(f"{n:>3}" + "".join(f"{'-':>16}" if r.compiled_time_s is None else f"{1e6 * r.compiled_time_s:>16.3f}"
                                      for r in rows)
                  + "".join(f"{'-':>13}" if r.compile_time_s is None else f"{r.compile_time_s:>13.2f}" for r in rows))
    if args.json:
        wrote(write_json(args.json, result.to_dict()))
    if args.plot:
        wrote(plot_cost_study(result, args.plot))
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = add_command(sub, "track", help="closed-loop tracking with the computed-torque family")
    p.add_argument("robot", help="robot name (see `pinmpc robots`) or path to a URDF (nq == nv)")
    add_lock_joints(p)
    p.add_argument("--controller", choices=[*CONTROLLERS, "all"], default="ctc",
                   help="control law (default ctc; 'all' compares the four)")
    p.add_argument("--reference", choices=["quintic", "periodic"], default="quintic",
                   help="quintic rest-to-rest q0 -> qf, or a sinusoid about q0 (default quintic)")
    p.add_argument("--q0", type=floats, help="start / centre configuration (rad; default neutral)")
    p.add_argument("--qf", type=floats, help="quintic goal (rad; default q0 + 0.5)")
    p.add_argument("--move-time", type=positive_float, help="quintic duration (s; default 0.7 x duration)")
    p.add_argument("--amplitude", type=float, help="periodic amplitude (rad, default 0.3)")
    p.add_argument("--frequency", type=positive_float, help="periodic frequency (Hz, default 0.5)")
    p.add_argument("--ramp", type=nonnegative_float, help="periodic fade-in time (s, default 0.5)")
    p.add_argument("--omega", type=positive_float, default=10.0,
                   help="natural frequency of the critically damped error (rad/s, default 10)")
    add_mismatch(p, "seed: b1 = 180, b2 = 45 for seed 001's arm")
    p.add_argument("--mismatch-random", action="store_true",
                   help="per-link random factors in [1 - |F|, 1 + |F|] (seeded by --seed)")
    p.add_argument("--friction", type=floats, metavar="FV[,FS]",
                   help="plant joint friction: viscous N m s/rad [, Coulomb N m]")
    p.add_argument("--noise-std", type=_NOISE, default=0.0, metavar="SIGMA",
                   help="standard deviation of Gaussian noise on the measured q (rad)")
    p.add_argument("--noise-q", dest="noise_std", action=DeprecatedAlias, new="--noise-std",
                   convert=_NOISE, help=argparse.SUPPRESS)
    p.add_argument("--noise-v", type=_NOISE, default=0.0,
                   help="standard deviation of Gaussian noise on the measured q̇ (rad/s)")
    p.add_argument("--torque-limit", type=_torque_limit, help="|tau| bound (N m) or 'model' (effort limits)")
    p.add_argument("--initial-error", type=float, default=0.0, help="q(0) - q_d(0) on every joint (rad)")
    p.add_argument("--duration", type=positive_float, default=3.0, help="simulated time (s, default 3)")
    p.add_argument("--dt", type=positive_float, default=1e-3, help="control period (s, default 0.001)")
    p.add_argument("--substeps", type=at_most(positive_int, MAX_SUBSTEPS, "RK4 steps per period"),
                   help="RK4 plant steps per control period (default 4)")
    p.add_argument("--integrator", choices=["rk4", "adaptive"], default="rk4", help="plant integrator")
    p.add_argument("--continuous", action="store_true", help="evaluate the controller inside the ODE")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="seed of the noise / random mismatch")
    add_outputs(p, "the runs")
    p.set_defaults(func=cmd_track)

    p = add_command(sub, "cost-study", help="operation counts of Lagrange, d'Alembert and Newton-Euler vs n")
    p.add_argument("--max-n", type=positive_int, default=12, help="largest number of joints (default 12, at most 16)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="seed of the random chains (default 0)")
    p.add_argument("--no-timing", action="store_true", help="skip the time-per-point measurements")
    p.add_argument("--compiled", action="store_true",
                   help="also time every formulation JIT-compiled to C (gcc; adds compile time)")
    add_outputs(p, "the study", html=False)
    p.set_defaults(func=cmd_cost_study)
