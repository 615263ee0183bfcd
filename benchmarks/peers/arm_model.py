r"""The 2-DoF planar arm's dynamics in closed form, read off its URDF (for the acados venv).

The acados venv has its own casadi (3.6.7) and no Pinocchio, so pinmpc's bridge cannot
serve it: this module parses ``urdf/planar_2dof.urdf`` and its side data
``urdf/planar_2dof.toml`` (armature, gravity) with the standard library and writes the
Lagrangian dynamics of a two-link planar arm with revolute joints about z:

.. math::
    M(q)\,\ddot q + C(q, \dot q)\,\dot q + G(q) = \tau,\qquad
    M = \begin{bmatrix} b_1 + b_2 \cos q_2 & b_3 + b_4 \cos q_2 \\ b_3 + b_4 \cos q_2 & b_5 \end{bmatrix}

with, for link i of mass m_i, centre of mass c_i along its x axis and moment I_i about
it (a fixed child, the elbow motor, lumped into its parent link), a_1 the distance of
joint 2 from joint 1 and r_i the armature (reflected rotor inertia):

* J_1 = I_1 + m_1 c_1² + (fixed children of link 1 about joint 1), J_2 = I_2 + m_2 c_2²;
* b_1 = J_1 + J_2 + m_2 a_1² + r_1, b_2 = 2 m_2 a_1 c_2, b_3 = J_2, b_4 = m_2 a_1 c_2,
  b_5 = J_2 + r_2;
* C(q, q̇) q̇ = h (−2 q̇_1 q̇_2 − q̇_2², q̇_1²) with h = m_2 a_1 c_2 sin q_2;
* G(q) = ∂V/∂q of V = −gᵀ Σ m p_com: with k_1 = m_1 c_1 + (children's m x) + m_2 a_1 and
  k_2 = m_2 c_2, G_1 = k_1 (g_x sin q_1 − g_y cos q_1) + k_2 (g_x sin q_12 − g_y cos q_12),
  G_2 = k_2 (g_x sin q_12 − g_y cos q_12), q_12 = q_1 + q_2.

The arm has no friction (its URDF has no ``<dynamics>`` tag); one with damping or
friction, links whose centre of mass is off their x axis, or joints not about z are
refused with a message: the closed form above would not hold for them. Units: SI
(kg, m, kg m², N m, rad).
"""

from __future__ import annotations

import tomllib
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

URDF_DIR = Path(__file__).resolve().parents[2] / "urdf"


@dataclass(frozen=True)
class ArmParameters:
    """The lumped parameters b1..b5 (kg m²), k1, k2 (kg m) and gravity (m/s², in the plane)."""

    b1: float
    b2: float
    b3: float
    b4: float
    b5: float
    k1: float
    k2: float
    gx: float
    gy: float


def _floats(text: str | None, count: int, where: str) -> list[float]:
    values = [float(t) for t in (text or " ".join(["0"] * count)).split()]
    if len(values) != count:
        raise ValueError(f"{where}: expected {count} numbers, got {text!r}")
    return values


def _link_inertial(link: ET.Element) -> tuple[float, float, float, float]:
    """(mass, com x, com y, izz about the com) of a link's <inertial> (zeros if none)."""
    inertial = link.find("inertial")
    if inertial is None:
        return 0.0, 0.0, 0.0, 0.0
    origin = inertial.find("origin")
    xyz = _floats(None if origin is None else origin.get("xyz"), 3, f"link {link.get('name')} inertial xyz")
    rpy = _floats(None if origin is None else origin.get("rpy"), 3, f"link {link.get('name')} inertial rpy")
    if any(rpy[:2]):
        raise ValueError(f"link {link.get('name')}: inertial frame tilted out of the plane (rpy {rpy})")
    mass = float(inertial.find("mass").get("value"))
    izz = float(inertial.find("inertia").get("izz"))
    return mass, xyz[0], xyz[1], izz


def arm_parameters(urdf: Path = URDF_DIR / "planar_2dof.urdf",
                   side_data: Path = URDF_DIR / "planar_2dof.toml") -> ArmParameters:
    """The closed form's parameters from the URDF and its side data (armature, gravity)."""
    root = ET.parse(urdf).getroot()
    links = {link.get("name"): link for link in root.findall("link")}
    joints = root.findall("joint")
    revolute = [j for j in joints if j.get("type") in ("revolute", "continuous")]
    if len(revolute) != 2:
        raise ValueError(f"{urdf}: a 2-DoF arm needs two revolute joints, found {len(revolute)}")
    for j in revolute:
        axis = _floats(j.find("axis").get("xyz") if j.find("axis") is not None else "1 0 0", 3, j.get("name"))
        if axis != [0.0, 0.0, 1.0]:
            raise ValueError(f"joint {j.get('name')}: the closed form needs the z axis, got {axis}")
        if j.find("dynamics") is not None:
            raise ValueError(f"joint {j.get('name')} has damping/friction, which the closed form does not model")
    # Body i = the child link of revolute joint i plus its fixed descendants (in its frame).
    bodies = []
    for j in revolute:
        name = j.find("child").get("link")
        members = [(name, 0.0, 0.0)]
        for fixed in joints:
            if fixed.get("type") == "fixed" and fixed.find("parent").get("link") == name:
                o = fixed.find("origin")
                ox, oy, _ = _floats(None if o is None else o.get("xyz"), 3, fixed.get("name"))
                members.append((fixed.find("child").get("link"), ox, oy))
        m = mx = my = jz = 0.0
        for link_name, ox, oy in members:
            mi, cx, cy, izz = _link_inertial(links[link_name])
            px, py = ox + cx, oy + cy
            m, mx, my, jz = m + mi, mx + mi * px, my + mi * py, jz + izz + mi * (px**2 + py**2)
        if abs(my) > 1e-12:
            raise ValueError(f"body of joint {j.get('name')}: centre of mass off the link's x axis (m y = {my})")
        bodies.append((m, mx, jz))
    origin2 = revolute[1].find("origin")
    a1, a1y, _ = _floats(None if origin2 is None else origin2.get("xyz"), 3, revolute[1].get("name"))
    if abs(a1y) > 1e-12:
        raise ValueError(f"joint {revolute[1].get('name')} is off link 1's x axis (y = {a1y})")
    side = tomllib.loads(side_data.read_text())
    armature = [float(side.get("armature", {}).get(j.get("name"), 0.0)) for j in revolute]
    gx, gy, gz = (float(g) for g in side.get("gravity", [0.0, 0.0, -9.81]))
    if abs(gz) > 1e-12:
        raise ValueError(f"gravity {gx, gy, gz} has a component along the joint axes")
    (m1, mx1, J1), (m2, mx2, J2) = bodies
    return ArmParameters(b1=J1 + J2 + m2 * a1**2 + armature[0], b2=2 * a1 * mx2, b3=J2, b4=a1 * mx2,
                         b5=J2 + armature[1], k1=mx1 + m2 * a1, k2=mx2, gx=gx, gy=gy)


def mass_matrix(p: ArmParameters, q: ca.SX) -> ca.SX:
    """M(q) (2, 2), kg m²."""
    c2 = ca.cos(q[1])
    m12 = p.b3 + p.b4 * c2
    return ca.vertcat(ca.horzcat(p.b1 + p.b2 * c2, m12), ca.horzcat(m12, p.b5))


def coriolis_times_v(p: ArmParameters, q: ca.SX, v: ca.SX) -> ca.SX:
    """C(q, q̇) q̇ (2,), N m."""
    h = p.b4 * ca.sin(q[1])
    return ca.vertcat(-h * (2 * v[0] * v[1] + v[1] ** 2), h * v[0] ** 2)


def gravity(p: ArmParameters, q: ca.SX) -> ca.SX:
    """G(q) (2,), N m."""
    q12 = q[0] + q[1]
    g2 = p.k2 * (p.gx * ca.sin(q12) - p.gy * ca.cos(q12))
    return ca.vertcat(p.k1 * (p.gx * ca.sin(q[0]) - p.gy * ca.cos(q[0])) + g2, g2)


def acceleration(p: ArmParameters, q: ca.SX, v: ca.SX, tau: ca.SX) -> ca.SX:
    """q̈ = M⁻¹ (τ − C q̇ − G) (2,), rad/s², by the explicit 2×2 inverse."""
    M = mass_matrix(p, q)
    rhs = tau - coriolis_times_v(p, q, v) - gravity(p, q)
    det = M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]
    return ca.vertcat(M[1, 1] * rhs[0] - M[0, 1] * rhs[1], M[0, 0] * rhs[1] - M[1, 0] * rhs[0]) / det


def acceleration_function(p: ArmParameters | None = None) -> ca.Function:
    """casadi Function (q, v, tau) -> q̈ of the closed form."""
    p = arm_parameters() if p is None else p
    q, v, tau = ca.SX.sym("q", 2), ca.SX.sym("v", 2), ca.SX.sym("tau", 2)
    return ca.Function("closed_form_aba", [q, v, tau], [acceleration(p, q, v, tau)], ["q", "v", "tau"], ["a"])
