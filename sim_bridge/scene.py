"""The simulated scene of the bridge: the Panda MJCF plus a desk, lights and an AprilTag.

ROS-free. The scene comes from the same scenario YAML as the offline simulator: the camera
sits at ``camera.flange_T_camera`` with the exact intrinsics K at ``camera.image_size``, and
an AprilTag (family ``tag.family``, id ``tag.id``) has the corners of its black square at
``tag.corners_world`` (Q1..Q4), on a support board in the tag's plane (a desk for a flat
tag, a tilted board for a tilted one), so that no support geometry covers the tag.
"""

import cv2
import mujoco
import numpy as np

#: White margin around the tag's black square, in tag cells (a 36h11 tag is 8 cells wide).
MARGIN_CELLS = 2
_TAG_CELLS = {"tag36h11": (cv2.aruco.DICT_APRILTAG_36h11, 8),
              "tag25h9": (cv2.aruco.DICT_APRILTAG_25h9, 7),
              "tag16h5": (cv2.aruco.DICT_APRILTAG_16h5, 6)}
_PX_PER_CELL = 64
#: Geom group of the scene (desk, tag); the robot's geoms are in group 1, which the
#: eye-in-hand camera does not render (its capsules would enclose the camera).
SCENE_GROUP = 0


class SceneError(ValueError):
    """The scenario cannot be turned into a scene (the message names the reason)."""


def tag_texture(family, tag_id, margin_cells=MARGIN_CELLS, px_per_cell=_PX_PER_CELL):
    """RGB texture of the tag: black square of ``cells`` cells plus a white margin.

    Returns (image (H, W, 3) uint8, fraction of the image side covered by the black square).
    """
    if family not in _TAG_CELLS:
        raise SceneError(f"tag.family {family!r} is not one of {sorted(_TAG_CELLS)}")
    dict_id, cells = _TAG_CELLS[family]
    dictionary = cv2.aruco.getPredefinedDictionary(dict_id)
    if not 0 <= tag_id < dictionary.bytesList.shape[0]:
        raise SceneError(f"tag.id {tag_id} is not in {family}")
    side = cells * px_per_cell
    marker = cv2.aruco.generateImageMarker(dictionary, int(tag_id), side, borderBits=1)
    pad = margin_cells * px_per_cell
    img = cv2.copyMakeBorder(marker, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=255)
    rgb = np.ascontiguousarray(np.repeat(img[:, :, None], 3, axis=2))
    return rgb, cells / (cells + 2 * margin_cells)


def _quat_from_matrix(R):
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.asarray(R, dtype=float).ravel())
    return q


#: Half sizes of the support board [m] (in its plane: 0.7 x 1.2 m; 4 cm thick).
SUPPORT_HALF_SIZE = (0.35, 0.6, 0.02)


def support_frame(normal):
    """Rotation of the support board: z = the tag's normal, x = the base's x in that plane.

    For a flat tag (normal = base z) this is the identity: a desk aligned with the base.
    """
    n = np.asarray(normal, dtype=float)
    x = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = x - (x @ n) * n
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(n, x), n])


def build_scene(scenario, desk_rgba=(0.55, 0.45, 0.35, 1.0)):
    """Return the MjModel of the arm, camera, desk, lights and tag for ``scenario``."""
    spec = mujoco.MjSpec.from_file(scenario.model_path)
    # Gravity compensation must exist at compile time (MuJoCo counts such bodies then);
    # the bridge switches it on and off per step through model.body_gravcomp.
    for body in spec.bodies:
        if body.name != "world":
            body.gravcomp = 1.0
    spec.visual.quality.offsamples = 0          # no MSAA: 640x480 in ~13 ms
    spec.visual.quality.shadowsize = 0
    W, H = scenario.image_size
    K = scenario.K
    # -- camera at the scenario's hand-eye pose, exact intrinsics ----------------------
    try:
        cam = spec.camera("camera_color")
    except Exception:
        cam = None
    if cam is None:
        raise SceneError(f"{scenario.model_path} has no camera 'camera_color'")
    cam.pos = scenario.true_e_t_c              # the real mount (not the controller's belief)
    cam.quat = _quat_from_matrix(scenario.true_e_R_c @ np.diag([1.0, -1.0, -1.0]))
    cam.resolution = [W, H]
    cam.focal_pixel = [K[0, 0], K[1, 1]]
    # measured convention: cx = (W - 1)/2 - principal_pixel[0], cy likewise
    cam.principal_pixel = [(W - 1) / 2.0 - K[0, 2], (H - 1) / 2.0 - K[1, 2]]
    cam.sensor_size = [W * 1e-5, H * 1e-5]
    site = spec.site("camera_color_optical_frame")
    if site is not None:
        site.pos = scenario.true_e_t_c
        site.quat = _quat_from_matrix(scenario.true_e_R_c)
    if getattr(scenario, "board", None) is not None:
        _add_board(spec, scenario, desk_rgba)
    else:
        _add_tag(spec, scenario, desk_rgba)
    # -- lights, no shadows ---------------------------------------------------------------
    for pos in ([0.5, 0.0, 1.5], [0.0, 0.8, 1.2]):
        light = spec.worldbody.add_light(pos=pos, dir=-np.asarray(pos) / np.linalg.norm(pos))
        light.castshadow = False
    try:
        return spec.compile()
    except Exception as exc:
        raise SceneError(f"cannot compile the scene: {exc}") from None


def _add_tag(spec, scenario, desk_rgba):
    """One tag (geom ``apriltag``) on its support."""
    # -- tag: a thin box whose top face carries the texture ----------------------------
    corners = scenario.corners_world
    if corners.shape[0] != 4:
        raise SceneError(f"tag.corners_world must hold the 4 tag corners, got {corners.shape[0]}")
    centre = corners.mean(axis=0)
    e1 = corners[1] - corners[0]
    e2 = corners[3] - corners[0]
    normal = np.cross(e1, e2)
    if np.linalg.norm(normal) < 1e-9:
        raise SceneError("tag.corners_world are degenerate")
    normal /= np.linalg.norm(normal)
    side = 0.5 * (np.linalg.norm(e1) + np.linalg.norm(e2))
    img, frac = tag_texture(scenario.tag_family, scenario.tag_id)
    tex = spec.add_texture(name="apriltag", type=mujoco.mjtTexture.mjTEXTURE_2D,
                           width=img.shape[1], height=img.shape[0], nchannel=3)
    tex.data = img.tobytes()
    mat = spec.add_material(name="apriltag")
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "apriltag"
    half = 0.5 * side / frac
    thick = 0.0005
    # Box axes: x along Q4 -> Q3 ... chosen so that the texture's image rows/columns map
    # onto the tag with Q1..Q4 at the detector's corners (checked by test_bridge_scene).
    x_axis = (corners[3] - corners[2]) / np.linalg.norm(corners[3] - corners[2])
    if normal[2] < 0:
        normal = -normal
    y_axis = np.cross(normal, x_axis)
    R = np.column_stack([x_axis, y_axis, normal])
    spec.worldbody.add_geom(name="apriltag", type=mujoco.mjtGeom.mjGEOM_BOX,
                            size=[half, half, thick], pos=centre - normal * thick,
                            quat=_quat_from_matrix(R), material="apriltag",
                            contype=0, conaffinity=0, group=SCENE_GROUP)
    # -- support behind the tag, in the tag's plane --------------------------------------
    # (a horizontal desk at the tag centre's height would bury half of a tilted tag)
    R_support = support_frame(normal)
    top = centre - normal * (2 * thick)                  # the support's face, behind the tag
    spec.worldbody.add_geom(name="desk", type=mujoco.mjtGeom.mjGEOM_BOX,
                            size=list(SUPPORT_HALF_SIZE), pos=top - normal * SUPPORT_HALF_SIZE[2],
                            quat=_quat_from_matrix(R_support), rgba=list(desk_rgba),
                            contype=0, conaffinity=0, group=SCENE_GROUP)


#: White plate of a board around its tags' black squares, in tag sides.
BOARD_MARGIN_SIDES = 0.5


def _add_board(spec, scenario, desk_rgba):
    """Add a board's tags (geoms ``apriltag_<id>``, own textures) on a white plate.

    Each tag is the single tag's textured box (black square plus white margin) at its centre
    in the board plane; the plate (white) and the support lie behind, so that a hidden tag
    (:class:`~sim_bridge.physics.CameraRenderer`) shows the white plate.
    """
    b = scenario.board
    x_b, y_b, normal = b.b_R_board[:, 0], b.b_R_board[:, 1], b.b_R_board[:, 2]
    # the single tag's box axes (x along lt -> ... see _add_tag): x = -x_b, y = -y_b
    R = np.column_stack([-x_b, -y_b, normal])
    thick = 0.0005
    for tag_id, c in zip(b.tag_ids, b.centres):
        img, frac = tag_texture(scenario.tag_family, int(tag_id))
        name = f"apriltag_{int(tag_id)}"
        tex = spec.add_texture(name=name, type=mujoco.mjtTexture.mjTEXTURE_2D,
                               width=img.shape[1], height=img.shape[0], nchannel=3)
        tex.data = img.tobytes()
        mat = spec.add_material(name=name)
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = name
        half = 0.5 * b.side_m / frac
        centre = b.b_t_board + b.b_R_board[:, :2] @ c
        spec.worldbody.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX,
                                size=[half, half, thick], pos=centre - normal * thick,
                                quat=_quat_from_matrix(R), material=name,
                                contype=0, conaffinity=0, group=SCENE_GROUP)
    lo = b.centres.min(axis=0) - (0.5 + BOARD_MARGIN_SIDES) * b.side_m
    hi = b.centres.max(axis=0) + (0.5 + BOARD_MARGIN_SIDES) * b.side_m
    mid = b.b_t_board + b.b_R_board[:, :2] @ (0.5 * (lo + hi))
    plate = mid - normal * (2 * thick)                  # the plate's face, behind the tags
    spec.worldbody.add_geom(name="board", type=mujoco.mjtGeom.mjGEOM_BOX,
                            size=[*(0.5 * (hi - lo)), thick], pos=plate - normal * thick,
                            quat=_quat_from_matrix(b.b_R_board), rgba=[1.0, 1.0, 1.0, 1.0],
                            contype=0, conaffinity=0, group=SCENE_GROUP)
    R_support = support_frame(normal)
    top = plate - normal * (2 * thick)
    spec.worldbody.add_geom(name="desk", type=mujoco.mjtGeom.mjGEOM_BOX,
                            size=list(SUPPORT_HALF_SIZE), pos=top - normal * SUPPORT_HALF_SIZE[2],
                            quat=_quat_from_matrix(R_support), rgba=list(desk_rgba),
                            contype=0, conaffinity=0, group=SCENE_GROUP)


def tag_geoms(model, scenario):
    """{tag id: geom id} of the tags of the scene (a board's, or the one tag)."""
    if getattr(scenario, "board", None) is not None:
        return {int(t): model.geom(f"apriltag_{int(t)}").id for t in scenario.board.tag_ids}
    return {int(scenario.tag_id): model.geom("apriltag").id}


def camera_intrinsics(model, name="camera_color"):
    """K (3, 3) implied by a MuJoCo camera's focal_pixel / principal_pixel / resolution."""
    cid = model.camera(name).id
    W, H = model.cam_resolution[cid]
    # MjModel stores intrinsics in length units over the sensor size
    fx = model.cam_intrinsic[cid][0] / model.cam_sensorsize[cid][0] * W
    fy = model.cam_intrinsic[cid][1] / model.cam_sensorsize[cid][1] * H
    px = model.cam_intrinsic[cid][2] / model.cam_sensorsize[cid][0] * W
    py = model.cam_intrinsic[cid][3] / model.cam_sensorsize[cid][1] * H
    return np.array([[fx, 0.0, (W - 1) / 2.0 - px], [0.0, fy, (H - 1) / 2.0 - py],
                     [0.0, 0.0, 1.0]])
