"""The QoS profile the nodes' topics use."""

from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy


def reliable(depth):
    """Reliable, keep-last QoS of the given depth."""
    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      history=HistoryPolicy.KEEP_LAST)
