"""builtin_interfaces/Time from and to integer nanoseconds and seconds."""

from builtin_interfaces.msg import Time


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
