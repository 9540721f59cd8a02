"""The simulation's truth on /ground_truth/*: camera pose, tag corners and the scenario.

Published with every rendered frame, stamped with the frame's sim time: the camera pose
b_T_c in the base frame {B} [m, quaternion w x y z], the tag corners c_x in the camera's
optical frame [m], and (latched, repeated every second of sim time) the scenario's JSON.
"""

import json
import os

import mujoco
import numpy as np

from geometry_msgs.msg import Point32, PolygonStamped, PoseStamped
from std_msgs.msg import String


def scenario_info(scenario, path, camera_rate_hz, initial_pose, base_frame):
    """JSON of /ground_truth/scenario: the scenario's name, file, tag and truth."""
    sc = scenario
    return json.dumps({
        "name": sc.name, "file": os.path.abspath(path), "tag_family": sc.tag_family,
        "tag_id": sc.tag_id, "tag_side_m": sc.tag_side_m,
        "feature_index": sc.feature_index, "x_true": sc.x_true.tolist(),
        "corners_world": sc.corners_world.tolist(), "camera_rate_hz": camera_rate_hz,
        "sequence": sc.sequence, "switch_period_s": sc.switch_period_s,
        "initial_pose": initial_pose, "base_frame": base_frame})


class GroundTruth:
    """The ground-truth publishers and the state copy they are computed on.

    ``info``: the JSON of :func:`scenario_info`. What the run's truth is (scenario name,
    translation feature, b_x of every corner), for bag_plot's Table II; latched, and
    repeated every second of sim time so that a recorder with a volatile subscription has
    it too. :meth:`publish` runs in the render thread only.
    """

    def __init__(self, phys, scenario, info, pub_pose, pub_corners, pub_scenario,
                 base_frame, camera_frame):
        self.phys = phys
        self.scenario = scenario
        self.pub_pose = pub_pose
        self.pub_corners = pub_corners
        self.pub_scenario = pub_scenario
        self.base_frame = base_frame
        self.camera_frame = camera_frame
        self._scenario_msg = String(data=info)
        self._scenario_sent_t = None
        self._gt_data = mujoco.MjData(phys.model)   # ground truth, render thread only

    def publish(self, qpos, stamp):
        """Publish the truth of the configuration ``qpos`` at ``stamp`` (sim time)."""
        t = stamp.sec + 1e-9 * stamp.nanosec
        if self._scenario_sent_t is None or not 0.0 <= t - self._scenario_sent_t < 1.0:
            self.pub_scenario.publish(self._scenario_msg)
            self._scenario_sent_t = t
        d = self._gt_data
        d.qpos[:] = qpos
        b_R_c, b_t_c = self.phys.camera_pose(d)
        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, b_R_c.ravel())
        pose = PoseStamped()
        pose.header.stamp = stamp
        pose.header.frame_id = self.base_frame
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = b_t_c.tolist()
        (pose.pose.orientation.w, pose.pose.orientation.x, pose.pose.orientation.y,
         pose.pose.orientation.z) = q.tolist()
        self.pub_pose.publish(pose)
        poly = PolygonStamped()
        poly.header.stamp = stamp
        poly.header.frame_id = self.camera_frame
        c_x = (self.scenario.corners_world - b_t_c) @ b_R_c
        poly.polygon.points = [Point32(x=float(x), y=float(y), z=float(z)) for x, y, z in c_x]
        self.pub_corners.publish(poly)
