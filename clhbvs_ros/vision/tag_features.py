"""AprilTag corners as the features Q1..Q4 of CL-HBVS (ROS-free).

Order: Q1..Q4 are the tag's corners in the AprilTag library's order (lb, rb, rt, lt: left
bottom, right bottom, right top, left top of the tag's own upright pattern). Coordinates are
pixels with the OpenCV convention (the centre of the top-left pixel is (0, 0)): the library
reports pixel centres at +0.5, which is subtracted here.
"""

import cv2
import numpy as np

_ENCODINGS = {"mono8": 1, "rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4}


class FeatureError(ValueError):
    """No valid features in this frame; the message says why."""


def image_to_gray(encoding, height, width, step, data):
    """Return the (height, width) uint8 gray image of a sensor_msgs/Image's fields.

    Raises FeatureError for an unsupported encoding, a zero size or a data length that
    does not match ``step * height``.
    """
    if encoding not in _ENCODINGS:
        raise FeatureError(f"image encoding {encoding!r} is not supported "
                           f"(use one of {', '.join(_ENCODINGS)})")
    ch = _ENCODINGS[encoding]
    if height <= 0 or width <= 0:
        raise FeatureError(f"image has zero size ({width}x{height})")
    if step < width * ch or len(data) != step * height:
        raise FeatureError(f"image data has {len(data)} bytes, expected step {step} x height "
                           f"{height} with step >= {width * ch}")
    buf = np.frombuffer(data, dtype=np.uint8).reshape(height, step)[:, :width * ch]
    if ch == 1:
        return np.ascontiguousarray(buf)
    img = buf.reshape(height, width, ch)
    code = {("rgb8", 3): cv2.COLOR_RGB2GRAY, ("bgr8", 3): cv2.COLOR_BGR2GRAY,
            ("rgba8", 4): cv2.COLOR_RGBA2GRAY, ("bgra8", 4): cv2.COLOR_BGRA2GRAY}[(encoding, ch)]
    return cv2.cvtColor(img, code)


def check_intrinsics(K):
    """Return K as a (3, 3) array or raise FeatureError when it is unusable."""
    K = np.asarray(K, dtype=float).reshape(3, 3)
    if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0 or K[2, 2] == 0:
        raise FeatureError(f"camera intrinsics K are invalid: {K.ravel().tolist()}")
    return K


class TagFeatureExtractor:
    """Detect one AprilTag and return its four corners Q1..Q4 [px].

    Parameters
    ----------
    family : AprilTag family (``tag36h11``).
    tag_id : id of the tag to use.
    border_margin_px : reject a tag whose corner lies closer than this to the image border
        (partially outside the image).
    max_hamming : reject detections with more corrected bits than this. A tag cut by the
        image border can still decode with a corrected bit, with its corners pulled inside
        the image by pixels (measured: 15 px); 0 rejects those.
    window : detect in a window around the previous frame's corners first (see
        :meth:`window_for`): the whole image only when the tag is not found there, its
        corners come within WINDOW_INNER_PX of the window's edge, or every
        ``full_frame_every``-th frame (a second tag with the same id is still reported).
        The library's threshold tiles are 4 px and its quads local, so the window (aligned
        to 4 px) gives the whole image's corners (measured on rendered frames: within
        3e-4 px, ``python -m clhbvs_ros.bench.bridge``) in 0.7x the time.
    full_frame_every : with ``window``, detect in the whole image at least this often
        [frames].

    """

    def __init__(self, family="tag36h11", tag_id=0, border_margin_px=2.0, max_hamming=0,
                 window=False, full_frame_every=30):
        import apriltag
        try:
            self.detector = apriltag.apriltag(family)
        except Exception as exc:
            raise ValueError(f"unknown AprilTag family {family!r}: {exc}") from None
        self.family = family
        self.tag_id = int(tag_id)
        self.border_margin_px = float(border_margin_px)
        self.max_hamming = int(max_hamming)
        self.window = bool(window)
        self.full_frame_every = max(1, int(full_frame_every))
        self.last_corners = None        # the previous frame's corners (distorted) [px]
        self._windowed = 0              # frames detected in a window since the last full one
        self.counts = {"window": 0, "full": 0}

    def window_for(self, shape):
        """Return the window (x0, y0, x1, y1) [px] to detect in, or None: the whole image.

        The previous corners' bounding box grown by half its size (at least
        WINDOW_MARGIN_PX) on each side - the tag's motion between frames - with edges on
        multiples of 4 px (the library's threshold tiles), clipped to the image.
        """
        if not self.window or self.last_corners is None or \
                self._windowed + 1 >= self.full_frame_every:
            return None
        h, w = shape[:2]
        lo, hi = self.last_corners.min(axis=0), self.last_corners.max(axis=0)
        m = max(WINDOW_MARGIN_PX, 0.5 * float(np.max(hi - lo)))
        x0, y0 = (max(0, int((v - m) // 4) * 4) for v in lo)
        x1 = min(w, int(-((-(hi[0] + m)) // 4)) * 4)
        y1 = min(h, int(-((-(hi[1] + m)) // 4)) * 4)
        if (x1 - x0) * (y1 - y0) > 0.8 * w * h or x1 - x0 < MIN_IMAGE_SIDE_PX or \
                y1 - y0 < MIN_IMAGE_SIDE_PX:
            return None
        return x0, y0, x1, y1

    def _detect_in_window(self, gray, box):
        """Return the tag's corners found in window ``box`` (image coordinates), or None.

        None (then the whole image is searched): not found, not unique, too many corrected
        bits, or too close to an edge of the window that is not the image's.
        """
        x0, y0, x1, y1 = box
        h, w = gray.shape[:2]
        mine = [d for d in self.detector.detect(np.ascontiguousarray(gray[y0:y1, x0:x1]))
                if int(d["id"]) == self.tag_id]
        if len(mine) != 1 or int(mine[0]["hamming"]) > self.max_hamming:
            return None
        corners = np.asarray(mine[0]["lb-rb-rt-lt"], dtype=float) + (x0, y0)
        lo, hi = corners.min(axis=0), corners.max(axis=0)
        m = WINDOW_INNER_PX
        if (x0 > 0 and lo[0] < x0 + m) or (y0 > 0 and lo[1] < y0 + m) or \
                (x1 < w and hi[0] > x1 - m) or (y1 < h and hi[1] > y1 - m):
            return None
        return corners

    def extract(self, gray, K=None, D=None, info_size=None):
        """Return the (4, 2) corners Q1..Q4 of the tag in ``gray`` [px].

        With K and non-zero distortion D (OpenCV plumb_bob / rational), the corners are
        undistorted to the ideal pinhole image of K. ``info_size`` = (width, height) of the
        CameraInfo that came with the image: K is for that resolution, so another size of
        the image is refused. Raises FeatureError with the reason.
        """
        h, w = gray.shape[:2]
        D = check_detection_input(gray, D, info_size)
        box = self.window_for(gray.shape)
        self.last_corners = None            # set again when this frame's tag is accepted
        corners = None if box is None else self._detect_in_window(gray, box)
        if corners is not None:
            self._windowed += 1
            self.counts["window"] += 1
        else:
            self._windowed = 0
            self.counts["full"] += 1
            corners = self._detect_full(gray)
        corners = corners - 0.5
        m = self.border_margin_px
        if np.any(corners < m) or np.any(corners[:, 0] > w - 1 - m) or \
                np.any(corners[:, 1] > h - 1 - m):
            raise FeatureError(f"tag {self.tag_id} is partially outside the image "
                               f"(corners {np.round(corners, 1).tolist()})")
        self.last_corners = corners
        if K is not None and D is not None and np.any(np.asarray(D) != 0.0):
            K = check_intrinsics(K)
            corners = undistort_corners(corners, K, D)
        return corners

    def _detect_full(self, gray):
        """Return the tag's corners in the whole image (the library's +0.5 convention)."""
        found = self.detector.detect(gray)
        mine = [d for d in found if int(d["id"]) == self.tag_id]
        if not found:
            raise FeatureError(f"no {self.family} tag found")
        if not mine:
            ids = sorted(int(d["id"]) for d in found)
            raise FeatureError(f"tag id {self.tag_id} not found (saw ids {ids})")
        if len(mine) > 1:
            raise FeatureError(f"{len(mine)} candidates for tag id {self.tag_id}")
        if int(mine[0]["hamming"]) > self.max_hamming:
            raise FeatureError(f"tag {self.tag_id} decoded with {int(mine[0]['hamming'])} "
                               f"corrected bit(s) (max_hamming {self.max_hamming}): partly "
                               f"hidden or outside the image")
        return np.asarray(mine[0]["lb-rb-rt-lt"], dtype=float)


#: Smallest image side given to the detector [px] (a tag needs about 10 px, and the
#: AprilTag library crashes on images 4 px high or less).
MIN_IMAGE_SIDE_PX = 10
#: Detection window: at least this margin around the previous corners [px] ...
WINDOW_MARGIN_PX = 32
#: ... and corners at least this far inside an edge of the window that is not the image's
#: [px] (4 threshold tiles: the tiles at a window's edge see fewer neighbours)
WINDOW_INNER_PX = 16

#: Distortion vector lengths OpenCV's models take (plumb_bob 5, rational_polynomial 8, ...).
_D_SIZES = (4, 5, 8, 12, 14)


def check_detection_input(gray, D, info_size=None):
    """Return D checked (or None); raise FeatureError for an image too small to search.

    ``info_size`` = (width, height) of the CameraInfo that came with the image: K is for
    that resolution, so an image of another size is refused.
    """
    h, w = gray.shape[:2]
    if h < MIN_IMAGE_SIDE_PX or w < MIN_IMAGE_SIDE_PX:
        # the AprilTag library crashes (SIGSEGV) on images 4 px high or less
        raise FeatureError(f"image {w}x{h} is too small for tag detection (needs >= "
                           f"{MIN_IMAGE_SIDE_PX} px each side)")
    if info_size is not None and tuple(int(v) for v in info_size) != (w, h):
        raise FeatureError(f"CameraInfo width x height = {int(info_size[0])}x"
                           f"{int(info_size[1])} differs from the image's {w}x{h}: its K "
                           f"is for another resolution, frame not used")
    return None if D is None else check_distortion(D)


def check_distortion(D):
    """Return D as a float array or raise FeatureError when it is unusable."""
    D = np.asarray(D, dtype=float).ravel()
    if D.size not in _D_SIZES or not np.all(np.isfinite(D)):
        sizes = ", ".join(str(n) for n in _D_SIZES[:-1]) + f" or {_D_SIZES[-1]}"
        raise FeatureError(f"CameraInfo D is invalid: {D.tolist()} (needs {sizes} finite "
                           f"values)")
    return D


def undistort_corners(corners, K, D, tol_px=0.5):
    """Undistort pixel ``corners`` (N, 2) into the ideal image of K; check the result.

    OpenCV's iterative undistortion does not converge for implausible coefficients
    (|k1| = 1e6 returns the principal point, or the input, for every corner): the result
    is accepted only when distorting it again gives back the measured corners within
    ``tol_px``, and the corners stay distinct. Raises FeatureError.
    """
    corners = np.asarray(corners, dtype=float).reshape(-1, 2)
    und = cv2.undistortPoints(corners.reshape(-1, 1, 2), K, D, P=K).reshape(-1, 2)
    if np.all(np.isfinite(und)):
        rays = np.linalg.solve(K, np.vstack([und.T, np.ones(len(und))])).T
        back, _ = cv2.projectPoints(rays.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
        err = float(np.abs(back.reshape(-1, 2) - corners).max())
        gaps = [np.linalg.norm(a - b) for i, a in enumerate(und) for b in und[i + 1:]]
        if err <= tol_px and min(gaps, default=1.0) > 1.0:
            return und
    else:
        err = float("nan")
    raise FeatureError(f"CameraInfo D = {np.asarray(D).tolist()} does not undistort the "
                       f"corners (re-distorted {err:.3g} px off the detection)")
