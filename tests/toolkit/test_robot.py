"""The planar arm reproduces seed 001's Table 2.1 (docs/design.md, section "The 2-DoF planar arm"), and the
dynamics invariants hold on it; a URDF that is not one kinematic tree is refused naming its element."""

import numpy as np
import pytest

from toolkit import dynamics
from toolkit.exceptions import InvalidURDFError
from toolkit.integrators import simulate
from toolkit.robot import load_robot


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


def test_a_urdf_without_a_moving_joint_is_refused_by_name(tmp_path):
    """Before: loaded; `dynamics` printed empty matrices, `solve` and `mpc` a ValueError traceback."""
    path = tmp_path / "still.urdf"
    path.write_text('<?xml version="1.0"?><robot name="t"><link name="base"/><link name="a"><inertial><mass '
                    'value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>'
                    '<joint name="j" type="fixed"><parent link="base"/><child link="a"/></joint></robot>')
    with pytest.raises(InvalidURDFError, match=r"still\.urdf: no moving joint: nothing to simulate or control$"):
        load_robot(path)
    with pytest.raises(InvalidURDFError, match=r"planar_2dof\.urdf: no moving joint once joint1, joint2 are locked"):
        load_robot("planar_2dof", locked_joints=("joint1", "joint2"))


def test_joints_lock_at_their_neutral_or_given_positions(ur5):
    import pinocchio as pin
    import pytest

    from toolkit.exceptions import RobotLoadError
    from toolkit.robot import load_robot

    locked = load_robot("ur5", locked_joints={"shoulder_pan_joint": 0.5, "wrist_3_joint": None})
    assert locked.nv == 4 and "shoulder_pan_joint" not in locked.joint_names
    q = np.array([0.1, -0.4, 0.7, 0.2])
    full = np.concatenate([[0.5], q, [0.0]])
    ee = dynamics.frame_placement(locked, q, "tool0")[0]
    np.testing.assert_allclose(ee, dynamics.frame_placement(ur5, full, "tool0")[0], atol=1e-12)
    assert load_robot("ur5", locked_joints=("elbow_joint",)).nv == 5
    with pytest.raises(RobotLoadError, match="cannot lock joint.*'?nope.*joints: shoulder_pan_joint"):
        load_robot("ur5", locked_joints=("nope",))
    with pytest.raises(RobotLoadError, match=r"joint 'elbow_joint' locked at 9: .*within its limits \[-3.14"):
        load_robot("ur5", locked_joints={"elbow_joint": 9.0})
    with pytest.raises(RobotLoadError, match="finite"):
        load_robot("ur5", locked_joints={"elbow_joint": float("nan")})
    assert pin.neutral(locked.model).shape == (4,)


def test_a_robot_without_an_end_effector_says_how_to_name_one(tmp_path):
    import pytest

    from toolkit.exceptions import RobotLoadError
    from toolkit.robot import load_robot

    path = tmp_path / "two.urdf"
    path.write_text("""<?xml version="1.0"?><robot name="two"><link name="base"/>
      <joint name="j" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/>
        <limit lower="-1" upper="1" effort="5" velocity="2"/></joint>
      <link name="arm"><inertial><mass value="1"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/>
      </inertial></link>
      <joint name="tip_joint" type="fixed"><parent link="arm"/><child link="tip"/><origin xyz="0.3 0 0"/></joint>
      <link name="tip"/></robot>""")
    robot = load_robot(path)
    with pytest.raises(RobotLoadError) as err:
        robot.frame_id()
    message = str(err.value)
    assert "--frame" in message and f'end_effector = "NAME" in {tmp_path / "two.toml"}' in message
    assert message.endswith("frames at the ends of its chains: tip")
    (tmp_path / "two.toml").write_text('end_effector = "tip"\n')
    assert load_robot(path).frame_id() == robot.model.getFrameId("tip")


def test_a_name_a_joint_and_a_link_share_is_the_links_frame(tmp_path):
    import pinocchio as pin

    from toolkit.robot import load_robot

    path = tmp_path / "same.urdf"
    path.write_text("""<?xml version="1.0"?><robot name="same"><link name="base"/>
      <joint name="arm" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/>
        <origin xyz="0 0 0.1"/><limit lower="-1" upper="1" effort="5" velocity="2"/></joint>
      <link name="arm"><inertial><mass value="1"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/>
      </inertial></link></robot>""")
    robot = load_robot(path)
    assert sum(f.name == "arm" for f in robot.model.frames) == 2  # Pinocchio's getFrameId refuses the name
    frame = robot.model.frames[robot.frame_id("arm")]
    assert frame.name == "arm" and frame.type == pin.FrameType.BODY
    so100 = load_robot("so100")  # its wrist link and its jaw joint are both 'gripper'
    frame = so100.model.frames[so100.frame_id()]
    assert frame.name == "gripper" and frame.type == pin.FrameType.BODY


def test_a_urdf_by_path_resolves_package_meshes_from_the_folders_above_it():
    import pinocchio as pin

    from toolkit.robot import load_robot

    panda = load_robot("panda")
    by_path = load_robot(panda.urdf_path)
    assert panda.urdf_path.parent in by_path.package_dirs
    assert any((d / "example-robot-data").is_dir() for d in by_path.package_dirs)  # package://example-robot-data/...
    geometry = pin.buildGeomFromUrdf(by_path.model, str(by_path.urdf_path), pin.GeometryType.COLLISION,
                                     package_dirs=[str(d) for d in by_path.package_dirs])
    assert geometry.ngeoms > 0
