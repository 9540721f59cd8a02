"""Eye-in-hand calibration from the servoing tag: the camera mount ``flange_T_camera``.

The paper takes the extrinsics c_R_e, c_t_e as "available from offline calibration"
(Section II); this module computes them from views of the AprilTag the servo uses.

A view is the flange pose ``b_T_e`` (forward kinematics of a joint state) and the tag's four
corners in the image (Q1..Q4, the AprilTag library's order lb, rb, rt, lt). The unknowns are
the mount ``X = e_T_c`` and the tag's pose ``Y = b_T_t`` in the base, with
``b_T_e(i) X c_T_t(i) = Y`` for every view i (AX = XB after eliminating Y).

* closed forms: OpenCV's five ``calibrateHandEye`` methods on per-view IPPE tag poses;
* ``refined``: joint least squares (scipy.optimize.least_squares) of X and Y on the corners'
  reprojection errors, started from the closed form with the smallest residual.

Each method's residual is the RMS reprojection error with the tag pose Y fitted for its X.
Degenerate view sets raise :class:`CalibrationError` with one line saying what is missing.
No ROS here: the CLI and the nodes are in :mod:`clhbvs_ros.calibrate_hand_eye`.
"""

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from .geometry import project, rotation_error

#: OpenCV's closed-form AX = XB solvers, by the name the report uses.
OPENCV_METHODS = {
    "tsai": cv2.CALIB_HAND_EYE_TSAI,
    "park": cv2.CALIB_HAND_EYE_PARK,
    "horaud": cv2.CALIB_HAND_EYE_HORAUD,
    "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
    "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
}
MIN_VIEWS = 3
#: a view closer than this to an accepted one (both rotation and translation) adds nothing
MIN_ROTATION_DEG = 2.0
MIN_TRANSLATION_M = 0.005
#: the relative rotations must span two axes: 2nd singular value of the axis-angle
#: vectors of the motions between views, relative to the first
MIN_SECOND_AXIS = 0.05


class CalibrationError(ValueError):
    """The views cannot give a hand-eye calibration; the message says what is missing."""


@dataclass
class View:
    """One view: the flange pose in {B} and the tag corners seen there (None: not found)."""

    b_R_e: np.ndarray
    b_t_e: np.ndarray
    pixels: np.ndarray = None            # (4, 2) Q1..Q4 [px]
    q: np.ndarray = None                 # joint positions, when known
    stamp: float = 0.0


@dataclass
class MethodResult:
    """One method's hand-eye ``e_T_c``, its tag pose ``b_T_t`` and reprojection residuals."""

    e_R_c: np.ndarray
    e_t_c: np.ndarray
    b_R_t: np.ndarray
    b_t_t: np.ndarray
    residual_px: np.ndarray              # (n_views,) RMS over each view's corners
    rms_px: float


@dataclass
class Calibration:
    """All methods' results on the accepted views, and which views were rejected why."""

    methods: dict                        # name -> MethodResult; "refined" included
    views: list                          # accepted View objects
    rejected: list = field(default_factory=list)   # (index, reason)
    best_opencv: str = ""


def tag_model(side):
    """Corners Q1..Q4 (lb, rb, rt, lt) in the tag's frame {T} (z = 0) [m]."""
    h = 0.5 * float(side)
    return np.array([[-h, -h, 0.0], [h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0]])


def rotation_angle_deg(R):
    """Angle of a rotation matrix [deg]."""
    return float(np.degrees(np.linalg.norm(rotation_error(R))))


def tag_pose(K, pixels, side):
    """(c_R_t, c_t_t) of the tag from its corners (IPPE, the better of its two solutions)."""
    obj = tag_model(side)
    n, rvecs, tvecs, errs = cv2.solvePnPGeneric(
        obj, np.asarray(pixels, dtype=np.float64).reshape(4, 1, 2), np.asarray(K, float),
        None, flags=cv2.SOLVEPNP_IPPE)
    best = int(np.argmin(np.asarray(errs).ravel())) if n > 1 else 0
    R, _ = cv2.Rodrigues(rvecs[best])
    return R, tvecs[best].ravel()


def _motion_axes(views):
    """Axis-angle vectors of the flange rotations of every view relative to the first."""
    R0 = views[0].b_R_e
    return np.array([rotation_error(R0.T @ v.b_R_e) for v in views[1:]])


def select_views(views):
    """Split views into accepted ones and (index, reason) of the rejected.

    Rejected: the tag not found, or within ``MIN_ROTATION_DEG`` and ``MIN_TRANSLATION_M`` of
    an accepted view (it adds no motion).
    """
    accepted, rejected = [], []
    for i, v in enumerate(views):
        if v.pixels is None or np.asarray(v.pixels).shape != (4, 2) \
                or not np.all(np.isfinite(v.pixels)):
            rejected.append((i, "tag not found"))
            continue
        close = [a for a in accepted
                 if rotation_angle_deg(a.b_R_e.T @ v.b_R_e) < MIN_ROTATION_DEG
                 and np.linalg.norm(a.b_t_e - v.b_t_e) < MIN_TRANSLATION_M]
        if close:
            rejected.append((i, "too close to an accepted view (adds no motion)"))
            continue
        accepted.append(v)
    return accepted, rejected


def check_views(views, n_total=None):
    """Raise CalibrationError naming what is missing unless ``views`` can be calibrated."""
    n_total = len(views) if n_total is None else n_total
    if not views:
        raise CalibrationError(f"the tag was not found in any of the {n_total} views: "
                               f"point the camera at the tag")
    if len(views) < MIN_VIEWS:
        raise CalibrationError(f"{len(views)} usable views (of {n_total}), at least "
                               f"{MIN_VIEWS} are needed: add views with the tag in sight")
    axes = _motion_axes(views)
    sv = np.linalg.svd(axes, compute_uv=False)
    if sv[0] < np.radians(MIN_ROTATION_DEG):
        raise CalibrationError(f"the views do not rotate the camera (largest rotation "
                               f"between views {np.degrees(sv[0]):.2f} deg): rotate it about "
                               f"two non-parallel axes")
    if len(sv) < 2 or sv[1] < MIN_SECOND_AXIS * sv[0]:
        axis = np.linalg.svd(axes)[2][0]
        raise CalibrationError(f"all rotations are about one axis ({np.round(axis, 3).tolist()} "
                               f"in the first view's flange frame): rotate the camera about a "
                               f"second, non-parallel axis")


def _T(R, t):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def _inv(T):
    R, t = T[:3, :3], T[:3, 3]
    return _T(R.T, -R.T @ t)


def _project_tag(K, views, obj, X, Y):
    """Corners' pixels in every view for the mount X = e_T_c and the tag pose Y = b_T_t."""
    out = np.empty((len(views), len(obj), 2))
    c_T_e = _inv(X)
    b_x = obj @ Y[:3, :3].T + Y[:3, 3]
    for i, v in enumerate(views):
        c_T_b = c_T_e @ _inv(_T(v.b_R_e, v.b_t_e))
        out[i] = project(K, b_x @ c_T_b[:3, :3].T + c_T_b[:3, 3])
    return out


def _perturb(T, d):
    """T exp(d): d = (rotation vector, translation) in T's own frame."""
    return T @ _T(Rotation.from_rotvec(d[:3]).as_matrix(), d[3:])


def _mean_pose(Ts):
    """Chordal mean of poses (rotation by SVD of the summed matrices)."""
    U, _, Vt = np.linalg.svd(sum(T[:3, :3] for T in Ts))
    R = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    return _T(R, np.mean([T[:3, 3] for T in Ts], axis=0))


#: typical step of a pose's parameters (rotation vector [rad], translation [m])
_SCALE = np.r_[0.1, 0.1, 0.1, 0.01, 0.01, 0.01]


def fit_tag(K, views, obj, X):
    """Tag pose Y = b_T_t minimising the reprojection error for a fixed mount X."""
    pix = np.array([v.pixels for v in views])
    Y0 = _mean_pose([_T(v.b_R_e, v.b_t_e) @ X @ _T(*tag_pose(K, v.pixels, obj[1, 0] * 2))
                     for v in views])

    def res(d):
        return (_project_tag(K, views, obj, X, _perturb(Y0, d)) - pix).ravel()
    sol = least_squares(res, np.zeros(6), method="lm", x_scale=_SCALE)
    return _perturb(Y0, sol.x)


def refine(K, views, obj, X0, Y0):
    """Joint least squares of X = e_T_c and Y = b_T_t on all corners' reprojection errors."""
    pix = np.array([v.pixels for v in views])

    def res(d):
        return (_project_tag(K, views, obj, _perturb(X0, d[:6]), _perturb(Y0, d[6:]))
                - pix).ravel()
    sol = least_squares(res, np.zeros(12), method="lm", x_scale=np.tile(_SCALE, 2))
    return _perturb(X0, sol.x[:6]), _perturb(Y0, sol.x[6:])


def _result(K, views, obj, X, Y):
    pix = np.array([v.pixels for v in views])
    err = np.linalg.norm(_project_tag(K, views, obj, X, Y) - pix, axis=2)   # (n, 4)
    per_view = np.sqrt(np.mean(err ** 2, axis=1))
    return MethodResult(X[:3, :3], X[:3, 3], Y[:3, :3], Y[:3, 3], per_view,
                        float(np.sqrt(np.mean(err ** 2))))


def calibrate(K, side, views):
    """Calibrate the mount from ``views`` (View list); return a :class:`Calibration`.

    Raises CalibrationError when the views miss something (tag, count, rotation axes).
    """
    K = np.asarray(K, dtype=float)
    accepted, rejected = select_views(views)
    check_views(accepted, len(views))
    obj = tag_model(side)
    tags = [tag_pose(K, v.pixels, side) for v in accepted]
    R_g2b = [v.b_R_e for v in accepted]
    t_g2b = [v.b_t_e.reshape(3, 1) for v in accepted]
    R_t2c = [R for R, _ in tags]
    t_t2c = [t.reshape(3, 1) for _, t in tags]
    methods = {}
    for name, flag in OPENCV_METHODS.items():
        R, t = cv2.calibrateHandEye(R_g2b, t_g2b, R_t2c, t_t2c, method=flag)
        if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
            continue
        U, _, Vt = np.linalg.svd(R)
        X = _T(U @ Vt, np.asarray(t).ravel())
        methods[name] = _result(K, accepted, obj, X, fit_tag(K, accepted, obj, X))
    if not methods:
        raise CalibrationError("no OpenCV hand-eye method gave a finite solution: the "
                               "views' motions are degenerate")
    best = min(methods, key=lambda n: methods[n].rms_px)
    b = methods[best]
    X, Y = refine(K, accepted, obj, _T(b.e_R_c, b.e_t_c), _T(b.b_R_t, b.b_t_t))
    methods["refined"] = _result(K, accepted, obj, X, Y)
    return Calibration(methods, accepted, rejected, best)


def errors_against(result, e_R_c, e_t_c):
    """(rotation error [deg], translation error [mm]) of a result against a true mount."""
    return (rotation_angle_deg(np.asarray(e_R_c).T @ result.e_R_c),
            float(1000.0 * np.linalg.norm(np.asarray(e_t_c) - result.e_t_c)))


# -- simulated views ------------------------------------------------------------------------
def _reach(robot, b_R_e, b_t_e, q_start, iters=300):
    """Joint positions within the limits putting the flange at (b_R_e, b_t_e), or None.

    Damped least squares from ``q_start``: the posture of a guided arm, not an optimum.
    """
    q = np.array(q_start, dtype=float)
    lo, hi = robot.q_min + 0.02, robot.q_max - 0.02
    for _ in range(iters):
        k = robot.kinematics(q)
        err = np.r_[b_t_e - k.b_t_e, k.b_R_e @ rotation_error(k.b_R_e.T @ b_R_e)]
        if np.linalg.norm(err) < 1e-9:
            return q
        J = k.J
        step = J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(6), err)
        size = np.linalg.norm(step)
        q = np.clip(q + (step if size < 0.3 else 0.3 * step / size), lo, hi)
    return None


def look_at(b_t_c, target, up_hint):
    """Camera orientation b_R_c (OpenCV optical) at b_t_c with its z axis towards target."""
    z = np.asarray(target, float) - b_t_c
    z /= np.linalg.norm(z)
    x = np.cross(np.asarray(up_hint, float), z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def simulate_views(sc, robot, n_views, pixel_noise=0.0, seed=0, motion="general",
                   max_tries=None, margin_px=10.0):
    """Generate ``n_views`` accepted views of the scenario's tag with the TRUE mount.

    Camera positions on a cap around the tag's normal (tilts 10-35 deg, distance 0.8-1.25x
    the one at q0), the optical axis at the tag with a few cm of offset, rolled +-40 deg;
    joint positions by inverse kinematics from q0 or the nearest reference. The corners are
    the offline simulator's pinhole projection of ``tag.corners_world`` plus Gaussian noise
    of ``pixel_noise`` px. ``motion="one-axis"`` rotates only about the optical axis of q0's
    view (a degenerate set, for checking the diagnosis). Views the selector rejects (the
    tag partly outside the image, or too close to another view) are not counted.

    Returns the list of views (with ``q``).
    """
    from .robot_model import CameraMount
    rng = np.random.default_rng(seed)
    mount = CameraMount(sc.true_e_R_c, sc.true_e_t_c)
    K, (W, H) = sc.K, sc.image_size
    centre = sc.corners_world.mean(axis=0)
    starts = [sc.q0] + list(sc.references.values())
    b_R_c0, b_t_c0 = mount.camera_in_world(*robot.ee_pose(sc.q0))
    normal = np.cross(sc.corners_world[1] - sc.corners_world[0],
                      sc.corners_world[2] - sc.corners_world[0])
    normal /= np.linalg.norm(normal)
    if normal @ (b_t_c0 - centre) < 0.0:
        normal = -normal                                  # towards the camera's side
    dist0 = float(np.linalg.norm(b_t_c0 - centre))
    tangent = np.linalg.svd(normal[None, :])[2][1:]       # two in-plane axes
    up0 = -b_R_c0[:, 1]                                   # the camera's "up" at q0
    views, tries = [], 0
    max_tries = max_tries or 60 * n_views
    while len(views) < n_views and tries < max_tries:
        tries += 1
        if motion == "one-axis":
            roll = rng.uniform(-0.7, 0.7)
            b_R_c = b_R_c0 @ Rotation.from_rotvec([0.0, 0.0, roll]).as_matrix()
            b_t_c = b_t_c0 + b_R_c0 @ np.r_[rng.uniform(-0.03, 0.03, 2), 0.0]
        else:
            tilt, azim = np.radians(rng.uniform(10.0, 35.0)), rng.uniform(0.0, 2 * np.pi)
            direction = np.cos(tilt) * normal + np.sin(tilt) * (
                np.cos(azim) * tangent[0] + np.sin(azim) * tangent[1])
            b_t_c = centre + rng.uniform(0.8, 1.25) * dist0 * direction
            aim = centre + rng.uniform(-0.3, 0.3, 2) @ tangent * sc.tag_side_m
            b_R_c = look_at(b_t_c, aim, up0) @ Rotation.from_rotvec(
                [0.0, 0.0, rng.uniform(-0.7, 0.7)]).as_matrix()
        b_R_e = b_R_c @ mount.e_R_c.T
        b_t_e = b_t_c - b_R_e @ mount.e_t_c
        start = min(starts, key=lambda q: np.linalg.norm(robot.ee_pose(q)[1] - b_t_e))
        q = _reach(robot, b_R_e, b_t_e, start)
        if q is None:
            continue
        b_R_e, b_t_e = robot.ee_pose(q)
        c_R_b, c_t_b = mount.world_in_camera(b_R_e, b_t_e)
        c_x = sc.corners_world @ c_R_b.T + c_t_b
        if np.any(c_x[:, 2] <= 0.05):
            continue
        uv = project(K, c_x) + rng.normal(0.0, pixel_noise, (len(c_x), 2))
        if np.any(uv < margin_px) or np.any(uv[:, 0] > W - 1 - margin_px) \
                or np.any(uv[:, 1] > H - 1 - margin_px):
            continue
        view = View(b_R_e, b_t_e, uv, q, float(len(views)))
        if select_views(views + [view])[1]:
            continue                                      # adds nothing
        views.append(view)
    return views
