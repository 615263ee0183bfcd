r"""An independent simulator as plant: the robot and its scene in MuJoCo, with its contacts counted.

:class:`MujocoPlant` implements :class:`~toolkit.protocols.PlantProtocol` like
:class:`toolkit.plant.Plant` (``y = plant.make_step(u)`` holds the torque u over one
sampling period dt, then measures y = x + noise), but integrates with MuJoCo instead of
Pinocchio's ABA:

    M(q) q̈ + C(q, q̇) q̇ + G(q) = u − F_v q̇ − f_s + Jᵀ f_c,

where f_s is MuJoCo's friction loss (the constraint form of Coulomb friction F_s sgn q̇)
and f_c the contact forces, integrated with ``substeps`` = ⌈dt / timestep⌉ steps of
h = dt / substeps (MuJoCo's RK4 by default) while u is held (zero-order hold).

The MuJoCo model is built from the robot's own URDF (:func:`mujoco_urdf`: visuals dropped,
collision mesh paths made absolute, joints the robot's model has locked made fixed) and
then given the robot's Pinocchio numbers, so that both simulate the same rigid bodies:
each joint's body mass, centre of mass and inertia (locked and fixed links merged, as
Pinocchio merges them), the armature of the side data (rotor inertia k_r² I_m), the
world's gravity, and no damping, friction loss or joint-limit constraint beyond what the
plant is given (Pinocchio's ABA ignores the URDF's damping, so MuJoCo must too). Joints
are matched by name; M(q) and G(q) are compared with Pinocchio's when the plant is built.

The scene's obstacles (:mod:`mpc.world.scene`) are MuJoCo geoms: static ones on the world
body, moving ones on mocap bodies placed at each internal step by their motion
(:meth:`~mpc.world.scene.Obstacle.positions`). A half-space is a plane, a box, capsule or
cylinder its MuJoCo namesake (MuJoCo collides meshes by their convex hulls).

Contacts: robot-obstacle pairs are every robot geom with every obstacle geom (MuJoCo's
contype/conaffinity bits; obstacles never collide with each other); self pairs are the
robot's geoms on different bodies that are neither one body nor a body and its parent
(MuJoCo's adjacency, the world body included), minus the SRDF's ``disable_collisions``
link pairs. Every internal step's contacts are read from ``data.contact``; per sampling
period each pair in contact gives one :class:`Contact` (its deepest penetration and
when) in :attr:`MujocoPlant.contacts`. Contacts exert MuJoCo's contact forces: a plan
driven into a box stops at the box.
"""

from __future__ import annotations

import logging
import math
import xml.etree.ElementTree as ET
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from mpc.exceptions import ProblemError
from mpc.world.collision_model import find_srdf, srdf_disabled_pairs
from mpc.world.scene import Box, Capsule, Cylinder, HalfSpace, Obstacle, Scene, Sphere
from toolkit.dynamics import JointFriction
from toolkit.robot import Robot
from toolkit.validation import as_int, as_per_component, as_positive, as_vector

__all__ = ["DEFAULT_TIMESTEP", "INTEGRATORS", "MODEL_TOLERANCE", "Contact", "MujocoPlant", "import_mujoco",
           "mujoco_urdf"]

logger = logging.getLogger(__name__)

#: Largest internal step (s): MuJoCo's contacts are stiff, and RK4's free-motion error
#: (h⁴) at this step is below that of toolkit's plant at its default substeps.
DEFAULT_TIMESTEP = 1e-3
#: MuJoCo's integrators by the names a plant takes.
INTEGRATORS = ("rk4", "euler", "implicitfast", "implicit")
#: Relative difference of M(q) and G(q) between MuJoCo and Pinocchio above which the models
#: are different robots (both compute in float64 from the same numbers).
MODEL_TOLERANCE = 1e-8
#: Mesh formats MuJoCo compiles.
_MESH_FORMATS = (".stl", ".obj", ".msh")
#: Contact bits: robot geoms collide with obstacle geoms, never obstacles with each other;
#: self pairs are explicit.
_ROBOT_BITS = dict(contype=2, conaffinity=1)
_OBSTACLE_BITS = dict(contype=1, conaffinity=2)
_OBSTACLE_PREFIX = "obstacle:"


def import_mujoco() -> Any:
    """The ``mujoco`` module, or ProblemError saying how to install it."""
    try:
        import mujoco
    except ImportError:
        raise ProblemError("the MuJoCo plant needs the mujoco package: pip install mujoco==4.0.0") from None
    return mujoco


# -- the URDF as MuJoCo reads it ---------------------------------------------------------------
def _mesh_file(filename: str, robot: Robot, link: str) -> str:
    """The absolute path of a URDF mesh (``package://``, ``file://`` or relative to the URDF)."""
    if filename.startswith("package://"):
        rest = filename[len("package://"):]
        candidates = [Path(d) / rest for d in robot.package_dirs]
    else:
        path = Path(filename.removeprefix("file://"))
        candidates = [path if path.is_absolute() else robot.urdf_path.parent / path]
    found = next((c for c in candidates if c.is_file()), None)
    if found is None:
        raise ProblemError(f"{robot.urdf_path}: link '{link}': collision mesh {filename} not found (looked in "
                           f"{', '.join(str(c.parent) for c in candidates)})")
    if found.suffix.lower() not in _MESH_FORMATS:
        raise ProblemError(f"{robot.urdf_path}: link '{link}': collision mesh {found.name} is not one MuJoCo reads "
                           f"({', '.join(_MESH_FORMATS)})")
    return str(found.resolve())


def mujoco_urdf(robot: Robot) -> str:
    """The text of ``robot``'s URDF as MuJoCo compiles it: no visual elements (MuJoCo reads
    neither ``.dae`` meshes nor ``package://`` paths), every collision mesh by absolute path,
    and the joints that ``robot.model`` has locked (a reduced model) made fixed at their
    neutral position, 0."""
    try:
        root = ET.parse(robot.urdf_path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise ProblemError(f"{robot.urdf_path}: cannot read the URDF ({exc})") from None
    for link in root.findall("link"):
        for visual in link.findall("visual"):
            link.remove(visual)
        for mesh in link.iter("mesh"):
            mesh.set("filename", _mesh_file(mesh.get("filename", ""), robot, link.get("name", "")))
    for joint in root.findall("joint"):
        if joint.get("type") != "fixed" and not robot.model.existJointName(joint.get("name", "")):
            joint.set("type", "fixed")
    return ET.tostring(root, encoding="unicode")


# -- contacts -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Contact:
    """A pair in contact during one sampling period.

    Attributes:
        step: the period k (the state after reset: 0; make_step k covers (t_{k-1}, t_k]).
        time: when its penetration was deepest (s).
        first, second: the robot link (URDF name) and the obstacle, or two robot links.
        depth: the deepest penetration in the period (m, ≥ 0; MuJoCo's −dist).
        kind: ``"obstacle"`` or ``"self"``.
    """

    step: int
    time: float
    first: str
    second: str
    depth: float
    kind: str

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _moving_bodies(spec: Any, links: dict[str, str]) -> dict[str, tuple[str, str]]:
    """For each robot geom of ``links``: (the body MuJoCo merges its link into, that body's
    parent), by body name; a jointless body is merged into its parent, the base into the
    world (whose parent is itself)."""
    def moving(body: Any) -> Any:
        while body.name != "world" and not list(body.joints):
            body = body.parent
        return body

    owner = {}
    for body in spec.bodies:
        for geom in body.geoms:
            if geom.name in links:
                mover = moving(body)
                owner[geom.name] = (mover.name, mover.name if mover.name == "world" else moving(mover.parent).name)
    return owner


# -- the plant ----------------------------------------------------------------------------------
class MujocoPlant:
    """A robot and its scene simulated by MuJoCo between sampling instants.

    Args:
        robot: the true model (a fixed-base robot, nq = nv; its URDF gives the geometry).
        dt: sampling period (s).
        scene: the obstacles (None: none).
        timestep: largest internal step (s); the period is cut into ⌈dt / timestep⌉ equal steps.
        integrator: MuJoCo's integrator, one of :data:`INTEGRATORS`.
        friction: joint friction: viscous F_v as MuJoCo's damping, Coulomb F_s as its friction loss.
        noise_std: standard deviation of Gaussian noise on the measured state, scalar or per
            component (rad, rad/s); None = exact measurements.
        seed: seed of the noise generator.
        self_collision: whether the robot's own links collide (and are counted).
        joint_limits: whether MuJoCo enforces the URDF's position limits (toolkit's plant does not).

    Attributes:
        model, data: MuJoCo's ``MjModel`` and ``MjData``.
        substeps: internal steps per period.
        contacts: the :class:`Contact` of every pair in contact, per period, since :meth:`reset`.
        t: the time (s).
    """

    def __init__(self, robot: Robot, dt: float, *, scene: Scene | None = None, timestep: float = DEFAULT_TIMESTEP,
                 integrator: str = "rk4", friction: JointFriction | None = None,
                 noise_std: float | Any = None, seed: int | None = None, self_collision: bool = True,
                 joint_limits: bool = False) -> None:
        self._mj = import_mujoco()
        if not isinstance(robot, Robot):
            raise ProblemError(f"MujocoPlant.robot must be a toolkit.robot.Robot, got {type(robot).__name__}")
        if robot.free_flyer or robot.nq != robot.nv:
            raise ProblemError(f"MujocoPlant: robot '{robot.name}' must have a fixed base with nq = nv (joints "
                               f"{', '.join(robot.non_vector_joints) or 'free flyer'})")
        if integrator not in INTEGRATORS:
            raise ProblemError(f"MujocoPlant.integrator must be one of {', '.join(INTEGRATORS)}, got {integrator!r}")
        if scene is not None and not isinstance(scene, Scene):
            raise ProblemError(f"MujocoPlant.scene must be a mpc.world.Scene, got {type(scene).__name__}")
        if friction is not None and not isinstance(friction, JointFriction):
            raise ProblemError(f"MujocoPlant.friction must be a toolkit.dynamics.JointFriction, got "
                               f"{type(friction).__name__}")
        self.robot, self.scene = robot, scene if scene is not None else Scene()
        self.dt = as_positive(dt, "MujocoPlant.dt (s)", error=ProblemError)
        self.timestep = as_positive(timestep, "MujocoPlant.timestep (s)", error=ProblemError)
        self.substeps = max(1, math.ceil(self.dt / self.timestep - 1e-9))
        self.integrator, self.friction = integrator, friction
        self.self_collision, self.joint_limits = bool(self_collision), bool(joint_limits)
        nx = 2 * robot.nv
        self._std = None
        if noise_std is not None:
            std = as_per_component(noise_std, nx, "MujocoPlant.noise_std (rad, rad/s)", error=ProblemError)
            if np.any(std < 0):
                raise ProblemError(f"MujocoPlant.noise_std must be >= 0, got {noise_std}")
            self._std = std
        self._rng = np.random.default_rng(None if seed is None else as_int(seed, "MujocoPlant.seed", minimum=0,
                                                                           error=ProblemError))
        self.model = self._build()
        self.data = self._mj.MjData(self.model)
        self._check_dynamics()
        self.contacts: list[Contact] = []
        self.t = 0.0
        self._step = 0
        self._set_state(np.zeros(nx))  # no measurement: the noise sequence starts at the first reset

    # -- building ------------------------------------------------------------------------------
    def _build(self) -> Any:
        mj, robot = self._mj, self.robot
        try:
            spec = mj.MjSpec.from_string(mujoco_urdf(robot))
        except ValueError as exc:
            raise ProblemError(f"{robot.urdf_path}: MuJoCo cannot read the URDF ({exc})") from None
        spec.modelname = robot.name
        spec.option.timestep = self.dt / self.substeps
        spec.option.integrator = getattr(mj.mjtIntegrator, f"mjINT_{self.integrator.upper()}")
        spec.option.gravity = np.asarray(robot.model.gravity.linear, dtype=np.float64)
        self._links = self._name_robot_geoms(spec)
        self._moving = [o for o in self.scene if o.moving]
        for o in self.scene:
            self._add_obstacle(spec, o)
        owner = _moving_bodies(spec, self._links)
        pairs = self._self_pairs(owner) if self.self_collision else []
        # MuJoCo never collides two bodies without joints: the base's links and a mocap body.
        pairs += [(geom, _OBSTACLE_PREFIX + o.name) for geom, (body, _) in owner.items() if body == "world"
                  for o in self._moving]
        for first, second in pairs:
            spec.add_pair(geomname1=first, geomname2=second)
        try:
            model = spec.compile()
        except ValueError as exc:
            raise ProblemError(f"{robot.urdf_path}: MuJoCo cannot compile the robot ({exc})") from None
        self._map_joints(model)
        self._set_dynamics(model)
        self._mocap = [(int(model.body(_OBSTACLE_PREFIX + o.name).mocapid[0]), o) for o in self._moving]
        return model

    def _name_robot_geoms(self, spec: Any) -> dict[str, str]:
        """Name each robot geom after its URDF link (``link``, or ``link[k]`` for several) and
        give it the robot's contact bits; returns geom name -> link."""
        links = {}
        for body in spec.bodies:
            geoms = list(body.geoms)
            for k, geom in enumerate(geoms):
                geom.name = body.name if len(geoms) == 1 else f"{body.name}[{k}]"
                geom.contype, geom.conaffinity = _ROBOT_BITS["contype"], _ROBOT_BITS["conaffinity"]
                links[geom.name] = body.name
        return links

    def _add_obstacle(self, spec: Any, o: Obstacle) -> None:
        mj = self._mj
        quat = np.zeros(4)
        mj.mju_mat2Quat(quat, np.ascontiguousarray(o.rotation).reshape(-1))
        if isinstance(o, Sphere):
            kind, size = mj.mjtGeom.mjGEOM_SPHERE, [o.radius, 0.0, 0.0]
        elif isinstance(o, Box):
            kind, size = mj.mjtGeom.mjGEOM_BOX, list(o.half_size)
        elif isinstance(o, (Capsule, Cylinder)):
            kind = mj.mjtGeom.mjGEOM_CAPSULE if isinstance(o, Capsule) else mj.mjtGeom.mjGEOM_CYLINDER
            size = [o.radius, 0.5 * o.length, 0.0]
        elif isinstance(o, HalfSpace):
            kind, size = mj.mjtGeom.mjGEOM_PLANE, [0.0, 0.0, 1.0]
        else:
            raise ProblemError(f"obstacle '{o.name}': no MuJoCo geom for a {type(o).__name__}")
        name = _OBSTACLE_PREFIX + o.name
        if o.moving:
            if isinstance(o, HalfSpace):
                raise ProblemError(f"obstacle '{o.name}': MuJoCo's planes cannot move; give a large box instead")
            body = spec.worldbody.add_body(name=name, mocap=True, pos=o.position, quat=quat)
            body.add_geom(name=name, type=kind, size=size, **_OBSTACLE_BITS)
        else:
            spec.worldbody.add_geom(name=name, type=kind, size=size, pos=o.position, quat=quat, **_OBSTACLE_BITS)

    def _self_pairs(self, owner: dict[str, tuple[str, str]]) -> list[tuple[str, str]]:
        """The robot geom pairs that may collide: on bodies that are neither the same nor a
        body and its parent once fixed links are merged, minus the SRDF's disabled links."""
        srdf = find_srdf(self.robot.urdf_path)
        disabled = srdf_disabled_pairs(srdf) if srdf is not None else set()
        names = list(owner)
        pairs = []
        for i, first in enumerate(names):
            for second in names[i + 1:]:
                (a, a_parent), (b, b_parent) = owner[first], owner[second]
                adjacent = a == b or a_parent == b or b_parent == a
                if not adjacent and frozenset((self._links[first], self._links[second])) not in disabled:
                    pairs.append((first, second))
        return pairs

    def _map_joints(self, model: Any) -> None:
        """Index maps from the robot's (Pinocchio's) q and v to MuJoCo's qpos and qvel, by joint name."""
        mj, pm = self._mj, self.robot.model
        names = {mj.mj_id2name(model, mj.mjtObj.mjOBJ_JOINT, j): j for j in range(model.njnt)}
        qidx, vidx = np.zeros(pm.nq, dtype=np.intp), np.zeros(pm.nv, dtype=np.intp)
        self._joint_ids = []
        for j in range(1, pm.njoints):
            name = pm.names[j]
            if name not in names or pm.nvs[j] != 1:
                raise ProblemError(f"MuJoCo's model of '{self.robot.name}' has no 1-DoF joint '{name}' "
                                   f"(MuJoCo's joints: {', '.join(names) or 'none'})")
            jid = names.pop(name)
            qidx[pm.idx_qs[j]], vidx[pm.idx_vs[j]] = model.jnt_qposadr[jid], model.jnt_dofadr[jid]
            self._joint_ids.append(jid)
        if names:
            raise ProblemError(f"MuJoCo's model of '{self.robot.name}' has joints its model lacks: {', '.join(names)}")
        self._qidx, self._vidx = qidx, vidx
        self._robot_bodies = {model.jnt_bodyid[j] for j in self._joint_ids}
        jointless = [mj.mj_id2name(model, mj.mjtObj.mjOBJ_BODY, b) for b in range(1, model.nbody)
                     if b not in self._robot_bodies and not model.body_mocapid[b] >= 0]
        if jointless:
            raise ProblemError(f"MuJoCo kept bodies without a joint in '{self.robot.name}': {', '.join(jointless)}")

    def _set_dynamics(self, model: Any) -> None:
        """The robot's Pinocchio numbers on MuJoCo's bodies and joints."""
        mj, pm, nv = self._mj, self.robot.model, self.robot.nv
        for j, jid in zip(range(1, pm.njoints), self._joint_ids):
            inertia, b = pm.inertias[j], model.jnt_bodyid[jid]
            moments, axes = np.linalg.eigh(np.asarray(inertia.inertia, dtype=np.float64))
            if np.linalg.det(axes) < 0:
                axes[:, 0] = -axes[:, 0]
            quat = np.zeros(4)
            mj.mju_mat2Quat(quat, np.ascontiguousarray(axes).reshape(-1))
            model.body_mass[b] = float(inertia.mass)
            model.body_ipos[b] = np.asarray(inertia.lever, dtype=np.float64)
            model.body_iquat[b] = quat
            model.body_inertia[b] = np.maximum(moments, 0.0)
        friction = self.friction or JointFriction()
        model.dof_armature[self._vidx] = np.asarray(pm.armature, dtype=np.float64)
        model.dof_damping[self._vidx] = as_per_component(friction.viscous, nv, "friction.viscous (N m s/rad)")
        model.dof_frictionloss[self._vidx] = as_per_component(friction.coulomb, nv, "friction.coulomb (N m)")
        model.jnt_limited[self._joint_ids] = self.joint_limits
        mj.mj_setConst(model, mj.MjData(model))

    def _check_dynamics(self) -> None:
        """M(q) and G(q) against Pinocchio's at the neutral and at a random configuration."""
        robot = self.robot
        for q in (robot.neutral(), robot.random_configuration(np.random.default_rng(0))):
            M, G = self.mass_matrix(q), self.gravity(q)
            M_pin = np.asarray(pin.crba(robot.model, robot.data, q))
            M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T
            G_pin = np.asarray(pin.computeGeneralizedGravity(robot.model, robot.data, q))
            for what, a, b in (("M(q)", M, M_pin), ("G(q)", G, G_pin)):
                gap = float(np.max(np.abs(a - b), initial=0.0))
                if gap > MODEL_TOLERANCE * max(1.0, float(np.max(np.abs(b), initial=0.0))):
                    raise ProblemError(f"MuJoCo's model of '{robot.name}' differs from its Pinocchio model: {what} "
                                       f"by {gap:.3g} at q = {np.round(q, 4).tolist()}")

    # -- dynamics at a configuration (the tests compare them with Pinocchio's) --------------------
    def _at(self, q: Any, v: Any = None) -> Any:
        data = self._mj.MjData(self.model)
        data.qpos[self._qidx] = as_vector(q, self.robot.nq, "q", error=ProblemError)
        if v is not None:
            data.qvel[self._vidx] = as_vector(v, self.robot.nv, "v", error=ProblemError)
        self._mj.mj_forward(self.model, data)
        return data

    def mass_matrix(self, q: Any) -> np.ndarray:
        """MuJoCo's M(q) (nv, nv), armature included, in the robot's joint order."""
        data = self._at(q)
        M = np.zeros((self.model.nv, self.model.nv))
        self._mj.mj_fullM(self.model, data, M)
        return M[np.ix_(self._vidx, self._vidx)]

    def gravity(self, q: Any) -> np.ndarray:
        """MuJoCo's G(q) (nv,): its bias force at zero velocity."""
        return np.array(self._at(q).qfrc_bias[self._vidx])

    def bias(self, q: Any, v: Any) -> np.ndarray:
        """MuJoCo's C(q, q̇) q̇ + G(q) (nv,)."""
        return np.array(self._at(q, v).qfrc_bias[self._vidx])

    # -- the plant protocol -----------------------------------------------------------------------
    @property
    def x(self) -> np.ndarray:
        """The true state (q, q̇) (2 nv,), rad and rad/s, in the robot's joint order."""
        return np.concatenate([self.data.qpos[self._qidx], self.data.qvel[self._vidx]])

    def reset(self, x0: Any) -> np.ndarray:
        """Set the true state, time 0 and no contacts; returns the (noisy) measurement. The
        contacts of the initial state are recorded as step 0."""
        self._set_state(as_vector(x0, 2 * self.robot.nv, "x0"))
        return self.measure()

    def _set_state(self, x0: np.ndarray) -> None:
        n = self.robot.nv
        mj, data = self._mj, self.data
        mj.mj_resetData(self.model, data)
        data.qpos[self._qidx], data.qvel[self._vidx] = x0[:n], x0[n:]
        self.t, self._step, self.contacts = 0.0, 0, []
        self._place_obstacles(0.0)
        mj.mj_forward(self.model, data)
        deepest: dict[tuple[str, str, str], tuple[float, float]] = {}
        self._record(deepest, 0.0)
        self._flush(deepest)

    def make_step(self, u: Any) -> np.ndarray:
        """Apply ``u`` (N m) for one period; returns the measurement of the new state. A
        state MuJoCo finds unstable (it would reset the simulation) becomes NaN."""
        mj, model, data = self._mj, self.model, self.data
        data.qfrc_applied[self._vidx] = as_vector(u, self.robot.nv, "u")
        self._step += 1
        h, t0 = self.dt / self.substeps, self.t
        warnings = self._warnings()
        deepest: dict[tuple[str, str, str], tuple[float, float]] = {}
        for i in range(self.substeps):
            self._place_obstacles(t0 + i * h)
            mj.mj_step(model, data)
            if i > 0:  # mj_step found the contacts of the state it started from, at t0 + i h
                self._record(deepest, t0 + i * h)
        self.t = t0 + self.dt
        data.time = self.t
        self._place_obstacles(self.t)
        mj.mj_forward(model, data)
        self._record(deepest, self.t)
        self._flush(deepest)
        if self._warnings() != warnings:
            data.qpos[:], data.qvel[:] = np.nan, np.nan
        return self.measure()

    def measure(self) -> np.ndarray:
        """y = x + noise (the exact state without ``noise_std``)."""
        x = self.x
        return x if self._std is None else x + self._rng.normal(0.0, self._std)

    # -- contacts and obstacles -------------------------------------------------------------------
    def _warnings(self) -> tuple[int, ...]:
        mj = self._mj
        return tuple(int(self.data.warning[w].number) for w in (mj.mjtWarning.mjWARN_BADQACC,
                                                                   mj.mjtWarning.mjWARN_BADQPOS,
                                                                   mj.mjtWarning.mjWARN_BADQVEL))

    def _place_obstacles(self, t: float) -> None:
        for mocap, o in self._mocap:
            self.data.mocap_pos[mocap] = o.positions([t])[0]

    def _record(self, deepest: dict, t: float) -> None:
        """Keep the deepest penetration of each pair in ``data.contact`` (at time t) in ``deepest``."""
        ncon = self.data.ncon
        if not ncon:
            return
        for (g1, g2), dist in zip(self.data.contact.geom[:ncon], self.data.contact.dist[:ncon]):
            first, second = (self._geom_label(g) for g in (g1, g2))
            kind = "obstacle" if first[1] or second[1] else "self"
            if first[1]:  # the robot first
                first, second = second, first
            key = (first[0], second[0], kind)
            depth = max(0.0, -float(dist))
            if key not in deepest or depth > deepest[key][0]:
                deepest[key] = (depth, t)

    def _geom_label(self, g: int) -> tuple[str, bool]:
        """(the URDF link or obstacle name of geom g, whether it is an obstacle)."""
        name = self.model.geom(int(g)).name
        if name.startswith(_OBSTACLE_PREFIX):
            return name[len(_OBSTACLE_PREFIX):], True
        return self._links.get(name, name), False

    def _flush(self, deepest: dict) -> None:
        """One :class:`Contact` per pair of ``deepest`` for the current period."""
        for (first, second, kind), (depth, t) in deepest.items():
            self.contacts.append(Contact(self._step, t, first, second, depth, kind))

    @property
    def contact_count(self) -> int:
        """Number of (pair, period) contacts since :meth:`reset` (0: the run was collision-free)."""
        return len(self.contacts)

    def contact_summary(self) -> dict[str, Any]:
        """Counts by kind, the first and the deepest contact (None if there were none), for a report."""
        first = self.contacts[0].to_dict() if self.contacts else None
        deepest = max(self.contacts, key=lambda c: c.depth).to_dict() if self.contacts else None
        return {"contacts": len(self.contacts), "self": sum(c.kind == "self" for c in self.contacts),
                "obstacle": sum(c.kind == "obstacle" for c in self.contacts), "first": first, "deepest": deepest}
