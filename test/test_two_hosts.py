"""Two hosts (network namespaces joined by a veth pair) and strangers on the network.

* scripts/demo_two_hosts.sh: the lockstep demo with sim_bridge in one namespace and the rest
  in another, DDS over UDP only, equals the single-host run bit for bit, its cross-host
  round trip is measured, and it leaves no namespace behind.
* The scripts' default discovery range (LOCALHOST, scripts/lib.sh ros_graph_defaults) keeps
  a publisher on another host off the command topic; --network (SUBNET) lets it in.

Needs root and network namespaces; skipped with the reason where they cannot be created.
"""

import os
import re
import subprocess
import sys

import pytest

from conftest import ROOT
from ros_helpers import domain_id

UDP_PROFILE = os.path.join(ROOT, "install", "clhbvs_ros", "share", "clhbvs_ros", "config",
                           "fastdds_udp.xml")


def _netns_unavailable():
    if os.geteuid() != 0:
        return "network namespaces need root (ip netns); not running as root"
    name = f"clhbvs_probe{os.getpid()}"
    r = subprocess.run(["ip", "netns", "add", name], capture_output=True, text=True)
    if r.returncode != 0:
        return f"cannot create a network namespace here: {r.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", name], capture_output=True)
    return None


pytestmark = pytest.mark.skipif(_netns_unavailable() is not None,
                                reason=str(_netns_unavailable()))


def namespaces():
    r = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True, check=True)
    return {line.split()[0] for line in r.stdout.splitlines() if line.strip()}


def test_two_host_demo_equals_single_host(tmp_path):
    out = tmp_path / "two"
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id()))
    r = subprocess.run(["bash", os.path.join(ROOT, "scripts", "demo_two_hosts.sh"),
                        "--duration", "0.5", "--compare", "--rtt-seconds", "1",
                        "--out", str(out)], cwd=ROOT, capture_output=True, text=True,
                       timeout=1800, env=env)
    m = re.search(r"sim_bridge in (\S+) \(10\.77\.0\.1\), vision \+ controller \+ recorder in "
                  r"(\S+) \(10\.77\.0\.2\)", r.stdout)
    assert m, r.stdout[-3000:] + r.stderr[-3000:]
    assert not {m.group(1), m.group(2)} & namespaces(), "a namespace was left behind"
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert "discovery SUBNET" in r.stdout and "discovery LOCALHOST" in r.stdout
    assert "no node of either namespace mapped Fast DDS shared memory" in r.stdout
    compare = (out / "compare.txt").read_text()
    assert "table.md: identical" in compare
    js = re.search(r"/joint_states: bit-identical at all (\d+) common stamps", compare)
    assert js and int(js.group(1)) >= 300, compare     # 0.5 s at 1 kHz, minus the ends
    assert re.search(r"/clhbvs/x_hat: bit-identical at all \d+ common stamps", compare)
    assert "run.csv (without tau, u_r, v_r): identical" in compare
    assert "note:" not in compare          # no timed-out wait, no incomplete recording
    rtt = (out / "rtt.txt").read_text()
    assert re.search(r"cross-host controller_node joint_state->command at 1 kHz .*: p50 "
                     r"\d+\.\d+ ms", rtt), rtt
    assert "same-host bare rclpy echo node" in rtt


_LISTENER = """
import sys, time, rclpy
from std_msgs.msg import Float64MultiArray
rclpy.init()
n = rclpy.create_node('robot')
got = []
n.create_subscription(Float64MultiArray, '/effort_controller/commands', got.append, 10)
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end:
    rclpy.spin_once(n, timeout_sec=0.05)
print('received', len(got), flush=True)
"""
_STRANGER = """
import sys, time, rclpy
from std_msgs.msg import Float64MultiArray
rclpy.init()
n = rclpy.create_node('stranger')
pub = n.create_publisher(Float64MultiArray, '/effort_controller/commands', 10)
msg = Float64MultiArray(data=[87.0] * 7)
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end:
    pub.publish(msg)
    rclpy.spin_once(n, timeout_sec=0.01)
print('matched', pub.get_subscription_count(), flush=True)
"""


@pytest.fixture
def two_hosts():
    tag = f"clhbvst{os.getpid()}"
    a, b = f"{tag}a", f"{tag}b"
    cmds = [["ip", "netns", "add", a], ["ip", "netns", "add", b],
            ["ip", "link", "add", f"{tag}x", "netns", a, "type", "veth", "peer", "name",
             f"{tag}y", "netns", b],
            ["ip", "-n", a, "addr", "add", "10.78.0.1/24", "dev", f"{tag}x"],
            ["ip", "-n", b, "addr", "add", "10.78.0.2/24", "dev", f"{tag}y"]]
    for ns, dev in ((a, f"{tag}x"), (b, f"{tag}y")):
        cmds += [["ip", "-n", ns, "link", "set", "lo", "up"],
                 ["ip", "-n", ns, "link", "set", dev, "up"],
                 ["ip", "-n", ns, "route", "add", "224.0.0.0/4", "dev", dev]]
    try:
        for c in cmds:
            subprocess.run(c, check=True, capture_output=True)
        yield a, b
    finally:
        for ns in (a, b):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)
        assert not {a, b} & namespaces()


def _robot_and_stranger(two_hosts, graph, seconds=6.0):
    """Robot-side listener with the scripts' defaults for ``graph``; a stranger publishes."""
    robot_ns, stranger_ns = two_hosts
    did = str(domain_id())
    # the robot side: exactly what the scripts export (lib.sh ros_graph_defaults)
    robot = subprocess.Popen(
        ["ip", "netns", "exec", robot_ns, "bash", "-c",
         f'CLHBVS_ROOT="{ROOT}"; source "{ROOT}/scripts/lib.sh"; ros_graph_defaults {graph}; '
         f'echo "range $ROS_AUTOMATIC_DISCOVERY_RANGE"; exec "{sys.executable}" -c "$0" '
         f'{seconds}', _LISTENER],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env=dict(os.environ, ROS_DOMAIN_ID=did))
    # the stranger: same domain, reaching out to the subnet, no shared memory (another host)
    stranger = subprocess.run(
        ["ip", "netns", "exec", stranger_ns, sys.executable, "-c", _STRANGER,
         str(seconds - 1.0)], capture_output=True, text=True, timeout=60,
        env=dict(os.environ, ROS_DOMAIN_ID=did, ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET",
                 FASTRTPS_DEFAULT_PROFILES_FILE=UDP_PROFILE))
    out, err = robot.communicate(timeout=60)
    assert robot.returncode == 0 and stranger.returncode == 0, err + stranger.stderr
    received = int(re.search(r"received (\d+)", out).group(1))
    return out, received, stranger.stdout


def test_localhost_default_keeps_a_stranger_off_the_command_topic(two_hosts):
    out, received, stranger = _robot_and_stranger(two_hosts, "local")
    assert "range LOCALHOST" in out
    assert received == 0 and "matched 0" in stranger


def test_network_opens_the_graph_to_the_subnet(two_hosts):
    """The control experiment: the same stranger reaches a --network graph."""
    out, received, stranger = _robot_and_stranger(two_hosts, "network")
    assert "range SUBNET" in out
    assert received > 0 and "matched 1" in stranger
