"""The bridge's profiles: the topic names, frames and joint prefix of each contract.

``basic`` is the package's own contract; ``franka_ros2`` is what franka_ros2 and
realsense2_camera do on Jazzy. A topic parameter left empty takes its profile's value.
"""

from clhbvs_ros.lib.paths import config_path

COMMAND_TOPIC = "/effort_controller/commands"
COMMAND_TYPE = "std_msgs/msg/Float64MultiArray"
#: Topic names and joint prefix of each profile (a parameter left empty takes these).
#: franka_ros2's are relative, so that a namespace (-r __ns:=/NS) moves them like
#: franka.launch.py's namespace:=NS does.
PROFILES = {
    "basic": {"scenario": "paper.yaml", "base_frame": "panda_link0",
              "joint_prefix": "panda_", "joint_states_topic": "/joint_states",
              "republish_topic": "", "commands_topic": COMMAND_TOPIC,
              "image_topic": "/camera/color/image_raw",
              "camera_info_topic": "/camera/color/camera_info"},
    "franka_ros2": {"scenario": "fr3.yaml", "base_frame": "fr3_link0",
                    "joint_prefix": "fr3_", "joint_states_topic": "franka/joint_states",
                    "republish_topic": "joint_states",
                    "commands_topic": "effort_controller/commands",
                    "image_topic": "camera/camera/color/image_raw",
                    "camera_info_topic": "camera/camera/color/camera_info"},
}


def fill_from_profile(p):
    """Give every empty parameter of the profile table its profile's value (in place).

    The scenario's value is a file name in the package's config/scenarios/.
    """
    for key, value in PROFILES[p["profile"]].items():
        if not p[key]:
            p[key] = config_path("scenarios", value) if key == "scenario" else value
