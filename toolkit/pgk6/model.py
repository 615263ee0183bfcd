r"""The 6-PGK parallel robot assembled: :class:`PGK6` on its 24-DoF open tree.

:class:`PGK6` wraps the open tree (a :class:`~toolkit.robot.Robot` loaded from
``pgk6.urdf``) and its six loop closures (side data ``pgk6.toml``, checked by
:mod:`.schema`). Everything geometric is read from the loaded model (joint placements,
stroke limits) and the side data (loop placements), so a regenerated robot is
consistent by construction. Its methods come from one module per concept:

* :mod:`.kinematics`: closed-form IK q_a(q_p), the tree configuration φ(q_p), S = ∂φ/∂q_p
  and the actuator Jacobian J_a;
* :mod:`.forward_kinematics`: Newton's forward kinematics q_p(q_a);
* :mod:`.loops`: the point constraints, their residuals, the tree's constraint dynamics;
* :mod:`.reduced_dynamics`: M_p, h_p, forward and inverse dynamics in q_p, actuator forces.

See docs/design.md, section 'The 6-PGK parallel robot'. Units: SI (m, rad, s, kg, N, N m).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from ..exceptions import ParameterError, RobotLoadError
from ..robot import Robot, load_robot
from ..side_data import validate
from ..validation import as_positive
from .forward_kinematics import FKResult, NewtonForwardKinematics
from .geometry import PLATFORM_JOINTS
from .kinematics import SingularityWarning, WorkspaceError
from .legs import Leg, read_leg, read_platform_joints
from .loops import LoopClosures
from .reduced_dynamics import ActuatorDynamics, ReducedDynamics
from .schema import PGK6SideData

__all__ = [
    "ActuatorDynamics",
    "FKResult",
    "Leg",
    "PGK6",
    "SingularityWarning",
    "WorkspaceError",
    "load_pgk6",
]


class PGK6(NewtonForwardKinematics, ReducedDynamics, LoopClosures):
    """The 6-PSU parallel robot on its open tree.

    Args:
        robot: the tree (``load_robot("pgk6")``), with side data ``loop`` and ``parallel``.
        singularity_threshold: cond(J_a) above which a :class:`SingularityWarning` is issued.

    Attributes:
        tree: the 24-DoF :class:`~toolkit.robot.Robot`.
        legs: the six :class:`Leg`.
        platform_q: indices of q_p's six joints in the tree's q.
        home: the home pose q_p (m, rad).
    """

    nq_p = 6

    def __init__(self, robot: Robot, *, singularity_threshold: float = 1e3) -> None:
        if not isinstance(robot, Robot):
            raise ParameterError(f"robot must be a toolkit Robot, got {type(robot).__name__}")
        if not (np.isfinite(singularity_threshold) and singularity_threshold > 1):
            raise ParameterError(f"singularity_threshold must be > 1, got {singularity_threshold}")
        self.tree = robot
        self.singularity_threshold = float(singularity_threshold)
        source = robot.urdf_path.with_suffix(".toml")
        if robot.model.nq != robot.model.nv:
            raise RobotLoadError(f"{robot.urdf_path}: the tree must have one-DoF joints only (nq == nv)")
        side = validate(PGK6SideData, robot.side_data, source)
        names = side.parallel.platform_joints or list(PLATFORM_JOINTS)
        self.platform_joints = read_platform_joints(robot, names, source)
        self.platform_q = np.array([robot.model.idx_qs[j] for j in self.platform_joints])
        self.legs = [read_leg(robot, self.platform_joints[-1], k, entry, source) for k, entry in enumerate(side.loop)]
        self.rail_q = np.array([leg.rail_q for leg in self.legs])
        home = side.parallel.home
        self.home = np.array(home, dtype=np.float64) if home is not None else self._default_home()
        residual = float(np.max(np.abs(self.loop_residuals(self.tree_configuration(self.home)))))
        if residual > 1e-9:
            raise RobotLoadError(f"{robot.urdf_path}: the loops do not close at the home pose (residual "
                                 f"{residual:.2e} m): URDF and side data disagree; regenerate both")

    def _default_home(self) -> np.ndarray:
        # Platform level above the rails' mid-stroke when the side data gives no home.
        mid = np.mean([0.5 * sum(leg.stroke) for leg in self.legs])
        z = mid + np.mean([leg.base_point[2] for leg in self.legs]) + 0.5 * np.mean([leg.length for leg in self.legs])
        return np.array([0.0, 0.0, z, 0.0, 0.0, 0.0])

    @classmethod
    def load(cls, name_or_path: str | Path = "pgk6", **kwargs: Any) -> "PGK6":
        """Load the bundled ``pgk6`` (or a generated URDF by path) as a :class:`PGK6`."""
        return cls(load_robot(name_or_path), **kwargs)  # load_robot tells names from paths

    # -- basic properties ------------------------------------------------------------------------
    @property
    def name(self) -> str:
        return self.tree.name

    @property
    def nq(self) -> int:
        """Tree configuration size (24)."""
        return self.tree.nq

    @property
    def stroke(self) -> np.ndarray:
        """(6, 2) slider limits (m)."""
        return np.array([leg.stroke for leg in self.legs])

    @property
    def force_limit(self) -> np.ndarray:
        """(6,) actuator force bounds (N) from the URDF."""
        return np.array([leg.force_limit for leg in self.legs])

    @property
    def platform_mass(self) -> float:
        """Mass of the platform body (kg)."""
        return float(self.tree.model.inertias[self.platform_joints[-1]].mass)

    def __repr__(self) -> str:
        return f"PGK6(name={self.name!r}, nq_tree={self.nq}, platform_mass={self.platform_mass:g} kg)"

    # -- variants ------------------------------------------------------------------------------
    def with_platform_mass(self, factor: float) -> "PGK6":
        """A copy whose platform mass and rotational inertia are multiplied by ``factor`` (> 0),
        centre of mass unchanged (e.g. 1.2 for a model 20 % heavier)."""
        factor = as_positive(factor, "platform mass factor")
        model = self.tree.model.copy()
        j = self.platform_joints[-1]
        body = model.inertias[j]
        model.inertias[j] = pin.Inertia(body.mass * factor, np.array(body.lever), np.array(body.inertia) * factor)
        robot = self.tree.with_model(model, f"{self.tree.name} (platform x{factor:g})")
        return PGK6(robot, singularity_threshold=self.singularity_threshold)

    def random_pose(self, rng: np.random.Generator | None = None) -> np.ndarray:
        """A random platform pose q_p within ±0.1 m and ±10° of home that satisfies the stroke limits."""
        rng = np.random.default_rng() if rng is None else rng
        for _ in range(1000):
            q = self.home + np.concatenate([rng.uniform(-0.1, 0.1, 3), np.deg2rad(rng.uniform(-10, 10, 3))])
            try:
                self.ik(q)
                return q
            except WorkspaceError:
                continue
        raise WorkspaceError("no feasible random pose found near home")


def load_pgk6(name_or_path: str | Path = "pgk6", **kwargs: Any) -> PGK6:
    """Load the bundled 6-PGK robot (or a generated one by URDF path)."""
    return PGK6.load(name_or_path, **kwargs)
