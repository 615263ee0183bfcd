"""Schemas of the 6-PGK's two files: the geometry (``urdf/pgk6_geometry.toml``) and the
closed-chain sections of its side data (``urdf/pgk6.toml``).

Field checks only (types, signs, lengths, unknown keys); the relations between fields
(stroke order, reach of the home pose, legs pairing up) are :class:`~.geometry.Geometry`'s,
and whether the side data matches the URDF is :class:`~.model.PGK6`'s.
See docs/design.md, section 'The 6-PGK parallel robot'.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import Field

from ..side_data import Finite, Positive, Schema, SideData, Vector3

__all__ = ["GeometryFile", "LoopClosure", "PGK6SideData", "Parallel", "Placement"]

#: A rail pair's angular half-spacing (deg): in (0, 60) so that the six points are distinct.
HalfAngleDeg = Annotated[float, Field(gt=0, lt=60, allow_inf_nan=False)]
PositiveVector3 = Annotated[list[Positive], Field(min_length=3, max_length=3)]
Names6 = Annotated[list[str], Field(min_length=6, max_length=6)]


# -- pgk6_geometry.toml: every key optional (a missing one keeps Geometry's default) --------------
class BaseTable(Schema):
    """``[base]``: the rails (m, deg)."""

    radius: Positive | None = None
    pair_centers_deg: Vector3 | None = None
    pair_half_angle_deg: HalfAngleDeg | None = None
    rail_origin_z: Finite | None = None


class PlatformTable(Schema):
    """``[platform]``: the universal joints (m, deg) and the disc (kg, m)."""

    radius: Positive | None = None
    pair_centers_deg: Vector3 | None = None
    pair_half_angle_deg: HalfAngleDeg | None = None
    mass: Positive | None = None
    disc_radius: Positive | None = None
    thickness: Positive | None = None


class RodTable(Schema):
    """``[rod]``: length L (m), mass (kg), radius (m) of a uniform cylinder."""

    length: Positive | None = None
    mass: Positive | None = None
    radius: Positive | None = None


class SliderTable(Schema):
    """``[slider]``: carriage (kg, m), stroke (m), force (N) and speed (m/s) limits."""

    mass: Positive | None = None
    size: PositiveVector3 | None = None
    stroke_min: Finite | None = None
    stroke_max: Finite | None = None
    force_limit: Positive | None = None
    velocity_limit: Positive | None = None


class HomeTable(Schema):
    """``[home]``: platform position (m) and yaw-pitch-roll (deg)."""

    position: Vector3 | None = None
    ypr_deg: Vector3 | None = None


class GeometryFile(Schema):
    """The layout of ``pgk6_geometry.toml`` (also the ``[geometry]`` copy in ``pgk6.toml``)."""

    name: str | None = None
    description: str | None = None
    gravity: Vector3 | None = None
    base: BaseTable | None = None
    platform: PlatformTable | None = None
    rod: RodTable | None = None
    slider: SliderTable | None = None
    home: HomeTable | None = None


# -- pgk6.toml: the loop closures -------------------------------------------------------------------
class Placement(Schema):
    """A frame in a joint's frame: translation (m) and roll-pitch-yaw (rad)."""

    xyz: Vector3
    rpy: Vector3 = [0.0, 0.0, 0.0]


class LoopClosure(Schema):
    """One ``[[loop]]``: the rod tip (on ``rod_tip_joint``) meets the socket (on ``socket_joint``)."""

    name: str | None = None
    rod_tip_joint: str
    rod_tip_placement: Placement
    socket_joint: str
    socket_placement: Placement
    rod_tip_frame: str | None = None
    socket_frame: str | None = None
    universal_joints: list[str] | None = None


class Parallel(Schema):
    """``[parallel]``: the platform's six joints in q_p order, the actuated rails, the home pose
    q_p (m, rad)."""

    kind: str | None = None
    platform_joints: Names6 | None = None
    actuated_joints: Names6 | None = None
    home: Annotated[list[Finite], Field(min_length=6, max_length=6)] | None = None


class PGK6SideData(SideData):
    """Side data of a 6-PGK tree: the generic keys plus six loop closures."""

    parallel: Parallel = Parallel()
    geometry: GeometryFile | None = None
    loop: Annotated[list[LoopClosure], Field(min_length=6, max_length=6)]
