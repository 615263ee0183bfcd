r"""Geometry of the 6-PGK parallel robot: its design parameters and their TOML file.

The reference design lives in ``urdf/pgk6_geometry.toml`` (SI units, angles in degrees
in the file only); :class:`Geometry` holds it in SI units with angles in rad, derives
the points the URDF is built from (:mod:`.urdf`), and checks that the design is usable:
positive sizes, six distinct legs, the home pose within reach and stroke. See
docs/design.md, section 'The 6-PGK parallel robot'.

The tree built from it (24 DoF):

* platform: ``platform_x``, ``platform_y``, ``platform_z`` (prismatic, world axes), then
  ``platform_yaw`` (z), ``platform_pitch`` (y), ``platform_roll`` (x), massless
  intermediate links; R = R_z(ψ) R_y(θ) R_x(φ), so q_p = (x, y, z, ψ, θ, φ) are joint
  coordinates;
* leg i = 1..6: ``leg{i}_rail`` (prismatic along world z from the rail origin b_i, the
  actuated joint, q = slider height s_i), and from the platform the universal joint
  ``leg{i}_u1`` (about x of its frame) and ``leg{i}_u2`` (about y) carrying the rod.

Each loop is cut at the spherical joint: the rod tip (0, 0, −L) in ``leg{i}_u2``'s frame
must coincide with the socket (origin of ``leg{i}_rail``'s frame): 6 × 3 = 18
constraints, 24 − 18 = 6 DoF. The universal-joint frame of each leg is oriented so that
its angles are zero at the home pose (z axis along the rod, from tip to joint).
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..exceptions import ParameterError, RobotLoadError
from ..robot import Robot, bundled_urdf_dir
from ..side_data import validate
from ..validation import as_finite, as_positive
from .schema import GeometryFile

__all__ = [
    "Geometry",
    "PLATFORM_JOINTS",
    "PLATFORM_LINK",
    "default_geometry_path",
    "leg_joint_names",
    "load_geometry",
    "robot_geometry",
    "rotation_ypr",
]

#: The platform's six joints, in the order of q_p = (x, y, z, yaw, pitch, roll).
PLATFORM_JOINTS: tuple[str, ...] = (
    "platform_x", "platform_y", "platform_z", "platform_yaw", "platform_pitch", "platform_roll",
)
PLATFORM_LINK = "platform"

#: The file's layout: table ("" for the top level) -> {key: Geometry field}; ``*_deg`` keys
#: are in degrees in the file and in rad in Geometry.
FILE_LAYOUT: dict[str, dict[str, str]] = {
    "": {"name": "name", "description": "description", "gravity": "gravity"},
    "base": {"radius": "base_radius", "pair_centers_deg": "base_pair_centers",
             "pair_half_angle_deg": "base_pair_half_angle", "rail_origin_z": "rail_origin_z"},
    "platform": {"radius": "platform_radius", "pair_centers_deg": "platform_pair_centers",
                 "pair_half_angle_deg": "platform_pair_half_angle", "mass": "platform_mass",
                 "disc_radius": "platform_disc_radius", "thickness": "platform_thickness"},
    "rod": {"length": "rod_length", "mass": "rod_mass", "radius": "rod_radius"},
    "slider": {"mass": "slider_mass", "size": "slider_size", "stroke_min": "stroke_min",
               "stroke_max": "stroke_max", "force_limit": "force_limit", "velocity_limit": "velocity_limit"},
    "home": {"position": "home_position", "ypr_deg": "home_ypr"},
}


def leg_joint_names(i: int) -> dict[str, str]:
    """Joint and frame names of leg ``i`` (1-based)."""
    return {
        "rail": f"leg{i}_rail",
        "u1": f"leg{i}_u1",
        "u2": f"leg{i}_u2",
        "slider_link": f"leg{i}_slider",
        "cross_link": f"leg{i}_cross",
        "rod_link": f"leg{i}_rod",
        "tip_frame": f"leg{i}_rod_tip",
        "socket_frame": f"leg{i}_socket",
    }


def default_geometry_path() -> Path:
    """``urdf/pgk6_geometry.toml`` (installed copy, else the source tree's)."""
    return bundled_urdf_dir() / "pgk6_geometry.toml"


def rotation_ypr(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """R = R_z(yaw) R_y(pitch) R_x(roll) (rad), the platform's orientation."""
    cy, sy, cp, sp, cr, sr = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    Rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    Ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return Rz @ Ry @ Rx


def _angle_diff(a: np.ndarray | float, b: np.ndarray | float) -> np.ndarray:
    """Smallest absolute difference between angles (rad)."""
    return np.abs((np.asarray(a) - np.asarray(b) + np.pi) % (2.0 * np.pi) - np.pi)


def _vector(value: Any, n: int, name: str) -> tuple[float, ...]:
    try:
        arr = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be {n} numbers, got {value!r}") from None
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name} must be {n} finite numbers, got {value!r}")
    return tuple(float(x) for x in arr)


@dataclass(frozen=True)
class Geometry:
    """Design parameters of the 6-PSU robot (SI units, angles in rad).

    Attributes:
        base_radius: R_b, radius of the circle of rails (m).
        base_pair_centers: centres of the three rail pairs (rad).
        base_pair_half_angle: angular half-spacing of a pair (rad).
        rail_origin_z: world height of stroke 0 (m).
        platform_radius: R_p, radius of the circle of universal joints (m).
        platform_pair_centers, platform_pair_half_angle: as for the base (rad).
        platform_mass, platform_disc_radius, platform_thickness: uniform disc (kg, m, m).
        rod_length, rod_mass, rod_radius: L (m), uniform solid cylinder (kg, m).
        slider_mass, slider_size: carriage (kg, box size m).
        stroke_min, stroke_max: slider travel (m).
        force_limit: actuator force bound (N); velocity_limit: slider speed bound (m/s).
        home_position (m), home_ypr (rad): the home pose of the platform.
        gravity: world gravity (m/s²).
    """

    name: str = "pgk6"
    description: str = ""
    base_radius: float = 0.5
    base_pair_centers: tuple[float, float, float] = tuple(np.deg2rad([0.0, 120.0, 240.0]))
    base_pair_half_angle: float = float(np.deg2rad(10.0))
    rail_origin_z: float = 0.0
    platform_radius: float = 0.2
    platform_pair_centers: tuple[float, float, float] = tuple(np.deg2rad([60.0, 180.0, 300.0]))
    platform_pair_half_angle: float = float(np.deg2rad(10.0))
    platform_mass: float = 8.0
    platform_disc_radius: float = 0.25
    platform_thickness: float = 0.03
    rod_length: float = 0.6
    rod_mass: float = 0.5
    rod_radius: float = 0.01
    slider_mass: float = 1.5
    slider_size: tuple[float, float, float] = (0.06, 0.06, 0.08)
    stroke_min: float = 0.0
    stroke_max: float = 1.2
    force_limit: float = 300.0
    velocity_limit: float = 2.0
    home_position: tuple[float, float, float] = (0.0, 0.0, 1.0)
    home_ypr: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)

    def __post_init__(self) -> None:
        for name in ("base_radius", "platform_radius", "platform_mass", "platform_disc_radius",
                     "platform_thickness", "rod_length", "rod_mass", "rod_radius", "slider_mass",
                     "force_limit", "velocity_limit"):
            object.__setattr__(self, name, as_positive(getattr(self, name), name))
        for name in ("base_pair_half_angle", "platform_pair_half_angle"):
            value = as_finite(getattr(self, name), name)
            if not 0 < value < np.pi / 3:
                raise ParameterError(f"{name} must be in (0, 60°) so that the six points are distinct, got "
                                     f"{np.rad2deg(value):.3g}°")
            object.__setattr__(self, name, value)
        for name in ("rail_origin_z", "stroke_min", "stroke_max"):
            object.__setattr__(self, name, as_finite(getattr(self, name), name))
        for name in ("base_pair_centers", "platform_pair_centers", "slider_size", "home_position", "home_ypr",
                     "gravity"):
            object.__setattr__(self, name, _vector(getattr(self, name), 3, name))
        if any(x <= 0 for x in self.slider_size):
            raise ParameterError(f"slider_size must be positive, got {self.slider_size}")
        if self.stroke_min >= self.stroke_max:
            raise ParameterError(f"stroke_min must be below stroke_max, got {self.stroke_min} >= {self.stroke_max}")
        if self.rod_radius >= 0.5 * self.rod_length:
            raise ParameterError(f"rod_radius must be well below rod_length / 2, got {self.rod_radius}")
        if not isinstance(self.name, str) or not self.name.isidentifier():
            raise ParameterError(f"name must be an identifier-like robot name, got {self.name!r}")
        self.leg_platform_indices()  # raises when the legs do not pair up
        self.home_slider_heights()  # raises when the home pose is outside the workspace

    # -- derived quantities -------------------------------------------------------------
    def base_angles(self) -> np.ndarray:
        """Angles of the six rails on the base circle (rad), leg order 1..6."""
        c, d = np.asarray(self.base_pair_centers), self.base_pair_half_angle
        return np.array([a for ci in c for a in (ci - d, ci + d)])

    def platform_angles(self) -> np.ndarray:
        """Angles of the six platform joints on the platform circle (rad), pairwise."""
        c, d = np.asarray(self.platform_pair_centers), self.platform_pair_half_angle
        return np.array([a for ci in c for a in (ci - d, ci + d)])

    def leg_platform_indices(self) -> np.ndarray:
        """For each leg, the index of the platform joint nearest (in angle) to its rail.

        Raises ParameterError when two legs would share a platform joint.
        """
        pa = self.platform_angles()
        idx = np.array([int(np.argmin(_angle_diff(pa, b))) for b in self.base_angles()])
        if len(set(idx.tolist())) != 6:
            raise ParameterError(
                "base_pair_centers / platform_pair_centers: each rail must have its own nearest platform joint, "
                f"got the assignment {idx.tolist()}"
            )
        return idx

    def base_points(self) -> np.ndarray:
        """Rail origins b_i (stroke 0) in the world frame (m), (6, 3)."""
        a = self.base_angles()
        return np.column_stack([self.base_radius * np.cos(a), self.base_radius * np.sin(a),
                                np.full(6, self.rail_origin_z)])

    def platform_points(self) -> np.ndarray:
        """Universal-joint centres p_i of legs 1..6 in the platform frame (m), (6, 3)."""
        a = self.platform_angles()[self.leg_platform_indices()]
        return np.column_stack([self.platform_radius * np.cos(a), self.platform_radius * np.sin(a), np.zeros(6)])

    def home_pose(self) -> np.ndarray:
        """q_p at home: (x, y, z) m and (yaw, pitch, roll) rad."""
        return np.array(self.home_position + self.home_ypr)

    def home_slider_heights(self) -> np.ndarray:
        """Slider heights s_i at the home pose (m), lower branch (slider below the joint).

        s_i = (P_i − b_i)_z − √(L² − h_i²), P_i = t + R p_i, h_i the horizontal distance of
        P_i from rail i. Raises ParameterError naming the leg when the home pose is out of
        reach or outside the stroke.
        """
        R = rotation_ypr(*self.home_ypr)
        P = np.asarray(self.home_position) + self.platform_points() @ R.T
        D = P - self.base_points()
        h2 = D[:, 0] ** 2 + D[:, 1] ** 2
        margin = self.rod_length**2 - h2
        for i in np.flatnonzero(margin <= 0):
            raise ParameterError(
                f"home pose: rod {i + 1} cannot reach its rail (horizontal distance {np.sqrt(h2[i]):.4g} m "
                f">= rod_length {self.rod_length} m)"
            )
        s = D[:, 2] - np.sqrt(margin)
        for i in np.flatnonzero((s < self.stroke_min) | (s > self.stroke_max)):
            raise ParameterError(
                f"home pose: slider {i + 1} at {s[i]:.4g} m is outside the stroke "
                f"[{self.stroke_min}, {self.stroke_max}] m (home_position / rail_origin_z)"
            )
        return s

    def universal_joint_rotations(self) -> np.ndarray:
        """Orientation R_u,i of each universal joint's frame in the platform frame, (6, 3, 3).

        z_u points along the rod at home from the tip to the joint, x_u is the platform
        circle's tangent made orthogonal to z_u, y_u = z_u × x_u: both joint angles are
        zero at the home pose.
        """
        R = rotation_ypr(*self.home_ypr)
        P = np.asarray(self.home_position) + self.platform_points() @ R.T
        sockets = self.base_points() + np.column_stack([np.zeros((6, 2)), self.home_slider_heights()])
        out = np.empty((6, 3, 3))
        angles = self.platform_angles()[self.leg_platform_indices()]
        for i in range(6):
            d = R.T @ (sockets[i] - P[i]) / self.rod_length  # rod direction, platform frame
            z = -d / np.linalg.norm(d)
            t = np.array([-np.sin(angles[i]), np.cos(angles[i]), 0.0])
            x = t - (t @ z) * z
            if np.linalg.norm(x) < 1e-6:  # rod tangent to the circle: any normal will do
                x = np.cross(z, [0.0, 0.0, 1.0])
            x /= np.linalg.norm(x)
            out[i] = np.column_stack([x, np.cross(z, x), z])
        return out

    # -- (de)serialisation ----------------------------------------------------------------
    def to_toml_dict(self) -> dict[str, Any]:
        """The parameters in the layout of ``pgk6_geometry.toml`` (angles in degrees)."""
        out: dict[str, Any] = {}
        for table, keys in FILE_LAYOUT.items():
            values = {key: _to_file(key, getattr(self, name)) for key, name in keys.items()}
            if table:
                out[table] = values
            else:
                out.update(values)
        return out

    @classmethod
    def from_toml_dict(cls, data: dict[str, Any], source: str = "geometry", *, at: str = "") -> "Geometry":
        """Parameters from the layout of ``pgk6_geometry.toml`` (missing keys: defaults).

        Raises ParameterError naming ``source`` and the field (``at`` prefixes the field
        path when ``data`` is a section of a larger file).
        """
        given = validate(GeometryFile, data, source, ParameterError, at=at).model_dump(exclude_unset=True)
        kwargs: dict[str, Any] = {}
        for table, keys in FILE_LAYOUT.items():
            values = given.get(table, {}) if table else given
            kwargs.update({name: _from_file(key, values[key]) for key, name in keys.items() if key in values})
        try:
            return cls(**kwargs)
        except ParameterError as exc:
            raise ParameterError(f"{source}: {exc}") from None

    def replace(self, **changes: Any) -> "Geometry":
        """A copy with some parameters changed (validated again)."""
        return dataclasses.replace(self, **changes)


def _to_file(key: str, value: Any) -> Any:
    """A Geometry value as written to the file (degrees for ``*_deg`` keys, lists for tuples)."""
    if key.endswith("_deg"):
        deg = [round(float(np.rad2deg(x)), 12) for x in np.atleast_1d(value)]
        return deg if isinstance(value, tuple) else deg[0]
    return list(value) if isinstance(value, tuple) else value


def _from_file(key: str, value: Any) -> Any:
    """A file value as a Geometry field (rad for ``*_deg`` keys, tuples for lists)."""
    if key.endswith("_deg"):
        rad = np.deg2rad(np.asarray(value, dtype=np.float64))
        return float(rad) if rad.ndim == 0 else tuple(rad.tolist())
    return tuple(value) if isinstance(value, list) else value


def load_geometry(path: str | Path | None = None) -> Geometry:
    """Read a geometry file (default: the bundled ``urdf/pgk6_geometry.toml``)."""
    path = default_geometry_path() if path is None else Path(path).expanduser()
    if not path.is_file():
        raise RobotLoadError(f"geometry file not found: {path}")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise RobotLoadError(f"{path}: {exc}") from None
    return Geometry.from_toml_dict(data, source=str(path))


def robot_geometry(robot: Robot) -> Geometry:
    """The parameters a generated robot was built from (its side data's ``[geometry]``)."""
    data = robot.side_data.get("geometry")
    if not isinstance(data, dict):
        raise RobotLoadError(f"{robot.urdf_path}: side data has no [geometry] table (not a generated pgk6 robot)")
    return Geometry.from_toml_dict(data, source=str(robot.urdf_path.with_suffix(".toml")), at="geometry")
