"""``pinmpc robots``, ``pinmpc dynamics`` and ``pinmpc simulate``."""

from __future__ import annotations

import argparse

import numpy as np

from mpc.formulation.model import check_state_magnitude
from toolkit import dynamics
from toolkit.results import write_json
from toolkit.robot import available_robots, load_robot
from toolkit.validation import MAX_PERIODS, as_vector, check_count

from .common import (
    add_command,
    add_lock_joints,
    add_outputs,
    at_most,
    check_outputs,
    floats,
    locked_joints,
    positive_float,
    wrote,
)

__all__ = ["MAX_SIMULATED_TIME", "cmd_dynamics", "cmd_robots", "cmd_simulate", "register"]

#: Longest free motion ``simulate`` integrates (s): an hour of motion at the adaptive
#: integrator's tolerance is far more steps than any animation or plot of it shows.
MAX_SIMULATED_TIME = 3600.0


def cmd_robots(args: argparse.Namespace) -> int:
    names = available_robots()
    print("bundled:")
    for n in names["bundled"]:
        print(f"  {n}")
    print("example-robot-data:")
    for n in names["example-robot-data"]:
        print(f"  {n}")
    return 0


def _state(args: argparse.Namespace, robot) -> tuple[np.ndarray, np.ndarray]:
    q = as_vector(robot.neutral() if args.q is None else args.q, robot.nq, "--q")
    v = as_vector(np.zeros(robot.nv) if args.v is None else args.v, robot.nv, "--v")
    return check_state_magnitude(q, "--q"), check_state_magnitude(v, "--v")


def cmd_dynamics(args: argparse.Namespace) -> int:
    check_outputs(args)
    robot = load_robot(args.robot, locked_joints=locked_joints(args, args.robot))
    q, v = _state(args, robot)
    M = dynamics.mass_matrix(robot, q)
    Cv = dynamics.coriolis_matrix(robot, q, v) @ v
    G = dynamics.gravity(robot, q)
    np.set_printoptions(precision=6, suppress=True, linewidth=120)
    print(f"robot {robot.name}: nq={robot.nq}, nv={robot.nv}")
    print(f"q = {q}")
    print(f"v = {v}")
    print(f"M(q) =\n{M}")
    print(f"C(q, v) v = {Cv}")
    print(f"G(q) = {G}")
    if args.json:
        wrote(write_json(args.json, {"robot": robot.name, "q": q, "v": v, "M": M, "Cv": Cv, "G": G}))
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    from toolkit.integrators import simulate

    check_outputs(args)
    robot = load_robot(args.robot, locked_joints=locked_joints(args, args.robot))
    q0, v0 = _state(args, robot)
    x0 = np.concatenate([q0, v0])
    tau = np.zeros(robot.nv)
    with np.errstate(over="ignore"):
        count = float(np.round(args.duration * args.fps)) + 1.0
    # Each frame holds its time, the state, the state split in q and v, and the energy.
    frames = max(2, check_count(count, MAX_PERIODS, f"--duration {args.duration:g} s at --fps {args.fps:g} in "
                                "frames", bytes_each=8.0 * (2 + 4 * robot.nv), advice="lower --fps or --duration"))
    t_eval = np.linspace(0.0, args.duration, frames)
    traj = simulate(lambda t, x: dynamics.state_derivative(robot, x, tau), x0, args.duration, t_eval=t_eval,
                    rtol=1e-9, atol=1e-9)
    q, v = traj.x[:, : robot.nq], traj.x[:, robot.nq:]
    E = np.array([dynamics.kinetic_energy(robot, qi, vi) + dynamics.potential_energy(robot, qi) for qi, vi in zip(q, v)])
    print(f"free motion of {robot.name} (zero torque) for {args.duration} s from q0 = {q0}")
    print(f"q(T) = {q[-1]}, energy drift {E.max() - E.min():.3e} J")
    if args.json:
        wrote(write_json(args.json, {"robot": robot.name, "t": traj.t, "q": q, "v": v, "energy_J": E,
                                     "energy_drift_J": float(E.max() - E.min())}))
    if args.plot:
        from mpc.control.plotting import plot_free_motion

        wrote(plot_free_motion(traj.t, traj.x, E, args.plot,
                               title=f"{robot.name}: free motion (zero torque), energy drift {E.max() - E.min():.1e} J"))
    if args.html:
        from toolkit.visualization import animate

        wrote(animate(robot, traj.t, q, args.html))
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = add_command(sub, "robots", help="list the loadable robots")
    p.set_defaults(func=cmd_robots)

    p = add_command(sub, "dynamics", help="print M(q), C(q, v) v and G(q)")
    p.add_argument("robot", help="robot name (see `pinmpc robots`) or path to a URDF")
    add_lock_joints(p)
    p.add_argument("--q", type=floats, help="configuration, e.g. '-5 -4' (default: neutral)")
    p.add_argument("--v", type=floats, help="velocity (default: zero)")
    p.add_argument("--json", metavar="FILE", help="also write the numbers to FILE")
    p.set_defaults(func=cmd_dynamics)

    p = add_command(sub, "simulate", help="simulate free motion (zero torque) and animate it")
    p.add_argument("robot", help="robot name or URDF path (nq == nv)")
    add_lock_joints(p)
    p.add_argument("--q", type=floats, help="initial configuration (default: neutral)")
    p.add_argument("--v", type=floats, help="initial velocity (default: zero)")
    p.add_argument("--duration", type=at_most(positive_float, MAX_SIMULATED_TIME, "s of free motion"), default=2.0,
                   help="seconds (default 2)")
    p.add_argument("--fps", type=positive_float, default=30.0, help="frames per second of the output (default 30)")
    add_outputs(p, "the motion")
    p.set_defaults(func=cmd_simulate)
