"""CPU cost of homography_node's rotation prior subscription at 1 kHz; figures printed.

Usage (environment of .venv/env.sh): ``python -m clhbvs_ros.bench.rotation_prior
[--seconds S]``

Two homography_node processes in the same run, one 1 kHz /joint_states publisher: one node
with a reference file without ``normal`` (it reads the joint states for the rotation prior),
its peer with the package's reference_pose_1.yaml (with a normal: no subscription). Prints
each one's CPU seconds per second (/proc utime + stime) and the difference per joint state.
"""

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

from clhbvs_ros.lib.procs import stop_process

_ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
_LIB = os.path.join(_ROOT, "install", "clhbvs_ros", "lib", "clhbvs_ros")


def _cpu_s(pid):
    """Return the CPU time (utime + stime) of a process [s]."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main(argv=None):
    """Run the measurement; print the figures."""
    ap = argparse.ArgumentParser(prog="python -m clhbvs_ros.bench.rotation_prior")
    ap.add_argument("--seconds", type=float, default=20.0, help="measured time [s]")
    args = ap.parse_args(argv)
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from clhbvs_ros.lib.paths import config_path
    from clhbvs_ros.lib.cdr import JointStateSerializer
    from clhbvs_ros.vision.reference import load_reference
    ref = load_reference(config_path("reference_pose_1.yaml"))
    tmp = tempfile.mkdtemp(prefix="clhbvs_prior_")
    ref.normal = None
    no_normal = os.path.join(tmp, "pose1_without_normal.yaml")
    with open(no_normal, "w") as f:
        f.write(ref.to_yaml())
    procs = {}
    for name, ref_file in (("with_prior", no_normal), ("peer", "reference_pose_1.yaml")):
        log = open(os.path.join(tmp, f"{name}.log"), "w")
        procs[name] = subprocess.Popen(
            [os.path.join(_LIB, "homography_node"), "--ros-args", "-r",
             f"__node:=homography_{name}", "-p", f"reference_files:=[{ref_file}]"],
            stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    rclpy.init()
    node = Node("rotation_prior_bench")
    pub = node.create_publisher(JointState, "/joint_states", 10)
    ser = JointStateSerializer([f"panda_joint{i}" for i in range(1, 8)])
    q, zeros = np.asarray(ref.joint_positions, float), np.zeros(7)
    try:
        time.sleep(4.0)                                  # start-up and discovery
        c0 = {n: _cpu_s(p.pid) for n, p in procs.items()}
        t0 = time.monotonic()
        k = 0
        while time.monotonic() - t0 < args.seconds:
            k += 1
            pub.publish(ser.serialize(k // 1000, (k % 1000) * 1_000_000, q, zeros, zeros))
            delay = t0 + k * 1e-3 - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        dt = time.monotonic() - t0
        cpu = {n: (_cpu_s(p.pid) - c0[n]) / dt for n, p in procs.items()}
    finally:
        for p in procs.values():
            stop_process(p)
        node.destroy_node()
        rclpy.shutdown()
        shutil.rmtree(tmp, ignore_errors=True)
    rate = k / dt
    print(f"{k} joint states in {dt:.1f} s ({rate:.0f} Hz), load average "
          f"{os.getloadavg()[0]:.2f}, {os.cpu_count()} cores")
    print(f"homography_node CPU s per s: with the rotation prior's joint states "
          f"{cpu['with_prior']:.4f}, peer without {cpu['peer']:.4f}; difference "
          f"{(cpu['with_prior'] - cpu['peer']) / rate * 1e6:.1f} us per joint state")
    return 0


if __name__ == "__main__":
    sys.exit(main())
