"""Offline closed loop: MuJoCo integrates the Panda under the CL-HBVS torque law.

No ROS. Features are ideal projections of the tag corners (optionally with Gaussian pixel
noise) sampled at the camera rate and held in between (zero-order hold), or every tick.
The homography of each image against the taught reference image gives (R_tilde, alpha).
Each image's learning data (Phi, y) uses the kinematics at that image's capture time.
References are taught in simulation: the arm's camera is placed at each reference joint
configuration and the corners are projected.
"""

from dataclasses import dataclass, field
import math
import time

import mujoco
import numpy as np

from . import homography
from .board import BoardTracker, hidden_tags
from .baselines import BASELINES
from .camera_model import blur_exposure_s
from .cl_hbvs import CLHBVSController, CLHBVSLaw, Gains
from .cramer_rao import CramerRaoBound
from .geometry import project, rotation_error, rotation_from_axis_angle
from .health import scale_error
from .learning_law import ie_reached, LearningLaw
from .limits import TorqueLimiter
from .plant import GazFriction, IDEAL
from .reconstruction import reconstruct, ReconstructionError
from .robot_model import CameraMount, RobotModel
from .runtime import ControllerRuntime
from .runtime_config import RuntimeConfig

SAMPLE_TIMES = (24.0, 49.0, 74.0, 99.0)
LABELS = {"cl": "CL-HBVS", "ad": "Ad-HBVS", "2.5d": "2.5-D VS", "ibvs": "IBVS"}
CONTROLLERS = tuple(LABELS)


@dataclass
class Reference:
    """A taught reference image: pixels, depth of Q and pose of {B} in {C_r}."""

    name: str
    q: np.ndarray
    p_r: np.ndarray          # (N, 2) px
    z_r: float               # depth of Q [m]
    c_R_b: np.ndarray
    c_t_b: np.ndarray
    n_r: np.ndarray          # plane normal in {C_r}, pointing away from the camera


@dataclass
class RunResult:
    """Time series (at the record rate) and metrics of one run."""

    controller: str
    kappa: float
    t: np.ndarray = None
    series: dict = field(default_factory=dict)
    metrics: dict = field(default_factory=dict)


class _KinematicLaw:
    """A kinematic baseline of :mod:`~clhbvs_ros.core.baselines` as the runtime's law."""

    learns = False
    memory = None

    def __init__(self, controller, references, depth_scale):
        self.controller = controller
        self.references = references
        self.depth_scale = depth_scale
        self.x_hat = None

    def set_intrinsics(self, K):
        """Keep the scenario's K (the baselines take it at construction)."""

    def select_reference(self, name):
        """Servo to the reference called ``name``."""
        ref = self.references[name]
        self.controller.set_reference(ref.p_r, self.depth_scale * ref.z_r, ref.n_r)

    def set_measurement(self, meas):
        """Use all the points of ``meas``."""
        self.controller.set_measurement(meas.points[:, :2], meas.R, meas.points[:, 2])

    def step(self, t, q, dq, kin, dt):
        """Joint torque of the baseline."""
        return self.controller.step(t, dq, kin, dt, q)

    def set_gain_scale(self, s):
        """Scale the baseline's twist (switch ramp)."""
        self.controller.gain_scale = s


class OfflineSimulation:
    """One closed-loop run of a scenario.

    Parameters
    ----------
    scenario : :class:`~clhbvs_ros.core.scenario.Scenario`.
    controller : ``"cl"`` (CL-HBVS, the scenario's kappa), ``"ad"`` (Ad-HBVS, kappa = 0),
        or a kinematic baseline of :mod:`~clhbvs_ros.core.baselines`: ``"2.5d"``
        (2 1/2-D visual servoing) or ``"ibvs"`` (point IBVS), gain ``baseline_lambda``
        [1/s], given the reference depth of Q times ``depth_scale`` (1: exact).
    camera_rate_hz : image rate; ``None`` uses the scenario's, ``0`` gives every tick.
    pixel_noise : standard deviation of Gaussian pixel noise [px].
    seed : noise seed.
    record_every : record one sample every this many ticks.
    torque_limits : clamp commands to the Panda's torque limits and rate-limit them to
        1000 N m/s, like the robot (off in the paper's sim).
    vision_delay_s : apply each image's measurement this long after its capture (the
        latency of a real vision pipeline; 0 in the paper's sim), plus the plant's jitter;
        None: the plant's ``camera_latency_s``.
    switch_ramp_s : at the start and after each reference switch, ramp K_p and K_omega
        from 0 to their values over this time (0: the paper's step).
    plant : :class:`~clhbvs_ros.core.plant.Plant` (rotor inertia, friction, joint-state
        noise and quantisation, camera latency and blur); None: ``ideal``, the paper's.
    latency_compensation : propagate each measurement from its capture time to the
        present with the robot's kinematics (:mod:`~clhbvs_ros.core.latency`) at every
        tick (CL-HBVS / Ad-HBVS; off: the paper's zero-order hold).
    friction_compensation : add the Gaz 2019 friction model at the measured velocity to
        the command (CL-HBVS / Ad-HBVS).
    camera : :class:`~clhbvs_ros.core.camera_model.CameraModel` (lens distortion, sensor
        noise, exposure) applied to the projected corners as the feature pipeline sees them
        (distorted, noisy, undistorted with D); None: the scenario's ``camera.model``.
    learning_law : :class:`~clhbvs_ros.core.learning_law.LearningLaw` of CL-HBVS / Ad-HBVS
        (default: the paper's). With pixel noise, the Cramer-Rao bound of b_x from the
        images so far is recorded beside the error (series ``z_crb``, ``x_crb``).
    hand_eye_error : ``(rotation vector [rad], translation [m])`` of the true camera mount
        relative to the scenario's (the calibrated one the controller uses): the images
        and the ground truth come from ``e_R_c expm([r]x)``, ``e_t_c + t``; None: exact.

    """

    def __init__(self, scenario, controller="cl", camera_rate_hz=None, pixel_noise=0.0,
                 seed=0, record_every=10, torque_limits=False, vision_delay_s=0.0,
                 switch_ramp_s=0.0, baseline_lambda=1.0, depth_scale=1.0, plant=None,
                 latency_compensation=False, friction_compensation=False, learning_law=None,
                 hand_eye_error=None, camera=None):
        if controller not in CONTROLLERS:
            raise ValueError(f"unknown controller {controller!r} (expected one of "
                             f"{', '.join(CONTROLLERS)})")
        self.sc = scenario
        self.name = controller
        g = scenario.gains
        self.gains = Gains(K_d=g.K_d, K_p=g.K_p, K_omega=g.K_omega, Gamma=g.Gamma,
                           kappa=g.kappa if controller == "cl" else 0.0,
                           rho=g.rho, T_e=g.T_e, tau_d=g.tau_d)
        self.camera_rate_hz = scenario.camera_rate_hz if camera_rate_hz is None \
            else float(camera_rate_hz)
        self.pixel_noise = float(pixel_noise)
        self.rng = np.random.default_rng(seed)
        self.record_every = int(record_every)
        self.mj_model = mujoco.MjModel.from_xml_path(scenario.model_path)
        self.mj_data = mujoco.MjData(self.mj_model)
        # limits, when asked for, are the limiter's (clamp + rate, counted), not MuJoCo's
        self.mj_model.actuator_ctrllimited[:] = 0
        self.mj_model.jnt_actfrclimited[:] = 0
        self.limiter = TorqueLimiter(dt=float(self.mj_model.opt.timestep)) \
            if torque_limits else None
        self.plant = IDEAL if plant is None else plant
        self.plant.apply_to_model(self.mj_model)
        self.camera = scenario.camera() if camera is None else camera
        self.plant_seed = seed
        self.vision_delay_s = self.plant.camera_latency_s if vision_delay_s is None \
            else float(vision_delay_s)
        self.latency_compensation = bool(latency_compensation)
        self.friction_model = GazFriction() if friction_compensation else None
        self.switch_ramp_s = float(switch_ramp_s)
        self.dt = float(self.mj_model.opt.timestep)
        self.flange_id = self.mj_model.body(scenario.ee_frame).id
        self.robot = RobotModel(scenario.model_path, scenario.ee_frame)
        self.mount = CameraMount(scenario.e_R_c, scenario.e_t_c)          # the controller's
        # the camera's: the scenario's true mount (camera.true_flange_T_camera, default the
        # controller's), moved by hand_eye_error = (rotation vector [rad], translation [m])
        self.mount_true = CameraMount(scenario.true_e_R_c, scenario.true_e_t_c)
        if hand_eye_error is not None:
            rvec, dt_m = (np.asarray(v, dtype=float).reshape(3) for v in hand_eye_error)
            self.mount_true = CameraMount(scenario.true_e_R_c @ rotation_from_axis_angle(rvec),
                                          scenario.true_e_t_c + dt_m)
        self.kinematic = controller in BASELINES
        self.depth_scale = float(depth_scale)
        if self.kinematic:
            self.controller = BASELINES[controller](
                scenario.K, self.mount, scenario.feature_index,
                baseline_lambda, joint_inertia=np.diag(self.robot.mass_matrix(scenario.q0)))
        else:
            self.controller = CLHBVSController(scenario.K, self.mount, self.gains,
                                               scenario.x_hat0, gravity_in_command=True,
                                               learning_law=learning_law)
        self.learning_law = learning_law or LearningLaw()
        self.references = {n: self.teach(n, q) for n, q in scenario.references.items()}

    # -- ground truth ---------------------------------------------------------------
    def camera_pose_true(self):
        """(c_R_b, c_t_b) from MuJoCo's current kinematics (ground truth)."""
        d = self.mj_data
        b_R_e = d.xmat[self.flange_id].reshape(3, 3)
        return self.mount_true.world_in_camera(b_R_e, d.xpos[self.flange_id])

    def teach(self, name, q):
        """Teach a reference image by placing the arm at q (teach by showing)."""
        d = self.mj_data
        d.qpos[:] = q
        mujoco.mj_kinematics(self.mj_model, d)
        c_R_b, c_t_b = self.camera_pose_true()
        c_x = self.sc.corners_world @ c_R_b.T + c_t_b
        if np.any(c_x[:, 2] <= 0.0):
            raise ValueError(f"reference {name}: tag behind the camera")
        p_r = project(self.sc.true_K, c_x)       # the real camera's image
        n = np.cross(c_x[1] - c_x[0], c_x[2] - c_x[0])
        n /= np.linalg.norm(n)
        if n @ c_x[0] < 0.0:
            n = -n
        return Reference(name, np.asarray(q, float), p_r, float(c_x[self.sc.feature_index, 2]),
                         c_R_b, c_t_b, n)

    # -- the loop ---------------------------------------------------------------------
    def make_runtime(self, frame_period_s):
        """Build the controller runtime of this run (the controller_node's timing logic).

        The offline camera is ideal: it measures points outside the image too (the
        paper's simulation does), so the image-bounds gate is off here. Measurements reach
        the runtime when the plant delivers them (``vision_delay_s`` plus jitter) and are
        applied at that tick; the gains ramp from the first servoing tick too.
        """
        sc = self.sc
        cfg = RuntimeConfig(reference_sequence=tuple(sc.sequence), K_d=self.gains.K_d,
                            switch_period_s=sc.switch_period_s,
                            switch_ramp_s=self.switch_ramp_s, feature_index=sc.feature_index,
                            image_margin_px=math.inf, frame_period_s=frame_period_s,
                            gravity_in_command=True, ramp_at_start=True)
        pixels = {n: r.p_r for n, r in self.references.items()}
        if self.kinematic:
            law = _KinematicLaw(self.controller, self.references, self.depth_scale)
        else:
            law = CLHBVSLaw(self.controller, pixels, sc.feature_index)
        dynamic = not self.kinematic
        return ControllerRuntime.build(
            cfg, law, self.robot, pixels, self.limiter,
            latency_mount=self.mount if self.latency_compensation and dynamic else None,
            K=sc.K, feedforward=self.friction_model.torque
            if self.friction_model is not None and dynamic else None)

    def run(self, duration, progress=None):
        """Simulate ``duration`` seconds; return a :class:`RunResult`.

        ``progress(t)`` is called about 100 times with the simulated time.
        """
        sc, ctl, m, d = self.sc, self.controller, self.mj_model, self.mj_data
        K, fi = sc.K, self.sc.feature_index
        K_true = sc.true_K                     # the real camera's (K: the controller's)
        mujoco.mj_resetData(m, d)
        d.qpos[:] = sc.q0
        mujoco.mj_forward(m, d)
        ctl.reset()
        n_ticks = int(round(duration / self.dt))
        every_tick = self.camera_rate_hz <= 0.0
        frame_ticks = 1 if every_tick else \
            max(1, int(round(1.0 / (self.camera_rate_hz * self.dt))))
        rec = self.record_every
        n_rec = n_ticks // rec + 1
        keys = ("u_r", "v_r", "alpha", "z_r", "lambda_min", "in_view", "view_margin",
                "u_err_true", "v_err_true", "rot_err_true", "alpha_true", "ie", "corner_err",
                "tag_scale_err")
        S = {k: np.full(n_rec, np.nan) for k in keys}
        S["q"] = np.full((n_rec, 7), np.nan)
        S["tau"] = np.full((n_rec, 7), np.nan)
        S["x_hat"] = np.full((n_rec, 3), np.nan)
        S["x_hat_control"] = np.full((n_rec, 3), np.nan)   # what (25) uses (learning_law.py)
        S["segment"] = np.zeros(n_rec, dtype=int)
        t_rec = np.full(n_rec, np.nan)
        R_e = np.full((n_rec, 3, 3), np.nan)
        t_e, e_v, e_w = (np.full((n_rec, 3), np.nan) for _ in range(3))
        dqs = np.full((n_rec, 7), np.nan)
        crb = CramerRaoBound(K, sc.x_true, self.pixel_noise) \
            if self.pixel_noise > 0 and not self.kinematic else None
        crb_cov = np.full((n_rec, 3, 3), np.nan)
        taus = np.empty((n_ticks + 1, 7))
        tau_cmd_max = np.zeros(7)      # |tau - g(q)|: what the robot's limits apply to
        margin = np.nan                # of the last frame: corners' distance to the border
        W, Hh = sc.image_size
        if self.limiter is not None:
            self.limiter.reset()
        # the controller: controller_node's runtime (timing, gates, holds, limits)
        rt = self.make_runtime(frame_ticks * self.dt)
        self.runtime = rt
        rt.camera_info(K.ravel(), W, Hh)
        comp = rt.compensator
        tracker = None
        ref = None
        ref_name = None
        failures = 0
        corner_err = tag_scale_err = np.nan
        frames = {}                    # capture time -> (in view, p_all, n_r) of a frame
        applied_t = None
        due = []                       # (arrival tick, capture tick, capture time, points, R)
        plant = self.plant
        plant_rng = np.random.default_rng([self.plant_seed, 19])
        camera = self.camera
        camera_rng = np.random.default_rng([self.plant_seed, 2331])
        blur_n = int(round(blur_exposure_s(plant, camera) / self.dt))
        q_hist = np.tile(d.qpos, (blur_n + 1, 1)) if blur_n else None
        blur_data = mujoco.MjData(m) if blur_n else None
        wall0 = time.perf_counter()
        next_progress = 0
        events = []
        for k in range(n_ticks + 1):
            t = k * self.dt
            name = rt.update_schedule(t)     # this tick's reference, before its image
            if name != ref_name:
                ref_name = name
                ref = self.references[name]
                tracker = BoardTracker(K, ref.p_r) if sc.board is not None else \
                    homography.HomographyTracker(K, ref.p_r)
                seg = rt.seq_index
            q, dq = plant.measure_joints(d.qpos, d.qvel, plant_rng)   # what the robot reports
            if blur_n:
                q_hist = np.roll(q_hist, -1, axis=0)
                q_hist[-1] = d.qpos
            if k % frame_ticks == 0:
                mujoco.mj_kinematics(m, d)          # poses lag qpos after mj_step
                c_R_b, c_t_b = self.camera_pose_true()
                c_x = sc.corners_world @ c_R_b.T + c_t_b
                p_all = project(K_true, c_x) if not blur_n else self._blurred(q_hist, blur_data)
                p_all = camera.measure_corners(K_true, p_all, camera_rng)   # lens, noise
                if self.pixel_noise > 0.0:
                    p_all = p_all + self.rng.normal(0.0, self.pixel_noise, p_all.shape)
                in_view = bool(np.all(c_x[:, 2] > 0) and np.all(p_all >= 0)
                               and np.all(p_all[:, 0] <= W - 1) and np.all(p_all[:, 1] <= Hh - 1))
                margin = float(min(p_all.min(), W - 1 - p_all[:, 0].max(),
                                   Hh - 1 - p_all[:, 1].max())) if np.all(c_x[:, 2] > 0) \
                    else -math.inf
                R_prior = c_R_b @ ref.c_R_b.T if tracker.n_r is None else None
                hidden = hidden_tags(sc.occlusions, t) if sc.occlusions else ()
                try:
                    if sc.board is not None:     # the points of the tags not hidden
                        seen = np.array([i for i in range(len(p_all))
                                         if sc.board.tag_of(i) not in hidden], dtype=int)
                        bmeas = tracker.update(p_all[seen], seen, R_prior=R_prior)
                        hres, points = bmeas.result, bmeas.points
                    elif hidden:
                        raise homography.HomographyError("the tag is hidden")
                    else:
                        hres = tracker.update(p_all, R_prior=R_prior)
                        points = np.column_stack([p_all, np.ravel(hres.alpha)])
                except homography.HomographyError:
                    if rt.measurement_t is None and not due and not rt.queue:
                        raise
                    failures += 1       # no measurement of this image
                else:
                    if crb is not None:              # the same image, true geometry
                        crb.add(c_R_b, c_t_b)
                    k_due = k + int(round(plant.frame_latency(plant_rng, self.vision_delay_s)
                                          / self.dt))
                    item = (k_due, k, t, name, points, hres.R)
                    frames[t] = (in_view, p_all, ref.n_r)
                    j = len(due)
                    while j and due[j - 1][:2] > item[:2]:   # delivery order (jitter)
                        j -= 1
                    due.insert(j, item)
            while due and due[0][0] <= k:            # measurements reach the controller
                _, _, t_img, name_img, points, R_m = due.pop(0)
                rt.measurement(t_img, name_img, points, R_m)
            tau = rt.tick(t, q, dq)
            if rt.counts["nan"]:
                raise FloatingPointError(f"non-finite torque at t = {t:.3f} s")
            if rt.events:
                events.extend(f"t = {t:.3f} s: {e[2]}" for e in rt.events)
                rt.events.clear()
            applied = rt.measurement_applied
            if applied is not None and applied.t != applied_t:     # a new image applied
                applied_t = applied.t
                if not self.kinematic and rt.kin_applied is not None:
                    # Remark 4: all corners from this image and the taught normal n_r (the
                    # homography's n_r is unobservable near the reference, where t_d -> 0)
                    kin_img = rt.kin_applied
                    try:
                        scene = reconstruct(K, frames[applied_t][1], fi, ctl.x_hat, applied.R,
                                            frames[applied_t][2],
                                            *self.mount.world_in_camera(kin_img.b_R_e,
                                                                        kin_img.b_t_e))
                        corner_err = float(np.linalg.norm(scene.b_x - sc.corners_world,
                                                          axis=1).max())
                        # calibration health: the learned tag's side vs the known one
                        tag_scale_err = scale_error(scene.b_x, sc.tag_side_m)
                    except ReconstructionError:
                        corner_err = tag_scale_err = np.nan
            taus[k] = tau
            if rt.kin is not None:
                np.maximum(tau_cmd_max, np.abs(tau - rt.kin.g), out=tau_cmd_max)
            out = rt.out
            if k % rec == 0:             # raw samples; derived series after the loop
                i = k // rec
                kin = rt.kin
                t_rec[i] = t
                R_e[i], t_e[i] = kin.b_R_e, kin.b_t_e
                S["q"][i], S["tau"][i], S["x_hat"][i] = q, tau, ctl.x_hat
                S["x_hat_control"][i] = ctl.x_hat + getattr(ctl, "x_correction", 0.0)
                if out is not None:
                    dqs[i], e_v[i], e_w[i] = dq, out.e_v, out.e_omega
                S["u_r"][i], S["v_r"][i] = ref.p_r[fi]
                if applied is not None:
                    S["alpha"][i], S["in_view"][i] = applied.alpha, frames[applied.t][0]
                S["z_r"][i] = ref.z_r
                S["view_margin"][i] = margin
                # ground truth of the image errors now (the measured ones are delayed)
                mujoco.mj_kinematics(m, d)
                c_R_b_now, c_t_b_now = self.camera_pose_true()
                c_xq = c_R_b_now @ sc.x_true + c_t_b_now
                S["u_err_true"][i], S["v_err_true"][i] = project(K_true, c_xq) - ref.p_r[fi]
                S["alpha_true"][i] = ref.z_r / c_xq[2]
                S["rot_err_true"][i] = np.linalg.norm(
                    rotation_error(c_R_b_now @ ref.c_R_b.T))
                if not self.kinematic:
                    S["lambda_min"][i] = ctl.memory.lambda_min
                    S["ie"][i] = float(ie_reached(ctl.memory))
                    S["corner_err"][i] = corner_err
                    S["tag_scale_err"][i] = tag_scale_err
                if crb is not None:
                    crb_cov[i] = crb.covariance()
                S["segment"][i] = seg
                if len(frames) > 64:
                    keep = applied.t if applied is not None else t
                    for key in [x for x in frames if x < min(keep, t - 1.0)]:
                        del frames[key]
            if progress is not None and k >= next_progress:
                progress(t)
                next_progress += max(1, n_ticks // 100)
            if k == n_ticks:
                break
            d.ctrl[:] = tau
            if plant.friction is not None:
                d.qfrc_applied[:7] = plant.friction_torque(d.qvel[:7])
            mujoco.mj_step(m, d)
        self._derive(S, R_e, t_e, dqs, e_v, e_w)
        if crb is not None:         # bound on the std of z_hat: sqrt(g^T F^-1 g), g = c_R_b^T k3
            g = np.einsum("nij,j->ni", R_e, sc.K[2] @ self.mount.c_R_e)
            S["z_crb"] = np.sqrt(np.einsum("ni,nij,nj->n", g, crb_cov, g))
            S["x_crb"] = np.sqrt(np.einsum("nii->n", crb_cov))
        wall = time.perf_counter() - wall0
        max_tau = np.abs(taus).max(axis=0)
        rate = np.abs(np.diff(taus, axis=0)) / self.dt
        max_rate = rate.max(axis=0) if rate.size else np.zeros(7)
        result = RunResult(self.name, self.gains.kappa, t_rec, S)
        result.metrics = self.metrics(t_rec, S, max_tau, max_rate, wall, n_ticks * self.dt)
        result.metrics["homography_failures"] = failures
        result.metrics["vision_delay_s"] = self.vision_delay_s
        result.metrics["plant"] = plant.name
        result.metrics["latency_compensation"] = comp is not None
        result.metrics["friction_compensation"] = self.friction_model is not None
        result.metrics["holds"] = rt.counts["hold"]
        result.metrics["max_abs_tau_command"] = [float(v) for v in tau_cmd_max]
        result.events = events
        if self.limiter is not None:
            result.metrics["torque_clamps"] = self.limiter.counts.torque.tolist()
            result.metrics["rate_clamps"] = self.limiter.counts.rate.tolist()
        return result

    def _blurred(self, q_hist, data):
        """Return the corners of a frame exposed over the last ``exposure_s``.

        The mean of their projections at 5 instants of the exposure (the blurred edges'
        centroid).
        """
        sc = self.sc
        acc = 0.0
        picks = np.linspace(0, q_hist.shape[0] - 1, 5).round().astype(int)
        for i in picks:
            data.qpos[:] = q_hist[i]
            mujoco.mj_kinematics(self.mj_model, data)
            b_R_e = data.xmat[self.flange_id].reshape(3, 3)
            c_R_b, c_t_b = self.mount_true.world_in_camera(b_R_e, data.xpos[self.flange_id])
            acc = acc + project(sc.true_K, sc.corners_world @ c_R_b.T + c_t_b)
        return acc / picks.size

    def _derive(self, S, R_e, t_e, dq, e_v, e_w):
        """Fill the derived series (errors, depths, Lyapunov V) from the raw samples."""
        sc = self.sc
        # z = k_3^T c_R_e b_R_e^T (b_x - b_t_c), b_t_c = b_t_e + b_R_e e_t_c    (7), (8):
        # z with the camera's true mount, z_hat with the controller's
        x_true = sc.x_true
        for key, mount, x in (("z", self.mount_true, x_true), ("z_hat", self.mount, S["x_hat"])):
            b_t_c = t_e + R_e @ mount.e_t_c
            S[key] = np.einsum("j,nkj,nk->n", sc.K[2] @ mount.c_R_e, R_e, x - b_t_c)
        x_tilde = S["x_hat"] - x_true
        S["x_err"] = np.sqrt((x_tilde ** 2).sum(axis=1))
        S["u_err"], S["v_err"] = e_v[:, 0].copy(), e_v[:, 1].copy()
        S["rot_err"] = np.sqrt((e_w ** 2).sum(axis=1))
        g = self.gains
        # (32) with the estimate the torque uses (ie_hold: x_hat + delta, learning_law.py)
        x_tilde_c = S["x_hat_control"] - x_true
        V = 0.5 * (S["z_r"] * (e_v ** 2 @ g.K_p) + e_w ** 2 @ g.K_omega
                   + x_tilde_c ** 2 @ (1.0 / g.Gamma))                       # (32)
        for i in range(V.size):
            if np.isfinite(V[i]):
                M = self.robot.mass_matrix(S["q"][i]) + np.diag(self.plant.rotor_inertia)
                V[i] += 0.5 * dq[i] @ M @ dq[i]
        S["V"] = V

    def plot_series(self, result):
        """Series of ``result`` in the format of :func:`clhbvs_ros.lib.plotting.plot_fig5`."""
        S = dict(result.series)
        S["t"] = result.t
        S["u"] = S["u_err"] + S["u_r"]
        S["v"] = S["v_err"] + S["v_r"]
        S["label"] = LABELS[self.name]
        return S

    def metrics(self, t, S, max_tau, max_rate, wall, sim_time):
        """Metrics of one run in the OUT.json format of the simulate CLI."""
        period = self.sc.switch_period_s
        first_seg = t < period
        x_err = S["x_err"]

        def below(th, err=x_err, seg=first_seg, t0=0.0):
            idx = np.where(seg & ~(err < th))[0]
            if idx.size == 0:
                return 0.0
            last = idx[-1]
            if last + 1 >= t.size or not seg[last + 1]:
                return None
            return float(t[last + 1] - t0)

        # image converged: |u~|, |v~| < 1 px, |ln alpha| < 0.01, ||e_omega|| < 0.01 rad
        img_err = np.maximum.reduce([np.abs(S["u_err"]), np.abs(S["v_err"]),
                                     100.0 * np.abs(np.log(S["alpha"])), 100.0 * S["rot_err"]])
        # the same from the ground truth at each sample (the measured errors are delayed)
        img_err_true = np.maximum.reduce([
            np.abs(S["u_err_true"]), np.abs(S["v_err_true"]),
            100.0 * np.abs(np.log(S["alpha_true"])), 100.0 * S["rot_err_true"]])
        segments = []
        ie = np.nan_to_num(S["ie"]) > 0
        t_ie = float(t[np.argmax(ie)]) if ie.any() else None
        for j in np.unique(S["segment"]):
            in_seg = S["segment"] == j
            t0 = float(t[in_seg][0])
            iv = S["in_view"][in_seg]
            after = in_seg & ie                 # largest ||x~|| once IE is reached
            segments.append({"segment": int(j), "reference": self.sc.sequence[j], "t0": t0,
                             "converged_s": below(1.0, img_err, in_seg, t0),
                             "converged_true_s": below(1.0, img_err_true, in_seg, t0),
                             "tag_always_in_view": bool(np.all(iv[np.isfinite(iv)] > 0)),
                             "x_err_max_after_ie": float(x_err[after].max())
                             if after.any() else None})

        samples = []
        for ts in SAMPLE_TIMES:
            if ts > sim_time + 1e-9:
                continue
            i = int(np.argmin(np.abs(t - ts)))
            samples.append({"t": float(t[i]), "z": float(S["z"][i]),
                            "z_hat": float(S["z_hat"][i]), "u_err": float(S["u_err"][i]),
                            "v_err": float(S["v_err"][i]), "alpha": float(S["alpha"][i]),
                            "rot_err": float(S["rot_err"][i]), "x_err": float(x_err[i]),
                            "u_err_true": float(S["u_err_true"][i]),
                            "v_err_true": float(S["v_err_true"][i]),
                            "rot_err_true": float(S["rot_err_true"][i]),
                            "corner_err": float(S["corner_err"][i]),
                            "tag_scale_err": float(S["tag_scale_err"][i])})
            if "z_crb" in S:                    # Cramer-Rao bounds from the images so far
                samples[-1].update(z_crb=float(S["z_crb"][i]), x_crb=float(S["x_crb"][i]))
        # Largest relative increase of V (32) between consecutive samples of one
        # constant-reference segment. Samples where V has decayed below 1e-10 of its value
        # at the segment start are round-off, not dynamics, and are left out.
        V = S["V"]
        seg = S["segment"]
        rel = 0.0
        v_start = {}
        for i in range(V.size):
            v_start.setdefault(seg[i], V[i])
            if i and seg[i] == seg[i - 1] and V[i - 1] > 1e-10 * v_start[seg[i]]:
                rel = max(rel, (V[i] - V[i - 1]) / V[i - 1])
        return {"controller": self.name, "kappa": self.gains.kappa,
                "camera_rate_hz": self.camera_rate_hz, "pixel_noise_px": self.pixel_noise,
                "x_err_below_1cm_s": below(0.01), "x_err_below_3mm_s": below(0.003),
                "learning_law": self.learning_law.name if not self.kinematic else None,
                "ie_reached_s": t_ie,
                "converged_s": below(1.0, img_err), "segments": segments,
                "samples": samples, "lyapunov_max_rel_increase": float(rel),
                "max_abs_tau": [float(v) for v in max_tau],
                "max_abs_tau_rate": [float(v) for v in max_rate],
                "tag_always_in_view": bool(np.all(S["in_view"][np.isfinite(S["in_view"])] > 0)),
                "wall_time_s": float(wall), "sim_time_s": float(sim_time),
                "real_time_factor": float(sim_time / wall) if wall > 0 else math.inf}
