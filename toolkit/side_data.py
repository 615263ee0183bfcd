"""Side data of a robot (the ``<stem>.toml`` beside its URDF) and the file schemas' errors.

URDF has no tag for a joint's armature (reflected rotor inertia k_r² I_m, kg m²), the
world's gravity (m/s²) or a default end-effector frame: the side data supplies them.
Closed-chain robots add sections of their own (``parallel``, ``geometry``, ``loop``),
checked here only as tables and in full by their model (:mod:`toolkit.pgk6.schema`).

Every file is checked by a pydantic schema (:class:`Schema`: strict types, unknown keys
refused); :func:`validate` turns the first violation into the project's own exception
with a one-line message naming the file and the field, e.g.
``pgk6_geometry.toml: rod.length: must be > 0 (got -0.6)``.
"""

from __future__ import annotations

import tomllib
import typing
from pathlib import Path
from typing import Annotated, Any, TypeVar

import numpy as np
import pinocchio as pin
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from .exceptions import PinmpcError, RobotLoadError

__all__ = ["Finite", "NonNegative", "Positive", "Schema", "SideData", "Vector3", "apply_side_data",
           "read_side_data", "validate"]

#: A finite float (TOML integers are accepted, strings and booleans are not).
Finite = Annotated[float, Field(allow_inf_nan=False)]
#: A finite float > 0.
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
#: A finite float ≥ 0.
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
#: Three finite floats.
Vector3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]

M = TypeVar("M", bound=BaseModel)


class Schema(BaseModel):
    """Base of the file schemas: strict types (no "1.0" for 1.0), unknown keys refused."""

    model_config = ConfigDict(strict=True, extra="forbid", frozen=True)


class SideData(Schema):
    """The side data every robot may carry (SI units)."""

    description: str = ""
    end_effector: str | None = None
    gravity: Vector3 | None = None
    armature: dict[str, NonNegative] = {}
    # Sections of closed-chain robots, validated by their own schema.
    generated_from: str | None = None
    parallel: dict[str, Any] | None = None
    geometry: dict[str, Any] | None = None
    loop: list[dict[str, Any]] | None = None


def validate(schema: type[M], data: Any, source: str | Path, error: type[PinmpcError] = RobotLoadError,
             *, at: str = "") -> M:
    """``schema`` validated from ``data``; raises ``error`` naming ``source`` and the field.

    ``at`` prefixes the field path when ``data`` is a section of a larger file.
    """
    try:
        return schema.model_validate(data)
    except ValidationError as exc:
        raise error(f"{source}: {_describe(exc.errors(include_url=False)[0], schema, at)}") from None


# pydantic's type errors in TOML's words.
_TOML_TYPES = {"float_type": "a number", "int_type": "an integer", "string_type": "a string", "bool_type": "a boolean",
               "list_type": "an array", "dict_type": "a table", "model_type": "a table"}


def _describe(err: dict[str, Any], schema: type[BaseModel], at: str) -> str:
    """``field.path: what is wrong (got value)`` for one pydantic error."""
    loc = tuple(err["loc"])
    path = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in loc).lstrip(".")
    path = ".".join(p for p in (at, path) if p) or "(top level)"
    kind, ctx = err["type"], err.get("ctx", {})
    bounds = {"greater_than": ">", "greater_than_equal": ">=", "less_than": "<", "less_than_equal": "<="}
    if kind == "missing":
        return f"{path}: required, missing"
    if kind == "extra_forbidden":
        known = _known_keys(schema, loc[:-1])
        return f"{path}: unknown key" + (f" (known: {', '.join(known)})" if known else "")
    if kind in bounds:
        limit = next(iter(ctx.values()))
        phrase = f"must be {bounds[kind]} {limit:g}" if isinstance(limit, (int, float)) else err["msg"]
    elif kind in ("too_short", "too_long"):
        size = ctx.get("min_length", ctx.get("max_length"))
        bound = "at least" if kind == "too_short" else "at most"
        phrase = f"must have {bound} {size} items, not {ctx['actual_length']}"
    elif kind in _TOML_TYPES:
        phrase = f"must be {_TOML_TYPES[kind]}"
    else:
        phrase = err["msg"].removeprefix("Value error, ").replace("Input should be", "must be")
    got = repr(err.get("input"))
    return f"{path}: {phrase} (got {got if len(got) <= 60 else got[:57] + '...'})"


def _known_keys(schema: type[BaseModel], loc: tuple) -> list[str]:
    """Field names of the (nested) model at ``loc``, for an unknown-key message."""
    model: type[BaseModel] | None = schema
    for part in loc:
        if isinstance(part, int):
            continue
        field = model.model_fields.get(part) if model is not None else None
        model = _inner_model(field.annotation) if field is not None else None
    return sorted(model.model_fields) if model is not None else []


def _inner_model(annotation: Any) -> type[BaseModel] | None:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in typing.get_args(annotation):  # list[X], X | None, dict[str, X]
        found = _inner_model(arg)
        if found is not None:
            return found
    return None


def read_side_data(urdf_path: Path) -> dict:
    """The side data beside ``urdf_path`` (``{}`` if none), checked against :class:`SideData`.

    Returns the file's tables as read (the closed-chain sections are for their model).
    """
    side = urdf_path.with_suffix(".toml")
    if not side.is_file():
        return {}
    try:
        data = tomllib.loads(side.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise RobotLoadError(f"{side}: {exc}") from None
    validate(SideData, data, side)
    return data


def apply_side_data(model: pin.Model, side: dict, source: Path) -> None:
    """Set armature (kg m² or kg per joint DoF) and gravity (m/s²) of ``model`` from side data."""
    toml_path = source.with_suffix(".toml")
    checked = validate(SideData, side, toml_path)
    for joint, value in checked.armature.items():
        if not model.existJointName(joint):
            raise RobotLoadError(f"{toml_path}: armature.{joint}: unknown joint '{joint}'")
        jid = model.getJointId(joint)
        iv, nvj = model.idx_vs[jid], model.nvs[jid]
        arm = np.array(model.armature)
        arm[iv : iv + nvj] = value
        model.armature = arm
    if checked.gravity is not None:
        model.gravity = pin.Motion(np.array(checked.gravity), np.zeros(3))
