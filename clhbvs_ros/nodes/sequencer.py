r"""The arming sequence of a run on the robot (run_robot.sh) and of demo_sim.sh --first-run.

::

    python -m clhbvs_ros.nodes.sequencer [--namespace NS] [--wait S] [--events FILE]
        [--stop-at-sim-time S] [--kill-controller-at S --controller-pid PID]

1. waits until servoing could start: controller_node is up and DISARMED (publishing zero
   torque), a measurement (homography/points) has come, the controller manager's and the
   controller's services answer;
2. activates effort_controller (the controller is publishing zeros: no torque step);
3. arms controller_node (its ramp starts from the applied zero, its schedule and T_e then),
   retrying for up to 10 s while it refuses because its own first measurement, joint state
   or CameraInfo has not come yet (the sequence's subscriber may be served first);
4. on SIGINT/SIGTERM (Ctrl-C): disarms (the torque ramps to zero at dtau_max), waits for
   DISARMED, deactivates effort_controller (the robot holds position) and exits 0.

It stops early, deactivating effort_controller, when controller_node reports STOPPED
(exit 1), and exits 3 when guard_node tripped (it already deactivated). Every transition
is one log line and one message on clhbvs/run_state (std_msgs/String, transient local,
recorded in the bag); ``--events`` also appends it to a JSON-lines file with the wall and
the robot (sim) time. ``--stop-at-sim-time`` (simulation) is a Ctrl-C at that sim time;
``--kill-controller-at`` (simulation, fault injection) SIGKILLs controller_node's process
group at that sim time.
"""

import argparse
import json
import os
import signal
import sys
import time

from clhbvs_ros.core.arming import refusal_passes

SERVICE_WAIT_S = 10.0
ARM_RETRY_S = 0.1


class SequenceError(RuntimeError):
    """The sequence cannot go on (one line)."""


class Sequencer:
    """The ROS side of the sequence (a plain node, spun by the calls below)."""

    def __init__(self, args):
        import rclpy
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from std_msgs.msg import String
        from std_srvs.srv import Trigger
        from geometry_msgs.msg import PolygonStamped
        from clhbvs_ros.nodes.effort_switch import EffortSwitch
        self.rclpy = rclpy
        self.args = args
        self.node = rclpy.create_node("run_sequence", namespace=args.namespace or "",
                                      start_parameter_services=False)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.pub = self.node.create_publisher(String, "clhbvs/run_state", latched)
        self.controller_state = None
        self.guard_state = None
        self.measurements = 0
        self.sim_t = None
        self.node.create_subscription(String, "controller_node/state",
                                      lambda m: setattr(self, "controller_state", m.data),
                                      latched)
        self.node.create_subscription(String, "guard/state",
                                      lambda m: setattr(self, "guard_state", m.data), latched)
        self.node.create_subscription(PolygonStamped, "homography/points",
                                      lambda m: setattr(self, "measurements",
                                                        self.measurements + 1), 10)
        if args.stop_at_sim_time is not None or args.kill_controller_at is not None:
            from rosgraph_msgs.msg import Clock
            from clhbvs_ros.lib.cdr import parse_stamp
            self.node.create_subscription(
                Clock, "/clock", lambda raw: setattr(
                    self, "sim_t", (lambda s: s[0] + 1e-9 * s[1])(parse_stamp(raw))),
                10, raw=True)
        self.arm = self.node.create_client(Trigger, "controller_node/arm")
        self.disarm = self.node.create_client(Trigger, "controller_node/disarm")
        self.switch = EffortSwitch(self.node)
        self.trigger_type = Trigger

    # -- helpers ---------------------------------------------------------------------
    def spin(self, until, timeout_s):
        """Spin until ``until()`` is true or timeout_s [s wall]; return its value."""
        end = time.monotonic() + timeout_s
        while not until():
            if time.monotonic() > end:
                return until()
            self.rclpy.spin_once(self.node, timeout_sec=0.01)
        return True

    def transition(self, event, text, error=False):
        """One line, one run_state message, one events-file record."""
        from std_msgs.msg import String
        robot = f"t = {self.sim_t:.3f} s sim, " if self.sim_t is not None else ""
        line = f"run_sequence: {robot}{event}: {text}"
        print(line, file=sys.stderr if error else sys.stdout, flush=True)
        self.pub.publish(String(data=f"{event}: {text}"))
        if self.args.events:
            with open(self.args.events, "a", encoding="utf-8") as f:
                f.write(json.dumps({"event": event, "text": text, "wall": time.time(),
                                    "sim_t": self.sim_t}) + "\n")

    def call(self, client, what):
        """Call a Trigger service; return its message or raise SequenceError."""
        ok, message = self.request(client, what)
        if not ok:
            raise SequenceError(f"{what}: {client.srv_name} refused: {message}")
        return message

    def request(self, client, what):
        """Call a Trigger service; return (success, message) or raise SequenceError."""
        if not client.wait_for_service(timeout_sec=SERVICE_WAIT_S):
            raise SequenceError(f"{what}: no service {client.srv_name}")
        future = client.call_async(self.trigger_type.Request())
        if not self.spin(future.done, SERVICE_WAIT_S):
            raise SequenceError(f"{what}: {client.srv_name} did not answer within "
                                f"{SERVICE_WAIT_S:g} s")
        res = future.result()
        return res.success, res.message

    def arm_when_ready(self, budget_s, stop):
        """Arm controller_node; return its message or raise SequenceError.

        Retried every ARM_RETRY_S while controller_node refuses for a reason that passes on
        its own (core.arming.refusal_passes: the sequence's subscriber can see a measurement
        before controller_node's does), for at most budget_s [s wall]; the error names the
        last refusal.
        """
        end = time.monotonic() + budget_s
        while True:
            ok, message = self.request(self.arm, "arm")
            if ok:
                return message
            if not refusal_passes(message) or time.monotonic() > end or stop():
                raise SequenceError(f"arm: {self.arm.srv_name} refused: {message}")
            self.spin(stop, ARM_RETRY_S)

    def switch_effort(self, verb):
        """Activate or deactivate effort_controller; return how, or raise SequenceError."""
        if not self.spin(lambda: self.switch.ready() is not None, SERVICE_WAIT_S):
            raise SequenceError(f"{verb} effort_controller: no {self.switch.services()}")
        future, via = self.switch.call_async(verb)
        if not self.spin(future.done, SERVICE_WAIT_S):
            raise SequenceError(f"{verb} effort_controller: no answer within "
                                f"{SERVICE_WAIT_S:g} s ({via})")
        ok, message = self.switch.outcome(future)
        if not ok:
            raise SequenceError(f"{verb} effort_controller via {via} failed: {message}")
        return f"via {via} ({message or 'ok'})"

    def state_is(self, *states):
        """Return True when controller_node's last state is one of ``states``."""
        return (self.controller_state or "").split(":")[0].strip() in states

    def tripped(self):
        """Return True once guard_node reported a trip."""
        return (self.guard_state or "").startswith("tripped")


def run(args, stop):
    """Run the sequence; ``stop()`` is true once SIGINT/SIGTERM came. Return the exit code."""
    s = Sequencer(args)
    s.transition("waiting", "for controller_node DISARMED, a measurement and the "
                 "controller manager")
    ready = s.spin(lambda: stop() or (s.state_is("disarmed") and s.measurements > 0 and
                                      s.switch.ready() is not None), args.wait)
    if stop():
        s.transition("stopped", "before arming: nothing was commanded")
        return 0
    if not ready:
        missing = [what for what, ok in (
            (f"controller_node DISARMED (state: {s.controller_state})",
             s.state_is("disarmed")),
            ("a measurement on homography/points", s.measurements > 0),
            (s.switch.services(), s.switch.ready() is not None)) if not ok]
        s.transition("error", f"not ready after {args.wait:g} s: no {'; no '.join(missing)}",
                     error=True)
        return 1
    s.transition("ready", f"controller DISARMED publishing zero torque, "
                 f"{s.measurements} measurement(s)")
    try:
        s.transition("activated", "effort_controller " + s.switch_effort("activate"))
        s.transition("arming", s.arm_when_ready(SERVICE_WAIT_S, stop) or "armed")
        if not s.spin(lambda: s.state_is("armed") or stop(), SERVICE_WAIT_S):
            raise SequenceError(f"controller_node did not report ARMED (state: "
                                f"{s.controller_state})")
        s.transition("armed", "servoing; Ctrl-C disarms, deactivates and stops")
        killed = False
        code = 0
        while not stop():
            s.rclpy.spin_once(s.node, timeout_sec=0.01)
            if args.stop_at_sim_time is not None and s.sim_t is not None and \
                    s.sim_t >= args.stop_at_sim_time:
                s.transition("stop", f"sim time {args.stop_at_sim_time:g} s reached (the "
                             f"Ctrl-C of the simulated run)")
                break
            if args.kill_controller_at is not None and not killed and s.sim_t is not None \
                    and s.sim_t >= args.kill_controller_at:
                os.killpg(args.controller_pid, signal.SIGKILL)
                killed = True
                s.transition("fault", f"SIGKILL to controller_node (process group "
                             f"{args.controller_pid})")
            if s.tripped():
                s.transition("guard", f"{s.guard_state}; the robot holds position",
                             error=True)
                return 3
            if s.state_is("stopped"):
                s.transition("controller stopped", f"{s.controller_state}; deactivating "
                             f"effort_controller", error=True)
                code = 1
                break
        else:
            s.transition("stop", "Ctrl-C")
        if not s.state_is("stopped"):
            s.transition("disarming", s.call(s.disarm, "disarm") or "disarming")
            if not s.spin(lambda: s.state_is("disarmed", "stopped") or s.tripped(),
                          SERVICE_WAIT_S):
                s.transition("error", f"controller_node did not report DISARMED (state: "
                             f"{s.controller_state}); deactivating anyway", error=True)
                code = 1
            else:
                s.transition("disarmed", "the command is zero")
        s.transition("deactivated", "effort_controller " + s.switch_effort("deactivate"))
        return code
    except SequenceError as exc:
        s.transition("error", str(exc), error=True)
        try:
            s.transition("deactivated", "effort_controller " + s.switch_effort("deactivate"))
        except SequenceError as exc2:
            s.transition("error", f"{exc2}: press the user stop", error=True)
        return 1


def main(argv=None):
    """Entry point (run_robot.sh, demo_sim.sh --first-run)."""
    ap = argparse.ArgumentParser(prog="run_sequence", description=__doc__.split("\n\n")[1])
    ap.add_argument("--namespace", default="", help="the nodes' namespace (franka.launch.py's "
                    "namespace:=NS)")
    ap.add_argument("--wait", type=float, default=60.0, help="how long to wait until servoing "
                    "could start [s] (default 60)")
    ap.add_argument("--events", default="", help="append each transition to this JSON-lines "
                    "file")
    ap.add_argument("--stop-at-sim-time", type=float, default=None, metavar="S",
                    help="simulation: stop (as Ctrl-C) at this sim time [s]")
    ap.add_argument("--kill-controller-at", type=float, default=None, metavar="S",
                    help="simulation: SIGKILL controller_node's process group at this sim "
                    "time [s]")
    ap.add_argument("--controller-pid", type=int, default=None,
                    help="controller_node's process group (with --kill-controller-at)")
    args = ap.parse_args(argv)
    if args.kill_controller_at is not None and args.controller_pid is None:
        ap.error("--kill-controller-at needs --controller-pid")
    import rclpy
    import rclpy.signals
    flag = {"stop": False}

    def _stop(signum, frame):
        flag["stop"] = True             # a second Ctrl-C changes nothing: the stop goes on
    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    try:
        code = run(args, lambda: flag["stop"])
    finally:
        rclpy.try_shutdown()
    sys.exit(code)


if __name__ == "__main__":
    main()
