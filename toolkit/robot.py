"""Robot models: bundled URDFs, any URDF by path, and example-robot-data robots by name.

A :class:`Robot` pairs a Pinocchio ``Model`` with where it came from. Every URDF is
checked before Pinocchio sees it: strict XML, the physical consistency of every link's
inertial numbers as written, yourdfpy's structural validation, and that every moving joint
carries some mass or inertia; the Pinocchio model is checked again after the build (rigid
body inertias, a positive-definite M(q) at the neutral configuration). Continuous joints
are loaded in their angle chart (:mod:`toolkit.continuous_joints`), so a fixed-base robot
always has nq = nv.
"""

from __future__ import annotations

import importlib.metadata
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

from .continuous_joints import (
    angle_chart_model,
    chart_configuration,
    manifold_configuration,
    manifold_nq,
    non_vector_joints,
)
from .exceptions import InvalidURDFError, RobotLoadError, UnknownRobotError
from .side_data import apply_side_data, read_side_data
from .inertias import (
    INERTIA_TOLERANCE,
    NEGLIGIBLE_INERTIA,
    check_link_numbers,
    inertia_fault,
    rigid_body_fault,
    robot_inertia_scale,
)
from .urdf_structure import check_structure

__all__ = ["EXAMPLE_ROBOTS", "INERTIA_TOLERANCE", "NEGLIGIBLE_INERTIA", "Robot", "available_robots",
           "bundled_urdf_dir", "check_model_physics", "check_urdf", "example_robot_data_dir", "inertia_fault",
           "load_robot", "load_urdf"]

if TYPE_CHECKING:
    from .symbolic import SymbolicDynamics



def bundled_urdf_dir() -> Path:
    """Folder of the bundled robot descriptions (installed copy, else the source tree's)."""
    installed = Path(__file__).resolve().parent / "urdf"
    if installed.is_dir():
        return installed
    return Path(__file__).resolve().parent.parent / "urdf"


def example_robot_data_dir() -> Path:
    """The ``robots`` folder shipped by the example-robot-data wheel."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        raise RobotLoadError("example-robot-data is not installed (pip install example-robot-data)") from None
    return Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots")))


@dataclass(frozen=True)
class _ExampleRobot:
    urdf: str
    free_flyer: bool = False
    end_effector: str | None = None
    #: joints locked at their neutral position by default (a gripper's fingers: not part of
    #: the arm's dynamics, and their grams under newtons make the arm's NLP stiff)
    locked_joints: tuple[str, ...] = ()


# Robots of example-robot-data by name (the wheel ships data only, no Python loader).
EXAMPLE_ROBOTS: dict[str, _ExampleRobot] = {
    "ur3": _ExampleRobot("ur_description/urdf/ur3_robot.urdf", end_effector="tool0"),
    "ur5": _ExampleRobot("ur_description/urdf/ur5_robot.urdf", end_effector="tool0"),
    "ur10": _ExampleRobot("ur_description/urdf/ur10_robot.urdf", end_effector="tool0"),
    "panda": _ExampleRobot("panda_description/urdf/panda.urdf", end_effector="panda_hand_tcp",
                           locked_joints=("panda_finger_joint1", "panda_finger_joint2")),
    "double_pendulum": _ExampleRobot(
        "double_pendulum_description/urdf/double_pendulum.urdf", end_effector="link2"
    ),
    "double_pendulum_simple": _ExampleRobot(
        "double_pendulum_description/urdf/double_pendulum_simple.urdf", end_effector="link3"
    ),
    "xarm7": _ExampleRobot("xarm_description/urdf/xarm7.urdf"),
    "z1": _ExampleRobot("z1_description/urdf/z1.urdf"),
    "kinova": _ExampleRobot("kinova_description/robots/kinova.urdf", end_effector="j2s6s200_end_effector"),
    "so100": _ExampleRobot("so_arm_description/urdf/so100.urdf", end_effector="gripper"),  # the link, not the jaw
    "finger_edu": _ExampleRobot("finger_edu_description/robots/finger_edu.urdf"),
    "solo12": _ExampleRobot("solo_description/robots/solo12.urdf", free_flyer=True),
    "anymal": _ExampleRobot("anymal_b_simple_description/robots/anymal.urdf", free_flyer=True),
    "go2": _ExampleRobot("go2_description/urdf/go2.urdf", free_flyer=True),
    "simple_humanoid": _ExampleRobot(
        "simple_humanoid_description/urdf/simple_humanoid.urdf", free_flyer=True
    ),
    "talos": _ExampleRobot("talos_data/robots/talos_reduced.urdf", free_flyer=True),
}


@dataclass
class Robot:
    """A Pinocchio model with its origin and side data.

    Continuous joints (URDF ``continuous``, which Pinocchio builds as unbounded revolute
    joints with q = (cos θ, sin θ), nq 2, nv 1) are held in their angle chart: ``model``
    has them as revolute joints about the same axis without position limits, q = θ (rad),
    with the same joints, frames, inertias and limits, so M(q), RNEA, ABA and every frame
    placement are those of Pinocchio's own model at (cos θ, sin θ), and a fixed-base robot
    has nq = nv (a vector state x = (q, v) for the integrators, controllers and MPC). θ and
    θ + 2π are the same posture. :meth:`configuration_on_manifold` and
    :meth:`configuration_in_chart` convert to and from the configuration of Pinocchio's
    URDF model (docs/design.md, section 'Continuous joints'). Free flyers and spherical
    joints stay on their Lie groups (nq != nv; :attr:`non_vector_joints` names them).

    Attributes:
        name: robot name (bundled or example-robot-data name, else the URDF stem).
        model: Pinocchio model (SI units; armature and gravity already applied; continuous
            joints in the angle chart).
        urdf_path: the URDF it was built from.
        package_dirs: folders that resolve ``package://`` mesh paths.
        end_effector: name of the default end-effector frame, if any.
        free_flyer: whether the root joint is a free flyer.
        continuous_joints: names of the continuous joints held in the angle chart.
    """

    name: str
    model: pin.Model
    urdf_path: Path
    package_dirs: tuple[Path, ...] = ()
    end_effector: str | None = None
    free_flyer: bool = False
    description: str = ""
    side_data: dict = field(default_factory=dict)
    continuous_joints: tuple[str, ...] = ()

    @property
    def nq(self) -> int:
        """Size of the configuration vector q."""
        return self.model.nq

    @property
    def nv(self) -> int:
        """Size of the velocity vector v (= number of DoF)."""
        return self.model.nv

    @property
    def non_vector_joints(self) -> list[str]:
        """The joints whose configuration is not a vector (free flyer, spherical...), each
        as ``"'name' (type, nq, nv)"``; empty when nq = nv."""
        return non_vector_joints(self.model)

    @property
    def manifold_nq(self) -> int:
        """Size of the configuration of Pinocchio's URDF model: nq plus one per continuous joint."""
        return manifold_nq(self.model, self.continuous_joints)

    def configuration_on_manifold(self, theta: Any) -> np.ndarray:
        """The configuration of Pinocchio's URDF model at chart configuration ``theta``
        ((nq,) or (N, nq), rad): (cos θ, sin θ) = integrate(q_neutral, θ) for each
        continuous joint, every other coordinate unchanged; (manifold_nq,) or (N, manifold_nq)."""
        return manifold_configuration(self.model, self.continuous_joints, theta)

    def configuration_in_chart(self, q: Any, reference: Any = None) -> np.ndarray:
        """The chart configuration θ (rad) of a configuration ``q`` of Pinocchio's URDF model
        ((manifold_nq,) or (N, manifold_nq)): θ = difference(q_neutral, q), the principal
        angle in (−π, π], or the lift nearest ``reference`` (chart, (nq,)); the rows of a
        trajectory are unwrapped against each other so that θ(t) is continuous."""
        return chart_configuration(self.model, self.continuous_joints, q, reference)

    @property
    def joint_names(self) -> list[str]:
        """Names of the joints, universe excluded."""
        return list(self.model.names)[1:]

    @property
    def prismatic(self) -> np.ndarray:
        """Per velocity component (nv,): whether its joint is prismatic (m, m/s, N) rather
        than revolute (rad, rad/s, N m)."""
        out = np.zeros(self.nv, dtype=bool)
        for j in range(1, self.model.njoints):
            kind = self.model.joints[j].shortname()
            if "Prismatic" in kind or kind in ("JointModelPX", "JointModelPY", "JointModelPZ"):
                out[self.model.idx_vs[j]: self.model.idx_vs[j] + self.model.nvs[j]] = True
        return out

    def create_data(self) -> pin.Data:
        """A fresh Pinocchio Data for this model."""
        return self.model.createData()

    @cached_property
    def data(self) -> pin.Data:
        """The robot's own Data, reused by the numeric dynamics (not thread-safe)."""
        return self.model.createData()

    def with_model(self, model: pin.Model, name: str | None = None) -> "Robot":
        """A fresh robot of the same origin (URDF, meshes, side data) on another Pinocchio
        ``model``, e.g. one with changed inertial parameters (a mismatched controller
        model); its cached Data and symbolic functions belong to the new model. Continuous
        joints of ``model`` are moved to the angle chart as at load time."""
        if not isinstance(model, pin.Model):
            raise RobotLoadError(f"model must be a pinocchio.Model, got {type(model).__name__}")
        model, replaced = angle_chart_model(model)
        # This robot's chart joints stay continuous where the new model has them as 1-DoF joints.
        kept = tuple(n for n in self.continuous_joints if n not in replaced and model.existJointName(n)
                     and model.nqs[model.getJointId(n)] == model.nvs[model.getJointId(n)] == 1)
        check_model_physics(model, f"model of '{self.name if name is None else name}'", RobotLoadError)
        return replace(self, model=model, name=self.name if name is None else name,
                       continuous_joints=kept + replaced)

    @property
    def symbolic(self) -> "SymbolicDynamics":
        """CasADi functions of this model generated through the bridge (cached per model)."""
        from .symbolic import symbolic_dynamics

        return symbolic_dynamics(self.model)

    def neutral(self) -> np.ndarray:
        """The neutral configuration (zeros, identity quaternion for a free flyer)."""
        return np.asarray(pin.neutral(self.model), dtype=np.float64)

    def random_configuration(self, rng: np.random.Generator | None = None) -> np.ndarray:
        """A random valid configuration: finite joint limits respected, else within ±π."""
        rng = np.random.default_rng() if rng is None else rng
        lower = np.asarray(self.model.lowerPositionLimit, dtype=np.float64)
        upper = np.asarray(self.model.upperPositionLimit, dtype=np.float64)
        q = self.neutral()
        bounded = (np.abs(lower) < 1e3) & (np.abs(upper) < 1e3)
        for j in range(1, self.model.njoints):
            idx, nqj = self.model.idx_qs[j], self.model.nqs[j]
            sl = slice(idx, idx + nqj)
            if nqj == self.model.nvs[j] and np.all(bounded[sl]):
                q[sl] = rng.uniform(lower[sl], upper[sl])
            else:
                # Lie-group joints (free flyer, spherical...): integrate a random tangent.
                dv = np.zeros(self.nv)
                iv = self.model.idx_vs[j]
                dv[iv : iv + self.model.nvs[j]] = rng.uniform(-np.pi, np.pi, self.model.nvs[j])
                q = np.asarray(pin.integrate(self.model, q, dv))
        return q

    def frame_id(self, frame: str | int | None = None) -> int:
        """Index of a frame by name (default: the end effector), with a clear error; of a name
        that several frames share (a joint and a link), the link's body frame."""
        if frame is None:
            if self.end_effector is None:
                side = self.urdf_path.with_suffix(".toml")
                raise RobotLoadError(
                    f"robot '{self.name}' has no default end-effector frame: name one (pinmpc: --frame NAME), or "
                    f"set end_effector = \"NAME\" in {side}{' (beside its URDF)' if not side.exists() else ''}; "
                    f"frames at the ends of its chains: {', '.join(_chain_end_frames(self.model))}")
            frame = self.end_effector
        if isinstance(frame, (int, np.integer)):
            if not 0 <= int(frame) < self.model.nframes:
                raise RobotLoadError(f"frame index {frame} out of range [0, {self.model.nframes})")
            return int(frame)
        if not self.model.existFrame(frame):
            names = [f.name for f in self.model.frames]
            raise RobotLoadError(f"robot '{self.name}' has no frame '{frame}' (frames: {', '.join(names)})")
        matches = [i for i, f in enumerate(self.model.frames) if f.name == frame]  # a joint and a link may share it
        bodies = [i for i in matches if self.model.frames[i].type == pin.FrameType.BODY]
        return int((bodies or matches)[0])


def _chain_end_frames(model: pin.Model) -> list[str]:
    """Names of the frames no other frame hangs from (the candidates for an end effector)."""
    parents = {int(f.parentFrame) for f in model.frames}
    return [f.name for i, f in enumerate(model.frames) if i > 0 and i not in parents] or ["none"]


def available_robots() -> dict[str, list[str]]:
    """Names of the loadable robots: ``{"bundled": [...], "example-robot-data": [...]}``."""
    bundled = sorted(p.stem for p in bundled_urdf_dir().glob("*.urdf"))
    erd_dir = example_robot_data_dir()
    erd = sorted(n for n, r in EXAMPLE_ROBOTS.items() if (erd_dir / r.urdf).is_file())
    return {"bundled": bundled, "example-robot-data": erd}


def _body_name(model: pin.Model, joint: int) -> str:
    """The first link (body frame) moved by joint ``joint``, else the joint's name."""
    for frame in model.frames:
        if frame.parentJoint == joint and frame.type == pin.FrameType.BODY:
            return frame.name
    return model.names[joint]


def check_model_physics(model: pin.Model, source: str | Path, error: type[RobotLoadError] = InvalidURDFError) -> None:
    """Refuse a Pinocchio model that is not a set of rigid bodies with a regular mass matrix.

    Checks every joint's body inertia (finite, m >= 0, PSD with the triangle inequality,
    :func:`inertia_fault`) and that M(q) at the neutral configuration (armature included)
    is positive definite. Raises ``error`` naming the link and the fault.
    """
    robot_scale = robot_inertia_scale(np.asarray(I.inertia) for I in model.inertias)
    for j in range(1, model.njoints):
        inertia = model.inertias[j]
        lever = np.asarray(inertia.lever, dtype=np.float64)
        where = f"{source}: link '{_body_name(model, j)}'"
        fault = (rigid_body_fault(float(inertia.mass), np.asarray(inertia.inertia, dtype=np.float64), robot_scale,
                                   where) if np.all(np.isfinite(lever)) else f"centre of mass {lever} must be finite")
        if fault is not None:
            raise error(f"{source}: link '{_body_name(model, j)}' (body of joint '{model.names[j]}'): {fault}")
    if model.nv == 0:
        return
    M = np.array(pin.crba(model, model.createData(), pin.neutral(model)), dtype=np.float64)
    M = np.triu(M) + np.triu(M, 1).T
    eig, vec = np.linalg.eigh(M) if np.all(np.isfinite(M)) else (np.array([np.nan]), np.ones((model.nv, 1)))
    if not eig[0] > 1e-12 * max(float(eig[-1]), 1.0):
        iv = int(np.argmax(np.abs(vec[:, 0])))
        j = next(j for j in range(1, model.njoints) if model.idx_vs[j] <= iv < model.idx_vs[j] + model.nvs[j])
        raise error(f"{source}: the mass matrix M(q) at the neutral configuration is singular (smallest eigenvalue "
                    f"{eig[0]:.3g}) along joint '{model.names[j]}': the links it moves ('{_body_name(model, j)}' "
                    "onward) have no mass or inertia in the direction of its motion")


def check_urdf(path: Path) -> None:
    """Reject a URDF that is missing, malformed, physically impossible, or has a moving joint
    that carries nothing with mass or inertia.

    Every <inertial> is read as written (finite numbers, mass >= 0, inertia positive
    semi-definite with the triangle inequality, :func:`inertia_fault`), and every joint's
    origin, axis, limit and dynamics numbers must be finite.

    Raises RobotLoadError (missing file) or InvalidURDFError naming the file, the link (or
    joint) and the field.
    """
    if not path.is_file():
        raise RobotLoadError(f"URDF file not found: {path}")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise InvalidURDFError(f"{path}: malformed XML: {exc}") from None
    if root.tag != "robot":
        raise InvalidURDFError(f"{path}: root element is <{root.tag}>, expected <robot>")
    check_structure(path, root)
    check_link_numbers(path, root)
    import yourdfpy

    try:
        urdf = yourdfpy.URDF.load(
            str(path), build_scene_graph=False, load_meshes=False, load_collision_meshes=False
        )
    except Exception as exc:  # yourdfpy raises assorted types on bad content
        raise InvalidURDFError(f"{path}: {exc}") from None
    faults: list[Any] = []  # yourdfpy's own errors, for the message
    if not urdf.validate(lambda errors: not faults.extend(errors) and not errors):
        raise InvalidURDFError(f"{path}: {'; '.join(dict.fromkeys(str(e) for e in faults))}")

    # A link "carries" something when it has mass or rotational inertia.
    carries = {}
    for link in urdf.robot.links:
        inertial = link.inertial
        mass = float(inertial.mass) if inertial is not None and inertial.mass is not None else 0.0
        inertia = inertial.inertia if inertial is not None and inertial.inertia is not None else np.zeros((3, 3))
        carries[link.name] = mass > 0.0 or bool(np.any(np.asarray(inertia, dtype=np.float64) != 0.0))
    children: dict[str, list[str]] = {}
    for joint in urdf.robot.joints:
        children.setdefault(joint.parent, []).append(joint.child)

    def subtree_carries(link: str) -> bool:
        return carries.get(link, False) or any(subtree_carries(c) for c in children.get(link, []))

    for joint in urdf.robot.joints:
        if joint.type != "fixed" and not subtree_carries(joint.child):
            raise InvalidURDFError(
                f"{path}: link '{joint.child}' (child of moving joint '{joint.name}') has no "
                "inertia and carries no link with mass or inertia: the mass matrix would be singular"
            )


def _locked_configuration(model: pin.Model, locked: tuple[str, ...] | Mapping[str, float | None],
                          path: Path) -> np.ndarray:
    """The configuration (of Pinocchio's URDF model) that locked joints keep: neutral, with
    each given position set (a continuous joint's angle θ as (cos θ, sin θ)); RobotLoadError
    for an unknown joint, a joint of more than one DoF given a position, or a position outside
    its limits or not finite."""
    positions = dict(locked) if isinstance(locked, Mapping) else dict.fromkeys(locked)
    missing = [j for j in positions if not model.existJointName(j)]
    if missing:
        movable = [n for j, n in enumerate(model.names) if j > 0 and model.nvs[j] > 0]
        raise RobotLoadError(f"{path}: cannot lock joint(s) {', '.join(missing)}: no such joint (joints: "
                             f"{', '.join(movable)})")
    q = np.asarray(pin.neutral(model), dtype=np.float64).copy()
    for name, value in positions.items():
        if value is None:
            continue
        j = model.getJointId(name)
        iq, nq, nv = model.idx_qs[j], model.nqs[j], model.nvs[j]
        value = float(value)
        if nv != 1 or nq not in (1, 2):
            raise RobotLoadError(f"{path}: joint '{name}' ({model.joints[j].shortname()}) has {nv} DoF: it can be "
                                 "locked at its neutral position only")
        lo, hi = float(model.lowerPositionLimit[iq]), float(model.upperPositionLimit[iq])
        if not np.isfinite(value) or (nq == 1 and not lo <= value <= hi):
            raise RobotLoadError(f"{path}: joint '{name}' locked at {value:g}: expected a finite position"
                                 + (f" within its limits [{lo:g}, {hi:g}]" if nq == 1 else ""))
        q[iq : iq + nq] = value if nq == 1 else (np.cos(value), np.sin(value))
    return q


def load_urdf(
    path: str | Path,
    *,
    free_flyer: bool = False,
    name: str | None = None,
    package_dirs: tuple[Path, ...] = (),
    end_effector: str | None = None,
    locked_joints: tuple[str, ...] | Mapping[str, float | None] = (),
) -> Robot:
    """Load any URDF file (checked first); a ``.toml`` beside it supplies side data.
    ``locked_joints``: joints fixed at their neutral position, or a mapping joint name ->
    its position (rad or m; None: neutral) (Pinocchio's reduced model)."""
    path = Path(path).expanduser().resolve()
    check_urdf(path)
    side = read_side_data(path)
    try:
        if free_flyer:
            model = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
        else:
            model = pin.buildModelFromUrdf(str(path))
    except Exception as exc:  # Pinocchio raises ValueError/RuntimeError from C++
        raise InvalidURDFError(f"{path}: Pinocchio could not build a model: {exc}") from None
    if locked_joints:
        q_locked = _locked_configuration(model, locked_joints, path)
        model = pin.buildReducedModel(model, [model.getJointId(j) for j in locked_joints], q_locked)
    if model.nv == 0:
        locked = f" once {', '.join(locked_joints)} are locked" if locked_joints else ""
        raise InvalidURDFError(f"{path}: no moving joint{locked}: nothing to simulate or control")
    model, continuous = angle_chart_model(model)
    apply_side_data(model, side, path)
    check_model_physics(model, path)
    ee = end_effector or side.get("end_effector")
    if ee is not None and not model.existFrame(ee):
        raise RobotLoadError(f"{path}: end-effector frame '{ee}' does not exist")
    return Robot(
        name=name or path.stem,
        model=model,
        urdf_path=path,
        # package://NAME/... resolves against a folder that holds NAME: the URDF's own or one above it.
        package_dirs=tuple(package_dirs) or (path.parent, *path.parent.parents),
        end_effector=ee,
        free_flyer=free_flyer,
        description=side.get("description", ""),
        side_data=side,
        continuous_joints=continuous,
    )


def load_robot(name_or_path: str | Path, *, free_flyer: bool | None = None,
               locked_joints: tuple[str, ...] | Mapping[str, float | None] | None = None) -> Robot:
    """Load a robot by bundled name (``planar_2dof``), example-robot-data name (``ur5``), or path.

    Args:
        name_or_path: a name from :func:`available_robots` or a path to a ``.urdf`` file.
        free_flyer: add a free-flyer root joint; default: the robot's own setting (False
            for a path).
        locked_joints: joints fixed at their neutral position, or a mapping joint name ->
            position (rad or m; None: neutral); default: the robot's own (panda's two
            fingers: a 7-DoF arm), none for a path; ``()`` locks none.
    """
    text = str(name_or_path)
    as_path = Path(text).expanduser()
    locked = locked_joints if isinstance(locked_joints, Mapping) else tuple(locked_joints or ())
    if text.endswith(".urdf") or as_path.is_file() or "/" in text:
        return load_urdf(as_path, free_flyer=bool(free_flyer), locked_joints=locked)
    bundled = bundled_urdf_dir() / f"{text}.urdf"
    if bundled.is_file():
        return load_urdf(bundled, free_flyer=bool(free_flyer), name=text, locked_joints=locked)
    if text in EXAMPLE_ROBOTS:
        spec = EXAMPLE_ROBOTS[text]
        erd_dir = example_robot_data_dir()
        path = erd_dir / spec.urdf
        if not path.is_file():
            raise RobotLoadError(f"example-robot-data does not ship '{text}' here (looked for {path})")
        return load_urdf(
            path,
            free_flyer=spec.free_flyer if free_flyer is None else free_flyer,
            name=text,
            package_dirs=(erd_dir.parent.parent,),  # resolves package://example-robot-data/...
            end_effector=spec.end_effector,
            locked_joints=spec.locked_joints if locked_joints is None else locked,
        )
    names = available_robots()
    raise UnknownRobotError(
        f"unknown robot '{text}': bundled robots are {', '.join(names['bundled'])}; "
        f"example-robot-data robots are {', '.join(names['example-robot-data'])}; "
        "or give a path to a .urdf file"
    )
