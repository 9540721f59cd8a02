"""The recorder (no message lost, bags decode with rclpy) and the demo script end to end."""

import os
import signal
import struct
import subprocess

import numpy as np
import pytest

from conftest import ROOT
from ros_helpers import domain_id, our_processes, Proc


def _read(bag):
    from pathlib import Path
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import get_typestore, Stores
    out = {}
    with AnyReader([Path(bag)], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        for conn, t_ns, raw in r.messages():
            out.setdefault(conn.topic, []).append((t_ns, conn.msgtype, raw))
    return out


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_recorder_keeps_every_message_published_before_it_stops(ros_node, tmp_path, sig):
    from rclpy.serialization import deserialize_message
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from clhbvs_ros.nodes.stamps import seconds_stamp
    pub = ros_node.create_publisher(JointState, "/rec_test/joints", 100)
    clock = ros_node.create_publisher(Clock, "/clock", 10)
    bag = tmp_path / "bag"
    rec = Proc("recorder", "-p", f"output:={bag}", "-p", "topics:=['/rec_test/joints']",
               "-p", "progress_period_s:=0.0", log_path=tmp_path / "rec.log")
    try:
        assert ros_node.spin(lambda: pub.get_subscription_count() > 0, 30.0), rec.output()
        sent = 0
        for k in range(1200):
            msg = JointState()
            msg.header.stamp = seconds_stamp(k * 0.001)
            if k % 2:                                   # every other one: empty arrays
                msg.name = ["a", "b"]
                msg.position = [float(k), 0.5]
            clock.publish(Clock(clock=msg.header.stamp))
            if k == 800:
                rec.p.send_signal(sig)                  # stop while messages are flowing
            if k < 800:
                sent += 1
            pub.publish(msg)
            ros_node.spin(lambda: False, 0.0005)
        assert rec.p.wait(timeout=20) == 0, rec.output()
    finally:
        rec.stop()
    msgs = _read(bag)["/rec_test/joints"]
    stamps = [deserialize_message(raw, JointState).header.stamp for _, _, raw in msgs]
    got = {s.sec * 1000 + round(s.nanosec / 1e6) for s in stamps}
    assert set(range(sent)) <= got, sorted(set(range(sent)) - got)[:10]
    # bag times are the sim time of /clock, not the wall clock
    assert max(t for t, _, _ in msgs) < 2e9
    assert "closed" in rec.output()


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_recorder_writes_every_message_as_received_and_cuts_only_stray_bytes(
        ros_node, tmp_path, storage):
    """Counted per topic against what was published: every message is in the bag, decodes
    with rosbags and with rclpy, and is canonical CDR (plus at most the 3 bytes of padding
    DDS adds to a payload). The recorder writes the bytes as they arrive; only the messages
    published as rclpy.serialization.serialize_message output of a JointState with empty
    arrays (stray trailing bytes, which rosbags cannot read) are cut and normalised - its
    closing line names them and no other topic."""
    from rclpy.serialization import deserialize_message, serialize_message
    from rosbags.typesys import get_typestore, Stores
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, String
    from clhbvs_ros.nodes.stamps import seconds_stamp
    types = {"/rb/js": JointState, "/rb/raw": JointState, "/rb/cmd": Float64MultiArray,
             "/rb/text": String, "/clock": Clock}
    pubs = {t: ros_node.create_publisher(c, t, 1000) for t, c in types.items()}
    bag = tmp_path / "bag"
    topics = "[" + ",".join(f"'{t}'" for t in types) + "]"
    rec = Proc("recorder", "-p", f"output:={bag}", "-p", f"topics:={topics}",
               "-p", "progress_period_s:=0.0", "-p", "subscribe_last:=['/rb/js']",
               "-p", f"storage:={storage}", log_path=tmp_path / "rec.log")
    sent = {t: 0 for t in types}
    try:
        assert ros_node.spin(lambda: all(p.get_subscription_count() > 0
                                         for t, p in pubs.items() if t != "/clock"),
                             30.0), rec.output()
        ros_node.spin(lambda: False, 0.5)
        for k in range(600):
            stamp = seconds_stamp(k * 0.001)
            pubs["/clock"].publish(Clock(clock=stamp))
            js = JointState()
            js.header.stamp = stamp
            if k % 2:                                   # every other one: empty arrays
                js.name = ["a", "bb", "ccc"]
                js.position = [float(k), 0.5, 0.25]
            pubs["/rb/js"].publish(js)
            stray = JointState()
            stray.header.stamp = stamp
            stray.name = ["j1"]
            stray.position = [float(k)]                 # velocity, effort empty
            pubs["/rb/raw"].publish(serialize_message(stray))      # serialized: stray bytes
            pubs["/rb/cmd"].publish(Float64MultiArray(data=[float(k)] * (k % 8)))
            pubs["/rb/text"].publish(String(data="x" * (k % 7)))
            for t in types:
                sent[t] += 1
            ros_node.spin(lambda: False, 0.0005)
        ros_node.spin(lambda: False, 1.0)
        rec.p.send_signal(signal.SIGINT)
        assert rec.p.wait(timeout=20) == 0, rec.output()
    finally:
        rec.stop()
    msgs = _read(bag)
    assert {t: len(msgs.get(t, [])) for t in types} == sent, rec.output()
    ts = get_typestore(Stores.ROS2_JAZZY)
    for topic, items in msgs.items():
        for t_ns, msgtype, raw in items:
            canonical = bytes(ts.serialize_cdr(ts.deserialize_cdr(raw, msgtype), msgtype))
            assert bytes(raw[:len(canonical)]) == canonical, topic
            assert len(raw) - len(canonical) <= 3, topic
            deserialize_message(bytes(raw), types[topic])       # rclpy reads it too
    positions = [deserialize_message(bytes(raw), JointState).position[0]
                 for _, _, raw in msgs["/rb/raw"]]
    assert sorted(positions) == [float(k) for k in range(600)]
    # bag times: the sim time of /clock (0 .. 0.6 s), not the wall clock; each message
    # has the time of the /clock message received before it (clock k, then the others of
    # step k), also when both were taken in the same batch
    assert max(t for items in msgs.values() for t, _, _ in items) < 1e9
    for topic in ("/rb/js", "/rb/raw"):
        for t_ns, _, raw in msgs[topic]:
            stamp = deserialize_message(bytes(raw), JointState).header.stamp
            assert t_ns == stamp.sec * 10**9 + stamp.nanosec, topic
    closed = [line for line in rec.output().splitlines() if "closed" in line][-1]
    assert closed.endswith(f"(normalised: /rb/raw: {sent['/rb/raw']})"), closed


def test_recorder_never_uses_its_writer_from_two_threads(tmp_path):
    """New topics (executor thread) and messages (writer thread) must not interleave in the
    bag writer (rosbags' MCAP writer is not thread-safe: a channel record written while a
    chunk closes corrupted a bag in a realtime demo). The probe makes each writer call last
    2 ms and counts overlapping calls while topics appear mid-run."""
    import sys
    r = subprocess.run([sys.executable, os.path.join(ROOT, "test", "recorder_overlap_probe.py"),
                        str(tmp_path / "bag")], capture_output=True, text=True, timeout=60,
                       env=dict(os.environ, ROS_DOMAIN_ID=str(domain_id())))
    assert r.returncode == 0, r.stderr[-2000:]
    line = [x for x in r.stdout.splitlines() if x.startswith("overlaps")][-1]
    overlaps, connections = int(line.split()[1]), int(line.split()[3])
    assert connections == 4, line
    assert overlaps == 0, line
    _read(tmp_path / "bag")                              # and the bag reads back


def test_demo_script_short_run_leaves_results_and_no_processes(tmp_path):
    out = tmp_path / "demo"
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id()))
    r = subprocess.run(["bash", os.path.join(ROOT, "scripts", "demo_sim.sh"), "--duration",
                        "3", "--out", str(out)], capture_output=True, text=True, env=env,
                       timeout=300)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert "real-time factor" in r.stdout
    for f in ("fig5.png", "run.csv", "table.md"):
        assert (out / f).stat().st_size > 0, f
    msgs = _read(out / "bag")
    for topic in ("/joint_states", "/effort_controller/commands", "/camera/color/camera_info",
                  "/features/corners", "/homography/transform", "/homography/points",
                  "/clhbvs/e_v", "/clhbvs/scalars", "/ground_truth/tag_corners"):
        assert topic in msgs, topic
    n_js = len(msgs["/joint_states"])
    assert n_js >= 3000 and len(msgs["/effort_controller/commands"]) >= n_js - 2
    # torque commands stay within the limits, and so does their rate
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Float64MultiArray
    tau = np.array([deserialize_message(raw, Float64MultiArray).data
                    for _, _, raw in msgs["/effort_controller/commands"]])
    assert np.all(np.abs(tau) <= np.array([87, 87, 87, 87, 12, 12, 12]) + 1e-9)
    assert np.all(np.abs(np.diff(tau, axis=0)) <= 1.0 + 1e-9)
    assert our_processes() == []


def test_clean_shm_removes_only_unused_fast_dds_files(tmp_path):
    stale = "/dev/shm/fastrtps_clhbvs_test_stale"
    held = "/dev/shm/fastrtps_clhbvs_test_held"
    for path in (stale, held):
        with open(path, "w") as f:
            f.write("x")
    holder = subprocess.Popen(["python3", "-c", f"f = open('{held}'); import time; "
                               f"time.sleep(30)"])
    try:
        import time
        time.sleep(0.5)
        subprocess.run(["python3", os.path.join(ROOT, "scripts", "clean_shm.py")], check=True)
        assert not os.path.exists(stale)
        assert os.path.exists(held)                  # still open by a running process
    finally:
        holder.kill()
        holder.wait()
        for path in (stale, held):
            if os.path.exists(path):
                os.remove(path)


def test_recorder_stamps_with_the_clock_received_before_even_across_its_takes():
    """recorder.take against a fake DDS in which time passes with every take: a /clock
    that arrives between the takes of one batch, together with the message after it, must
    not leave that message stamped with the clock before (the topics are taken first and
    the previous batch's /clock messages kept for the lookup)."""
    import threading
    from clhbvs_ros.nodes.recorder import Recorder

    class Dds:
        now = 0

    class Handle:
        def __init__(self, samples):
            self.samples = list(samples)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

        def take_message(self, cls, raw):
            Dds.now += 4                       # every take takes time
            if self.samples and self.samples[0][0] <= Dds.now:
                t_rx, data = self.samples.pop(0)
                return data, {"received_timestamp": t_rx}
            return None

    class Sub:
        def __init__(self, samples):
            self.handle, self.msg_type = Handle(samples), None

    class Conn:
        id, topic = 1, "/js"

    def clock_bytes(k):                        # CDR rosgraph_msgs/Clock of k ms
        return b"\x00\x01\x00\x00" + struct.pack("<iI", 0, k * 1_000_000)
    n = 300
    rec = Recorder.__new__(Recorder)           # no ROS: only what take() reads
    rec.takers = [(Conn(), Sub([(10 * k + 5, k) for k in range(n)]))]
    rec.clock_sub = Sub([(10 * k + 3, clock_bytes(k)) for k in range(n)])
    rec._prev_clock, rec._sim_before_prev, rec.sim_ns = ([], []), 0, 0
    rec.clock_seen, rec.clock_conn, rec.use_wall_time, rec._bad_clock = False, None, False, False
    rec.p, rec.done, rec.drain_s = {"stop_at_sim_time_s": -1.0}, threading.Event(), 0.0
    got = []
    while Dds.now < 10 * n + 20:
        got += rec.take()
        Dds.now += 7                           # the write period
    assert [data for _, _, data in got] == list(range(n))
    wrong = [(data, t) for _, t, data in got if t != data * 1_000_000]
    assert not wrong, wrong[:5]
