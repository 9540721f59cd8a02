"""The arm and its camera mount as node parameters (controller_node, homography_node).

One table, :data:`ROBOT_PARAMETERS`, and its conversion to the core's objects, refusing
in one line (ConfigError).
"""

from clhbvs_ros.core import validate
from clhbvs_ros.nodes.params import ConfigError


#: The paper scene's hand-eye rotation (camera optical frame in the flange), row-major.
PAPER_FLANGE_R_CAMERA = [0.738606, -0.674126, -0.003973, 0.673812, 0.738420, -0.026708,
                         0.020938, 0.017050, 0.999635]

#: The arm and its camera mount, as controller_node and homography_node declare them (one
#: definition; ``python -m clhbvs_ros.configure`` writes both from the scenario).
ROBOT_PARAMETERS = {
    "joint_prefix": ("panda_", "joint name prefix (fr3_ on an FR3)"),
    "robot_model": ("", "MJCF of the arm (default: the package's Panda)"),
    "ee_frame": ("panda_link8", "end-effector (flange) frame of the model"),
    "flange_T_camera.R": (PAPER_FLANGE_R_CAMERA, "hand-eye rotation, row-major 3x3 (camera "
                          "in flange)"),
    "flange_T_camera.t": ([-0.006138, -0.042151, 0.085620], "hand-eye translation [m], "
                          "each |t_i| <= 1"),
}


def hand_eye_rotation(p):
    """Parameter ``flange_T_camera.R`` as a rotation matrix (re-orthonormalised), or refuse."""
    try:
        v = validate.vector(p["flange_T_camera.R"], "flange_T_camera.R", 9,
                            -1.0 - 1e-6, 1.0 + 1e-6)
        return validate.rotation(v.reshape(3, 3), "flange_T_camera.R")
    except ValueError as exc:
        raise ConfigError(f"parameter {exc}") from None


def robot_model(p):
    """Return the core's RobotModel of parameters ``robot_model`` and ``ee_frame``, or refuse."""
    from clhbvs_ros.core.robot_model import RobotModel
    try:
        return RobotModel(p["robot_model"] or None, p["ee_frame"])
    except (FileNotFoundError, ValueError) as exc:
        raise ConfigError(f"parameter robot_model/ee_frame: {exc}") from None
