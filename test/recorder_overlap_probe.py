"""Run by test_recorder_and_demo: does the recorder ever use its bag writer from two threads
at once? The writer is wrapped so that adding a connection stays inside it for 20 ms and
any call that overlaps another is counted; topics appear while messages are being written.
Prints the count."""

import sys
import threading
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray, String

from clhbvs_ros.nodes.recorder import Recorder


class OverlapProbe:
    def __init__(self, writer):
        self.writer, self.inside, self.overlaps, self.guard = writer, 0, 0, threading.Lock()

    def _call(self, name, *args, **kwargs):
        with self.guard:
            self.inside += 1
            if self.inside > 1:
                self.overlaps += 1
        try:
            if name == "add_connection":
                time.sleep(0.02)           # a wide window for a concurrent write()
            return getattr(self.writer, name)(*args, **kwargs)
        finally:
            with self.guard:
                self.inside -= 1

    def write(self, *a, **k):
        return self._call("write", *a, **k)

    def add_connection(self, *a, **k):
        return self._call("add_connection", *a, **k)

    def close(self, *a, **k):
        return self._call("close", *a, **k)


def main(out):
    rclpy.init(args=["probe", "--ros-args", "-p", f"output:={out}", "-p",
                     "topics:=['/probe/fast','/probe/a','/probe/b','/probe/c']",
                     "-p", "progress_period_s:=0.0"])
    rec = Recorder()
    probe = OverlapProbe(rec.writer)
    rec.writer = probe
    src = Node("probe_source")
    ex = SingleThreadedExecutor()
    ex.add_node(rec)
    ex.add_node(src)
    fast = src.create_publisher(Float64MultiArray, "/probe/fast", 100)
    late = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < 3.0:
        fast.publish(Float64MultiArray(data=[1.0] * 7))
        k = len(late)
        if k < 3 and time.monotonic() - t0 > 0.5 + 0.7 * k:
            late.append(src.create_publisher(String, f"/probe/{'abc'[k]}", 10))
        for p in late:
            p.publish(String(data="x"))
        ex.spin_once(timeout_sec=0.005)
    rec.on_shutdown()
    print(f"overlaps {probe.overlaps} connections {len(rec.connections)}", flush=True)
    rclpy.try_shutdown()


if __name__ == "__main__":
    main(sys.argv[1])
