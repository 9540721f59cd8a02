"""Helpers for tests that start ROS 2 processes (private domain, clean shutdown)."""

import os
import signal
import subprocess
import time

from conftest import ROOT

LIB = os.path.join(ROOT, "install", "clhbvs_ros", "lib", "clhbvs_ros")


def domain_id():
    """The test session's private ROS_DOMAIN_ID (set by scripts/test.sh)."""
    return int(os.environ.get("ROS_DOMAIN_ID", "142"))


def our_processes(domain=None):
    """(pid, command) of the package's executables running on ROS domain ``domain``
    (default: the session's)."""
    domain = domain_id() if domain is None else domain
    lib = os.path.join(ROOT, "install", "clhbvs_ros", "lib")
    found = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                cmd = f.read().decode(errors="replace")
            with open(f"/proc/{pid}/environ", "rb") as f:
                env = f.read().split(b"\0")
        except OSError:
            continue
        if lib in cmd and f"ROS_DOMAIN_ID={domain}".encode() in env:
            found.append((int(pid), cmd.replace("\0", " ")[:120]))
    return found


def reap_leftovers(grace_s=15.0):
    """Wait up to ``grace_s`` for the package's processes on the session's domain to end,
    then SIGKILL the rest; return what was left running at the end of the grace."""
    end = time.monotonic() + grace_s
    while (left := our_processes()) and time.monotonic() < end:
        time.sleep(0.2)
    for pid, _ in left:
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
    return left


class Proc:
    """A node process with its output in a file; ``stop()`` sends SIGINT, then kills."""

    def __init__(self, exe, *ros_args, log_path, env=None):
        full_env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id()), PYTHONUNBUFFERED="1",
                        RCUTILS_LOGGING_BUFFERED_STREAM="0")
        full_env.update(env or {})
        self.log_path = str(log_path)
        self.log = open(self.log_path, "w")
        args = [os.path.join(LIB, exe)]
        if ros_args:
            args += ["--ros-args", *ros_args]
        self.p = subprocess.Popen(args, stdout=self.log, stderr=subprocess.STDOUT, env=full_env,
                                  start_new_session=True)

    def output(self):
        """Everything the process printed so far."""
        if not self.log.closed:
            self.log.flush()
        with open(self.log_path) as f:
            return f.read()

    def alive(self):
        """True while the process runs."""
        return self.p.poll() is None

    def wait_for(self, text, timeout=20.0):
        """Wait until ``text`` appears in the output; return True if it did."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if text in self.output():
                return True
            if not self.alive():
                return text in self.output()
            time.sleep(0.05)
        return False

    def stop(self, timeout=10.0):
        """SIGINT, then SIGKILL of the whole process group; returns the exit code."""
        if self.alive():
            self.p.send_signal(signal.SIGINT)
            try:
                self.p.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.p.pid, signal.SIGKILL)
                self.p.wait(timeout=5)
        self.log.close()
        return self.p.returncode


class HomographyRig:
    """Feed a homography_node ``node`` corners and CameraInfo; read its /homography/points.

    ``frame(stamp_ns, corners)`` publishes one corner message and returns the node's answer
    (PolygonStamped: the points with alpha, none for an invalid frame).
    """

    def __init__(self, ros_node, node, timeout=30.0):
        from geometry_msgs.msg import PolygonStamped
        from sensor_msgs.msg import CameraInfo
        self.ros_node, self.node, self.out = ros_node, node, []
        ros_node.create_subscription(PolygonStamped, "/homography/points", self.out.append, 10)
        self.pub = ros_node.create_publisher(PolygonStamped, "/features/corners", 10)
        self.pub_info = ros_node.create_publisher(CameraInfo, "/camera/color/camera_info", 10)
        assert ros_node.spin(lambda: self.pub.get_subscription_count() > 0
                             and self.pub_info.get_subscription_count() > 0, timeout)

    def camera_info(self, K, width=640, height=480):
        """Publish a CameraInfo with intrinsics K (3x3) of a width x height image."""
        from sensor_msgs.msg import CameraInfo
        info = CameraInfo(width=width, height=height)
        info.k = [float(v) for row in K for v in row]
        self.pub_info.publish(info)

    def frame(self, stamp_ns, corners, timeout=10.0):
        """Publish corners (N, 2) stamped ``stamp_ns``; return the answer with that stamp."""
        from geometry_msgs.msg import Point32, PolygonStamped
        from clhbvs_ros.nodes.stamps import ns_stamp
        msg = PolygonStamped()
        msg.header.stamp = ns_stamp(stamp_ns)
        msg.polygon.points = [Point32(x=float(u), y=float(v)) for u, v in corners]
        self.pub.publish(msg)

        def answer():
            return next((m for m in reversed(self.out) if m.header.stamp == msg.header.stamp),
                        None)
        assert self.ros_node.spin(lambda: answer() is not None, timeout), self.node.output()
        return answer()
