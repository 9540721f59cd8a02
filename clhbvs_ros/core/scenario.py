"""Scenario files: one YAML describes a scene, camera, references, schedule and gains.

Every error names the field and the offending value in one line (:class:`ScenarioError`).
See config/scenarios/paper.yaml for the format.
"""

from dataclasses import dataclass
import itertools
import math
import os

import numpy as np

from . import validate
from .board import BoardError, parse_board, parse_occlusions, parse_translation_feature
from .camera_model import CameraModelError, parse_cameras
from .cl_hbvs import Gains
from .plant import parse_plants, PlantError
from .robot_model import PACKAGE_MODELS, resolve_model_path
from .yaml_io import read_yaml


class ScenarioError(ValueError):
    """Invalid scenario file; the message names the field and the value."""


@dataclass
class Scenario:
    """A validated scenario (SI units, frames as in config/scenarios/paper.yaml)."""

    name: str
    model_path: str
    ee_frame: str
    q0: np.ndarray
    K: np.ndarray
    image_size: tuple
    camera_rate_hz: float
    e_R_c: np.ndarray
    e_t_c: np.ndarray
    tag_family: str
    tag_id: int
    tag_side_m: float
    corners_world: np.ndarray
    feature_index: int
    references: dict
    switch_period_s: float
    sequence: list
    gains: Gains
    x_hat0: np.ndarray
    plants: dict = None      # name -> core.plant.Plant (built-ins ideal, realistic included)
    board: object = None     # core.board.Board of tag.board (None: one tag, corners_world)
    occlusions: list = None  # core.board.Occlusion list of the file's occlusions section
    # the simulated camera's real mount (camera.true_flange_T_camera; default: e_R_c, e_t_c,
    # the controller's): the bridge and the offline plant image with it, the controller
    # servos with e_R_c, e_t_c (a calibrated or deliberately wrong hand-eye)
    true_e_R_c: np.ndarray = None
    true_e_t_c: np.ndarray = None
    # the simulated camera (core.camera_model): camera.model selects one of cameras
    # (built-ins ideal, realistic, and the file's camera.models)
    camera_model: str = "ideal"
    cameras: dict = None
    # the simulated camera's real intrinsics (default: K, the controller's): the sensitivity
    # study (clhbvs_ros.sweep calibration_error) perturbs K and keeps the truth here
    true_K: np.ndarray = None

    def __post_init__(self):
        if self.true_e_R_c is None:
            self.true_e_R_c = self.e_R_c
        if self.true_e_t_c is None:
            self.true_e_t_c = self.e_t_c
        if self.true_K is None:
            self.true_K = self.K

    def plant(self, name):
        """Return the :class:`~clhbvs_ros.core.plant.Plant` called ``name``.

        ``ideal``, ``realistic`` or one of the file's ``plant:`` section.
        """
        plants = self.plants if self.plants is not None else parse_plants(None)
        if name not in plants:
            raise ScenarioError(f"plant {name!r} is not defined (known: "
                                f"{', '.join(sorted(plants))})")
        return plants[name]

    def camera(self, name=None):
        """Return the :class:`~clhbvs_ros.core.camera_model.CameraModel` called ``name``.

        ``None``: the scenario's ``camera.model``; ``ideal``, ``realistic`` or one of the
        file's ``camera.models``.
        """
        cameras = self.cameras if self.cameras is not None else parse_cameras(None)
        name = self.camera_model if name is None else name
        if name not in cameras:
            raise ScenarioError(f"camera model {name!r} is not defined (known: "
                                f"{', '.join(sorted(cameras))})")
        return cameras[name]

    @property
    def x_true(self):
        """True position of the translation feature Q in {B} [m]."""
        return self.corners_world[self.feature_index]


def _get(d, path):
    """Return the field at ``path``: dotted names, or a tuple of keys.

    A key of a tuple may hold a dot or be a number, as a reference's name may.
    """
    node = d
    keys = path if isinstance(path, tuple) else path.split(".")
    for key in keys:
        if not isinstance(node, dict) or key not in node:
            raise ScenarioError(f"missing field '{_label(path)}'")
        node = node[key]
    return node


def _label(path):
    """Return the field's name in messages: ``references.1``, ``references.'pose.1'``."""
    if not isinstance(path, tuple):
        return path
    return ".".join(k if isinstance(k, str) and "." not in k and k else repr(k)
                    for k in path)


def _vector(d, path, n=None, positive=False):
    """Return the field at ``path`` as a vector (core.validate.vector), or ScenarioError."""
    raw = _get(d, path)
    try:
        return validate.vector(raw, f"'{_label(path)}'", n,
                               lo=0.0 if positive else -math.inf, open_lo=positive)
    except ValueError as exc:
        raise ScenarioError(f"field {exc}") from None


def _scalar(d, path, positive=False, nonnegative=False):
    raw = _get(d, path)
    try:
        v = float(raw)
    except (TypeError, ValueError):
        raise ScenarioError(f"field '{path}' must be a number, got {raw!r}") from None
    if not np.isfinite(v) or (positive and v <= 0.0) or (nonnegative and v < 0.0):
        cond = "> 0" if positive else ">= 0" if nonnegative else "finite"
        raise ScenarioError(f"field '{path}' must be {cond}, got {raw!r}")
    return v


def _matrix(d, path, shape):
    raw = _get(d, path)
    try:
        m = np.asarray(raw, dtype=float)
    except (TypeError, ValueError):
        raise ScenarioError(f"field '{path}' must be a {shape} matrix, got {raw!r}") from None
    if m.shape != shape or not np.all(np.isfinite(m)):
        raise ScenarioError(f"field '{path}' must be a finite {shape[0]}x{shape[1]} matrix, "
                            f"got {raw!r}")
    return m


def _rotation(d, path):
    """Return the 3x3 field at ``path`` as a rotation (core.validate.rotation), or refuse."""
    R = _matrix(d, path, (3, 3))
    try:
        return validate.rotation(R, f"'{path}'")
    except ValueError as exc:
        raise ScenarioError(f"field {exc}") from None


def parse_scenario(data, base_dir="."):
    """Validate a scenario dict (the YAML's content) and return a :class:`Scenario`."""
    if not isinstance(data, dict) or "scenario" not in data:
        raise ScenarioError("missing top-level field 'scenario'")
    s = data["scenario"]
    model = str(_get(s, "robot.model"))
    if os.path.isabs(model):
        model_path = model
    elif os.path.isfile(os.path.join(base_dir, model)):
        model_path = os.path.join(base_dir, model)
    else:                                  # panda, fr3: the package's models
        model_path = resolve_model_path(model)
    if not os.path.isfile(model_path):
        raise ScenarioError(f"field 'robot.model': file not found: {model!r} (the "
                            f"package's models: {', '.join(PACKAGE_MODELS)})")
    q0 = _vector(s, "robot.q0", 7)
    K = _matrix(s, "camera.K", (3, 3))
    if K[0, 0] <= 0 or K[1, 1] <= 0 or np.any(K[2] != [0.0, 0.0, 1.0]) or K[1, 0] != 0.0:
        raise ScenarioError(f"field 'camera.K' must be upper triangular with positive focal "
                            f"lengths and last row [0, 0, 1], got {K.tolist()}")
    size = _vector(s, "camera.image_size", 2, positive=True)
    if not (0.0 <= K[0, 2] <= size[0] and 0.0 <= K[1, 2] <= size[1]):
        raise ScenarioError(f"field 'camera.K': principal point ({K[0, 2]}, {K[1, 2]}) is "
                            f"outside the {size[0]:g}x{size[1]:g} image")
    board = _board(s)
    try:
        corners = board.points_world() if board is not None else \
            np.asarray(_get(s, "tag.corners_world"), dtype=float)
    except (TypeError, ValueError):
        raise ScenarioError(f"field 'tag.corners_world' must be a list of [x, y, z], "
                            f"got {_get(s, 'tag.corners_world')!r}") from None
    if corners.ndim != 2 or corners.shape[1] != 3 or corners.shape[0] < 4:
        raise ScenarioError(f"field 'tag.corners_world' must hold >= 4 points [x, y, z], "
                            f"got {corners.tolist()}")
    centred = corners - corners.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    if sv[2] > 1e-6 * sv[0]:
        raise ScenarioError(f"field 'tag.corners_world' is not coplanar (out-of-plane "
                            f"spread {sv[2]:.3g} m): {corners.tolist()}")
    scale = float(sv[0])
    # (a board's corners line up across tags by design: its tags are checked by parse_board)
    for i, j, k in itertools.combinations(range(corners.shape[0] if board is None else 0), 3):
        area = np.linalg.norm(np.cross(corners[j] - corners[i], corners[k] - corners[i]))
        if area < 1e-6 * scale ** 2:
            raise ScenarioError(f"field 'tag.corners_world': corners {i + 1}, {j + 1}, {k + 1} "
                                f"are collinear: {corners.tolist()}")
    if board is not None:
        feature = _board_call(parse_translation_feature, _get(s, "tag.translation_feature"),
                              board)
    else:
        feature = int(_scalar(s, "tag.translation_feature", nonnegative=True))
    if feature >= corners.shape[0]:
        raise ScenarioError(f"field 'tag.translation_feature' = {feature} is not a corner index")
    refs_raw = _get(s, "references")
    if not isinstance(refs_raw, dict) or not refs_raw:
        raise ScenarioError(f"field 'references' must map names to joint vectors, "
                            f"got {refs_raw!r}")
    references = {str(k): _vector(s, ("references", k), 7) for k in refs_raw}
    if len(references) != len(refs_raw):
        raise ScenarioError(f"field 'references': two names are the same as text "
                            f"({list(refs_raw)})")
    sequence = _get(s, "schedule.sequence")
    if not isinstance(sequence, list) or not sequence:
        raise ScenarioError(f"field 'schedule.sequence' must be a list of reference names, "
                            f"got {sequence!r}")
    for name in sequence:
        if str(name) not in references:
            raise ScenarioError(f"field 'schedule.sequence' names unknown reference {name!r}")
    c = "controller."
    try:
        gains = Gains(K_d=_vector(s, c + "K_d", 7, positive=True),
                      K_p=_vector(s, c + "K_p", 3, positive=True),
                      K_omega=_vector(s, c + "K_omega", 3, positive=True),
                      Gamma=_vector(s, c + "Gamma", 3, positive=True),
                      kappa=_scalar(s, c + "kappa", nonnegative=True),
                      rho=_scalar(s, c + "rho", positive=True),
                      T_e=_scalar(s, c + "T_e", positive=True),
                      tau_d=_scalar(s, c + "tau_d", positive=True))
    except ValueError as exc:
        if isinstance(exc, ScenarioError):
            raise
        raise ScenarioError(str(exc)) from None
    try:
        plants = parse_plants(s.get("plant"))
    except PlantError as exc:
        raise ScenarioError(str(exc)) from None
    scenario = Scenario(
        name=str(s.get("name", "unnamed")), model_path=model_path,
        ee_frame=str(_get(s, "robot.ee_frame")), q0=q0, K=K,
        image_size=(int(size[0]), int(size[1])),
        camera_rate_hz=_scalar(s, "camera.rate_hz", positive=True),
        e_R_c=_rotation(s, "camera.flange_T_camera.R"),
        e_t_c=_vector(s, "camera.flange_T_camera.t", 3),
        tag_family=str(s.get("tag", {}).get("family", "tag36h11")),
        tag_id=board.tag_ids[0] if board is not None else int(s.get("tag", {}).get("id", 0)),
        tag_side_m=_scalar(s, "tag.side_m", positive=True),
        corners_world=corners, feature_index=feature, references=references,
        switch_period_s=_scalar(s, "schedule.switch_period_s", positive=True),
        sequence=[str(n) for n in sequence], gains=gains,
        x_hat0=_vector(s, c + "x_hat0", 3), plants=plants, board=board)
    tag_ids = board.tag_ids if board is not None else (scenario.tag_id,)
    q_tag = board.tag_of(feature) if board is not None else scenario.tag_id
    scenario.occlusions = _board_call(parse_occlusions, s.get("occlusions"), tag_ids, q_tag)
    if "true_flange_T_camera" in s["camera"]:
        scenario.true_e_R_c = _rotation(s, "camera.true_flange_T_camera.R")
        scenario.true_e_t_c = _vector(s, "camera.true_flange_T_camera.t", 3)
    try:
        scenario.cameras = parse_cameras(s["camera"].get("models"))
        scenario.camera_model = str(s["camera"].get("model", "ideal"))
        scenario.camera().check_lens(K, scenario.image_size)
        for cam in scenario.cameras.values():
            cam.check_lens(K, scenario.image_size)
    except CameraModelError as exc:
        raise ScenarioError(str(exc)) from None
    except ScenarioError as exc:
        raise ScenarioError(f"field 'camera.model': {exc}") from None
    if scenario.switch_period_s < 1.0 / scenario.camera_rate_hz:
        raise ScenarioError(f"field 'schedule.switch_period_s' = {scenario.switch_period_s:g} "
                            f"s is shorter than one camera frame (1 / camera.rate_hz = "
                            f"{1.0 / scenario.camera_rate_hz:g} s)")
    check_robot_and_views(scenario)
    return scenario


def _board_call(fn, *args):
    try:
        return fn(*args)
    except BoardError as exc:
        raise ScenarioError(str(exc)) from None


def _board(s):
    """Return the scenario's tag.board (:class:`~clhbvs_ros.core.board.Board`) or None."""
    raw = s.get("tag", {}).get("board") if isinstance(s.get("tag"), dict) else None
    if raw is None:
        return None
    return _board_call(parse_board, raw, _scalar(s, "tag.side_m", positive=True))


def check_robot_and_views(sc):
    """Raise ScenarioError unless the robot model and the views can work.

    The model must be an MJCF arm of 7 limited joints with a body ``ee_frame``; q0 and every
    reference inside the joint limits; at q0 the tag in front of the camera, at every
    reference the whole tag in front of it and inside the image (its image is taught there).
    """
    import mujoco
    try:
        model = mujoco.MjModel.from_xml_path(sc.model_path)
    except Exception as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ScenarioError(f"field 'robot.model': {sc.model_path!r} is not a MuJoCo MJCF "
                            f"model ({first})") from None
    kinds = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
    hinges = [j for j in range(model.njnt) if int(model.jnt_type[j]) in kinds]
    if model.nq != 7 or len(hinges) != 7:
        raise ScenarioError(f"field 'robot.model': {sc.model_path!r} is not a 7-joint arm "
                            f"({model.nq} position coordinates, {len(hinges)} hinge joints)")
    bodies = [model.body(b).name for b in range(model.nbody)]
    if sc.ee_frame not in bodies:
        raise ScenarioError(f"field 'robot.ee_frame' = {sc.ee_frame!r} is not a body of "
                            f"{os.path.basename(sc.model_path)} "
                            f"({', '.join(b for b in bodies if b)})")
    lo = np.where(model.jnt_limited, model.jnt_range[:, 0], -np.inf)
    hi = np.where(model.jnt_limited, model.jnt_range[:, 1], np.inf)
    data = mujoco.MjData(model)
    ee = model.body(sc.ee_frame).id
    W, H = sc.image_size
    poses = [("robot.q0", sc.q0)] + [(_label(("references", k)), q)
                                     for k, q in sc.references.items()]
    for field, q in poses:
        out = [i for i in range(7) if not lo[i] <= q[i] <= hi[i]]
        if out:
            i = out[0]
            raise ScenarioError(f"field '{field}': joint {i + 1} = {q[i]:g} rad is outside its "
                                f"limits [{lo[i]:g}, {hi[i]:g}] rad")
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        b_R_c = data.xmat[ee].reshape(3, 3) @ sc.true_e_R_c       # the real camera's view
        b_t_c = data.xpos[ee] + data.xmat[ee].reshape(3, 3) @ sc.true_e_t_c
        c_x = (sc.corners_world - b_t_c) @ b_R_c          # corners in the camera frame
        if np.any(c_x[:, 2] <= 1e-3):
            raise ScenarioError(f"field '{field}': the tag is behind the camera there "
                                f"(corner depths {np.round(c_x[:, 2], 3).tolist()} m)")
        if field == "robot.q0":
            continue
        uv = (sc.K @ (c_x / c_x[:, 2:3]).T).T[:, :2]
        if np.any(uv < 0) or np.any(uv[:, 0] > W - 1) or np.any(uv[:, 1] > H - 1):
            raise ScenarioError(f"field '{field}': the tag is not inside the {W}x{H} image "
                                f"there (corners at {np.round(uv, 1).tolist()} px)")


def load_scenario(path):
    """Read and validate a scenario YAML file."""
    data = read_yaml(path, "scenario", ScenarioError)
    return parse_scenario(data, os.path.dirname(os.path.abspath(path)))
