"""recorder: record topics into a rosbag2 bag (MCAP, metadata version 9) with rosbags.

There is no rosbag2 on PyPI or Debian; this node subscribes to each topic's serialized
messages (rclpy raw subscriptions, reliable, deep queues) on a helper node that no executor
spins: DDS keeps what arrives, and every ``write_period_s`` the node takes all of it, in
order of reception, and writes the CDR bytes in one batch (no wake-up, no callback per
message: at the demo's ~3,000 messages/s half the CPU of the EventsExecutor's per-message
dispatch, ``python -m clhbvs_ros.bench.cpu --recorder-costs``). Only a message whose
bytes are not exactly the canonical CDR that rosbags writes and reads back is normalised
through the rosbags typestore (deserialise + serialise): the check
(:mod:`clhbvs_ros.lib.cdr`) walks the bytes' sequence counts and string lengths
without decoding them; what it catches are stray trailing bytes, e.g. from publishers of
``rclpy.serialization.serialize_message`` output of messages with empty arrays. The bag
timestamp is the sim time of the latest /clock message received before it (DDS's reception
time stamps order them) - or, when no node publishes /clock (a real robot), the wall time
of reception. On SIGINT/SIGTERM or at ``stop_at_sim_time_s`` it
drains what has arrived and closes the bag, so nothing received is lost. Every
``flush_period_s`` the written data goes to disk in whole records: after a crash or SIGKILL,
``python -m clhbvs_ros.bag_recover BAG`` writes a readable copy of everything up to the last
flush. Where ``ros2 bag record`` exists, it can be used instead (same topics).
"""

import bisect
import importlib
import os
import struct
import sys
import threading
import time

from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from clhbvs_ros.lib.cdr import canonical_length
from clhbvs_ros.nodes.params import ConfigError, declare
from clhbvs_ros.nodes.qos import reliable
from clhbvs_ros.nodes.run import request_stop
from clhbvs_ros.nodes.rclpy_private import take_all_raw, unspun_node

PARAMETERS = {
    "output": ("", "bag directory to create (must not exist)"),
    "topics": ([""], "topics to record (their types are taken from the ROS graph)"),
    "storage": ("mcap", "mcap or sqlite3"),
    "stop_at_sim_time_s": (-1.0, "close the bag and exit once /clock passes this (< 0: "
                           "record until SIGINT/SIGTERM)"),
    "type_timeout_s": (30.0, "give up on topics whose type is unknown after this [s]"),
    "progress_period_s": (1.0, "print a progress line this often [s]; 0: never"),
    "queue_depth": (2000, "subscription queue depth (reliable): messages of one topic that "
                    "may arrive between two takes (every write_period_s) without a loss"),
    "drain_s": (0.5, "after SIGINT/SIGTERM or the stop time, keep taking messages this long"),
    "subscribe_last": (["/joint_states"], "topics subscribed only after every other listed "
                       "topic (or once subscribe_last_wait_s has passed): sim_bridge starts "
                       "when /joint_states has its subscribers, so it then starts with every "
                       "topic being recorded"),
    "subscribe_last_wait_s": (5.0, "wait at most this long for the other topics before "
                              "subscribing the subscribe_last ones (a warning names the "
                              "missing topics; they are still recorded once they appear, "
                              "until type_timeout_s) [s]"),
    "flush_period_s": (1.0, "write the data received so far to disk this often [s, wall]: "
                       "after a crash or SIGKILL at most this much is lost (recover with "
                       "python -m clhbvs_ros.bag_recover BAG)"),
    "write_period_s": (0.02, "take the messages received since the last take and write them "
                       "in one batch this often [s, wall]"),
}

#: builtin_interfaces/Time after the CDR encapsulation header, little / big endian
_TIME = {1: struct.Struct("<iI").unpack_from, 0: struct.Struct(">iI").unpack_from}
#: MCAP Message record header: opcode 0x05, record length, channel id, sequence, log time,
#: publish time (mcap.dev/spec#message-op0x05)
_MCAP_MESSAGE = struct.Struct("<BQHIQQ").pack


def _message_class(type_name):
    pkg, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


class Recorder(Node):
    """Subscribe, check, write in batches; see the module docstring."""

    #: the executor runs the timers only (the messages are taken by write_batch)
    executor_kind = "events"
    spin_in_cpp = True                  # nodes.run._spin

    def __init__(self):
        super().__init__("recorder")
        p = declare(self, PARAMETERS, ranges={"queue_depth": (1, 1_000_000)})
        self.p = p
        self.drain_s = float(p["drain_s"])
        topics = [t for t in p["topics"] if t]
        if not p["output"] or not topics:
            raise ConfigError("parameters output and topics must be given")
        if os.path.exists(p["output"]):
            raise ConfigError(f"parameter output = {p['output']!r} exists already")
        if p["storage"] not in ("mcap", "sqlite3"):
            raise ConfigError(f"parameter storage = {p['storage']!r}: expected mcap or sqlite3")
        for name in ("type_timeout_s", "subscribe_last_wait_s", "flush_period_s",
                     "write_period_s"):
            if not p[name] > 0:
                raise ConfigError(f"parameter {name} = {p[name]!r}: must be > 0")
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import get_typestore, Stores
        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        plugin = StoragePlugin.MCAP if p["storage"] == "mcap" else StoragePlugin.SQLITE3
        self.writer = Writer(p["output"], version=9, storage_plugin=plugin)
        try:
            self.writer.open()
        except OSError as exc:
            raise ConfigError(f"parameter output = {p['output']!r}: cannot create the bag "
                              f"({exc.strerror or exc})") from None
        # the writer is not thread-safe: new connections, batches and flushes must not
        # interleave inside a chunk (seen: a corrupt MCAP chunk when a topic appeared
        # mid-run under load); they all run in the executor's thread, and on_shutdown
        # after it, but an executor with more threads must not change that
        self.writer_lock = threading.Lock()
        self.waiting = set(topics)
        self.connections = {}
        self.lengths = {}                   # connection id -> canonical length (or None)
        self.counts = {t: 0 for t in topics}
        self.normalised = {t: 0 for t in topics}
        self.sim_ns = 0
        self.clock_seen = False
        self.clock_published = False
        self.clock_conn = None              # set when /clock is recorded
        self.use_wall_time = None           # decided at the first message
        self.takers = []                    # (connection, subscription): taken by write_batch
        self._prev_clock = ([], [])         # the previous batch's /clock: reception, sim [ns]
        self._sim_before_prev = 0           # sim time before them [ns]
        self.closed = False
        self.done = threading.Event()
        self.t_start = time.monotonic()
        self._bad_clock = False
        self._said_no_clock = False
        self.disk_error = None              # the OSError that stopped writing (disk full)
        self.lost = {t: 0 for t in topics}  # messages received after it: not in the bag
        storage = getattr(self.writer, "storage", None)
        # the bag as of the last flush (MCAP): what a full disk leaves of it
        self._good = _DiskState(self.writer, storage, self.counts) if _fast_mcap(storage) \
            else None
        # The recorded topics' subscriptions are on a node that is never spun: DDS holds
        # what arrives (queue_depth per topic) until write_batch takes it.
        self.taker = unspun_node(self, "take")
        # one raw /clock subscription: the bag's time base, and recorded when listed
        self.clock_sub = self.taker.create_subscription(
            Clock, "/clock", lambda _: None, reliable(max(100, p["queue_depth"])), raw=True)
        self.create_timer(0.05, self.discover)
        self.create_timer(p["write_period_s"], self.write_batch)
        self.create_timer(p["flush_period_s"], self.flush)
        if p["progress_period_s"] > 0:
            self.create_timer(p["progress_period_s"], self.progress)
        self.discover()

    def _sim_time(self, data):
        """Sim time [ns] of a raw /clock message, or None (logged once) if it is not one."""
        try:
            sec, nanosec = _TIME[data[1]](data, 4)
        except (KeyError, IndexError, struct.error):
            if not self._bad_clock:
                self._bad_clock = True
                self.get_logger().error(f"/clock: message of {len(data)} bytes is not a CDR "
                                        f"rosgraph_msgs/Clock; sim time not taken from it")
            return None
        return sec * 1_000_000_000 + nanosec

    def discover(self):
        """Subscribe to topics whose type has appeared in the graph (subscribe_last last)."""
        if not self.waiting:
            return
        self.clock_published = self.clock_published or self.count_publishers("/clock") > 0
        types = dict(self.get_topic_names_and_types())
        waited = time.monotonic() - self.t_start
        if waited > self.p["type_timeout_s"]:
            unknown = sorted(t for t in self.waiting if not types.get(t))
            if unknown:
                self.get_logger().warning(f"no publisher (type unknown) for "
                                          f"{', '.join(unknown)}; not recorded")
                self.waiting.difference_update(unknown)
        last = set(self.p["subscribe_last"]) - {""}
        others_missing = sorted(t for t in self.waiting if t not in last)
        if others_missing and waited > self.p["subscribe_last_wait_s"] and \
                not getattr(self, "_said_last", False):
            self._said_last = True
            self.get_logger().warning(
                f"no publisher yet for {', '.join(others_missing)} after "
                f"{self.p['subscribe_last_wait_s']} s: subscribing "
                f"{', '.join(sorted(last & self.waiting)) or 'the others'} now (the missing "
                f"ones are recorded if they appear within type_timeout_s)")
        for topic in sorted(self.waiting, key=lambda t: (t in last, t)):
            if topic in last and others_missing and waited <= self.p["subscribe_last_wait_s"]:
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
                try:
                    self.lengths[conn.id] = canonical_length(self.typestore, conn.msgtype)
                except Exception as exc:    # noqa: BLE001 - then every message is normalised
                    self.get_logger().warning(f"{topic}: no layout check for {type_name} "
                                              f"({exc}); every message is normalised")
                    self.lengths[conn.id] = None
                if topic == "/clock":      # the time subscription records it
                    self.clock_conn = conn
                else:
                    self.takers.append((conn, self.taker.create_subscription(
                        cls, topic, lambda _: None, reliable(self.p["queue_depth"]),
                        raw=True)))
                self.waiting.discard(topic)
                self.get_logger().info(f"recording {topic} [{type_name}]")

    def _wall_time(self):
        """Tell whether the bag's time base is the wall time (nothing publishes /clock)."""
        if self.use_wall_time is None:       # decided once: a bag has one time base
            self.use_wall_time = not (self.clock_seen or self.clock_published or
                                      self.count_publishers("/clock") > 0)
            self.get_logger().info("bag time: the wall time of reception (nothing publishes "
                                   "/clock)" if self.use_wall_time else
                                   "bag time: sim time (/clock)")
        return self.use_wall_time

    def take(self):
        """Take every message DDS holds: [(connection, bag time [ns], bytes)].

        In order of reception; each message gets the sim time of the latest /clock message
        received before it (bag time). The topics are taken first, /clock last: every
        /clock received before a taken message is then taken too, in this batch or, when it
        came between the previous batch's two takes, in the previous one, whose /clock
        messages are kept for the next batch's lookup.
        """
        items = [(t_rx, conn, data) for conn, sub in self.takers
                 for t_rx, data in _take_all(sub)]
        clock = sorted(_take_all(self.clock_sub), key=_received)
        # the previous batch's /clock (reception time, sim time after it), then this one's
        t_rx_clock, sim_after = self._prev_clock
        sim_before = self._sim_before_prev
        self._sim_before_prev = self.sim_ns
        new_t, new_sim = [], []
        for t_rx, data in clock:
            sim = self._sim_time(data)
            if sim is not None:
                self.clock_seen = True
                self.sim_ns = sim
            new_t.append(t_rx)
            new_sim.append(self.sim_ns)
            if self.clock_conn is not None:
                items.append((t_rx, self.clock_conn, data))
        self._prev_clock = (new_t, new_sim)
        t_rx_clock, sim_after = t_rx_clock + new_t, sim_after + new_sim
        stop = self.p["stop_at_sim_time_s"]
        if stop >= 0 and self.sim_ns >= stop * 1e9 and not self.done.is_set():
            self.done.set()
            request_stop(self, self.drain_s)
        if not items:
            return []
        items.sort(key=_received)
        if self._wall_time():
            return [(conn, t_rx, data) for t_rx, conn, data in items]
        if not self.clock_seen and not self._said_no_clock:
            self._said_no_clock = True
            self.get_logger().warning("/clock has a publisher but no /clock message has come: "
                                      "the bag time of these messages is 0 until one does")
        out = []
        for t_rx, conn, data in items:
            # a /clock message: bisect_right counts it itself, so it gets its own time
            k = bisect.bisect_right(t_rx_clock, t_rx)
            out.append((conn, sim_after[k - 1] if k else sim_before, data))
        return out

    def flush(self):
        """Put what was received so far on disk in whole records (see bag_recover)."""
        self.write_batch()
        with self.writer_lock:
            if self.closed or self.disk_error is not None:
                return
            storage = getattr(self.writer, "storage", None)
            try:
                if hasattr(storage, "close_chunk"):          # MCAP: end the chunk
                    if storage.chunk.bio.tell():
                        storage.close_chunk()
                    storage.bio.flush()
                    os.fsync(storage.bio.fileno())
                    self._good = _DiskState(self.writer, storage, self.counts)
                elif hasattr(storage, "conn"):               # SQLite: commit
                    storage.conn.commit()
            except OSError as exc:
                self._stop_writing(exc)
            except (AttributeError, ValueError) as exc:
                self.get_logger().error(f"cannot flush the bag ({exc}); data since the last "
                                        f"flush is only in memory")

    def _stop_writing(self, exc):
        """Stop writing after a failed write (disk full); one line.

        The bag is cut back to the last flush and closed; the messages since, and every
        later one, are counted as lost. Called with the writer lock held.
        """
        self.disk_error = exc
        storage = getattr(self.writer, "storage", None)
        kept = "what the storage holds"
        if self._good is not None and _fast_mcap(storage):
            self._good.restore(self.writer, storage, self.counts, self.lost)
            kept = "the messages up to the last flush"
        try:
            self.writer.close()
            closed = f"closed with {kept}"
        except Exception as err:      # noqa: BLE001 - the disk may not take the footer
            closed = f"not closed ({err}; python -m clhbvs_ros.bag_recover BAG recovers it)"
        self.closed = True
        self.get_logger().error(f"cannot write the bag {self.p['output']} "
                                f"({exc.strerror or exc}): {closed}; every later message is "
                                f"counted as lost")

    def write_batch(self):
        """Take and write the messages received since the last call (canonical: as received)."""
        if self.closed:
            if self.disk_error is not None:      # taken and counted: DDS keeps no backlog
                for conn, _, _ in self.take():
                    self.lost[conn.topic] += 1
            return
        items = self.take()
        if not items:
            return
        lengths, counts = self.lengths, self.counts
        out = []
        for conn, t_ns, data in items:
            length = lengths[conn.id]
            # as received: canonical, or with the <= 3 bytes of padding DDS adds to make
            # the payload a multiple of 4 (rosbags and rosbag2 read those)
            end = length(data) if length is not None else None
            if end is None or len(data) - end > 3:
                data = self._normalise(conn, data, end)
            counts[conn.topic] += 1
            out.append((conn, t_ns, data))
        with self.writer_lock:
            if self.closed:
                return
            storage = getattr(self.writer, "storage", None)
            try:
                if _fast_mcap(storage) and hasattr(self.writer, "counts"):
                    _write_mcap(storage, self.writer.counts, out)
                else:
                    for conn, t_ns, data in out:
                        self.writer.write(conn, t_ns, data)
            except OSError as exc:
                self._stop_writing(exc)

    def _normalise(self, conn, data, end):
        """Cut stray trailing bytes at ``end``, deserialise + serialise through the typestore.

        The bytes as received if that fails (logged): nothing received is dropped.
        """
        self.normalised[conn.topic] += 1
        try:
            msg = self.typestore.deserialize_cdr(data[:end] if end else data, conn.msgtype)
            return self.typestore.serialize_cdr(msg, conn.msgtype)
        except Exception as exc:       # keep the bytes: nothing received is dropped
            self.get_logger().error(f"{conn.topic}: message does not decode ({exc}); "
                                    f"written as received")
            return bytes(data)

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
        """Write what has arrived, close the bag, print the counts."""
        if self.closed and self.disk_error is None:
            return
        try:
            self.write_batch()
        except Exception as exc:       # noqa: BLE001 - the bag must still be closed
            self.get_logger().error(f"last batch not written: {type(exc).__name__}: {exc}")
        if not self.closed:
            self.closed = True
            with self.writer_lock:
                self.writer.close()
        counts = ", ".join(f"{t}: {c}" for t, c in sorted(self.counts.items()))
        fixed = sum(self.normalised.values())
        norm = "" if not fixed else " (normalised: " + ", ".join(
            f"{t}: {c}" for t, c in sorted(self.normalised.items()) if c) + ")"
        lost = "" if self.disk_error is None else "; lost (not in the bag): " + ", ".join(
            f"{t}: {c}" for t, c in sorted(self.lost.items()))
        print(f"[recorder] closed {self.p['output']}: {counts}{norm}{lost}", flush=True)

    def destroy_node(self):
        """Destroy the helper node with the subscriptions too."""
        self.taker.destroy_node()
        super().destroy_node()


class _DiskState:
    """The MCAP bag as of a flush: file length, chunk index, statistics, counts."""

    def __init__(self, writer, storage, counts):
        self.end = storage.bio.tell()
        self.chunks = len(storage.chunks)
        self.stats = dict(storage.channel_stats)
        self.times = (storage.message_start_time, storage.message_end_time)
        self.writer_counts = dict(writer.counts)
        self.counts = dict(counts)

    def restore(self, writer, storage, counts, lost):
        """Cut the file back to this state and move the messages since into ``lost``.

        The buffered bytes that could not be written are dropped; the schemas and channels
        stay (the summary written at close lists them).
        """
        fresh = os.fdopen(os.dup(storage.bio.fileno()), "r+b")
        try:                       # closes the file even when its last flush fails
            storage.bio.close()
        except OSError:
            pass
        os.ftruncate(fresh.fileno(), self.end)
        fresh.seek(self.end)
        storage.bio = fresh
        del storage.chunks[self.chunks:]
        chunk = storage.chunk
        storage.chunk = type(chunk)(2**63 - 1, 0, type(chunk.bio)(), type(chunk.msgs)(list))
        for cid in storage.channel_stats:
            storage.channel_stats[cid] = self.stats.get(cid, 0)
        storage.message_start_time, storage.message_end_time = self.times
        for cid in writer.counts:
            writer.counts[cid] = self.writer_counts.get(cid, 0)
        for topic, n in counts.items():
            lost[topic] += n - self.counts.get(topic, 0)
            counts[topic] = self.counts.get(topic, 0)


def _received(item):
    return item[0]


def _take_all(sub):
    """[(reception time [ns], bytes)] of every message DDS holds for ``sub``, in take order."""
    return [(_rx_ns(info), raw) for raw, info in take_all_raw(sub)]


def _rx_ns(info):
    """Return the reception time [ns, wall] DDS gives a taken message (now if none)."""
    t = info.get("received_timestamp") or 0
    return t if t > 0 else time.time_ns()


def _fast_mcap(storage):
    """Tell whether ``storage`` is rosbags' MCAP writer with the chunk state used below."""
    chunk = getattr(storage, "chunk", None)
    return (hasattr(storage, "close_chunk") and hasattr(storage, "channel_stats")
            and hasattr(storage, "message_start_time") and hasattr(chunk, "msgs")
            and hasattr(chunk, "bio") and hasattr(chunk, "message_start_time"))


def _write_mcap(storage, writer_counts, items):
    """Append ``items`` (connection, time, bytes) to rosbags' pending MCAP chunk.

    What rosbags' ``Writer.write`` + ``McapWriter.write`` do per message (an index entry,
    a Message record, channel statistics, the chunk's and the file's time range, the
    metadata's message counts), for a whole batch with one struct.pack per message; the
    chunk is closed (compressed, indexed) by rosbags itself once it exceeds 1 MiB.
    """
    chunk = storage.chunk
    bio, index, stats = chunk.bio, chunk.msgs, storage.channel_stats
    t_min = t_max = items[0][1]
    for conn, t_ns, data in items:
        cid = conn.id
        index[cid].append((t_ns, bio.tell()))
        bio.write(_MCAP_MESSAGE(0x05, 22 + len(data), cid, 0, t_ns, t_ns))
        bio.write(data)
        stats[cid] += 1
        writer_counts[cid] += 1
        if t_ns < t_min:
            t_min = t_ns
        elif t_ns > t_max:
            t_max = t_ns
    chunk.message_start_time = min(t_min, chunk.message_start_time)
    chunk.message_end_time = max(t_max, chunk.message_end_time)
    storage.message_start_time = min(t_min, storage.message_start_time)
    storage.message_end_time = max(t_max, storage.message_end_time)
    if bio.tell() > 2**20:
        storage.close_chunk()


def main(args=None):
    """Entry point (``ros2 run clhbvs_ros recorder --ros-args -p output:=DIR -p topics:=[..]``)."""
    from clhbvs_ros.nodes.run import run
    run("recorder", Recorder, PARAMETERS, args)
    sys.exit(0)


if __name__ == "__main__":
    main()
