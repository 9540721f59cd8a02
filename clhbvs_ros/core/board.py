"""Targets of many coplanar points: AprilTag boards, occlusion schedules, robust homography.

ROS-free. A board is several tags of one family and side on one plane (the scenario's
``tag.board``, docs/scenarios.md). Its N = 4 x tags points are numbered tag by tag in the
board's order, each tag's corners in the AprilTag library's order (lb, rb, rt, lt: left
bottom, right bottom, right top, left top of the upright pattern): point ``4 i + c`` is
corner c of the i-th tag. That number is the point's id everywhere (feature_node's
``z``, the reference files' pixel order, ``/homography/used_points``).

The homography (eq. 4) is estimated from every point seen (:func:`estimate_board`):
hypotheses from all points, from each whole tag and from seeded random 4-point samples
are scored by their inliers (reprojection within ``inlier_px``), the best one's inliers
give the final estimate (normalised DLT, then the known-normal refinement of
:func:`~clhbvs_ros.core.homography.refine_with_normal`), so that one wrong or misplaced
detection is left out. Every point's pixel, and Q's when it is not seen, then follows from
G and its reference pixel (``p ~ G p_r``, coplanar points) and its depth ratio from H
(``alpha_i = 1 / (H x_ri)_3``, eq. 2).
"""

from dataclasses import dataclass
import math

import numpy as np

from . import homography as hg

#: AprilTag corner names in the library's order (index c of point 4 i + c).
CORNERS = ("lb", "rb", "rt", "lt")
#: The word for "the tag that holds Q" in an occlusion (``--occlude Q_TAG:8:2``).
Q_TAG = "Q_TAG"


class BoardError(ValueError):
    """An invalid board or occlusion definition; the message names the field and value."""


class TooFewPoints(hg.HomographyError):
    """Fewer than 4 usable points in a frame (no homography)."""


@dataclass
class Board:
    """Tags on one plane.

    Attributes
    ----------
    tag_ids : (T,) tag ids in the board's order.
    side_m : side of each tag's black square [m].
    centres : (T, 2) tag centres in the board plane [m] (board x right, y up of the
        tags' upright pattern).
    b_R_board : (3, 3) board axes in {B}: columns x, y and the normal (towards the camera).
    b_t_board : (3,) board origin in {B} [m].

    """

    tag_ids: tuple
    side_m: float
    centres: np.ndarray
    b_R_board: np.ndarray
    b_t_board: np.ndarray

    @property
    def n_points(self):
        """N = 4 x the number of tags."""
        return 4 * len(self.tag_ids)

    def points_board(self):
        """(N, 2) points in the board plane [m], ids 0..N-1."""
        h = 0.5 * self.side_m
        offs = np.array([[-h, -h], [h, -h], [h, h], [-h, h]])     # lb, rb, rt, lt
        return (self.centres[:, None, :] + offs[None]).reshape(-1, 2)

    def points_world(self):
        """(N, 3) points in {B} [m]."""
        pb = self.points_board()
        return self.b_t_board + pb @ self.b_R_board[:, :2].T

    def point_id(self, tag_id, corner):
        """Id of corner ``corner`` (0..3) of the tag ``tag_id``."""
        return 4 * self.tag_ids.index(int(tag_id)) + int(corner)

    def tag_of(self, point_id):
        """Tag id of point ``point_id``."""
        return self.tag_ids[int(point_id) // 4]


def _num(raw, field, n=None):
    try:
        v = np.asarray(raw, dtype=float)
    except (TypeError, ValueError):
        raise BoardError(f"field '{field}' must be numbers, got {raw!r}") from None
    if (n is not None and v.shape != (n,)) or not np.all(np.isfinite(v)):
        want = f"{n} finite numbers" if n else "finite numbers"
        raise BoardError(f"field '{field}' must be {want}, got {raw!r}")
    return v


def parse_board(raw, side_m, family_cells=None):
    """Return the :class:`Board` of a scenario's ``tag.board`` mapping.

    ``raw``: ``{origin: [x, y, z], R: 3x3 (columns x, y, normal in {B}), tags: [{id: i,
    centre: [x, y]}, ...]}``. Tags must not overlap (centres at least one side plus the
    white margin apart is the caller's choice; here: black squares apart).
    """
    f = "tag.board"
    if not isinstance(raw, dict):
        raise BoardError(f"field '{f}' must be a mapping (origin, R, tags), got {raw!r}")
    for key in ("origin", "R", "tags"):
        if key not in raw:
            raise BoardError(f"missing field '{f}.{key}'")
    origin = _num(raw["origin"], f + ".origin", 3)
    R = _num(raw["R"], f + ".R")
    if R.shape != (3, 3):
        raise BoardError(f"field '{f}.R' must be a 3x3 matrix, got {raw['R']!r}")
    err = float(np.abs(R @ R.T - np.eye(3)).max())
    if err > 1e-4 or np.linalg.det(R) <= 0:
        raise BoardError(f"field '{f}.R' is not a rotation matrix (|R R^T - I| = {err:.3g}): "
                         f"{R.tolist()}")
    U, _, Vt = np.linalg.svd(R)
    R = U @ Vt
    tags = raw["tags"]
    if not isinstance(tags, list) or not tags:
        raise BoardError(f"field '{f}.tags' must be a list of {{id, centre}}, got {tags!r}")
    ids, centres = [], []
    for k, t in enumerate(tags):
        if not isinstance(t, dict) or "id" not in t or "centre" not in t:
            raise BoardError(f"field '{f}.tags[{k}]' must be {{id: N, centre: [x, y]}}, got "
                             f"{t!r}")
        try:
            tid = int(t["id"])
        except (TypeError, ValueError):
            raise BoardError(f"field '{f}.tags[{k}].id' must be an integer, got "
                             f"{t['id']!r}") from None
        if tid < 0 or tid in ids:
            raise BoardError(f"field '{f}.tags[{k}].id' = {tid}: must be >= 0 and unique")
        ids.append(tid)
        centres.append(_num(t["centre"], f"{f}.tags[{k}].centre", 2))
    centres = np.array(centres)
    for i in range(len(ids)):
        for j in range(i):
            if np.abs(centres[i] - centres[j]).max() < side_m:
                raise BoardError(f"field '{f}.tags': tags {ids[j]} and {ids[i]} overlap "
                                 f"(centres {centres[j].tolist()}, {centres[i].tolist()}, "
                                 f"side {side_m} m)")
    return Board(tuple(ids), float(side_m), centres, R, origin)


def parse_translation_feature(raw, board):
    """Index of Q: an integer point id, or ``{tag: ID, corner: 0..3 or lb/rb/rt/lt}``."""
    f = "tag.translation_feature"
    if isinstance(raw, dict):
        if "tag" not in raw or "corner" not in raw:
            raise BoardError(f"field '{f}' must be {{tag: ID, corner: C}}, got {raw!r}")
        corner = raw["corner"]
        if corner in CORNERS:
            corner = CORNERS.index(corner)
        try:
            tag, corner = int(raw["tag"]), int(corner)
        except (TypeError, ValueError):
            raise BoardError(f"field '{f}' must be {{tag: ID, corner: 0..3}}, got "
                             f"{raw!r}") from None
        if tag not in board.tag_ids or not 0 <= corner < 4:
            raise BoardError(f"field '{f}' = {raw!r}: tag not on the board "
                             f"({list(board.tag_ids)}) or corner not 0..3")
        return board.point_id(tag, corner)
    try:
        k = int(raw)
    except (TypeError, ValueError):
        raise BoardError(f"field '{f}' must be a point id or {{tag, corner}}, got "
                         f"{raw!r}") from None
    if not 0 <= k < board.n_points:
        raise BoardError(f"field '{f}' = {k} is not a point id (0..{board.n_points - 1})")
    return k


# -- occlusions ----------------------------------------------------------------------------
@dataclass
class Occlusion:
    """Tag ``tag_id`` hidden from ``start_s`` for ``duration_s`` (sim time) [s]."""

    tag_id: int
    start_s: float
    duration_s: float

    def hides(self, t):
        """Whether the tag is hidden at time t."""
        return self.start_s <= t < self.start_s + self.duration_s


def parse_occlusion(text, tag_ids, q_tag):
    """``ID:T0:DURATION`` (ID a tag id or ``Q_TAG``) -> :class:`Occlusion`."""
    parts = str(text).split(":")
    if len(parts) != 3:
        raise BoardError(f"occlusion {text!r} must be ID:T0:DURATION (e.g. Q_TAG:8:2)")
    tag = q_tag if parts[0].strip() == Q_TAG else None
    try:
        tag = int(parts[0]) if tag is None else tag
        t0, dur = float(parts[1]), float(parts[2])
    except ValueError:
        raise BoardError(f"occlusion {text!r} must be ID:T0:DURATION with ID a tag id or "
                         f"{Q_TAG} and T0, DURATION in seconds") from None
    if tag not in tag_ids:
        raise BoardError(f"occlusion {text!r}: tag {tag} is not in the scene (tags "
                         f"{list(tag_ids)})")
    if not (math.isfinite(t0) and t0 >= 0 and math.isfinite(dur) and dur > 0):
        raise BoardError(f"occlusion {text!r}: T0 must be >= 0 and DURATION > 0 [s]")
    return Occlusion(int(tag), t0, dur)


def parse_occlusions(raw, tag_ids, q_tag):
    """Parse a scenario's ``occlusions`` list (``[{tag, start_s, duration_s}]``, strings)."""
    if raw is None:
        return []
    if not isinstance(raw, list):
        raise BoardError(f"field 'occlusions' must be a list, got {raw!r}")
    out = []
    for k, item in enumerate(raw):
        if isinstance(item, dict):
            try:
                item = f"{item['tag']}:{item['start_s']}:{item['duration_s']}"
            except KeyError:
                raise BoardError(f"field 'occlusions[{k}]' must be {{tag, start_s, "
                                 f"duration_s}}, got {item!r}") from None
        try:
            out.append(parse_occlusion(item, tag_ids, q_tag))
        except BoardError as exc:
            raise BoardError(f"field 'occlusions[{k}]': {exc}") from None
    return out


def hidden_tags(occlusions, t):
    """Set of tag ids hidden at time t [s]."""
    return {o.tag_id for o in occlusions if o.hides(t)}


# -- robust homography of a board ----------------------------------------------------------
@dataclass
class BoardMeasurement:
    """One frame against a board reference.

    Attributes
    ----------
    points : (N, 3) [u, v, alpha] of every point of the reference: the pixel through G
        (``p ~ G p_r``) and the depth ratio through H, seen or not.
    used : (M,) ids of the points the estimate used (the inliers), ascending.
    outliers : ids of points seen but left out.
    unseen : ids of points not seen.
    result : the :class:`~clhbvs_ros.core.homography.HomographyResult` of the inliers.

    """

    points: np.ndarray
    used: np.ndarray
    outliers: np.ndarray
    unseen: np.ndarray
    result: hg.HomographyResult


def _transfer(G, p_r):
    q = np.hstack([p_r, np.ones((len(p_r), 1))]) @ G.T
    return q[:, :2] / q[:, 2:3]


def _hypotheses(ids, n_random, seed):
    """Index sets (into the seen points) to fit hypotheses to."""
    m = len(ids)
    yield np.arange(m)
    by_tag = {}
    for k, i in enumerate(ids):
        by_tag.setdefault(int(i) // 4, []).append(k)
    for ks in by_tag.values():
        if len(ks) == 4 and len({int(ids[k]) for k in ks}) == 4:
            yield np.array(ks)
    if m > 4:
        rng = np.random.default_rng(seed)
        for _ in range(n_random):
            yield rng.choice(m, 4, replace=False)


def estimate_board(p, ids, p_r, K, n_known=None, n_prior=None, R_prior=None,
                   inlier_px=3.0, n_random=24, seed=0):
    """Robust (R_tilde, t_d, n_r, alpha) of the seen points ``p`` (M, 2) with ``ids`` (M,).

    ``p_r`` (N, 2): the reference pixels of all N points (ids index them). Raises
    TooFewPoints with fewer than 4 points or inliers, HomographyError otherwise.
    """
    p = np.asarray(p, dtype=float).reshape(-1, 2)
    ids = np.asarray(ids).ravel()
    p_r = np.asarray(p_r, dtype=float)
    n = len(p_r)
    if len(ids) != len(p):
        raise hg.HomographyError(f"{len(p)} points with {len(ids)} ids")
    if len(ids) and (np.any(ids != np.round(ids)) or ids.min() < 0 or ids.max() >= n):
        raise hg.HomographyError(f"point ids {ids.tolist()} are not ids of the {n} reference "
                                 f"points")
    ids = ids.astype(int)
    if len(set(ids.tolist())) < 4:
        raise TooFewPoints(f"{len(set(ids.tolist()))} point(s) seen (ids "
                           f"{sorted(set(ids.tolist()))}): a homography needs >= 4")
    pr_seen = p_r[ids]
    best = None
    for ks in _hypotheses(ids, n_random, seed):
        try:
            G = hg.estimate_projective_homography(p[ks], pr_seen[ks])
        except hg.HomographyError:
            continue
        err = np.linalg.norm(_transfer(G, pr_seen) - p, axis=1)
        inl = err < inlier_px
        score = (int(inl.sum()), -float(np.minimum(err, inlier_px) @ np.minimum(err, inlier_px)))
        if best is None or score > best[0]:
            best = (score, inl)
    if best is None:
        raise hg.HomographyError("no 4 of the seen points determine a homography")
    inl = best[1]
    for _ in range(2):                   # refit on the inliers, take the inliers again
        if len(set(ids[inl].tolist())) < 4:
            break
        G = hg.estimate_projective_homography(p[inl], pr_seen[inl])
        inl = np.linalg.norm(_transfer(G, pr_seen) - p, axis=1) < inlier_px
    used_ids = ids[inl]
    if len(set(used_ids.tolist())) < 4 or len(set(used_ids.tolist())) < len(used_ids):
        raise TooFewPoints(f"{len(set(used_ids.tolist()))} consistent point(s) of "
                           f"{len(ids)} seen (ids {sorted(set(ids.tolist()))}): a homography "
                           f"needs >= 4")
    res = hg.compute(p[inl], pr_seen[inl], K, n_prior=n_prior, R_prior=R_prior,
                     n_known=n_known)
    uv = _transfer(res.G, p_r)
    x_r = np.hstack([p_r, np.ones((n, 1))]) @ np.linalg.inv(K).T
    alpha = 1.0 / (x_r @ res.H[2])
    seen = set(ids.tolist())
    order = np.argsort(used_ids)
    used = used_ids[order]
    outliers = np.array(sorted(seen - set(used.tolist())), dtype=int)
    unseen = np.array(sorted(set(range(n)) - seen), dtype=int)
    return BoardMeasurement(np.column_stack([uv, alpha]), used, outliers, unseen, res)


class BoardTracker(hg.HomographyTracker):
    """:class:`~clhbvs_ros.core.homography.HomographyTracker` on any seen subset of points.

    ``update(p, ids, R_prior)`` returns a :class:`BoardMeasurement`; the normal of the first
    frame is kept as the prior of the next ones, as the tracker of one tag does.
    """

    def __init__(self, K, p_r, n_r=None, max_reprojection_px=np.inf,
                 refine_with_known_normal=True, prior_min_translation=0.0, inlier_px=3.0):
        super().__init__(K, p_r, n_r, max_reprojection_px, refine_with_known_normal,
                         prior_min_translation)
        self.inlier_px = float(inlier_px)

    def update(self, p, ids, R_prior=None):
        """Robust estimate of the seen points ``p`` (M, 2) with ids; a BoardMeasurement."""
        meas = estimate_board(p, ids, self.p_r, self.K, n_known=self.n_known,
                              n_prior=self.n_r, R_prior=R_prior, inlier_px=self.inlier_px)
        res = meas.result
        if res.reprojection_rms_px > self.max_reprojection_px:
            raise hg.HomographyError(f"reprojection error {res.reprojection_rms_px:.3g} px "
                                     f"exceeds {self.max_reprojection_px:.3g} px")
        if self.n_r is None and np.all(np.isfinite(res.n_r)) and (
                R_prior is None or np.linalg.norm(res.t_d) >= self.prior_min_translation):
            self.n_r = res.n_r
        return meas
