"""Shared fixtures: the paper scenario and a private ROS domain for ROS tests."""

import os
import signal
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

PAPER_SCENARIO = os.path.join(ROOT, "config", "scenarios", "paper.yaml")

# A shell's background job (`bash scripts/test.sh &`) starts with SIGINT ignored and its
# children inherit that: a test's SIGINT to a script (run_robot.sh cannot even trap it) or
# a CLI would then do nothing. A handler here gives every child the default again.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(scope="session")
def paper():
    """The validated paper scenario."""
    from clhbvs_ros.core.scenario import load_scenario
    return load_scenario(PAPER_SCENARIO)


@pytest.fixture(autouse=True)
def no_leftover_processes():
    """Every test ends with none of the package's processes running on the session's ROS
    domain: a leftover (a bridge still publishing /clock, a controller still commanding)
    would be measured by the next test. Leftovers are killed and the test that left them
    errors in its teardown, naming them."""
    yield
    from ros_helpers import reap_leftovers
    left = reap_leftovers()
    if left:
        pytest.fail("processes left running (killed): " + "; ".join(
            f"{pid} {cmd}" for pid, cmd in left), pytrace=False)


@pytest.fixture
def ros_node():
    """An rclpy node in a private context on the session's ROS domain, with spin(pred, s)."""
    import time

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from ros_helpers import domain_id
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id())
    node = Node("test_client", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)

    def spin(pred, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end and not pred():
            ex.spin_once(timeout_sec=0.005)
        return pred()
    node.spin = spin
    yield node
    node.destroy_node()
    rclpy.shutdown(context=ctx)
