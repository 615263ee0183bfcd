"""Command-line commands of toolkit: ``pinmpc robots`` and ``pinmpc dynamics``.

``mpc.cli`` assembles the full ``pinmpc`` command from these and its own.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from . import dynamics
from .results import write_json
from .robot import available_robots, load_robot
from .validation import as_vector


def _floats(text: str) -> list[float]:
    try:
        return [float(t) for t in text.replace(",", " ").split()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers separated by spaces or commas, got '{text}'") from None


def cmd_robots(args: argparse.Namespace) -> int:
    names = available_robots()
    print("bundled:")
    for n in names["bundled"]:
        print(f"  {n}")
    print("example-robot-data:")
    for n in names["example-robot-data"]:
        print(f"  {n}")
    return 0


def cmd_dynamics(args: argparse.Namespace) -> int:
    robot = load_robot(args.robot)
    q = args.q if args.q is not None else robot.neutral()
    v = args.v if args.v is not None else np.zeros(robot.nv)
    M = dynamics.mass_matrix(robot, q)
    q = np.asarray(q, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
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
        write_json(args.json, {"robot": robot.name, "q": q, "v": v, "M": M, "Cv": Cv, "G": G})
        print(f"wrote {args.json}")
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    from .integrators import simulate
    from .visualization import animate

    robot = load_robot(args.robot)
    q0 = np.asarray(args.q if args.q is not None else robot.neutral(), dtype=np.float64)
    v0 = np.asarray(args.v if args.v is not None else np.zeros(robot.nv), dtype=np.float64)
    x0 = np.concatenate([as_vector(q0, robot.nq, "--q"), as_vector(v0, robot.nv, "--v")])
    tau = np.zeros(robot.nv)
    t_eval = np.linspace(0.0, args.duration, int(round(args.duration * args.fps)) + 1)
    traj = simulate(lambda t, x: dynamics.state_derivative(robot, x, tau), x0, args.duration, t_eval=t_eval,
                    rtol=1e-9, atol=1e-9)
    q = traj.x[:, : robot.nq]
    E = [dynamics.kinetic_energy(robot, x[: robot.nq], x[robot.nq :]) + dynamics.potential_energy(robot, x[: robot.nq])
         for x in traj.x]
    print(f"free motion of {robot.name} (zero torque) for {args.duration} s from q0 = {q0}")
    print(f"q(T) = {q[-1]}, energy drift {max(E) - min(E):.3e} J")
    if args.html:
        Path(args.html).parent.mkdir(parents=True, exist_ok=True)
        animate(robot, traj.t, q, args.html)
        print(f"wrote {args.html}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add toolkit's commands to the ``pinmpc`` sub-command parser."""
    p = sub.add_parser("robots", help="list the loadable robots")
    p.set_defaults(func=cmd_robots)

    p = sub.add_parser("dynamics", help="print M(q), C(q, v) v and G(q)")
    p.add_argument("robot", help="robot name (see `pinmpc robots`) or path to a URDF")
    p.add_argument("--q", type=_floats, help="configuration, e.g. '-5 -4' (default: neutral)")
    p.add_argument("--v", type=_floats, help="velocity (default: zero)")
    p.add_argument("--json", metavar="FILE", help="also write the numbers to FILE")
    p.set_defaults(func=cmd_dynamics)

    p = sub.add_parser("simulate", help="simulate free motion (zero torque) and animate it")
    p.add_argument("robot", help="robot name or URDF path (nq == nv)")
    p.add_argument("--q", type=_floats, help="initial configuration (default: neutral)")
    p.add_argument("--v", type=_floats, help="initial velocity (default: zero)")
    p.add_argument("--duration", type=float, default=2.0, help="seconds (default 2)")
    p.add_argument("--fps", type=float, default=30.0, help="animation frames per second")
    p.add_argument("--html", metavar="FILE", help="write a standalone HTML animation")
    p.set_defaults(func=cmd_simulate)
