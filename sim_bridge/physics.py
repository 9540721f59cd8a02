"""ROS-free physics of the bridge: the Panda in MuJoCo behind a franka_ros2-like contract.

* Commands are 7 joint torques [N m]. With ``gravity_compensated_by_robot`` (default, like
  libfranka) the simulator adds g(q) itself, so commands are torques without gravity;
  otherwise commands are total torques.
* Every command is clamped to the torque limits (87/87/87/87/12/12/12 N m) and rate
  limited to 1000 N m/s, like the robot; each clamp is counted per joint.
* A command of the wrong length or with NaN/inf is rejected (the last good one is kept).
* Without a fresh command the arm *holds*: gravity compensation plus joint damping.
* franka_hardware without torque control (effort controller inactive, after a reflex): a
  stiff joint PD *position hold* at the configuration where it began
  (:meth:`BridgePhysics.hold_position`); torque control again with no torque until the
  first command (:meth:`BridgePhysics.release_position`).
* The plant (:mod:`clhbvs_ros.core.plant`, the offline simulator's definition): rotor
  inertia, friction applied as a joint torque each step, and the reported joint state
  with the plant's noise and encoder quantisation.
"""

import mujoco
import numpy as np

from clhbvs_ros.core.limits import TorqueLimiter
from clhbvs_ros.core.plant import IDEAL
from clhbvs_ros.core.robot_model import CameraMount

from .scene import build_scene, SCENE_GROUP


class CommandError(ValueError):
    """A rejected torque command (the message names what is wrong)."""


def validate_command(values, n=7):
    """Return the command as a float array, or raise CommandError naming the problem."""
    try:
        tau = np.asarray(values, dtype=float).ravel()
    except (TypeError, ValueError):
        raise CommandError("command is not numeric") from None
    if tau.size != n:
        raise CommandError(f"command has {tau.size} values, expected {n}")
    bad = np.where(~np.isfinite(tau))[0]
    if bad.size:
        raise CommandError(f"command value {tau[bad[0]]} for joint {bad[0] + 1} is not finite")
    return tau


class BridgePhysics:
    """The simulated arm, camera and ground truth, stepped one physics tick at a time.

    Parameters
    ----------
    scenario : :class:`~clhbvs_ros.core.scenario.Scenario` (scene, camera, q0).
    gravity_compensated_by_robot : True: add g(q) to commands (libfranka); False: commands
        are total torques.
    hold_damping : (7,) joint damping of the hold mode [N m s / rad].
    limit_torques : apply the robot's torque and rate limits.
    q0 : initial joint configuration (default: the scenario's).
    armature : (7,) rotor inertia [kg m^2] overriding the plant's (None: the plant's).
    plant : :class:`~clhbvs_ros.core.plant.Plant` (None: ``ideal``, the paper's).
    seed : seed of the joint-state noise.

    """

    def __init__(self, scenario, gravity_compensated_by_robot=True,
                 hold_damping=(10.0, 10.0, 10.0, 10.0, 3.0, 3.0, 3.0), limit_torques=True,
                 q0=None, armature=None, plant=None, seed=0):
        self.sc = scenario
        self.model = build_scene(scenario)
        self.data = mujoco.MjData(self.model)
        self.dt = float(self.model.opt.timestep)
        self.robot_comp = bool(gravity_compensated_by_robot)
        self.hold_damping = np.asarray(hold_damping, dtype=float)
        self.limit_torques = bool(limit_torques)
        self.q0 = np.asarray(scenario.q0 if q0 is None else q0, dtype=float)
        self.limiter = TorqueLimiter(dt=self.dt)
        self.mount = CameraMount(scenario.true_e_R_c, scenario.true_e_t_c)   # the real mount
        self.flange_id = self.model.body(scenario.ee_frame).id
        # every body but the world is the robot's (desk and tag are world geoms)
        self._robot_bodies = np.arange(1, self.model.nbody)
        # actuator force limits are the limiter's job (it counts); MuJoCo must not clip
        self.model.actuator_ctrllimited[:] = 0
        self.model.jnt_actfrclimited[:] = 0
        self.plant = IDEAL if plant is None else plant
        self.plant.apply_to_model(self.model)
        if armature is not None:         # reflected rotor inertia of the joints [kg m^2]
            self.model.dof_armature[:7] = np.asarray(armature, dtype=float)
        self.seed = seed
        #: franka_hardware's position hold (the robot's own joint impedance): stiff PD
        #: gains [N m/rad], [N m s/rad], critically damped or more on the paper's links
        self.hold_stiffness = np.array([600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0])
        self.hold_pd_damping = np.array([50.0, 50.0, 40.0, 30.0, 8.0, 4.0, 1.0])
        self.reset()

    # -- state -------------------------------------------------------------------------
    def reset(self, q=None):
        """Back to the initial configuration (or q) at rest, t = 0, no command (hold)."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = self.q0 if q is None else q
        mujoco.mj_forward(self.model, self.data)
        self.command = None
        self.holding = True
        self.hold_q = None            # position hold target (None: no position hold)
        self.zero_until_command = False   # torque control, no command yet: no torque
        self.applied = np.zeros(7)
        # the rate limit starts from what is commanded at rest: 0, or g(q0) when commands
        # are total torques (the robot does not compensate gravity)
        self.limiter.reset(None if self.robot_comp else self.data.qfrc_gravcomp.copy())
        self.steps = 0
        self.rng = np.random.default_rng([self.seed, 19])

    @property
    def time(self):
        """Simulated time [s]."""
        return float(self.data.time)

    def set_command(self, values):
        """Store a new command (validated); raises CommandError and keeps the old one."""
        self.command = validate_command(values)
        self.holding = False

    def hold(self):
        """Switch to the hold mode (gravity compensation + damping) until a new command."""
        self.holding = True

    def hold_position(self, q=None):
        """Position hold at q (default: the configuration now), the command dropped.

        What franka_hardware does when torque control stops (effort controller
        deactivated, a reflex): the robot holds position by itself.
        """
        self.hold_q = np.array(self.data.qpos[:7] if q is None else q, dtype=float)
        self.command = None
        self.holding = True

    def release_position(self):
        """Torque control again: no torque (gravity compensated) until the first command.

        forward_command_controller's activation resets its buffer to NaN: franka_hardware
        applies no torque until a command comes.
        """
        self.hold_q = None
        self.command = None
        self.holding = False
        self.zero_until_command = True
        self.limiter.reset(None)                     # a new command stream, from zero

    def _set_gravcomp(self, on):
        self.model.body_gravcomp[self._robot_bodies] = 1.0 if on else 0.0

    def step(self):
        """Apply the command (or the hold torque) for one tick and integrate.

        The limits act on what the robot is commanded: torques without gravity when it
        compensates gravity itself, total torques otherwise (then the hold's gravity
        compensation counts as commanded, so that a first total command does not sag).
        """
        d = self.data
        holding = self.holding or self.command is None
        if self.hold_q is not None:                  # franka_hardware's position hold
            tau = self.hold_stiffness * (self.hold_q - d.qpos[:7]) - \
                self.hold_pd_damping * d.qvel[:7]
            gravcomp = True
        elif self.command is None and self.zero_until_command:
            tau = np.zeros(7)                        # active, buffer NaN: no torque
            gravcomp = True
            holding = False
        elif holding:
            tau = -self.hold_damping * d.qvel
            gravcomp = True
        else:
            tau = self.command
            gravcomp = self.robot_comp
        if self.hold_q is not None:
            # the robot's own controller, not a command: no rate limit; the command's rate
            # limit starts again from zero at release_position
            tau = np.clip(tau, -self.limiter.tau_max, self.limiter.tau_max)
        elif self.limit_torques:
            if holding and not self.robot_comp:
                tau, _ = self.limiter(tau + d.qfrc_gravcomp)
                tau = tau - d.qfrc_gravcomp
            else:
                tau, _ = self.limiter(tau)
        self._set_gravcomp(gravcomp)
        d.ctrl[:] = tau
        self.applied = tau
        if self.plant.friction is not None:          # Gaz 2019 friction, a joint torque
            d.qfrc_applied[:7] = self.plant.friction_torque(d.qvel[:7])
        mujoco.mj_step(self.model, d)
        self.steps += 1

    def joint_state(self):
        """(q [rad], dq [rad/s], effort [N m]) after the last step, as the robot reports it.

        q and dq carry the plant's noise and encoder quantisation; effort is the total
        joint torque applied: command plus gravity compensation.
        """
        d = self.data
        q, dq = self.plant.measure_joints(d.qpos, d.qvel, self.rng)
        return q.copy(), dq.copy(), self.applied + d.qfrc_gravcomp

    # -- ground truth ------------------------------------------------------------------
    def camera_pose(self, data=None):
        """(b_R_c, b_t_c): camera optical frame in the world, at the current qpos."""
        d = data or self.data
        mujoco.mj_kinematics(self.model, d)
        b_R_e = d.xmat[self.flange_id].reshape(3, 3)
        return self.mount.camera_in_world(b_R_e, d.xpos[self.flange_id].copy())

    def corners_in_camera(self, data=None):
        """(N, 3) tag corners Q1..Q4 in the camera optical frame [m] (z = true depth)."""
        b_R_c, b_t_c = self.camera_pose(data)
        return (self.sc.corners_world - b_t_c) @ b_R_c

    def corners_in_view(self, data=None, margin_px=0.0):
        """Return True when all tag corners project inside the image, in front of it."""
        c_x = self.corners_in_camera(data)
        if np.any(c_x[:, 2] <= 0):
            return False
        p = c_x @ self.sc.K.T
        uv = p[:, :2] / p[:, 2:3]
        W, H = self.sc.image_size
        return bool(np.all(uv >= margin_px) and np.all(uv[:, 0] <= W - 1 - margin_px)
                    and np.all(uv[:, 1] <= H - 1 - margin_px))


def grey(rgb):
    """(H, W) uint8 grey of an (H, W, 3) rgb image: cv2's ITU-R BT.601 luma.

    The same function (bit for bit) as feature_node's grey of an rgb8 image, so that a
    mono8 camera gives the pipeline the same corners as an rgb8 one.
    """
    import cv2
    return cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)


#: Geom group of hidden tags (not rendered, like the robot's group 1).
HIDDEN_GROUP = 5


class CameraRenderer:
    """Renders the eye-in-hand camera from a *copy* of the state (own MjData, own GL context).

    Create it in the thread that renders: an OpenGL context belongs to its thread.
    """

    def __init__(self, model, width, height, camera="camera_color"):
        self.model = model
        self.data = mujoco.MjData(model)
        # MuJoCo's offscreen buffer is 640x480 unless the model asks for more
        g = model.vis.global_
        g.offwidth, g.offheight = max(g.offwidth, int(width)), max(g.offheight, int(height))
        self.renderer = mujoco.Renderer(model, height, width)
        self.camera = camera
        self.option = mujoco.MjvOption()
        for g in range(len(self.option.geomgroup)):
            self.option.geomgroup[g] = 1 if g == SCENE_GROUP else 0

    def render(self, qpos, occlude=False, hidden=()):
        """RGB image (H, W, 3) uint8 of the camera at joint positions qpos.

        ``occlude``: a black image; ``hidden``: geom ids not drawn (hidden tags, see
        :func:`~sim_bridge.scene.tag_geoms`).
        """
        d = self.data
        d.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, d)      # poses lag qpos after mj_step otherwise
        mujoco.mj_camlight(self.model, d)
        groups = self.model.geom_group
        for g in hidden:                         # a group the camera does not render
            groups[g] = HIDDEN_GROUP
        try:
            self.renderer.update_scene(d, camera=self.camera, scene_option=self.option)
        finally:
            for g in hidden:
                groups[g] = SCENE_GROUP
        img = self.renderer.render()
        if occlude:
            img[:] = 0
        return img

    def close(self):
        """Release the GL context."""
        self.renderer.close()
