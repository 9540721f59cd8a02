"""controller_node publishes a tick's command before anything that is only an output:
the Remark 4 scene of an image learned in that tick comes after the torque."""

import numpy as np


def test_the_command_goes_out_before_the_scene_of_a_learned_image():
    import rclpy
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from ros_helpers import domain_id
    from clhbvs_ros.bench.ros import _config, _measurement_messages
    from clhbvs_ros.nodes.stamps import seconds_stamp
    from clhbvs_ros.nodes.controller_node import ControllerNode
    from clhbvs_ros.vision.reference import load_reference
    # every topic under a namespace of its own: nothing reaches a live graph
    rclpy.init(args=["--ros-args", "-r", "__ns:=/test_publish_order", "-p", "auto_arm:=true"],
               domain_id=domain_id())
    try:
        node = ControllerNode()
        events = []

        def wrap(pub, name):
            publish = pub.publish
            pub.publish = lambda msg: (events.append(name), publish(msg))[1]
        wrap(node.pub_cmd, "command")
        scene = node.rt.law.scene
        for pub in (scene.pub_corners, scene.pub_normal, scene.pub_offset):
            wrap(pub, "scene")
        ref = load_reference(_config("reference_pose_1.yaml"))
        q0 = np.array([0.349, -0.785, 0.0, -2.356, -0.349, 1.920, 1.047])
        msg = JointState()
        msg.name = [f"panda_joint{i}" for i in range(1, 8)]
        learned_ticks = 0
        for k in range(400):
            if k % 33 == 0:
                info, tf, pts = _measurement_messages(seconds_stamp((k + 1) * 1e-3), ref)
                node.on_info(info)
                node.on_transform(tf)
                node.on_points(pts)
            msg.header.stamp = seconds_stamp((k + 1) * 1e-3)
            msg.position = (q0 + 0.01 * np.sin(k * 1e-3 + np.arange(7))).tolist()
            msg.velocity = (0.01 * np.cos(k * 1e-3 + np.arange(7))).tolist()
            events.clear()
            node.on_joint_state(serialize_message(msg))
            if "scene" in events:
                learned_ticks += 1
                assert events.index("command") < events.index("scene"), events
        assert node.rt.servoing, node.rt.hold_reason
        assert learned_ticks >= 5, learned_ticks
        node.destroy_node()
    finally:
        rclpy.shutdown()
