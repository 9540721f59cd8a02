"""The rotation prior of a homography decomposition from the robot's joint states.

A homography has two physical decompositions (:func:`clhbvs_ros.core.homography.
select_solution`); a reference file's plane ``normal`` tells them apart. Without one, the
first frame against the reference is disambiguated with ``R_prior = c_R_cr``: forward
kinematics of the current joint positions and of the reference's ``joint_positions``
through the hand-eye rotation (:func:`clhbvs_ros.core.robot_model.camera_rotation`, the
controller's kinematics). That frame's normal is then kept for all later frames, so the
prior is needed once per reference (and after a reference switch).

The joint states arrive at up to 1 kHz while a prior is needed on a few frames: the
latest one is taken (``take``, e.g. from a subscription that is never spun) or stored
(``store``) as serialized bytes, and parsed only when :meth:`RotationPrior.rotation` is
asked (:mod:`clhbvs_ros.lib.cdr`, no rclpy).
"""

import numpy as np

from clhbvs_ros.core.robot_model import camera_rotation
from clhbvs_ros.lib.cdr import CdrError, JointNamesError, JointSelector, parse_joint_state


class RotationPrior:
    """c_R_cr of the latest joint state against a reference pose's joint positions.

    Parameters
    ----------
    robot : :class:`~clhbvs_ros.core.robot_model.RobotModel`.
    mount : :class:`~clhbvs_ros.core.robot_model.CameraMount` (its rotation is used).
    joint_names : the arm's joint names in the model's order (``<prefix>joint1..n``).
    topic : where the joint states come from (named in the reasons).
    take : optional callable returning the serialized joint state that arrived since the
        last call, or None (then the last one is used).

    """

    def __init__(self, robot, mount, joint_names, topic, take=None):
        self.robot = robot
        self.mount = mount
        self.joint_names = list(joint_names)
        self.topic = topic
        self.take = take
        self.raw = None            # serialized sensor_msgs/JointState, the latest
        self._joints = JointSelector(self.joint_names)

    def store(self, raw):
        """Keep the latest serialized joint state (a raw subscription's callback)."""
        self.raw = raw

    def joint_positions(self):
        """Return ``(q, None)`` of the latest joint state, or ``(None, reason)``."""
        if self.take is not None:
            raw = self.take()
            if raw is not None:
                self.raw = raw
        raw = self.raw
        if raw is None:
            return None, f"no joint state received on {self.topic}"
        try:
            _, _, blob, position, _ = parse_joint_state(raw)
            take = self._joints.update(raw, blob)
        except JointNamesError as exc:
            if not exc.missing:
                return None, f"the joint state on {self.topic}: {exc}"
            return None, (f"the joint state on {self.topic} has no {exc.missing[0]} (its "
                          f"names: {exc.names[:8]}; parameter joint_prefix?)")
        except CdrError as exc:
            return None, f"the joint state on {self.topic} cannot be parsed: {exc}"
        if position.size != self._joints.n_names:
            return None, (f"the joint state on {self.topic} has {position.size} positions "
                          f"for {self._joints.n_names} names")
        q = position[take]
        if not np.all(np.isfinite(q)):
            return None, f"the joint state on {self.topic} has non-finite positions {q.tolist()}"
        return q, None

    def rotation(self, q_r):
        """Return ``(c_R_cr, None)`` for reference joint positions ``q_r``, or ``(None, reason)``.

        ``reason`` names what is missing (no joint state yet, a missing joint, ...).
        """
        if q_r is None:
            return None, "the reference file has no joint_positions"
        q_r = np.asarray(q_r, dtype=float)
        if q_r.shape != (len(self.joint_names),) or not np.all(np.isfinite(q_r)):
            return None, (f"the reference file's joint_positions {q_r.tolist()} are not "
                          f"{len(self.joint_names)} finite numbers")
        q, reason = self.joint_positions()
        if q is None:
            return None, reason
        return camera_rotation(self.robot, self.mount, q, q_r), None
