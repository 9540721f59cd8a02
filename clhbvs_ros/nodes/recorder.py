"""recorder: record topics into a rosbag2 bag (MCAP, metadata version 9) with rosbags.

There is no rosbag2 on PyPI or Debian; this node subscribes to each topic's serialized
messages (rclpy raw subscriptions, reliable, deep queues), normalises each message's CDR
bytes through the rosbags typestore (deserialise + serialise: drops stray trailing bytes
that rclpy can add to messages with empty arrays, and proves every message decodes), and
writes them with the latest /clock time (sim time) as the bag timestamp. On SIGINT/SIGTERM
or at ``stop_at_sim_time_s`` it drains what has arrived and closes the bag, so nothing
received is lost. Where ``ros2 bag record`` exists, it can be used instead (same topics).
"""

import importlib
import os
import queue
import sys
import threading
import time

from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from clhbvs_ros.nodes.common import ConfigError, declare, reliable, request_stop, stamp_ns

PARAMETERS = {
    "output": ("", "bag directory to create (must not exist)"),
    "topics": ([""], "topics to record (their types are taken from the ROS graph)"),
    "storage": ("mcap", "mcap or sqlite3"),
    "stop_at_sim_time_s": (-1.0, "close the bag and exit once /clock passes this (< 0: "
                           "record until SIGINT/SIGTERM)"),
    "type_timeout_s": (30.0, "give up on topics whose type is unknown after this [s]"),
    "progress_period_s": (1.0, "print a progress line this often [s]; 0: never"),
    "queue_depth": (2000, "subscription queue depth (reliable)"),
    "drain_s": (0.5, "after SIGINT/SIGTERM or the stop time, keep taking messages this long"),
    "subscribe_last": (["/joint_states"], "topics subscribed only after every other listed "
                       "topic (or once type_timeout_s has passed): sim_bridge starts when "
                       "/joint_states has its subscribers, so it then starts with every topic "
                       "being recorded"),
}


def _message_class(type_name):
    pkg, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


class Recorder(Node):
    """Subscribe, normalise, write; see the module docstring."""

    def __init__(self):
        super().__init__("recorder")
        p = declare(self, PARAMETERS)
        self.p = p
        self.drain_s = float(p["drain_s"])
        topics = [t for t in p["topics"] if t]
        if not p["output"] or not topics:
            raise ConfigError("parameters output and topics must be given")
        if os.path.exists(p["output"]):
            raise ConfigError(f"parameter output = {p['output']!r} exists already")
        if p["storage"] not in ("mcap", "sqlite3"):
            raise ConfigError(f"parameter storage = {p['storage']!r}: expected mcap or sqlite3")
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import get_typestore, Stores
        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        plugin = StoragePlugin.MCAP if p["storage"] == "mcap" else StoragePlugin.SQLITE3
        self.writer = Writer(p["output"], version=9, storage_plugin=plugin)
        self.writer.open()
        # the writer is not thread-safe: new connections (executor thread) and messages
        # (writer thread) must not interleave inside a chunk (seen: a corrupt MCAP chunk
        # when a topic appeared mid-run under load)
        self.writer_lock = threading.Lock()
        self.waiting = set(topics)
        self.connections = {}
        self.counts = {t: 0 for t in topics}
        self.sim_ns = 0
        self.q = queue.Queue()
        self.closed = False
        self.done = threading.Event()
        self.t_start = time.monotonic()
        self.create_subscription(Clock, "/clock", self.on_clock, reliable(100))
        self.create_timer(0.05, self.discover)
        if p["progress_period_s"] > 0:
            self.create_timer(p["progress_period_s"], self.progress)
        self.thread = threading.Thread(target=self._write_loop, daemon=True)
        self.thread.start()
        self.discover()

    def on_clock(self, msg):
        """Track sim time; stop at stop_at_sim_time_s."""
        self.sim_ns = stamp_ns(msg.clock)
        stop = self.p["stop_at_sim_time_s"]
        if stop >= 0 and self.sim_ns >= stop * 1e9 and not self.done.is_set():
            self.done.set()
            request_stop(self, self.drain_s)

    def discover(self):
        """Subscribe to topics whose type has appeared in the graph (subscribe_last last)."""
        if not self.waiting:
            return
        types = dict(self.get_topic_names_and_types())
        if time.monotonic() - self.t_start > self.p["type_timeout_s"]:
            unknown = sorted(t for t in self.waiting if not types.get(t))
            if unknown:
                self.get_logger().warning(f"no publisher (type unknown) for "
                                          f"{', '.join(unknown)}; not recorded")
                self.waiting.difference_update(unknown)
        last = set(self.p["subscribe_last"]) - {""}
        for topic in sorted(self.waiting, key=lambda t: (t in last, t)):
            if topic in last and any(t not in last for t in self.waiting):
                continue                       # the others first (see subscribe_last)
            if topic in types and types[topic]:
                type_name = types[topic][0]
                try:
                    cls = _message_class(type_name)
                except (ImportError, AttributeError, ValueError):
                    self.get_logger().error(f"{topic}: type {type_name} is not importable; "
                                            f"not recorded")
                    self.waiting.discard(topic)
                    continue
                with self.writer_lock:
                    conn = self.writer.add_connection(topic, type_name,
                                                      typestore=self.typestore)
                self.connections[topic] = conn
                self.create_subscription(cls, topic,
                                         lambda data, t=topic: self.q.put((t, self.sim_ns, data)),
                                         reliable(self.p["queue_depth"]), raw=True)
                self.waiting.discard(topic)
                self.get_logger().info(f"recording {topic} [{type_name}]")

    def _write_loop(self):
        while True:
            item = self.q.get()
            if item is None:
                return
            topic, t_ns, data = item
            conn = self.connections[topic]
            try:
                msg = self.typestore.deserialize_cdr(bytes(data), conn.msgtype)
                raw = self.typestore.serialize_cdr(msg, conn.msgtype)
            except Exception as exc:       # keep the bytes: nothing received is dropped
                self.get_logger().error(f"{topic}: message does not decode ({exc}); "
                                        f"written as received")
                raw = bytes(data)
            with self.writer_lock:
                self.writer.write(conn, t_ns, raw)
            self.counts[topic] += 1

    def progress(self):
        """One line: sim time, real-time factor, messages per topic."""
        wall = time.monotonic() - self.t_start
        n = sum(self.counts.values())
        rtf = self.sim_ns * 1e-9 / wall if wall > 0 else 0.0
        stop = self.p["stop_at_sim_time_s"]
        of = f" / {stop:.1f}" if stop >= 0 else ""
        print(f"[recorder] sim t = {self.sim_ns * 1e-9:7.2f}{of} s, wall {wall:6.1f} s, "
              f"real-time factor {rtf:4.2f}, {n} messages", flush=True)

    def on_shutdown(self):
        """Drain what has arrived, close the bag, print the counts."""
        if self.closed:
            return
        self.closed = True
        self.q.put(None)
        self.thread.join()
        with self.writer_lock:
            self.writer.close()
        counts = ", ".join(f"{t}: {c}" for t, c in sorted(self.counts.items()))
        print(f"[recorder] closed {self.p['output']}: {counts}", flush=True)


def main(args=None):
    """Entry point (``ros2 run clhbvs_ros recorder --ros-args -p output:=DIR -p topics:=[..]``)."""
    from clhbvs_ros.nodes.common import run
    run("recorder", Recorder, PARAMETERS, args)
    sys.exit(0)


if __name__ == "__main__":
    main()
