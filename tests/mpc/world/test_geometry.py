"""The distance formulas: exact ones equal coal's distances between the same shapes, the
conservative ones are never above them (and equal where they are meant to be exact), the
smooth min and max are lower bounds within a fraction of ε, exact away from ties, and the
CasADi and NumPy forms agree."""

import casadi as ca
import coal
import numpy as np
import pinocchio as pin
import pytest

from mpc.world import geometry as geo

EPS = 1e-3
#: coal's GJK-based shape distances are exact to about this (m).
COAL_TOLERANCE = 1e-6
#: what the regularised norm takes off every distance (m), and coal's tolerance.
TOLERANCE = COAL_TOLERANCE + geo.NORM_REGULARISATION


def _coal(shape1, M1, shape2, M2):
    def tf(M):
        return coal.Transform3s(np.asarray(M.rotation), np.asarray(M.translation))

    return coal.distance(shape1, tf(M1), shape2, tf(M2), coal.DistanceRequest(), coal.DistanceResult())


def _capsule_pose(a, b):
    """The coal frame of a capsule along [a, b]: centred, z along the segment."""
    z = (b - a) / np.linalg.norm(b - a)
    x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    return pin.SE3(np.column_stack([x, np.cross(z, x), z]), 0.5 * (a + b))


def _random_pose(rng):
    return pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(scale=0.3, size=3))


def test_segment_segment_is_the_distance_of_the_closest_points(rng):
    r = 0.01
    for k in range(300):
        a1, b1, a2 = rng.normal(scale=0.3, size=(3, 3))
        if k % 3 == 0:  # parallel (or anti-parallel) segments
            b2 = a2 + rng.choice([-1.0, 1.0]) * rng.uniform(0.2, 2.0) * (b1 - a1)
        else:
            b2 = rng.normal(scale=0.3, size=3)
        d = geo.segment_segment(geo.NUMERIC, a1, b1, a2, b2)
        exact = _coal(coal.Capsule(r, np.linalg.norm(b1 - a1)), _capsule_pose(a1, b1),
                      coal.Capsule(r, np.linalg.norm(b2 - a2)), _capsule_pose(a2, b2)) + 2 * r
        if exact > 0:
            assert d == pytest.approx(exact, abs=TOLERANCE)


def test_point_segment_point_box_and_point_cylinder_are_exact(rng):
    r = 0.001
    for _ in range(200):
        p = rng.normal(scale=0.4, size=3)
        a, b = rng.normal(scale=0.3, size=(2, 3))
        M = _random_pose(rng)
        R, c = np.asarray(M.rotation), np.asarray(M.translation)
        half = rng.uniform(0.05, 0.3, size=3)
        radius, half_length = rng.uniform(0.05, 0.3, size=2)
        here = pin.SE3(np.eye(3), p)
        cases = [
            (geo.point_segment(geo.NUMERIC, p, a, b),
             _coal(coal.Sphere(r), here, coal.Capsule(1e-9, np.linalg.norm(b - a)), _capsule_pose(a, b))),
            (geo.point_box(geo.NUMERIC, p, c, R, half), _coal(coal.Sphere(r), here, coal.Box(*(2 * half)), M)),
            (geo.point_cylinder(geo.NUMERIC, p, c, R, radius, half_length),
             _coal(coal.Sphere(r), here, coal.Cylinder(radius, 2 * half_length), M)),
        ]
        for value, exact in cases:
            if exact > 0:  # coal's penetration depth of a ball is not a point's signed distance
                assert value == pytest.approx(exact + r, abs=TOLERANCE)


def test_a_point_inside_a_box_has_minus_its_depth():
    half = np.array([0.1, 0.2, 0.3])
    d = geo.point_box(geo.NUMERIC, np.array([0.05, 0.0, 0.0]), np.zeros(3), np.eye(3), half)
    assert d == pytest.approx(-0.05)
    inside = geo.point_cylinder(geo.NUMERIC, np.array([0.0, 0.0, 0.25]), np.zeros(3), np.eye(3), 0.1, 0.3)
    assert inside == pytest.approx(-0.05)


def test_the_conservative_forms_are_never_above_the_exact_distance(rng):
    r = 0.01
    for _ in range(300):
        a, b = rng.normal(scale=0.4, size=(2, 3))
        M = _random_pose(rng)
        R, c = np.asarray(M.rotation), np.asarray(M.translation)
        half = rng.uniform(0.05, 0.3, size=3)
        radius, half_length = rng.uniform(0.05, 0.3, size=2)
        capsule, at = coal.Capsule(r, np.linalg.norm(b - a)), _capsule_pose(a, b)
        box = _coal(capsule, at, coal.Box(*(2 * half)), M) + r
        cyl = _coal(capsule, at, coal.Cylinder(radius, 2 * half_length), M) + r
        assert geo.segment_box(geo.NUMERIC, a, b, c, R, half, EPS) <= box + COAL_TOLERANCE
        assert geo.segment_cylinder(geo.NUMERIC, a, b, c, R, radius, half_length) <= cyl + COAL_TOLERANCE
        n = R[:, 2]
        low = min(n @ (a - c), n @ (b - c))
        assert low - EPS / 2 <= geo.segment_halfspace(geo.NUMERIC, a, b, c, n, EPS) <= low + 1e-15


def test_the_box_bound_is_exact_above_a_face_and_the_cylinder_bound_beside_its_side():
    half = np.array([0.2, 0.2, 0.05])
    a, b = np.array([-0.1, 0.0, 0.15]), np.array([0.1, 0.05, 0.25])  # above the top face
    assert geo.segment_box(geo.NUMERIC, a, b, np.zeros(3), np.eye(3), half, EPS) == pytest.approx(0.1, abs=TOLERANCE)
    a, b = np.array([0.3, 0.0, -0.1]), np.array([0.4, 0.0, 0.1])  # beside the cylinder's side
    beside = geo.segment_cylinder(geo.NUMERIC, a, b, np.zeros(3), np.eye(3), 0.1, 0.2)
    assert beside == pytest.approx(0.2, abs=TOLERANCE)


def test_smooth_min_and_max_are_lower_bounds_exact_away_from_ties(rng):
    for x, y in rng.normal(scale=0.01, size=(200, 2)):
        assert min(x, y) - EPS / 2 <= geo.smooth_min(geo.NUMERIC, x, y, EPS) <= min(x, y) + 1e-15
        assert max(x, y) - 0.18 * EPS <= geo.smooth_max(geo.NUMERIC, x, y, EPS) <= max(x, y) + 1e-15
        if abs(x - y) >= 2 * EPS:  # exact away from ties
            assert geo.smooth_min(geo.NUMERIC, x, y, EPS) == pytest.approx(min(x, y), abs=1e-15)
            assert geo.smooth_max(geo.NUMERIC, x, y, EPS) == pytest.approx(max(x, y), abs=1e-15)
    assert geo.norm(geo.NUMERIC, np.zeros(3)) == 0.0


@pytest.mark.parametrize("formula, shapes", [
    (geo.segment_segment, [3, 3, 3, 3]),
    (geo.point_segment, [3, 3, 3]),
    (lambda ops, p, c, R: geo.point_box(ops, p, c, R, np.array([0.1, 0.2, 0.3])), [3, 3, (3, 3)]),
    (lambda ops, a, b, c, R: geo.segment_box(ops, a, b, c, R, np.array([0.1, 0.2, 0.3]), EPS), [3, 3, 3, (3, 3)]),
    (lambda ops, p, c, R: geo.point_cylinder(ops, p, c, R, 0.1, 0.2), [3, 3, (3, 3)]),
    (lambda ops, a, b, c, R: geo.segment_cylinder(ops, a, b, c, R, 0.1, 0.2), [3, 3, 3, (3, 3)]),
    (lambda ops, a, b, o, n: geo.segment_halfspace(ops, a, b, o, n, EPS), [3, 3, 3, 3]),
])
def test_the_casadi_and_numpy_forms_agree(formula, shapes, rng):
    symbols = [ca.SX.sym(f"x{i}", *(s if isinstance(s, tuple) else (s, 1))) for i, s in enumerate(shapes)]
    f = ca.Function("f", symbols, [formula(geo.SYMBOLIC, *symbols)])
    for _ in range(50):
        values = [pin.exp3(rng.normal(size=3)) if isinstance(s, tuple) else rng.normal(scale=0.3, size=s)
                  for s in shapes]
        assert float(f(*values)) == pytest.approx(formula(geo.NUMERIC, *values), abs=1e-12)
