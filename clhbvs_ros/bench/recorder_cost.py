"""Where a recorder's time goes at the demo's rates.

Run by ``python -m clhbvs_ros.bench.cpu --recorder-costs``.

The per-message cost [us] of what it may do with a message (decode + re-encode through the
rosbags typestore, the canonical-length walk of :mod:`clhbvs_ros.lib.cdr`, rosbags'
``Writer.write``, the recorder's batch write) on demo-like messages, and the CPU of a
subscriber process that does nothing with the messages of three 1 kHz topics (/clock,
/joint_states, /effort_controller/commands, another process publishing) under rclpy's
SingleThreadedExecutor, the EventsExecutor spun by ``spin_once`` and the EventsExecutor spun
in its C++ loop (``spin_until_future_complete``), and the recorder itself.
"""

import os
import subprocess
import sys
import tempfile
import time

from clhbvs_ros.lib.procs import cpu_s, stop_process

# <repository>/clhbvs_ros/bench/recorder_cost.py
_ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

#: Three 1 kHz topics of the demo, published from one process (paced loop) for argv[1] s.
_STREAMS = """
import sys, time, rclpy
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
seconds = float(sys.argv[1])
q = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
               history=HistoryPolicy.KEEP_LAST)
rclpy.init()
n = Node('streams')
pubs = [n.create_publisher(c, t, q) for t, c in (('/clock', Clock), ('/joint_states',
        JointState), ('/effort_controller/commands', Float64MultiArray))]
js = JointState(name=[f'panda_joint{i}' for i in range(1, 8)], position=[0.1] * 7,
                velocity=[0.2] * 7, effort=[0.3] * 7)
cmd = Float64MultiArray(data=[1.0] * 7)
clock = Clock()
end = time.monotonic() + 30
while min(p.get_subscription_count() for p in pubs) == 0 and time.monotonic() < end:
    time.sleep(0.05)
time.sleep(1.0)
print('start', flush=True)
t0 = time.monotonic()
k = 0
while time.monotonic() - t0 < seconds:
    left = t0 + k * 1e-3 - time.monotonic()
    if left > 0:
        time.sleep(left)
        continue
    clock.clock.sec, clock.clock.nanosec = divmod(k * 1000000, 10**9)
    js.header.stamp = clock.clock
    pubs[0].publish(clock)
    pubs[1].publish(js)
    pubs[2].publish(cmd)
    k += 1
print(f'stop {3 * k}', flush=True)
"""

#: A subscriber that does nothing with the messages of _STREAMS: argv[1] = the executor
#: (single, events, events_cpp) or take (no executor: every 20 ms, take what DDS holds, as
#: the recorder does), argv[2] = seconds to run.
_SINK = """
import sys, time, rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from clhbvs_ros.nodes.rclpy_private import take_all_raw
kind, seconds = sys.argv[1], float(sys.argv[2])
q = QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE,
               history=HistoryPolicy.KEEP_LAST)
rclpy.init()
n = Node('sink')
got = [0]
def cb(data):
    got[0] += 1
for t, c in (('/clock', Clock), ('/joint_states', JointState),
             ('/effort_controller/commands', Float64MultiArray)):
    n.create_subscription(c, t, cb, q, raw=True)
subs = list(n.subscriptions)
ex = SingleThreadedExecutor() if kind == 'single' else EventsExecutor()
if kind != 'take':
    ex.add_node(n)
never = Future()
t0 = time.monotonic()
while time.monotonic() - t0 < seconds:
    if kind == 'take':
        time.sleep(0.02)
        for s in subs:
            got[0] += len(take_all_raw(s))
    elif kind == 'events_cpp':
        ex.spin_until_future_complete(never, timeout_sec=0.1)
    else:
        ex.spin_once(timeout_sec=0.1)
"""


def _stream_cpu(sub_cmd, seconds):
    """CPU s per s of the process ``sub_cmd`` while _STREAMS publishes for ``seconds``."""
    sub = subprocess.Popen(sub_cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                           start_new_session=True)
    pub = subprocess.Popen([sys.executable, "-c", _STREAMS, f"{seconds:g}"],
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                           start_new_session=True)
    c0 = c1 = t0 = t1 = None
    sent = 0
    try:
        for line in pub.stdout:
            if line.startswith("start"):
                c0, t0 = cpu_s(sub.pid), time.monotonic()
            elif line.startswith("stop"):
                c1, t1 = cpu_s(sub.pid), time.monotonic()
                sent = int(line.split()[1])
        pub.wait(timeout=60)
    finally:
        stop_process(pub)
        stop_process(sub)
    if None in (c0, c1):
        raise RuntimeError(f"stream: the subscriber {sub_cmd[-1]!r} did not run")
    return (c1 - c0) / (t1 - t0), sent / (t1 - t0)


def recorder_costs(seconds=8.0, log=print):
    """Per-message costs [us] of the recorder's steps and the CPU of rclpy's dispatch."""
    import numpy as np
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_typestore, Stores
    from clhbvs_ros.lib.cdr import canonical_length
    from clhbvs_ros.nodes.recorder import _write_mcap
    ts = get_typestore(Stores.ROS2_JAZZY)
    Time = ts.types["builtin_interfaces/msg/Time"]
    Header = ts.types["std_msgs/msg/Header"]
    js = ts.types["sensor_msgs/msg/JointState"](
        header=Header(stamp=Time(1, 2), frame_id=""),
        name=[f"panda_joint{i}" for i in range(1, 8)], position=np.zeros(7),
        velocity=np.zeros(7), effort=np.zeros(7))
    layout = ts.types["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)
    cmd = ts.types["std_msgs/msg/Float64MultiArray"](layout=layout, data=np.ones(7))
    clock = ts.types["rosgraph_msgs/msg/Clock"](clock=Time(1, 2))
    msgs = [(n, bytes(ts.serialize_cdr(m, n))) for n, m in (
        ("rosgraph_msgs/msg/Clock", clock), ("sensor_msgs/msg/JointState", js),
        ("std_msgs/msg/Float64MultiArray", cmd))]
    reps = 3000
    out = {}

    def per_msg(fn):
        t0 = time.perf_counter()
        for _ in range(reps):
            for name, raw in msgs:
                fn(name, raw)
        return (time.perf_counter() - t0) / (reps * len(msgs)) * 1e6
    out["typestore decode + encode"] = per_msg(
        lambda n, raw: ts.serialize_cdr(ts.deserialize_cdr(raw, n), n))
    lengths = {n: canonical_length(ts, n) for n, _ in msgs}
    out["canonical-length walk"] = per_msg(lambda n, raw: lengths[n](raw))
    with tempfile.TemporaryDirectory(prefix="clhbvs_cpu_bag_") as d:
        for label in ("rosbags Writer.write", "batch write (recorder)"):
            w = Writer(os.path.join(d, label.split()[0]), version=9,
                       storage_plugin=StoragePlugin.MCAP)
            w.open()
            conns = {n: w.add_connection(f"/t{i}", n, typestore=ts)
                     for i, (n, _) in enumerate(msgs)}
            items = [(conns[n], k, raw) for k in range(reps) for n, raw in msgs]
            t0 = time.perf_counter()
            if label.startswith("rosbags"):
                for conn, t_ns, raw in items:
                    w.write(conn, t_ns, raw)
            else:
                for i in range(0, len(items), 60):          # 20 ms of the demo's messages
                    _write_mcap(w.storage, w.counts, items[i:i + 60])
            out[label] = (time.perf_counter() - t0) / len(items) * 1e6
            w.close()
    for k, v in out.items():
        log(f"  {k}: {v:.1f} us per message")
    dispatch = {}
    for kind, label in (("single", "SingleThreadedExecutor, spin_once"),
                        ("events", "EventsExecutor, spin_once"),
                        ("events_cpp", "EventsExecutor, C++ loop"),
                        ("take", "no executor, all taken every 20 ms (the recorder)")):
        cpu_per_s, rate = _stream_cpu([sys.executable, "-c", _SINK, kind,
                                       f"{seconds + 15:g}"], seconds)
        dispatch[label] = {"cpu_per_s": cpu_per_s, "messages_per_s": rate}
        log(f"  no-op raw subscriber, {label}: {cpu_per_s:.3f} CPU s per s at "
            f"{rate:.0f} messages/s")
    with tempfile.TemporaryDirectory(prefix="clhbvs_cpu_rec_") as d:
        rec = [os.path.join(_ROOT, "install", "clhbvs_ros", "lib", "clhbvs_ros", "recorder"),
               "--ros-args", "-p", f"output:={os.path.join(d, 'bag')}", "-p",
               "topics:=['/clock','/joint_states','/effort_controller/commands']",
               "-p", "progress_period_s:=0.0"]
        cpu_per_s, rate = _stream_cpu(rec, seconds)
    dispatch["recorder"] = {"cpu_per_s": cpu_per_s, "messages_per_s": rate}
    log(f"  recorder, the same three topics: {cpu_per_s:.3f} CPU s per s at {rate:.0f} "
        f"messages/s")
    return {"per_message_us": out, "dispatch": dispatch}
