"""Physical bounds of a joint state: what the arm can report (ROS-free).

A joint state beyond them comes from a faulty driver, a bad message or a simulator gone
wrong, never from the arm: the controller holds on it like on a NaN (damping on the last
good velocity) and nothing of it reaches the learning memory (eq. 30 uses dq, the samples
(9) use q). The bounds are the model's position limits widened by ``position_margin_rad``
and Franka's datasheet velocity limits times ``velocity_factor``.
"""

import os

import numpy as np

#: Maximum joint velocities [rad/s], Franka datasheets (Panda; FR3).
DQ_MAX = {"panda": (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61),
          "fr3": (2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26)}
POSITION_MARGIN_RAD = 0.1
VELOCITY_FACTOR = 2.0


class JointBounds:
    """``check(q, dq)``: None inside the bounds, else the reason naming joint and value."""

    def __init__(self, q_min, q_max, dq_max, position_margin_rad=POSITION_MARGIN_RAD,
                 velocity_factor=VELOCITY_FACTOR):
        self.q_lo = np.asarray(q_min, dtype=float) - position_margin_rad
        self.q_hi = np.asarray(q_max, dtype=float) + position_margin_rad
        self.dq_max = np.asarray(dq_max, dtype=float) * velocity_factor
        self.dq_datasheet = np.asarray(dq_max, dtype=float)
        self.factor = velocity_factor
        self.margin = position_margin_rad

    @classmethod
    def of_model(cls, robot):
        """Return the bounds of a :class:`~clhbvs_ros.core.robot_model.RobotModel`.

        By its file name: fr3 or panda; another model gets the larger of the two per joint.
        """
        stem = os.path.basename(robot.path).lower()
        if stem.startswith("fr3"):
            dq = DQ_MAX["fr3"]
        elif stem.startswith("panda"):
            dq = DQ_MAX["panda"]
        else:
            dq = np.maximum(DQ_MAX["panda"], DQ_MAX["fr3"])
        return cls(robot.q_min, robot.q_max, dq)

    def check(self, q, dq):
        """None, or ``impossible joint state: joint 3 velocity 1000 rad/s ...``."""
        qs, dqs = q.tolist(), dq.tolist()           # scalar compares: no arrays per tick
        lo, hi, vmax = self.q_lo, self.q_hi, self.dq_max
        for i, (x, v) in enumerate(zip(qs, dqs)):
            if not abs(v) <= vmax[i]:
                return (f"impossible joint state: joint {i + 1} velocity {v:.6g} rad/s beyond "
                        f"{self.factor:g} x its limit {self.dq_datasheet[i]:g} rad/s")
            if not lo[i] <= x <= hi[i]:
                return (f"impossible joint state: joint {i + 1} position {x:.6g} rad outside "
                        f"its limits [{lo[i] + self.margin:.4f}, {hi[i] - self.margin:.4f}] "
                        f"rad by more than {self.margin:g} rad")
        return None


__all__ = ["DQ_MAX", "JointBounds"]
