"""The numbers of a URDF's links and joints, read before urdfdom, and the rigid-body test of
a link's inertia.

urdfdom drops an <inertial> it cannot parse (e.g. mass="nan", leaving a massless link) and
refuses a bad joint number without saying where; :func:`check_link_numbers` names the link
or the joint and the attribute. :func:`inertia_fault` says why a (mass, inertia) pair is not
a rigid body.
"""

from __future__ import annotations

import logging
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np

from .exceptions import InvalidURDFError

__all__ = ["INERTIA_TOLERANCE", "NEGLIGIBLE_INERTIA", "check_link_numbers", "inertia_fault", "rigid_body_fault",
           "robot_inertia_scale"]

logger = logging.getLogger("toolkit.robot")


#: Relative tolerance of the inertia checks: URDF exporters round the moments, so a thin
#: rod's or a disc's equality cases (I3 = I1 + I2) come out a few ulps off.
INERTIA_TOLERANCE = 1e-6
#: A link's inertia fault smaller than this fraction of the robot's largest link inertia
#: (trace) is negligible for the dynamics: logged, not refused. Placeholder inertials such
#: as anymal's (1e-6 in all six entries, whose moments 0, 0, 3e-6 break the triangle
#: inequality) are common in URDFs written for simulators that refuse zero inertia.
NEGLIGIBLE_INERTIA = 1e-5
_INERTIA_FIELDS = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
#: Numeric attributes of a joint's elements (urdfdom refuses a bad one without saying where).
_JOINT_NUMBERS = {"origin": ("xyz", "rpy"), "axis": ("xyz",), "limit": ("lower", "upper", "effort", "velocity"),
                  "dynamics": ("damping", "friction")}


def _numbers(text: str | None, count: int, where: str, path: Path) -> list[float]:
    """``count`` finite numbers from an attribute's text, else InvalidURDFError naming ``where``."""
    try:
        values = [float(t) for t in (text or "").split()]
    except ValueError:
        raise InvalidURDFError(f"{path}: {where} = {text!r} is not {'a number' if count == 1 else f'{count} numbers'}"
                               ) from None
    if len(values) != count:
        raise InvalidURDFError(f"{path}: {where} = {text!r} must hold {count} number{'s' * (count > 1)}")
    if not all(np.isfinite(values)):
        raise InvalidURDFError(f"{path}: {where} = {text!r} must be finite")
    return values


def inertia_fault(mass: float, inertia: np.ndarray, tolerance: float | None = None) -> str | None:
    """Why (mass kg, rotational inertia about the centre of mass kg m², 3x3) is not a rigid
    body, or None if it is.

    A rigid body has m >= 0 and a symmetric positive semi-definite inertia whose principal
    moments satisfy the triangle inequality I3 <= I1 + I2 (equality: a thin rod or a flat
    disc; all zero: a point mass). A massless link with rotational inertia is accepted: it
    idealises a body whose mass is negligible but whose inertia is not (a flywheel, a
    rotor), so mass and inertia are checked independently. ``tolerance`` (kg m²): how far
    a moment may be below 0 or above the sum of the other two; default
    :data:`INERTIA_TOLERANCE` times the sum of the moments.
    """
    if not (np.isfinite(mass) and np.all(np.isfinite(inertia))):
        return f"mass {mass} and inertia must be finite"
    if mass < 0:
        return f"mass must be >= 0, got {mass}"
    scale = float(np.abs(inertia).max())
    if not np.allclose(inertia, inertia.T, rtol=0.0, atol=INERTIA_TOLERANCE * scale):
        return "inertia must be symmetric"
    moments = np.linalg.eigvalsh(0.5 * (inertia + inertia.T))
    tol = INERTIA_TOLERANCE * float(np.sum(np.abs(moments))) if tolerance is None else tolerance
    if moments[0] < -tol:
        return f"inertia is not positive semi-definite (principal moments {moments})"
    if moments[2] > moments[0] + moments[1] + tol:
        return (f"inertia violates the triangle inequality: principal moment {moments[2]:.6g} exceeds the sum of "
                f"the other two {moments[0]:.6g} + {moments[1]:.6g}")
    return None


def rigid_body_fault(mass: float, inertia: np.ndarray, robot_scale: float, where: str) -> str | None:
    """:func:`inertia_fault` at its own tolerance; a fault below :data:`NEGLIGIBLE_INERTIA`
    of the robot's largest inertia ``robot_scale`` (kg m²) is logged and accepted."""
    fault = inertia_fault(mass, inertia)
    if fault is None or not np.all(np.isfinite(inertia)) or not np.isfinite(mass) or mass < 0:
        return fault
    if inertia_fault(mass, inertia, NEGLIGIBLE_INERTIA * robot_scale) is None:
        logger.info("%s: %s, negligible next to the robot's largest link inertia (%.3g kg m²): accepted",
                       where, fault, robot_scale)
        return None
    return fault


def _trace(inertia: np.ndarray) -> float:
    return float(np.trace(inertia)) if np.all(np.isfinite(inertia)) else 0.0


def robot_inertia_scale(inertias: Any) -> float:
    """The largest trace of the link inertias (kg m²; 0 for none): the scale of a robot's inertias."""
    return max((_trace(I) for I in inertias), default=0.0)


def check_link_numbers(path: Path, root: ET.Element) -> None:
    """The raw numbers of every <inertial> and joint element, read before urdfdom (which
    drops an inertial it cannot parse, e.g. mass="nan", leaving a massless link)."""
    bodies: list[tuple[str, float, np.ndarray]] = []
    for link in root.findall("link"):
        name = link.get("name")
        for inertial in link.findall("inertial"):
            at = f"link '{name}' <inertial>"
            origin = inertial.find("origin")
            if origin is not None:
                for attr in ("xyz", "rpy"):
                    if origin.get(attr) is not None:
                        _numbers(origin.get(attr), 3, f"{at} <origin {attr}>", path)
            mass_el, inertia_el = inertial.find("mass"), inertial.find("inertia")
            if mass_el is None or mass_el.get("value") is None:
                raise InvalidURDFError(f"{path}: {at} has no <mass value=...>")
            (mass,) = _numbers(mass_el.get("value"), 1, f"{at} <mass value>", path)
            if inertia_el is None:
                raise InvalidURDFError(f"{path}: {at} has no <inertia> element")
            values = {}
            for attr in _INERTIA_FIELDS:
                if inertia_el.get(attr) is None:
                    raise InvalidURDFError(f"{path}: {at} <inertia> has no {attr} attribute")
                (values[attr],) = _numbers(inertia_el.get(attr), 1, f"{at} <inertia {attr}>", path)
            I = np.array([[values["ixx"], values["ixy"], values["ixz"]],
                          [values["ixy"], values["iyy"], values["iyz"]],
                          [values["ixz"], values["iyz"], values["izz"]]])
            bodies.append((at, mass, I))
    robot_scale = robot_inertia_scale(I for _, _, I in bodies)
    for at, mass, I in bodies:
        fault = rigid_body_fault(mass, I, robot_scale, f"{path}: {at}")
        if fault is not None:
            raise InvalidURDFError(f"{path}: {at}: {fault}")
    for joint in root.findall("joint"):
        for tag, attrs in _JOINT_NUMBERS.items():
            for element in joint.findall(tag):
                for attr in attrs:
                    if element.get(attr) is not None:
                        _numbers(element.get(attr), 3 if attr in ("xyz", "rpy") else 1,
                                 f"joint '{joint.get('name')}' <{tag} {attr}>", path)
