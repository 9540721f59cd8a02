"""franka_ros2's side of the torque commands: effort_controller and controller_manager.

What franka_ros2 on Jazzy does around effort_controller/commands, played on the bridge's
physics: forward_command_controller's semantics (a wrong-length command deactivates the
controller, NaN is dropped), the controller inactive at start with the arm in
franka_hardware's position hold, stand-ins of controller_manager's activation and
deactivation services (the command buffer reset on each), a reflex (/sim/reflex: the robot
stops, the joint-state stream goes silent) and its recovery sequence.
"""

import numpy as np

from std_srvs.srv import Trigger


class FrankaContract:
    """The effort controller's, the hardware component's and the robot's state.

    ``controller_active``: forward_command_controller's state; ``hardware``: the hardware
    component's (active, unconfigured: after a reflex); ``robot_error``: the robot's error
    (a reflex, until recovered); ``events``: (t [s sim time], what) of the controller
    manager's side. The fields change under ``lock``, the bridge's lock of the physics.
    In the basic profile the controller is always active and nothing changes it: the
    services are created only by :meth:`create_services` (franka_ros2).
    """

    def __init__(self, node, phys, lock, active_at_start):
        self.node = node
        self.phys = phys
        self.lock = lock
        self.active_at_start = active_at_start
        self.controller_active = active_at_start
        self.hardware = "active"
        self.robot_error = False
        self.events = []
        self.hold_if_inactive()

    @property
    def silent(self):
        """True after a reflex, until the hardware is active again: no joint states."""
        return self.hardware != "active"

    def hold_if_inactive(self):
        """Put the arm in franka_hardware's position hold if the controller is inactive."""
        if not self.controller_active:
            self.phys.hold_position()

    def reset(self):
        """/sim/reset's part (lock held): the state at start, the error cleared."""
        self.controller_active = self.active_at_start
        self.hardware = "active"
        self.robot_error = False

    def diagnostics(self):
        """Return the /sim/diagnostics values of this state ({key: text})."""
        return {"effort_controller_active": str(self.controller_active),
                "hardware": self.hardware}

    def create_services(self):
        """Create the stand-in services on the node.

        Stand-ins for controller_manager_msgs/srv/SwitchController (not on PyPI), the
        hardware component's state and franka_msgs' error_recovery action; relative
        names: a namespace moves them like franka.launch.py's namespace:=NS.
        """
        node = self.node
        node.create_service(Trigger, "/sim/activate_controller", self._on_activate)
        node.create_service(Trigger, "controller_manager/effort_controller/activate",
                            self._on_activate)
        node.create_service(Trigger, "controller_manager/effort_controller/deactivate",
                            self._on_deactivate)
        node.create_service(Trigger, "controller_manager/hardware/activate",
                            self._on_hardware_activate)
        node.create_service(Trigger, "action_server/error_recovery", self._on_error_recovery)
        node.create_service(Trigger, "/sim/reflex", self._on_reflex)

    def screen(self, values, topic):
        """forward_command_controller semantics (ros2_controllers, Jazzy): why not applied.

        Return None (apply the command), "inactive" (ignored), "deactivated" or "nan". A
        command of the wrong length makes the controller's update return ERROR and
        controller_manager deactivates it: franka_hardware stops torque control and the
        robot holds itself (here: the hold) until /sim/activate_controller. A command with
        NaN is dropped (the last one stays applied; the caller counts and says it). Every
        command not applied still answers a lockstep step (the caller's part).
        """
        if not self.controller_active:
            return "inactive"
        if values.size != 7:
            with self.lock:
                self.controller_active = False
                self.phys.hold_position()
                self.events.append((self.phys.time, "deactivated (wrong-length command)"))
            self.node.get_logger().error(
                f"{topic}: command has {values.size} values, expected 7: the "
                f"effort controller is deactivated (as controller_manager does when "
                f"forward_command_controller returns ERROR); the arm holds position; call "
                f"controller_manager/effort_controller/activate (std_srvs/Trigger) to "
                f"activate it again")
            return "deactivated"
        if not np.all(np.isfinite(values)):
            return "nan"
        return None

    def _on_activate(self, request, response):
        """Stand-in of switch_controller(activate=[effort_controller]).

        Refused while the hardware is not active (after a reflex). Activation resets the
        command buffer (NaN): no torque until the first command.
        """
        with self.lock:
            if self.hardware != "active":
                response.success = False
                response.message = ("cannot activate effort_controller: the hardware "
                                    "component is UNCONFIGURED (after a reflex: "
                                    "action_server/error_recovery, then "
                                    "controller_manager/hardware/activate first)")
            else:
                was = self.controller_active
                if not was:
                    self.controller_active = True
                    self.phys.release_position()
                    self.events.append((self.phys.time, "activated"))
                response.success = True
                response.message = "effort_controller " + (
                    "was already active" if was else
                    "active: torque control, no torque until the first command")
            t = self.phys.time
        if response.success:        # (rclpy: one severity per call site)
            self.node.get_logger().info(f"t = {t:.3f} s: {response.message}")
        else:
            self.node.get_logger().error(f"t = {t:.3f} s: {response.message}")
        return response

    def _on_deactivate(self, request, response):
        """Stand-in of switch_controller(deactivate=[effort_controller]): the arm holds."""
        with self.lock:
            was = self.controller_active
            if was:
                self.controller_active = False
                self.phys.hold_position()
                self.events.append((self.phys.time, "deactivated"))
            t = self.phys.time
        response.success = True
        response.message = ("effort_controller inactive: torque control stopped, the robot "
                            "holds position") if was else "effort_controller was not active"
        self.node.get_logger().info(f"t = {t:.3f} s: {response.message}")
        return response

    def _on_reflex(self, request, response):
        """Play a reflex (e.g. a collision): what franka_hardware and controller_manager do."""
        with self.lock:
            if self.hardware != "active":
                response.success = False
                response.message = "the hardware component is already UNCONFIGURED"
                return response
            self.hardware = "unconfigured"
            self.robot_error = True
            self.controller_active = False
            self.phys.hold_position()            # the robot stops and holds (brakes)
            self.events.append((self.phys.time, "reflex"))
            t = self.phys.time
        response.success = True
        response.message = (
            f"reflex at t = {t:.3f} s: franka_hardware stopped the robot (it holds), "
            f"controller_manager deactivated effort_controller and the broadcasters, the "
            f"hardware component is UNCONFIGURED and the joint states are silent; recover: "
            f"1. error_recovery (sim: action_server/error_recovery), 2. the hardware "
            f"component active again (ros2 control set_hardware_component_state; sim: "
            f"controller_manager/hardware/activate), 3. activate effort_controller (sim: "
            f"controller_manager/effort_controller/activate), or relaunch franka.launch.py")
        self.node.get_logger().error(response.message)
        return response

    def _on_error_recovery(self, request, response):
        """Stand-in of franka_msgs' error_recovery action: clears the reflex."""
        with self.lock:
            was = self.robot_error
            self.robot_error = False
            if was:
                self.events.append((self.phys.time, "error recovered"))
        response.success = True
        response.message = ("error recovered; the hardware component is UNCONFIGURED: set it "
                            "active next (controller_manager/hardware/activate)" if was else
                            "no error to recover")
        self.node.get_logger().info(f"action_server/error_recovery: {response.message}")
        return response

    def _on_hardware_activate(self, request, response):
        """Stand-in of set_hardware_component_state(active): joint states again."""
        with self.lock:
            was = "error" if self.robot_error else self.hardware
            if was == "unconfigured":
                self.hardware = "active"
                self.phys.hold_position()        # the robot holds where it stopped
                self.events.append((self.phys.time, "hardware active"))
        response.success = was in ("unconfigured", "active")
        response.message = {
            "unconfigured": "hardware component active: joint states again; effort_controller "
                            "inactive (activate it: controller_manager/effort_controller/"
                            "activate)",
            "active": "hardware component was already active",
            "error": "the robot is in a reflex: action_server/error_recovery first"}[was]
        if response.success:
            self.node.get_logger().info(f"controller_manager/hardware/activate: "
                                        f"{response.message}")
        else:
            self.node.get_logger().error(f"controller_manager/hardware/activate: "
                                         f"{response.message}")
        return response
