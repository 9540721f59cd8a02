"""A node's clean main(): spin until SIGINT/SIGTERM, one line and exit 2 on a ConfigError."""

import signal
import sys
import threading

import rclpy
import rclpy.signals
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

from clhbvs_ros.nodes.params import ConfigError, print_help, use_argv


def run(prog, factory, parameters, args=None, run_main=None):
    """Create the node with ``factory()`` and spin it until SIGINT/SIGTERM; exit 0.

    A ConfigError (or any exception listed by the node as fatal at start) prints one line
    and exits 2. ``run_main(node)``, if given, runs in the main thread while the executor
    spins in another one.
    """
    argv = sys.argv if args is None else args
    if "-h" in argv or "--help" in argv:
        print_help(prog, parameters)
        sys.exit(0)
    rclpy.init(args=args, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    use_argv(argv)
    holder = {}
    stop = threading.Event()

    def _stop(signum, frame):
        # Only flags here: the handler can run in the middle of a callback, and shutting
        # rclpy down under it makes that callback's publish fail ("context is invalid").
        # The spin loop sees the flag within its 0.1 s timeout; the node is then shut
        # down from the main thread with no callback running.
        node = holder.get("node")
        if node is None:
            stop.set()
            return
        node.stop_requested = True
        # with drain_s: keep taking messages that are on their way, then stop
        request_stop(node, getattr(node, "drain_s", 0.0))
    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    code = 0
    try:
        node = factory()
        node.stop_requested = stop.is_set()     # SIGINT/SIGTERM while it was being made
        node.stop_event = stop                  # a node may set it to stop itself
        holder["node"] = node
        executor = make_executor(getattr(node, "executor_kind", "single_threaded"))
        executor.add_node(node)
        if run_main is None:
            _spin(executor, stop)
        else:
            t = threading.Thread(target=_spin, args=(executor, stop), daemon=True)
            t.start()
            run_main(node)
    except ConfigError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if rclpy.ok():
            raise
        # stopped (SIGINT/SIGTERM) while starting: nothing to report
    finally:
        node = holder.get("node")
        if node is not None:
            on_exit = getattr(node, "on_shutdown", None)
            if on_exit is not None:
                on_exit()
            node.destroy_node()
        rclpy.try_shutdown()
    sys.exit(code)


def request_stop(node, after_s=0.0):
    """End run()'s spin loop for ``node`` (after ``after_s`` seconds); safe in a callback.

    run() then shuts the node down from the main thread. A node not started by run()
    gets rclpy.try_shutdown().
    """
    stop = getattr(node, "stop_event", None)
    if stop is None:
        rclpy.try_shutdown()
    elif after_s > 0:
        threading.Timer(after_s, stop.set).start()
    else:
        stop.set()


def make_executor(kind="single_threaded"):
    """Return the executor ``kind``: ``events`` (rclpy's EventsExecutor) or ``single_threaded``.

    The EventsExecutor dispatches callbacks from C++ (measured here: a bare 1 kHz echo
    node's round trip p50 0.38 ms vs 0.47-0.54 ms with the SingleThreadedExecutor). It
    is spun with spin_once(timeout) like the other: its spin() without a timeout hangs.
    """
    if kind == "events":
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    return SingleThreadedExecutor()


def _spin(executor, stop):
    # spin_once with a timeout, not spin(): Python runs signal handlers only between calls.
    # A node with ``spin_in_cpp = True`` on the EventsExecutor is spun 0.1 s at a time by
    # spin_until_future_complete on a future that never completes: the executor's C++ loop
    # then dispatches many callbacks per Python call (recorder: about half the CPU of one
    # spin_once per message at 3,000 messages/s, bench.cpu)
    in_cpp = hasattr(executor, "spin_until_future_complete") and all(
        getattr(n, "spin_in_cpp", False) for n in executor.get_nodes()) and \
        type(executor).__name__ == "EventsExecutor"
    never = None
    if in_cpp:
        from rclpy.task import Future
        never = Future()
    while rclpy.ok(context=executor.context) and not stop.is_set():
        try:
            if in_cpp:
                executor.spin_until_future_complete(never, timeout_sec=0.1)
            else:
                executor.spin_once(timeout_sec=0.1)
        except (ExternalShutdownException, KeyboardInterrupt):
            break
        except Exception as exc:        # a bug in a callback must not kill the node
            for node in executor.get_nodes():
                handler = getattr(node, "on_callback_error", None)
                if handler is not None:     # e.g. the controller publishes a zero torque
                    handler(exc)
                else:
                    node.get_logger().error(f"callback failed: {type(exc).__name__}: {exc}")
                break
