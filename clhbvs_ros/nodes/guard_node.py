"""guard_node: a watchdog outside the controller's process that makes the robot hold position.

It watches controller_node's torque commands (the heartbeat: one per joint state, 1 kHz) and,
when they stop for longer than ``timeout_ms`` (the controller was SIGKILLed, crashed, ran out
of memory, hangs) or a command breaks the robot's limits (|tau_i| > tau_max_i, a step above
dtau_max per command period, a wrong length, NaN), deactivates effort_controller through the
controller manager (controller_manager_msgs/srv/SwitchController on a ROS install, else the
stand-in std_srvs/Trigger of sim_bridge's franka_ros2 profile): franka_hardware then stops
torque control and the robot holds position. Without it a dead controller's last torque
stays applied (forward_command_controller has no timeout).

Silence is timed on ``time_source``:

* ``wall`` (real robot; default): the monotonic clock. The robot's 1 kHz clock is the wall
  clock, and a wall timer also trips when the joint-state stream itself stops.
* ``robot`` (lockstep simulation): the stamps of the joint states. There the robot's time
  stands still while the bridge waits for the controller, so a loaded machine (a slow
  frame, a scheduling pause) is no silence; commands missing for timeout_ms of joint
  states (and of the wall clock: the two streams reach the guard in no fixed order) are.

It latches: one trip, one deactivation, one log line; restart it to watch again. What it
cannot cover: a power cut or freeze of this PC (the guard dies with the controller), a
network cut between this PC and the robot's, a guard killed together with the controller:
the user stop (and franka_hardware's own reflexes) remain the last line.
"""

import time

import numpy as np
from std_msgs.msg import Float64MultiArray, String
from sensor_msgs.msg import JointState

from clhbvs_ros.lib.cdr import CdrError, parse_float64_multiarray, parse_stamp
from clhbvs_ros.nodes.params import ConfigError, declare
from clhbvs_ros.nodes.qos import reliable
from clhbvs_ros.nodes.run import run
from clhbvs_ros.nodes.effort_switch import EffortSwitch

PARAMETERS = {
    "commands_topic": ("effort_controller/commands", "the controller's torque commands "
                       "(std_msgs/Float64MultiArray)"),
    "joint_states_topic": ("franka/joint_states", "the robot's 1 kHz joint states (their "
                           "stamps are the robot time of time_source robot)"),
    "timeout_ms": (50.0, "commands missing this long: deactivate [ms]"),
    "time_source": ("wall", "wall (real robot: the monotonic clock) or robot (lockstep "
                    "simulation: joint-state stamps)"),
    "tau_max": ([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0], "torque limits [N m]: a command "
                "above one deactivates"),
    "dtau_max": (1000.0, "torque rate limit [N m/s]: a step above dtau_max * "
                 "command_period_s between two commands deactivates"),
    "command_period_s": (0.001, "the commands' period [s] (1 kHz)"),
    "controller_manager": ("controller_manager", "the controller manager's name (relative: "
                           "a namespace moves it)"),
    "controller": ("effort_controller", "the controller to deactivate"),
    "state_topic": ("guard/state", "std_msgs/String, transient local: watching, tripped: "
                    "<why>"),
}

TOLERANCE_NM = 1e-6


def _make_node():
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy

    class Guard(Node):
        def __init__(self):
            super().__init__("guard_node")
            p = declare(self, PARAMETERS)
            self.p = p
            if p["time_source"] not in ("wall", "robot"):
                raise ConfigError(f"parameter time_source = {p['time_source']!r}: expected "
                                  f"wall or robot")
            if not 0.0 < p["timeout_ms"] < 1e6:
                raise ConfigError(f"parameter timeout_ms = {p['timeout_ms']!r}: must be > 0")
            self.tau_max = np.asarray(p["tau_max"], dtype=float)
            if self.tau_max.size != 7 or not np.all(self.tau_max > 0):
                raise ConfigError(f"parameter tau_max = {list(p['tau_max'])}: expected 7 "
                                  f"values > 0")
            if not p["dtau_max"] > 0 or not p["command_period_s"] > 0:
                raise ConfigError("parameters dtau_max and command_period_s must be > 0")
            self.max_step = p["dtau_max"] * p["command_period_s"] + TOLERANCE_NM
            self.timeout_s = p["timeout_ms"] * 1e-3
            self.robot_time = p["time_source"] == "robot"
            self.switch = EffortSwitch(self, p["controller_manager"], p["controller"])
            latched = reliable(1)
            latched.durability = DurabilityPolicy.TRANSIENT_LOCAL
            self.pub_state = self.create_publisher(String, p["state_topic"], latched)
            self.last_cmd = None              # the previous command (step check)
            self.cmd_wall = None              # monotonic time of the last command
            self.cmd_robot = None             # robot time of the last command
            self.robot_now = None             # stamp of the latest joint state [s]
            self.tripped = None               # why (latched)
            self.pending = None               # (future, via, t0 wall, text)
            self.create_subscription(Float64MultiArray, p["commands_topic"], self._on_command,
                                     reliable(10), raw=True)
            self.create_subscription(JointState, p["joint_states_topic"], self._on_state,
                                     reliable(10), raw=True)
            self.create_timer(0.005, self._tick)
            self._publish("watching")
            self.get_logger().info(
                f"guard: watching {self.resolve_topic_name(p['commands_topic'])} "
                f"(timeout {p['timeout_ms']:g} ms of {p['time_source']} time, tau_max "
                f"{self.tau_max.tolist()} N m, step <= {self.max_step:.3f} N m per command); "
                f"on a trip: deactivate {p['controller']} via "
                f"{self.switch.services('deactivate')}")

        def _publish(self, text):
            self.pub_state.publish(String(data=text))

        # -- the heartbeat and the limits ----------------------------------------------
        def _on_command(self, raw):
            if self.tripped:
                return
            self.cmd_wall = time.monotonic()
            self.cmd_robot = self.robot_now
            try:
                tau = parse_float64_multiarray(raw)
            except CdrError as exc:
                self._trip(f"unreadable command ({exc})")
                return
            why = command_violation(tau, self.last_cmd, self.tau_max, self.max_step)
            if why:
                self._trip(why)
                return
            self.last_cmd = np.array(tau, dtype=float)

        def _on_state(self, raw):
            try:
                sec, nanosec = parse_stamp(raw)
            except CdrError:
                return
            self.robot_now = sec + 1e-9 * nanosec
            if self.robot_time and not self.tripped and self.cmd_robot is not None:
                silence = self.robot_now - self.cmd_robot
                # and on the wall clock: a command taken after a later joint state (two
                # subscriptions, no order between them) is no silence
                if silence > self.timeout_s and \
                        time.monotonic() - self.cmd_wall > self.timeout_s:
                    self._trip(f"no command for {silence * 1e3:.0f} ms of robot time (t = "
                               f"{self.robot_now:.3f} s): the controller stopped")

        def _tick(self):
            if self.pending is not None:
                self._check_pending()
            if self.tripped or self.robot_time or self.cmd_wall is None:
                return
            silence = time.monotonic() - self.cmd_wall
            if silence > self.timeout_s:
                self._trip(f"no command for {silence * 1e3:.0f} ms: the controller stopped")

        # -- the trip --------------------------------------------------------------------
        def _trip(self, why):
            self.tripped = why
            self._publish(f"tripped: {why}")
            self._request(why, time.monotonic())

        def _request(self, why, t0):
            future, via = self.switch.call_async("deactivate")
            if future is None:
                if self.pending is None:
                    self.get_logger().error(
                        f"guard: {why}; cannot deactivate {self.p['controller']}: no "
                        f"{self.switch.services('deactivate')} (retrying every 5 ms)")
                self.pending = (None, None, t0, why)
                return
            future.add_done_callback(lambda f: self._check_pending())
            self.pending = (future, via, t0, why)

        def _check_pending(self):
            future, via, t0, why = self.pending
            if future is None:
                self._request(why, t0)           # no service at the trip: try again
                return
            if not future.done():
                return
            self.pending = None
            ok, message = EffortSwitch.outcome(future)
            ms = (time.monotonic() - t0) * 1e3
            if ok:
                self.get_logger().error(
                    f"guard: {why}; {self.p['controller']} deactivated via {via} in "
                    f"{ms:.0f} ms ({message or 'ok'}): the robot holds position; the guard "
                    f"stays tripped until restarted")
                self._publish(f"tripped: {why}; {self.p['controller']} deactivated")
            else:
                self.get_logger().error(
                    f"guard: {why}; deactivating {self.p['controller']} via {via} FAILED "
                    f"({message}): press the user stop")
                self._publish(f"tripped: {why}; deactivation failed")

    return Guard()


def command_violation(tau, previous, tau_max, max_step):
    """Why the command ``tau`` breaks the limits (one line), or None.

    ``previous``: the command before it (None: no step check); ``max_step``: the largest
    change of one joint's torque between two commands [N m].
    """
    tau = np.asarray(tau, dtype=float)
    if tau.size != len(tau_max):
        return f"command has {tau.size} values, expected {len(tau_max)}"
    if not np.all(np.isfinite(tau)):
        return f"command {tau.tolist()} is not finite"
    over = np.abs(tau) > np.asarray(tau_max) + TOLERANCE_NM
    if over.any():
        i = int(np.argmax(over))
        return (f"command tau_{i + 1} = {tau[i]:.3f} N m exceeds tau_max = "
                f"{tau_max[i]:g} N m")
    if previous is not None and previous.size == tau.size:
        step = np.abs(tau - previous)
        i = int(np.argmax(step))
        if step[i] > max_step:
            return (f"command tau_{i + 1} stepped {step[i]:.3f} N m in one command "
                    f"(limit {max_step:.3f} N m: dtau_max)")
    return None


def main(args=None):
    """Entry point: ``ros2 run clhbvs_ros guard --ros-args -p time_source:=wall``."""
    run("guard", _make_node, PARAMETERS, args)


if __name__ == "__main__":
    main()
