"""The Panda MJCF: Pinocchio and MuJoCo agree; the camera mount matches the paper."""

import mujoco
import numpy as np
import pinocchio as pin

from clhbvs_ros.core.robot_model import CameraMount, RobotModel, TAU_MAX, default_model_path


def test_pinocchio_matches_mujoco_on_fk_jacobian_gravity_and_mass():
    path = default_model_path()
    m = mujoco.MjModel.from_xml_path(path)
    d = mujoco.MjData(m)
    robot = RobotModel(path)
    bid = m.body("panda_link8").id
    rng = np.random.default_rng(0)
    for _ in range(50):
        q = rng.uniform(robot.q_min, robot.q_max)
        d.qpos[:] = q
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        kin = robot.kinematics(q)
        assert np.abs(kin.b_t_e - d.xpos[bid]).max() < 1e-9
        assert np.abs(kin.b_R_e - d.xmat[bid].reshape(3, 3)).max() < 1e-9
        jp, jr = np.zeros((3, 7)), np.zeros((3, 7))
        mujoco.mj_jacBody(m, d, jp, jr, bid)
        assert np.abs(kin.J - np.vstack([jp, jr])).max() < 1e-9
        assert np.abs(kin.g - d.qfrc_bias).max() < 1e-9
        M = np.zeros((7, 7))
        mujoco.mj_fullM(m, d, M)
        assert np.abs(robot.mass_matrix(q) - M).max() < 1e-9


def test_model_has_limits_and_no_damping_friction_or_armature():
    m = mujoco.MjModel.from_xml_path(default_model_path())
    assert np.allclose(m.actuator_ctrlrange[:, 1], TAU_MAX)
    assert np.all(m.dof_damping == 0) and np.all(m.dof_frictionloss == 0)
    assert np.all(m.dof_armature == 0)
    assert m.opt.timestep == 0.001


def test_modified_dh_kinematics():
    """FK from the model equals Franka's modified-DH chain (Craig convention)."""
    a = [0.0, 0.0, 0.0, 0.0825, -0.0825, 0.0, 0.088]
    dd = [0.333, 0.0, 0.316, 0.0, 0.384, 0.0, 0.0]
    al = [0.0, -np.pi / 2, np.pi / 2, np.pi / 2, -np.pi / 2, np.pi / 2, np.pi / 2]

    def T(a_, d_, al_, th):
        ca, sa, ct, st = np.cos(al_), np.sin(al_), np.cos(th), np.sin(th)
        return np.array([[ct, -st, 0, a_], [st * ca, ct * ca, -sa, -d_ * sa],
                         [st * sa, ct * sa, ca, d_ * ca], [0, 0, 0, 1]])
    robot = RobotModel()
    q = np.array([0.3, -0.5, 0.2, -2.0, 0.4, 1.8, -0.7])
    M = np.eye(4)
    for i in range(7):
        M = M @ T(a[i], dd[i], al[i], q[i])
    M = M @ T(0.0, 0.107, 0.0, 0.0)
    R, t = robot.ee_pose(q)
    assert np.allclose(R, M[:3, :3], atol=1e-12) and np.allclose(t, M[:3, 3], atol=1e-12)


def test_camera_mount_reproduces_the_papers_initial_camera_pose(paper):
    """FK(q0) with flange_T_camera gives the paper's c_R_b(0), c_t_b(0) (to its 4 digits)."""
    robot = RobotModel(paper.model_path)
    mount = CameraMount(paper.e_R_c, paper.e_t_c)
    c_R_b, c_t_b = mount.world_in_camera(*robot.ee_pose(paper.q0))
    c_R_b0 = np.array([[0.1425, -0.9586, 0.2467], [-0.8849, -0.2350, -0.4022],
                       [0.4435, -0.1610, -0.8817]])
    assert np.abs(c_R_b - c_R_b0).max() < 2e-4
    assert np.abs(c_t_b - [-0.0818, 0.5898, 0.3400]).max() < 2e-4
    # the MJCF's camera site is at the same pose
    model = robot.model
    fid = model.getFrameId("camera_color_optical_frame")
    data = model.createData()
    pin.framesForwardKinematics(model, data, paper.q0)
    b_R_c, b_t_c = mount.camera_in_world(*robot.ee_pose(paper.q0))
    assert np.allclose(data.oMf[fid].rotation, b_R_c, atol=1e-9)
    assert np.allclose(data.oMf[fid].translation, b_t_c, atol=1e-9)


def test_fr3_prefix_maps_joint_names():
    assert RobotModel(name_prefix="fr3_").joint_names[0] == "fr3_joint1"
    assert RobotModel().joint_names == [f"panda_joint{i}" for i in range(1, 8)]
