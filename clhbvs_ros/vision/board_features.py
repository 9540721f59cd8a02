"""Every visible corner of an AprilTag board, with its point id (ROS-free).

The board's tags are given by their ids in the board's order; point ``4 i + c`` is corner
c (lb, rb, rt, lt: the AprilTag library's order) of the i-th tag (:mod:`clhbvs_ros.core.board`).
A tag is used when it decodes with at most ``max_hamming`` corrected bits and all its
corners are at least ``border_margin_px`` inside the image; tags of other ids are ignored.
Two detections of one id are both returned (homography_node's robust estimate keeps the
one that agrees with the rest of the board). Pixel convention and undistortion as
:mod:`clhbvs_ros.vision.tag_features`.
"""

import numpy as np

from clhbvs_ros.vision.tag_features import (check_detection_input, check_intrinsics,
                                            FeatureError, undistort_corners)


class BoardFeatureExtractor:
    """Detect the tags ``tag_ids`` of a board; return (corners (M, 2) [px], ids (M,))."""

    def __init__(self, family="tag36h11", tag_ids=(0,), border_margin_px=2.0, max_hamming=0):
        import apriltag
        try:
            self.detector = apriltag.apriltag(family)
        except Exception as exc:
            raise ValueError(f"unknown AprilTag family {family!r}: {exc}") from None
        self.family = family
        self.tag_ids = [int(t) for t in tag_ids]
        if len(set(self.tag_ids)) != len(self.tag_ids) or not self.tag_ids:
            raise ValueError(f"board tag ids {self.tag_ids} must be unique and not empty")
        self.slot = {t: i for i, t in enumerate(self.tag_ids)}
        self.border_margin_px = float(border_margin_px)
        self.max_hamming = int(max_hamming)
        self.counts = {"window": 0, "full": 0}       # feature_node's exit line

    def extract(self, gray, K=None, D=None, info_size=None):
        """Return ``(corners (M, 2), ids (M,))`` of the board's tags seen in ``gray``.

        ``info_size``: the CameraInfo's (width, height), as for TagFeatureExtractor.extract.
        Raises FeatureError when no tag of the board is usable (the message says why).
        """
        h, w = gray.shape[:2]
        D = check_detection_input(gray, D, info_size)
        self.counts["full"] += 1
        found = self.detector.detect(gray)
        m = self.border_margin_px
        pts, ids, seen = [], [], []
        for d in found:
            tid = int(d["id"])
            if tid not in self.slot:
                continue
            seen.append(tid)
            if int(d["hamming"]) > self.max_hamming:
                continue
            c = np.asarray(d["lb-rb-rt-lt"], dtype=float) - 0.5
            if np.any(c < m) or np.any(c[:, 0] > w - 1 - m) or np.any(c[:, 1] > h - 1 - m):
                continue
            pts.append(c)
            ids.extend(4 * self.slot[tid] + k for k in range(4))
        if not pts:
            if not found:
                raise FeatureError(f"no {self.family} tag found")
            others = sorted(int(d["id"]) for d in found)
            raise FeatureError(f"no usable tag of the board {self.tag_ids} (saw ids {others}"
                               f"{'; partly outside or corrected bits' if seen else ''})")
        corners = np.vstack(pts)
        if K is not None and D is not None and np.any(np.asarray(D) != 0.0):
            corners = undistort_corners(corners, check_intrinsics(K), D)
        return corners, np.asarray(ids, dtype=int)


def board_normal(pixels, K, points_board, max_reprojection_px=None):
    """Return the board plane's unit normal in the camera frame (away from it).

    ``pixels`` (N, 2) of the board points ``points_board`` (N, 2) [m] (board plane, z = 0):
    IPPE for a plane, refined by Levenberg-Marquardt on all points. With
    ``max_reprojection_px``, raise FeatureError when the pose reprojects worse (RMS).
    """
    import cv2
    img = np.asarray(pixels, dtype=float).reshape(-1, 1, 2)
    obj = np.column_stack([np.asarray(points_board, dtype=float), np.zeros(len(img))])
    K = np.asarray(K, dtype=float)
    ok, rvec, tvec = cv2.solvePnP(obj, img, K, None, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        raise FeatureError("cannot estimate the board pose from its pixels")
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, None, rvec, tvec)
    back, _ = cv2.projectPoints(obj, rvec, tvec, K, None)
    err = float(np.sqrt(np.mean(np.sum((back - img) ** 2, axis=2))))
    if max_reprojection_px is not None and not err <= max_reprojection_px:
        raise FeatureError(f"the board pose from the pixels reprojects {err:.2f} px off (max "
                           f"{max_reprojection_px} px): a corner off or the wrong board")
    R, _ = cv2.Rodrigues(rvec)
    n = R[:, 2]
    x = np.linalg.solve(K, np.array([img[0, 0, 0], img[0, 0, 1], 1.0]))
    return n if n @ x > 0 else -n
