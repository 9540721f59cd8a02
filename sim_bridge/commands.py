"""The torque commands' intake: taken by the physics loop, checked, applied to the physics.

Commands arrive as CDR bytes (clhbvs_ros.lib.cdr), no message objects on the 1 kHz path,
and are taken by the physics loop's thread (nodes.rclpy_private.SubscriptionWaiter), not by
the executor. Every command answers a lockstep step, applied or not. The command topic's
publishers are watched: a publisher of a wrong type or with best-effort reliability is
named, and two streams of commands applied interleaved make the arm hold (basic profile).
"""

import threading
import time

from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.qos import ReliabilityPolicy
from std_msgs.msg import Float64MultiArray

from clhbvs_ros.lib.cdr import CdrError, parse_float64_multiarray
from clhbvs_ros.nodes.qos import reliable
from clhbvs_ros.nodes.rclpy_private import SubscriptionWaiter

from .profiles import COMMAND_TYPE


class CommandIntake:
    """The subscription of torque commands [N m], what came and how it was answered.

    State, under ``lock`` (the bridge's lock of the physics): ``count``, the commands
    answered (applied or not: lockstep goes on); ``last_wall``, when the last one was
    applied [s, monotonic]; ``fresh``, a command applied since the last step;
    ``hold_reported``, the current hold was said (cleared by an applied command);
    ``lockstep_lost``, franka_ros2: stepping on without commands (cleared by a command
    applied or screened out by the effort controller). ``rejected``: commands refused.
    """

    def __init__(self, node, topic, phys, lock, contract, franka):
        self.node = node
        self.phys = phys
        self.lock = lock
        self.contract = contract          # franka_contract.FrankaContract
        self.franka = franka
        # no event handlers on the command subscription: the executor would wait on them,
        # and with commands waiting in the subscription (taken by the physics loop, not the
        # executor) that wait returns at once, spinning (measured: 4800 wake-ups for 200
        # messages). Wrong types and incompatible QoS are found by the graph check instead
        # (check_publishers, every 0.1 s).
        events = SubscriptionEventCallbacks(use_default_callbacks=False)
        sub = node.create_subscription(Float64MultiArray, topic, self.on_command,
                                       reliable(10), event_callbacks=events, raw=True)
        self.topic = sub.topic_name                # resolved (namespace, remapping)
        self.waiter = SubscriptionWaiter(node, sub)    # taken by the physics loop
        self.count = 0
        self.event = threading.Condition(lock)
        self.last_wall = None
        self.fresh = False
        self.hold_reported = False
        self.lockstep_lost = False
        self.rejected = 0
        self._last_error = {}
        self._wrong_types = set()
        self._unnamed_since = {}
        self._n_command_publishers = 0
        self._n_right = 0                    # publishers of the command type
        self._names = []
        self._last_seq = None
        self._interleaved_at = -1e9
        self._competing_said = True
        self.competing = False               # > 1 stream of commands: hold, ignore them

    # -- taking (the physics loop's thread) ---------------------------------------------------
    def apply_next(self, timeout_s):
        """Apply the next command, waiting up to ``timeout_s`` [s] for one; False: none."""
        got = self.waiter.take(timeout_s)
        if got is None:
            return False
        self.on_command(*got)
        return True

    def apply_until(self, until):
        """Apply every command that has come, and those that come until ``until`` [monotonic]."""
        while True:
            left = until - time.monotonic()
            if not self.apply_next(max(0.0, left)) and left <= 0.0:
                return

    def on_command(self, raw, info):
        """One command (CDR bytes, message info): applied, screened out or rejected."""
        from .physics import CommandError
        seq = info.get("publication_sequence_number") if info else None
        if seq is not None:
            if self._last_seq is not None and seq <= self._last_seq and self._n_right > 1:
                self._interleaved_at = time.monotonic()       # two streams interleave
                if not self.competing:
                    self.competing = True
                    self._competing_said = False
            self._last_seq = seq
        try:
            try:
                values = parse_float64_multiarray(raw).copy()   # writable, own memory
            except CdrError as exc:
                raise CommandError(f"unreadable command: {exc}") from None
            if self.franka and self._screened_out(values):
                return
            with self.lock:
                if self.competing and not self.franka:   # see check_publishers
                    self.phys.hold()           # (franka_ros2 applies both streams)
                else:
                    self.phys.set_command(values)
                    self.fresh = True
                self.count += 1
                self.last_wall = time.monotonic()
                self.hold_reported = False
                self.lockstep_lost = False
                self.event.notify_all()
        except CommandError as exc:
            self.rejected += 1
            self._error_throttled(f"{self.topic}: {exc}; keeping the previous command "
                                  f"({self.rejected} rejected so far)", key=str(exc))
            with self.lock:
                self.count += 1                # answered (badly): lockstep goes on
                self.event.notify_all()

    def _screened_out(self, values):
        """franka_ros2: True when the effort controller does not apply the command.

        The reasons: franka_contract.FrankaContract.screen. Every call answers a lockstep
        step.
        """
        why = self.contract.screen(values, self.topic)
        if why is None:
            return False
        if why == "nan":
            self.rejected += 1
            self._error_throttled(f"{self.topic}: command with NaN/inf dropped; the last "
                                  f"command stays applied ({self.rejected} dropped so far)",
                                  key="nan")
        with self.lock:
            self.count += 1                  # answered: lockstep goes on
            self.lockstep_lost = False
            self.event.notify_all()
        return True

    def _error_throttled(self, text, key, period=1.0):
        """Log an error at most once per period [s, wall] for each distinct reason ``key``."""
        now = time.monotonic()
        if now - self._last_error.get(key, -1e9) >= period:
            self._last_error[key] = now
            self.node.get_logger().error(text)

    # -- the publishers (a timer of the executor) ---------------------------------------------
    def check_publishers(self):
        """Name publishers of a wrong type; end the hold of competing command streams.

        Two streams of commands applied interleaved drive the arm with neither (measured:
        the wrist at 14.7 rad/s). When more than one publisher of the right type is matched
        and their messages interleave (a publication sequence number not above the last
        one: :meth:`on_command`), the arm holds (gravity compensation + damping) and every
        command is ignored - answered in lockstep, so the pacing goes on - until one
        publisher is left or 1 s passes with one stream. An idle extra publisher changes
        nothing. Both are said once, with the publishers' node names.
        """
        n = self.node.count_publishers(self.topic)
        now = time.monotonic()
        if n != self._n_command_publishers or self._unnamed_since:
            self._name_publishers(n, now)
        log = self.node.get_logger()
        if self.competing and (self._n_right <= 1 or now - self._interleaved_at > 1.0):
            with self.lock:
                self.competing = False
            log.info(f"one stream of commands on {self.topic} again "
                     f"({', '.join(self._names) or 'no publisher'}): applying its commands")
        if self.competing and not self._competing_said:
            self._competing_said = True
            log.error(
                f"{self._n_right} publishers on {self.topic} "
                f"({', '.join(sorted(self._names))}) send commands: " + (
                    "applying them interleaved, as franka_ros2's forward_command_controller "
                    "does" if self.franka else "holding the arm (gravity compensation + "
                    "damping) and ignoring every command until one is left"))

    def _name_publishers(self, n, now):
        """Count the command-type publishers, name them, say those of a wrong type or QoS."""
        unknown = "_NODE_NAME_UNKNOWN_"
        names, right, pending = [], 0, False
        for info in self.node.get_publishers_info_by_topic(self.topic):
            named = info.node_name != unknown
            gid = bytes(info.endpoint_gid)
            right += info.topic_type == COMMAND_TYPE
            if not named:
                # discovery gives the endpoint before its node's name: wait up to 3 s
                first = self._unnamed_since.setdefault(gid, now)
                if now - first < 3.0:
                    pending = True
                    continue
            else:
                self._unnamed_since.pop(gid, None)
            who = (f"{info.node_namespace.rstrip('/')}/{info.node_name}" if named else
                   "a publisher whose node has no name (not a ROS node?)")
            if info.topic_type != COMMAND_TYPE:
                key = (who, info.topic_type, gid if not named else b"")
                if key not in self._wrong_types:
                    self._wrong_types.add(key)
                    self.node.get_logger().error(
                        f"publisher {who} on {self.topic} has type {info.topic_type}, "
                        f"expected {COMMAND_TYPE}; its messages are ignored")
            elif info.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT:
                key = (who, "best_effort", gid if not named else b"")
                if key not in self._wrong_types:
                    self._wrong_types.add(key)
                    self.node.get_logger().error(
                        f"publisher {who} on {self.topic} offers best-effort reliability; "
                        f"the bridge's subscription is reliable (QoS incompatible): its "
                        f"commands are never received")
            else:
                names.append(who)
        self._n_right = right
        self._names = names
        if not pending:
            self._n_command_publishers = n      # else: look again once the names are known
