"""Homography estimation and decomposition (Section II-A of the paper, eqs. 2 and 4).

Notation (reference camera {C_r}, current camera {C}):

* ``p_r`` / ``p``: (N, 2) pixel coordinates of the N >= 4 coplanar points in the
  reference and the current image [px].
* ``G``: projective homography, ``p_i ~ G p_ri`` (eq. 4).
* ``H = K^-1 G K``: Euclidean homography scaled so that its middle singular value is 1;
  then ``H = R_tilde + t_d n_r^T`` exactly (eq. 2), where ``R_tilde = c_R_cr`` rotates
  vectors from {C_r} to {C}, ``t_d = t_tilde / d_r`` is the scaled translation (origin of
  {C_r} in {C} over the plane distance d_r) and ``n_r`` is the unit plane normal in {C_r}.
* ``alpha_i = z_ri / z_i``: depth ratio of point i (eq. 2), ``= 1 / (H x_ri)_3``.

The decomposition is the closed-form SVD method of Ma, Soatto, Kosecka and Sastry
("An Invitation to 3-D Vision", Sec. 5.3.3); it returns the same four solutions as the
analytic method of Malis and Vargas (the paper's [28]). The physical one is selected by
visibility (all points in front of both cameras) and then by agreement with a known
reference normal or rotation.

When the plane normal n_r of the reference is known (it is constant for a fixed reference,
eq. 2; a taught reference file stores it), :func:`refine_with_normal` re-estimates
(R_tilde, t_d) with n_r held fixed: 6 unknowns instead of the homography's 8, fitted to the
pixels by Gauss-Newton (measured on rendered frames: R_tilde error median 1.1e-3 -> 4.9e-4
rad, max 6.7e-3 -> 1.6e-3 rad).
"""

from dataclasses import dataclass
import itertools
import math

import numpy as np


class HomographyError(ValueError):
    """Degenerate or inconsistent homography input; the message names the reason."""


class AmbiguousDecomposition(HomographyError):
    """Two physical solutions and no prior normal or rotation to choose between them."""


@dataclass
class HomographySolution:
    """One decomposition ``H = R + t_d n^T``.

    Attributes
    ----------
    R : (3, 3) ``c_R_cr``, rotation from the reference to the current camera frame.
    t_d : (3,) translation of {C_r} in {C} divided by the plane distance d_r [1].
    n : (3,) unit plane normal in {C_r}, pointing away from the camera (n^T x_r > 0).

    """

    R: np.ndarray
    t_d: np.ndarray
    n: np.ndarray


@dataclass
class HomographyResult:
    """Everything the controller needs from one image pair.

    Attributes
    ----------
    G : (3, 3) projective homography (p ~ G p_r), scaled so that G[2, 2] = 1 when possible.
    H : (3, 3) Euclidean homography, middle singular value 1, alpha_i > 0.
    R : (3, 3) selected ``R_tilde = c_R_cr``.
    t_d : (3,) selected ``t_tilde / d_r``.
    n_r : (3,) selected unit normal in {C_r}.
    alpha : (N,) depth ratios z_ri / z_i.
    reprojection_rms_px : RMS distance between p and G p_r [px].

    """

    G: np.ndarray
    H: np.ndarray
    R: np.ndarray
    t_d: np.ndarray
    n_r: np.ndarray
    alpha: np.ndarray
    reprojection_rms_px: float


def _check_points(p, p_r):
    p = np.asarray(p, dtype=float)
    p_r = np.asarray(p_r, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2:
        raise HomographyError(f"current points must be (N, 2) pixels, got shape {p.shape}")
    if p_r.ndim != 2 or p_r.shape[1] != 2:
        raise HomographyError(f"reference points must be (N, 2) pixels, got shape {p_r.shape}")
    if p.shape[0] != p_r.shape[0]:
        raise HomographyError(
            f"{p.shape[0]} current points do not match {p_r.shape[0]} reference points")
    if p.shape[0] < 4:
        raise HomographyError(f"a homography needs at least 4 points, got {p.shape[0]}")
    for name, q in (("current", p), ("reference", p_r)):
        if not np.isfinite(q).all():
            raise HomographyError(f"{name} points contain NaN or inf: {q.tolist()}")
    return p, p_r


#: The smallest side of an image quad a tag detection can give [px]: below it the corners
#: are no tag's (a 1e-4 px quad gave alpha = 0).
MIN_SIDE_PX = 2.0


def check_rigid_image(p, p_r, min_side_px=MIN_SIDE_PX):
    """Raise HomographyError when no rigid motion of the reference can give pixels ``p``.

    A camera that moves rigidly and keeps the planar target in front of it sees the
    target's polygon with the reference image's orientation, and a convex one convex (a
    projective map with the whole polygon in front of the camera keeps both): every turn
    Q_i -> Q_i+1 -> Q_i+2 of ``p`` must have the sign of the reference's. A reversed or
    mirrored corner order, or two corners swapped, fail it; so does a quad with a side
    shorter than ``min_side_px``, and a quad of three collinear corners (named so).
    """
    p = np.asarray(p, dtype=float)
    p_r = np.asarray(p_r, dtype=float)
    n = p.shape[0]
    nxt = np.arange(1, n + 1) % n                      # i -> i + 1 around the polygon
    d = p[nxt] - p                                     # the sides Q_i -> Q_i+1
    sides = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2)
    if not sides.min() >= min_side_px:
        i = int(np.argmin(sides))
        raise HomographyError(f"quad too small for a tag's image (a side under "
                              f"{min_side_px:g} px): corners Q{i + 1}, Q{(i + 1) % n + 1} are "
                              f"{sides[i]:.3g} px apart")
    if n == 4:                  # three collinear corners: no homography (eq. 4) at all
        _check_collinear(_normalise(p.tolist())[3], "current")
    # twice the signed areas (shoelace) and the turns Q_i -> Q_i+1 -> Q_i+2
    area = float(np.sum(p[:, 0] * p[nxt, 1] - p[nxt, 0] * p[:, 1]))
    area_r = float(np.sum(p_r[:, 0] * p_r[nxt, 1] - p_r[nxt, 0] * p_r[:, 1]))
    if area * area_r <= 0:
        raise HomographyError("mirrored corner order: the quad turns the other way than the "
                              "reference's: no rigid motion of the target gives it")
    if n == 4:
        d_r = p_r[nxt] - p_r
        t = np.sign(d[:, 0] * d[nxt, 1] - d[:, 1] * d[nxt, 0])
        t_r = np.sign(d_r[:, 0] * d_r[nxt, 1] - d_r[:, 1] * d_r[nxt, 0])
        if np.all(t_r == t_r[0]) and not np.all(t == t_r[0]):
            raise HomographyError("corners not a convex quad in the reference's order (two "
                                  "corners swapped?): no rigid motion of the target gives "
                                  "it")


def _normalise(q):
    """Hartley normalisation of (N, 2) points given as a list of [x, y].

    Returns (s, cx, cy, qn): scale, centroid and the normalised points (list), with
    ``qn = s (q - c)``: centroid 0 and mean distance sqrt(2).
    """
    n = len(q)
    cx = sum(x for x, _ in q) / n
    cy = sum(y for _, y in q) / n
    d = sum(math.hypot(x - cx, y - cy) for x, y in q) / n
    if not d > 0.0:
        raise HomographyError("all points coincide")
    s = math.sqrt(2.0) / d
    return s, cx, cy, [(s * (x - cx), s * (y - cy)) for x, y in q]


def _check_collinear(pts, name, tol=1e-6):
    """Raise when three of the 4 (normalised) points, a list of (x, y), are collinear."""
    for i, j, k in _TRIPLES:
        (xi, yi), (xj, yj), (xk, yk) = pts[i], pts[j], pts[k]
        if abs((xj - xi) * (yk - yi) - (yj - yi) * (xk - xi)) < tol:
            raise HomographyError(f"{name} points {i + 1}, {j + 1}, {k + 1} are collinear")


_TRIPLES = tuple(itertools.combinations(range(4), 3))


def _cross(a, b):
    (a0, a1, a2), (b0, b1, b2) = a.tolist(), b.tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def estimate_projective_homography(p, p_r, _checked=False):
    """Projective homography G with ``p ~ G p_r`` (eq. 4) by the normalised DLT.

    Least squares in the algebraic error for N > 4 (the smallest right singular vector).

    Parameters
    ----------
    p, p_r : (N, 2) current and reference pixels [px], N >= 4.

    Returns
    -------
    G : (3, 3), scaled so that ``G[2, 2] = 1`` unless that entry is ~0.

    Raises
    ------
    HomographyError on fewer than 4 points, NaN, mismatched counts, collinear points.

    """
    if not _checked:
        p, p_r = _check_points(p, p_r)
    s, cx, cy, b = _normalise(p.tolist())
    s_r, cx_r, cy_r, a = _normalise(p_r.tolist())
    if len(a) == 4:
        _check_collinear(a, "reference")
        _check_collinear(b, "current")
    rows = []
    for (x, y), (u, v) in zip(a, b):
        rows.append((x, y, 1.0, 0.0, 0.0, 0.0, -u * x, -u * y, -u))
        rows.append((0.0, 0.0, 0.0, x, y, 1.0, -v * x, -v * y, -v))
    _, sv, Vt = np.linalg.svd(np.array(rows))
    if sv[7] < 1e-9 * sv[0]:
        raise HomographyError("points do not determine a unique homography (degenerate layout)")
    # G = T^-1 Gn T_r, with T = [[s, 0, -s cx], [0, s, -s cy], [0, 0, 1]]
    Tinv = np.array([[1.0 / s, 0.0, cx], [0.0, 1.0 / s, cy], [0.0, 0.0, 1.0]])
    T_r = np.array([[s_r, 0.0, -s_r * cx_r], [0.0, s_r, -s_r * cy_r], [0.0, 0.0, 1.0]])
    G = Tinv @ Vt[8].reshape(3, 3) @ T_r
    if abs(G[2, 2]) > 1e-12 * np.abs(G).max():
        G = G / G[2, 2]
    return G


def euclidean_homography(G, K, x_r):
    """Euclidean homography ``H = K^-1 G K`` scaled to unit middle singular value.

    The sign is chosen so that every depth ratio ``alpha_i = 1 / (H x_ri)_3`` is positive.

    Parameters
    ----------
    G : (3, 3) projective homography.
    K : (3, 3) intrinsics [px].
    x_r : (N, 3) normalised reference coordinates ``K^-1 p_ri``.

    """
    H = np.linalg.solve(K, G @ K)
    s = np.linalg.svd(H, compute_uv=False)
    H = H / s[1]
    w = x_r @ H[2]
    if (w < 0.0).all():
        H = -H
        w = -w
    if not (w > 0.0).all():
        raise HomographyError("points lie on both sides of the camera (no consistent sign)")
    return H


def decompose(H, rotation_tol=1e-12):
    """All decompositions ``H = R + t_d n^T`` of a normalised Euclidean homography.

    Returns four solutions, or one (``t_d = 0``, ``n = NaN``) when H is a pure rotation
    (its singular values are all 1 to within ``rotation_tol``).
    """
    U_, s, Vt = np.linalg.svd(H)
    s1, s3 = s[0], s[2]
    if s1 - s3 < rotation_tol:
        R = U_ @ Vt
        return [HomographySolution(R, np.zeros(3), np.full(3, np.nan))]
    V = Vt.T
    if np.linalg.det(V) < 0.0:
        V = -V
    v1, v2, v3 = V[:, 0], V[:, 1], V[:, 2]
    a = np.sqrt(max(1.0 - s3 * s3, 0.0))
    b = np.sqrt(max(s1 * s1 - 1.0, 0.0))
    c = np.sqrt(s1 * s1 - s3 * s3)
    solutions = []
    Hv2 = H @ v2
    U = np.empty((3, 3))
    W = np.empty((3, 3))
    U[:, 0] = v2
    W[:, 0] = Hv2
    for u in ((a * v1 + b * v3) / c, (a * v1 - b * v3) / c):
        n = _cross(v2, u)
        Hu = H @ u
        U[:, 1] = u
        U[:, 2] = n
        W[:, 1] = Hu
        W[:, 2] = _cross(Hv2, Hu)
        R = W @ U.T
        t = (H - R) @ n
        solutions.append(HomographySolution(R, t, n))
        solutions.append(HomographySolution(R, -t, -n))
    return solutions


def visible_solutions(solutions, x_r, x):
    """Keep the solutions for which all points are in front of both cameras.

    Reference camera: ``n^T x_ri > 0``; current camera: ``(R n)^T x_i > 0``
    (the plane is seen from the same side in both images).
    """
    kept = []
    for sol in solutions:
        n = sol.n
        if not np.isfinite(n).all():
            kept.append(sol)
        elif (x_r @ n > 0.0).all() and (x @ (sol.R @ n) > 0.0).all():
            kept.append(sol)
    return kept


def select_solution(solutions, x_r, x, n_prior=None, R_prior=None):
    """Pick the physical solution of a decomposition.

    With a known normal ``n_prior`` (in {C_r}) the solution whose normal is closest wins:
    this stays right near H = I, where noise makes the decomposed normal (and so the
    visibility test) unreliable. Otherwise the solutions with all points in front of
    both cameras (:func:`visible_solutions`) are kept and, if two remain, the one whose
    rotation is closest to ``R_prior`` (a known ``c_R_cr``, e.g. from forward kinematics
    of the current and reference joint configurations) wins.

    Raises
    ------
    HomographyError when nothing is visible; AmbiguousDecomposition (a HomographyError)
    when two candidates remain with no prior.

    """
    if len(solutions) == 1:
        return solutions[0]
    if n_prior is not None:
        return max(solutions, key=lambda s: float(s.n @ n_prior))
    visible = visible_solutions(solutions, x_r, x)
    if not visible:
        raise HomographyError("no decomposition puts all points in front of both cameras")
    if len(visible) == 1:
        return visible[0]
    if R_prior is not None:
        return min(visible, key=lambda s: float(np.linalg.norm(s.R - R_prior)))
    raise AmbiguousDecomposition("ambiguous decomposition: two physical solutions and no "
                                 "prior normal or rotation to choose between them")


def rotation_increment(w):
    """Rodrigues: ``exp([w]x)`` of a rotation vector w [rad]."""
    angle = math.sqrt(float(w @ w))
    if angle < 1e-12:
        return np.eye(3)
    k0, k1, k2 = (w / angle).tolist()
    c, s_ = math.cos(angle), math.sin(angle)
    v = 1.0 - c
    return np.array([[c + k0 * k0 * v, k0 * k1 * v - k2 * s_, k0 * k2 * v + k1 * s_],
                     [k1 * k0 * v + k2 * s_, c + k1 * k1 * v, k1 * k2 * v - k0 * s_],
                     [k2 * k0 * v - k1 * s_, k2 * k1 * v + k0 * s_, c + k2 * k2 * v]])


def refine_with_normal(p, x_r, K, n, R, t_d, iterations=10, tol=1e-14):
    """Least-squares (R_tilde, t_d) for a known plane normal n of the reference.

    The reference points lie on the plane ``n^T X = 1`` of {C_r} (unit: d_r), so
    ``X_i = x_ri / (n^T x_ri)``; their images are ``p_i ~ K (R X_i + t_d)``. Gauss-Newton on
    the reprojection error in pixels over a rotation increment (left, in {C}) and t_d,
    started from (R, t_d).

    Parameters
    ----------
    p : (N, 2) current pixels [px].
    x_r : (N, 3) reference points in normalised homogeneous coordinates (K^-1 p_r).
    K : (3, 3) intrinsics [px].
    n : (3,) unit plane normal in {C_r} (n^T x_r > 0).
    R, t_d : starting point (e.g. the decomposition's).

    Stops when the squared step is below ``tol`` (rad^2 + 1). Returns ``(R, t_d)``;
    raises HomographyError when a reference point is not in front of the plane, a point
    falls behind the current camera, or the fit diverges.
    """
    n = np.asarray(n, dtype=float)
    d = x_r @ n
    if not np.all(d > 1e-9):
        raise HomographyError("a reference point is not in front of the known plane normal")
    X = x_r / d[:, None]
    R = np.asarray(R, dtype=float).copy()
    t = np.asarray(t_d, dtype=float).copy()
    fx, s_, cx, fy, cy = K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2]
    m = X.shape[0]
    J = np.empty((2 * m, 6))
    pu, pv = p[:, 0], p[:, 1]
    for _ in range(iterations):
        W = X @ R.T                                 # R X_i
        Y = W + t
        z = Y[:, 2]
        if not np.all(z > 1e-9):
            raise HomographyError("a point falls behind the current camera")
        iz = 1.0 / z
        a, b = Y[:, 0] * iz, Y[:, 1] * iz           # normalised image coordinates
        r = np.concatenate([fx * a + s_ * b + cx - pu, fy * b + cy - pv])
        # rows d(u, v)/dY = g; d/dt = g, d/d(delta) = W x g (rotation increment on the left)
        gu0, gu1, gu2 = fx * iz, s_ * iz, -(fx * a + s_ * b) * iz
        gv1, gv2 = fy * iz, -fy * b * iz
        W0, W1, W2 = W[:, 0], W[:, 1], W[:, 2]
        J[:m, 0] = W1 * gu2 - W2 * gu1
        J[:m, 1] = W2 * gu0 - W0 * gu2
        J[:m, 2] = W0 * gu1 - W1 * gu0
        J[:m, 3], J[:m, 4], J[:m, 5] = gu0, gu1, gu2
        J[m:, 0] = W1 * gv2 - W2 * gv1
        J[m:, 1] = -W0 * gv2
        J[m:, 2] = W0 * gv1
        J[m:, 3], J[m:, 4], J[m:, 5] = 0.0, gv1, gv2
        step = np.linalg.solve(J.T @ J, -(J.T @ r))           # Gauss-Newton
        if not np.all(np.isfinite(step)):
            raise HomographyError("known-normal refinement diverged")
        R = rotation_increment(step[:3]) @ R
        t = t + step[3:]
        if step @ step < tol:
            break
    U, _, Vt = np.linalg.svd(R)                  # re-orthonormalise
    return U @ Vt, t


def compute(p, p_r, K, n_prior=None, R_prior=None, n_known=None):
    """Estimate G and H from pixels and decompose H into (R_tilde, t_d, n_r, alpha).

    Parameters
    ----------
    p, p_r : (N, 2) current and reference pixels [px].
    K : (3, 3) intrinsics [px].
    n_prior, R_prior : see :func:`select_solution`. When H is a pure rotation the
        returned ``n_r`` is ``n_prior`` (or NaN without one).
    n_known : (3,) the reference's plane normal when it is known: (R_tilde, t_d) are then
        refined with it held fixed (:func:`refine_with_normal`), and G, H, alpha and the
        reprojection error follow from ``H = R_tilde + t_d n^T``.

    Note: the normal of the first frame against a new reference should come with
    ``R_prior``; :class:`HomographyTracker` then keeps it as ``n_prior``.

    Returns
    -------
    HomographyResult.

    """
    p, p_r = _check_points(p, p_r)
    G = estimate_projective_homography(p, p_r, _checked=True)
    Kinv = _inverse_intrinsics(K)
    ones = np.ones((p.shape[0], 1))
    ph_r = np.hstack([p_r, ones])
    x_r = ph_r @ Kinv.T
    x = np.hstack([p, ones]) @ Kinv.T
    H = euclidean_homography(G, K, x_r)
    if n_known is not None and n_prior is None:
        n_prior = n_known
    sol = select_solution(decompose(H), x_r, x, n_prior, R_prior)
    n_r = sol.n if np.all(np.isfinite(sol.n)) or n_prior is None else np.asarray(n_prior)
    if n_known is not None:
        n_r = np.asarray(n_known, dtype=float)
        R, t_d = refine_with_normal(p, x_r, K, n_r, sol.R, sol.t_d)
        sol = HomographySolution(R, t_d, n_r)
        H = synthetic_homography(R, t_d, n_r)
        G = K @ H @ Kinv
        if abs(G[2, 2]) > 1e-12:
            G = G / G[2, 2]
    alpha = 1.0 / (x_r @ H[2])
    q = ph_r @ G.T
    rms = float(np.sqrt(np.mean(np.sum((q[:, :2] / q[:, 2:3] - p) ** 2, axis=1))))
    return HomographyResult(G, H, sol.R, sol.t_d, n_r, alpha, rms)


def _inverse_intrinsics(K):
    """Closed-form inverse of an upper-triangular intrinsic matrix."""
    fx, s_, cx, fy, cy = K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2]
    return np.array([[1.0 / fx, -s_ / (fx * fy), (s_ * cy - cx * fy) / (fx * fy)],
                     [0.0, 1.0 / fy, -cy / fy],
                     [0.0, 0.0, 1.0]])


def synthetic_homography(R, t_d, n):
    """Return ``R + t_d n^T`` (eq. 2), for tests and simulation."""
    return R + np.outer(t_d, n)


__all__ = ["HomographyError", "AmbiguousDecomposition", "HomographySolution", "HomographyResult",
           "estimate_projective_homography", "euclidean_homography", "decompose",
           "visible_solutions", "select_solution", "compute", "refine_with_normal",
           "synthetic_homography", "check_rigid_image"]


class HomographyTracker:
    """Homography decomposition against one reference image, with solution selection.

    The first frame after a reference is set is disambiguated with a known rotation
    ``R_prior = c_R_cr`` (e.g. forward kinematics of the current and the reference joint
    configurations) or a known normal; its normal n_r is then kept as the prior for all
    later frames (n_r is constant for a fixed reference, eq. 2).

    Parameters
    ----------
    K : (3, 3) intrinsics [px].
    p_r : (N, 2) reference pixels [px].
    n_r : (3,) known unit normal in {C_r}, if any (e.g. from the reference pose file).
    refine_with_known_normal : with a known n_r, refine (R_tilde, t_d) with it held fixed
        (:func:`refine_with_normal`). A normal learned from a first frame is only used to
        select solutions.
    max_reprojection_px : frames whose RMS reprojection error through G exceeds this are
        rejected (HomographyError).
    prior_min_translation : a frame decomposed with ``R_prior`` gives its normal to later
        frames only if ``|t_d|`` is at least this (near H = I the decomposed normal is
        noise: a later frame far from the reference would then pick the wrong solution);
        until then every frame needs ``R_prior``. Frames without R_prior always give it.

    """

    def __init__(self, K, p_r, n_r=None, max_reprojection_px=np.inf,
                 refine_with_known_normal=True, prior_min_translation=0.0):
        self.K = np.asarray(K, dtype=float)
        self.max_reprojection_px = float(max_reprojection_px)
        self.refine_with_known_normal = bool(refine_with_known_normal)
        self.prior_min_translation = float(prior_min_translation)
        self.set_reference(p_r, n_r)

    def set_reference(self, p_r, n_r=None):
        """Switch to a new reference image (pixels p_r); forget the previous normal."""
        p_r = np.asarray(p_r, dtype=float)
        if p_r.ndim != 2 or p_r.shape[1] != 2 or p_r.shape[0] < 4:
            raise HomographyError(f"reference must be >= 4 pixel pairs, got {p_r.tolist()}")
        self.p_r = p_r
        self.n_r = None if n_r is None else np.asarray(n_r, dtype=float)
        self.n_known = self.n_r if self.refine_with_known_normal else None

    def update(self, p, R_prior=None):
        """Decompose the homography of the current pixels p (N, 2); return HomographyResult.

        Pixels no rigid motion of the reference can give are refused first
        (:func:`check_rigid_image`).
        """
        p, _ = _check_points(p, self.p_r)
        check_rigid_image(p, self.p_r)
        res = compute(p, self.p_r, self.K, n_prior=self.n_r, R_prior=R_prior,
                      n_known=self.n_known)
        if res.reprojection_rms_px > self.max_reprojection_px:
            raise HomographyError(f"reprojection error {res.reprojection_rms_px:.3g} px exceeds "
                                  f"{self.max_reprojection_px:.3g} px")
        if self.n_r is None and np.all(np.isfinite(res.n_r)) and (
                R_prior is None or np.linalg.norm(res.t_d) >= self.prior_min_translation):
            self.n_r = res.n_r
        return res
