"""``pinmpc pgk6 ik | track | generate``: the 6-PGK parallel robot.

Units: poses in m and rad (``--degrees`` for the angles in degrees), forces in N.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from typing import Any

import numpy as np

from toolkit.exceptions import ParameterError
from toolkit.results import write_json
from toolkit.validation import as_periods

from .common import (
    add_command,
    add_mismatch,
    add_outputs,
    check_output_dir,
    check_outputs,
    nonnegative_float,
    positive_float,
    wrote,
)

__all__ = ["cmd_generate", "cmd_ik", "cmd_track", "register"]


def _pose(args: argparse.Namespace) -> np.ndarray:
    pose = np.asarray(args.pose, dtype=np.float64)
    if not np.all(np.isfinite(pose)):
        raise ParameterError(f"--pose must be 6 finite numbers, got {args.pose}")
    if args.degrees:
        pose[3:] = np.deg2rad(pose[3:])
    return pose


def _warn_one_line(caught: list[warnings.WarningMessage]) -> None:
    for w in caught:
        print(f"pinmpc: warning: {w.message}", file=sys.stderr)


def cmd_ik(args: argparse.Namespace) -> int:
    from toolkit.pgk6 import load_pgk6

    check_outputs(args)
    robot = load_pgk6()
    pose = _pose(args)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        q_a = robot.ik(pose)
        J = robot.actuator_jacobian(pose)
    _warn_one_line(caught)
    cond = float(np.linalg.cond(J))
    np.set_printoptions(precision=6, suppress=True, linewidth=120)
    print(f"platform pose q_p = {pose} (m, rad)")
    print(f"slider positions q_a = {q_a} (m), stroke [{robot.stroke[0, 0]:g}, {robot.stroke[0, 1]:g}] m")
    print(f"cond(J_a) = {cond:.4g}")
    if args.json:
        wrote(write_json(args.json, {"robot": robot.name, "q_p": pose, "q_a": q_a, "J_a": J, "condition_number": cond,
                                     "reach_margin_m2": robot.reach_margin(pose)}))
    return 0


def _check_reachable(plant: Any, reference: Any, error: np.ndarray, span: float) -> None:
    """Refuse a reference (sampled over ``span`` s) or a start (its first pose plus ``error``)
    that the sliders cannot reach: the closed loop would leave the workspace."""
    from toolkit.exceptions import PinmpcError

    start = reference.sample(0.0).q + error
    try:
        plant.ik(start)
    except PinmpcError as exc:
        raise ParameterError(f"--initial-error / --initial-error-deg: the start is not reachable: {exc}") from None
    for t in np.linspace(0.0, span, 65):
        try:
            plant.ik(reference.sample(float(t)).q)
        except PinmpcError as exc:
            raise ParameterError(f"--radius / --tilt-deg: the reference at t = {t:.3g} s is not reachable: {exc}"
                                 ) from None


def cmd_track(args: argparse.Namespace) -> int:
    from mpc.presets.catalogue import platform_mass_factor
    from toolkit.pgk6 import load_pgk6
    from toolkit.pgk6.control import (
        PLATFORM_CONTROLLERS,
        circle_tilt_reference,
        plot_tracking,
        run_tracking_study,
    )

    check_outputs(args)
    as_periods(args.duration, args.dt, "--duration")
    plant = load_pgk6()
    reference = circle_tilt_reference(plant.home, radius=args.radius, tilt=np.deg2rad(args.tilt_deg),
                                      period=args.period)
    names = list(PLATFORM_CONTROLLERS) if args.controller == "all" else [args.controller]
    factor = 1.0 if args.mismatch is None else platform_mass_factor(args.mismatch)
    error = np.concatenate([np.full(3, args.initial_error), np.full(3, np.deg2rad(args.initial_error_deg))])
    error[[1, 4]] *= -1.0  # a start error in every direction: (+, −, +) m and (+, −, +) rad
    _check_reachable(plant, reference, error, min(args.duration, args.period))
    runs = run_tracking_study(plant, names, mismatch=(factor,), omega=args.omega, duration=args.duration, dt=args.dt,
                              initial_error=error, reference=reference, simulator=args.simulator,
                              torque_limit="model" if args.force_limit else None)
    model = "exact model" if factor == 1.0 else f"model with platform mass x{factor:g}"
    print(f"pgk6 platform tracking ({model}, {args.simulator} simulator): {reference!r}")
    print(f"omega = {args.omega} rad/s, dt = {args.dt} s, duration = {args.duration} s, "
          f"errors after t = {args.settle} s")
    print(f"{'controller':<14}{'pos err (m)':>13}{'ori err (rad)':>15}{'final pos (m)':>15}{'peak |F| (N)':>14}"
          f"{'loop res (m)':>14}")
    out: dict[str, Any] = {}
    for (name, _), run in runs.items():
        out[name] = run.to_dict(t_settle=min(args.settle, args.duration))
        m = out[name]["metrics"]
        print(f"{name:<14}{m['max_position_error_after_settle_m']:>13.3e}"
              f"{m['max_orientation_error_after_settle_rad']:>15.3e}{m['final_position_error_m']:>15.3e}"
              f"{max(m['peak_force_N']):>14.4g}{m['loop_residual_m']:>14.1e}")
    if args.json:
        wrote(write_json(args.json, {"robot": plant.name, "platform_mass_factor": factor,
                                     "reference": repr(reference), "omega": args.omega, "simulator": args.simulator,
                                     "results": out}))
    if args.plot:
        wrote(plot_tracking(runs, args.plot, title=f"pgk6: platform tracking, {args.simulator} simulator"))
    if args.html:
        from toolkit.visualization import animate

        run = next(iter(runs.values()))
        stride = max(1, int(round(1.0 / (30.0 * args.dt))))  # about 30 frames per second
        t, q_p = run.result.t[::stride], run.result.q[::stride]
        wrote(animate(plant.tree, t, plant.tree_configurations(q_p), args.html))
        print(f"  (animation of {run.result.controller})")
    return 0


def cmd_generate(args: argparse.Namespace) -> int:
    from toolkit.pgk6 import generate

    if args.out is not None:
        check_output_dir(f"--out {args.out}", args.out)
    for path in generate(args.geometry, args.out):
        wrote(path)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    from toolkit.pgk6.control import PLATFORM_CONTROLLERS
    from toolkit.pgk6.geometry import default_geometry_path

    pgk6 = add_command(sub, "pgk6", help="the 6-PGK parallel robot: inverse kinematics, platform tracking, URDF")
    cmds = pgk6.add_subparsers(dest="pgk6_command", required=True, parser_class=type(pgk6))

    p = add_command(cmds, "ik", help="slider positions for a platform pose (closed form)")
    p.add_argument("--pose", type=float, nargs=6, required=True, metavar=("X", "Y", "Z", "YAW", "PITCH", "ROLL"),
                   help="platform position (m) and yaw-pitch-roll (rad; degrees with --degrees)")
    p.add_argument("--degrees", action="store_true", help="the pose's angles are in degrees")
    p.add_argument("--json", metavar="FILE", help="also write q_a, J_a and cond(J_a) to FILE")
    p.set_defaults(func=cmd_ik)

    p = add_command(cmds, "track", help="track a circle-plus-tilt platform trajectory with the seed's laws")
    p.add_argument("--controller", choices=[*PLATFORM_CONTROLLERS, "all"], default="ctc",
                   help="ctc (seed eq. 3), low-speed (eq. 6), newton-euler (eq. 7) or all (default ctc)")
    add_mismatch(p, "seed: platform mass +20 %%; F: platform mass x (1 + F)")
    p.add_argument("--omega", type=positive_float, default=10.0, help="critically damped error frequency (rad/s, default 10)")
    p.add_argument("--duration", type=positive_float, default=5.0, help="simulated time (s, default 5)")
    p.add_argument("--dt", type=positive_float, default=2e-3, help="control period (s, default 0.002)")
    p.add_argument("--radius", type=positive_float, default=0.05, help="circle radius (m, default 0.05)")
    p.add_argument("--tilt-deg", type=float, default=5.0, help="tilt amplitude (degrees, default 5)")
    p.add_argument("--period", type=positive_float, default=5.0, help="period of the circle (s, default 5)")
    p.add_argument("--initial-error", type=float, default=0.01, help="start position error (m, default 0.01)")
    p.add_argument("--initial-error-deg", type=float, default=1.0, help="start angle error (degrees, default 1)")
    p.add_argument("--settle", type=nonnegative_float, default=2.0, help="report the errors after this time (s, default 2)")
    p.add_argument("--simulator", choices=["reduced", "tree"], default="reduced",
                   help="reduced dynamics (default) or the 24-DoF tree under Pinocchio's constraint dynamics")
    p.add_argument("--force-limit", action="store_true", help="clip the actuator forces to the URDF's effort limits")
    add_outputs(p, "the runs (the animation: the first)")
    p.set_defaults(func=cmd_track)

    p = add_command(cmds, "generate", help="write the 6-PGK's URDF and side data from its geometry file")
    p.add_argument("--geometry", default=None, help=f"geometry TOML (default: {default_geometry_path()})")
    p.add_argument("--out", default=None, help="output folder (default: the bundled urdf/ folder)")
    p.set_defaults(func=cmd_generate)
