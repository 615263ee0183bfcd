"""The catalogue: which problems exist, and how each is posed on each system (data).

A :class:`ProblemEntry` names a problem ('rest-to-rest', 'pgk6-rest-to-rest') and maps
robot names to a :class:`Setup`: the builders of its optimal-control and MPC problems,
its controller-model errors ("mismatch"), its simulators, the frames of its animation
and its defaults. The key ``"*"`` serves any other robot (a name known to
:func:`toolkit.robot.load_robot` or a URDF path). Applications (the ``pinmpc`` command,
campaigns, notebooks) look things up here instead of branching on robot or problem names.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mpc.exceptions import ProblemError
from mpc.formulation.problem import OptimalControlProblem
from mpc.formulation.tasks import circle_trajectory
from mpc.presets.pgk6 import pgk6_mpc_problem, pgk6_problem
from mpc.presets.problems import (
    circle_problem,
    joint_space_mpc_problem,
    joint_space_problem,
    reach_mpc_problem,
    reach_problem,
    seed_mpc_problem,
    seed_problem,
)
from mpc.presets.seed import mismatched_arm
from toolkit.pgk6 import load_pgk6
from toolkit.pgk6.plant import ReducedPlant, TreePlant
from toolkit.plant import Plant
from toolkit.robot import Robot, load_robot
from toolkit.simulation import mismatched_robot

__all__ = ["CATALOGUE", "CIRCLE", "JOINT_SPACE", "JOINT_SPACE_SIMULATORS", "PGK6_MASS_FACTOR", "PLANT_SUBSTEPS",
           "PLATFORM", "PLATFORM_MISMATCHES", "REACH", "ROBUST_ARM_SETTINGS", "SEED_ARM", "TREE_MAX_STEP",
           "ProblemEntry", "Setup", "platform_mass_factor", "problem_entry"]

#: A controller-model error: a named preset of the system, or a relative factor F.
Mismatch = str | float

#: Closed-loop plants of a joint-space robot: fine RK4 of Pinocchio's ABA.
PLANT_SUBSTEPS = 20
#: The plants of a joint-space robot: fine RK4 of Pinocchio's ABA (the default), or MuJoCo
#: with the scene's obstacles and its contacts counted (:mod:`mpc.world.mujoco_plant`).
JOINT_SPACE_SIMULATORS = ("rk4", "mujoco")


@dataclass(frozen=True)
class Setup:
    """How one problem is posed on one kind of system.

    Attributes:
        load: name (or URDF path) -> the system (a Robot, a parallel robot, ...); with
            ``locked_joints=`` too where :attr:`locks_joints`.
        ocp: (system, objective name, **overrides) -> the optimal-control problem.
        mpc: an MPC preset, (system, *, horizon=T (s), sampling=Δt (s), **overrides) -> the
            MPC's prediction problem, N = T / Δt intervals of Δt (overrides: x0, xf, u_max, a
            frame target, and seed_settings where :attr:`seed_settings` says so).
        positions: system -> its number of positions (the length of a configuration).
        mismatch: (system, spec) -> the controller's (wrong) model of the system; spec is a
            preset name of :attr:`mismatch_presets` or a relative factor F.
        plant: (system, dt (s), simulator, noise_std (rad) or None, seed) -> a plant; a
            joint-space robot's also takes ``scene=`` (the MuJoCo plant's obstacles).
        frames: (system, states X (K, nx)) -> (robot to animate, its configurations (K, nq)).
        horizon, sampling, duration: MPC defaults (s).
        simulators: plant choices, the first the default.
        mismatch_presets: named controller-model errors, with what they mean.
        seed_settings: whether the seed's MPC settings exist for this system.
        noise: whether the plant offers measurement noise.
        plot_labels: the four (x, y) axis labels of the trajectory plots (None: a joint-space
            arm's, rad and N m).
        cartesian: whether the problem takes a frame target (position, rotation, frame).
        reference: (MPC problem, duration (s), radius (m), period (s)) -> the reference
            trajectory the controller tracks (None: the problem's set point).
        locks_joints: whether :attr:`load` takes ``locked_joints`` (joints fixed out of the
            model, :func:`toolkit.robot.load_robot`).
    """

    load: Callable[[str], Any]
    ocp: Callable[..., OptimalControlProblem]
    mpc: Callable[..., OptimalControlProblem]
    mismatch: Callable[[Any, Mismatch], Any]
    plant: Callable[..., Any]
    frames: Callable[[Any, np.ndarray], tuple[Robot, np.ndarray]]
    positions: Callable[[Any], int]
    horizon: float
    sampling: float
    duration: float
    simulators: tuple[str, ...] = ("rk4",)
    mismatch_presets: Mapping[str, str] = field(default_factory=dict)
    seed_settings: bool = False
    noise: bool = True
    plot_labels: tuple[tuple[str, str], ...] | None = None
    cartesian: bool = False
    reference: Callable[..., Any] | None = None
    locks_joints: bool = True

    def default_system(self, robot: str) -> tuple[Any, OptimalControlProblem]:
        """The system named ``robot`` and its MPC problem at this setup's defaults (x0, x_f,
        limits, :attr:`horizon`, :attr:`sampling`)."""
        system = self.load(robot)
        return system, self.mpc(system, horizon=self.horizon, sampling=self.sampling)


@dataclass(frozen=True)
class ProblemEntry:
    """A problem of the catalogue: its name, description, setups per robot and default robot."""

    name: str
    description: str
    setups: Mapping[str, Setup]
    default_robot: str

    def setup(self, robot: str | None = None) -> tuple[str, Setup]:
        """(robot name, setup) for ``robot`` (default :attr:`default_robot`)."""
        robot = self.default_robot if robot is None else robot
        if robot in self.setups:
            return robot, self.setups[robot]
        if "*" in self.setups:
            return robot, self.setups["*"]
        raise ProblemError(f"problem '{self.name}' is defined for {', '.join(sorted(self.setups))} only, "
                           f"not for '{robot}'")


# -- joint-space robots -------------------------------------------------------------
def _scaled_robot(robot: Robot, spec: Mismatch, presets: Mapping[str, Callable[[Robot], Robot]]) -> Robot:
    if isinstance(spec, str):
        if spec not in presets:
            names = ", ".join(presets) or "none"
            raise ProblemError(f"unknown mismatch '{spec}' for {robot.name}: give a relative factor "
                               f"(e.g. 0.2) or a preset ({names})")
        return presets[spec](robot)
    return mismatched_robot(robot, float(spec))


def _seed_arm_mismatch(robot: Robot) -> Robot:
    return mismatched_arm(robot=robot)


def _joint_space_plant(robot: Robot, dt: float, simulator: str, noise_std: float | None, seed: int | None,
                       scene: Any = None) -> Any:
    n = robot.nv
    std = None if not noise_std else [float(noise_std)] * n + [0.0] * n
    if simulator == "mujoco":
        from mpc.world.mujoco_plant import MujocoPlant  # imports mujoco: only when asked for

        return MujocoPlant(robot, dt, scene=scene, noise_std=std, seed=seed)
    return Plant(robot, dt, substeps=PLANT_SUBSTEPS, noise_std=std, seed=seed)


def _robot_positions(robot: Robot) -> int:
    return robot.nv


def _joint_frames(robot: Robot, X: np.ndarray) -> tuple[Robot, np.ndarray]:
    return robot, np.asarray(X)[:, : robot.nq]


#: The arm's discretisation where the seed's misses the target on replay against fine RK4
#: (Euler for lqr and min-time, one RK4 step per interval for min-time-energy).
ROBUST_ARM_SETTINGS = {"lqr": dict(integrator="rk4"), "min-time": dict(integrator="rk4"),
                       "min-time-energy": dict(substeps=4)}


# Real work: the robust discretisation unless the seed's own settings are asked for.
def _seed_ocp(robot: Robot, objective: str, seed_settings: bool = False, **overrides: Any) -> OptimalControlProblem:
    if not seed_settings:
        overrides = {**ROBUST_ARM_SETTINGS.get(objective, {}), **overrides}
    return seed_problem(objective, robot=robot, **overrides)


# Real work: refuses a missing target; the objective is the frame task whatever its name.
def _reach_ocp(robot: Robot, objective: str, *, position: Any = None, rotation: Any = None, frame: str | None = None,
               **overrides: Any) -> OptimalControlProblem:
    if position is None:
        raise ProblemError("the reach problem needs a target position (pinmpc: --position \"X Y Z\", in m)")
    return reach_problem(robot, position, rotation, frame=frame, **overrides)


_ARM_PRESETS = {"seed": _seed_arm_mismatch}

SEED_ARM = Setup(
    load=load_robot, ocp=_seed_ocp, mpc=seed_mpc_problem,
    mismatch=lambda robot, spec: _scaled_robot(robot, spec, _ARM_PRESETS),
    plant=_joint_space_plant, frames=_joint_frames, positions=_robot_positions, horizon=1.0, sampling=0.1,
    duration=10.0, mismatch_presets={"seed": "seed 001's controller model, b1 = 180, b2 = 45 (plant: 200, 50)"},
    seed_settings=True, simulators=JOINT_SPACE_SIMULATORS)

JOINT_SPACE = Setup(
    load=load_robot, ocp=joint_space_problem, mpc=joint_space_mpc_problem,
    mismatch=lambda robot, spec: _scaled_robot(robot, spec, {}),
    plant=_joint_space_plant, frames=_joint_frames, positions=_robot_positions, horizon=1.0, sampling=0.05,
    duration=10.0, simulators=JOINT_SPACE_SIMULATORS)


REACH = Setup(
    load=load_robot, ocp=_reach_ocp, mpc=reach_mpc_problem,
    mismatch=lambda robot, spec: _scaled_robot(robot, spec, {}),
    plant=_joint_space_plant, frames=_joint_frames, positions=_robot_positions, horizon=0.5, sampling=0.05,
    duration=5.0, cartesian=True, simulators=JOINT_SPACE_SIMULATORS)


# Real work: refuses; the circle exists as an MPC problem only.
def _circle_ocp(robot: Robot, objective: str, **overrides: Any) -> OptimalControlProblem:
    raise ProblemError("the circle is a tracking MPC problem: run it with 'pinmpc mpc circle'")


# Real work: refuses a frame target (the CLI's --position / --orientation) and keeps the problem, not the circle.
def _circle_mpc(robot: Robot, **overrides: Any) -> OptimalControlProblem:
    for key in ("position", "rotation"):
        if overrides.pop(key, None) is not None:
            raise ProblemError(f"the circle starts where the frame is at x0: it takes no target {key}")
    return circle_problem(robot, **overrides)[0]


def _circle_reference(problem: OptimalControlProblem, duration: float, radius: float, period: float) -> Any:
    return circle_trajectory(problem, problem.objective.position, radius, period, duration)


CIRCLE = Setup(
    load=load_robot, ocp=_circle_ocp, mpc=_circle_mpc,
    mismatch=lambda robot, spec: _scaled_robot(robot, spec, {}),
    plant=_joint_space_plant, frames=_joint_frames, positions=_robot_positions, horizon=0.5, sampling=0.05,
    duration=4.0, cartesian=True, reference=_circle_reference, simulators=JOINT_SPACE_SIMULATORS)


# -- the 6-PGK platform -------------------------------------------------------------
#: The 6-PGK's named controller-model error: the platform 20 % heavier.
PGK6_MASS_FACTOR = 1.2
PLATFORM_MISMATCHES = {"seed": "platform mass +20 %"}


# Real work: the joint-space overrides x0 / xf / u_max as the platform's start / target / force_limit.
def _pgk6_mpc(model: Any, **overrides: Any) -> OptimalControlProblem:
    return pgk6_mpc_problem(model, **_platform_overrides(overrides))


# Real work: as _pgk6_mpc, the joint-space overrides in the platform's terms.
def _pgk6_ocp(model: Any, objective: str, **overrides: Any) -> OptimalControlProblem:
    return pgk6_problem(objective, model=model, **_platform_overrides(overrides))


def _platform_overrides(overrides: dict[str, Any]) -> dict[str, Any]:
    """x0 / xf / u_max of the command line as the platform problems' start / target / force_limit."""
    out = dict(overrides)
    for key, name in (("x0", "start"), ("xf", "target")):
        if key in out:
            out[name] = np.asarray(out.pop(key))[:6]
    if "u_max" in out:
        u = np.asarray(out.pop("u_max"), dtype=np.float64)
        if not np.allclose(u, u.flat[0]):
            raise ProblemError(f"the 6-PGK takes one force limit for its six actuators, got {u}")
        out["force_limit"] = float(u.flat[0])
    return out


def platform_mass_factor(spec: Mismatch) -> float:
    """The 6-PGK controller model's platform-mass factor of a mismatch: 'seed' (the named
    preset, +20 %) or 1 + F for a relative factor F."""
    if isinstance(spec, str):
        if spec not in PLATFORM_MISMATCHES:
            raise ProblemError(f"unknown mismatch '{spec}' for the 6-PGK: give a relative factor (e.g. 0.2) or "
                               f"{', '.join(PLATFORM_MISMATCHES)}")
        return PGK6_MASS_FACTOR
    return 1.0 + float(spec)


def _pgk6_mismatch(model: Any, spec: Mismatch) -> Any:
    return model.with_platform_mass(platform_mass_factor(spec))


#: Largest RK4 step of the 24-DoF tree plant (s): its constraint dynamics are stiff.
TREE_MAX_STEP = 2e-3


def _pgk6_plant(model: Any, dt: float, simulator: str, noise_std: float | None, seed: int | None) -> Any:
    if simulator == "tree":
        return TreePlant(model, dt, max(1, int(np.ceil(dt / TREE_MAX_STEP - 1e-9))))
    return ReducedPlant(model, dt, substeps=4)


def _pgk6_frames(model: Any, X: np.ndarray) -> tuple[Robot, np.ndarray]:
    return model.tree, model.tree_configurations(np.asarray(X)[:, :6])


PLATFORM = Setup(
    load=load_pgk6, ocp=_pgk6_ocp, mpc=_pgk6_mpc, mismatch=_pgk6_mismatch, plant=_pgk6_plant,
    frames=_pgk6_frames, positions=lambda model: 6, horizon=0.5, sampling=0.05, duration=2.0, simulators=("tree", "reduced"),
    mismatch_presets=PLATFORM_MISMATCHES, noise=False, locks_joints=False,
    plot_labels=(("t [s]", "q_p [m, rad]"), ("t [s]", "q̇_p [m/s, rad/s]"), ("t [s]", "τ_a [N]"), ("x [m]", "y [m]")))


CATALOGUE: dict[str, ProblemEntry] = {
    "rest-to-rest": ProblemEntry(
        "rest-to-rest", "joint-space rest to rest: seed 001's arm, or any fixed-base robot within its URDF limits",
        {"planar_2dof": SEED_ARM, "*": JOINT_SPACE}, default_robot="planar_2dof"),
    "reach": ProblemEntry(
        "reach", "move a frame (default: the end effector) of any fixed-base robot to a position [and orientation] "
        "and stop", {"*": REACH}, default_robot="panda"),
    "circle": ProblemEntry(
        "circle", "MPC: a frame (default: the end effector) of any fixed-base robot follows a horizontal circle "
        "that starts where it is", {"*": CIRCLE}, default_robot="panda"),
    "pgk6-rest-to-rest": ProblemEntry(
        "pgk6-rest-to-rest", "the 6-PGK parallel robot's platform, rest to rest under its actuator limits",
        {"pgk6": PLATFORM}, default_robot="pgk6"),
}


def problem_entry(name: str) -> ProblemEntry:
    """The catalogue's entry of a problem name."""
    try:
        return CATALOGUE[name]
    except KeyError:
        raise ProblemError(f"unknown problem '{name}': choose one of {', '.join(CATALOGUE)}") from None
