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
