"""toolkit.inertias: the rigid-body test of a link's inertia and the scale of a robot's."""

import numpy as np

from toolkit.inertias import inertia_fault, rigid_body_fault, robot_inertia_scale


def test_inertia_fault_rules():
    assert inertia_fault(1.0, np.diag([1.0, 2.0, 3.0])) is None  # 3 = 1 + 2: a flat plate
    assert inertia_fault(0.0, np.diag([1.0, 1.0, 1.0])) is None
    assert "triangle" in inertia_fault(1.0, np.diag([1.0, 1.0, 2.1]))
    assert "symmetric" in inertia_fault(1.0, np.array([[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]))
    assert "mass must be >= 0" in inertia_fault(-1.0, np.eye(3))


def test_a_fault_negligible_next_to_the_robots_inertias_is_accepted():
    placeholder = np.full((3, 3), 1e-6)  # moments 0, 0, 3e-6: breaks the triangle inequality
    assert "triangle" in inertia_fault(0.1, placeholder)
    assert rigid_body_fault(0.1, placeholder, robot_scale=10.0, where="link 'foot'") is None
    assert "triangle" in rigid_body_fault(0.1, placeholder, robot_scale=1e-6, where="link 'foot'")
    assert robot_inertia_scale([np.eye(3), 2 * np.eye(3), np.full((3, 3), np.nan)]) == 6.0
    assert robot_inertia_scale([]) == 0.0
