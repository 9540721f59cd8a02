"""Small helpers shared by the nodes: stamps, parameters, a clean main()."""

import signal
import sys
import threading

import rclpy
import rclpy.signals
from builtin_interfaces.msg import Time
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy


class ConfigError(ValueError):
    """A parameter or file the node cannot start with (one line, exit code 2)."""


#: The paper scene's hand-eye rotation (camera optical frame in the flange), row-major.
PAPER_FLANGE_R_CAMERA = [0.738606, -0.674126, -0.003973, 0.673812, 0.738420, -0.026708,
                         0.020938, 0.017050, 0.999635]

#: The arm and its camera mount, as controller_node and homography_node declare them (one
#: definition; ``python -m clhbvs_ros.configure`` writes both from the scenario).
ROBOT_PARAMETERS = {
    "joint_prefix": ("panda_", "joint name prefix (fr3_ on an FR3)"),
    "robot_model": ("", "MJCF of the arm (default: the package's Panda)"),
    "ee_frame": ("panda_link8", "end-effector (flange) frame of the model"),
    "flange_T_camera.R": (PAPER_FLANGE_R_CAMERA, "hand-eye rotation, row-major 3x3 (camera "
                          "in flange)"),
    "flange_T_camera.t": ([-0.006138, -0.042151, 0.085620], "hand-eye translation [m], "
                          "each |t_i| <= 1"),
}


def hand_eye_rotation(p):
    """Parameter ``flange_T_camera.R`` as a rotation matrix (re-orthonormalised), or refuse."""
    import numpy as np
    v = np.asarray(p["flange_T_camera.R"], dtype=float).ravel()
    if v.size != 9:
        raise ConfigError(f"parameter flange_T_camera.R = {list(p['flange_T_camera.R'])}: "
                          f"expected 9 numbers")
    for i, x in enumerate(v):
        if not (np.isfinite(x) and abs(x) <= 1.0 + 1e-6):
            raise ConfigError(f"parameter flange_T_camera.R = {v.tolist()}: "
                              f"flange_T_camera.R[{i}] = {x} is outside [-1, 1]")
    R = v.reshape(3, 3)
    if np.abs(R @ R.T - np.eye(3)).max() > 1e-4 or np.linalg.det(R) <= 0:
        raise ConfigError(f"parameter flange_T_camera.R = {R.ravel().tolist()} is not a "
                          f"rotation matrix")
    U, _, Vt = np.linalg.svd(R)
    return U @ Vt


def robot_model(p):
    """Return the core's RobotModel of parameters ``robot_model`` and ``ee_frame``, or refuse."""
    from clhbvs_ros.core.robot_model import RobotModel
    try:
        return RobotModel(p["robot_model"] or None, p["ee_frame"])
    except (FileNotFoundError, ValueError) as exc:
        raise ConfigError(f"parameter robot_model/ee_frame: {exc}") from None


def reliable(depth):
    """Reliable, keep-last QoS of the given depth."""
    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      history=HistoryPolicy.KEEP_LAST)


def stamp_ns(stamp):
    """builtin_interfaces/Time -> integer nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def ns_stamp(ns):
    """Integer nanoseconds -> builtin_interfaces/Time."""
    ns = int(ns)
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def seconds_stamp(t):
    """Seconds -> builtin_interfaces/Time."""
    return ns_stamp(round(t * 1e9))


def declare(node, parameters, read_only=(), ranges=None):
    """Declare ``{name: (default, description)}`` and return ``{name: value}``.

    Names in ``read_only`` can be set at start (parameter file, -p) but not changed later.
    ``ranges`` maps scalar parameter names to (min, max): a ROS FloatingPointRange /
    IntegerRange in the descriptor (seen by ``ros2 param describe``, enforced by ROS); a
    value outside it is refused at start with one line. ``parameters`` is all the node
    has: a name given for it (``-p``, a parameter file) that it does not declare is refused
    with the closest known name, and so is a value of the wrong type in any of the
    ``--params-file`` files (ROS keeps the first file's value when a later one changes the
    type, without a word).
    """
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
    values = {}
    ranges = ranges or {}
    overrides = getattr(node, "_parameter_overrides", {})
    _refuse_unknown(node, overrides, parameters)
    _check_param_files(node, parameters)
    for name, (default, desc) in parameters.items():
        if name in overrides:
            overrides[name] = _float_if_wanted(overrides[name], default)
        descriptor = ParameterDescriptor(description=desc, read_only=name in read_only)
        if name in ranges:
            lo, hi = ranges[name]
            if isinstance(default, int) and not isinstance(default, bool):
                descriptor.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi),
                                                         step=1)]
            else:
                descriptor.floating_point_range = [FloatingPointRange(
                    from_value=float(lo), to_value=float(hi), step=0.0)]
        try:
            node.declare_parameter(name, default, descriptor)
        except InvalidParameterValueException:
            if name not in ranges:
                raise
            value = overrides[name].value if name in overrides else "?"
            raise ConfigError(f"parameter {name} = {value}: must be in "
                              f"[{ranges[name][0]}, {ranges[name][1]}]") from None
        except InvalidParameterTypeException:
            value = overrides[name].value if name in overrides else "?"
            raise ConfigError(f"parameter {name} = {value}: expected a {_kind(default)} "
                              f"(e.g. {default!r})") from None
        values[name] = node.get_parameter(name).value
    defaults = {name: default for name, (default, _) in parameters.items()}
    node.add_pre_set_parameters_callback(
        lambda params: [_float_if_wanted(q, defaults[q.name]) if q.name in defaults else q
                        for q in params])
    return values


def _kind(default):
    """'float', 'list of str', ... : the type a parameter's default asks for."""
    if isinstance(default, list):
        return f"list of {type(default[0]).__name__}" if default else "list"
    return type(default).__name__


def _refuse_unknown(node, overrides, parameters):
    """Refuse a given name the node does not have (ConfigError), naming the closest one."""
    import difflib
    known = set(parameters) | {n for n in overrides if node.has_parameter(n)}
    for name in overrides:
        if name in known or name.startswith("qos_overrides."):
            continue
        close = max(sorted(known), key=lambda k: difflib.SequenceMatcher(None, name, k).ratio())
        raise ConfigError(f"parameter {name} = {overrides[name].value}: {node.get_name()} has "
                          f"no such parameter (closest: {close}; {node.get_name()} --help "
                          f"lists them)")


def _type_fits(value, default):
    """Whether a parameter file's value has the type of ``default`` (ints fit floats)."""
    if isinstance(default, bool) or isinstance(value, bool):
        return isinstance(value, bool) and isinstance(default, bool)
    if isinstance(default, float):
        return isinstance(value, (int, float))
    if isinstance(default, list):
        return isinstance(value, list) and all(
            _type_fits(v, default[0]) for v in value) if default else isinstance(value, list)
    return isinstance(value, type(default))


def _check_param_files(node, parameters):
    """Refuse a value of the wrong type in any ``--params-file`` for this node."""
    import yaml
    argv = _ARGV.get("argv", sys.argv)
    files = [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--params-file"]
    keys = {"/**", "**", node.get_name(), "/" + node.get_name(),
            node.get_fully_qualified_name(), "/**/" + node.get_name()}
    for path in files:
        try:
            with open(path, encoding="utf-8") as f:
                data = yaml.safe_load(f)
        except (OSError, yaml.YAMLError):
            continue                        # rcl itself reports what it cannot read
        for key, section in (data or {}).items() if isinstance(data, dict) else ():
            if key not in keys or not isinstance(section, dict):
                continue
            for name, value in _flatten(section.get("ros__parameters") or {}):
                if name in parameters and not _type_fits(value, parameters[name][0]):
                    default = parameters[name][0]
                    raise ConfigError(f"parameter {name} = {value!r} in {path}: expected a "
                                      f"{_kind(default)} (e.g. {default!r})")


def _flatten(tree, prefix=""):
    """(dotted name, value) of a nested ros__parameters mapping."""
    for k, v in tree.items():
        if isinstance(v, dict):
            yield from _flatten(v, f"{prefix}{k}.")
        else:
            yield f"{prefix}{k}", v


_ARGV = {}          # run()'s arguments, for the parameter-file check of declare()


def _float_if_wanted(param, default):
    """Return an integer (list) given for a float (list) parameter as floats.

    ``-p stop_at_sim_time_s:=100`` is read by ROS as an integer; a float parameter takes it
    (at start and in set_parameters). Anything else is returned unchanged (and refused by
    the declaration's type check).
    """
    from rclpy.parameter import Parameter
    value = param.value
    if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
        return Parameter(param.name, Parameter.Type.DOUBLE, float(value))
    if isinstance(default, list) and default and isinstance(default[0], float) and \
            param.type_ == Parameter.Type.INTEGER_ARRAY:
        return Parameter(param.name, Parameter.Type.DOUBLE_ARRAY, [float(v) for v in value])
    return param


class Throttle:
    """Log each distinct reason at most once per period (wall seconds)."""

    def __init__(self, logger, period=1.0):
        import time
        self._clock = time.monotonic
        self.logger = logger
        self.period = period
        self.last = {}
        self.counts = {}

    def __call__(self, level, key, text):
        """Log ``text`` at ``level`` ('warning' or 'error') unless ``key`` was just logged."""
        self.counts[key] = self.counts.get(key, 0) + 1
        now = self._clock()
        if now - self.last.get(key, -1e9) >= self.period:
            self.last[key] = now
            n = self.counts[key]
            text += f" ({n} times so far)" if n > 1 else ""
            # one call site per severity: rclpy refuses a call site that changes severity
            if level == "error":
                self.logger.error(text)
            elif level == "warning":
                self.logger.warning(text)
            else:
                self.logger.info(text)


def print_help(prog, parameters, extra=""):
    """Print the usage line and the parameter list of a node."""
    print(f"usage: {prog} [--ros-args --params-file FILE -p name:=value ...]{extra}\n"
          f"parameters:")
    for name, (default, desc) in parameters.items():
        print(f"  {name} (default {default!r}): {desc}")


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
    _ARGV["argv"] = list(argv)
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


class TypeWatch:
    """Name, once each, a publisher of the wrong type on a node's input topics.

    DDS never matches a publisher of another type, so its messages silently never arrive;
    this says so: ``publisher /node on /topic has type T, expected E; its messages are not
    received``. Discovery can report an endpoint before its node's name: an unnamed
    publisher is awaited up to ``name_wait_s`` before it is reported without the name.
    """

    UNKNOWN = "_NODE_NAME_UNKNOWN_"

    def __init__(self, node, topics, period_s=0.5, name_wait_s=3.0):
        import time
        self._clock = time.monotonic
        self.node = node
        self.topics = {t: ty for t, ty in topics.items() if t}
        self.name_wait_s = name_wait_s
        self.reported = set()
        self.unnamed_since = {}
        self.counts = {}
        node.create_timer(period_s, self.check)

    def check(self):
        """Look at the publishers of each topic whose count changed (or still unnamed)."""
        now = self._clock()
        for topic, expected in self.topics.items():
            n = self.node.count_publishers(topic)
            if n == self.counts.get(topic) and not self.unnamed_since:
                continue
            pending = False
            for info in self.node.get_publishers_info_by_topic(topic):
                if info.topic_type == expected:
                    continue
                gid = bytes(info.endpoint_gid)
                named = info.node_name != self.UNKNOWN
                if not named and now - self.unnamed_since.setdefault(gid, now) < \
                        self.name_wait_s:
                    pending = True
                    continue
                self.unnamed_since.pop(gid, None)
                who = (f"{info.node_namespace.rstrip('/')}/{info.node_name}" if named
                       else "a publisher whose node has no name (not a ROS node?)")
                key = (topic, who, info.topic_type, b"" if named else gid)
                if key not in self.reported:
                    self.reported.add(key)
                    self.node.get_logger().error(
                        f"publisher {who} on {topic} has type {info.topic_type}, expected "
                        f"{expected}; its messages are not received")
            if not pending:
                self.counts[topic] = n
