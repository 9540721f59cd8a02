"""Eye-in-hand calibration from the servoing target: the camera mount ``flange_T_camera``.

The paper takes the extrinsics c_R_e, c_t_e as "available from offline calibration"
(Section II); this module computes them from views of the target the servo uses: one
AprilTag, or a board of several (the scenario's ``tag.board``, :mod:`clhbvs_ros.core.board`).

A view is the flange pose ``b_T_e`` (forward kinematics of a joint state) and the target's
points seen in the image: a tag's four corners (Q1..Q4, the AprilTag library's order lb, rb,
rt, lt), or a board's corners of the tags seen, each with its point id (``4 i + c``, corner c
of the board's i-th tag, as feature_node publishes them). The target's frame {T} is the
tag's (centre, z = 0 on the tag) or the board's (``tag.board.origin`` / ``R``). The unknowns
are the mount ``X = e_T_c`` and the target's pose ``Y = b_T_t`` in the base, with
``b_T_e(i) X c_T_t(i) = Y`` for every view i (AX = XB after eliminating Y).

* closed forms: OpenCV's five ``calibrateHandEye`` methods on per-view target poses (IPPE
  on 4 points; with more, IPPE then ``SOLVEPNP_ITERATIVE`` on all of them);
* ``refined``: joint least squares (scipy.optimize.least_squares) of X and Y on every seen
  point's reprojection error, started from the closed form with the smallest residual.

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
#: a view needs at least this many target points (a pose from coplanar points)
MIN_POINTS = 4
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
    """One view: the flange pose ``b_T_e`` in {B} [m] and the target points seen there.

    ``pixels`` (M, 2) [px]: with ``ids`` None, all of the target's points in order (a tag:
    Q1..Q4); with ``ids`` (M,), the point ids of the rows (a board: ``4 i + c``). None: the
    target was not found.
    """

    b_R_e: np.ndarray
    b_t_e: np.ndarray
    pixels: np.ndarray = None            # (M, 2) [px]
    q: np.ndarray = None                 # joint positions [rad], when known
    stamp: float = 0.0                   # [s]
    ids: np.ndarray = None               # (M,) point ids of the rows of pixels (None: 0..M-1)

    def point_ids(self):
        """(M,) point ids of the rows of ``pixels`` (0..M-1 without ``ids``)."""
        if self.ids is None:
            return np.arange(len(self.pixels))
        return np.asarray(self.ids, dtype=int).ravel()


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


def target_model(side, board=None):
    """(N, 3) target points in the target's frame {T} [m], row = point id.

    One tag of side ``side`` [m]: its corners Q1..Q4 (:func:`tag_model`). A board
    (:class:`~clhbvs_ros.core.board.Board`): its N = 4 x tags points in the board frame
    (x, y in the board plane, z = 0), ids ``4 i + c``.
    """
    if board is None:
        return tag_model(side)
    return np.column_stack([board.points_board(), np.zeros(board.n_points)])


def rotation_angle_deg(R):
    """Angle of a rotation matrix [deg]."""
    return float(np.degrees(np.linalg.norm(rotation_error(R))))


def tag_pose(K, pixels, side):
    """(c_R_t, c_t_t) of the tag from its corners (IPPE, the better of its two solutions)."""
    return target_pose(K, pixels, tag_model(side))


def target_pose(K, pixels, t_points):
    """(c_R_t, c_t_t [m]) of the target from M >= 4 pixels (M, 2) of its points (M, 3) in {T}.

    IPPE (``cv2.solvePnPGeneric``, the better of its two planar solutions); with more than
    4 points, refined by ``SOLVEPNP_ITERATIVE`` (Levenberg-Marquardt on all points).
    """
    obj = np.asarray(t_points, dtype=np.float64).reshape(-1, 3)
    img = np.asarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
    K = np.asarray(K, float)
    n, rvecs, tvecs, errs = cv2.solvePnPGeneric(obj, img, K, None, flags=cv2.SOLVEPNP_IPPE)
    best = int(np.argmin(np.asarray(errs).ravel())) if n > 1 else 0
    rvec, tvec = rvecs[best], tvecs[best]
    if len(obj) > 4:
        ok, r, t = cv2.solvePnP(obj, img, K, None, rvec.copy(), tvec.copy(),
                                useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE)
        if ok:
            rvec, tvec = r, t
    R, _ = cv2.Rodrigues(rvec)
    return R, np.asarray(tvec).ravel()


def _motion_axes(views):
    """Axis-angle vectors of the flange rotations of every view relative to the first."""
    R0 = views[0].b_R_e
    return np.array([rotation_error(R0.T @ v.b_R_e) for v in views[1:]])


def _points_problem(view, n_points):
    """Why a view's points cannot give a pose ("" if they can); ``n_points``: the target's N."""
    what = "tag" if n_points == 4 else "board"
    if view.pixels is None:
        return f"{what} not found"
    pix = np.asarray(view.pixels, dtype=float)
    if pix.ndim != 2 or pix.shape[1] != 2 or not np.all(np.isfinite(pix)):
        return f"{what} not found (pixels of shape {pix.shape}, not (M, 2) finite)"
    ids = view.point_ids()
    if view.ids is None and len(pix) != n_points:
        return f"{what} not found ({len(pix)} points without ids, the target has {n_points})"
    if len(ids) != len(pix) or (len(ids) and (ids.min() < 0 or ids.max() >= n_points)) \
            or len(set(ids.tolist())) != len(ids):
        return f"{what} not found (point ids {ids.tolist()} not distinct ids 0..{n_points - 1})"
    if len(pix) < MIN_POINTS:
        return f"{what} not found ({len(pix)} points, a view needs >= {MIN_POINTS})"
    return ""


def select_views(views, n_points=4):
    """Split views into accepted ones and (index, reason) of the rejected.

    ``n_points``: the target's number of points N (4: one tag). Rejected: the target not
    found (fewer than MIN_POINTS valid points), or within ``MIN_ROTATION_DEG`` and
    ``MIN_TRANSLATION_M`` of an accepted view (it adds no motion).
    """
    accepted, rejected = [], []
    for i, v in enumerate(views):
        problem = _points_problem(v, n_points)
        if problem:
            rejected.append((i, problem))
            continue
        close = [a for a in accepted
                 if rotation_angle_deg(a.b_R_e.T @ v.b_R_e) < MIN_ROTATION_DEG
                 and np.linalg.norm(a.b_t_e - v.b_t_e) < MIN_TRANSLATION_M]
        if close:
            rejected.append((i, "too close to an accepted view (adds no motion)"))
            continue
        accepted.append(v)
    return accepted, rejected


def check_views(views, n_total=None, what="tag"):
    """Raise CalibrationError naming what is missing unless ``views`` can be calibrated.

    ``what``: the target's name in the messages ("tag", "board").
    """
    n_total = len(views) if n_total is None else n_total
    if not views:
        raise CalibrationError(f"the {what} was not found in any of the {n_total} views: "
                               f"point the camera at the {what}")
    if len(views) < MIN_VIEWS:
        raise CalibrationError(f"{len(views)} usable views (of {n_total}), at least "
                               f"{MIN_VIEWS} are needed: add views with the {what} in sight")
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


@dataclass
class _Observations:
    """Every seen point of the views, stacked view by view.

    ``view`` (J,) view index, ``point`` (J,) point id, ``pixels`` (J, 2) [px];
    ``e_T_b`` (n, 4, 4) the inverse flange poses of the views.
    """

    view: np.ndarray
    point: np.ndarray
    pixels: np.ndarray
    e_T_b: np.ndarray

    @classmethod
    def of(cls, views):
        """Stack the observations of ``views`` (each with >= 4 valid points)."""
        ids = [v.point_ids() for v in views]
        return cls(np.concatenate([np.full(len(i), k) for k, i in enumerate(ids)]),
                   np.concatenate(ids),
                   np.concatenate([np.asarray(v.pixels, dtype=float) for v in views]),
                   np.array([_inv(_T(v.b_R_e, v.b_t_e)) for v in views]))


def _project_target(K, obs, t_points, X, Y):
    """(J, 2) pixels [px] of the observed points for the mount X = e_T_c and pose Y = b_T_t.

    ``t_points`` (N, 3): the target's points in {T} [m].
    """
    c_T_b = _inv(X)[None] @ obs.e_T_b                       # (n, 4, 4)
    b_x = t_points[obs.point] @ Y[:3, :3].T + Y[:3, 3]      # (J, 3)
    c_T_b_j = c_T_b[obs.view]
    c_x = np.einsum("jab,jb->ja", c_T_b_j[:, :3, :3], b_x) + c_T_b_j[:, :3, 3]
    return project(K, c_x)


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


def _view_pose(K, view, t_points):
    """(c_R_t, c_t_t) of the target in one view from all its seen points."""
    return target_pose(K, view.pixels, t_points[view.point_ids()])


def fit_target(K, views, t_points, X):
    """Target pose Y = b_T_t minimising the reprojection error for a fixed mount X = e_T_c.

    ``t_points`` (N, 3): the target's points in {T} [m] (:func:`target_model`).
    """
    obs = _Observations.of(views)
    Y0 = _mean_pose([_T(v.b_R_e, v.b_t_e) @ X @ _T(*_view_pose(K, v, t_points))
                     for v in views])

    def res(d):
        return (_project_target(K, obs, t_points, X, _perturb(Y0, d)) - obs.pixels).ravel()
    sol = least_squares(res, np.zeros(6), method="lm", x_scale=_SCALE)
    return _perturb(Y0, sol.x)


def refine(K, views, t_points, X0, Y0):
    """Joint least squares of X = e_T_c and Y = b_T_t on every seen point's error [px].

    ``t_points`` (N, 3): the target's points in {T} [m]; returns (X, Y).
    """
    obs = _Observations.of(views)

    def res(d):
        return (_project_target(K, obs, t_points, _perturb(X0, d[:6]), _perturb(Y0, d[6:]))
                - obs.pixels).ravel()
    sol = least_squares(res, np.zeros(12), method="lm", x_scale=np.tile(_SCALE, 2))
    return _perturb(X0, sol.x[:6]), _perturb(Y0, sol.x[6:])


def _result(K, views, t_points, X, Y):
    obs = _Observations.of(views)
    err2 = np.sum((_project_target(K, obs, t_points, X, Y) - obs.pixels) ** 2, axis=1)  # (J,)
    per_view = np.sqrt(np.bincount(obs.view, err2, len(views))
                       / np.bincount(obs.view, minlength=len(views)))
    return MethodResult(X[:3, :3], X[:3, 3], Y[:3, :3], Y[:3, 3], per_view,
                        float(np.sqrt(np.mean(err2))))


def calibrate(K, side, views, board=None):
    """Calibrate the mount from ``views`` (View list); return a :class:`Calibration`.

    ``side``: the tag's side [m]; ``board``: the scenario's
    :class:`~clhbvs_ros.core.board.Board` (None: one tag), whose views carry point ids.
    Every seen point enters the per-view poses and the refinement. Raises
    CalibrationError when the views miss something (target, count, rotation axes).
    """
    K = np.asarray(K, dtype=float)
    t_points = target_model(side, board)
    accepted, rejected = select_views(views, len(t_points))
    check_views(accepted, len(views), "tag" if board is None else "board")
    tags = [_view_pose(K, v, t_points) for v in accepted]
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
        methods[name] = _result(K, accepted, t_points, X, fit_target(K, accepted, t_points, X))
    if not methods:
        raise CalibrationError("no OpenCV hand-eye method gave a finite solution: the "
                               "views' motions are degenerate")
    best = min(methods, key=lambda n: methods[n].rms_px)
    b = methods[best]
    X, Y = refine(K, accepted, t_points, _T(b.e_R_c, b.e_t_c), _T(b.b_R_t, b.b_t_t))
    methods["refined"] = _result(K, accepted, t_points, X, Y)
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
    """Generate ``n_views`` accepted views of the scenario's target with the TRUE mount.

    Camera positions on a cap around the target's normal (tilts 10-35 deg, distance
    0.8-1.25x the one at q0), the optical axis at the target's centre with a few cm of
    offset, rolled +-40 deg; joint positions by inverse kinematics from q0 or the nearest
    reference. The points are the offline simulator's pinhole projection of
    ``tag.corners_world`` plus Gaussian noise of ``pixel_noise`` px. One tag: its 4 corners
    at least ``margin_px`` inside the image, else no view. A board (``sc.board``): the tags
    whose 4 corners are ``margin_px`` inside (as feature_node keeps whole tags), with their
    point ids; at least one tag. ``motion="one-axis"`` rotates only about the optical axis
    of q0's view (a degenerate set, for checking the diagnosis). Views the selector rejects
    (too close to another view) are not counted.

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
        inside = (np.all(uv >= margin_px, axis=1) & (uv[:, 0] <= W - 1 - margin_px)
                  & (uv[:, 1] <= H - 1 - margin_px))
        if sc.board is None:
            if not inside.all():
                continue
            view = View(b_R_e, b_t_e, uv, q, float(len(views)))
        else:
            seen = np.repeat(inside.reshape(-1, 4).all(axis=1), 4)   # whole tags only
            if not seen.any():
                continue
            view = View(b_R_e, b_t_e, uv[seen], q, float(len(views)),
                        ids=np.flatnonzero(seen))
        if select_views(views + [view], 4 if sc.board is None else len(c_x))[1]:
            continue                                      # adds nothing
        views.append(view)
    return views


def tag_views(views, tag_index):
    """Restrict the views to the corners of the board's ``tag_index``-th tag.

    The ids ``4 tag_index + c``; views without all four are dropped: the same views as one
    tag would give them (calibrate with the same board).
    """
    want = np.arange(4 * tag_index, 4 * tag_index + 4)
    out = []
    for v in views:
        keep = np.isin(v.point_ids(), want)
        if keep.sum() == 4:
            out.append(View(v.b_R_e, v.b_t_e, np.asarray(v.pixels)[keep], v.q, v.stamp,
                            ids=v.point_ids()[keep]))
    return out


def still_points(frames):
    """Return the target's points of a still interval: the median over its frames.

    ``frames``: per frame the points as feature_node publishes them, None or an empty array
    when nothing was found: (4, 2) [u, v] of one tag (Q1..Q4), or (M, 3) [u, v, point id] of
    a board. One tag: the median of the frames with 4 corners, if at least half of the
    frames have them. A board: per point id, the median over the frames that see it, the
    ids seen in at least half of the frames. Returns ``(pixels, ids)``: ((4, 2), None) or
    ((M, 2), (M,)) ids ascending; (None, None) when nothing qualifies (fewer than
    MIN_POINTS board points).
    """
    found = [np.asarray(p, dtype=float) for p in frames if p is not None and len(p)]
    if not found or found[0].shape[1] == 2:
        tag = [p for p in found if len(p) == 4]
        if tag and len(tag) * 2 >= len(frames):
            return np.median(tag, axis=0), None
        return None, None
    by_id = {}
    for p in found:
        for u, v, i in p:
            by_id.setdefault(int(round(i)), []).append((u, v))
    ids = sorted(i for i, uv in by_id.items() if len(uv) * 2 >= len(frames))
    if len(ids) < MIN_POINTS:
        return None, None
    return np.array([np.median(by_id[i], axis=0) for i in ids]), np.array(ids)
