"""Shared fixtures: the paper scenario and a private ROS domain for ROS tests."""

import os
import signal
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

PAPER_SCENARIO = os.path.join(ROOT, "config", "scenarios", "paper.yaml")

# pytest-xdist (scripts/test.sh runs one worker per core): every worker on a ROS domain of
# its own, the session's plus the worker's number, so that the workers' nodes never meet
# and each worker's leftover-process guard sees its own processes only.
_WORKER = os.environ.get("PYTEST_XDIST_WORKER", "")
if _WORKER.startswith("gw") and "CLHBVS_SESSION_DOMAIN" not in os.environ:
    os.environ["CLHBVS_SESSION_DOMAIN"] = os.environ.get("ROS_DOMAIN_ID", "142")
    _domain = int(os.environ["CLHBVS_SESSION_DOMAIN"]) + int(_WORKER[2:])
    if _domain > 232:
        raise pytest.UsageError(f"ROS_DOMAIN_ID = {os.environ['CLHBVS_SESSION_DOMAIN']} "
                                f"+ worker {_WORKER} = {_domain}: above 232, the last domain "
                                f"Fast DDS can use; pick a smaller ROS_DOMAIN_ID")
    os.environ["ROS_DOMAIN_ID"] = str(_domain)

# A shell's background job (`bash scripts/test.sh &`) starts with SIGINT ignored and its
# children inherit that: a test's SIGINT to a script (run_robot.sh cannot even trap it) or
# a CLI would then do nothing. A handler here gives every child the default again.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


#: The longest test files, longest first (pytest --durations of a whole run on 2 cores).
#: With one worker per core (scripts/test.sh, a file's tests on one worker) they start
#: first, so that no worker is left running a long file alone at the end.
LONG_FIRST = ("test_faults.py", "test_closed_loop.py", "test_controller_node.py",
              "test_bench_smoke.py", "test_demo_scenario.py", "test_first_run.py",
              "test_fr3.py", "test_recorder_and_demo.py", "test_hand_eye_live.py",
              "test_sim_bridge.py")


def pytest_collection_modifyitems(session, config, items):
    """Run the files of LONG_FIRST first, in its order; the others after, as collected."""
    rank = {name: i for i, name in enumerate(LONG_FIRST)}
    items.sort(key=lambda item: rank.get(os.path.basename(str(item.fspath)), len(rank)))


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
