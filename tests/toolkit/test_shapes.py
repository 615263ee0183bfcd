"""Solids beside the robot: a shape's fields checked, naming the field."""

from __future__ import annotations

import pytest

from toolkit.exceptions import DimensionError, ParameterError
from toolkit.shapes import SHAPE_KINDS, Shape


def test_a_shape_has_its_kinds_sizes_and_node():
    s = Shape("crate", "obstacles", "box", [0.1, 0.2, 0.3])
    assert s.node == "pinmpc/obstacles/crate" and not s.moving and s.size.dtype == float
    assert Shape("c", "collision", "sphere", [0.1], frame="tool0").moving
    assert set(SHAPE_KINDS) == {"sphere", "box", "capsule", "cylinder", "plane"}


@pytest.mark.parametrize("kwargs, match", [
    (dict(kind="cone", size=[1.0]), "kind must be one of sphere, box, capsule, cylinder, plane"),
    (dict(kind="box", size=[1.0, 2.0]), r"shape 's': size \(m\) must have shape \(3,\)"),
    (dict(kind="sphere", size=[-0.1]), "size must be > 0 m"),
    (dict(kind="sphere", size=[0.1], opacity=0.0), r"opacity must be in \(0, 1\]"),
    (dict(kind="sphere", size=[0.1], color=(2, 0, 0)), r"color must be RGB in \[0, 1\]"),
    (dict(kind="sphere", size=[0.1], frame="link2", path=lambda t: t), "not both"),
    (dict(kind="sphere", size=[0.1], name="a/b"), "name must be a non-empty name without '/'"),
])
def test_bad_shapes_are_refused_naming_the_field(kwargs, match):
    kwargs = {"name": "s", "group": "g", **kwargs}
    with pytest.raises((ParameterError, DimensionError), match=match):
        Shape(**kwargs)
