"""Reference pose files: the taught image of one reference pose (ROS parameter YAML).

Format (``config/reference_pose_<k>.yaml``)::

    /**:
      ros__parameters:
        reference:
          name: pose1
          pixels: [u1, v1, u2, v2, u3, v3, u4, v4]   # Q1..Q4 [px]
          normal: [nx, ny, nz]     # unit plane normal in the reference camera frame
          joint_positions: [q1, ..., q7]             # robot at teaching time [rad]
          frames: 30               # images averaged
          stamp: 12.345            # time of the last image [s]

The normal disambiguates the homography decomposition (two physical solutions); the teach
tool gets it from the tag's known side length (IPPE pose of the averaged corners).
"""

import cv2
import numpy as np
import yaml

from clhbvs_ros.core.yaml_io import read_yaml


class ReferenceError(ValueError):
    """An unreadable or invalid reference pose file (the message names the field)."""


class ReferencePose:
    """One taught reference: pixels (N, 2), normal (3,), joint positions, name."""

    def __init__(self, name, pixels, normal=None, joint_positions=None, frames=0, stamp=0.0,
                 path=None):
        self.name = str(name)
        self.pixels = np.asarray(pixels, dtype=float).reshape(-1, 2)
        self.normal = None if normal is None else np.asarray(normal, dtype=float)
        self.joint_positions = None if joint_positions is None else \
            np.asarray(joint_positions, dtype=float)
        self.frames = int(frames)
        self.stamp = float(stamp)
        self.path = path

    def to_yaml(self):
        """Return the file's text."""
        ref = {"name": self.name, "pixels": [float(v) for v in self.pixels.ravel()],
               "frames": self.frames, "stamp": self.stamp}
        if self.normal is not None:
            ref["normal"] = [float(v) for v in self.normal]
        if self.joint_positions is not None:
            ref["joint_positions"] = [float(v) for v in self.joint_positions]
        return yaml.safe_dump({"/**": {"ros__parameters": {"reference": ref}}},
                              sort_keys=False, default_flow_style=None)


def load_reference(path):
    """Read a reference pose file; raise ReferenceError naming the problem."""
    data = read_yaml(path, "reference", ReferenceError)
    try:
        ref = next(iter(data.values()))["ros__parameters"]["reference"]
    except (AttributeError, KeyError, TypeError, StopIteration):
        raise ReferenceError(f"{path}: missing '/**: ros__parameters: reference'") from None
    if not isinstance(ref, dict):
        raise ReferenceError(f"{path}: field 'reference' must be a mapping (name, pixels, "
                             f"...), got {ref!r}")
    px = ref.get("pixels")
    try:
        pixels = np.asarray(px, dtype=float)
    except (TypeError, ValueError):
        raise ReferenceError(f"{path}: field 'reference.pixels' must be numbers, got {px!r}") \
            from None
    if pixels.ndim != 1 or pixels.size < 8 or pixels.size % 2 or not np.all(np.isfinite(pixels)):
        raise ReferenceError(f"{path}: field 'reference.pixels' must be >= 4 (u, v) pairs, "
                             f"got {px!r}")
    normal = ref.get("normal")
    if normal is not None:
        n = np.asarray(normal, dtype=float)
        if n.shape != (3,) or not np.all(np.isfinite(n)) or abs(np.linalg.norm(n) - 1) > 1e-3:
            raise ReferenceError(f"{path}: field 'reference.normal' must be a unit 3-vector, "
                                 f"got {normal!r}")
    return ReferencePose(ref.get("name", path), pixels, normal, ref.get("joint_positions"),
                         ref.get("frames", 0), ref.get("stamp", 0.0), path)


#: Detector order Q1..Q4 (lb, rb, rt, lt) -> OpenCV's SOLVEPNP_IPPE_SQUARE order
#: (lt, rt, rb, lb: object points (-h, h), (h, h), (h, -h), (-h, -h), x right, y up).
_IPPE_ORDER = [3, 2, 1, 0]


def tag_pose(pixels, K, side_m):
    """Return (c_R_t, c_t_t, reprojection error [px]) of a square tag from its 4 corners.

    ``pixels`` are Q1..Q4 in the detector's order (lb, rb, rt, lt of the tag's upright
    pattern). cv2.SOLVEPNP_IPPE_SQUARE requires the object points in OpenCV's documented
    order ((-h, h), (h, h), (h, -h), (-h, -h)) whatever object points it is given, so the
    corners are reordered to it (given in another order, it fits a mirrored square: both
    candidates reproject hundreds of px off and the normal is arbitrary). Of the two IPPE
    candidates the one with the smaller RMS reprojection error is returned, with that error.
    """
    h = side_m / 2.0
    obj = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
    img = np.asarray(pixels, float).reshape(4, 2)[_IPPE_ORDER]
    K = np.asarray(K, float)
    try:
        n, rvecs, tvecs, errs = cv2.solvePnPGeneric(
            obj, img.reshape(4, 1, 2), K, None, flags=cv2.SOLVEPNP_IPPE_SQUARE)
    except cv2.error as exc:
        raise ReferenceError(f"cannot estimate the tag pose from the reference pixels: "
                             f"{exc.err}") from None
    if not n:
        raise ReferenceError("cannot estimate the tag pose from the reference pixels")
    k = int(np.argmin(np.ravel(errs)))
    R, _ = cv2.Rodrigues(rvecs[k])
    return R, np.ravel(tvecs[k]), float(np.ravel(errs)[k])


def tag_normal(pixels, K, side_m, max_reprojection_px=None):
    """Return the tag plane's unit normal in the camera frame, pointing away from it.

    From :func:`tag_pose`; with ``max_reprojection_px``, raise ReferenceError when that pose
    reprojects worse than this (wrong corner order, wrong side length, not a square).
    """
    R, _, err = tag_pose(pixels, K, side_m)
    if max_reprojection_px is not None and not err <= max_reprojection_px:
        raise ReferenceError(f"the tag pose from the corners reprojects {err:.2f} px off "
                             f"(max {max_reprojection_px} px): the corners are not a square's "
                             f"(a corner off, e.g. an outlier frame or a partly hidden tag)")
    n = R[:, 2]
    x = np.linalg.solve(K, np.array([pixels[0][0], pixels[0][1], 1.0]))
    return n if n @ x > 0 else -n


def check_reference(ref, K=None, image_size=None):
    """Raise ReferenceError when ``ref`` can never give a measurement.

    A reference needs exactly the 4 corners Q1..Q4 feature_node publishes, at pixel
    coordinates >= 0 (inside ``image_size`` = (width, height) when given), no three of them
    collinear (the homography is then undetermined), and a plane normal, when stored, on
    the tag's side: n^T K^-1 p > 0 for every corner with K, n_z > 0 (facing the camera)
    without it.
    """
    where = ref.path or ref.name
    px = ref.pixels
    if px.shape[0] > 4:         # a board's points (docs/scenarios.md#boards)
        _check_board_reference(ref, where, K, image_size)
        return
    if px.shape != (4, 2):
        raise ReferenceError(f"{where}: field 'reference.pixels' must hold the 4 corners "
                             f"Q1..Q4 (8 numbers), got {px.shape[0]} points")
    if not np.all(np.isfinite(px)) or np.any(px < 0) or (
            image_size is not None and (np.any(px[:, 0] > image_size[0] - 1)
                                        or np.any(px[:, 1] > image_size[1] - 1))):
        size = "" if image_size is None else f" {image_size[0]}x{image_size[1]}"
        raise ReferenceError(f"{where}: field 'reference.pixels' = {px.ravel().tolist()} is "
                             f"outside the image{size}")
    scale = max(float(np.ptp(px, axis=0).max()), 1e-12)
    for i, j, k in ((0, 1, 2), (0, 1, 3), (0, 2, 3), (1, 2, 3)):
        a, b = px[j] - px[i], px[k] - px[i]
        if abs(a[0] * b[1] - a[1] * b[0]) < 1e-3 * scale ** 2:
            raise ReferenceError(f"{where}: field 'reference.pixels': corners Q{i + 1}, "
                                 f"Q{j + 1}, Q{k + 1} are collinear or coincide "
                                 f"({px.ravel().tolist()})")
    if ref.normal is not None:
        n = ref.normal
        if K is None:
            bad = not n[2] > 0
        else:
            rays = np.linalg.solve(np.asarray(K, float), np.vstack([px.T, np.ones(4)]))
            bad = not np.all(n @ rays > 0)
        if bad:
            raise ReferenceError(f"{where}: field 'reference.normal' = {n.tolist()} points "
                                 f"towards the camera (the plane's normal must point away "
                                 f"from it: mirrored?)")


def _check_board_reference(ref, where, K, image_size):
    """check_reference of a board's N > 4 points: inside the image, not on one line."""
    px = ref.pixels
    if not np.all(np.isfinite(px)) or np.any(px < 0) or (
            image_size is not None and (np.any(px[:, 0] > image_size[0] - 1)
                                        or np.any(px[:, 1] > image_size[1] - 1))):
        raise ReferenceError(f"{where}: field 'reference.pixels' has a point outside the "
                             f"image: {np.round(px, 1).ravel().tolist()}")
    sv = np.linalg.svd(px - px.mean(axis=0), compute_uv=False)
    if not sv[1] > 1e-3 * max(sv[0], 1e-12):
        raise ReferenceError(f"{where}: field 'reference.pixels': the {len(px)} points lie on "
                             f"one line")
    if ref.normal is not None and K is not None:
        rays = np.linalg.solve(np.asarray(K, float), np.vstack([px.T, np.ones(len(px))]))
        if not np.all(ref.normal @ rays > 0):
            raise ReferenceError(f"{where}: field 'reference.normal' = {ref.normal.tolist()} "
                                 f"points towards the camera (mirrored?)")
