"""Lockstep runs are bit-identical: the short demo twice, every command compared."""

import os
import subprocess

import numpy as np

from conftest import ROOT
from ros_helpers import domain_id
from test_recorder_and_demo import _read


def _demo(out):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id()))
    r = subprocess.run(["bash", os.path.join(ROOT, "scripts", "demo_sim.sh"), "--duration",
                        "2", "--out", str(out)], capture_output=True, text=True, env=env,
                       timeout=1200)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    msgs = _read(out / "bag")
    return ([raw for _, _, raw in msgs["/effort_controller/commands"]],
            [raw for _, _, raw in msgs["/joint_states"]])


def test_two_lockstep_demo_runs_publish_the_same_commands(tmp_path):
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Float64MultiArray
    cmd_a, js_a = _demo(tmp_path / "a")
    cmd_b, js_b = _demo(tmp_path / "b")
    n = min(len(cmd_a), len(cmd_b))
    assert n >= 1900, (len(cmd_a), len(cmd_b))
    first = next((i for i in range(n) if cmd_a[i] != cmd_b[i]), None)
    print(f"\n{n} commands compared, first difference at {first}")
    assert first is None, f"command {first} differs"
    m = min(len(js_a), len(js_b))
    assert m >= 1900 and js_a[:m] == js_b[:m]
    tau = np.array([deserialize_message(raw, Float64MultiArray).data for raw in cmd_a])
    assert np.all(np.abs(tau) <= np.array([87, 87, 87, 87, 12, 12, 12]) + 1e-9)
    assert np.all(np.abs(np.diff(tau, axis=0)) <= 1.0 + 1e-9)
    assert np.abs(tau).max() > 0.5                 # it servoed
