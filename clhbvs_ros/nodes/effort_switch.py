"""Activating and deactivating effort_controller through the controller manager.

On a real robot (a ROS install with controller_manager_msgs): the controller manager's
``switch_controller`` service (controller_manager_msgs/srv/SwitchController, STRICT,
activate_asap). Where controller_manager_msgs is absent (a pip-only install, the
simulation): the stand-in std_srvs/Trigger services that sim_bridge's franka_ros2 profile
offers, ``<controller_manager>/<controller>/activate`` and ``.../deactivate``. Both
clients are made at start, so that a call is one request (the guard's reaction time).
Used by guard_node and the arming sequence (clhbvs_ros.nodes.sequencer).
"""

from std_srvs.srv import Trigger

try:                                     # on a real ROS install (ros-jazzy-controller-manager)
    from controller_manager_msgs.srv import SwitchController
except ImportError:                      # pip-only: the stand-ins
    SwitchController = None


class EffortSwitch:
    """Clients that switch ``controller`` of the controller manager ``cm`` (relative names)."""

    def __init__(self, node, cm="controller_manager", controller="effort_controller"):
        self.node = node
        self.controller = controller
        self.cm = cm.rstrip("/")
        self.switch = node.create_client(SwitchController, f"{self.cm}/switch_controller") \
            if SwitchController is not None else None
        self.standin = {verb: node.create_client(Trigger, f"{self.cm}/{controller}/{verb}")
                        for verb in ("activate", "deactivate")}

    def ready(self):
        """Which service answers: 'switch_controller', 'stand-in' or None (none yet)."""
        if self.switch is not None and self.switch.service_is_ready():
            return "switch_controller"
        if all(c.service_is_ready() for c in self.standin.values()):
            return "stand-in"
        return None

    def call_async(self, verb):
        """Request ``verb`` (activate or deactivate); return (future, via) or (None, None).

        The future's result: :meth:`outcome` gives (success, message).
        """
        via = self.ready()
        if via == "switch_controller":
            req = SwitchController.Request()
            if verb == "activate":
                req.activate_controllers = [self.controller]
            else:
                req.deactivate_controllers = [self.controller]
            req.strictness = SwitchController.Request.STRICT
            req.activate_asap = True
            return self.switch.call_async(req), via
        if via == "stand-in":
            return self.standin[verb].call_async(Trigger.Request()), via
        return None, None

    @staticmethod
    def outcome(future):
        """(success, message) of a finished call."""
        res = future.result()
        if res is None:
            return False, f"no answer ({future.exception()})"
        return bool(res.ok if hasattr(res, "ok") else res.success), getattr(res, "message", "")

    def services(self, verb=None):
        """Return the services this looks for (for messages); ``verb``: only that stand-in."""
        names = [c.srv_name for v, c in self.standin.items() if verb in (None, v)]
        if self.switch is not None:
            names.insert(0, self.switch.srv_name)
        return " or ".join(names)
