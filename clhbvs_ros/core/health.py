"""Calibration health while servoing: the Remark 4 scene must have the tag's known shape.

After IE the learned b_x_hat is exact (Theorem 1) only if the controller's camera model is:
with a wrong hand-eye (``flange_T_camera``) or K the depth z_hat of eq. (8) is off by a
scale, and so is the reconstructed tag (Remark 4 scales every corner with z_hat: 22 mm of
depth error at 0.45 m is a 5 % larger tag). Two checks, on what the controller already has:

* shape: the reconstructed tag's mean side against the known side (``scale_error``), its
  corner angles against 90 deg and its two diagonals against each other;
* the learned point: b_x_hat at the end of each reference segment must stay the same point
  across reference switches (``drift``).

No ROS here: controller_node's scene publisher reports it as a diagnostic
(/clhbvs/calibration_health) and bag_plot in the demo's table.
"""

from dataclasses import dataclass

import numpy as np

#: flag a reconstructed side this far from the known one (relative)
SCALE_TOLERANCE = 0.01
#: flag corner angles this far from 90 deg, or diagonals this different (relative)
SHAPE_TOLERANCE_DEG = 2.0
#: flag the learned point moving this far between two segments [m]
DRIFT_TOLERANCE_M = 0.002


@dataclass
class TagShape:
    """Side, angles and diagonals of a reconstructed square tag."""

    mean_side_m: float
    scale_error: float            # mean side / known side - 1
    angle_error_deg: float        # largest |corner angle - 90 deg|
    diagonal_ratio: float         # longer / shorter diagonal - 1


#: corner i -> i + 1 around the tag
_NEXT4 = np.array([1, 2, 3, 0])


def _edges(c):
    """Return the sides Q_i -> Q_i+1 of four corners (4, 3) and their mean length [m]."""
    edges = c[_NEXT4] - c
    return edges, float(np.linalg.norm(edges, axis=1).mean())


def scale_error(corners, side_m):
    """Return the reconstructed tag's mean side over the known one, minus 1 (corners [m]).

    :func:`tag_shape`'s ``scale_error`` without the angles and diagonals (the offline
    simulator's per-frame figure).
    """
    return _edges(np.asarray(corners, dtype=float))[1] / float(side_m) - 1.0


def tag_shape(corners, side_m):
    """:class:`TagShape` of four corners (Q1..Q4 in order around the tag) [m]."""
    c = np.asarray(corners, dtype=float)
    edges, mean = _edges(c)
    angles = []
    for k in range(4):
        a, b = -edges[k - 1], edges[k]
        cos = a @ b / (np.linalg.norm(a) * np.linalg.norm(b))
        angles.append(abs(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))) - 90.0))
    d1, d2 = np.linalg.norm(c[2] - c[0]), np.linalg.norm(c[3] - c[1])
    return TagShape(mean, mean / float(side_m) - 1.0, float(max(angles)),
                    float(max(d1, d2) / min(d1, d2) - 1.0))


class CalibrationHealth:
    """Running check of the learned scene: feed it every reconstruction after IE.

    ``side_m``: the tag's known side (0: unknown, only the learned point's drift is checked).
    """

    def __init__(self, side_m, scale_tolerance=SCALE_TOLERANCE,
                 shape_tolerance_deg=SHAPE_TOLERANCE_DEG, drift_tolerance_m=DRIFT_TOLERANCE_M):
        self.side_m = float(side_m)
        self.scale_tolerance = float(scale_tolerance)
        self.shape_tolerance_deg = float(shape_tolerance_deg)
        self.drift_tolerance_m = float(drift_tolerance_m)
        self.shape = None             # TagShape of the last scene
        self.segment = None           # reference of the current segment
        self.x_end = []               # b_x_hat at the end of every finished segment
        self.x_last = None
        self.drift_m = 0.0            # largest move of b_x_hat between segments' ends

    def add(self, reference, corners, x_hat):
        """One reconstruction after IE (b_x of the corners, the b_x_hat it used)."""
        if self.segment is not None and reference != self.segment and self.x_last is not None:
            self.x_end.append(self.x_last)
            if len(self.x_end) > 1:
                self.drift_m = max(self.drift_m,
                                   float(np.linalg.norm(self.x_end[-1] - self.x_end[-2])))
        self.segment = reference
        self.x_last = np.array(x_hat, dtype=float)
        if self.side_m > 0.0:
            self.shape = tag_shape(corners, self.side_m)

    def problems(self):
        """One phrase per failed check ([] when healthy or nothing seen yet)."""
        out = []
        s = self.shape
        if s is not None and abs(s.scale_error) > self.scale_tolerance:
            out.append(f"reconstructed tag side {1e3 * s.mean_side_m:.1f} mm vs known "
                       f"{1e3 * self.side_m:.1f} mm ({100 * s.scale_error:+.1f} %): the depth "
                       f"scale is off, check flange_T_camera (hand-eye) and K")
        if s is not None and (s.angle_error_deg > self.shape_tolerance_deg
                              or s.diagonal_ratio > np.radians(self.shape_tolerance_deg)):
            out.append(f"reconstructed tag not square (corner angle off by "
                       f"{s.angle_error_deg:.1f} deg, diagonals {100 * s.diagonal_ratio:.1f} "
                       f"% apart): check K and the reference's plane normal")
        if self.drift_m > self.drift_tolerance_m:
            out.append(f"the learned point moved {1e3 * self.drift_m:.2f} mm between "
                       f"reference segments: check flange_T_camera (hand-eye) and K")
        return out

    def values(self):
        """(key, value) strings for a diagnostic status."""
        s = self.shape
        out = [("known_side_mm", f"{1e3 * self.side_m:.3f}"),
               ("segments_done", str(len(self.x_end))),
               ("learned_point_drift_mm", f"{1e3 * self.drift_m:.4f}")]
        if s is not None:
            out += [("reconstructed_side_mm", f"{1e3 * s.mean_side_m:.3f}"),
                    ("scale_error_percent", f"{100 * s.scale_error:+.3f}"),
                    ("corner_angle_error_deg", f"{s.angle_error_deg:.3f}"),
                    ("diagonal_mismatch_percent", f"{100 * s.diagonal_ratio:.3f}")]
        return out
