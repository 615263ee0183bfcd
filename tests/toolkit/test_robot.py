"""The planar arm reproduces seed 001's Table 2.1 (docs/design.md, section "The 2-DoF planar arm"), and the
dynamics invariants hold on it."""

import numpy as np

from toolkit import dynamics
from toolkit.integrators import simulate


def seed_B(q):
    c2 = np.cos(q[1])
    return np.array([[200 + 50 * c2, 23.5 + 25 * c2], [23.5 + 25 * c2, 122.5]])


def seed_g(q):
    return np.array([784.8 * np.cos(q[0]) + 245.25 * np.cos(q[0] + q[1]), 245.25 * np.cos(q[0] + q[1])])


def seed_C(q, v, c1=-25.0):
    return c1 * np.sin(q[1]) * np.array([[v[1], v[0] + v[1]], [-v[0], 0.0]])


def test_mass_matrix_matches_seed(planar, rng):
    for _ in range(20):
        q = rng.uniform(-2 * np.pi, 2 * np.pi, 2)
        np.testing.assert_allclose(dynamics.mass_matrix(planar, q), seed_B(q), atol=1e-9, rtol=0)


def test_gravity_matches_seed(planar, rng):
    for _ in range(20):
        q = rng.uniform(-2 * np.pi, 2 * np.pi, 2)
        np.testing.assert_allclose(dynamics.gravity(planar, q), seed_g(q), atol=1e-9, rtol=0)
        # RNEA at rest is gravity as well.
        np.testing.assert_allclose(dynamics.inverse_dynamics(planar, q, np.zeros(2), np.zeros(2)), seed_g(q), atol=1e-9)


def test_coriolis_matches_corrected_seed(planar, rng):
    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, 2)
        v = rng.uniform(-5, 5, 2)
        Cv = dynamics.coriolis_matrix(planar, q, v) @ v
        np.testing.assert_allclose(Cv, seed_C(q, v) @ v, atol=1e-9)
        np.testing.assert_allclose(dynamics.nonlinear_effects(planar, q, v), Cv + seed_g(q), atol=1e-9)


def test_seed_misprint_is_not_what_we_compute(planar):
    # The seed prints -c1 sin(q1); at q1 != ±q2 it differs from the physics.
    q, v = np.array([0.3, 1.1]), np.array([1.0, -2.0])
    wrong = -(-25.0) * np.sin(q[0]) * np.array([[v[1], v[0] + v[1]], [-v[0], 0.0]]) @ v
    assert not np.allclose(dynamics.coriolis_matrix(planar, q, v) @ v, wrong, atol=1e-3)


def test_energy_conserved_without_input(planar):
    x0 = np.array([-5.0, -4.0, 0.0, 0.0])
    tau = np.zeros(2)

    def f(t, x):
        return dynamics.state_derivative(planar, x, tau)

    traj = simulate(f, x0, 5.0, t_eval=np.linspace(0, 5, 101))

    def energy(x):
        return dynamics.kinetic_energy(planar, x[:2], x[2:]) + dynamics.potential_energy(planar, x[:2])

    E = np.array([energy(x) for x in traj.x])
    # Relative to the energy swing of the motion (the absolute level depends on the datum).
    scale = max(abs(E[0]), np.ptp([dynamics.potential_energy(planar, x[:2]) for x in traj.x]))
    assert np.max(np.abs(E - E[0])) / scale < 1e-6
    # It really moved (energy exchanged between T and U).
    assert np.max([dynamics.kinetic_energy(planar, x[:2], x[2:]) for x in traj.x]) > 100.0


def test_friction_dissipates_energy(planar):
    fr = dynamics.JointFriction(viscous=20.0, coulomb=5.0)
    x0 = np.array([-5.0, -4.0, 0.0, 0.0])

    def f(t, x):
        return dynamics.state_derivative(planar, x, np.zeros(2), friction=fr)

    traj = simulate(f, x0, 3.0, t_eval=np.linspace(0, 3, 61), rtol=1e-8, atol=1e-8)
    E = [dynamics.kinetic_energy(planar, x[:2], x[2:]) + dynamics.potential_energy(planar, x[:2]) for x in traj.x]
    assert E[-1] < E[0] - 1.0
    assert np.all(np.diff(E) < 1e-6)
